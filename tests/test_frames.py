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


# -- independent checks: the paper's model (control.model) and scipy's rotations -----------------
def _scipy_quat_wxyz(rot) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


@pytest.mark.parametrize("seed", range(5))
def test_quat_to_matrix_agrees_with_scipy(seed: int) -> None:
    from scipy.spatial.transform import Rotation

    rot = Rotation.random(random_state=seed)
    assert np.allclose(fr.quat_to_matrix(_scipy_quat_wxyz(rot)), rot.as_matrix(), atol=1e-12)
    q = fr.matrix_to_quat(rot.as_matrix())
    assert np.allclose(q, _scipy_quat_wxyz(rot)) or np.allclose(q, -_scipy_quat_wxyz(rot))


@pytest.mark.parametrize("roll,pitch,yaw", [(0.1, -0.15, 0.3), (-0.2, 0.2, 2.5), (0.3, 0.1, -1.0)])
def test_ned_euler_agrees_with_scipy_aerospace_sequence(roll: float, pitch: float,
                                                        yaw: float) -> None:
    from scipy.spatial.transform import Rotation

    # PX4's Euler angles are the intrinsic z-y'-x'' (yaw, pitch, roll) sequence
    rot = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    q = fr.euler_ned_to_quat(roll, pitch, yaw)
    assert np.allclose(fr.quat_to_matrix(q), rot.as_matrix(), atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_ned_frd_to_enu_flu_agrees_with_an_independent_change_of_frames(seed: int) -> None:
    from scipy.spatial.transform import Rotation

    rot_ned_frd = Rotation.random(random_state=seed).as_matrix()
    enu_from_ned = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    frd_from_flu = np.diag([1.0, -1.0, -1.0])
    expected = enu_from_ned @ rot_ned_frd @ frd_from_flu
    q_ned = _scipy_quat_wxyz(Rotation.from_matrix(rot_ned_frd))
    assert np.allclose(fr.quat_to_matrix(fr.ned_frd_to_enu_flu(q_ned)), expected, atol=1e-12)
    body_x = np.array([0.3, -0.2, 0.5])
    assert np.allclose(fr.frd_to_world_enu(body_x, q_ned), enu_from_ned @ rot_ned_frd @ body_x)


@pytest.mark.parametrize("roll,pitch", [(0.1, -0.15), (-0.2, 0.2), (0.0, 0.1), (0.17, 0.0)])
def test_thrust_axis_and_model_angles_agree_with_the_paper_model(roll: float,
                                                                 pitch: float) -> None:
    from scipy.spatial.transform import Rotation

    from groundstation.control.model import rotation_matrix

    r = rotation_matrix(roll, pitch)  # body to world ENU, yaw zero (the NMPC's model)
    assert np.allclose(fr.roll_pitch_to_thrust_axis(roll, pitch), r[:, 2], atol=1e-12)
    assert np.allclose(fr.thrust_axis(roll, pitch), r[:, 2], atol=1e-12)
    q = _scipy_quat_wxyz(Rotation.from_matrix(r))
    assert fr.model_roll_pitch(q) == pytest.approx((roll, pitch), abs=1e-9)
    assert fr.yaw_enu(q) == pytest.approx(0.0, abs=1e-9)
