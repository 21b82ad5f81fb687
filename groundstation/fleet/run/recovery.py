"""Failure recovery and hand-back: a sortie that broke takes its UAV out, gives its chunk back from
the layer in progress, and brings the vehicle down safely.

A lost link keeps the chunk for that UAV for ``run.handover_after`` of vehicle time, counted on
the clock of the UAVs still heard; a healthy UAV that is down and disarmed again may fly again.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import TYPE_CHECKING

from ...errors import FleetError
from ..scheduling.allocation import UavState
from .runtime import (
    MAX_SORTIE_FAILURES,
    GeofenceBreach,
    LinkLost,
    PreparedChunk,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def may_fly_again(armed: bool, link_lost: bool, breached: bool, failures: int) -> bool:
    """Whether a UAV whose sortie failed goes back into the print (after service): only when it
    is down and disarmed with its link up, did not leave the geofence (not a glitch) and has
    failed fewer than ``MAX_SORTIE_FAILURES`` times."""
    return not (armed or link_lost or breached or failures >= MAX_SORTIE_FAILURES)


def resumes_at_layer_in_progress(layer: int, layers: list[int], next_layer: int) -> bool:
    """A failed sortie's chunk resumes at the layer in progress only if that is one of the
    chunk's layers (the pilot's layer is -1 until the print leg starts) and past where this
    sortie began; otherwise it resumes where the sortie was given it."""
    return layer in layers and layer > max(next_layer, layers[0])


def _hand_back(self: MissionRunner, chunk: PreparedChunk, next_layer: int) -> None:
    """Return the rest of ``chunk`` (layers from ``next_layer`` on) to the allocator."""
    layers = chunk.path.layers()
    remaining = sum(1 for k in layers if k >= next_layer)
    self.allocator.interrupt(chunk.chunk_id, next_layer,
                             chunk.material_m3 * remaining / max(1, len(layers)),
                             chunk.path.from_layer(next_layer).duration)


async def _sortie_failed(self: MissionRunner, u: UavRuntime, exc: BaseException) -> None:
    """A sortie broke (vehicle left offboard, command refused, link lost, geofence): take
    the UAV out, give its chunk back from the layer it was on, and bring the vehicle down
    safely. A lost link keeps the chunk for this UAV for ``run.handover_after``; a healthy
    UAV that is down and disarmed again may fly again."""
    message = exc.message if isinstance(exc, FleetError) else f"{type(exc).__name__}: {exc}"
    self.errors.append(message)
    self._event("error", f"{u.name} out of the print: {message}")
    lost = isinstance(exc, LinkLost)
    if lost:
        await u.pilot.halt()  # commands cannot reach it: its own failsafe holds and lands
    held = self._give_back(u, hold=lost)
    u.failures += 1
    if lost:
        await self._await_link(u, held)
    if isinstance(exc, GeofenceBreach) and u.link_lost is False:
        with contextlib.suppress(Exception):
            await u.pilot.stop()
            await u.link.hold()
            self._event("warning", f"{u.name}: holding after the geofence breach, then "
                                   "returning to its base")
            await self._sleep_vehicle(u, 2.0)
            await u.link.return_to_launch()
    elif not u.link_lost:
        with contextlib.suppress(Exception):
            await u.pilot.stop()
            if u.link.status.armed:
                await u.link.land()
    # the vehicle lands by itself (its failsafe, its Return) or on our command; once it is
    # down and disarmed it may fly again: a glitch must not take a healthy UAV out
    deadline = time.monotonic() + 60.0 + 120.0 / self.speed
    while (u.link.status.armed or u.link_lost) and time.monotonic() < deadline \
            and not self._stop.is_set():
        await asyncio.sleep(0.1)
    u.airborne = False
    u.breach = False
    if not may_fly_again(u.link.status.armed, u.link_lost, isinstance(exc, GeofenceBreach),
                         u.failures):
        u.record.state = UavState.INACTIVE
        self._event("error", f"{u.name}: out of the print after {u.failures} failure(s)")
    else:
        u.record.state = UavState.SERVICING
        self._changed.set()
        await self._service(u)
    self._changed.set()


def _start_recovery(self: MissionRunner, u: UavRuntime, exc: BaseException) -> None:
    """Bring ``u`` out of the print in the background (a task named ``recover-...``: if the
    recovery itself fails, the allocation loop takes the UAV out for good)."""
    u.task = asyncio.create_task(self._sortie_failed(u, exc), name=f"recover-{u.name}")


def _give_back(self: MissionRunner, u: UavRuntime, hold: bool = False) -> int | None:
    """Hand the UAV's unfinished chunk back at the layer in progress; with ``hold`` it stays
    reserved for this UAV (returned id) until :meth:`_release` gives it to the fleet."""
    chunk_id = u.record.current_chunk
    u.record.current_chunk = None
    if chunk_id is None:
        return None
    job = self.allocator.jobs[chunk_id]
    if job.done:
        return None
    layer = u.pilot.layer
    chunk = self.chunks[chunk_id]
    if resumes_at_layer_in_progress(layer, chunk.path.layers(), job.next_layer):
        self._hand_back(chunk, layer)
    else:
        job.assigned_to = None
        layer = job.next_layer
    view = self.state.chunks[chunk_id]
    view.status, view.uav = "interrupted", None
    self._chunk_event(self._t(u), chunk_id, u.name, "interrupted", layer)
    sorties = self.chunk_records.get(chunk_id, {}).get("sorties", [])
    if sorties and sorties[-1]["uav"] == u.name and "end" not in sorties[-1]:
        sorties[-1].update(end=self._t(u), end_layer=layer, failed=True)
    if not hold:
        return None
    job.assigned_to = u.name
    self._event("warning", f"chunk {chunk_id} paused at layer {layer}, kept for {u.name} "
                           f"for {self.mission.run.handover_after:g} s")
    return chunk_id


def _release(self: MissionRunner, chunk_id: int, why: str) -> None:
    job = self.allocator.jobs[chunk_id]
    if not job.done:
        job.assigned_to = None
        self._event("info", f"chunk {chunk_id}: {why}; it resumes at layer "
                            f"{job.next_layer} with the next UAV ready")
    self._changed.set()


async def _await_link(self: MissionRunner, u: UavRuntime, held: int | None) -> None:
    """Wait for a lost link to come back; the held chunk goes to the fleet after
    ``handover_after`` (vehicle time) or as soon as the link is back."""
    u.record.state = UavState.INACTIVE
    since, since_wall = self._fleet_clock(exclude=u), time.monotonic()
    while u.link_lost and not self._stop.is_set():
        now = self._fleet_clock(exclude=u)
        lost_for = (now - since if now is not None and since is not None
                    else (time.monotonic() - since_wall) * self.speed)
        if held is not None and lost_for >= self.mission.run.handover_after:
            self._release(held, f"{u.name} still lost after "
                                f"{self.mission.run.handover_after:g} s, handed over")
            held = None
        await asyncio.sleep(0.05)
    if held is not None:
        self._release(held, f"{u.name} is back")
    # re-synchronise: wait until its mode, arming and extruder state have been reported
    await self._sleep_vehicle(u, 1.5)


def _fleet_clock(self: MissionRunner, exclude: UavRuntime | None = None) -> float | None:
    """Vehicle time (s) as the UAVs still heard report it; None when none is heard (the
    caller then falls back on wall time scaled by the emulator's speed)."""
    heard = [self._t(x) for x in self.uavs.values() if x is not exclude and not x.link_lost
             and x.link.latest is not None]
    return max(heard) if heard else None


async def _sleep_vehicle(self: MissionRunner, u: UavRuntime, seconds: float) -> None:
    """Sleep ``seconds`` of the vehicle's clock (bounded in wall time)."""
    start, wall = self._t(u), time.monotonic()
    while self._t(u) - start < seconds and time.monotonic() - wall < seconds + 1.0:
        await asyncio.sleep(0.02)
