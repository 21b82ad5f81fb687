"""What every flight backend does to a solver's answer before it is applied.

Why one place: the ALM meets the rate limits only to its tolerance, and not at all when it is
stopped by the time budget, whichever implementation runs it. The returned sequence is clipped
forward in time onto the box and rate windows (``kernels.make_feasible``), so the inputs handed
out always satisfy every bound and rate limit exactly; when the solver did not converge the
(clipped) warm start is compared too and whichever has the lower true cost is kept: the best
feasible iterate. Both backends call :func:`finish`, so their applied inputs differ only by what
their solvers returned.
"""

from __future__ import annotations

import numpy as np

from .kernels import make_feasible, objective
from .problem import NmpcProblem


def initial_guess(problem: NmpcProblem, u_init: np.ndarray | None, u_ref: np.ndarray) -> np.ndarray:
    """The warm start clipped onto the input box (hover reference when there is none), flat."""
    n = problem.horizon
    if u_init is None:
        u_init = np.tile(u_ref, n)
    guess = np.clip(np.asarray(u_init, dtype=float).reshape(n, 3), problem.u_min, problem.u_max)
    return np.ascontiguousarray(guess.reshape(-1))


def finish(problem: NmpcProblem, model: np.ndarray, u: np.ndarray, guess: np.ndarray,
           converged: bool, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray,
           u_ref: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, float]:
    """Feasible inputs to apply and their true cost J; fills ``xs`` with their prediction.

    ``u`` (flat) is the solver's answer, or ``guess`` itself when it was not finite; both are
    modified in place."""
    p = problem
    weights = p.weights
    make_feasible(u, u_prev, p.u_min, p.u_max, p.rate_max)
    cost = float(objective(u, x0, u_prev, x_ref, u_ref, model, weights, xs))
    if not converged:
        make_feasible(guess, u_prev, p.u_min, p.u_max, p.rate_max)
        guess_cost = float(objective(guess, x0, u_prev, x_ref, u_ref, model, weights, xs))
        if guess_cost < cost or not np.isfinite(cost):
            u, cost = guess, guess_cost
    objective(u, x0, u_prev, x_ref, u_ref, model, weights, xs)
    return u, cost
