"""Connecting to the fleet and the preflight checks.

Every vehicle is connected at once (one link, one pilot and one allocation record each); the
preflight checks run on the vehicle clock so that, in lockstep, they pass or fail at the same
vehicle time on any machine.
"""

from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING

import numpy as np

from ...errors import FleetError
from ...run_state import PreflightCheck, UavView
from ..flight.pilot import Pilot
from ..link.vehicle_link import VehicleLink
from ..link.vehicle_state import Odometry, VehicleStatus
from ..scheduling.allocation import UavRecord
from ..scheduling.policy import (
    battery_drain_per_s,
)
from .runtime import (
    PREFLIGHT_AT,
    START_HOLD_WALL,
    WALL_BOUND,
    UavRuntime,
)

if TYPE_CHECKING:
    from .runner import MissionRunner


async def _connect(self: MissionRunner) -> None:
    uav_settings = self.mission.fleet.uavs

    async def one(i: int) -> UavRuntime:
        s = uav_settings[i]
        link = VehicleLink.for_mission(self.mission, i, s.address or self.addresses[i])
        await link.connect(timeout=30.0)
        await link.read_hover_thrust()
        pilot = Pilot(link, self.controller_factory(), self.mission, self.log, i,
                      on_markers=self._on_markers)
        # the clock stands at the preflight until the first round has given out its chunks
        # (released in allocation_loop._print_all): the start on the same vehicle time
        pilot.hold_clock_from(PREFLIGHT_AT, START_HOLD_WALL)
        record = UavRecord(s.name, material_m3=s.material_m3,
                           material_capacity_m3=s.material_m3,
                           battery_drain_per_s=battery_drain_per_s(s.battery_wh))
        link.on_status_text = lambda sev, text, n=s.name: self._event(
            "warning" if sev in ("warning", "error", "critical", "emergency", "alert")
            else "info", f"{n}: {text}")
        link.on_odometry_rejected = lambda reason, detail, n, name=s.name: (
            self._on_odometry_rejected(name, reason, detail, n))
        self.state.uavs[s.name].link = "up"
        return UavRuntime(i, s.name, np.asarray(s.base, dtype=float), link, pilot, record)

    for s in uav_settings:  # the views list the fleet in its order, whichever answers first
        self.state.uavs[s.name] = UavView(s.name, link="connecting")
    runtimes = await asyncio.gather(*(one(i) for i in range(len(uav_settings))))
    self.uavs = {u.name: u for u in runtimes}
    self._event("info", f"connected to {len(self.uavs)} UAV(s)")


async def _preflight(self: MissionRunner) -> None:
    """Wait for odometry and battery, then check each vehicle is fit to fly."""
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        if all(u.link.latest is not None and np.isfinite(u.link.status.battery_fraction)
               for u in self.uavs.values()):
            break
        await asyncio.sleep(0.05)
    # on the vehicle clock: in strict lockstep the checks pass at the same vehicle time on
    # any machine, with the whole fleet at one control instant (allocation_loop._fleet_at)
    first = next(iter(self.uavs.values()))
    await self._fleet_at(first.pilot.control_instant(PREFLIGHT_AT), time.monotonic() + WALL_BOUND)
    problems = []
    for u in self.uavs.values():
        checks = self.preflight_checks(u)
        self.state.preflight[u.name] = checks
        self.log.preflight(self._now(), u.name, checks)
        for name, ok, detail in checks:  # and in words, for the operator's event log
            self._event("info" if ok else "error",
                        f"{u.name} preflight {name}: {'pass' if ok else 'FAIL'} {detail}")
            if not ok:
                problems.append(f"{u.name}: {name} {detail}")
    if problems:
        raise FleetError("preflight failed: " + "; ".join(problems))


def preflight_checks(self: MissionRunner, u: UavRuntime) -> list[PreflightCheck]:
    """(check, passed, detail) for one UAV; shown by the console before arming."""
    return preflight_verdicts(u.link.latest, u.link.status, u.base,
                              self.mission.run.battery_reserve)


def preflight_verdicts(od: Odometry | None, st: VehicleStatus, base: np.ndarray,
                       battery_reserve: float) -> list[PreflightCheck]:
    """The checks themselves, on a vehicle's latest odometry (None: none yet) and status: mocap
    odometry, a battery 10 % above the reserve, standing on its pad (within 0.5 m) and level
    (roll and pitch within 0.1 rad)."""
    battery = st.battery_fraction
    out = [PreflightCheck("odometry", od is not None, "" if od else "no mocap odometry")]
    out.append(PreflightCheck("battery", bool(np.isfinite(battery)
                                              and battery > battery_reserve + 0.1),
                              f"{battery:.0%}" if np.isfinite(battery) else "none"))
    if od is not None:
        dist = float(np.linalg.norm(od.position[:2] - base[:2]))
        out.append(PreflightCheck("on its base", dist < 0.5, f"{dist:.2f} m from the pad"))
        level = abs(od.roll) < 0.1 and abs(od.pitch) < 0.1
        out.append(PreflightCheck("level", level,
                                  f"roll {od.roll:.2f} pitch {od.pitch:.2f} rad"))
    return out
