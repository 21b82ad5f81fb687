"""Embedded PANOC inside an augmented-Lagrangian outer loop, following OpEn's algorithm.

Why our own: the paper solves the NMPC with OpEn, whose solver is Rust code that opengen builds
with cargo; machines without the crate registry cannot build it. This is the same algorithm,
compiled with numba, with OpEn's constants:

* inner PANOC (Stella et al. 2017, as in OpEn's ``panoc_engine``): local Lipschitz estimate by
  finite differences (epsilon 1e-6, delta 1e-12, L >= 1e-10), gamma = 0.95 / L,
  sigma = (1 - 0.95) / (4 gamma); backtracking of L while
  f(u_bar) > f(u) + 1e-6 |f(u)| - <grad f, u - u_bar> + 0.95 / (2 gamma) ||u - u_bar||^2
  (at most 10 doublings, L <= 1e9, the L-BFGS memory is cleared on each); L-BFGS (memory 10)
  on the fixed-point residual r = u - u_bar; the first iteration
  is a plain projected-gradient step; then the forward-backward-envelope line search
  u+ = u - (1 - tau) r - tau H r with tau halved at most 10 times (then tau = 0);
  exit when ||u - u_bar|| < epsilon_nu; the feasible half step u_bar is returned, the best one
  seen (smallest residual) when the solver stops early.
* outer ALM (OpEn's ``alm_optimizer``): y+ = y + c (F1 - Proj_C(F1 + y/c)); stop when
  ||y+ - y|| <= c delta and epsilon_nu <= epsilon; otherwise raise c by the update factor
  unless ||y+ - y|| fell below the sufficient-decrease fraction of the previous one, and shrink
  epsilon_nu by the tolerance-update factor down to epsilon.
* a wall-time budget checked between iterations, as OpEn's ``max_duration``.

Deviations, each because the OpEn rule stalls on this problem (measured in closed loop):

* the L-BFGS curvature test is relative, s'y > 1e-10 ||s||^2: near the solution s'y is far
  below OpEn's absolute 1e-10, every pair was rejected and PANOC fell back to projected
  gradient steps (hundreds of iterations instead of ~10);
* each inner problem starts from the Lipschitz estimate the previous one ended with (never
  below its own finite-difference estimate): re-estimated from scratch near the solution, the
  estimate is too low by 10-60x and the solver crawls;
* a first outer iterate that meets the exit criteria is accepted (OpEn always runs a second
  one); with warm-started multipliers it often does.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import monotonic_seconds, numba
from .kernels import augmented_cost, project_box, rate_terms, rate_violation

njit = numba.njit(cache=True, fastmath=False, nogil=True)

GAMMA_L_COEFF = 0.95
DELTA_LIPSCHITZ = 1e-12
EPSILON_LIPSCHITZ = 1e-6
LIPSCHITZ_UPDATE_EPSILON = 1e-6
MIN_L_ESTIMATE = 1e-10
MAX_LIPSCHITZ_CONSTANT = 1e9
MAX_LIPSCHITZ_UPDATES = 10
MAX_LINESEARCH_ITERATIONS = 10
LBFGS_SY_EPSILON = 1e-10
MAX_MULTIPLIER = 1e12

# Exit codes shared with solver.py
CONVERGED = 0
NOT_CONVERGED_ITERATIONS = 1
NOT_CONVERGED_OUT_OF_TIME = 2
NOT_FINITE = 3

# Indices into the `options` vector
OPT_TOL, OPT_INITIAL_TOL, OPT_DELTA, OPT_MAX_OUTER, OPT_MAX_INNER = 0, 1, 2, 3, 4
OPT_TOL_UPDATE, OPT_PENALTY_UPDATE, OPT_SUFFICIENT_DECREASE, OPT_MAX_PENALTY = 5, 6, 7, 8
OPT_LBFGS_MEMORY = 9
N_OPTIONS = 10

# Indices into the `stats` vector written by `alm_solve`
ST_STATUS, ST_OUTER, ST_INNER, ST_FPR, ST_DELTA_Y, ST_VIOLATION, ST_PENALTY, ST_COST = range(8)
N_STATS = 8


@njit
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit
def _lbfgs_apply(q, s_mem, y_mem, rho, count, head, alpha):
    """Two-loop recursion: q <- H q with the stored pairs (newest at head - 1)."""
    m = s_mem.shape[0]
    if count == 0:
        return
    for t in range(count):
        i = (head - 1 - t) % m
        alpha[i] = rho[i] * _dot(s_mem[i], q)
        for idx in range(q.shape[0]):
            q[idx] -= alpha[i] * y_mem[i, idx]
    newest = (head - 1) % m
    yy = _dot(y_mem[newest], y_mem[newest])
    scale = 1.0 / (rho[newest] * yy)
    for idx in range(q.shape[0]):
        q[idx] *= scale
    for t in range(count - 1, -1, -1):
        i = (head - 1 - t) % m
        beta = rho[i] * _dot(y_mem[i], q)
        for idx in range(q.shape[0]):
            q[idx] += (alpha[i] - beta) * s_mem[i, idx]


@njit
def panoc_inner(u, x0, u_prev, xref, uref, model, weights, rate, u_min, u_max, c, y,
                tol, max_iter, memory, deadline, lip_floor):
    """Minimise psi(u; c, y) over the input box.

    Returns (status, iterations, ||u - u_bar||, final Lipschitz estimate).

    On return ``u`` holds the feasible half step (the best one when not converged).
    """
    n = u.shape[0]
    horizon = n // 3
    xs = np.zeros((horizon + 1, 8))
    lam = np.zeros(8)
    grad = np.zeros(n)
    grad_tmp = np.zeros(n)
    u_tmp = np.zeros(n)
    u_bar = np.zeros(n)
    u_plus = np.zeros(n)
    gstep = np.zeros(n)
    r = np.zeros(n)
    d = np.zeros(n)
    best_u_bar = np.zeros(n)
    prev_u = np.zeros(n)
    prev_r = np.zeros(n)
    s_mem = np.zeros((memory, n))
    y_mem = np.zeros((memory, n))
    rho = np.zeros(memory)
    alpha = np.zeros(memory)
    count = 0
    head = 0
    has_prev = False

    # ---- init: cost, gradient, Lipschitz estimate, first half step
    f = augmented_cost(u, x0, u_prev, xref, uref, model, weights, rate, c, y, xs, lam, grad,
                       True)
    hh = 0.0
    for i in range(n):
        h = max(EPSILON_LIPSCHITZ * abs(u[i]), DELTA_LIPSCHITZ)
        u_tmp[i] = u[i] + h
        hh += h * h
    augmented_cost(u_tmp, x0, u_prev, xref, uref, model, weights, rate, c, y, xs, lam,
                   grad_tmp, True)
    dg = 0.0
    for i in range(n):
        dg += (grad_tmp[i] - grad[i]) ** 2
    lip = max(math.sqrt(dg) / math.sqrt(hh), MIN_L_ESTIMATE, lip_floor)
    gamma = GAMMA_L_COEFF / lip
    sigma = (1.0 - GAMMA_L_COEFF) / (4.0 * gamma)
    for i in range(n):
        gstep[i] = u[i] - gamma * grad[i]
        u_bar[i] = gstep[i]
    project_box(u_bar, u_min, u_max)

    best_norm = np.inf
    norm_r = np.inf
    status = NOT_CONVERGED_ITERATIONS
    iteration = 0
    while True:
        # fixed-point residual r = u - u_bar, and the best half step so far
        nr2 = 0.0
        for i in range(n):
            r[i] = u[i] - u_bar[i]
            nr2 += r[i] * r[i]
        norm_r = math.sqrt(nr2)
        if not math.isfinite(norm_r) or not math.isfinite(f):
            status = NOT_FINITE
            break
        if norm_r < best_norm:
            best_norm = norm_r
            best_u_bar[:] = u_bar
        if norm_r < tol:
            status = CONVERGED
            break
        if iteration >= max_iter:
            status = NOT_CONVERGED_ITERATIONS
            break
        if monotonic_seconds() > deadline:
            status = NOT_CONVERGED_OUT_OF_TIME
            break

        # ---- Lipschitz backtracking on the half step
        f_bar = augmented_cost(u_bar, x0, u_prev, xref, uref, model, weights, rate, c, y, xs,
                               lam, grad_tmp, False)
        updates = 0
        while updates < MAX_LIPSCHITZ_UPDATES and lip < MAX_LIPSCHITZ_CONSTANT:
            rhs = (f + LIPSCHITZ_UPDATE_EPSILON * abs(f) - _dot(grad, r)
                   + GAMMA_L_COEFF / (2.0 * gamma) * nr2)
            if not f_bar > rhs:
                break
            count = 0
            head = 0
            has_prev = False
            lip *= 2.0
            gamma *= 0.5
            nr2 = 0.0
            for i in range(n):
                gstep[i] = u[i] - gamma * grad[i]
                u_bar[i] = gstep[i]
            project_box(u_bar, u_min, u_max)
            for i in range(n):
                r[i] = u[i] - u_bar[i]
                nr2 += r[i] * r[i]
            f_bar = augmented_cost(u_bar, x0, u_prev, xref, uref, model, weights, rate, c, y,
                                   xs, lam, grad_tmp, False)
            updates += 1
        norm_r = math.sqrt(nr2)
        sigma = (1.0 - GAMMA_L_COEFF) / (4.0 * gamma)

        # ---- L-BFGS update on (u, r) and direction d = H r
        if has_prev:
            sy = 0.0
            ss = 0.0
            for i in range(n):
                s_mem[head, i] = u[i] - prev_u[i]
                y_mem[head, i] = r[i] - prev_r[i]
                sy += s_mem[head, i] * y_mem[head, i]
                ss += s_mem[head, i] * s_mem[head, i]
            if sy > LBFGS_SY_EPSILON * ss and ss > 0.0:
                rho[head] = 1.0 / sy
                head = (head + 1) % memory
                count = min(count + 1, memory)
        prev_u[:] = u
        prev_r[:] = r
        has_prev = True

        if iteration == 0 or count == 0:
            # plain projected-gradient step: u <- u_bar
            u[:] = u_bar
            f = augmented_cost(u, x0, u_prev, xref, uref, model, weights, rate, c, y, xs, lam,
                               grad, True)
        else:
            d[:] = r
            _lbfgs_apply(d, s_mem, y_mem, rho, count, head, alpha)
            diff2 = 0.0
            for i in range(n):
                diff2 += (gstep[i] - u_bar[i]) ** 2
            fbe = f - 0.5 * gamma * _dot(grad, grad) + 0.5 * diff2 / gamma
            rhs_ls = fbe - sigma * nr2
            tau = 1.0
            ls = 0
            while True:
                for i in range(n):
                    u_plus[i] = u[i] - (1.0 - tau) * r[i] - tau * d[i]
                f_plus = augmented_cost(u_plus, x0, u_prev, xref, uref, model, weights, rate,
                                        c, y, xs, lam, grad_tmp, True)
                diff2 = 0.0
                for i in range(n):
                    gstep[i] = u_plus[i] - gamma * grad_tmp[i]
                    u_bar[i] = gstep[i]
                project_box(u_bar, u_min, u_max)
                for i in range(n):
                    diff2 += (gstep[i] - u_bar[i]) ** 2
                lhs = f_plus - 0.5 * gamma * _dot(grad_tmp, grad_tmp) + 0.5 * diff2 / gamma
                if not lhs > rhs_ls or tau == 0.0:
                    break
                ls += 1
                tau = 0.0 if ls >= MAX_LINESEARCH_ITERATIONS else 0.5 * tau
            u[:] = u_plus
            grad[:] = grad_tmp
            f = f_plus
        if iteration == 0 or count == 0:
            for i in range(n):
                gstep[i] = u[i] - gamma * grad[i]
                u_bar[i] = gstep[i]
            project_box(u_bar, u_min, u_max)
        iteration += 1

    if status == CONVERGED:
        u[:] = u_bar
    else:
        u[:] = best_u_bar
        norm_r = best_norm
    return status, iteration, norm_r, lip


@njit
def alm_solve(u, y, c0, x0, u_prev, xref, uref, model, weights, rate, u_min, u_max, options,
              budget, stats):
    """ALM outer loop around :func:`panoc_inner`; updates ``u`` and ``y`` in place.

    Writes ``stats`` (see the ``ST_*`` indices) and returns the final penalty parameter.
    """
    start = monotonic_seconds()
    deadline = start + budget
    n = u.shape[0]
    horizon = n // 3
    n1 = 2 * horizon
    tol = options[OPT_TOL]
    eps_nu = max(options[OPT_INITIAL_TOL], tol)
    delta = options[OPT_DELTA]
    max_outer = int(options[OPT_MAX_OUTER])
    max_inner = int(options[OPT_MAX_INNER])
    memory = int(options[OPT_LBFGS_MEMORY])
    c = max(c0, 1.0)
    y_plus = np.zeros(n1)
    delta_y_prev = np.inf
    status = NOT_CONVERGED_ITERATIONS
    inner_total = 0
    outer = 0
    last_fpr = np.inf
    delta_y = np.inf
    u_save = u.copy()
    lip = 0.0
    while outer < max_outer:
        for i in range(n1):
            y[i] = min(max(y[i], -MAX_MULTIPLIER), MAX_MULTIPLIER)
        u_save[:] = u
        inner_status, iters, last_fpr, lip = panoc_inner(
            u, x0, u_prev, xref, uref, model, weights, rate, u_min, u_max, c, y, eps_nu,
            max_inner, memory, deadline, lip)
        inner_total += iters
        outer += 1
        if inner_status == NOT_FINITE:
            u[:] = u_save
            status = NOT_FINITE
            break
        # multiplier update y+ = y + c (F1 - Proj_C(F1 + y / c))
        dy2 = 0.0
        for k in range(horizon):
            for j in (1, 2):
                idx = 2 * k + j - 1
                f1 = rate_terms(u, u_prev, k, j)
                z = f1 + y[idx] / c
                y_plus[idx] = y[idx] + c * (f1 - min(max(z, -rate), rate))
                dy2 += (y_plus[idx] - y[idx]) ** 2
        delta_y = math.sqrt(dy2)
        y[:] = y_plus
        if inner_status == NOT_CONVERGED_OUT_OF_TIME:
            status = NOT_CONVERGED_OUT_OF_TIME
            break
        if delta_y <= c * delta + 1e-16 and eps_nu <= tol + 1e-16 \
                and inner_status == CONVERGED:
            status = CONVERGED
            break
        if outer > 1 and delta_y > options[OPT_SUFFICIENT_DECREASE] * delta_y_prev:
            c = min(c * options[OPT_PENALTY_UPDATE], options[OPT_MAX_PENALTY])
        delta_y_prev = delta_y
        eps_nu = max(eps_nu * options[OPT_TOL_UPDATE], tol)
        if monotonic_seconds() > deadline:
            status = NOT_CONVERGED_OUT_OF_TIME
            break

    stats[ST_STATUS] = status
    stats[ST_OUTER] = outer
    stats[ST_INNER] = inner_total
    stats[ST_FPR] = last_fpr
    stats[ST_DELTA_Y] = delta_y
    stats[ST_VIOLATION] = max(rate_violation(u, u_prev, rate), 0.0)
    stats[ST_PENALTY] = c
    return c
