"""The autopilot's own position controller, used in Hold, Takeoff, Land and Return.

A PX4-like cascade: position error to a limited velocity setpoint, velocity PI to an
acceleration, acceleration plus gravity to a tilt-limited thrust vector, and that to an
attitude setpoint and a normalised thrust through the hover-thrust parameter. The integral
absorbs the difference between the true and the nominal mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .plant import GRAVITY
from .quat import Quat, Vec, from_two_vectors_up

POS_GAIN_XY, POS_GAIN_Z = 0.6, 1.0
VEL_GAIN_XY, VEL_GAIN_Z = 0.9, 4.0  # below the attitude loop bandwidth (1/0.4 s)
VEL_INT_XY, VEL_INT_Z = 0.4, 2.0
THRUST_MIN, THRUST_MAX = 0.08, 0.95


@dataclass
class PositionTarget:
    """What to track: a position, optionally overriding the vertical speed (landing)."""

    position: Vec
    yaw: float
    climb_limit: float
    descent_limit: float
    xy_speed_limit: float
    vertical_speed: float | None = None  # commanded vz (ENU), replaces the z position loop


class PositionController:
    def __init__(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def update(self, dt: float, target: PositionTarget, position: Vec, velocity: Vec,
               hover_thrust: float, tilt_max: float) -> tuple[Quat, float]:
        """Attitude setpoint (ENU/FLU) and normalised thrust for one control step."""
        px, py, pz = position
        tx, ty, tz = target.position
        vx_sp = POS_GAIN_XY * (tx - px)
        vy_sp = POS_GAIN_XY * (ty - py)
        speed = math.hypot(vx_sp, vy_sp)
        if speed > target.xy_speed_limit:
            s = target.xy_speed_limit / speed
            vx_sp, vy_sp = vx_sp * s, vy_sp * s
        if target.vertical_speed is not None:
            vz_sp = target.vertical_speed
        else:
            vz_sp = POS_GAIN_Z * (tz - pz)
        vz_sp = max(-target.descent_limit, min(target.climb_limit, vz_sp))
        vx, vy, vz = velocity
        ex, ey, ez = vx_sp - vx, vy_sp - vy, vz_sp - vz
        i = self.integral
        ax = VEL_GAIN_XY * ex + i[0]
        ay = VEL_GAIN_XY * ey + i[1]
        az = VEL_GAIN_Z * ez + i[2] + GRAVITY
        # tilt limit: the horizontal part may not exceed tan(tilt_max) of the vertical one
        az = max(0.2 * GRAVITY, az)
        horizontal = math.hypot(ax, ay)
        limit = math.tan(tilt_max) * az
        saturated = horizontal > limit
        if saturated:
            ax, ay = ax * limit / horizontal, ay * limit / horizontal
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        thrust = norm / GRAVITY * hover_thrust
        thrust_saturated = not (THRUST_MIN < thrust < THRUST_MAX)
        thrust = max(THRUST_MIN, min(THRUST_MAX, thrust))
        if not saturated:
            i[0] += VEL_INT_XY * ex * dt
            i[1] += VEL_INT_XY * ey * dt
        if not thrust_saturated:
            i[2] += VEL_INT_Z * ez * dt
        for k in range(3):
            i[k] = max(-3.0, min(3.0, i[k]))
        attitude = from_two_vectors_up((ax / norm, ay / norm, az / norm), target.yaw)
        return attitude, thrust
