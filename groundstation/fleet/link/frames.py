"""The one place where frames are converted: MAVLink's NED/FRD <-> our ENU/FLU.

Everything inside the ground station (planner, slicer, NMPC, recorder) works in the world frame
ENU (x east, y north, z up) with FLU bodies; PX4 and MAVLink use NED with FRD bodies. Only the
vehicle link calls this module.

The NMPC's roll and pitch are the paper's: the thrust axis in the world is
``R_y(pitch) R_x(roll) e_z = [sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)]``, i.e.
roll and pitch of an ENU/FLU body with zero yaw. They only describe where the thrust points, so
they are extracted from (and turned into) the thrust axis, whatever the vehicle's heading.
Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math

import numpy as np

# ENU <-> NED swaps x/y and flips z; FLU <-> FRD flips y and z. Both are their own inverse.
_SWAP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLIP = np.diag([1.0, -1.0, -1.0])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """A position or vector from NED to ENU (also ENU to NED: the map is an involution)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


enu_to_ned = ned_to_enu


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix to a unit quaternion with w >= 0 (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return qa if qa[0] >= 0 else -qa


def ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude quaternion of an FRD body in NED to that of the FLU body in ENU."""
    return matrix_to_quat(_SWAP @ quat_to_matrix(q_ned_frd) @ _FLIP)


enu_flu_to_ned_frd = ned_frd_to_enu_flu  # the same conjugation, since both maps are involutions


def frd_to_world_enu(v_body_frd: np.ndarray, q_ned_frd: np.ndarray) -> np.ndarray:
    """A body-FRD vector (e.g. odometry velocity) expressed in the ENU world."""
    return ned_to_enu(quat_to_matrix(q_ned_frd) @ np.asarray(v_body_frd, dtype=float))


def thrust_axis_to_roll_pitch(axis_enu: np.ndarray) -> tuple[float, float]:
    """The paper's (roll, pitch) whose thrust axis is ``axis_enu``."""
    a = np.asarray(axis_enu, dtype=float)
    a = a / np.linalg.norm(a)
    roll = -math.asin(max(-1.0, min(1.0, a[1])))
    pitch = math.atan2(a[0], a[2])
    return roll, pitch


def roll_pitch_to_thrust_axis(roll: float, pitch: float) -> np.ndarray:
    """The thrust axis (ENU) of the paper's model for these roll and pitch angles."""
    return np.array([math.sin(pitch) * math.cos(roll), -math.sin(roll),
                     math.cos(pitch) * math.cos(roll)])


def thrust_axis(roll: float, pitch: float) -> tuple[float, float, float]:
    """:func:`roll_pitch_to_thrust_axis` as a plain tuple, for the per-sample path."""
    cr = math.cos(roll)
    return cr * math.sin(pitch), -math.sin(roll), cr * math.cos(pitch)


def model_roll_pitch(q_enu_flu: np.ndarray) -> tuple[float, float]:
    """The NMPC's roll and pitch of a measured ENU/FLU attitude."""
    return thrust_axis_to_roll_pitch(quat_to_matrix(q_enu_flu)[:, 2])


def yaw_enu(q_enu_flu: np.ndarray) -> float:
    """Heading of the body x axis, counter-clockwise from east (radians)."""
    r = quat_to_matrix(q_enu_flu)
    return math.atan2(r[1, 0], r[0, 0])


def attitude_setpoint_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """MAVLink/PX4 Euler angles (roll, pitch, yaw in NED/FRD, radians) for a model command.

    The thrust axis comes from the paper's (roll, pitch); ``yaw`` is the wanted ENU heading.
    """
    z_b = roll_pitch_to_thrust_axis(roll, pitch)
    # x_b stays in the vertical plane of the heading, so the ZYX yaw is exactly ``yaw``
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    x_b = np.cross(left, z_b)
    x_b /= np.linalg.norm(x_b)
    y_b = np.cross(z_b, x_b)
    r_enu_flu = np.column_stack([x_b, y_b, z_b])
    r_ned_frd = _SWAP @ r_enu_flu @ _FLIP
    # ZYX Euler angles of the NED/FRD attitude
    ned_roll = math.atan2(r_ned_frd[2, 1], r_ned_frd[2, 2])
    ned_pitch = -math.asin(max(-1.0, min(1.0, r_ned_frd[2, 0])))
    ned_yaw = math.atan2(r_ned_frd[1, 0], r_ned_frd[0, 0])
    return ned_roll, ned_pitch, ned_yaw


def euler_ned_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX Euler angles (NED/FRD) to a quaternion, as PX4 and MAVLink define them."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def thrust_to_normalised(thrust: float, gravity: float, hover_thrust: float) -> float:
    """Mass-normalised thrust T (m/s^2) to MAVLink's 0..1 via the hover-thrust parameter."""
    return float(min(1.0, max(0.0, thrust / gravity * hover_thrust)))


def odometry_sample_to_enu(pos_ned: tuple[float, float, float],
                           q_ned_frd: tuple[float, float, float, float],
                           vel: tuple[float, float, float], vel_in_body: bool
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    """One odometry sample to (p ENU, v ENU, q ENU/FLU, roll, pitch, yaw ENU), scalar math.

    The same conventions as the functions above, written out for the 1 kHz (sped-up) odometry
    path where numpy's per-call overhead on 3-vectors would dominate.
    """
    w, x, y, z = q_ned_frd
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    # rotation NED<-FRD
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    vx, vy, vz = vel
    if vel_in_body:
        vx, vy, vz = (r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz,
                      r20 * vx + r21 * vy + r22 * vz)
    p = np.array([pos_ned[1], pos_ned[0], -pos_ned[2]])
    v = np.array([vy, vx, -vz])
    # ENU<-FLU = SWAP @ R @ FLIP: rows swapped (x<->y, z negated), columns y and z negated
    m = np.array([[r10, -r11, -r12], [r00, -r01, -r02], [-r20, r21, r22]])
    q = matrix_to_quat(m)
    ax, ay, az = m[0, 2], m[1, 2], m[2, 2]  # thrust axis in ENU
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    roll = -math.asin(max(-1.0, min(1.0, ay / norm)))
    pitch = math.atan2(ax, az)
    yaw = math.atan2(m[1, 0], m[0, 0])
    return p, v, q, roll, pitch, yaw
