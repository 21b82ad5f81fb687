"""The NMPC problem as data (weights, bounds, parameter layout) and as CasADi/opengen symbols.

One description serves three solvers: the embedded PANOC reads :class:`NmpcProblem`'s arrays,
OpEn builds :func:`opengen_problem`, and the IPOPT reference uses the same CasADi cost and the
rate limits as hard constraints. The opengen parameter vector is
``p = [x0 (8), u_prev (3), x_ref (8 N, step after step), u_ref (3), d (3)]``, with ``d`` the
estimated additive acceleration disturbance (ENU, m/s^2; zero in the paper's model), so a
solver built once serves offset-free tracking too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as cs
import numpy as np

from ..mission.schema import NmpcSettings
from .errors import ControlError
from .model import INPUT_SIZE, STATE_SIZE, ModelParameters

DISTURBANCE_SIZE = 3


@dataclass(frozen=True)
class NmpcProblem:
    """Everything fixed for a controller: horizon, model, weights, bounds, rate limit."""

    horizon: int
    model: ModelParameters
    q_x: np.ndarray
    q_u: np.ndarray
    q_du: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    rate_max: float

    @classmethod
    def from_settings(cls, settings: NmpcSettings) -> NmpcProblem:
        u_min = np.asarray(settings.u_min, dtype=float)
        u_max = np.asarray(settings.u_max, dtype=float)
        if np.any(u_min >= u_max):
            raise ControlError("nmpc: every u_min must be below its u_max")
        hover = settings.gravity
        if not u_min[0] <= hover <= u_max[0]:
            raise ControlError(f"nmpc: hover thrust g = {hover} m/s^2 lies outside the thrust "
                               f"bounds [{u_min[0]}, {u_max[0]}]")
        if u_min[1] > 0 or u_max[1] < 0 or u_min[2] > 0 or u_max[2] < 0:
            raise ControlError("nmpc: the attitude bounds must contain zero (level hover)")
        return cls(
            horizon=int(settings.horizon),
            model=ModelParameters.from_settings(settings),
            q_x=np.asarray(settings.q_x, dtype=float),
            q_u=np.asarray(settings.q_u, dtype=float),
            q_du=np.asarray(settings.q_du, dtype=float),
            u_min=u_min,
            u_max=u_max,
            rate_max=float(settings.rate_max),
        )

    @property
    def n_inputs(self) -> int:
        return INPUT_SIZE * self.horizon

    @property
    def n_rate_constraints(self) -> int:
        return 2 * self.horizon

    @property
    def n_parameters(self) -> int:
        return STATE_SIZE + INPUT_SIZE + STATE_SIZE * self.horizon + INPUT_SIZE + DISTURBANCE_SIZE

    @property
    def weights(self) -> np.ndarray:
        """Packed diagonals [Q_x, Q_u, Q_du] for the compiled kernels."""
        return np.concatenate([self.q_x, self.q_u, self.q_du])

    @property
    def hover_input(self) -> np.ndarray:
        return self.model.hover_input

    def pack_parameters(self, x0: np.ndarray, u_prev: np.ndarray, x_ref: np.ndarray,
                        u_ref: np.ndarray, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The opengen parameter vector p for one solve (no disturbance: zero)."""
        d = np.zeros(DISTURBANCE_SIZE) if disturbance is None else disturbance
        return np.concatenate([np.asarray(x0, dtype=float), np.asarray(u_prev, dtype=float),
                               np.asarray(x_ref, dtype=float).reshape(-1),
                               np.asarray(u_ref, dtype=float), np.asarray(d, dtype=float)])


def casadi_cost(problem: NmpcProblem, u: Any, p: Any) -> Any:
    """Equation (2) over the horizon by single shooting, as a CasADi expression of (u, p)."""
    n = problem.horizon
    m = problem.model
    x = p[0:STATE_SIZE]
    u_prev = p[STATE_SIZE:STATE_SIZE + INPUT_SIZE]
    ref0 = STATE_SIZE + INPUT_SIZE
    u_ref = p[ref0 + STATE_SIZE * n:ref0 + STATE_SIZE * n + INPUT_SIZE]
    d = p[ref0 + STATE_SIZE * n + INPUT_SIZE:ref0 + STATE_SIZE * n + INPUT_SIZE + DISTURBANCE_SIZE]
    cost = 0
    for k in range(n):
        uk = u[INPUT_SIZE * k:INPUT_SIZE * (k + 1)]
        roll, pitch = x[6], x[7]
        thrust = uk[0]
        accel = cs.vertcat(
            thrust * cs.sin(pitch) * cs.cos(roll) - m.drag[0] * x[3] + d[0],
            -thrust * cs.sin(roll) - m.drag[1] * x[4] + d[1],
            thrust * cs.cos(pitch) * cs.cos(roll) - m.gravity - m.drag[2] * x[5] + d[2],
        )
        xdot = cs.vertcat(
            x[3:6],
            accel,
            (m.k_roll * uk[1] - roll) / m.tau_roll,
            (m.k_pitch * uk[2] - pitch) / m.tau_pitch,
        )
        x = x + m.dt * xdot
        x_ref = p[ref0 + STATE_SIZE * k:ref0 + STATE_SIZE * (k + 1)]
        e_x = x - x_ref
        e_u = uk - u_ref
        du = uk - u_prev
        cost += (cs.dot(e_x, problem.q_x * e_x) + cs.dot(e_u, problem.q_u * e_u)
                 + cs.dot(du, problem.q_du * du))
        u_prev = uk
    return cost


def casadi_rate_mapping(problem: NmpcProblem, u: Any, p: Any) -> Any:
    """F1(u, p): the roll_ref/pitch_ref increments, the first one from the last applied input."""
    u_prev = p[STATE_SIZE + 1:STATE_SIZE + 3]
    rows = []
    for k in range(problem.horizon):
        uk = u[INPUT_SIZE * k + 1:INPUT_SIZE * k + 3]
        rows.append(uk - u_prev)
        u_prev = uk
    return cs.vertcat(*rows)


def casadi_symbols(problem: NmpcProblem) -> tuple[Any, Any, Any, Any]:
    """(u, p, cost, F1) as CasADi SX symbols."""
    u = cs.SX.sym("u", problem.n_inputs)
    p = cs.SX.sym("p", problem.n_parameters)
    return u, p, casadi_cost(problem, u, p), casadi_rate_mapping(problem, u, p)


def opengen_problem(problem: NmpcProblem) -> Any:
    """The paper's NMPC as an ``og.builder.Problem``: input box U, rate limits as ALM (F1, C)."""
    import opengen as og

    u, p, cost, f1 = casadi_symbols(problem)
    box = og.constraints.Rectangle(np.tile(problem.u_min, problem.horizon).tolist(),
                                   np.tile(problem.u_max, problem.horizon).tolist())
    rate_box = og.constraints.Rectangle([-problem.rate_max] * problem.n_rate_constraints,
                                        [problem.rate_max] * problem.n_rate_constraints)
    return (og.builder.Problem(u, p, cost)
            .with_constraints(box)
            .with_aug_lagrangian_constraints(f1, rate_box))
