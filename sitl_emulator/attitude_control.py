"""The autopilot's inner loops: attitude P control to body rates, rate P control to torque.

PX4 runs these on the vehicle; the ground station only sends attitude and thrust. They are
written against the *nominal* inertia, so a vehicle whose true inertia differs responds
faster or slower than its controller expects, as a real one does.
"""

from __future__ import annotations

import math

from .quat import Quat, Vec, conjugate, multiply

# 1/s, PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P: roll and pitch settle with the time constants the
# paper identified on its quadrotor (tau_roll 0.4 s, tau_pitch 0.47 s), so the paper's NMPC model
# fits the emulated vehicle up to the inner rate loop, motor lag and limits
ATTITUDE_GAIN = (1.0 / 0.4, 1.0 / 0.47, 2.8)
RATE_GAIN = (20.0, 20.0, 8.0)  # 1/s, closed-loop rate bandwidth with nominal inertia
RATE_LIMIT = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
ANGULAR_ACCEL_LIMIT = (60.0, 60.0, 10.0)  # rad/s^2 the motors can produce (nominal vehicle)


def rate_setpoint(q: Quat, q_sp: Quat) -> Vec:
    """Body rate setpoint (FLU, rad/s) that turns attitude q towards q_sp, rate limited."""
    ew, ex, ey, ez = multiply(conjugate(q), q_sp)
    if ew < 0.0:
        ex, ey, ez = -ex, -ey, -ez
    kx, ky, kz = ATTITUDE_GAIN
    lx, ly, lz = RATE_LIMIT
    return (
        max(-lx, min(lx, 2.0 * kx * ex)),
        max(-ly, min(ly, 2.0 * ky * ey)),
        max(-lz, min(lz, 2.0 * kz * ez)),
    )


def limit_rates(rates: Vec) -> Vec:
    lx, ly, lz = RATE_LIMIT
    return (max(-lx, min(lx, rates[0])), max(-ly, min(ly, rates[1])),
            max(-lz, min(lz, rates[2])))


def torque_command(rate_sp: Vec, rate: Vec, inertia_nominal: Vec) -> Vec:
    """Body torque (N m) the rate controller asks of the motors, saturated."""
    kx, ky, kz = RATE_GAIN
    ax, ay, az = ANGULAR_ACCEL_LIMIT
    jx, jy, jz = inertia_nominal
    return (
        jx * max(-ax, min(ax, kx * (rate_sp[0] - rate[0]))),
        jy * max(-ay, min(ay, ky * (rate_sp[1] - rate[1]))),
        jz * max(-az, min(az, kz * (rate_sp[2] - rate[2]))),
    )
