"""Which controller a mission's ``[nmpc]`` section asks for, and the estimator that goes with it.

Why one place: the pilot, the benchmarks and the tests must build the same estimator and
controller from the same settings. ``preset = "paper"`` restores the paper's controller exactly
(its horizon, weights, bounds and rate limit; no disturbance estimate, as the paper's model has
none; no feed-forward, no delay compensation) whatever else the section sets, so a tuned
mission can be flown as the paper did with one line.
"""

from __future__ import annotations

import dataclasses

from ..mission.schema import NmpcSettings
from .disturbance import DisturbanceObserver
from .disturbance_kalman import GustModel, KalmanDisturbanceEstimator
from .estimator import DisturbanceEstimator
from .model import ModelParameters

# the paper's NMPC (ICRA 2024): its model, weights, bounds and rate limit, no disturbance estimate
PAPER = {
    "dt": 0.05, "horizon": 40, "q_x": [15, 15, 25, 4, 4, 4, 8, 8], "q_u": [3, 15, 15],
    "q_du": [3, 15, 15], "u_min": [3.0, -0.2, -0.2], "u_max": [15.5, 0.2, 0.2],
    "rate_max": 0.04, "drag": [0.1, 0.1, 0.2], "tau_roll": 0.4, "tau_pitch": 0.47,
    "k_roll": 1.0, "k_pitch": 1.0, "gravity": 9.81, "disturbance_bandwidth": 0.0,
    "disturbance_limit": 6.0, "estimator": "integrator", "feedforward": False, "delay": 0.0,
    "tip_length": 0.0,
}


def effective(settings: NmpcSettings) -> NmpcSettings:
    """The settings the controller really uses (the preset applied)."""
    if settings.preset == "paper":
        return dataclasses.replace(settings, **PAPER)  # type: ignore[arg-type]  # a table
    return settings


def make_estimator(settings: NmpcSettings) -> DisturbanceEstimator:
    """The disturbance estimator ``settings.estimator`` names (``estimate``/``applied``)."""
    s = effective(settings)
    model = ModelParameters.from_settings(s)
    if s.estimator == "kalman":
        return KalmanDisturbanceEstimator(model, GustModel(
            gust_std=s.gust_std, gust_time=s.gust_time, bias_rate=s.bias_rate,
            accel_noise=s.accel_noise, velocity_noise=s.velocity_noise,
            limit=s.disturbance_limit, input_delay=s.delay))
    return DisturbanceObserver(model, s.disturbance_bandwidth, s.disturbance_limit)
