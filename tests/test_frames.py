"""Frame conversions at the MAVLink boundary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.fleet.link import frames as fr


def test_positions_swap_axes() -> None:
    assert np.allclose(fr.ned_to_enu([1.0, 2.0, -3.0]), [2.0, 1.0, 3.0])
    pts = np.random.default_rng(0).normal(size=(10, 3))
    assert np.allclose(fr.enu_to_ned(fr.ned_to_enu(pts)), pts)


def test_level_attitudes() -> None:
    # FRD body facing north in NED is an FLU body facing north in ENU: yaw +90 deg from east
    q = fr.ned_frd_to_enu_flu(np.array([1.0, 0, 0, 0]))
    assert fr.yaw_enu(q) == pytest.approx(math.pi / 2)
    assert fr.model_roll_pitch(q) == pytest.approx((0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("roll,pitch,yaw", [(0.1, -0.15, 0.3), (-0.2, 0.2, 2.5), (0.0, 0.1, -1.0)])
def test_setpoint_round_trip_keeps_thrust_axis(roll: float, pitch: float, yaw: float) -> None:
    ned = fr.attitude_setpoint_ned(roll, pitch, yaw)
    q_ned = fr.euler_ned_to_quat(*ned)
    q_enu = fr.ned_frd_to_enu_flu(q_ned)
    assert fr.model_roll_pitch(q_enu) == pytest.approx((roll, pitch), abs=1e-9)
    assert fr.yaw_enu(q_enu) == pytest.approx(yaw, abs=1e-9)
    assert np.allclose(fr.enu_flu_to_ned_frd(q_enu), q_ned) or np.allclose(
        fr.enu_flu_to_ned_frd(q_enu), -q_ned)


def test_paper_model_signs() -> None:
    # positive pitch pushes towards +x (east), positive roll towards -y (south)
    assert fr.roll_pitch_to_thrust_axis(0.0, 0.2)[0] > 0
    assert fr.roll_pitch_to_thrust_axis(0.2, 0.0)[1] < 0
    # facing east, PX4's pitch is nose-up positive: forward acceleration needs negative pitch
    r, p, y = fr.attitude_setpoint_ned(0.0, 0.2, 0.0)
    assert p == pytest.approx(-0.2) and y == pytest.approx(math.pi / 2) and r == pytest.approx(0)


def test_body_velocity_to_world() -> None:
    q_ned = fr.euler_ned_to_quat(0.0, 0.0, math.pi / 2)  # facing east
    assert np.allclose(fr.frd_to_world_enu([1.0, 0, 0], q_ned), [1.0, 0, 0], atol=1e-12)


def test_thrust_mapping() -> None:
    assert fr.thrust_to_normalised(9.81, 9.81, 0.5) == pytest.approx(0.5)
    assert fr.thrust_to_normalised(100.0, 9.81, 0.5) == 1.0
    assert fr.thrust_to_normalised(-1.0, 9.81, 0.5) == 0.0


def test_fast_odometry_conversion_matches_the_reference_functions() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q_ned = rng.normal(size=4)
        q_ned /= np.linalg.norm(q_ned)
        pos, vel = rng.normal(size=3), rng.normal(size=3)
        for in_body in (True, False):
            p, v, q, roll, pitch, yaw = fr.odometry_sample_to_enu(tuple(pos), tuple(q_ned),
                                                                  tuple(vel), in_body)
            assert np.allclose(p, fr.ned_to_enu(pos))
            v_ref = fr.frd_to_world_enu(vel, q_ned) if in_body else fr.ned_to_enu(vel)
            assert np.allclose(v, v_ref)
            q_ref = fr.ned_frd_to_enu_flu(q_ned)
            assert np.allclose(q, q_ref) or np.allclose(q, -q_ref)
            assert (roll, pitch) == pytest.approx(fr.model_roll_pitch(q_ref))
            assert yaw == pytest.approx(fr.yaw_enu(q_ref))
