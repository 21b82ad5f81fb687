"""Parking and service: an idle UAV hovering above its pad lands, and one that cannot carry what is
left is serviced on the pad (battery and material renewed by the ground crew).

The service rule is the fleet policy's, the same the forecast asks.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import TYPE_CHECKING

import numpy as np

from ...errors import FleetError
from ..flight.legs import Leg
from ..scheduling.allocation import UavState
from ..scheduling.policy import (
    IDLE_HOVER_MAX,
)
from .runtime import (
    BASE_HOVER,
    SERVICED,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


def _park_idle_hoverers(self: MissionRunner) -> None:
    """An idle UAV hovering above its pad is not given a chunk soon (another is printing,
    or what is left does not fit it): it lands instead of draining its battery in the air
    (an idle hover down to the vehicle's critical level ends in its own forced landing)."""
    for u in self.uavs.values():
        if (u.airborne and u.record.state is UavState.IDLE and u.idle_since is not None
                and (u.task is None or u.task.done())
                and self._t(u) - u.idle_since > IDLE_HOVER_MAX):
            u.idle_since = None
            u.record.state = UavState.RETURNING
            u.task = asyncio.create_task(self._park(u), name=f"park-{u.name}")


async def _park(self: MissionRunner, u: UavRuntime) -> None:
    self._event("info", f"{u.name}: no chunk for it yet, landing on its pad to wait")
    await self._land(u)
    self._refresh_records()
    nxt = self.allocator.pending()
    if nxt and self._needs_service(u):
        u.record.state = UavState.SERVICING
        await self._service(u)
    else:
        u.record.state = UavState.IDLE if nxt else UavState.INACTIVE
    self._changed.set()


async def _after_sortie(self: MissionRunner, u: UavRuntime) -> None:
    """Fly home; hover above the base while a chunk may come to this UAV (the allocator's
    ``needs_service`` rule), otherwise land and be serviced. Given a chunk on the way (state
    PRINTING), the way home ends where the UAV is and the next sortie flies from there."""
    await self._fly_home(u)
    if u.record.state is UavState.PRINTING:
        return
    u.record.state = UavState.RETURNING  # not given a chunk while it decides or lands
    self._refresh_records()
    nxt = self.allocator.pending()
    service = self._needs_service(u)
    if nxt and not service and not self._stop.is_set() and not u.recall:
        u.record.state = UavState.IDLE
        u.idle_since = self._t(u)
        return
    await self._land(u)
    if self._stop.is_set() or not nxt or u.recall:
        u.record.state = UavState.INACTIVE
        return
    if service:
        u.record.state = UavState.SERVICING
        await self._service(u)
    else:
        u.record.state = UavState.IDLE


async def _fly_home(self: MissionRunner, u: UavRuntime) -> None:
    """The way home to above the pad, ended early where the UAV is when it is called away
    to its next chunk (:func:`sortie._sortie` sets ``called_away``).

    Why: the forecast and the optimised schedule send a UAV on its way home straight on to
    its next chunk; flown via the pad, every such hop took 40 s longer on the pavilion (the
    flight 4557 s against a forecast of 4018 s, 2026-12-25)."""
    u.called_away.clear()
    home = Leg("transit", self._transit(u, u.base + [0, 0, BASE_HOVER]))
    if u.record.state is not UavState.IDLE:  # not free for another chunk: all the way home
        await u.pilot.fly(home)
        return
    fly = asyncio.ensure_future(u.pilot.fly(home))
    called = asyncio.ensure_future(u.called_away.wait())
    try:
        await asyncio.wait({fly, called}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        called.cancel()
    if fly.done():
        fly.result()  # a failure on the way home (a lost link) is raised here
        return
    if not u.pilot.suspend_leg():  # the leg had not begun: nothing flown, end it at once
        u.pilot.abort_leg("called away to its next chunk")
    with contextlib.suppress(FleetError):
        await fly


def _needs_service(self: MissionRunner, u: UavRuntime) -> bool:
    """The policy's service rule (the forecast asks the same)."""
    idle = [x.record for x in self.uavs.values()
            if x is not u and x.record.state is UavState.IDLE]
    return self.policy.needs_service(self.allocator, u.record, fleet=idle)


def _service_idle_on_pads(self: MissionRunner) -> None:
    """An idle UAV on its pad that no coming chunk will go to is serviced now (re-checked
    whenever something changes, not only when it lands)."""
    for u in self.uavs.values():
        if (not u.airborne and u.record.state is UavState.IDLE and not u.link_lost
                and (u.task is None or u.task.done()) and self._needs_service(u)):
            u.record.state = UavState.SERVICING
            u.task = asyncio.create_task(self._service(u), name=f"service-{u.name}")


async def _service(self: MissionRunner, u: UavRuntime) -> None:
    """Wait on the pad until battery and material are renewed (the emulator's crew)."""
    self._event("info", f"{u.name}: on the pad for battery and material service")
    deadline = time.monotonic() + 30.0 + 3.0 * self.mission.run.service_time / self.speed
    # on the vehicle clock too: a loaded machine slows the emulator's crew as much as us
    t_deadline = self._t(u) + 30.0 * self.speed + 3.0 * self.mission.run.service_time
    while (time.monotonic() < deadline or self._t(u) < t_deadline) \
            and time.monotonic() < deadline + 600.0 and not self._stop.is_set():
        st = u.link.status
        if st.battery_fraction > SERVICED and (not np.isfinite(st.material_fraction)
                                               or st.material_fraction > SERVICED):
            self._refresh_records()
            u.record.state = UavState.IDLE if not u.recall else UavState.INACTIVE
            self._event("info", f"{u.name}: serviced, ready")
            self._changed.set()
            return
        await self._pause(u, 0.5)
    u.record.state = UavState.INACTIVE
    self._event("warning", f"{u.name}: not serviced, out of the print")
    self._changed.set()


def _battery_low(self: MissionRunner, u: UavRuntime) -> bool:
    b = u.link.status.battery_fraction
    return bool(np.isfinite(b) and b < self.mission.run.battery_reserve)
