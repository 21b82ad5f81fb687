"""Disturbance estimators, feed-forward, delay compensation and the paper preset."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from groundstation.control import NmpcController, SquarePath
from groundstation.control.anticipation import feedforward_reference, predict_forward
from groundstation.control.disturbance import DisturbanceObserver
from groundstation.control.disturbance_kalman import GustModel, KalmanDisturbanceEstimator
from groundstation.control.model import ModelParameters, euler_step
from groundstation.control.presets import PAPER, effective, make_estimator
from groundstation.mission.schema import NmpcSettings

GOLDEN = Path(__file__).parent / "data" / "paper_controller_golden.npz"
MODEL = ModelParameters()


def open_loop(estimator: object, disturbance, rate: float, seconds: float, seed: int = 0,
              control_rate: float | None = None,
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly the prediction model plus a known disturbance d(t) with a fixed input, measuring the
    velocity with 1 cm/s noise at ``rate`` (every sample to ``observe`` when the estimator has
    it, as the pilot does) and estimating at ``control_rate`` (default: ``rate``); returns the
    control times, the estimates and the true disturbances."""
    rng = np.random.default_rng(seed)
    h = 0.002  # s, the plant's own step
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.02, -0.01])
    u = np.array([9.9, 0.02, -0.01])
    fine = dataclasses.replace(MODEL, dt=h)
    times, est, true = [], [], []
    every = round(1.0 / (rate * h))
    control_every = round(1.0 / ((control_rate or rate) * h))
    observe = getattr(estimator, "observe", None)
    for k in range(round(seconds / h)):
        t = k * h
        if k % every == 0:
            meas = x.copy()
            meas[3:6] += rng.normal(0.0, 0.01, 3)
            if observe is not None:
                observe(t, meas)
            if k % control_every == 0:
                times.append(t)
                est.append(estimator.estimate(t, meas))
                true.append(disturbance(t))
                estimator.applied(t, meas, u)
        x = euler_step(x, u, fine)
        x[3:6] += h * disturbance(t)
    return np.array(times), np.array(est), np.array(true)


def kalman(**changes: float) -> KalmanDisturbanceEstimator:
    return KalmanDisturbanceEstimator(MODEL, GustModel(**changes))


def test_kalman_finds_a_constant_disturbance_at_any_rate() -> None:
    d0 = np.array([0.4, -0.3, -0.9])  # wind and a 10 % heavier vehicle
    for rate in (20.0, 50.0, 100.0):
        t, est, _ = open_loop(kalman(), lambda _t: d0, rate, 8.0)
        settled = est[t > 4.0]
        np.testing.assert_allclose(settled.mean(axis=0), d0, atol=0.03)
        assert np.max(np.std(settled, axis=0)) < 0.08  # the noise it lets through


def test_kalman_estimate_does_not_depend_on_the_control_rate() -> None:
    """Odometry at 100 Hz, control at 20 or 50 Hz: the same estimate at the common instants
    (the filter's tuning is per second and it sees every sample); the integrating observer's
    bandwidth is per second too, so its estimate rises as fast at 50 Hz as at 20 Hz."""
    d0 = np.array([0.5, -0.2, 0.3])
    runs = {rate: open_loop(kalman(), lambda _t: d0, 100.0, 3.0, seed=3, control_rate=rate)
            for rate in (20.0, 50.0)}
    t20, e20, _ = runs[20.0]
    t50, e50, _ = runs[50.0]
    at50 = np.isin(np.round(t50, 6), np.round(t20, 6))
    at20 = np.isin(np.round(t20, 6), np.round(t50, 6))
    assert at20.sum() == 30
    np.testing.assert_allclose(e50[at50], e20[at20], atol=1e-12)
    obs = {rate: open_loop(DisturbanceObserver(MODEL, 1.0, 6.0), lambda _t: d0, 100.0, 3.0,
                           seed=3, control_rate=rate) for rate in (20.0, 50.0)}
    reached = {rate: r[1][:, 0] > 0.5 * d0[0] for rate, r in obs.items()}
    assert all(r.any() for r in reached.values())
    half = {rate: obs[rate][0][np.argmax(r)] for rate, r in reached.items()}
    assert abs(half[20.0] - half[50.0]) <= 0.1 * half[20.0]


def test_kalman_tracks_a_sinusoidal_gust_better_than_the_paper_observer() -> None:
    amp, period = 0.5, 3.0

    def gust(t: float) -> np.ndarray:
        s = amp * np.sin(2 * np.pi * t / period)
        return np.array([s, -0.5 * s, 0.2 * s])

    t, est, true = open_loop(kalman(), gust, 50.0, 12.0, seed=1)
    late = t > 3.0
    err = np.sqrt(np.mean((est[late] - true[late]) ** 2, axis=0))
    assert err[0] < 0.25 * amp  # within a quarter of the amplitude, RMS
    t2, est2, true2 = open_loop(DisturbanceObserver(MODEL, 0.05, 6.0), gust, 20.0, 12.0, seed=1)
    late2 = t2 > 3.0
    err2 = np.sqrt(np.mean((est2[late2] - true2[late2]) ** 2, axis=0))
    assert err[0] < err2[0]


