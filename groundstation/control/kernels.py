"""Compiled cost, gradient and projections of the NMPC problem (single shooting).

Why hand-written: the solver evaluates the cost and its gradient a few hundred times per solve;
a CasADi ``Function`` called from Python costs ~100 us a call, this costs ~2 us. The gradient is
the exact adjoint of the forward-Euler rollout, checked against CasADi's automatic
differentiation of the opengen problem in the tests.

Layout: ``u`` is flat, ``u[3k:3k+3] = [T, roll_ref, pitch_ref]`` at step ``k``. ``xref[k]`` is the
reference for the state *after* step ``k`` (time ``t + (k+1) dt``). ``weights`` packs the
diagonals ``[Q_x (8), Q_u (3), Q_du (3)]``. ``model`` is ``ModelParameters.as_array()``; its
last three entries are an additive acceleration disturbance (zero in the paper's model), which
leaves every Jacobian, hence the adjoint gradient, unchanged.
The rate limits are ``F1(u) = [roll_ref, pitch_ref]_k - [roll_ref, pitch_ref]_{k-1}`` (with
step ``-1`` the last applied input) in the box ``[-rate, rate]``, handled by the augmented
Lagrangian term ``(c/2) dist^2(F1 + y/c, C)`` exactly as opengen builds it (for ``c >= 1``).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import numba

njit = numba.njit(cache=True, fastmath=False, nogil=True)


@njit
def rollout(u, x0, model, xs):
    """Predicted states ``xs[0..N]`` (``xs[0] = x0``) for the flat input sequence ``u``."""
    n = xs.shape[0] - 1
    dt, ax, ay, az = model[0], model[1], model[2], model[3]
    tau_r, tau_p, k_r, k_p, g = model[4], model[5], model[6], model[7], model[8]
    dx, dy, dz = model[9], model[10], model[11]  # estimated acceleration disturbance
    for i in range(8):
        xs[0, i] = x0[i]
    for k in range(n):
        vx, vy, vz = xs[k, 3], xs[k, 4], xs[k, 5]
        roll, pitch = xs[k, 6], xs[k, 7]
        thrust = u[3 * k]
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        xs[k + 1, 0] = xs[k, 0] + dt * vx
        xs[k + 1, 1] = xs[k, 1] + dt * vy
        xs[k + 1, 2] = xs[k, 2] + dt * vz
        xs[k + 1, 3] = vx + dt * (thrust * sp * cr - ax * vx + dx)
        xs[k + 1, 4] = vy + dt * (-thrust * sr - ay * vy + dy)
        xs[k + 1, 5] = vz + dt * (thrust * cp * cr - g - az * vz + dz)
        xs[k + 1, 6] = roll + dt * (k_r * u[3 * k + 1] - roll) / tau_r
        xs[k + 1, 7] = pitch + dt * (k_p * u[3 * k + 2] - pitch) / tau_p


@njit
def objective(u, x0, u_prev, xref, uref, model, weights, xs):
    """The paper's cost J (equation (2)) of ``u``; fills ``xs`` with the prediction."""
    n = xs.shape[0] - 1
    rollout(u, x0, model, xs)
    total = 0.0
    for k in range(n):
        for i in range(8):
            e = xs[k + 1, i] - xref[k, i]
            total += weights[i] * e * e
        for j in range(3):
            uk = u[3 * k + j]
            prev = u_prev[j] if k == 0 else u[3 * (k - 1) + j]
            e = uk - uref[j]
            d = uk - prev
            total += weights[8 + j] * e * e + weights[11 + j] * d * d
    return total


@njit
def rate_terms(u, u_prev, k, j):
    """F1 entry for step ``k``, attitude input ``j`` (1 = roll_ref, 2 = pitch_ref)."""
    prev = u_prev[j] if k == 0 else u[3 * (k - 1) + j]
    return u[3 * k + j] - prev


