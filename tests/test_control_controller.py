"""The per-UAV controller: closed-loop tracking, rate limits from the last input, safe fallbacks."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.control import (
    ControlError,
    ExitStatus,
    NmpcController,
    SquarePath,
    SquareWaypoints,
)
from groundstation.control.simulation import simulate_closed_loop
from groundstation.mission.schema import NmpcSettings

SETTINGS = NmpcSettings()
START = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])


class Hold:
    """A reference that stays at one point."""

    def __init__(self, point):
        self.point = np.asarray(point, dtype=float)

    def sample(self, t):
        t = np.atleast_1d(t)
        return np.tile(self.point, (t.size, 1)), np.zeros((t.size, 3))


@pytest.fixture(scope="module")
def controller():
    c = NmpcController(SETTINGS)
    assert c.warm_up() > 0
    return c


def fly(controller, reference, steps, x0=START):
    controller.reset()
    outputs = []

    def step(t, x, ref):
        out = controller.step(t, x, ref)
        outputs.append(out)
        return out.u

    result = simulate_closed_loop(step, controller.problem, reference, x0, steps)
    return result, outputs


def test_tracks_a_square_of_position_steps_with_small_steady_error(controller):
    square = SquareWaypoints(side=2.0, height=0.5, hover_time=1.0, leg_time=6.0)
    steps = int(square.duration / SETTINGS.dt) + 40
    result, outputs = fly(controller, square, steps)
    assert result.max_rate_violation <= 1e-9 and result.max_bound_violation <= 1e-12
    assert all(not o.fallback for o in outputs)
    # on each corner before the horizon (2 s) previews the next step, the UAV sits on it
    for leg in range(1, 5):
        k = int((square.hover_time + leg * square.leg_time - 2.0) / SETTINGS.dt) - 1
        assert np.linalg.norm(result.states[k, :3] - square.corners[leg]) < 5e-3
    assert np.linalg.norm(result.states[-1, :3] - square.corners[-1]) < 1e-3
    # the rate limits were actually binding during the 2 m steps
    d_att = np.abs(np.diff(result.inputs[:, 1:], axis=0))
    assert d_att.max() == pytest.approx(SETTINGS.rate_max, abs=1e-6)


def test_follows_a_timed_square_path(controller):
    path = SquarePath(side=2.0, height=0.5, speed=0.5, hover_time=1.0)
    steps = int(path.duration / SETTINGS.dt)
    result, _ = fly(controller, path, steps)
    p_ref, _ = path.sample(result.times + SETTINGS.dt)
    error = np.linalg.norm(result.states[1:, :3] - p_ref, axis=1)
    assert error[int(3 / SETTINGS.dt):].max() < 0.1  # corners included
    assert np.median(error) < 0.03


def test_rate_limit_counts_from_the_last_applied_input(controller):
    controller.reset(np.array([9.81, 0.2, -0.2]))
    out = controller.step(0.0, START, Hold(START[:3]))
    assert out.u[1] >= 0.2 - SETTINGS.rate_max - 1e-12
    assert out.u[2] <= -0.2 + SETTINGS.rate_max + 1e-12
    second = controller.step(SETTINGS.dt, START, Hold(START[:3]))
    assert abs(second.u[1] - out.u[1]) <= SETTINGS.rate_max + 1e-12


def test_returns_predictions_and_statistics(controller):
    controller.reset()
    out = controller.step(0.0, START, Hold([0.5, 0.0, 0.5]))
    assert out.solution.states.shape == (SETTINGS.horizon + 1, 8)
    assert out.solution.inputs.shape == (SETTINGS.horizon, 3)
    assert np.allclose(out.solution.states[0], START)
    assert out.stats.exit_status == ExitStatus.CONVERGED
    assert out.stats.iterations > 0 and out.stats.solve_time > 0
    assert np.isfinite(out.stats.fpr) and np.isfinite(out.stats.delta_y)


class Broken:
    def solve(self, *args, **kwargs):
        raise FloatingPointError("boom")


def test_solver_failure_gives_a_rate_limited_hover():
    c = NmpcController(SETTINGS, solver=Broken())
    c.reset(np.array([10.0, 0.15, 0.0]))
    out = c.step(0.0, START, Hold([1, 1, 1]))
    assert out.fallback and out.stats.exit_status == ExitStatus.SOLVER_FAILED
    assert out.u[0] == pytest.approx(SETTINGS.gravity)
    assert out.u[1] == pytest.approx(0.15 - SETTINGS.rate_max)
    assert out.u[2] == 0.0


def test_bad_inputs(controller):
    controller.reset()
    out = controller.step(0.0, np.full(8, np.nan), Hold([0, 0, 1]))
    assert out.fallback and out.stats.exit_status == ExitStatus.INVALID_INPUT
    assert np.allclose(out.u, [SETTINGS.gravity, 0, 0])
    with pytest.raises(ControlError, match="8 entries"):
        controller.step(0.0, np.zeros(6), Hold([0, 0, 1]))
    with pytest.raises(ControlError, match="NaN"):
        controller.step(0.0, START, Hold([np.nan, 0, 1]))
    with pytest.raises(ControlError, match="u_last"):
        controller.reset(np.array([1.0, 2.0]))
