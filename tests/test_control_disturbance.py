"""The disturbance observer: per-second gain, and no wind-up across gaps, late or reordered
samples (groundstation/control/disturbance.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.control.disturbance import DisturbanceObserver
from groundstation.control.errors import ControlError
from groundstation.control.model import ModelParameters, continuous_dynamics

MODEL = ModelParameters()
HOVER = np.array([MODEL.gravity, 0.0, 0.0])


def hover_with(d_true: np.ndarray, x: np.ndarray, h: float) -> np.ndarray:
    """The state ``h`` later under hover input plus a true additive acceleration (exact for
    velocity: the attitude is held level)."""
    x = x.copy()
    a = continuous_dynamics(x, HOVER, MODEL)[3:6] + d_true
    x[0:3] += h * x[3:6] + 0.5 * h * h * a
    x[3:6] += h * a
    return x


def run(observer: DisturbanceObserver, d_true: np.ndarray, times: np.ndarray,
        x: np.ndarray | None = None) -> np.ndarray:
    """Sample a true flight at ``times``; returns the last true state (the estimate is
    ``observer.d``)."""
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]) if x is None else x
    t_prev = times[0]
    for t in times:
        x = hover_with(d_true, x, t - t_prev) if t > t_prev else x
        observer.estimate(t, x)
        observer.applied(t, x, HOVER)
        t_prev = t
    return x


@pytest.mark.parametrize("rate", [10.0, 20.0, 50.0])
def test_gain_is_per_second_whatever_the_sample_rate(rate: float) -> None:
    """After 1 s of a constant disturbance at gain 1/s the estimate has covered 1 - 1/e of it
    (within the discretisation), at any sampling rate."""
    d_true = np.array([0.3, -0.6, 1.2])
    obs = DisturbanceObserver(ModelParameters(dt=1.0 / rate), 1.0, 6.0)
    run(obs, d_true, np.arange(0.0, 1.0 + 1e-9, 1.0 / rate))
    d = obs.d
    expected = (1.0 - math.exp(-1.0)) * d_true
    np.testing.assert_allclose(d, expected, rtol=0.06)


def test_default_gain_is_the_former_per_step_gain_at_20_hz() -> None:
    """One 20 Hz update moves the estimate by 5 % of the innovation, as 0.05 per step did."""
    d_true = np.array([0.0, 0.0, 2.0])
    obs = DisturbanceObserver(MODEL, 1.0, 6.0)
    run(obs, d_true, np.array([0.0, 0.05]))
    d = obs.d
    # (the 0.5 % left is the drag over the interval, which the test's plant takes at its start)
    np.testing.assert_allclose(d, 0.05 * d_true, rtol=0.01, atol=1e-12)


def test_a_gap_leaves_the_estimate_where_it_was() -> None:
    """Samples lost for 0.4 s (or a stalled controller): the velocity change over the gap is not
    integrated as a disturbance; the next short interval updates again."""
    obs = DisturbanceObserver(MODEL, 1.0, 6.0)
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    obs.estimate(0.0, x0)
    obs.applied(0.0, x0, HOVER)
    # over the gap the vehicle was pushed hard (a collision, a hand, a gust the model never saw)
    x1 = x0.copy()
    x1[3:6] = [2.0, -2.0, 1.5]
    assert np.all(obs.estimate(0.4, x1) == 0.0)
    assert obs.stats.gaps == 1 and obs.stats.updates == 0
    obs.applied(0.4, x1, HOVER)
    x2 = hover_with(np.array([0.0, 0.0, 1.0]), x1, 0.05)
    d = obs.estimate(0.45, x2)
    assert obs.stats.updates == 1
    np.testing.assert_allclose(d, [0.0, 0.0, 0.05], atol=5e-4)  # drag: see above


def test_out_of_order_and_repeated_samples_change_nothing() -> None:
    obs = DisturbanceObserver(MODEL, 1.0, 6.0)
    d_true = np.array([0.5, 0.0, 0.0])
    x_true = run(obs, d_true, np.arange(0.0, 0.5, 0.05))
    before = obs.d.copy()
    stale = np.array([9.0, 9.0, 9.0, 5.0, 5.0, 5.0, 0.1, 0.1])
    np.testing.assert_array_equal(obs.estimate(0.2, stale), before)  # overtaken on the network
    np.testing.assert_array_equal(obs.estimate(0.45, stale), before)  # the same time again
    obs.applied(0.2, stale, np.array([15.0, 0.2, 0.2]))  # an input from an old state: ignored
    assert obs.stats.out_of_order == 2
    # the next in-order sample predicts from the newest one and its input, not the stale ones
    updates = obs.stats.updates
    obs.estimate(0.5, hover_with(d_true, x_true, 0.05))
    assert obs.stats.updates == updates + 1
    np.testing.assert_allclose(obs.d, before + 0.05 * (d_true - before), atol=1e-3)


def test_no_update_without_the_input_applied_from_the_previous_sample() -> None:
    """A sample on which no control step ran (a bridged gap, a hold) starts no prediction."""
    obs = DisturbanceObserver(MODEL, 1.0, 6.0)
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    obs.estimate(0.0, x)
    x1 = x.copy()
    x1[5] = -0.5  # falling: the model would blame a disturbance if it assumed hover input
    np.testing.assert_array_equal(obs.estimate(0.05, x1), np.zeros(3))
    assert obs.stats.unanchored == 1


def test_a_changing_attitude_is_not_taken_for_a_disturbance() -> None:
    """Roll moving at 1 rad/s with no disturbance at all: the trapezoidal prediction explains the
    velocity change; the start-of-interval prediction (the former one) saw ~0.25 m/s^2 in y."""
    obs = DisturbanceObserver(MODEL, 20.0, 6.0)  # high gain: the estimate shows any bias fast
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    h = 0.05
    for k in range(40):
        t = k * h
        obs.estimate(t, x)
        obs.applied(t, x, HOVER)
        roll0, roll1 = x[6], x[6] + h * 1.0
        # exact velocity change for roll linear in time, thrust g, drag on y
        ts = np.linspace(0.0, h, 201)
        ay = -MODEL.gravity * np.sin(roll0 + ts * 1.0)
        x = x.copy()
        x[4] = x[4] * math.exp(-MODEL.drag[1] * h) + np.trapezoid(ay, ts)
        x[5] += h * (MODEL.gravity * np.cos(0.5 * (roll0 + roll1)) - MODEL.gravity)
        x[6] = roll1
        if x[6] > 0.2:  # bounce between the input limits
            x[6] = 0.0
    assert abs(obs.d[1]) < 0.02


def test_limit_and_bad_settings() -> None:
    obs = DisturbanceObserver(MODEL, 20.0, 0.5)
    run(obs, np.array([3.0, -3.0, 3.0]), np.arange(0.0, 2.0, 0.05))
    np.testing.assert_allclose(obs.d, [0.5, -0.5, 0.5])
    with pytest.raises(ControlError, match="gain"):
        DisturbanceObserver(MODEL, -1.0, 1.0)
    with pytest.raises(ControlError, match="limit"):
        DisturbanceObserver(MODEL, 1.0, float("nan"))
