"""Benchmark: the paper's mission flown end to end, judged on the print it leaves behind.

``python benchmarks/paper.py [MISSION] [--timeout S] [--out DIR]`` runs
``groundstation run MISSION`` (default missions/paper_rectangle.toml) as a subprocess with a wall
time limit (Ctrl-C at the limit, which lands the fleet and closes the log; killed three minutes
later if it has not ended), then prints one JSON line measured from the run's own files:

* chunks printed / planned, the run's errors and exit code, completed;
* extruder-tip p95 tracking error per axis (cm) while extruding (summary.json);
* markers laid more than 5 cm outside the bounding box of the chunk being printed (from the
  MCAP's markers and the plan's chunk meshes), and the largest such distance;
* the real-time factor reached, wall and vehicle time, the machine's load average;
* whether the targets of issue 21 were met (18/18, no error, tip p95 <= 3 cm per axis, no
  marker > 5 cm outside its chunk, >= 8x real time).

Why a subprocess and the run's files: the benchmark measures what a user of ``make paper`` gets,
the printed structure included, not what the runner believes it did. The exit status is 0 only
when every target was met.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from groundstation.planning import read_plan  # noqa: E402
from groundstation.recording.replay import open_replay  # noqa: E402

MARKER_TOLERANCE = 0.05  # m outside the chunk's bounds
TIP_P95_MAX = 0.03  # m per axis
SPEED_MIN = 8.0  # x real time
LANDING_GRACE = 180.0  # wall s after Ctrl-C for the fleet to land and the log to close


def fly(mission: Path, out: Path, timeout: float) -> tuple[int, Path | None, bool, float]:
    """Run the mission; returns (exit code, run folder, timed out, wall seconds)."""
    out.mkdir(parents=True, exist_ok=True)
    before = {p.name for p in out.iterdir()}
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "groundstation", "run", str(mission),
                             "--out", str(out), "--quiet"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    timed_out = False
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        timed_out = True
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=LANDING_GRACE)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    wall = time.monotonic() - start
    if err.strip():
        print(err.strip()[-2000:], file=sys.stderr)
    new = sorted(p for p in out.iterdir()
                 if p.name not in before and p.is_dir() and (p / "run.mcap").exists())
    return proc.returncode, (new[-1] if new else None), timed_out, wall


def markers_outside(run_dir: Path) -> tuple[int, int, float]:
    """(markers, markers more than MARKER_TOLERANCE outside their chunk's box, worst m)."""
    model = open_replay(run_dir / "run.mcap")
    plan = read_plan(run_dir / "plan")
    xyz, chunk_of = model.marker_xyz, model.marker_chunk
    outside = int(np.sum(chunk_of < 0))  # laid while no chunk was printing
    worst = 0.0
    for chunk in plan.chunks:
        pts = xyz[chunk_of == chunk.id]
        if not len(pts):
            continue
        lo, hi = trimesh.load(chunk.mesh_path, force="mesh").bounds
        distance = np.max(np.maximum(lo - pts, pts - hi), axis=1)
        outside += int(np.sum(distance > MARKER_TOLERANCE))
        worst = max(worst, float(distance.max()))
    return len(xyz), outside, worst


def print_figures(s: dict, run_dir: Path) -> tuple[dict, int]:
    """The print's figures from a run's summary and log: tip p95 and max per axis (cm), the
    markers and those more than 5 cm outside their chunk, speed and vehicle time (shared with
    benchmarks/pavilion.py); and the number of markers outside."""
    tip = s["tracking"]["extruder_tip"]
    markers, outside, worst = markers_outside(run_dir)
    return {"tip_p95_cm": {a: round(100 * tip[a]["p95"], 2) for a in tip},
            "tip_max_cm": {a: round(100 * tip[a]["max"], 2) for a in tip},
            "markers": markers, "markers_outside_5cm": outside,
            "marker_worst_outside_cm": round(100 * worst, 2),
            "realtime_factor": round(s.get("realtime_factor") or 0.0, 2),
            "vehicle_time_s": round(s["vehicle_time_s"], 1)}, outside


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default=str(ROOT / "missions" / "paper_rectangle.toml"))
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds (default 900)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs",
                    help="run folder parent; its plan cache is reused (default runs/)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    code, run_dir, timed_out, wall = fly(Path(args.mission), args.out, args.timeout)
    result: dict = {"benchmark": "paper", "mission": Path(args.mission).stem,
                    "exit_code": code, "timed_out": timed_out, "wall_s": round(wall, 1),
                    "load_before": [round(x, 2) for x in load_before],
                    "load_after": [round(x, 2) for x in os.getloadavg()]}
    summary_path = run_dir / "summary.json" if run_dir is not None else None
    if summary_path is None or not summary_path.is_file():
        result.update(errors=["no summary.json: the run did not finish its log"],
                      targets_met=False)
        if run_dir is not None:  # what the (possibly truncated) log shows of the print so far
            result["run_dir"] = os.path.relpath(run_dir, ROOT)
            try:
                markers, outside, worst = markers_outside(run_dir)
                result.update(markers=markers, markers_outside_5cm=outside,
                              marker_worst_outside_cm=round(100 * worst, 2))
            except Exception as exc:  # noqa: BLE001 - reported, the figures are partial
                result["log_problem"] = str(exc)
        print(json.dumps(result))
        return 1
    s = json.loads(summary_path.read_text())
    tip = s["tracking"]["extruder_tip"]
    figures, outside = print_figures(s, run_dir)
    speed = s.get("realtime_factor") or 0.0
    errors = list(s["errors"]) + (["timed out"] if timed_out else [])
    met = (s["chunks_done"] == s["chunks_total"] and not errors and code == 0
           and all(tip[a]["p95"] <= TIP_P95_MAX for a in tip) and outside == 0
           and speed >= SPEED_MIN)
    result.update({
        "run_dir": os.path.relpath(run_dir, ROOT),
        "completed": s["completed"],
        "chunks": f"{s['chunks_done']}/{s['chunks_total']}",
        **figures,
        "errors": errors,
        "targets_met": met,
    })
    print(json.dumps(result))
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
