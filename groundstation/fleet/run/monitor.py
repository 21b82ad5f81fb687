"""Link health and the geofence, watched all run long.

A link is declared lost after ``run.link_timeout`` of vehicle time without accepted odometry:
on the emulator's shared clock in strict lockstep (measured against the other vehicles), else
on the wall clock (with a floor for a sped-up emulator), where a stall of every emulated
vehicle at once is excused as the emulator starved, not every link lost. A UAV outside the
geofence box stops its leg and is recovered.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING

import numpy as np

from ..scheduling.allocation import UavState
from .runtime import (
    EMULATOR_STALL_MAX,
    MONITOR_PERIOD,
    REJECTIONS_LOGGED,
    GeofenceBreach,
    LinkLost,
    PreparedChunk,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def _geofence_box(self: MissionRunner, chunks: list[PreparedChunk]
                  ) -> tuple[np.ndarray, np.ndarray]:
    r = self.mission.run
    if r.geofence_min is not None:
        return np.asarray(r.geofence_min, float), np.asarray(r.geofence_max, float)
    pts = [np.asarray(u.base, float)[None, :] for u in self.mission.fleet.uavs]
    pts += [np.asarray(c.mesh_vertices, float) for c in chunks if len(c.mesh_vertices)]
    allp = np.vstack(pts)
    top = max((float(np.max(np.asarray(c.mesh_vertices)[:, 2])) for c in chunks
               if len(c.mesh_vertices)), default=0.0)
    # the highest transit altitude, with a body's height to spare
    ceiling = max(self._transit_altitude(len(self.mission.fleet.uavs) - 1),
                  max(top, self.structure_top) + self.mission.extruder.length) \
        + self.shape.body_radius
    lo = allp.min(axis=0) - r.geofence_margin
    hi = allp.max(axis=0) + r.geofence_margin
    lo[2] = float(allp[:, 2].min()) - 0.5
    hi[2] = max(hi[2], ceiling + r.geofence_margin)
    return lo, hi


async def _monitor(self: MissionRunner) -> None:
    """Link health and geofence, every ``MONITOR_PERIOD`` of wall time.

    A link is lost after ``run.link_timeout`` of vehicle time without odometry: in strict
    lockstep behind the other vehicles on the emulator's one clock (:func:`_behind_the_fleet`);
    otherwise, or when every vehicle is silent, on the wall clock (at least ``LINK_LOST_FLOOR``:
    a sped-up emulator pauses while it waits for our setpoints). A stall of this process is not
    blamed on the links: wall-clock silence is counted only from when this loop has been
    running smoothly again.
    """
    last = time.monotonic()
    smooth_since = last
    views_at = last
    while True:
        await asyncio.sleep(MONITOR_PERIOD)
        now = time.monotonic()
        if now - views_at >= 0.2:  # front ends poll these: keep them fresh all run long
            views_at = now
            for u in self.uavs.values():
                self._update_view(u)
        if now - last > 5 * MONITOR_PERIOD:
            smooth_since = now
        last = now
        silent_since = self._emulator_stall(now)
        shared_clock = self.mission.sitl.enabled and self.mission.sitl.lockstep
        for u in self.uavs.values():
            # the last *accepted* sample: a stream of implausible ones is no link
            rx = u.link.last_accepted_rx_wall
            if rx <= 0.0:
                continue
            behind = self._behind_the_fleet(u) if shared_clock else None
            if behind is not None and not silent_since:
                lost = behind > self.mission.run.link_timeout
            else:
                lost = now - max(rx, smooth_since, silent_since) > self.link_timeout_wall
            if not u.link_lost and lost:
                self._on_link_lost(u, now - rx)
            elif u.link_lost and rx > (u.lost_wall or 0.0):
                self._on_link_back(u, now)
            if not u.link_lost and u.airborne and not u.breach:
                self._check_geofence(u)


def _behind_the_fleet(self: MissionRunner, u: UavRuntime) -> float | None:
    """How far (s of vehicle time) ``u``'s newest accepted sample lies behind the newest of the
    other live links, or None without another live link.

    In strict lockstep one emulator clock drives every vehicle, and it cannot run ahead of the
    samples this ground station has answered. So a vehicle's silence is measured on that clock
    (``run.link_timeout`` of it, exactly, at any speed and load) instead of guessed from the
    wall clock: a starved ground station stops the clock with it and loses no link, and a
    short drop on a sped-up emulator is still seen (before, an 8 s drop at 10x lasted 0.8 s of
    wall time, at the wall-time floor, and went unnoticed on a busy machine)."""
    others = [o.link.latest.t for o in self.uavs.values()
              if o is not u and not o.link_lost and o.link.latest is not None]
    return behind_the_clock(self._t(u), others)


def behind_the_clock(t_uav: float, t_others: list[float]) -> float | None:
    """``t_uav``'s lag behind the newest of ``t_others`` (s), None when there are none."""
    return max(t_others) - t_uav if t_others else None


