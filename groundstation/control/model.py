"""The paper's UAV prediction model (equation (1)), its constants and its attitude convention.

State ``x = [px, py, pz, vx, vy, vz, roll, pitch]`` in the world ENU frame (x east, y north,
z up); input ``u = [T, roll_ref, pitch_ref]`` with ``T`` the mass-normalised thrust (m/s^2).

Attitude convention (the one place it is defined): yaw is held at zero and

    R(roll, pitch) = R_y(pitch) @ R_x(roll)

with ``R_x``/``R_y`` the right-handed elementary rotations about the world x (east) and y (north)
axes. The thrust acceleration is ``R @ [0, 0, T]`` =
``T * [sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll)]``: a positive pitch accelerates
towards +x (east), a positive roll towards -y (south). Gravity acts along -z, so the paper's
``+G`` term is ``[0, 0, -g]`` in ENU. Roll and pitch follow first-order responses to their
references with gains ``K`` and time constants ``tau``. The model is discretised by forward
Euler with the sampling time ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mission.schema import NmpcSettings

STATE_SIZE = 8
INPUT_SIZE = 3


@dataclass(frozen=True)
class ModelParameters:
    """Physical constants of equation (1) plus the sampling time."""

    dt: float = 0.05
    drag: tuple[float, float, float] = (0.1, 0.1, 0.2)
    tau_roll: float = 0.4
    tau_pitch: float = 0.47
    k_roll: float = 1.0
    k_pitch: float = 1.0
    gravity: float = 9.81

    @classmethod
    def from_settings(cls, settings: NmpcSettings) -> ModelParameters:
        return cls(
            dt=float(settings.dt),
            drag=(float(settings.drag[0]), float(settings.drag[1]), float(settings.drag[2])),
            tau_roll=float(settings.tau_roll),
            tau_pitch=float(settings.tau_pitch),
            k_roll=float(settings.k_roll),
            k_pitch=float(settings.k_pitch),
            gravity=float(settings.gravity),
        )

    def as_array(self) -> np.ndarray:
        """Packed for the compiled kernels: [dt, Ax, Ay, Az, tau_r, tau_p, K_r, K_p, g, d (3)]
        with ``d`` the additive acceleration disturbance, zero here (see ``disturbance.py``)."""
        return np.array([self.dt, *self.drag, self.tau_roll, self.tau_pitch, self.k_roll,
                         self.k_pitch, self.gravity, 0.0, 0.0, 0.0], dtype=np.float64)

    @property
    def hover_input(self) -> np.ndarray:
        return np.array([self.gravity, 0.0, 0.0])


def rotation_matrix(roll: float, pitch: float) -> np.ndarray:
    """R(roll, pitch) = R_y(pitch) R_x(roll), body to world ENU (yaw zero)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    r_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    r_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return r_y @ r_x


def continuous_dynamics(x: np.ndarray, u: np.ndarray, model: ModelParameters) -> np.ndarray:
    """dx/dt of equation (1) for one state and input."""
    thrust = rotation_matrix(x[6], x[7]) @ np.array([0.0, 0.0, u[0]])
    accel = thrust - np.array([0.0, 0.0, model.gravity]) - np.asarray(model.drag) * x[3:6]
    return np.concatenate([
        x[3:6],
        accel,
        [(model.k_roll * u[1] - x[6]) / model.tau_roll,
         (model.k_pitch * u[2] - x[7]) / model.tau_pitch],
    ])


def euler_step(x: np.ndarray, u: np.ndarray, model: ModelParameters) -> np.ndarray:
    """One forward-Euler step of length ``dt`` (the NMPC's prediction model)."""
    return np.asarray(x, dtype=float) + model.dt * continuous_dynamics(x, u, model)