def test_kalman_uses_the_input_the_vehicle_was_flying() -> None:
    """With an input delay, a thrust change only counts once it acts."""
    k = kalman(input_delay=0.1)
    x = np.zeros(8)
    k.applied(0.0, x, np.array([9.81, 0.0, 0.0]))
    k.applied(1.0, x, np.array([12.0, 0.0, 0.0]))
    assert k.thrust_at(1.05) == pytest.approx(9.81)
    assert k.thrust_at(1.1) == pytest.approx(12.0)
    assert kalman().thrust_at(0.0) is None


def test_feedforward_attitude_produces_the_reference_acceleration() -> None:
    class Circle:
        def sample(self, t):
            t = np.atleast_1d(t)
            w, r = 0.5, 1.0
            p = np.column_stack([r * np.cos(w * t), r * np.sin(w * t), np.ones_like(t)])
            v = np.column_stack([-r * w * np.sin(w * t), r * w * np.cos(w * t),
                                 np.zeros_like(t)])
            return p, v

    d = np.array([0.1, -0.2, -0.5])
    angles, u_ref = feedforward_reference(Circle(), 0.0, 0.05, 10, MODEL, d,
                                          np.array([3.0, -0.2, -0.2]), np.array([15.5, 0.2, 0.2]))
    t = 0.05 * np.arange(1, 11)
    a_ref = -0.25 * np.column_stack([np.cos(0.5 * t), np.sin(0.5 * t), np.zeros_like(t)])
    _, v = Circle().sample(t)
    for k in range(10):
        roll, pitch = angles[k]
        thrust_dir = np.array([np.sin(pitch) * np.cos(roll), -np.sin(roll),
                               np.cos(pitch) * np.cos(roll)])
        force = a_ref[k] + [0, 0, MODEL.gravity] + np.array(MODEL.drag) * v[k] - d
        np.testing.assert_allclose(thrust_dir, force / np.linalg.norm(force), atol=2e-4)
    assert u_ref[0] == pytest.approx(np.linalg.norm(
        a_ref[0] + [0, 0, MODEL.gravity] + np.array(MODEL.drag) * v[0] - d), rel=1e-3)


def test_predict_forward_follows_the_inputs_in_flight() -> None:
    x = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    hover = np.array([MODEL.gravity, 0.0, 0.0])
    same = predict_forward(x, [(0.0, hover)], 0.0, MODEL, np.zeros(3))
    np.testing.assert_array_equal(same, x)
    ahead = predict_forward(x, [(0.0, hover)], 0.05, MODEL, np.zeros(3))
    assert ahead[0] == pytest.approx(0.05 * np.exp(-0.1 * 0.025), rel=1e-3)
    # a climb input that starts acting after 30 ms changes only the last 20 ms
    climb = np.array([MODEL.gravity + 2.0, 0.0, 0.0])
    late = predict_forward(x, [(0.0, hover), (0.03, climb)], 0.05, MODEL, np.zeros(3))
    assert late[5] == pytest.approx(2.0 * 0.02, rel=0.05)


def test_paper_preset_reproduces_the_paper_controller_inputs() -> None:
    """Same states in, same inputs out as the paper's plain NMPC of the code before issues 16, 17
    and 21 (tests/data, computed with that code and no disturbance estimate)."""
    golden = np.load(GOLDEN)
    tuned = NmpcSettings(time_budget=10.0, horizon=20, q_x=[30] * 8, estimator="kalman",
                         feedforward=True, delay=0.03, disturbance_bandwidth=6.0)
    settings = dataclasses.replace(tuned, preset="paper")
    assert effective(settings).horizon == PAPER["horizon"] == 40
    ctrl = NmpcController(settings)
    obs = make_estimator(settings)
    assert isinstance(obs, DisturbanceObserver)
    ref = SquarePath(side=1.0, height=0.8, speed=0.3, hover_time=0.5)
    for t, x, u_gold in zip(golden["t"], golden["x"], golden["u"], strict=True):
        d = obs.estimate(float(t), x)
        u = ctrl.step(float(t), x, ref, disturbance=d).u
        obs.applied(float(t), x, u)
        np.testing.assert_allclose(u, u_gold, rtol=0, atol=1e-9)


def test_the_tuned_controller_flies_a_delayed_disturbed_square() -> None:
    """Kalman + feed-forward + delay compensation, closed loop on the model with 30 ms delay."""
    settings = NmpcSettings(time_budget=10.0, estimator="kalman", feedforward=True, delay=0.03)
    ctrl = NmpcController(settings)
    est = make_estimator(settings)
    ref = SquarePath(side=1.0, height=0.8, speed=0.3, hover_time=0.5)
    x = np.array([0.0, 0.0, 0.8, 0, 0, 0, 0, 0.0])
    queue = [np.array([MODEL.gravity, 0.0, 0.0])] * 3  # 30 ms at 100 Hz plant steps
    fine = dataclasses.replace(MODEL, dt=0.01)
    errs = []
    for k in range(800):
        t = 0.01 * k
        if k % 5 == 0:
            d = est.estimate(t, x)
            u = ctrl.step(t, x, ref, disturbance=d).u
            est.applied(t, x, u)
            queue.append(u)
        else:
            queue.append(queue[-1])
        x = euler_step(x, queue.pop(0), fine)
        x[3:6] += 0.01 * np.array([0.3, -0.2, -0.8])
        if t > 4.0:
            errs.append(ref.sample(np.array([t]))[0][0] - x[:3])
    err = np.abs(np.array(errs))
    assert np.percentile(err, 95, axis=0).max() < 0.05
