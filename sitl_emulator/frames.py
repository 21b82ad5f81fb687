"""The one place where the emulator's ENU/FLU world meets MAVLink's NED/FRD.

Inside the emulator the world frame is ENU (x east, y north, z up) and the body frame FLU
(x forward, y left, z up). PX4 and MAVLink use NED and FRD. Every conversion at the MAVLink
boundary goes through these functions, so no other module needs to know about NED.
"""

from __future__ import annotations

import math

from .quat import Quat, Vec, multiply, to_euler

_H = math.sqrt(0.5)
# Rotation taking NED coordinates to ENU coordinates (pi about (1, 1, 0) / sqrt 2).
_Q_NED_TO_ENU: Quat = (0.0, _H, _H, 0.0)
# FLU <-> FRD is pi about the body x axis; it is its own inverse up to sign.
_Q_FLIP_BODY: Quat = (0.0, 1.0, 0.0, 0.0)


def enu_to_ned(v: Vec) -> Vec:
    """A world vector (position, velocity, force) from ENU to NED."""
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec) -> Vec:
    return (v[1], v[0], -v[2])


def flu_to_frd(v: Vec) -> Vec:
    """A body vector (angular rate, body velocity) from FLU to FRD."""
    return (v[0], -v[1], -v[2])


def frd_to_flu(v: Vec) -> Vec:
    return (v[0], -v[1], -v[2])


def attitude_enu_flu_to_ned_frd(q: Quat) -> Quat:
    """Body-to-world attitude: from (FLU body -> ENU world) to (FRD body -> NED world)."""
    # R_ned_frd = M^T R_enu_flu F, with M the NED->ENU rotation and F the body flip
    q_enu_to_ned = (_Q_NED_TO_ENU[0], -_Q_NED_TO_ENU[1], -_Q_NED_TO_ENU[2], -_Q_NED_TO_ENU[3])
    out = multiply(multiply(q_enu_to_ned, q), _Q_FLIP_BODY)
    return out if out[0] >= 0.0 else (-out[0], -out[1], -out[2], -out[3])


def attitude_ned_frd_to_enu_flu(q: Quat) -> Quat:
    out = multiply(multiply(_Q_NED_TO_ENU, q), _Q_FLIP_BODY)
    return out if out[0] >= 0.0 else (-out[0], -out[1], -out[2], -out[3])


def euler_ned_frd(q_enu_flu: Quat) -> Vec:
    """Roll, pitch, yaw (rad) as PX4 reports them (NED/FRD) for an ENU/FLU attitude."""
    return to_euler(attitude_enu_flu_to_ned_frd(q_enu_flu))


# --- a geodetic origin, so that GLOBAL_POSITION_INT and HOME_POSITION make sense -----------
ORIGIN_LAT = 47.397742  # deg (PX4 SITL's default home)
ORIGIN_LON = 8.545594  # deg
ORIGIN_ALT = 488.0  # m AMSL of the world's z = 0
_EARTH_RADIUS = 6378137.0


def enu_to_geodetic(v: Vec) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and altitude AMSL (m) of an ENU point (flat earth)."""
    lat = ORIGIN_LAT + math.degrees(v[1] / _EARTH_RADIUS)
    lon = ORIGIN_LON + math.degrees(v[0] / (_EARTH_RADIUS * math.cos(math.radians(ORIGIN_LAT))))
    return lat, lon, ORIGIN_ALT + v[2]


def amsl_to_enu_z(altitude: float) -> float:
    return altitude - ORIGIN_ALT
