"""What a solve returns, whichever backend produced it, and the interface a backend offers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class ExitStatus:
    """Exit status names (OpEn's, plus the controller's own fallbacks)."""

    CONVERGED = "converged"
    NOT_CONVERGED_ITERATIONS = "not_converged_iterations"
    NOT_CONVERGED_OUT_OF_TIME = "not_converged_out_of_time"
    NOT_FINITE = "not_finite"
    INVALID_INPUT = "invalid_input"
    SOLVER_FAILED = "solver_failed"


@dataclass(frozen=True)
class SolverStats:
    """How a solve went. Residuals: ``fpr`` = ||u - u_bar|| of the last inner problem,
    ``delta_y`` = ||y+ - y|| of the last multiplier update, ``rate_violation`` = largest rate-limit
    excess of the solver's own iterate (rad) before the feasibility clip.

    Times: ``solve_time`` is wall time, ``cpu_time`` the solving thread's CPU time
    (``time.thread_time``) over the same span, ``time_budget`` the wall budget it had (s). Their
    difference tells a solve that lost the core (``preempted``: over budget in wall time, within
    it in CPU time) from one that needed the work (``slow``: over budget in CPU time too)."""

    exit_status: str
    iterations: int
    outer_iterations: int
    fpr: float
    delta_y: float
    rate_violation: float
    penalty: float
    solve_time: float
    cost: float
    cpu_time: float = float("nan")
    time_budget: float = float("nan")

    @property
    def converged(self) -> bool:
        return self.exit_status == ExitStatus.CONVERGED

    @property
    def preempted(self) -> bool:
        """Over the budget in wall time only: the thread waited for the CPU."""
        return self.solve_time > self.time_budget and not self.cpu_time > self.time_budget

    @property
    def slow(self) -> bool:
        """Over the budget in CPU time: the solve itself took too much work."""
        return self.cpu_time > self.time_budget


@dataclass(frozen=True)
class NmpcSolution:
    """Optimal inputs ``(N, 3)``, predicted states ``(N + 1, 8)`` (row 0 is the measured state),
    the rate-limit multipliers ``(2 N,)`` and the solve statistics."""

    inputs: np.ndarray
    states: np.ndarray
    multipliers: np.ndarray
    stats: SolverStats

    @property
    def first_input(self) -> np.ndarray:
        return self.inputs[0].copy()


class NmpcSolver(Protocol):
    """A backend: solve one NMPC instance from a warm start."""

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
              u_init: np.ndarray | None = None, y_init: np.ndarray | None = None,
              penalty_init: float | None = None) -> NmpcSolution: ...
