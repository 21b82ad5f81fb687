"""CasADi + IPOPT on the identical problem: the reference the embedded solver is checked against.

Same CasADi cost as the opengen problem (``problem.casadi_cost``), same single shooting, the
input box as variable bounds and the rate limits as hard constraints ``-rate <= F1 <= rate``.
Used by the tests and ``benchmarks/nmpc.py``; too slow (tens of ms) to fly with.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as cs
import numpy as np

from ..mission.schema import NmpcSettings
from .kernels import objective, rate_violation
from .problem import NmpcProblem, casadi_symbols
from .solution import ExitStatus, NmpcSolution, SolverStats


class IpoptReferenceSolver:
    """Interior-point reference solver (``NmpcSolver`` interface)."""

    def __init__(self, settings: NmpcSettings, problem: NmpcProblem | None = None,
                 tolerance: float = 1e-10, plugin: str = "ipopt") -> None:
        """``plugin``: CasADi's ``ipopt``, or ``fatrop`` (dense here: the problem is single
        shooting, so fatrop's stage structure detection has nothing to find)."""
        self.problem = problem or NmpcProblem.from_settings(settings)
        u, p, cost, f1 = casadi_symbols(self.problem)
        nlp = {"x": u, "p": p, "f": cost, "g": f1}
        options: dict[str, Any]  # CasADi option values: numbers, flags, strings
        if plugin == "fatrop":
            options = {"fatrop.print_level": 0, "print_time": False, "fatrop.tol": tolerance,
                       "fatrop.max_iter": 500}
        else:
            options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                       "ipopt.tol": tolerance, "ipopt.max_iter": 500}
        self._solver = cs.nlpsol(f"nmpc_{plugin}", plugin, nlp, options)
        n = self.problem.horizon
        self._lbx = np.tile(self.problem.u_min, n)
        self._ubx = np.tile(self.problem.u_max, n)
        r = self.problem.rate_max
        self._lbg = -r * np.ones(self.problem.n_rate_constraints)
        self._ubg = r * np.ones(self.problem.n_rate_constraints)
        self._model = self.problem.model.as_array()
        self._weights = self.problem.weights

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
              u_init: np.ndarray | None = None, y_init: np.ndarray | None = None,
              penalty_init: float | None = None) -> NmpcSolution:
        pr = self.problem
        n = pr.horizon
        x_ref = np.asarray(x_ref, dtype=float).reshape(n, 8)
        if u_init is None:
            u_init = np.tile(u_ref, n)
        u_init = np.clip(np.asarray(u_init, dtype=float).reshape(n, 3), pr.u_min, pr.u_max)
        params = pr.pack_parameters(np.asarray(x0, float), np.asarray(u_prev, float), x_ref,
                                    np.asarray(u_ref, float))
        start, cpu_start = time.perf_counter(), time.thread_time()
        kwargs = {}
        if y_init is not None:
            kwargs["lam_g0"] = np.asarray(y_init, dtype=float)
        result = self._solver(x0=u_init.reshape(-1), p=params, lbx=self._lbx, ubx=self._ubx,
                              lbg=self._lbg, ubg=self._ubg, **kwargs)
        elapsed, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
        u = np.array(result["x"]).reshape(-1)
        ok = self._solver.stats().get("success", False)
        xs = np.zeros((n + 1, 8))
        cost = float(objective(u, np.asarray(x0, float), np.asarray(u_prev, float), x_ref,
                               np.asarray(u_ref, float), self._model, self._weights, xs))
        stats = SolverStats(
            exit_status=ExitStatus.CONVERGED if ok else ExitStatus.NOT_CONVERGED_ITERATIONS,
            iterations=int(self._solver.stats().get("iter_count", 0)),
            outer_iterations=1,
            fpr=float("nan"),
            delta_y=float("nan"),
            rate_violation=float(max(rate_violation(u, np.asarray(u_prev, float),
                                                    pr.rate_max), 0.0)),
            penalty=float("nan"),
            solve_time=elapsed,
            cost=cost,
            cpu_time=cpu,
        )
        return NmpcSolution(inputs=u.reshape(n, 3), states=xs,
                            multipliers=np.array(result["lam_g"]).reshape(-1), stats=stats)
