"""The embedded ALM + PANOC solves the paper's NMPC like IPOPT does, within its budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundstation.control import ExitStatus, NmpcProblem
from groundstation.control.embedded import EmbeddedPanocSolver
from groundstation.control.ipopt_reference import IpoptReferenceSolver
from groundstation.control.kernels import make_feasible, rate_violation
from groundstation.mission.schema import NmpcSettings

SETTINGS = NmpcSettings()
PROBLEM = NmpcProblem.from_settings(SETTINGS)
N = PROBLEM.horizon


@pytest.fixture(scope="module")
def embedded():
    # a tight tolerance so that cold solves land where IPOPT does (flight uses 1e-5)
    solver = EmbeddedPanocSolver(dataclasses.replace(SETTINGS, time_budget=1.0, tolerance=1e-7))
    solver.warm_up()
    return solver


@pytest.fixture(scope="module")
def ipopt():
    return IpoptReferenceSolver(SETTINGS)


def random_case(rng):
    x0 = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3),
                         rng.uniform(-0.1, 0.1, 2)])
    u_prev = np.array([rng.uniform(8.5, 11), *rng.uniform(-0.15, 0.15, 2)])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = rng.uniform(-2, 2, 3)
    return x0, u_prev, x_ref, PROBLEM.hover_input


def active_sets(u, u_prev, tol):
    v = u.reshape(N, 3)
    box = set(zip(*np.nonzero((v - PROBLEM.u_min < tol) | (PROBLEM.u_max - v < tol))))
    prev = np.vstack([u_prev, v[:-1]])
    rate = set(zip(*np.nonzero(PROBLEM.rate_max - np.abs(v[:, 1:] - prev[:, 1:]) < tol)))
    return box, rate


def assert_feasible(u, u_prev):
    v = u.reshape(N, 3)
    assert np.all(v >= PROBLEM.u_min - 1e-12) and np.all(v <= PROBLEM.u_max + 1e-12)
    assert rate_violation(u.reshape(-1), u_prev, PROBLEM.rate_max) <= 1e-12


def test_matches_ipopt_on_random_states_and_references(embedded, ipopt):
    rng = np.random.default_rng(7)
    for _ in range(8):
        x0, u_prev, x_ref, u_ref = random_case(rng)
        ours = embedded.solve(x0, u_prev, x_ref, u_ref)
        theirs = ipopt.solve(x0, u_prev, x_ref, u_ref)
        assert ours.stats.exit_status == ExitStatus.CONVERGED, ours.stats
        assert theirs.stats.converged
        assert ours.stats.cost == pytest.approx(theirs.stats.cost, rel=1e-3)
        assert_feasible(ours.inputs, u_prev)
        # the same constraints are active: strongly active in one, at least weakly in the other
        ours_strong = active_sets(ours.inputs, u_prev, 1e-6)
        theirs_strong = active_sets(theirs.inputs, u_prev, 1e-6)
        ours_weak = active_sets(ours.inputs, u_prev, 5e-3)
        theirs_weak = active_sets(theirs.inputs, u_prev, 5e-3)
        for strong, weak in ((ours_strong, theirs_weak), (theirs_strong, ours_weak)):
            assert strong[0] <= weak[0] and strong[1] <= weak[1]
        assert len(theirs_strong[0]) + len(theirs_strong[1]) > 0  # cases do hit constraints


def test_predicted_states_roll_out_the_returned_inputs(embedded):
    from groundstation.control.model import euler_step

    x0, u_prev, x_ref, u_ref = random_case(np.random.default_rng(3))
    sol = embedded.solve(x0, u_prev, x_ref, u_ref)
    x = x0.copy()
    for k in range(N):
        x = euler_step(x, sol.inputs[k], PROBLEM.model)
        assert np.allclose(sol.states[k + 1], x)


def test_warm_start_reduces_iterations(embedded):
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = [1.0, -1.0, 1.0]
    u_prev = PROBLEM.hover_input
    first = embedded.solve(x0, u_prev, x_ref, u_prev)
    x1 = first.states[1]
    u1 = first.inputs[0]
    shifted = np.vstack([first.inputs[1:], first.inputs[-1:]])
    y = first.multipliers.reshape(N, 2)
    y_shift = np.vstack([y[1:], y[-1:]]).reshape(-1)
    cold = embedded.solve(x1, u1, x_ref, u_prev)
    warm = embedded.solve(x1, u1, x_ref, u_prev, u_init=shifted, y_init=y_shift,
                          penalty_init=first.stats.penalty)
    assert warm.stats.converged and cold.stats.converged
    assert warm.stats.iterations < cold.stats.iterations
    assert warm.stats.cost == pytest.approx(cold.stats.cost, rel=1e-4)


@pytest.mark.parametrize("limit", ["iterations", "time"])
def test_stopped_early_returns_the_best_feasible_iterate(limit):
    settings = dataclasses.replace(SETTINGS, max_iterations=3, max_outer_iterations=1) \
        if limit == "iterations" else dataclasses.replace(SETTINGS, time_budget=1e-7)
    solver = EmbeddedPanocSolver(settings)
    x0 = np.array([0.0, 0.0, 0.5, 0, 0, 0, 0, 0])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = [2.0, 2.0, 0.5]
    u_prev = np.array([9.81, 0.1, -0.1])
    guess = np.tile([12.0, 0.2, 0.2], N)
    sol = solver.solve(x0, u_prev, x_ref, PROBLEM.hover_input, u_init=guess)
    expected = (ExitStatus.NOT_CONVERGED_ITERATIONS if limit == "iterations"
                else ExitStatus.NOT_CONVERGED_OUT_OF_TIME)
    assert sol.stats.exit_status == expected
    assert_feasible(sol.inputs, u_prev)
    clipped = guess.copy()
    make_feasible(clipped, u_prev, PROBLEM.u_min, PROBLEM.u_max, PROBLEM.rate_max)
    assert sol.stats.cost <= solver.true_cost(clipped, x0, u_prev, x_ref, PROBLEM.hover_input)
    assert np.all(np.isfinite(sol.states))
