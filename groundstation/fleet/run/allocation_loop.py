"""The allocation loop: give chunks to ready UAVs, watch their tasks, start recovery of a failed
sortie, and stop when nothing can progress.

The loop wakes on a change or on a fixed grid of the vehicle clock, so that in strict lockstep
the allocation runs at the same vehicle times on any machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from ...errors import FleetError
from ..scheduling.allocation import UavState
from ..scheduling.policy import DISPATCH_PERIOD
from .runtime import (
    WALL_BOUND,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


async def _print_all(self: MissionRunner) -> None:
    impossible = self.allocator.impossible(u.record for u in self.uavs.values())
    if impossible:
        ids = ", ".join(str(j.chunk_id) for j in impossible)
        raise FleetError(f"no UAV of this fleet can carry chunk(s) {ids}")
    told_paused = False
    await self._fleet_settled()  # the first round, too, sees the fleet at one instant
    while not self.allocator.finished and not self._stop.is_set():
        self._refresh_records()
        self._maybe_replan()
        for a in self.allocator.assign([u.record for u in self.uavs.values()
                                        if not u.paused and not u.recall]):
            u = self.uavs[a.uav]
            homing = u.task if u.task is not None and not u.task.done() else None
            u.task = asyncio.create_task(self._sortie(u, a, homing), name=f"sortie-{u.name}")
        self._release_clocks()  # held since the connection (connect.py): the start is given
        self._park_idle_hoverers()
        self._service_idle_on_pads()
        busy = [u.task for u in self.uavs.values() if u.task and not u.task.done()]
        for u in self.uavs.values():
            if u.task is not None and u.task.done():
                done = u.task
                exc = done.exception()
                u.task = None
                if exc is not None and done.get_name().startswith("recover-"):
                    u.record.state = UavState.INACTIVE  # recovery itself failed: stop
                    self.errors.append(f"{u.name}: recovery failed: {exc}")
                elif exc is not None:  # recover in the background: others keep printing
                    u.record.state = UavState.RETURNING
                    self._start_recovery(u, exc)
        if not busy and not self.allocator.finished and self._stuck():
            if not any(u.paused and u.record.state is not UavState.INACTIVE
                       for u in self.uavs.values()):
                raise FleetError("no UAV can take the next chunk (battery or material too "
                                 "low and no service possible)")
            if not told_paused:  # the operator's pause: wait for their resume, not an error
                self._event("warning", "every UAV left in the print is paused: resume one "
                                       "to go on, or stop the run")
                told_paused = True
        else:
            told_paused = False
        self._changed.clear()
        await self._wait_changed(DISPATCH_PERIOD)
    for u in self.uavs.values():  # let sorties end their legs cleanly
        if u.task is not None:
            with contextlib.suppress(Exception):
                await u.task


def _release_clocks(self: MissionRunner) -> None:
    """Let the vehicle clock run on from the start (:meth:`Pilot.hold_clock_from`)."""
    for u in self.uavs.values():
        u.pilot.release_clock()


async def _wait_changed(self: MissionRunner, period: float) -> None:
    """Until something changed or the vehicle clock reaches its next multiple of ``period``
    s (:meth:`_clock_tick`); then until the whole fleet stands at one control instant
    (:meth:`_fleet_settled`), so the round that follows sees every UAV at the same time."""
    waits: list[asyncio.Future[object]] = [asyncio.ensure_future(self._changed.wait()),
                                           asyncio.ensure_future(self._clock_tick(period))]
    _, pending = await asyncio.wait(waits, timeout=WALL_BOUND,
                                    return_when=asyncio.FIRST_COMPLETED)
    for w in pending:
        w.cancel()
    await self._fleet_settled()


async def _clock_tick(self: MissionRunner, period: float, wall_max: float = WALL_BOUND
                      ) -> None:
    """Until the vehicle clock (the first UAV with odometry; the emulator's vehicles share
    one) reaches its next multiple of ``period`` s, at most ``wall_max`` s of wall time;
    ``period / speed`` of wall time before any odometry.

    Why a grid of vehicle time, not a wall-time poll scaled by the speed: in strict lockstep
    the decisions then come at the same vehicle times at any emulator speed and on any
    machine (a 0.2 s wall poll was 1 s of vehicle time at 5x and 4 s at 20x, and the quick
    demo's second chunk started 8 s later at 20x)."""
    clock = next((u for u in self.uavs.values()
                  if u.link.latest is not None and not u.link_lost), None)
    if clock is None:
        await asyncio.sleep(min(wall_max, period / self.speed))
        return
    tick = clock.pilot.control_instant((math.floor(self._t(clock) / period + 1e-6) + 1) * period)
    deadline = time.monotonic() + wall_max
    await clock.pilot.wait_until(tick, timeout=wall_max)
    await self._fleet_at(tick, deadline)


async def _pause(self: MissionRunner, u: UavRuntime, seconds: float) -> None:
    """A poll interval of ``seconds`` of ``u``'s clock (see :meth:`_clock_tick`), ended at a
    control instant the whole fleet has reached (:meth:`_fleet_at`)."""
    deadline = time.monotonic() + WALL_BOUND
    t = u.pilot.control_instant(self._t(u) + seconds)
    await u.pilot.wait_until(t, timeout=WALL_BOUND)
    await self._fleet_at(t, deadline)


FLEET_LAG = 0.2  # s of vehicle time behind the fleet's newest sample: a UAV not waited for
FLEET_POLL = 0.05  # s of wall time between two looks at who the fleet still waits for


def _fleet_clocks(self: MissionRunner) -> list[UavRuntime]:
    """The UAVs whose clocks run with the fleet's: odometry heard, link up, and not more
    than :data:`FLEET_LAG` behind the newest sample (one in a mocap dropout is not waited
    for)."""
    heard = {u.name: od.t for u in self.uavs.values()
             if (od := u.link.latest) is not None and not u.link_lost}
    if not heard:
        return []
    lead = max(heard.values())
    return [self.uavs[name] for name, t in heard.items() if t >= lead - FLEET_LAG]


async def _fleet_at(self: MissionRunner, t: float, deadline: float) -> None:
    """Until every UAV of :meth:`_fleet_clocks` has reached vehicle time ``t`` (at most until
    the wall-clock ``deadline``).

    Why: samples of different vehicles reach the ground station in an order the machine
    decides, so a decision taken when one vehicle's clock reached ``t`` could see another
    one sample earlier or later, and two runs of one mission could decide differently. In
    strict lockstep, with ``t`` a control instant, the emulator's shared clock cannot pass
    ``t`` before every vehicle's sample ``t`` is answered, so once the last one has arrived
    every UAV stands exactly at ``t``: one snapshot of the fleet, the same on any machine.
    Who is waited for is asked again every :data:`FLEET_POLL` of wall time, so a UAV whose
    odometry stops (a mocap dropout) drops out once it is :data:`FLEET_LAG` behind."""
    while True:
        behind = [u for u in self._fleet_clocks()
                  if (od := u.link.latest) is not None and od.t + 1e-9 < t]
        left = deadline - time.monotonic()
        if not behind or left <= 0.0:
            return
        await behind[0].pilot.wait_until(t, timeout=min(left, FLEET_POLL))


async def _fleet_settled(self: MissionRunner) -> None:
    """Until the fleet stands at the first control instant at or after its newest sample
    (:meth:`_fleet_at`): decisions woken by one UAV's event see the others at that time."""
    clocks = self._fleet_clocks()
    newest = [od.t for u in clocks if (od := u.link.latest) is not None]
    if newest:
        t = clocks[0].pilot.control_instant(max(newest))
        await self._fleet_at(t, time.monotonic() + WALL_BOUND)


def _stuck(self: MissionRunner) -> bool:
    return fleet_stuck([(u.record.state, u.paused) for u in self.uavs.values()])


def fleet_stuck(fleet: list[tuple[UavState, bool]]) -> bool:
    """Nothing can progress: every UAV, given as (state, paused), is out of the print or paused,
    and none is being serviced (a serviced UAV comes back)."""
    return all(state is UavState.INACTIVE or paused for state, paused in fleet) and not any(
        state is UavState.SERVICING for state, _ in fleet)


def measured_drain(air_s: float, used: float) -> float | None:
    """Battery drain (fraction per s) measured over ``air_s`` s in the air that used ``used`` of
    the pack; None until the measurement means something (a minute aloft, 1 % used)."""
    if air_s > 60.0 and used > 0.01:
        return used / air_s
    return None


def _refresh_records(self: MissionRunner) -> None:
    for u in self.uavs.values():
        st = u.link.status
        if np.isfinite(st.battery_fraction):
            u.record.battery_fraction = st.battery_fraction
        if np.isfinite(st.material_fraction):
            u.record.material_m3 = st.material_fraction * u.record.material_capacity_m3
        if (u.takeoff_t is not None and u.battery_at_takeoff is not None
                and u.link.latest is not None):
            drain = measured_drain(u.link.latest.t - u.takeoff_t,
                                   u.battery_at_takeoff - u.record.battery_fraction)
            if drain is not None:
                u.record.battery_drain_per_s = drain
        self._update_view(u)
