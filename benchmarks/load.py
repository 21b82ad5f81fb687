"""The quick demo under machine load: strict lockstep and wall-paced at 1x, with K CPU burners.

For K in (0, 3) (``--burners``) and each mode (``--modes strict,wall``) it flies
missions/quick_demo.toml through ``groundstation run`` with K burner processes (bounded, ending
by themselves: scripts/burners.py) on the same cores, and prints one JSON line: per run the
outcome and exit code, extruder-tip p95 per axis, errors, real-time factor and controller latency
(odometry received -> setpoint sent) p50/p99; and, for strict lockstep, how far the loaded run's
print is from the idle one (same chunk-to-UAV assignments, sortie start times, tip RMS).

    .venv/bin/python benchmarks/load.py [--burners 0,3] [--modes strict,wall] [--out DIR]

Targets (issue 14): strict lockstep with 3 burners completes with exit 0, tip p95 within 15 %
of the idle run, the same sorties; wall-paced at 1x with 3 burners: no geofence breach,
controller latency p99 under 20 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from burners import burners  # noqa: E402

from groundstation.reporting.repeatability import compare_runs  # noqa: E402

DEMO = ROOT / "missions" / "quick_demo.toml"


def mission_text(mode: str) -> str:
    """quick_demo.toml in ``mode``: strict lockstep at its own speed, or wall-paced at 1x."""
    text = DEMO.read_text()
    text = re.sub(r'path = "meshes/', f'path = "{(DEMO.parent / "meshes").as_posix()}/', text)
    if mode == "wall":
        text = text.replace("[sitl]\nspeed = 5.0", "[sitl]\nspeed = 1.0\nlockstep = false")
    return text


def fly(mode: str, k: int, out: Path) -> dict:
    folder = out / f"{mode}-k{k}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "quick_demo.toml"
    path.write_text(mission_text(mode))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    start = time.monotonic()
    with burners(k, seconds=1800.0):
        proc = subprocess.run([sys.executable, "-m", "groundstation", "run", str(path),
                               "--out", str(folder), "--quiet"], capture_output=True,
                              text=True, env=env, check=False)
    wall = time.monotonic() - start
    runs = sorted(folder.glob("*-quick_demo"))
    if not runs or not (runs[-1] / "summary.json").exists():
        return {"mode": mode, "burners": k, "exit_code": proc.returncode,
                "error": (proc.stderr or proc.stdout)[-400:]}
    run = runs[-1]
    s = json.loads((run / "summary.json").read_text())
    tip = s["tracking"]["extruder_tip"]
    lat = [u["controller_latency_s"] for u in s["uavs"].values()]
    p99 = max((x["p99"] for x in lat if x["p99"] is not None), default=None)
    p50 = max((x["p50"] for x in lat if x["p50"] is not None), default=None)
    return {
        "mode": mode, "burners": k, "run_dir": str(run), "exit_code": proc.returncode,
        "outcome": s.get("outcome"), "chunks": f"{s['chunks_done']}/{s['chunks_total']}",
        "tip_p95_cm": {a: round(100 * tip[a]["p95"], 2) for a in "xyz"} if tip else None,
        "errors": s["errors"], "realtime_factor": round(s["realtime_factor"] or 0.0, 2),
        "controller_latency_ms": {"p50": None if p50 is None else round(1e3 * p50, 2),
                                  "p99": None if p99 is None else round(1e3 * p99, 2)},
        "wall_s": round(wall, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--burners", default="0,3")
    ap.add_argument("--modes", default="strict,wall")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="load-bench-"))
    ks = [int(x) for x in args.burners.split(",")]
    results = []
    for mode in args.modes.split(","):
        for k in ks:
            results.append(fly(mode, k, out))
    report: dict = {"benchmark": "load", "cpus": os.cpu_count(),
                    "loadavg_at_end": [round(x, 2) for x in os.getloadavg()], "runs": results}
    strict = [r for r in results if r["mode"] == "strict" and "run_dir" in r]
    if len(strict) >= 2:
        c = compare_runs(Path(strict[0]["run_dir"]), Path(strict[-1]["run_dir"]))
        report["strict_repeatability"] = {
            "same_assignment": c["same_assignment"], "max_start_diff_s": c["max_start_diff_s"],
            "tip_rms_mm": {u: None if v["tip_rms_m"] is None else round(1e3 * v["tip_rms_m"], 3)
                           for u, v in c["tips"].items()}}
    print(json.dumps(report))


if __name__ == "__main__":
    main()
