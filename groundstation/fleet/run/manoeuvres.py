"""The flight primitives of a sortie: the UAV's transit altitude and corridor, take-off, landing,
and everyone home at the end of the run.

Corridor geometry comes from the fleet policy, so the forecast flies the same transits.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import TYPE_CHECKING

import numpy as np

from ...errors import FleetError
from ..flight.legs import Leg, PolylinePath
from .runtime import (
    BASE_HOVER,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def _transit_altitude(self: MissionRunner, u: UavRuntime | int) -> float:
    """The policy's transit altitude of this UAV (the forecast flies the same)."""
    index = u if isinstance(u, int) else u.index
    return self.policy.transit_altitude(index, self.print_top)


def _transit(self: MissionRunner, u: UavRuntime, target: np.ndarray) -> PolylinePath:
    p = u.odometry.position.copy()
    pts = self.policy.corridor_points(p, target, self._transit_altitude(u))
    t = self.policy.transit
    return PolylinePath(pts, t.speed, t.accel, hold_end=0.5)


async def _ensure_airborne(self: MissionRunner, u: UavRuntime) -> None:
    if u.airborne:
        return
    pilot = u.pilot
    await pilot.start_streaming()
    await u.link.arm()
    await pilot.start_offboard()
    u.airborne = True
    u.takeoff_t = self._t(u)
    u.battery_at_takeoff = u.link.status.battery_fraction
    p = u.odometry.position.copy()
    up = p + [0, 0, self.mission.run.takeoff_height]
    self.log.event(self._t(u), "info", u.name, "take-off")
    await pilot.fly(Leg("takeoff", PolylinePath(np.array([p, up]), 0.5, 0.5, 1.0),
                        settle_tolerance=0.15))


async def _land(self: MissionRunner, u: UavRuntime) -> None:
    if not u.airborne:
        return
    await u.pilot.stop()
    with contextlib.suppress(FleetError):
        await u.link.land()
    deadline = time.monotonic() + 60.0
    while u.link.status.armed and time.monotonic() < deadline:
        await self._pause(u, 0.25)
    u.airborne = False
    self.log.event(self._t(u), "info", u.name, "landed")
    u.pilot.log_status()  # the log ends with the vehicle's state on the ground


async def _all_home(self: MissionRunner) -> None:
    """Extruders off; every airborne UAV flies home and lands. Never raises."""
    async def home(u: UavRuntime) -> None:
        try:
            if u.task is not None and not u.task.done():
                u.task.cancel()
                with contextlib.suppress(BaseException):
                    await u.task
            await u.pilot.set_extruder(False)
            if self._estop and u.airborne:  # land where it is, no flight home
                await self._land(u)
                return
            if u.airborne and u.pilot.offboard_active:
                await asyncio.wait_for(u.pilot.fly(Leg("transit", self._transit(
                    u, u.base + [0, 0, BASE_HOVER]))), timeout=120.0)
            await self._land(u)
        except Exception as exc:  # noqa: BLE001 - keep bringing the others home
            self.errors.append(f"{u.name}: return home failed: {exc}")
            with contextlib.suppress(Exception):
                await u.link.land()

    await asyncio.gather(*(home(u) for u in self.uavs.values()))
