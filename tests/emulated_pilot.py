"""One emulated vehicle over MAVLink (strict lockstep) flown by the real pilot and NMPC, up in
the air and ready for a test's legs: the set-up the flight tests of one pilot share."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import numpy as np

from groundstation.control.controller import NmpcController
from groundstation.fleet.flight.legs import Leg, PolylinePath
from groundstation.fleet.flight.pilot import Pilot
from groundstation.fleet.link.vehicle_link import VehicleLink
from groundstation.recording.run_log import RunLog
from sitl_emulator import EmulatedFleet, fleet_of
from sitl_emulator.ports import free_udp_port_block


@dataclasses.dataclass
class Flying:
    pilot: Pilot
    link: VehicleLink
    fleet: EmulatedFleet
    up: np.ndarray  # where the take-off left it, 1 m above its pad


@contextlib.asynccontextmanager
async def emulated_pilot(mission: object, log_path: Path,
                         on_markers: Callable[[str, np.ndarray], None] | None = None
                         ) -> AsyncIterator[Flying]:
    """Start the emulator (5x, strict lockstep), connect, arm, take off 1 m; on exit disarm
    without landing (the test is over) and close everything."""
    port = free_udp_port_block(1)
    fleet = EmulatedFleet(fleet_of(1, base_port=port, speed=5.0, lockstep=True,
                                   lockstep_latency=0.02))
    fleet.start()
    log = RunLog(log_path)
    link = VehicleLink("uav1", f"udpin://127.0.0.1:{port}", lockstep=True)
    try:
        await link.connect(timeout=20.0)
        await link.read_hover_thrust()
        controller = NmpcController(dataclasses.replace(mission.nmpc, time_budget=1.0))
        controller.warm_up()  # compiled before the clock starts, as the session does
        pilot = Pilot(link, controller, mission, log, 0, on_markers=on_markers)
        await pilot.wait_until(0.5, timeout=30.0)  # odometry first, as the runner's preflight
        await pilot.start_streaming()
        await link.arm()
        await pilot.start_offboard()
        p = link.latest.position.copy()
        up = p + [0.0, 0.0, 1.0]
        await pilot.fly(Leg("takeoff", PolylinePath(np.array([p, up]), 0.5, 0.5, 1.0)))
        yield Flying(pilot, link, fleet, up)
    finally:
        with fleet.paused() as vs:
            vs[0].autopilot.armed = False
        await link.close()
        fleet.stop()
        log.close()
