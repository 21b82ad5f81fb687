"""The run's summary (summary.json): outcome, chunks and their sorties, tracking, solver times,
markers on and off their chunk, link events and separation.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .outcome import outcome

if TYPE_CHECKING:
    from .runner import MissionRunner


def summary(self: MissionRunner) -> dict:
    """The run's metrics (summary.json)."""
    from ..flight.tracking import AxisErrors, SolveTimes

    body, tip = AxisErrors(), AxisErrors()
    solve = SolveTimes()
    per_uav = {}
    for u in self.uavs.values():
        s = u.pilot.stats
        body.merge(s.body_errors)
        tip.merge(s.tip_errors)
        solve.merge(s.solve_times)
        per_uav[u.name] = {
            "odometry_received": s.odometry_received, "odometry_lost": s.odometry_gaps,
            "odometry_reordered": s.odometry_reordered,
            "odometry_rejected": u.link.odometry_rejected,
            "odometry_rejected_by_reason": dict(u.link.gate.counters.by_reason),
            "setpoints_sent": u.link.setpoints_sent, "setpoints_logged": s.setpoints_logged,
            "control_steps": s.control_steps, "solver_failures": s.solver_failures,
            "markers": s.markers, "watchdog_trips": s.watchdog_trips,
            "safety_events": s.safety_events,
            "safety_extruder_off": s.safety_extruder_off,
            "controller_latency_s": _percentiles(s.latencies),
            "deconfliction_hold_s": round(u.pilot.hold_time, 2),
            "body_error": s.body_errors.summary(), "tip_error": s.tip_errors.summary(),
        }
    chunks = []
    for cid, view in sorted(self.state.chunks.items(), key=lambda kv: kv[1].order):
        rec = self.chunk_records.get(cid, {"sorties": []})
        chunks.append({"chunk": cid, "order": view.order, "status": view.status,
                       "start": view.start, "end": view.end, "layers": view.layers,
                       "uav": [s["uav"] for s in rec["sorties"]],
                       "sorties": rec["sorties"]})
    starts = [c["start"] for c in chunks if c["start"] is not None]
    ends = [c["end"] for c in chunks if c["end"] is not None]
    wall = time.monotonic() - self._wall_start
    sim = self._now()
    # the outcome tells the truth: material off its chunk is an error of the print, and a
    # print with material where the structure is not was not completed
    errors = list(self.errors) + self.deposit_check.errors()
    for u in self.uavs.values():  # the monitor acting is a print defect, not a footnote
        if u.pilot.stats.safety_events:
            errors.append(f"{u.name}: the safety monitor held or ended a sortie "
                          f"{u.pilot.stats.safety_events} time(s) (see the event log)")
    completed = self.allocator.finished and self.deposit_check.total_off == 0
    return {
        "mission": self.mission.name,
        "outcome": outcome(self.allocator.finished, errors),
        "completed": completed,
        "chunks_done": self.state.chunks_done, "chunks_total": len(self.state.chunks),
        "errors": errors,
        "makespan_s": (max(ends) - min(starts)) if ends and starts else None,
        "vehicle_time_s": sim, "wall_time_s": wall,
        "realtime_factor": sim / wall if wall > 0 else None,
        "chunks": chunks,
        "tracking": {"uav": body.summary(), "extruder_tip": tip.summary()},
        "nmpc_solve_time_s": {"median": solve.median(), "p95": solve.percentile(95.0),
                              "max": solve.maximum(), "count": len(solve)},
        "markers": self.state.markers,
        "markers_off_chunk": self.deposit_check.summary(),
        "links": list(self.link_events),
        "replans": list(self.replans),
        "min_separation_m": (None if not np.isfinite(self.min_separation)
                             else round(self.min_separation, 3)),
        "separation_m": self.mission.run.separation,
        "deconfliction_holds": self.deconflict_holds,
        "step_asides": list(self.step_asides),
        "resumed_from": None if self.resume_point is None else {
            "run_dir": str(self.resume_point.source),
            "done_before": sorted(self.resume_point.done),
            "continued_at_layer": {str(k): v
                                   for k, v in self.resume_point.next_layer.items()},
            "log": self.resume_point.log_note},
        "uavs": per_uav,
    }


def _percentiles(values: list[float]) -> dict:
    """p50 / p99 / max of controller latencies (odometry received -> setpoint sent), s."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "count": 0}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "count": int(a.size)}


def write_summary(summary: dict, run_dir: Path) -> Path:
    path = Path(run_dir) / "summary.json"
    path.write_text(json.dumps(summary, indent=2, default=float))
    return path
