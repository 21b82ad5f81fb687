"""Events and the views the front ends poll: every event goes to the run log and the run state
alike, and each UAV's view is refreshed from its link, pilot and allocation record.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from ...run_state import layer_progress
from ..flight.deposition import MarkerStore
from ..flight.legs import ChunkPath
from .runtime import (
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def _t(self: MissionRunner, u: UavRuntime) -> float:
    return u.link.latest.t if u.link.latest is not None else 0.0


def _now(self: MissionRunner) -> float:
    return max((self._t(u) for u in self.uavs.values()), default=0.0)


def _chunk_event(self: MissionRunner, t: float, chunk: int, uav: str, event: str,
                 layer: int = -1) -> None:
    """A chunk lifecycle event, in the log and in the front ends' event list alike."""
    self.log.chunk_event(t, chunk, uav, event, layer)
    text = f"chunk {chunk}: {event} ({uav}" + (f", layer {layer})" if layer >= 0 else ")")
    self.state.add_event(t, "warning" if event == "interrupted" else "info", text)


def _event(self: MissionRunner, level: str, text: str) -> None:
    t = self._now()
    self.state.add_event(t, level, text)
    self.log.event(t, level, "runner", text)


def _on_markers(self: MissionRunner, uav: str, pts: np.ndarray) -> None:
    u = self.uavs.get(uav)
    chunk = u.pilot.print_chunk if u is not None else None
    off_before = self.deposit_check.total_off
    if self.deposit_check.check(chunk, pts) and off_before == 0:
        self._event("error", f"{uav}: markers laid off chunk {chunk} (more than "
                             f"{self.deposit_check.tolerance:.2f} m from its tip path)")
    self.deposited.add(pts)
    store = self._uav_deposits.get(uav)
    if store is None:
        store = self._uav_deposits[uav] = MarkerStore()
    store.add(pts)
    chunk = self.uavs[uav].record.current_chunk if uav in self.uavs else None
    self.chunk_deposits.setdefault(-1 if chunk is None else chunk, MarkerStore()).add(pts)
    self.state.markers += len(pts)
    t = self._now()
    if t - self._cloud_t >= self.mission.logging.snapshot_interval:
        self.log.cloud(t, self.deposited.points)
        self._cloud_t = t


def _update_view(self: MissionRunner, u: UavRuntime) -> None:
    v = self.state.uavs[u.name]
    st = u.link.status
    v.state = u.record.state.value
    v.mode, v.armed = st.flight_mode, st.armed
    v.battery, v.voltage, v.material = st.battery_fraction, st.battery_voltage, (
        u.record.material_m3 / max(u.record.material_capacity_m3, 1e-12))
    v.heartbeat_age = time.monotonic() - st.last_odometry_wall if st.odometry_count else float(
        "nan")
    v.link = "lost" if u.link_lost else "up"
    v.chunk = u.record.current_chunk
    v.layer = u.pilot.layer
    v.layers = self.chunks[v.chunk].layers if v.chunk in self.chunks else 0
    layers = self.chunk_layers.get(v.chunk) if v.chunk is not None else None
    v.progress = layer_progress(v.layer, layers, _within_layer(u, v.layer)) if layers else 0.0
    v.tracking_error = u.pilot.tracking_error
    if u.pilot.reference is not None:
        v.reference = _xyz(u.pilot.reference)
    v.paused = u.paused
    if u.pilot.stats.solve_times:
        v.solve_time_ms = 1e3 * float(np.median(u.pilot.stats.solve_times.recent(40)))
    if u.link.latest is not None:
        v.position = _xyz(u.link.latest.position)
    self.state.vehicle_time = self._now()
    # views, not copies: the console draws every marker so far at its own rate
    self.state.deposits = [(name, s.points) for name, s in self._uav_deposits.items()]


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    """A position as the views keep it: three plain floats (ENU, m)."""
    return float(p[0]), float(p[1]), float(p[2])


def _within_layer(u: UavRuntime, layer: int) -> float:
    """The fraction of ``layer``'s planned time the UAV's print leg has flown (0 off a print)."""
    leg, od = u.pilot.leg, u.link.latest
    if leg is None or leg.kind != "print" or leg.t0 is None or od is None \
            or not isinstance(leg.path, ChunkPath):
        return 0.0
    start, end = leg.path.layer_span(layer)
    return (od.t - leg.t0 - start) / (end - start) if end > start else 0.0
