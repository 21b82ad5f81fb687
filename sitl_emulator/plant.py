"""Rigid-body quadrotor dynamics in the ENU world with an FLU body.

Deliberately richer than the ground station's NMPC model (which is a point mass with
first-order roll and pitch): attitude dynamics through the autopilot's inner loops and the
true inertia, yaw, first-order motor lag on thrust and torque, thrust scaled by the
battery's sag and the motors' strength, linear and quadratic drag against the wind, a mass that
changes as material is deposited, and a floor the vehicle rests on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import attitude_control
from .quat import (
    IDENTITY,
    Quat,
    Vec,
    from_euler,
    from_rotation_vector,
    multiply,
    normalize,
    rotate,
    tilt,
    yaw_of,
)

GRAVITY = 9.80665
MOTOR_TIME_CONSTANT = 0.03  # s
LINEAR_DRAG = 0.10  # 1/s, nominal, per unit mass
QUADRATIC_DRAG = 0.04  # 1/m, nominal, per unit mass
GROUND_FRICTION_TIME = 0.05  # s, how fast a resting vehicle stops sliding


@dataclass
class PlantParameters:
    """Physical constants of one vehicle (true values, not what the controller assumes)."""

    nominal_mass: float
    hover_thrust: float
    inertia_nominal: Vec
    mass_factor: float = 1.0
    inertia_factor: float = 1.0
    drag_factor: float = 1.0
    motor_factor: float = 1.0
    hover_power: float = 250.0
    hover_mass: float = 0.0  # mass that hover_thrust hovers; 0: nominal_mass

    @property
    def dry_mass(self) -> float:
        return self.nominal_mass * self.mass_factor

    @property
    def nominal_weight(self) -> float:
        """Thrust at hover_thrust with a full pack (N): the throttle's calibration."""
        return (self.hover_mass or self.nominal_mass) * GRAVITY


