"""The ``open`` backend: OpEn's own Rust solver (opengen-built, Python bindings) for the problem.

Why beside the embedded solver: it is the solver the paper used, so flying it shows what the
embedded re-implementation gains or loses. It is one more ``NmpcSolver``: same warm start
(inputs, multipliers, penalty), same time budget (passed per call, see ``open_build``), the
same clip onto the input box and rate windows (``feasible.finish``) and the same statistics,
wall and thread CPU time included. The solver is built once per problem by ``open_build``
(``make setup`` does it for the bundled missions); building needs cargo, and without it this
backend raises :class:`SolverUnavailableError` with one line saying so.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..mission.schema import NmpcSettings
from .errors import SolverUnavailableError
from .feasible import finish, initial_guess
from .kernels import objective, rate_violation
from .open_build import OPTIMIZER_NAME, ensure_built
from .problem import NmpcProblem
from .solution import ExitStatus, NmpcSolution, SolverStats

_STATUS_NAMES = {"Converged": ExitStatus.CONVERGED,
                 "NotConvergedIterations": ExitStatus.NOT_CONVERGED_ITERATIONS,
                 "NotConvergedOutOfTime": ExitStatus.NOT_CONVERGED_OUT_OF_TIME,
                 "NotFiniteComputation": ExitStatus.NOT_FINITE}
_LOADED: dict[Path, Any] = {}


def load_bindings(library: Path) -> Any:
    """Import the built extension module from its file (once per process and file)."""
    library = Path(library).resolve()
    if library not in _LOADED:
        spec = importlib.util.spec_from_file_location(OPTIMIZER_NAME, library)
        if spec is None or spec.loader is None:
            raise SolverUnavailableError(f"OpEn: cannot load {library}")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _LOADED[library] = module
    return _LOADED[library]


class OpenRustSolver:
    """Solves the NMPC problem with OpEn's Rust ALM + PANOC through its Python bindings."""

    def __init__(self, settings: NmpcSettings, problem: NmpcProblem | None = None,
                 log=None) -> None:
        self.settings = settings
        self.problem = problem or NmpcProblem.from_settings(settings)
        self.library = ensure_built(settings, log=log).library
        self._solver = load_bindings(self.library).solver()
        self._budget_micros = max(1, int(round(settings.time_budget * 1e6)))
        self._model = self.problem.model.as_array()
        self._xs = np.zeros((self.problem.horizon + 1, 8))

    def set_disturbance(self, d: np.ndarray) -> None:
        """Additive acceleration disturbance (m/s^2, ENU): the last three parameters of p."""
        self._model[9:12] = np.asarray(d, dtype=float)

    def warm_up(self) -> float:
        """One solve, so the first control step pays no loading cost; seconds it took."""
        start = time.perf_counter()
        n = self.problem.horizon
        hover = self.problem.hover_input
        self.solve(np.zeros(8), hover, np.zeros((n, 8)), hover)
        return time.perf_counter() - start

    def true_cost(self, u_flat: np.ndarray, x0: np.ndarray, u_prev: np.ndarray,
                  x_ref: np.ndarray, u_ref: np.ndarray) -> float:
        """J(u) of equation (2), without any constraint term."""
        return float(objective(u_flat, x0, u_prev, x_ref, u_ref, self._model,
                               self.problem.weights, self._xs))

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
        y0 = None if y_init is None else np.asarray(y_init, dtype=float).reshape(-1).tolist()
        c0 = self.settings.initial_penalty if penalty_init is None else float(penalty_init)
        params = p.pack_parameters(x0, u_prev, x_ref, u_ref, self._model[9:12]).tolist()

        start, cpu_start = time.perf_counter(), time.thread_time()
        try:
            response = self._solver.run(params, guess.tolist(), y0, max(c0, 1.0),
                                        self._budget_micros)
        except BaseException as exc:  # pyo3's PanicException is not an Exception
            if type(exc).__name__ != "PanicException":
                raise
            return self._after_panic(guess, x0, u_prev, x_ref, u_ref, start, cpu_start)
        result = response.get()
        if not response.is_ok():
            raise RuntimeError(f"OpEn solver error {result.code}: {result.message}")
        status = _STATUS_NAMES.get(str(result.exit_status), ExitStatus.SOLVER_FAILED)
        u = np.array(result.solution, dtype=float)
        y = np.array(result.lagrange_multipliers, dtype=float)
        if status == ExitStatus.NOT_FINITE or not np.all(np.isfinite(u)):
            u = guess.copy()
            y = np.zeros(p.n_rate_constraints)
        violation = float(max(rate_violation(u, u_prev, p.rate_max), 0.0))
        u, cost = finish(p, self._model, u, guess, status == ExitStatus.CONVERGED, x0, u_prev,
                         x_ref, u_ref, self._xs)
        elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
        if y.shape != (p.n_rate_constraints,) or not np.all(np.isfinite(y)):
            y = np.zeros(p.n_rate_constraints)
        stats = SolverStats(
            exit_status=status,
            iterations=int(result.num_inner_iterations),
            outer_iterations=int(result.num_outer_iterations),
            fpr=float(result.last_problem_norm_fpr),
            # OpEn reports ||y+ - y|| / c; the embedded solver's statistic is ||y+ - y||
            delta_y=float(result.f1_infeasibility) * float(result.penalty),
            rate_violation=violation,
            penalty=float(result.penalty),
            solve_time=elapsed,
            cost=cost,
            cpu_time=cpu,
            time_budget=self.settings.time_budget,
        )
        return NmpcSolution(inputs=u.reshape(n, 3).copy(), states=self._xs.copy(),
                            multipliers=y, stats=stats)

    def _after_panic(self, guess: np.ndarray, x0: np.ndarray,
                     u_prev: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray, start: float,
                     cpu_start: float) -> NmpcSolution:
        """A solve OpEn gave up on with a Rust panic: the initial guess, made feasible, and a
        failed (or out-of-time) status, so the pilot's safety monitor counts it like any other
        failed step instead of the panic ending the flight.

        OpEn 0.12's ALM panics ("last_problem_norm_fpr should not be negative") when the time
        budget runs out before its first inner problem has a residual: with a 1 us budget on a
        busy machine (tests/test_control_open.py). A new solver instance replaces the one the
        panic unwound through, so no state of a half-finished solve is reused."""
        p = self.problem
        self._solver = load_bindings(self.library).solver()
        elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
        status = (ExitStatus.NOT_CONVERGED_OUT_OF_TIME if elapsed >= self.settings.time_budget
                  else ExitStatus.SOLVER_FAILED)
        u, cost = finish(p, self._model, guess.copy(), guess, False, x0, u_prev, x_ref, u_ref,
                         self._xs)
        stats = SolverStats(exit_status=status, iterations=0, outer_iterations=0,
                            fpr=float("inf"), delta_y=float("inf"),
                            rate_violation=float(max(rate_violation(u, u_prev, p.rate_max), 0.0)),
                            penalty=float(self.settings.initial_penalty), solve_time=elapsed,
                            cost=cost, cpu_time=cpu, time_budget=self.settings.time_budget)
        return NmpcSolution(inputs=u.reshape(p.horizon, 3).copy(), states=self._xs.copy(),
                            multipliers=np.zeros(p.n_rate_constraints), stats=stats)
