"""Offset-free tracking: estimate the acceleration the paper's model does not explain.

The prediction model of equation (1) knows neither the true mass (10 % heavier with a full
material load), nor the true drag, nor the wind, nor the inner attitude loop's exact response;
without correction the NMPC settles with a constant offset (decimetres in z for a 10 % mass
error). The observer compares each measured velocity with the model's one-step prediction from
the previous measured state and applied input, and integrates the innovation into an additive
acceleration ``d`` (ENU, m/s^2) that the NMPC then uses in its prediction. Gains and limits are
mission settings (``[nmpc] disturbance_gain``, ``disturbance_limit``).
"""

from __future__ import annotations

import numpy as np

from .model import ModelParameters


class DisturbanceObserver:
    """First-order integrating observer of an additive acceleration disturbance."""

    def __init__(self, model: ModelParameters, gain: float, limit: float) -> None:
        self.model = model
        self.gain = float(gain)
        self.limit = float(limit)
        self.d = np.zeros(3)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self.d[:] = 0.0
        self._last = None

    def estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """Update with the state measured at ``t``; returns the disturbance estimate d."""
        x = np.asarray(x, dtype=float)
        if self._last is not None:
            t0, x0, u0 = self._last
            dt = t - t0
            if 0.0 < dt < 0.5:  # skip gaps (dropouts, pauses): the prediction is meaningless
                predicted = self._acceleration(x0, u0) + self.d
                measured = (x[3:6] - x0[3:6]) / dt
                innovation = measured - predicted
                self.d = np.clip(self.d + self.gain * innovation, -self.limit, self.limit)
        return self.d.copy()

    def applied(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The input ``u`` was sent at ``t`` from state ``x``: the next estimate predicts it."""
        self._last = (t, np.asarray(x, dtype=float).copy(), np.asarray(u, dtype=float).copy())

    def _acceleration(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        m = self.model
        roll, pitch = x[6], x[7]
        thrust = u[0]
        return np.array([
            thrust * np.sin(pitch) * np.cos(roll) - m.drag[0] * x[3],
            -thrust * np.sin(roll) - m.drag[1] * x[4],
            thrust * np.cos(pitch) * np.cos(roll) - m.gravity - m.drag[2] * x[5],
        ])
