"""Small quaternion and vector helpers on plain floats.

Why plain floats instead of numpy: the plant steps thousands of times per second on 3-vectors,
where Python float arithmetic is several times faster than numpy's per-call overhead.
Quaternions are (w, x, y, z) tuples, Hamilton convention, active rotations.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec = tuple[float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def conjugate(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12:
        return IDENTITY
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q: Quat, v: Vec) -> Vec:
    """Rotate vector v by unit quaternion q (body to world when q is the attitude)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 * cross(q.xyz, v); v' = v + w * t + cross(q.xyz, t)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def rotate_inverse(q: Quat, v: Vec) -> Vec:
    """Rotate v by the inverse of q (world to body)."""
    return rotate(conjugate(q), v)


def from_rotation_vector(rx: float, ry: float, rz: float) -> Quat:
    """Exponential map: the rotation by angle |r| about axis r / |r|."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return normalize((1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz))
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


def to_rotation_vector(q: Quat) -> Vec:
    """Logarithm map, shortest rotation (the sign of w is folded)."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


def from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Z-Y-X (yaw, pitch, roll) intrinsic Euler angles to a quaternion."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler(q: Quat) -> Vec:
    """Quaternion to Z-Y-X Euler angles (roll, pitch, yaw)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def tilt(q: Quat) -> float:
    """Angle between the body's up axis and the world's up axis (rad)."""
    w, x, y, z = q
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(max(-1.0, min(1.0, cos_tilt)))


def yaw_of(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def from_two_vectors_up(thrust_dir: Vec, yaw: float) -> Quat:
    """Attitude whose body z axis points along thrust_dir (unit) with the given heading.

    The body x axis is the heading direction projected onto the plane normal to thrust_dir,
    as multicopter position controllers build their attitude setpoints.
    """
    zx, zy, zz = thrust_dir
    # desired heading direction in the horizontal plane, rotated 90 deg to get body y
    yx, yy, yz = -math.sin(yaw), math.cos(yaw), 0.0
    # body x = y_c cross z_b, normalised
    xx = yy * zz - yz * zy
    xy = yz * zx - yx * zz
    xz = yx * zy - yy * zx
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    if n < 1e-9:
        return from_euler(0.0, 0.0, yaw)
    xx, xy, xz = xx / n, xy / n, xz / n
    # body y = z_b cross x_b
    bx = zy * xz - zz * xy
    by = zz * xx - zx * xz
    bz = zx * xy - zy * xx
    return from_matrix(((xx, bx, zx), (xy, by, zy), (xz, bz, zz)))


def from_matrix(m: tuple[Vec, Vec, Vec]) -> Quat:
    """Rotation matrix (rows) to quaternion (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return normalize(q)
