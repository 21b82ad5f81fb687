"""A Kalman filter of the disturbance acceleration with a gust model, tuned per second.

Why: the integrating observer (``disturbance.py``) corrects by a fixed fraction of the innovation
per control step, so its time constant changes with the control rate and it differentiates noisy
velocities at one rate only. Wind gusts are what limit tracking in the emulator (a first-order
Gauss-Markov wind, 2 s correlation), so this filter models the disturbance as it is:

    d = b + g,   b' = w_b (a slow bias: mass, drag, the thrust calibration),
                 g' = -g / tau_g + w_g (gusts, stationary std ``gust_std``)

and, per world axis, filters the state ``[v, b, g]`` with the velocity measured by the motion
capture: ``v' = a_model(x, u) + b + g + w_v``. Every covariance is per second and the transition
is discretised with the measured sample interval, so the estimate does not depend on the control
rate; it may be fed every odometry sample (``observe``), not only those the controller uses.

``a_model`` is the prediction model's acceleration (equation (1) without the disturbance) with
the measured attitude and the thrust in effect; the input sent at ``t`` acts from
``t + input_delay`` (the link and the vehicle's own latency), so the filter knows which input the
vehicle was flying while a sample was taken. Same small interface as the integrating observer:
``estimate(t, x) -> d``, ``applied(t, x, u)``, ``reset()``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .model import ModelParameters

MAX_GAP = 0.5  # s: after a longer gap (dropout, pause) the velocity is re-initialised


@dataclass(frozen=True)
class GustModel:
    """Per-second tuning of :class:`KalmanDisturbanceEstimator` (SI units)."""

    gust_std: float = 0.3  # m/s^2, stationary std of the gust acceleration
    gust_time: float = 1.5  # s, its correlation time
    bias_rate: float = 0.05  # m/s^2 per sqrt(s): random-walk intensity of the slow bias
    accel_noise: float = 0.01  # m/s^2 per sqrt(Hz): unmodelled fast acceleration (attitude loop)
    velocity_noise: float = 0.01  # m/s, std of a measured velocity
    limit: float = 6.0  # m/s^2, the largest disturbance estimate returned
    input_delay: float = 0.0  # s from sending an input to the vehicle flying it


def model_acceleration(model: ModelParameters, x: np.ndarray, thrust: float) -> np.ndarray:
    """Equation (1)'s acceleration for state ``x`` and mass-normalised thrust (no disturbance)."""
    roll, pitch = x[6], x[7]
    return np.array([
        thrust * math.sin(pitch) * math.cos(roll) - model.drag[0] * x[3],
        -thrust * math.sin(roll) - model.drag[1] * x[4],
        thrust * math.cos(pitch) * math.cos(roll) - model.gravity - model.drag[2] * x[5],
    ])


class KalmanDisturbanceEstimator:
    """Three independent per-axis Kalman filters of ``[v, b, g]``; see the module docstring."""

    def __init__(self, model: ModelParameters, tuning: GustModel) -> None:
        self.model = model
        self.tuning = tuning
        self.reset()

    def reset(self) -> None:
        self.s = np.zeros((3, 3))  # per axis: v, b, g
        self.p = np.tile(np.diag([1e-2, 1.0, self.tuning.gust_std ** 2]), (3, 1, 1))
        self._t: float | None = None
        self._x: np.ndarray | None = None
        self._inputs: deque[tuple[float, float]] = deque(maxlen=64)  # (t acting, thrust)

    @property
    def d(self) -> np.ndarray:
        """The current estimate ``b + g`` (ENU, m/s^2), limited."""
        lim = self.tuning.limit
        return np.clip(self.s[:, 1] + self.s[:, 2], -lim, lim)

    def applied(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """Input ``u`` was sent at ``t`` (acts from ``t + input_delay``)."""
        self._inputs.append((float(t) + self.tuning.input_delay, float(u[0])))

    def thrust_at(self, t: float) -> float | None:
        """The thrust the vehicle was flying at ``t`` (None before the first input)."""
        thrust = None
        for t_act, value in self._inputs:
            if t_act > t + 1e-9:
                break
            thrust = value
        return thrust

    def observe(self, t: float, x: np.ndarray) -> None:
        """Filter one measured state (every odometry sample may be given)."""
        x = np.asarray(x, dtype=float)
        if self._t is not None and t <= self._t:
            return  # old or repeated sample
        if self._t is None or t - self._t > MAX_GAP or not self._inputs:
            self._restart(t, x)
            return
        dt = t - self._t
        thrust = self.thrust_at(0.5 * (t + self._t))
        if thrust is None:
            self._restart(t, x)
            return
        a = 0.5 * (model_acceleration(self.model, self._x, thrust)
                   + model_acceleration(self.model, x, thrust))
        self._predict(dt, a)
        self._update(x[3:6])
        self._t, self._x = t, x.copy()

    def estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """Update with the state measured at ``t``; returns the disturbance estimate d."""
        self.observe(t, x)
        return self.d.copy()

    # -- the filter ------------------------------------------------------------------------------
    def _restart(self, t: float, x: np.ndarray) -> None:
        """Keep the disturbance, re-seat the velocity on the measurement."""
        self.s[:, 0] = x[3:6]
        self.p[:, 0, :] = 0.0
        self.p[:, :, 0] = 0.0
        self.p[:, 0, 0] = self.tuning.velocity_noise ** 2
        self._t, self._x = t, x.copy()

    def _predict(self, dt: float, a: np.ndarray) -> None:
        tu = self.tuning
        phi = math.exp(-dt / tu.gust_time)
        # v gains dt * b and the integral of g over the step
        f = np.array([[1.0, dt, tu.gust_time * (1.0 - phi)],
                      [0.0, 1.0, 0.0],
                      [0.0, 0.0, phi]])
        q = np.diag([tu.accel_noise ** 2 * dt, tu.bias_rate ** 2 * dt,
                     tu.gust_std ** 2 * (1.0 - phi * phi)])
        self.s = self.s @ f.T
        self.s[:, 0] += dt * a
        self.p = f @ self.p @ f.T + q

    def _update(self, v: np.ndarray) -> None:
        r = self.tuning.velocity_noise ** 2
        innovation = v - self.s[:, 0]
        s = self.p[:, 0, 0] + r  # (3,)
        k = self.p[:, :, 0] / s[:, None]  # (3, 3) gain per axis
        self.s += k * innovation[:, None]
        self.p -= k[:, :, None] * self.p[:, 0, None, :]
