"""Offset-free tracking: estimate the acceleration the paper's model does not explain.

The prediction model of equation (1) knows neither the true mass (10 % heavier with a full
material load, then lighter as material is deposited), nor the true drag, nor the wind, nor the
inner attitude loop's exact response; without correction the NMPC settles with a constant offset
(decimetres in z for a 10 % mass error). The observer compares the velocity change measured over
one sample interval with the model's prediction over the same interval and integrates the
innovation into an additive acceleration ``d`` (ENU, m/s^2) that the NMPC then uses in its
prediction:

    d <- d + gain * h * (a_measured - a_model - d),    h = interval between the two samples

so ``gain`` is a bandwidth in 1/s (the estimate follows a step of the true disturbance with time
constant 1/gain) whatever the control rate; 1.0 1/s is the former 0.05 per step at 20 Hz.

Why the update is guarded: the innovation is only meaningful over one short interval from the
state and input the prediction started from. A sample that is older than the last one (overtaken
on the network), a gap (lost samples, a stalled or late controller, a pause) or an input that was
not recorded would otherwise be integrated as a disturbance: the estimate winds up and the NMPC
acts on it. Such samples only move the anchor forward; the estimate is kept as it was. The model
acceleration is averaged over both ends of the interval (trapezoid), so a roll or pitch that
changed during the interval is not mistaken for a disturbance.

The gain and limit are mission settings (``[nmpc] disturbance_bandwidth`` in 1/s,
``disturbance_limit``); the longest usable interval is two NMPC steps. The interface
(``estimate``, ``applied``, ``reset``) is all the pilot uses, so another estimator (a Kalman
filter) can take its place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ControlError
from .model import ModelParameters


@dataclass
class ObserverStats:
    """How many samples updated the estimate and why the others did not (for the log)."""

    updates: int = 0
    gaps: int = 0  # interval longer than ``max_interval``: prediction meaningless, skipped
    out_of_order: int = 0  # not newer than the previous sample: ignored
    unanchored: int = 0  # no input recorded since the previous sample


class DisturbanceObserver:
    """First-order integrating observer of an additive acceleration disturbance."""

    def __init__(self, model: ModelParameters, gain: float, limit: float,
                 max_interval: float | None = None) -> None:
        """``gain``: bandwidth (1/s); ``limit``: bound on each component (m/s^2);
        ``max_interval``: longest sample interval used for an update (s; default two model
        steps)."""
        if not (math.isfinite(gain) and gain >= 0.0):
            raise ControlError(f"disturbance observer: gain must be >= 0 (1/s), got {gain}")
        if not (math.isfinite(limit) and limit >= 0.0):
            raise ControlError(f"disturbance observer: limit must be >= 0, got {limit}")
        self.model = model
        self.gain = float(gain)
        self.limit = float(limit)
        self.max_interval = 2.0 * model.dt if max_interval is None else float(max_interval)
        if not self.max_interval > 0.0:
            raise ControlError("disturbance observer: max_interval must be > 0")
        self.d = np.zeros(3)
        self.stats = ObserverStats()
        self._anchor: tuple[float, np.ndarray, np.ndarray | None] | None = None

    def reset(self) -> None:
        """Forget the estimate and the anchor (a new flight, a serviced vehicle)."""
        self.d[:] = 0.0
        self._anchor = None

    def observe(self, t: float, x: np.ndarray) -> None:
        """A sample between control steps: ignored, the observer integrates over the model's
        step from one control step's input to the next state (see :meth:`estimate`)."""

    def estimate(self, t: float, x: np.ndarray) -> np.ndarray:
        """Update with the state measured at ``t`` (s, vehicle clock); returns the estimate d."""
        x = np.asarray(x, dtype=float)
        anchor = self._anchor
        if anchor is not None and not t > anchor[0]:
            self.stats.out_of_order += 1
            return self.d.copy()
        if not np.all(np.isfinite(x)) or not math.isfinite(t):
            return self.d.copy()
        if anchor is not None:
            t0, x0, u0 = anchor
            h = t - t0
            if u0 is None:
                self.stats.unanchored += 1
            elif h > self.max_interval:
                self.stats.gaps += 1
            else:
                predicted = 0.5 * (self._acceleration(x0, u0) + self._acceleration(x, u0))
                measured = (x[3:6] - x0[3:6]) / h
                innovation = measured - predicted - self.d
                step = min(1.0, self.gain * h)
                self.d = np.clip(self.d + step * innovation, -self.limit, self.limit)
                self.stats.updates += 1
        # until ``applied`` records the input sent from this sample, no prediction starts here
        self._anchor = (float(t), x.copy(), None)
        return self.d.copy()

    def applied(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The input ``u`` was sent at ``t`` from state ``x``: the next estimate predicts it.

        Ignored unless ``t`` is the time of the latest sample (an input computed from an older
        state does not describe the interval that starts at the newest one)."""
        anchor = self._anchor
        if anchor is not None and t < anchor[0]:
            return
        u = np.asarray(u, dtype=float)
        if not np.all(np.isfinite(u)):
            return
        self._anchor = (float(t), np.asarray(x, dtype=float).copy(), u.copy())

    def _acceleration(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Equation (1)'s translational acceleration without disturbance (ENU, m/s^2)."""
        m = self.model
        roll, pitch = x[6], x[7]
        thrust = u[0]
        return np.array([
            thrust * np.sin(pitch) * np.cos(roll) - m.drag[0] * x[3],
            -thrust * np.sin(roll) - m.drag[1] * x[4],
            thrust * np.cos(pitch) * np.cos(roll) - m.gravity - m.drag[2] * x[5],
        ])
