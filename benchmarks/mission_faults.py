"""The whole run under the issue-9 fault mix: ``python benchmarks/mission_faults.py``.

Flies the quick-demo mission (two emulated UAVs, the real runner over MAVLink/MAVSDK) with 5 %
packet loss both ways, 50 ms of jitter, one 3 s link drop of uav1 while it prints and a battery
sag on uav2, all from the mission's ``[faults]`` section. Prints one JSON line: chunks completed,
markers laid, the deposition score of summary.json (coverage of the G-code beads, overspray,
markers outside their chunk's bounds plus 5 cm, see groundstation/reporting/deposition_score.py),
the extruder-tip p95 error, odometry samples lost per UAV, setpoints sent, link losses with their
recovery times, sortie failures, wall time.
Targets (issue 17): every chunk completed, tip p95 at most 3 cm per axis, coverage at least 0.9,
no marker outside its chunk.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

from groundstation.mission import load_mission  # noqa: E402
from groundstation.session import RunSession  # noqa: E402

FAULTS = """
[faults]
loss_to_vehicle_percent = 5.0
loss_from_vehicle_percent = 5.0
jitter = 0.05

[[faults.vehicle]]
uav = "uav1"
link_drop_at = 35.0
link_drop_duration = 3.0

[[faults.vehicle]]
uav = "uav2"
battery_fault_at = 20.0
battery_drain_factor = 3.0
battery_resistance_factor = 3.0
"""


def main(keep: Path | None = None) -> dict:
    """Fly the fault mix; ``keep``: a folder for the run (its log), else a temporary one."""
    sys.setswitchinterval(0.0001)
    demo = ROOT / "missions" / "quick_demo.toml"
    with contextlib.ExitStack() as stack:
        out = str(keep) if keep is not None else stack.enter_context(tempfile.TemporaryDirectory())
        Path(out).mkdir(parents=True, exist_ok=True)
        path = Path(out) / "faults.toml"
        path.write_text(demo.read_text().replace(
            "meshes/small_ring.stl", str(demo.parent / "meshes" / "small_ring.stl")) + FAULTS)
        start = time.monotonic()
        session = RunSession(load_mission(path), out_root=Path(out) / "runs")
        s = asyncio.run(session.run())
        wall = time.monotonic() - start
    dep = s.get("deposition") or {}
    outside = dep.get("markers_outside_chunk")
    tip_cm = {a: round(100 * v["p95"], 2) for a, v in s["tracking"]["extruder_tip"].items()}
    return {
        "benchmark": "mission_faults",
        "completed": s["completed"],
        "chunks": f"{s['chunks_done']}/{s['chunks_total']}",
        "markers": s["markers"],
        "markers_outside_their_chunk": outside,
        "coverage": dep.get("coverage"),
        "overspray": dep.get("overspray"),
        "coverage_per_chunk": {c: v["coverage"] for c, v in dep.get("chunks", {}).items()},
        "odometry_lost": {n: u["odometry_lost"] for n, u in s["uavs"].items()},
        "odometry_received": {n: u["odometry_received"] for n, u in s["uavs"].items()},
        "setpoints_sent": {n: u["setpoints_sent"] for n, u in s["uavs"].items()},
        "link_events": s["links"],
        "sortie_failures": len(s["errors"]),
        "errors": s["errors"],
        "tip_p95_cm": tip_cm,
        "realtime_factor": round(s["realtime_factor"] or 0.0, 2),
        "wall_s": round(wall, 1),
        "run_dir": str(s.get("run_dir")) if keep is not None else None,
        "target_met": bool(s["completed"] and outside == 0 and tip_cm
                           and max(tip_cm.values()) <= 3.0
                           and (dep.get("coverage") or 0.0) >= 0.9),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="keep the run (and its log) here")
    print(json.dumps(main(ap.parse_args().out)))
