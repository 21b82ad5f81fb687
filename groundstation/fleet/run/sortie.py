"""One sortie: a UAV flies to its chunk, prints it (from the layer it was handed at) and comes back.

The print stops at the end of a layer when the operator stops or recalls it or its battery runs
low; what it did not print goes back to the allocator from the next layer.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

import numpy as np

from ..flight.legs import ChunkPath, Leg, PolylinePath, ReferencePath
from ..scheduling.allocation import Assignment, UavState
from .runtime import (
    UavRuntime,
)

REJOIN_POLL = 1.0  # s of vehicle time between two rejoin checks of a printer waiting aside

if TYPE_CHECKING:
    from .runner import MissionRunner


async def _sortie(self: MissionRunner, u: UavRuntime, a: Assignment,
                  homing: asyncio.Task | None = None) -> None:
    """Fly ``a``: out to the chunk, print it, then home. ``homing``: the task of the UAV's
    previous sortie, still on its way home; it is called away (the way home ends where the
    UAV is) and this sortie flies out from there, as the forecast's UAV sent straight on."""
    chunk = self.chunks[a.chunk_id]
    view = self.state.chunks[a.chunk_id]
    u.idle_since = None
    t = self._t(u)
    self._chunk_event(t, a.chunk_id, u.name, "assigned", a.start_layer)
    view.status, view.uav = "printing", u.name
    if homing is not None:
        u.called_away.set()
        await homing  # its failure (a lost link on the way) is this sortie's
    u.pilot.layer = -1  # no layer of this chunk printed yet
    resume = a.start_layer > 0  # world layer index where a hand-over resumes
    path = chunk.path.from_layer(a.start_layer) if resume else chunk.path
    await self._ensure_airborne(u)
    start = np.asarray(path.sample(np.array([0.0]))[0][0])
    await u.pilot.fly(Leg("transit", self._transit(u, start), chunk_id=a.chunk_id))
    t = self._t(u)
    if view.start is None:
        view.start = t
    self._chunk_event(t, a.chunk_id, u.name, "started", a.start_layer)
    rec = self.chunk_records.setdefault(a.chunk_id, {"chunk": a.chunk_id, "sorties": []})
    # layers are world-grid indices: [start_layer, end_layer) is what this sortie printed
    sortie = {"uav": u.name, "start": t, "start_layer": path.layers()[0]}
    rec["sorties"].append(sortie)
    u.pilot.layer = -1
    leg: Leg | None = Leg("print", path, chunk_id=a.chunk_id, settle_timeout=2.0)
    while leg is not None:
        printed = await self._print_leg(u, a, path, leg)
        leg = None
        if printed.suspended_at is not None:  # stepped aside: up, back, and on from there
            leg = await self._step_aside(u, a, path, printed)
    leg = printed
    t = self._t(u)
    sortie["end"] = t
    if leg.meta.get("safety_abort"):
        sortie["safety_abort"] = True
        self.errors.append(f"{u.name}: chunk {a.chunk_id} stopped by the safety monitor at "
                           f"layer {leg.interrupted_at_layer}")
    if leg.interrupted_at_layer is not None:
        next_layer = leg.interrupted_at_layer
        sortie["end_layer"] = next_layer
        self._hand_back(chunk, next_layer)
        view.status, view.uav = "interrupted", None
        self._chunk_event(t, a.chunk_id, u.name, "interrupted", next_layer)
    else:
        sortie["end_layer"] = chunk.path.layers()[-1] + 1
        self.allocator.complete(a.chunk_id)
        view.status, view.end = "done", t
        self._chunk_event(t, a.chunk_id, u.name, "done")
    u.record.current_chunk = None
    # done as planned: free for the next chunk on its way home (the forecast's rule: a UAV
    # may be sent straight on from there, :func:`parking._fly_home`); otherwise it comes home
    free = (leg.interrupted_at_layer is None and not leg.meta.get("safety_abort")
            and self._stop_reason(u) is None)
    u.record.state = UavState.IDLE if free else UavState.RETURNING
    if free:
        self._changed.set()
    await self._after_sortie(u)
    self._changed.set()


