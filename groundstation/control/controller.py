"""The per-UAV NMPC controller the mission runner calls at 20 Hz on the vehicle clock.

It owns the warm start (the previous solution shifted by one step, its multipliers and penalty)
and the last applied input, because the rate limit includes the step from that input. Whatever
happens, ``step`` returns an input that satisfies every bound and rate limit: when the state is
not finite or the solver fails, it returns the hover input moved towards level by at most the
rate limit.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..mission.schema import NmpcSettings
from .anticipation import feedforward_reference, predict_forward, thrust_axes
from .errors import ControlError
from .presets import effective
from .problem import NmpcProblem
from .reference import ReferenceTrajectory, horizon_reference
from .solution import ExitStatus, NmpcSolution, NmpcSolver, SolverStats


@dataclass(frozen=True)
class ControlOutput:
    """The input to apply now ``[T (m/s^2), roll_ref, pitch_ref (rad, ENU, see model.py)]``, the
    full solution (predicted states and inputs) and the solver statistics."""

    u: np.ndarray
    solution: NmpcSolution | None
    stats: SolverStats
    fallback: bool = False


def make_solver(settings: NmpcSettings, problem: NmpcProblem) -> NmpcSolver:
    """The backend named by ``settings.backend``."""
    if settings.backend == "embedded":
        from .embedded import EmbeddedPanocSolver

        return EmbeddedPanocSolver(settings, problem)
    if settings.backend == "open":
        from .open_rust import OpenRustSolver

        return OpenRustSolver(settings, problem)
    raise ControlError(f"nmpc.backend: unknown backend {settings.backend!r}")


class NmpcController:
    """Receding-horizon NMPC for one UAV (no I/O)."""

    def __init__(self, settings: NmpcSettings, solver: NmpcSolver | None = None) -> None:
        settings = effective(settings)
        self.settings = settings
        self.problem = NmpcProblem.from_settings(settings)
        self.solver = solver if solver is not None else make_solver(settings, self.problem)
        self.reset()

    def warm_up(self) -> float:
        """Compile or load the solver's kernels now (seconds taken), not in the first step."""
        warm = getattr(self.solver, "warm_up", None)
        return float(warm()) if warm is not None else 0.0

    @property
    def last_input(self) -> np.ndarray:
        return self._u_last.copy()

    def reset(self, u_last: np.ndarray | None = None) -> None:
        """Forget the warm start; the next rate limit counts from ``u_last`` (default hover)."""
        if u_last is None:
            u_last = self.problem.hover_input
        u_last = np.asarray(u_last, dtype=float).reshape(-1)
        if u_last.shape != (3,) or not np.all(np.isfinite(u_last)):
            raise ControlError("NmpcController.reset: u_last must be 3 finite numbers "
                               "[T, roll_ref, pitch_ref]")
        self._u_last = u_last.copy()
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=16)  # (t, u) for the delay
        self._u_warm: np.ndarray | None = None
        self._y_warm: np.ndarray | None = None
        self._penalty: float | None = None

    def hover_input(self) -> np.ndarray:
        """Hover thrust with roll/pitch moved towards zero by at most the rate limit."""
        p = self.problem
        u = p.hover_input.copy()
        step = p.rate_max
        u[1:] = np.clip(0.0, self._u_last[1:] - step, self._u_last[1:] + step)
        return np.clip(u, p.u_min, p.u_max)

    def step(self, t: float, x: np.ndarray, reference: ReferenceTrajectory,
             disturbance: np.ndarray | None = None) -> ControlOutput:
        """Solve at time ``t`` (s, vehicle clock) from state ``x`` (8,) towards ``reference``.

        ``disturbance``: estimated additive acceleration (ENU, m/s^2, see ``disturbance.py``)
        for offset-free tracking; the hover input reference is corrected for its z part."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (8,):
            raise ControlError(f"NmpcController.step: state must have 8 entries "
                               f"[p, v, roll, pitch], got {x.shape}")
        p = self.problem
        if not np.all(np.isfinite(x)) or not np.isfinite(t):
            return self._fallback(ExitStatus.INVALID_INPUT)
        t = float(t)
        u_ref = p.hover_input
        d = np.zeros(3)
        if disturbance is not None:
            d = np.asarray(disturbance, dtype=float).reshape(3)
            if not np.all(np.isfinite(d)):
                raise ControlError("NmpcController.step: the disturbance must be finite")
            setter = getattr(self.solver, "set_disturbance", None)
            if setter is None:
                raise ControlError("this NMPC backend has no disturbance input")
            setter(d)
            u_ref = u_ref.copy()
            u_ref[0] = float(np.clip(p.model.gravity - d[2], p.u_min[0], p.u_max[0]))
        t_meas = t
        delay = self.settings.delay
        if delay > 0.0:  # plan from where the vehicle will be when this input acts
            x = predict_forward(x, self._in_flight(t, delay), delay, p.model, d)
            t = t + delay
        x_ref = horizon_reference(reference, t, p.model.dt, p.horizon)
        tip = self.settings.tip_length
        if self.settings.feedforward or tip > 0.0:
            angles, u_ff = feedforward_reference(reference, t, p.model.dt, p.horizon, p.model,
                                                 d, p.u_min, p.u_max)
            if self.settings.feedforward:
                x_ref[:, 6:8] = angles
                u_ref = u_ff
            if tip > 0.0:  # the body where the tilted extruder puts its tip on the reference
                x_ref[:, 0:3] += tip * (thrust_axes(angles) - np.array([0.0, 0.0, 1.0]))
        try:
            solution = self.solver.solve(x, self._u_last, x_ref, u_ref,
                                         u_init=self._u_warm, y_init=self._y_warm,
                                         penalty_init=self._penalty)
        except ControlError:
            raise
        except Exception:  # a numerical failure must never leave the vehicle without input
            return self._fallback(ExitStatus.SOLVER_FAILED)
        if solution.stats.exit_status == ExitStatus.NOT_FINITE \
                or not np.all(np.isfinite(solution.inputs)):
            return self._fallback(ExitStatus.NOT_FINITE, solution)
        u = solution.first_input
        self._remember(solution)
        self._u_last = u.copy()
        if delay > 0.0:
            self._sent.append((t_meas, u.copy()))
        return ControlOutput(u=u, solution=solution, stats=solution.stats)

    def _in_flight(self, t: float, delay: float) -> list[tuple[float, np.ndarray]]:
        """Inputs acting over the next ``delay`` (offset from ``t`` each starts acting, u): one
        sent at ``t_j`` acts from ``t_j + delay``; the history is dropped when the clock jumps
        (a new leg restarts its relative time)."""
        sent = self._sent
        if sent and not (0.0 < t - sent[-1][0] < 0.5):
            sent.clear()
        if not sent:
            return [(0.0, self._u_last)]
        out = [(tj + delay - t, u) for tj, u in sent if tj + delay - t > 0.0]
        older = [u for tj, u in sent if tj + delay - t <= 0.0]
        first = older[-1] if older else sent[0][1]
        return [(0.0, first)] + out

    def _remember(self, solution: NmpcSolution) -> None:
        inputs = solution.inputs
        self._u_warm = np.vstack([inputs[1:], inputs[-1:]]).reshape(-1)
        y = solution.multipliers.reshape(-1, 2)
        self._y_warm = np.vstack([y[1:], y[-1:]]).reshape(-1)
        self._penalty = max(self.settings.initial_penalty,
                            solution.stats.penalty / self.settings.penalty_update_factor)

    def _fallback(self, status: str, solution: NmpcSolution | None = None) -> ControlOutput:
        u = self.hover_input()
        self._u_last = u.copy()
        self._u_warm = None
        self._y_warm = None
        self._penalty = None
        stats = SolverStats(exit_status=status, iterations=0, outer_iterations=0,
                            fpr=float("nan"), delta_y=float("nan"), rate_violation=0.0,
                            penalty=float("nan"), solve_time=0.0, cost=float("nan"),
                            cpu_time=0.0)
        if solution is not None:
            stats = replace(solution.stats, exit_status=status)
        return ControlOutput(u=u, solution=None, stats=stats, fallback=True)
