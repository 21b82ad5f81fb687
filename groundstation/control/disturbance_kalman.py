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


def model_acceleration(model: ModelParameters, x: np.ndarray,
                       thrust: float) -> tuple[float, float, float]:
    """Equation (1)'s acceleration for state ``x`` and mass-normalised thrust (no disturbance)."""
    roll, pitch = float(x[6]), float(x[7])
    cr = math.cos(roll)
    drag = model.drag
    return (thrust * math.sin(pitch) * cr - drag[0] * float(x[3]),
            -thrust * math.sin(roll) - drag[1] * float(x[4]),
            thrust * math.cos(pitch) * cr - model.gravity - drag[2] * float(x[5]))


class KalmanDisturbanceEstimator:
    """Three per-axis Kalman filters of ``[v, b, g]``; see the module docstring.

    The axes share the transition, the noises and hence the covariance (it does not depend on
    the measurements), so one symmetric 3x3 covariance serves all three; written out in scalar
    arithmetic because it runs on every odometry sample (about 10 us instead of 0.5 ms with
    numpy's per-call overhead on 3x3 matrices)."""

    def __init__(self, model: ModelParameters, tuning: GustModel) -> None:
        self.model = model
        self.tuning = tuning
        self.reset()

    def reset(self) -> None:
        self.v = [0.0, 0.0, 0.0]
        self.b = [0.0, 0.0, 0.0]
        self.g = [0.0, 0.0, 0.0]
        # covariance entries p00 p01 p02 p11 p12 p22 (v, b, g)
        self.p = [1e-2, 0.0, 0.0, 1.0, 0.0, self.tuning.gust_std ** 2]
        self._t: float | None = None
        self._x: np.ndarray | None = None
        self._inputs: deque[tuple[float, float]] = deque(maxlen=16)  # (t acting, thrust)

    @property
    def d(self) -> np.ndarray:
        """The current estimate ``b + g`` (ENU, m/s^2), limited."""
        lim = self.tuning.limit
        return np.clip(np.add(self.b, self.g), -lim, lim)

    def applied(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """Input ``u`` was sent at ``t`` (acts from ``t + input_delay``)."""
        self._inputs.append((float(t) + self.tuning.input_delay, float(u[0])))

    def thrust_at(self, t: float) -> float | None:
        """The thrust the vehicle was flying at ``t`` (None before the first input acts)."""
        for t_act, value in reversed(self._inputs):
            if t_act <= t + 1e-9:
                return value
        return None

    def observe(self, t: float, x: np.ndarray) -> None:
        """Filter one measured state (every odometry sample may be given)."""
        if self._t is not None and t <= self._t:
            return  # old or repeated sample
        if self._t is None or self._x is None or t - self._t > MAX_GAP:
            self._restart(t, x)
            return
        dt = t - self._t
        thrust = self.thrust_at(0.5 * (t + self._t))
        if thrust is None:
            self._restart(t, x)
            return
        a0 = model_acceleration(self.model, self._x, thrust)
        a1 = model_acceleration(self.model, x, thrust)
        self._step(dt, (0.5 * (a0[0] + a1[0]), 0.5 * (a0[1] + a1[1]), 0.5 * (a0[2] + a1[2])),
                   (float(x[3]), float(x[4]), float(x[5])))
        self._t, self._x = t, x

    def estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """Update with the state measured at ``t``; returns the disturbance estimate d."""
        self.observe(t, x)
        return self.d

    # -- the filter ------------------------------------------------------------------------------
    def _restart(self, t: float, x: np.ndarray) -> None:
        """Keep the disturbance, re-seat the velocity on the measurement."""
        self.v = [float(x[3]), float(x[4]), float(x[5])]
        p = self.p
        self.p = [self.tuning.velocity_noise ** 2, 0.0, 0.0, p[3], p[4], p[5]]
        self._t, self._x = t, x

    def _step(self, dt: float, a: tuple[float, float, float],
              v_meas: tuple[float, float, float]) -> None:
        """Predict over ``dt`` with the model acceleration ``a``, then update with ``v_meas``."""
        tu = self.tuning
        phi = math.exp(-dt / tu.gust_time)
        c = tu.gust_time * (1.0 - phi)  # v gains dt * b and the integral of g over the step
        p00, p01, p02, p11, p12, p22 = self.p
        # F P F^T + Q with F = [[1, dt, c], [0, 1, 0], [0, 0, phi]]
        a00 = p00 + dt * p01 + c * p02
        a01 = p01 + dt * p11 + c * p12
        a02 = p02 + dt * p12 + c * p22
        n00 = a00 + dt * a01 + c * a02 + tu.accel_noise ** 2 * dt
        n01 = a01
        n02 = phi * a02
        n11 = p11 + tu.bias_rate ** 2 * dt
        n12 = phi * p12
        n22 = phi * phi * p22 + tu.gust_std ** 2 * (1.0 - phi * phi)
        # measurement of v: gain K = P H^T / (H P H^T + r)
        s = n00 + tu.velocity_noise ** 2
        k0, k1, k2 = n00 / s, n01 / s, n02 / s
        self.p = [n00 - k0 * n00, n01 - k0 * n01, n02 - k0 * n02,
                  n11 - k1 * n01, n12 - k1 * n02, n22 - k2 * n02]
        v, b, g = self.v, self.b, self.g
        for i in range(3):
            pred = v[i] + dt * (a[i] + b[i]) + c * g[i]
            g_pred = phi * g[i]
            innovation = v_meas[i] - pred
            v[i] = pred + k0 * innovation
            b[i] += k1 * innovation
            g[i] = g_pred + k2 * innovation
