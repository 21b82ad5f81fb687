"""The pilot's setpoint watchdog, on a fake link (unit test: no vehicle, no network).

* The vehicle's clock runs 0.2 s past the last fresh setpoint: the controller has stalled, so
  offboard is stopped and the vehicle told to hold, and the leg in flight fails.
* A briefly late odometry sample is bridged by re-sending the last setpoint, but only for a
  short while: a vehicle we no longer hear from is not fed a stale attitude for ever.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import FleetError
from groundstation.fleet.flight.legs import Leg, PolylinePath
from groundstation.fleet.flight.pilot import Pilot
from groundstation.fleet.link.vehicle_state import Odometry, VehicleStatus
from groundstation.mission import load_mission
from groundstation.recording.run_log import RunLog

ROOT = Path(__file__).resolve().parents[1]


class FakeLink:
    name = "uav1"
    hover_thrust = 0.5

    def __init__(self) -> None:
        self.status = VehicleStatus(flight_mode="OFFBOARD", armed=True)
        self.latest = Odometry(10.0, np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]),
                               0.0, 0.0, 0.0)
        self.on_odometry = None
        self.calls: list[str] = []
        self.resent = 0

    def advance(self, t: float) -> None:
        self.latest = Odometry(t, np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]),
                               0.0, 0.0, 0.0)

    def send_attitude(self, *args: float) -> None:
        self.calls.append("send")

    def resend_attitude(self) -> None:
        self.resent += 1

    async def start_offboard(self) -> None:
        self.calls.append("start_offboard")

    async def stop_offboard(self) -> None:
        self.calls.append("stop_offboard")

    async def hold(self) -> None:
        self.calls.append("hold")

    async def set_extruder(self, on: bool) -> None:
        self.calls.append(f"extruder {on}")


@pytest.fixture
def pilot(tmp_path: Path) -> Pilot:
    mission = load_mission(ROOT / "missions" / "quick_demo.toml")
    p = Pilot(FakeLink(), None, mission, RunLog(tmp_path / "run.mcap"), 0)
    p.streaming = True
    return p


def test_a_stalled_controller_is_stopped_within_0_2_s_of_vehicle_time(pilot: Pilot) -> None:
    link = pilot.link

    async def scenario() -> tuple[BaseException | None, float]:
        await pilot.start_offboard()
        pilot._last_setpoint_t = 10.0
        pilot._last_setpoint_wall = time.monotonic()
        fly = asyncio.create_task(pilot.fly(Leg("hover", PolylinePath(np.zeros((1, 3)), 1, 1))))
        link.advance(10.15)  # 0.15 s without a fresh setpoint: still fine
        await asyncio.sleep(0.05)
        assert "stop_offboard" not in link.calls and not fly.done()
        link.advance(10.21)  # past 0.2 s: stalled
        tripped_at = None
        for _ in range(100):
            await asyncio.sleep(0.005)
            if "hold" in link.calls:
                tripped_at = link.latest.t
                break
        try:
            await asyncio.wait_for(fly, 1.0)
        except FleetError as exc:
            return exc, tripped_at
        return None, tripped_at

    exc, tripped_at = asyncio.run(scenario())
    assert isinstance(exc, FleetError) and "stale" in exc.message
    assert link.calls[-2:] == ["stop_offboard", "hold"]
    assert tripped_at is not None and tripped_at - 10.0 <= 0.2 + 0.02
    assert pilot.stats.watchdog_trips == 1 and not pilot.offboard_active


def test_late_odometry_is_bridged_briefly_then_the_setpoint_is_no_longer_repeated(
        pilot: Pilot) -> None:
    link = pilot.link

    async def scenario() -> tuple[int, int]:
        await pilot.start_offboard()
        pilot._last_setpoint_t = link.latest.t  # the vehicle clock stands still (no odometry)
        pilot._last_setpoint_wall = time.monotonic()
        await asyncio.sleep(pilot.resend_for / 2)
        during = link.resent
        await asyncio.sleep(pilot.resend_for)
        after_first = link.resent
        await asyncio.sleep(pilot.resend_for)
        return during, link.resent - after_first

    during, later = asyncio.run(scenario())
    assert during > 0  # bridged while it could still be a late sample
    assert later == 0  # and then no longer: nothing repeats a stale attitude for ever
    assert pilot.stats.watchdog_trips == 0  # the vehicle did not fly on: not a stall
