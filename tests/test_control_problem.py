"""The compiled cost and gradient are the opengen problem's; the model follows the paper."""

from __future__ import annotations

import casadi as cs
import numpy as np
import pytest

from groundstation.control import ControlError, NmpcProblem, opengen_problem, rotation_matrix
from groundstation.control.kernels import augmented_cost, make_feasible, rate_violation
from groundstation.control.model import ModelParameters, continuous_dynamics, euler_step
from groundstation.mission.schema import NmpcSettings

SETTINGS = NmpcSettings()
PROBLEM = NmpcProblem.from_settings(SETTINGS)
N = PROBLEM.horizon


def random_instance(rng: np.random.Generator):
    x0 = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.5, 0.5, 3),
                         rng.uniform(-0.15, 0.15, 2)])
    u_prev = np.array([rng.uniform(8, 11), *rng.uniform(-0.15, 0.15, 2)])
    x_ref = np.zeros((N, 8))
    x_ref[:, :3] = rng.uniform(-2, 2, 3)
    x_ref[:, 3:6] = rng.uniform(-0.3, 0.3, 3)
    u = np.column_stack([rng.uniform(3, 15, N), rng.uniform(-0.2, 0.2, (N, 2))]).reshape(-1)
    return x0, u_prev, x_ref, PROBLEM.hover_input, u


def test_rotation_is_ry_pitch_times_rx_roll_in_enu():
    r = rotation_matrix(0.1, 0.2)
    assert np.allclose(r @ r.T, np.eye(3))
    thrust_dir = r @ np.array([0.0, 0.0, 1.0])
    assert np.allclose(thrust_dir, [np.sin(0.2) * np.cos(0.1), -np.sin(0.1),
                                    np.cos(0.2) * np.cos(0.1)])
    # positive pitch pushes east (+x), positive roll pushes south (-y)
    assert rotation_matrix(0.0, 0.1)[0, 2] > 0
    assert rotation_matrix(0.1, 0.0)[1, 2] < 0


def test_hover_is_an_equilibrium_and_attitude_is_first_order():
    model = ModelParameters()
    x = np.array([1.0, 2.0, 0.5, 0, 0, 0, 0, 0])
    assert np.allclose(euler_step(x, model.hover_input, model), x)
    xdot = continuous_dynamics(np.zeros(8), np.array([9.81, 0.1, -0.1]), model)
    assert xdot[6] == pytest.approx(0.1 / 0.4)
    assert xdot[7] == pytest.approx(-0.1 / 0.47)


@pytest.fixture(scope="module")
def casadi_psi():
    """psi(u; c, y) built from the opengen problem's own CasADi cost and F1."""
    og_problem = opengen_problem(PROBLEM)
    u, p = og_problem.decision_variables, og_problem.parameter_variables
    c = cs.SX.sym("c")
    y = cs.SX.sym("y", PROBLEM.n_rate_constraints)
    z = og_problem.penalty_mapping_f1 + y / c
    dist2 = og_problem.alm_set_c.distance_squared(z)
    psi = og_problem.cost_function + 0.5 * c * dist2
    return cs.Function("psi", [u, p, c, y], [psi, cs.gradient(psi, u)])


def test_compiled_cost_and_gradient_match_the_opengen_problem(casadi_psi):
    rng = np.random.default_rng(1)
    xs, lam, grad = np.zeros((N + 1, 8)), np.zeros(8), np.zeros(3 * N)
    for _ in range(5):
        x0, u_prev, x_ref, u_ref, u = random_instance(rng)
        c = rng.uniform(1, 100)
        y = rng.normal(0, 1, PROBLEM.n_rate_constraints)
        value = augmented_cost(u, x0, u_prev, x_ref, u_ref, PROBLEM.model.as_array(),
                               PROBLEM.weights, PROBLEM.rate_max, c, y, xs, lam, grad, True)
        ref_value, ref_grad = casadi_psi(u, PROBLEM.pack_parameters(x0, u_prev, x_ref, u_ref),
                                         c, y)
        assert value == pytest.approx(float(ref_value), rel=1e-10)
        assert np.allclose(grad, np.array(ref_grad).ravel(), rtol=1e-8, atol=1e-8)


def test_make_feasible_meets_box_and_rate_limits_exactly():
    rng = np.random.default_rng(2)
    u = rng.uniform(-1, 20, 3 * N)
    u_prev = np.array([9.81, 0.2, -0.2])
    make_feasible(u, u_prev, PROBLEM.u_min, PROBLEM.u_max, PROBLEM.rate_max)
    assert rate_violation(u, u_prev, PROBLEM.rate_max) <= 1e-15
    v = u.reshape(N, 3)
    assert np.all(v >= PROBLEM.u_min - 1e-15) and np.all(v <= PROBLEM.u_max + 1e-15)


def test_bad_settings_are_reported_as_control_errors():
    import dataclasses

    with pytest.raises(ControlError, match="hover thrust"):
        NmpcProblem.from_settings(dataclasses.replace(SETTINGS, u_max=[9.0, 0.2, 0.2]))
    with pytest.raises(ControlError, match="contain zero"):
        NmpcProblem.from_settings(dataclasses.replace(SETTINGS, u_min=[3.0, 0.05, -0.2]))