class QuadrotorPlant:
    """The true state of one vehicle and its integration step."""

    def __init__(self, params: PlantParameters, position: Vec, yaw: float) -> None:
        self.p = params
        self.position: Vec = position
        self.velocity: Vec = (0.0, 0.0, 0.0)
        self.attitude: Quat = from_euler(0.0, 0.0, yaw)
        self.rates: Vec = (0.0, 0.0, 0.0)
        self.thrust = 0.0  # N, collective, after motor lag
        self.torque: Vec = (0.0, 0.0, 0.0)  # N m, after motor lag
        self.acceleration: Vec = (0.0, 0.0, 0.0)  # specific force felt in the world frame
        self.floor = position[2]
        self.on_ground = True
        self.ground_time = 1.0  # s resting on the floor
        self.motor_power = 0.0
        self.inertia = tuple(j * params.inertia_factor for j in params.inertia_nominal)

    def step(self, dt: float, thrust_norm: float, attitude_sp: Quat | None, rate_sp: Vec | None,
             armed: bool, wind: Vec, battery_factor: float, extra_mass: float) -> None:
        """Advance ``dt`` seconds under one attitude (or rate) and normalised-thrust command."""
        p = self.p
        q = self.attitude
        w = self.rates
        mass = p.dry_mass + extra_mass
        # --- autopilot inner loops -> commanded thrust and torque
        if armed:
            if attitude_sp is not None:
                rsp = attitude_control.rate_setpoint(q, attitude_sp)
            elif rate_sp is not None:
                rsp = attitude_control.limit_rates(rate_sp)
            else:
                rsp = (0.0, 0.0, 0.0)
            tau_cmd = attitude_control.torque_command(rsp, w, p.inertia_nominal)
            t = min(1.0, max(0.0, thrust_norm))
            f_cmd = t / p.hover_thrust * p.nominal_weight * p.motor_factor * battery_factor
        else:
            tau_cmd = (0.0, 0.0, 0.0)
            f_cmd = 0.0
        # --- motor lag (exact first-order discretisation)
        a = 1.0 - math.exp(-dt / MOTOR_TIME_CONSTANT)
        self.thrust += a * (f_cmd - self.thrust)
        tq = self.torque
        tq = (tq[0] + a * (tau_cmd[0] - tq[0]), tq[1] + a * (tau_cmd[1] - tq[1]),
              tq[2] + a * (tau_cmd[2] - tq[2]))
        self.torque = tq
        ratio = max(0.0, self.thrust) / p.nominal_weight
        self.motor_power = p.hover_power * ratio * math.sqrt(ratio) if armed else 0.0
        # --- rotational dynamics with the true inertia (Euler's equations)
        jx, jy, jz = self.inertia
        wx, wy, wz = w
        wx += dt * (tq[0] - (jz - jy) * wy * wz) / jx
        wy += dt * (tq[1] - (jx - jz) * wz * wx) / jy
        wz += dt * (tq[2] - (jy - jx) * wx * wy) / jz
        # --- translational dynamics: thrust, gravity, drag against the air
        fx, fy, fz = rotate(q, (0.0, 0.0, self.thrust))
        vx, vy, vz = self.velocity
        rx, ry, rz = vx - wind[0], vy - wind[1], vz - wind[2]
        speed = math.sqrt(rx * rx + ry * ry + rz * rz)
        k = p.drag_factor * p.nominal_mass * (LINEAR_DRAG + QUADRATIC_DRAG * speed)
        ax = (fx - k * rx) / mass
        ay = (fy - k * ry) / mass
        az = (fz - k * rz) / mass - GRAVITY
        self.acceleration = (ax, ay, az + GRAVITY)
        # --- the floor: resting, lifting off, touching down
        px, py, pz = self.position
        if self.on_ground:
            if az <= 0.0:
                # the floor holds it; friction stops any sliding, attitude rests as it is
                decay = math.exp(-dt / GROUND_FRICTION_TIME)
                self.velocity = (vx * decay, vy * decay, 0.0)
                self.position = (px + vx * decay * dt, py + vy * decay * dt, self.floor)
                self.rates = (0.0, 0.0, 0.0) if not armed else (0.0, 0.0, wz * decay)
                if armed and abs(wz) > 0.0:
                    self.attitude = normalize(multiply(q, from_rotation_vector(0.0, 0.0, wz * dt)))
                self.acceleration = (0.0, 0.0, GRAVITY)
                self.ground_time += dt
                return
            self.on_ground = False
            self.ground_time = 0.0
        vx += ax * dt
        vy += ay * dt
        vz += az * dt
        px += vx * dt
        py += vy * dt
        pz += vz * dt
        self.rates = (wx, wy, wz)
        self.attitude = normalize(multiply(q, from_rotation_vector(wx * dt, wy * dt, wz * dt)))
        if pz <= self.floor and vz <= 0.0:
            self._touch_down(px, py)
            return
        self.position = (px, py, pz)
        self.velocity = (vx, vy, vz)

    def _touch_down(self, px: float, py: float) -> None:
        """Landing gear meets the floor: vertical motion stops and the vehicle sits level."""
        self.position = (px, py, self.floor)
        vx, vy, _ = self.velocity
        self.velocity = (vx, vy, 0.0)
        self.attitude = from_euler(0.0, 0.0, yaw_of(self.attitude))
        self.rates = (0.0, 0.0, 0.0)
        self.on_ground = True
        self.ground_time = 0.0

    # --- helpers for tests and scenario set-up -------------------------------------------
    def place(self, position: Vec, attitude: Quat = IDENTITY) -> None:
        """Teleport the vehicle (it rests on the floor if placed at or below it)."""
        self.position = position
        self.velocity = (0.0, 0.0, 0.0)
        self.attitude = attitude
        self.rates = (0.0, 0.0, 0.0)
        self.on_ground = position[2] <= self.floor
        self.ground_time = 1.0 if self.on_ground else 0.0

    @property
    def tilt(self) -> float:
        return tilt(self.attitude)
