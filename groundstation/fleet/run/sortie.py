"""One sortie: a UAV flies to its chunk, prints it (from the layer it was handed at) and comes back.

The print stops at the end of a layer when the operator stops or recalls it or its battery runs
low; what it did not print goes back to the allocator from the next layer.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

import numpy as np

from ..flight.legs import Leg
from ..scheduling.allocation import Assignment, UavState
from .runtime import (
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


async def _sortie(self: MissionRunner, u: UavRuntime, a: Assignment) -> None:
    chunk = self.chunks[a.chunk_id]
    view = self.state.chunks[a.chunk_id]
    u.idle_since = None
    t = self._t(u)
    self._chunk_event(t, a.chunk_id, u.name, "assigned", a.start_layer)
    view.status, view.uav = "printing", u.name
    u.pilot.layer = -1  # no layer of this chunk printed yet
    resume = a.start_layer > 0  # world layer index where a hand-over resumes
    path = chunk.path.from_layer(a.start_layer) if resume else chunk.path
    await self._ensure_airborne(u)
    start = np.asarray(path.sample(np.array([0.0]))[0][0])
    await u.pilot.fly(Leg("transit", self._transit(u, start)))
    t = self._t(u)
    if view.start is None:
        view.start = t
    self._chunk_event(t, a.chunk_id, u.name, "started", a.start_layer)
    rec = self.chunk_records.setdefault(a.chunk_id, {"chunk": a.chunk_id, "sorties": []})
    # layers are world-grid indices: [start_layer, end_layer) is what this sortie printed
    sortie = {"uav": u.name, "start": t, "start_layer": path.layers()[0]}
    rec["sorties"].append(sortie)
    u.pilot.layer = -1
    leg = Leg("print", path, chunk_id=a.chunk_id, settle_timeout=2.0)
    fly = asyncio.create_task(u.pilot.fly(leg))
    while not fly.done():
        await asyncio.wait({fly}, timeout=0.1)
        if leg.t0 is not None:
            layer = path.layer_at(u.odometry.t - leg.t0)
            view.layer = layer
        if self._estop:
            u.pilot.abort_leg("emergency stop")
            break
        if self._stop.is_set() or u.recall or self._battery_low(u):
            if not leg.stop_at_layer_end:
                why = ("stop" if self._stop.is_set() else
                       "recalled" if u.recall else "battery low")
                self._event("warning", f"{u.name}: {why}, chunk {a.chunk_id} stops at "
                                       "the end of the current layer")
            leg.stop_at_layer_end = True
    await fly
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
    u.record.state = UavState.RETURNING
    u.record.current_chunk = None
    await self._after_sortie(u)
    self._changed.set()