async def _print_leg(self: MissionRunner, u: UavRuntime, a: Assignment, path: ChunkPath,
                     leg: Leg) -> Leg:
    """Fly one print leg of the sortie until it ends: done, stopped at the end of a layer
    (stop, recall, battery low), aborted, or suspended for the live rule's step aside."""
    view = self.state.chunks[a.chunk_id]
    u.step_aside = False
    fly = asyncio.create_task(u.pilot.fly(leg))
    while not fly.done():
        await asyncio.wait({fly}, timeout=0.1)
        if leg.t0 is not None:
            layer = path.layer_at(u.odometry.t - leg.t0)
            view.layer = layer
        if self._estop:
            u.pilot.abort_leg("emergency stop")
            break
        if u.step_aside and not fly.done() and u.pilot.suspend_leg():
            break
        why = self._stop_reason(u)
        if why is not None:
            if not leg.stop_at_layer_end:
                self._event("warning", f"{u.name}: {why}, chunk {a.chunk_id} stops at "
                                       "the end of the current layer")
            leg.stop_at_layer_end = True
    u.step_aside = False
    return await fly


def _stop_reason(self: MissionRunner, u: UavRuntime) -> str | None:
    """Why ``u`` should stop printing at the end of its layer ("stop", "recalled", "battery
    low"), or None."""
    if self._stop.is_set():
        return "stop"
    if u.recall:
        return "recalled"
    return "battery low" if self._battery_low(u) else None


async def _step_aside(self: MissionRunner, u: UavRuntime, a: Assignment, path: ChunkPath,
                      leg: Leg) -> Leg | None:
    """The live rule's step aside (:meth:`FleetPolicy.step_aside`): the blocked printer
    climbs straight up to its own altitude, extruder off, crosses to above its own pad (out
    of every neighbour's way), waits there until the rest of its sortie clears the others'
    (:meth:`FleetPolicy.rejoin_clear`), comes back down to ``RUN_UP`` s before where it
    stopped and the print goes on (the run-up retraces what is printed, extruder off).
    Returns the leg that goes on, or None when the sortie ends instead (stop, recall or
    battery low while aside: the chunk goes back from the layer in progress, which is
    printed again from its start, as after a safety abort)."""
    at = float(leg.suspended_at or 0.0)
    layer = path.layer_at(at)
    t = self._t(u)
    self._chunk_event(t, a.chunk_id, u.name, "stepped aside", layer)
    record = {"uav": u.name, "chunk": a.chunk_id, "t": round(t, 2), "layer": layer,
              "stalled_s": round(u.pilot.stalled_s, 1)}
    self.step_asides.append(record)
    *ways, resume_s = self.policy.way_aside(u.odometry.position, path, at,
                                            self._transit_altitude(u), u.base)
    transit = self.policy.transit
    up, back = (PolylinePath(points, transit.speed, transit.accel) for points in ways)
    end = np.asarray(path.sample(np.array([path.duration]))[0][0])
    rest: list[tuple[ReferencePath, float, float]] = [
        (back, 0.0, back.duration), (path, resume_s, path.duration), *self._home_piece(u, end)]
    for way, way_path in (("up", up), ("back", back)):
        if way == "back":
            record["waited_s"] = round(await self._wait_to_rejoin(u, leg, rest), 1)
        if self._stop_reason(u) is not None or leg.stop_at_layer_end:
            leg.interrupted_at_layer = layer
            return None
        await u.pilot.fly(Leg("transit", way_path, chunk_id=a.chunk_id, meta={"aside": way}))
    self._chunk_event(self._t(u), a.chunk_id, u.name, "resumed", layer)
    return Leg("print", path, chunk_id=a.chunk_id, settle_timeout=2.0, start_s=resume_s,
               extrude_from=at)


async def _wait_to_rejoin(self: MissionRunner, u: UavRuntime, leg: Leg,
                          rest: list[tuple[ReferencePath, float, float]]) -> float:
    """Hover over the pad until the rest of the sortie clears the others' (vehicle s waited);
    a stop, a recall or a low battery ends the wait, and the caller ends the sortie."""
    t0 = self._t(u)
    u.rejoin_wait = (t0, u.name)
    try:
        while not self._rejoin_clear(u, rest):
            if self._stop_reason(u) is not None or leg.stop_at_layer_end:
                break
            await self._pause(u, REJOIN_POLL)
    finally:
        u.rejoin_wait = None
    return self._t(u) - t0
