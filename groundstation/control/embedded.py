"""The embedded backend: OpEn's ALM + PANOC compiled with numba (see ``panoc.py``).

The answer goes through ``feasible.finish`` (the clip onto the box and rate windows, and the
best feasible iterate when the solver stopped early), as the OpEn backend's does.
"""

from __future__ import annotations

import time

import numpy as np

from ..mission.schema import NmpcSettings
from . import panoc
from .feasible import finish, initial_guess
from .kernels import objective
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
        guess = initial_guess(p, u_init, u_ref)
        u = guess.copy()
        y = (np.zeros(p.n_rate_constraints) if y_init is None
             else np.array(y_init, dtype=float).reshape(-1))
        c0 = self.settings.initial_penalty if penalty_init is None else float(penalty_init)

        start, cpu_start = time.perf_counter(), time.thread_time()
        c = panoc.alm_solve(u, y, c0, x0, u_prev, x_ref, u_ref, self._model, self._weights,
                            p.rate_max, p.u_min, p.u_max, self._options,
                            self.settings.time_budget, self._stats)
        st = self._stats
        status = _STATUS_NAMES[int(st[panoc.ST_STATUS])]
        if status == ExitStatus.NOT_FINITE or not np.all(np.isfinite(u)):
            u = guess.copy()
            y = np.zeros(p.n_rate_constraints)
        u, cost = finish(p, self._model, u, guess, status == ExitStatus.CONVERGED, x0, u_prev,
                         x_ref, u_ref, self._xs)
        elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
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
            cpu_time=cpu,
            time_budget=self.settings.time_budget,
        )
        return NmpcSolution(inputs=u.reshape(n, 3).copy(), states=self._xs.copy(),
                            multipliers=y, stats=stats)
