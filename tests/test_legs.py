"""Take-off and transit paths: continuous, speed- and acceleration-limited, end where asked."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.fleet.flight.legs import Leg, PolylinePath


def test_polyline_path_limits_and_ends() -> None:
    pts = np.array([[0, 0, 0], [0, 0, 1.5], [3, 0, 1.5], [3, 0.01, 1.5], [3, 2, 0.5]])
    path = PolylinePath(pts, speed=0.5, acceleration=0.4, hold_end=1.0)
    t = np.linspace(-1, path.duration + 2, 4000)
    p, v = path.sample(t)
    assert np.allclose(p[0], pts[0]) and np.allclose(p[-1], pts[-1])
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= 0.5 + 1e-9
    dt = t[1] - t[0]
    assert np.abs(np.diff(speed)).max() / dt <= 0.4 * 1.05
    # positions integrate the velocities (the reference is self-consistent for the NMPC)
    assert np.allclose(np.diff(p, axis=0), 0.5 * (v[1:] + v[:-1]) * dt, atol=2e-3)
    # corners are visited with zero speed
    for corner in pts[1:-1]:
        d = np.linalg.norm(p - corner, axis=1)
        assert d.min() < 1e-3
        assert speed[d.argmin()] < 0.05
    assert not path.extruding_at(1.0) and path.layer_at(1.0) == -1


def test_degenerate_paths() -> None:
    still = PolylinePath(np.array([[1.0, 2.0, 3.0]] * 3), speed=1.0, acceleration=1.0,
                         hold_end=2.0)
    assert still.duration == pytest.approx(2.0)
    p, v = still.sample(np.array([0.0, 1.0, 5.0]))
    assert np.allclose(p, [1, 2, 3]) and np.allclose(v, 0)
    short = PolylinePath(np.array([[0, 0, 0], [0, 0, 0.01]]), speed=1.0, acceleration=1.0)
    assert short.duration == pytest.approx(2 * np.sqrt(0.01))


def test_polyline_sampled_at_one_time_matches_the_vectorised_sample():
    # the scalar path the forecast takes every step gives what the array path gives
    rng = np.random.default_rng(3)
    pts = np.array([[0, 0, 0], [0, 0, 1.5], [2, 1, 1.5], [2, 1, 1.5], [2.05, 1, 0.2]])
    path = PolylinePath(pts, 0.6, 0.8, hold_end=0.5)
    times = np.concatenate([[-1.0, 0.0, path.duration, path.duration + 3.0],
                            rng.uniform(0.0, path.duration, 200)])
    p_all, v_all = path.sample(np.append(times, 0.0))  # two or more: the array path
    for k, t in enumerate(times):
        p, v = path.sample(np.array([t]))
        assert p.shape == (1, 3) and v.shape == (1, 3)
        np.testing.assert_allclose(p[0], p_all[k], atol=1e-12)
        np.testing.assert_allclose(v[0], v_all[k], atol=1e-12)


def test_a_leg_counts_the_time_without_new_ground() -> None:
    # what the live rule's step-aside looks at: holding or backing off gains no ground
    leg = Leg("print", PolylinePath(np.array([[0, 0, 1.0], [1, 0, 1.0]]), 0.5, 0.5))
    assert leg.progress(0.0, 10.0) == 0.0
    assert leg.progress(1.0, 11.0) == 0.0  # moving on
    assert leg.progress(1.0, 14.0) == 3.0  # held
    assert leg.progress(0.5, 16.0) == 5.0  # backed off
    assert leg.progress(0.9, 17.0) == 6.0  # coming back over ground already flown
    assert leg.progress(1.2, 18.0) == 0.0 and leg.furthest == 1.2
