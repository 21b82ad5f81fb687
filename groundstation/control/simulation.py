"""Closed-loop simulation of a controller on the paper's model (tests, benchmark, demos).

Why here: both the tests and ``benchmarks/nmpc.py`` need the same loop and the same closed-loop
cost, and the mission runner will not: it flies vehicles. The plant is the prediction model
itself (forward Euler, optionally with sub-steps), so differences between solvers show up
undisturbed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .model import ModelParameters, euler_step
from .problem import NmpcProblem
from .reference import ReferenceTrajectory, horizon_reference


@dataclass(frozen=True)
class ClosedLoopResult:
    """Times (k,), states (k + 1, 8), applied inputs (k, 3), per-step stats, closed-loop cost."""

    times: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    solve_times: np.ndarray
    iterations: np.ndarray
    exit_statuses: list[str]
    cost: float
    max_rate_violation: float
    max_bound_violation: float


def stage_cost(problem: NmpcProblem, x_next: np.ndarray, x_ref: np.ndarray, u: np.ndarray,
               u_prev: np.ndarray) -> float:
    """One term of equation (2) for the applied input and the state it led to."""
    e_x = x_next - x_ref
    e_u = u - problem.hover_input
    du = u - u_prev
    return float(e_x @ (problem.q_x * e_x) + e_u @ (problem.q_u * e_u)
                 + du @ (problem.q_du * du))


def simulate_closed_loop(step: Callable[[float, np.ndarray, ReferenceTrajectory], np.ndarray],
                         problem: NmpcProblem, reference: ReferenceTrajectory, x0: np.ndarray,
                         steps: int, u0: np.ndarray | None = None,
                         plant: ModelParameters | None = None,
                         stats_of: Callable[[], tuple[float, int, str]] | None = None,
                         ) -> ClosedLoopResult:
    """Run ``steps`` control periods: ``u = step(t, x, reference)``, then advance the plant."""
    plant = plant or problem.model
    dt = problem.model.dt
    x = np.asarray(x0, dtype=float).copy()
    u_prev = problem.hover_input if u0 is None else np.asarray(u0, dtype=float)
    states = [x.copy()]
    inputs, solve_times, iterations, statuses = [], [], [], []
    total = 0.0
    worst_rate = 0.0
    worst_bound = 0.0
    for k in range(steps):
        t = k * dt
        u = np.asarray(step(t, x, reference), dtype=float)
        if stats_of is not None:
            solve_time, iters, status = stats_of()
            solve_times.append(solve_time)
            iterations.append(iters)
            statuses.append(status)
        worst_rate = max(worst_rate, float(np.max(np.abs(u[1:] - u_prev[1:]))) - problem.rate_max)
        worst_bound = max(worst_bound, float(np.max(problem.u_min - u)),
                          float(np.max(u - problem.u_max)))
        x = euler_step(x, u, plant)
        x_ref = horizon_reference(reference, t, dt, 1)[0]
        total += stage_cost(problem, x, x_ref, u, u_prev)
        u_prev = u
        states.append(x.copy())
        inputs.append(u.copy())
    return ClosedLoopResult(
        times=np.arange(steps) * dt,
        states=np.array(states),
        inputs=np.array(inputs),
        solve_times=np.array(solve_times),
        iterations=np.array(iterations),
        exit_statuses=statuses,
        cost=total,
        max_rate_violation=max(worst_rate, 0.0),
        max_bound_violation=max(worst_bound, 0.0),
    )