@njit
def augmented_cost(u, x0, u_prev, xref, uref, model, weights, rate, c, y, xs, lam, grad,
                   want_grad):
    """psi(u) = J(u) + (c/2) dist^2(F1(u) + y/c, C), and its gradient into ``grad`` if asked."""
    n = xs.shape[0] - 1
    total = objective(u, x0, u_prev, xref, uref, model, weights, xs)
    use_alm = c > 0.0
    if use_alm:
        for k in range(n):
            for j in (1, 2):
                z = rate_terms(u, u_prev, k, j) + y[2 * k + j - 1] / c
                excess = z - min(max(z, -rate), rate)
                total += 0.5 * c * excess * excess
    if not want_grad:
        return total

    dt, ax, ay, az = model[0], model[1], model[2], model[3]
    tau_r, tau_p, k_r, k_p = model[4], model[5], model[6], model[7]
    for idx in range(3 * n):
        grad[idx] = 0.0
    # input and smoothness terms
    for k in range(n):
        for j in range(3):
            uk = u[3 * k + j]
            prev = u_prev[j] if k == 0 else u[3 * (k - 1) + j]
            d = uk - prev
            grad[3 * k + j] += 2.0 * weights[8 + j] * (uk - uref[j]) + 2.0 * weights[11 + j] * d
            if k > 0:
                grad[3 * (k - 1) + j] -= 2.0 * weights[11 + j] * d
            if use_alm and j > 0:
                z = d + y[2 * k + j - 1] / c
                e = c * (z - min(max(z, -rate), rate))
                grad[3 * k + j] += e
                if k > 0:
                    grad[3 * (k - 1) + j] -= e
    # adjoint of the rollout
    for i in range(8):
        lam[i] = 0.0
    for k in range(n - 1, -1, -1):
        for i in range(8):
            lam[i] += 2.0 * weights[i] * (xs[k + 1, i] - xref[k, i])
        roll, pitch = xs[k, 6], xs[k, 7]
        thrust = u[3 * k]
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        l_vx, l_vy, l_vz, l_r, l_p = lam[3], lam[4], lam[5], lam[6], lam[7]
        grad[3 * k] += dt * (l_vx * sp * cr - l_vy * sr + l_vz * cp * cr)
        grad[3 * k + 1] += dt * l_r * k_r / tau_r
        grad[3 * k + 2] += dt * l_p * k_p / tau_p
        lam[3] = l_vx * (1.0 - dt * ax) + dt * lam[0]
        lam[4] = l_vy * (1.0 - dt * ay) + dt * lam[1]
        lam[5] = l_vz * (1.0 - dt * az) + dt * lam[2]
        lam[6] = l_r * (1.0 - dt / tau_r) + dt * thrust * (
            -l_vx * sp * sr - l_vy * cr - l_vz * cp * sr)
        lam[7] = l_p * (1.0 - dt / tau_p) + dt * thrust * (l_vx * cp * cr - l_vz * sp * cr)
    return total


@njit
def project_box(v, u_min, u_max):
    """Euclidean projection on the input box (the opengen ``Rectangle``), in place."""
    n = v.shape[0] // 3
    for k in range(n):
        for j in range(3):
            idx = 3 * k + j
            v[idx] = min(max(v[idx], u_min[j]), u_max[j])


@njit
def rate_violation(u, u_prev, rate):
    """Largest amount by which any rate limit is exceeded (rad), 0 when feasible."""
    n = u.shape[0] // 3
    worst = 0.0
    for k in range(n):
        for j in (1, 2):
            worst = max(worst, abs(rate_terms(u, u_prev, k, j)) - rate)
    return worst


@njit
def make_feasible(u, u_prev, u_min, u_max, rate):
    """Clip forward in time so every box bound and rate limit holds exactly, in place.

    Each step is clipped to the box intersected with the rate window around the previous
    (already feasible) input; that intersection always contains the previous input clipped to
    the box, so the result is feasible whatever ``u`` was.
    """
    n = u.shape[0] // 3
    for k in range(n):
        for j in range(3):
            idx = 3 * k + j
            lo, hi = u_min[j], u_max[j]
            if j > 0:
                prev = u_prev[j] if k == 0 else u[3 * (k - 1) + j]
                prev = min(max(prev, lo), hi)
                lo = max(lo, prev - rate)
                hi = min(hi, prev + rate)
            u[idx] = min(max(u[idx], lo), hi)


def zeros_like_workspace(horizon: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays for :func:`augmented_cost`: states, adjoint, gradient."""
    return np.zeros((horizon + 1, 8)), np.zeros(8), np.zeros(3 * horizon)
