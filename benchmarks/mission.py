"""Benchmark the whole run: controllers, links, logging and the emulator together.

``python benchmarks/mission.py [MISSION]`` (default: missions/quick_demo.toml; the paper mission
is missions/paper_rectangle.toml, about 45 simulated minutes) flies the mission with its default
disturbances and prints one JSON line: completion, extruder-tip and body p95 error per axis,
the deposition score (coverage of the G-code beads, overspray, markers outside their chunk; see
groundstation/reporting/deposition_score.py), the real-time factor reached, odometry samples
lost, setpoints sent and logged, watchdog trips,
NMPC solve times, how long the emulator's lockstep clock waited for the controllers, wall time.
Targets (issue 17): tip p95 at most 2 cm per axis, coverage at least 0.95, no marker outside its
chunk.
"""

from __future__ import annotations

import asyncio
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0] = str(ROOT)  # never let this folder shadow a standard module

from groundstation.mission import load_mission  # noqa: E402
from groundstation.session import RunSession  # noqa: E402


def main(mission_path: str) -> dict:
    sys.setswitchinterval(0.0001)
    mission = load_mission(mission_path)
    with tempfile.TemporaryDirectory() as out:
        session = RunSession(mission, out_root=Path(out))
        s = asyncio.run(session.run())
        sitl_log = Path(s["run_dir"]) / "sitl.log"
        lines = sitl_log.read_text().splitlines() if sitl_log.is_file() else []
        lockstep = next((ln for ln in reversed(lines) if "lockstep" in ln), "")
    tip, body = s["tracking"]["extruder_tip"], s["tracking"]["uav"]
    dep = s.get("deposition") or {}
    tip_cm = {a: round(100 * tip[a]["p95"], 2) for a in tip}
    return {
        "benchmark": "mission",
        "mission": mission.name,
        "completed": s["completed"],
        "chunks": f"{s['chunks_done']}/{s['chunks_total']}",
        "tip_p95_cm": tip_cm,
        "coverage": dep.get("coverage"),
        "overspray": dep.get("overspray"),
        "markers_outside_chunk": dep.get("markers_outside_chunk"),
        "marker_deviation_p95_cm": _cm(dep.get("marker_deviation_m", {}).get("p95")),
        "coverage_per_chunk": {c: v["coverage"] for c, v in dep.get("chunks", {}).items()},
        "uav_p95_cm": {a: round(100 * body[a]["p95"], 2) for a in body},
        "realtime_factor": round(s["realtime_factor"] or 0.0, 2),
        "speed_requested": mission.sitl.speed,
        "odometry_lost": sum(u["odometry_lost"] for u in s["uavs"].values()),
        "odometry_received": sum(u["odometry_received"] for u in s["uavs"].values()),
        "nmpc_median_ms": round(1e3 * s["nmpc_solve_time_s"]["median"], 3),
        "nmpc_p95_ms": round(1e3 * s["nmpc_solve_time_s"]["p95"], 3),
        "markers": s["markers"],
        "vehicle_time_s": round(s["vehicle_time_s"], 1),
        "wall_time_s": round(s["wall_time_s"], 1),
        "setpoints_sent": sum(u["setpoints_sent"] for u in s["uavs"].values()),
        "setpoints_logged": sum(u["setpoints_logged"] for u in s["uavs"].values()),
        "watchdog_trips": sum(u["watchdog_trips"] for u in s["uavs"].values()),
        "emulator": lockstep,
        "errors": s["errors"],
        "target_met": bool(s["completed"] and tip_cm and max(tip_cm.values()) <= 2.0
                           and (dep.get("coverage") or 0.0) >= 0.95
                           and dep.get("markers_outside_chunk") == 0),
    }


def _cm(x: float | None) -> float | None:
    return None if x is None else round(100 * x, 2)


if __name__ == "__main__":
    default = str(ROOT / "missions" / "quick_demo.toml")
    print(json.dumps(main(sys.argv[1] if len(sys.argv) > 1 else default)))
