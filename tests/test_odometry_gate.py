"""Odometry plausibility (fleet.link.odometry_gate) and the link's batch handling, no vehicle.

The samples go through the link's real batch path (the one MAVSDK's callback thread feeds):
every sample is judged, the believable ones reach the pilot, and the newest accepted one of a
batch gets the control step.
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.fleet.link.odometry_gate import ACCEPTED, REORDERED, OdometryGate
from groundstation.fleet.link.vehicle_link import BODY_NED_FRAME, VehicleLink
from groundstation.fleet.link.vehicle_state import Odometry

LEVEL = (1.0, 0.0, 0.0, 0.0)  # NED/FRD quaternion, level


def raw(t: float, north: float = 0.0, rx: float | None = None,
        vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple:
    """One sample as the link's MAVSDK callback queues it (NED, vehicle time in us)."""
    return (int(round(t * 1e6)), (north, 0.0, -1.0), LEVEL, vel, BODY_NED_FRAME,
            t if rx is None else rx)


class Recorder:
    def __init__(self, link: VehicleLink) -> None:
        self.samples: list[tuple[float, bool]] = []
        self.rejected: list[tuple[str, str, int]] = []
        link.on_odometry = lambda od, latest: self.samples.append((round(od.t, 6), latest))
        link.on_odometry_rejected = lambda *a: self.rejected.append(a)


@pytest.fixture
def link() -> VehicleLink:
    return VehicleLink("uav1", "udpin://127.0.0.1:1", speed=1.0)


def test_a_jittered_batch_still_gets_its_control_step(link: VehicleLink) -> None:
    rec = Recorder(link)
    link._on_odometry_batch([raw(1.00)])
    # the last sample of this batch was overtaken on the network: 1.02 is still the newest
    link._on_odometry_batch([raw(1.01), raw(1.02), raw(0.95)])
    assert rec.samples[1:] == [(1.01, False), (1.02, True), (0.95, False)]
    assert link.latest.t == pytest.approx(1.02)
    assert link.odometry_reordered == 1 and link.odometry_rejected == 0


def test_a_future_stamp_is_rejected_and_never_becomes_the_clock(link: VehicleLink) -> None:
    rec = Recorder(link)
    link._on_odometry_batch([raw(10.00), raw(10.01)])
    link._on_odometry_batch([(10**15, (0.0, 0.0, -1.0), LEVEL, (0, 0, 0), BODY_NED_FRAME, 10.02)])
    link._on_odometry_batch([raw(10.02), raw(10.03)])
    assert link.latest.t == pytest.approx(10.03)  # the genuine clock goes on
    assert [s for s in rec.samples if s[1]] == [(10.01, True), (10.03, True)]
    assert link.odometry_rejected == 1 and link.odometry_reordered == 0
    reason, detail, count = rec.rejected[0]
    assert reason == "clock" and "jumps" in detail and count == 1
    assert link.gate.counters.by_reason == {"clock": 1}


def test_a_sample_kilometres_away_is_rejected(link: VehicleLink) -> None:
    rec = Recorder(link)
    link._on_odometry_batch([raw(5.00), raw(5.01, north=2000.0), raw(5.02, north=0.01)])
    assert link.latest.t == pytest.approx(5.02)
    assert link.latest.position[1] == pytest.approx(0.01)  # ENU y is north
    assert [r[0] for r in rec.rejected] == ["position"]
    assert (5.01, False) not in rec.samples and (5.01, True) not in rec.samples


def test_a_vehicle_back_from_a_long_silence_is_believed_where_it_could_have_flown() -> None:
    gate = OdometryGate(speed=5.0)
    od = lambda t, x: Odometry(t, np.array([x, 0.0, 1.0]), np.zeros(3),  # noqa: E731
                               np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0)
    assert gate.judge(od(35.0, 0.0), rx_wall=100.0)[0] == ACCEPTED
    # an 8 s link drop at 5x: 1.6 s of wall time, 8 s of vehicle time, 3 m of drift
    assert gate.judge(od(43.0, 3.0), rx_wall=101.6)[0] == ACCEPTED
    assert gate.judge(od(42.0, 3.0), rx_wall=101.7)[0] == REORDERED
    # a stamp 1000 s ahead after 0.1 s of wall time at 5x is not the vehicle's clock
    assert gate.judge(od(1043.0, 3.0), rx_wall=101.8)[0] == "clock"
    assert gate.judge(od(43.01, 3.0), rx_wall=101.81)[0] == ACCEPTED
    # a loaded machine: the last sample reached us 4 s late behind a backlog, the next one
    # (20 s of vehicle time later) on time, one second of wall time after it
    assert gate.judge(od(63.01, 3.5), rx_wall=102.81)[0] == ACCEPTED


def test_velocity_bounds() -> None:
    gate = OdometryGate(speed=1.0)

    def od(t: float, vx: float) -> Odometry:
        return Odometry(t, np.zeros(3), np.array([vx, 0.0, 0.0]), np.array([1.0, 0, 0, 0]),
                        0.0, 0.0, 0.0)

    assert gate.judge(od(1.0, 0.0), 1.0)[0] == ACCEPTED
    assert gate.judge(od(1.01, 300.0), 1.01)[0] == "velocity"  # no print UAV flies that fast
    assert gate.judge(od(1.02, 15.0), 1.02)[0] == "velocity"  # 15 m/s gained in 20 ms
    assert gate.judge(od(1.03, 1.0), 1.03)[0] == ACCEPTED
    # a sustained genuine change is believed once it could physically have happened
    assert gate.judge(od(1.5, 15.0), 1.5)[0] == ACCEPTED
    assert gate.counters.rejected == 2


def test_markers_off_their_chunk_are_counted_and_reported() -> None:
    from groundstation.fleet.flight.deposit_check import DepositCheck

    check = DepositCheck(tolerance=0.15, spray_offset=0.1)
    # chunk 3 extrudes one 1 m segment along x at tip height 1.1 m: markers sit at z = 1.0
    check.add_chunk(3, np.array([[0.0, 0.0, 1.1], [1.0, 0.0, 1.1]]))
    assert check.check(3, np.array([[0.5, 0.05, 1.0], [0.999, 0.0, 1.02]])) == 0
    assert check.errors() == []
    assert check.check(3, np.array([[0.5, 0.0, 1.5], [40.0, 0.0, 1.0]])) == 2
    assert check.check(None, np.array([[0.5, 0.0, 1.0]])) == 1  # no print leg: off
    s = check.summary()
    assert s["checked"] == 5 and s["off"] == 3
    assert s["by_chunk"]["3"] == {"count": 2, "worst_m": 39.0}
    assert any("off chunk 3" in e and "39.00 m" in e for e in check.errors())


def test_a_late_sample_far_away_is_rejected_not_just_reordered(link: VehicleLink) -> None:
    rec = Recorder(link)
    link._on_odometry_batch([raw(7.00), raw(7.01), raw(7.005, north=2000.0)])
    assert [r[0] for r in rec.rejected] == ["position"]
    assert link.odometry_reordered == 0 and link.latest.t == pytest.approx(7.01)
    assert all(t != 7.005 for t, _ in rec.samples)  # never handed on, so never logged