def _emulator_stall(self: MissionRunner, now: float) -> float:
    """Strict lockstep with the emulator: every vehicle silent at once is the emulator's
    process starved on a loaded machine (its clock, and so its vehicles, stand still), not
    every link lost; such silence is excused for ``EMULATOR_STALL_MAX`` of wall time.
    Returns the wall time silence is counted from (0: no excuse)."""
    s = self.mission.sitl
    if not (s.enabled and s.lockstep) or len(self.uavs) < 2:
        return 0.0
    rx = [max(u.link.last_rx_wall, u.link.status.last_odometry_wall)
          for u in self.uavs.values() if not u.link_lost]
    return stall_excused_from(now, rx, self.link_timeout_wall)


def stall_excused_from(now: float, heard: list[float], timeout_wall: float) -> float:
    """Wall time from which the silence of links is counted, given when each link still up was
    last heard (wall clock): 0 (no excuse) unless at least two are and all have been silent
    longer than the timeout; then up to ``EMULATOR_STALL_MAX`` after the last one was heard."""
    if len(heard) < 2 or now - max(heard) <= timeout_wall:
        return 0.0
    return min(now, max(heard) + EMULATOR_STALL_MAX)


def _on_link_lost(self: MissionRunner, u: UavRuntime, silent: float) -> None:
    u.link_lost, u.lost_wall, u.lost_t = True, time.monotonic(), self._t(u)
    u.link.status.extruder_on = None  # unknown until it reports again
    self.link_events.append({"uav": u.name, "event": "lost", "t": self._t(u),
                             "silent_wall_s": round(silent, 3)})
    self._event("error", f"{u.name}: LINK LOST (no telemetry for {silent:.2f} s of wall "
                         "time); extruder state unknown, its failsafe holds and lands it")
    u.pilot.log_status()
    reason = "link lost"
    if u.task is not None and not u.task.done():
        if not u.pilot.abort_leg(reason, LinkLost) and u.record.state is UavState.IDLE:
            u.parked_lost = True
    elif u.airborne:
        self._start_recovery(u, LinkLost(f"{u.name}: {reason}"))
    else:
        u.parked_lost = True
    if u.parked_lost:
        u.record.state = UavState.INACTIVE
    self._changed.set()


def _on_odometry_rejected(self: MissionRunner, name: str, reason: str, detail: str,
                          count: int) -> None:
    """An implausible odometry sample (odometry_gate): in the log, the first few in full,
    then one line per hundred so that a flood cannot flood the log too."""
    if count <= REJECTIONS_LOGGED or count % 100 == 0:
        more = "" if count <= REJECTIONS_LOGGED else f" ({count} rejected so far)"
        self._event("warning", f"{name}: odometry sample REJECTED ({reason}): {detail}; "
                               f"the last believable state is kept{more}")


def _on_link_back(self: MissionRunner, u: UavRuntime, now: float) -> None:
    lost_for = now - (u.lost_wall or now)
    silent = self._t(u) - u.lost_t  # vehicle time between the last sample and this one
    u.link_lost = False
    self.link_events.append({"uav": u.name, "event": "recovered", "t": self._t(u),
                             "declared_lost_wall_s": round(lost_for, 3),
                             "silent_vehicle_s": round(silent, 2)})
    self._event("info", f"{u.name}: link back after {silent:.1f} s of vehicle time "
                        "without telemetry; re-synchronising")
    if u.parked_lost:
        u.parked_lost = False
        if u.task is None or u.task.done():
            u.record.state = UavState.IDLE
    self._changed.set()


def _check_geofence(self: MissionRunner, u: UavRuntime) -> None:
    p = u.link.latest.position if u.link.latest is not None else None
    lo, hi = self.geofence
    if p is None or (np.all(p >= lo) and np.all(p <= hi)):
        return
    u.breach = True
    where = ", ".join(f"{x:.2f}" for x in p)
    self._event("error", f"{u.name}: GEOFENCE breach at ({where}) m: hold, then return "
                         "to base")
    reason = "left the geofence"
    if not u.pilot.abort_leg(reason, GeofenceBreach) and (u.task is None or u.task.done()):
        self._start_recovery(u, GeofenceBreach(f"{u.name}: {reason}"))
