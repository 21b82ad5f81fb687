"""Two corrections the paper's NMPC leaves out: reference feed-forward and delay compensation.

Feed-forward: the paper's cost pulls roll and pitch (states and inputs) towards zero and the
thrust towards hover, so on every curve of the print and against every estimated disturbance the
optimiser trades position error for "level" attitude it cannot have. Here the attitude and thrust
references are the ones that produce the reference's own acceleration against the estimated
disturbance and the model's drag, so the cost is zero on the reference, not beside it.

Delay compensation: a state measured ``delay`` ago (motion capture and link latency) is
predicted forward through the prediction model with the inputs the vehicle is flying over that
interval (those already sent), so the NMPC plans from where the vehicle is when its input lands.

Tip compensation: the extruder hangs ``tip_length`` along the thrust axis, so a vehicle tilted to
hold against the wind or to follow a curve swings its tip off the bead by ``tip_length`` times the
tilt. The body reference is moved so that, at the feed-forward attitude, the tip is on the bead.
"""

from __future__ import annotations

import numpy as np

from .model import ModelParameters, continuous_dynamics
from .reference import ReferenceTrajectory


def feedforward_reference(reference: ReferenceTrajectory, t: float, dt: float, horizon: int,
                          model: ModelParameters, d: np.ndarray,
                          u_min: np.ndarray, u_max: np.ndarray,
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Roll/pitch references (N, 2) for the states at ``t + dt .. t + N dt`` and the input
    reference ``[T, roll_ref, pitch_ref]`` of the first step, from the reference acceleration.

    The acceleration is the reference velocity's central difference; the specific force is
    ``a + g e_z + A v - d``, whose direction gives roll and pitch (``model.rotation_matrix``) and
    whose length the thrust, all clipped to the input bounds."""
    times = t + dt * np.arange(0, horizon + 2)
    _, v = reference.sample(times)
    v = np.asarray(v, dtype=float)
    a = (v[2:] - v[:-2]) / (2.0 * dt)  # at t + dt .. t + N dt
    vel = v[1:-1]
    force = a + np.array([0.0, 0.0, model.gravity]) + np.asarray(model.drag) * vel \
        - np.asarray(d, dtype=float)
    thrust = np.linalg.norm(force, axis=1)
    roll = -np.arcsin(np.clip(force[:, 1] / np.maximum(thrust, 1e-9), -1.0, 1.0))
    pitch = np.arctan2(force[:, 0], force[:, 2])
    angles = np.column_stack([np.clip(roll, u_min[1] * model.k_roll, u_max[1] * model.k_roll),
                              np.clip(pitch, u_min[2] * model.k_pitch,
                                      u_max[2] * model.k_pitch)])
    # the input that holds the first step's attitude (first-order loops: u = angle / K)
    u_ref = np.array([np.clip(thrust[0], u_min[0], u_max[0]),
                      angles[0, 0] / model.k_roll, angles[0, 1] / model.k_pitch])
    return angles, u_ref


def thrust_axes(angles: np.ndarray) -> np.ndarray:
    """Unit thrust axes (k, 3) of (roll, pitch) rows, as ``model.rotation_matrix`` defines them."""
    roll, pitch = angles[:, 0], angles[:, 1]
    return np.column_stack([np.sin(pitch) * np.cos(roll), -np.sin(roll),
                            np.cos(pitch) * np.cos(roll)])


def predict_forward(x: np.ndarray, inputs: list[tuple[float, np.ndarray]], delay: float,
                    model: ModelParameters, d: np.ndarray, step: float = 0.01) -> np.ndarray:
    """State ``delay`` seconds after ``x`` under ``inputs`` [(offset from now at which each
    starts acting, u)], earliest first (the first one acting from offset <= 0), with the
    disturbance ``d`` added to the acceleration; Euler steps of at most ``step``."""
    x = np.asarray(x, dtype=float).copy()
    if delay <= 0.0 or not inputs:
        return x
    d = np.asarray(d, dtype=float)
    n = max(1, int(np.ceil(delay / step)))
    h = delay / n
    k = 0
    for i in range(n):
        s = (i + 0.5) * h
        while k + 1 < len(inputs) and inputs[k + 1][0] <= s:
            k += 1
        dx = continuous_dynamics(x, inputs[k][1], model)
        dx[3:6] += d
        x = x + h * dx
    return x
