"""The embedded backend: OpEn's ALM + PANOC compiled with numba (see ``panoc.py``).

Why a feasibility clip after the solve: the ALM meets the rate limits only to its tolerance, and
not at all when it is stopped by the time budget. The returned sequence is clipped forward in
time onto the box and rate windows (``kernels.make_feasible``), so the inputs handed out always
satisfy every bound and rate limit exactly; when the solver did not converge we also compare
with the (clipped) warm start and keep whichever has the lower true cost: the best feasible
iterate.
"""

from __future__ import annotations

import time

import numpy as np

from ..mission.schema import NmpcSettings
from . import panoc
from .kernels import make_feasible, objective
from .problem import NmpcProblem
from .solution import ExitStatus, NmpcSolution, SolverStats

_STATUS_NAMES = {
    panoc.CONVERGED: ExitStatus.CONVERGED,
    panoc.NOT_CONVERGED_ITERATIONS: ExitStatus.NOT_CONVERGED_ITERATIONS,
    panoc.NOT_CONVERGED_OUT_OF_TIME: ExitStatus.NOT_CONVERGED_OUT_OF_TIME,
    panoc.NOT_FINITE: ExitStatus.NOT_FINITE,
}


def solver_options(settings: NmpcSettings) -> np.ndarray:
    """The ALM/PANOC options vector of ``panoc.alm_solve``."""
    opts = np.zeros(panoc.N_OPTIONS)
    opts[panoc.OPT_TOL] = settings.tolerance
    opts[panoc.OPT_INITIAL_TOL] = max(settings.initial_tolerance, settings.tolerance)
    opts[panoc.OPT_DELTA] = settings.constraints_tolerance
    opts[panoc.OPT_MAX_OUTER] = settings.max_outer_iterations
    opts[panoc.OPT_MAX_INNER] = settings.max_iterations
    opts[panoc.OPT_TOL_UPDATE] = settings.inner_tolerance_update_factor
    opts[panoc.OPT_PENALTY_UPDATE] = settings.penalty_update_factor
    opts[panoc.OPT_SUFFICIENT_DECREASE] = settings.sufficient_decrease_coefficient
    opts[panoc.OPT_MAX_PENALTY] = settings.max_penalty
    opts[panoc.OPT_LBFGS_MEMORY] = settings.lbfgs_memory
    return opts


class EmbeddedPanocSolver:
    """Solves the NMPC problem with the compiled ALM + PANOC; no Rust, no CasADi at run time."""

    def __init__(self, settings: NmpcSettings, problem: NmpcProblem | None = None) -> None:
        self.settings = settings
        self.problem = problem or NmpcProblem.from_settings(settings)
        self._options = solver_options(settings)
        self._weights = self.problem.weights
        self._model = self.problem.model.as_array()
        self._xs = np.zeros((self.problem.horizon + 1, 8))
        self._stats = np.zeros(panoc.N_STATS)

    def set_disturbance(self, d: np.ndarray) -> None:
        """Additive acceleration disturbance (m/s^2, ENU) used by the prediction model."""
        self._model[9:12] = np.asarray(d, dtype=float)

    def warm_up(self) -> float:
        """Compile (or load from numba's cache) every kernel; returns the seconds it took."""
        start = time.perf_counter()
        n = self.problem.horizon
        hover = self.problem.hover_input
        x0 = np.zeros(8)
        self.solve(x0, hover, np.zeros((n, 8)), hover)
        return time.perf_counter() - start

    def true_cost(self, u_flat: np.ndarray, x0: np.ndarray, u_prev: np.ndarray,
                  x_ref: np.ndarray, u_ref: np.ndarray) -> float:
        """J(u) of equation (2), without any constraint term."""
        return float(objective(u_flat, x0, u_prev, x_ref, u_ref, self._model, self._weights,
                               self._xs))

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
              u_init: np.ndarray | None = None, y_init: np.ndarray | None = None,
              penalty_init: float | None = None) -> NmpcSolution:
        p = self.problem
        n = p.horizon
        x0 = np.ascontiguousarray(x0, dtype=float)
        u_prev = np.ascontiguousarray(u_prev, dtype=float)
        x_ref = np.ascontiguousarray(x_ref, dtype=float).reshape(n, 8)
        u_ref = np.ascontiguousarray(u_ref, dtype=float)
        if u_init is None:
            u_init = np.tile(u_ref, n)
        guess = np.clip(np.asarray(u_init, dtype=float).reshape(n, 3), p.u_min, p.u_max)
        guess = np.ascontiguousarray(guess.reshape(-1))
        u = guess.copy()
        y = (np.zeros(p.n_rate_constraints) if y_init is None
             else np.array(y_init, dtype=float).reshape(-1))
        c0 = self.settings.initial_penalty if penalty_init is None else float(penalty_init)

        start = time.perf_counter()
        c = panoc.alm_solve(u, y, c0, x0, u_prev, x_ref, u_ref, self._model, self._weights,
                            p.rate_max, p.u_min, p.u_max, self._options,
                            self.settings.time_budget, self._stats)
        st = self._stats
        status = _STATUS_NAMES[int(st[panoc.ST_STATUS])]
        if status == ExitStatus.NOT_FINITE or not np.all(np.isfinite(u)):
            u = guess.copy()
            y = np.zeros(p.n_rate_constraints)
        make_feasible(u, u_prev, p.u_min, p.u_max, p.rate_max)
        cost = self.true_cost(u, x0, u_prev, x_ref, u_ref)
        if status != ExitStatus.CONVERGED:
            make_feasible(guess, u_prev, p.u_min, p.u_max, p.rate_max)
            guess_cost = self.true_cost(guess, x0, u_prev, x_ref, u_ref)
            if guess_cost < cost or not np.isfinite(cost):
                u, cost = guess, guess_cost
        objective(u, x0, u_prev, x_ref, u_ref, self._model, self._weights, self._xs)
        elapsed = time.perf_counter() - start
        stats = SolverStats(
            exit_status=status,
            iterations=int(st[panoc.ST_INNER]),
            outer_iterations=int(st[panoc.ST_OUTER]),
            fpr=float(st[panoc.ST_FPR]),
            delta_y=float(st[panoc.ST_DELTA_Y]),
            rate_violation=float(st[panoc.ST_VIOLATION]),
            penalty=float(c),
            solve_time=elapsed,
            cost=cost,
        )
        return NmpcSolution(inputs=u.reshape(n, 3).copy(), states=self._xs.copy(),
                            multipliers=y, stats=stats)
