"""Numbers a run report needs, computed from a :class:`ReplayModel` (no plotting here).

Tracking error is measured where the paper measures it: while extruding, between the reference
and the measured position interpolated at the reference's time, per axis, for the UAV body and
for the extruder tip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fleet.flight.tracking import axis_summary
from ..recording.replay import ReplayModel


@dataclass
class Tracking:
    """Signed per-axis errors (measured - reference) while extruding, (n, 3) each."""

    body: np.ndarray
    tip: np.ndarray

    @staticmethod
    def summary_of(err: np.ndarray) -> dict[str, dict[str, float]]:
        """Per-axis statistics, computed as the run's summary computes them."""
        return axis_summary(err)


def tracking(model: ReplayModel, uav: str | None = None) -> Tracking:
    """Errors of one UAV (or of all UAVs) over every extruding reference sample."""
    body, tip = [], []
    for name, track in model.uavs.items():
        if uav is not None and name != uav:
            continue
        sel = track.ref_extrude
        if not sel.any() or not len(track.state_t):
            continue
        t = track.ref_t[sel]
        body.append(track.measured_at(t) - track.ref_position[sel])
        tip.append(track.measured_tip_at(t) - track.ref_tip[sel])
    empty = np.zeros((0, 3))
    return Tracking(np.vstack(body) if body else empty, np.vstack(tip) if tip else empty)


@dataclass
class ChunkRecord:
    """One chunk's story in the log."""

    chunk: int
    order: int
    status: str
    uavs: list[str]
    start: float | None
    end: float | None
    markers: int


def chunk_records(model: ReplayModel) -> list[ChunkRecord]:
    """Every chunk in print order with who printed it, when, and how many markers it got."""
    final = model.state_at(model.t_end).chunks
    rows = []
    for cid, info in model.chunks.items():
        events = [e for e in model.lifecycle if e.chunk == cid]
        uavs = list(dict.fromkeys(e.uav for e in events if e.event == "started"))
        view = final.get(cid)
        rows.append(ChunkRecord(cid, info.order, view.status if view else "pending", uavs,
                                view.start if view else None, view.end if view else None,
                                int(np.count_nonzero(model.marker_chunk == cid))))
    return sorted(rows, key=lambda r: r.order)


def completion_order(model: ReplayModel) -> list[int]:
    """Chunks in the order they were finished (then the unfinished ones by plan order)."""
    done = [e.chunk for e in model.lifecycle if e.event == "done"]
    rest = [c for c in model.chunks if c not in done]
    return list(dict.fromkeys(done)) + rest


def solve_times(model: ReplayModel) -> dict[str, np.ndarray]:
    """NMPC solve times (s) per UAV."""
    return {n: t.solve_time[np.isfinite(t.solve_time)] for n, t in model.uavs.items()}


def default_window(model: ReplayModel, length: float = 90.0) -> tuple[float, float]:
    """A Fig. 5 window: ``length`` seconds from the first chunk start (the paper shows 89 s)."""
    starts = model.chunk_starts()
    t0 = starts[0][0] if starts else model.t_start
    return t0, min(model.t_end, t0 + length)


def busiest_uav(model: ReplayModel, t0: float, t1: float) -> str | None:
    """The UAV with the most extruding samples between ``t0`` and ``t1``."""
    best, count = None, -1
    for name, track in model.uavs.items():
        n = int(np.count_nonzero(track.ref_extrude & (track.ref_t >= t0) & (track.ref_t <= t1)))
        if n > count:
            best, count = name, n
    return best
