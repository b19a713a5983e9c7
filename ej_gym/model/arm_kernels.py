"""Compiled (numba) kernels for the elastic-arm dynamics and its exact feedback linearization.

Pure functions of plain arrays; :mod:`ej_gym.model.dynamics` wraps them in the public
``ElasticArm``. A *model* is the flat array made by :func:`pack_model` from the constants
``(D, d, G, grav, ke, fq, fth, jr)`` of :func:`ej_gym.model.dynamics.model_constants` (one array is
cheaper for numba to unbox than a tuple of eight): ``D`` (N, N) the symmetric ``sum m L L^T`` over
the bodies (lever arms ``L``), ``d`` (N,) the rotational inertias per link (``I_k + Jm_{k+1}``),
``G`` (N,) the first mass moments ``sum m L``, ``grav`` (m/s^2, along -y), and ``ke, fq, fth, jr``
(N,) the stiffness, link damping, motor damping and reflected motor inertia.

The link equation ``M q'' + C q' + g + Ke (q - theta) + Fq q' = 0`` is evaluated in its closed
form in the absolute angles ``phi = S q`` (``docs/theory.md#mass-matrix``); its time derivatives
are taken by hand (exact up to floating-point rounding, no finite differences), and solves with
``M`` use
``M^-1 b = S^-1 Mphi^-1 S^-T b`` with a Cholesky factorisation of
``Mphi = D * cos(Delta) + diag(d)`` (``S^-T b`` a backward and ``S^-1 z`` a forward difference).

State layout: ``x = (q, theta, dq, dtheta)`` and ``xi = (q, dq, ddq, dddq)``, each flat (4N,).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

# Floating-point contraction and reassociation only: no "nnan"/"ninf", so non-finite values are
# still detected (plant-mode blow-ups are reported, not optimised away).
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy", "fastmath": FASTMATH}

# Rows of the per-state scratch matrix W (16, N). Hot-path functions index W[row, i] and x[k n + i]
# instead of creating array views: each view costs reference counting, which at small N
# outweighs the arithmetic (scripts/bench.py times the kernels).
PHI, W1, W2, CP, SP, H, HQ, RHS, Y, Z, W3, R, RQ, MW, T0, T1 = range(16)


def pack_model(D, d, G, grav, ke, fq, fth, jr):
    """Pack the model constants into one flat float64 array (unboxed fast by numba)."""
    n = len(d)
    return np.concatenate([[float(n), float(grav)], np.ravel(D), d, G, ke, fq, fth, jr]).astype(
        np.float64
    )


@njit(**_JIT)
def unpack_model(pk):
    """Inverse of :func:`pack_model`: views ``(D, d, G, grav, ke, fq, fth, jr)``. Called once per
    batched kernel, never inside the per-state loop."""
    n = int(pk[0])
    grav = pk[1]
    o = 2
    D = pk[o : o + n * n].reshape((n, n))
    o += n * n
    return (
        D,
        pk[o : o + n],
        pk[o + n : o + 2 * n],
        grav,
        pk[o + 2 * n : o + 3 * n],
        pk[o + 3 * n : o + 4 * n],
        pk[o + 4 * n : o + 5 * n],
        pk[o + 5 * n : o + 6 * n],
    )


# ---------------------------------------------------------------------------------------------
# helpers on rows of W


@njit(**_JIT)
def _cumsum_x(x, off, n, W, row):
    """W[row] = cumsum(x[off : off + n]) (so W[row] = S a)."""
    s = 0.0
    for i in range(n):
        s += x[off + i]
        W[row, i] = s


@njit(**_JIT)
def _rev_cumsum_row(W, src, dst, n):
    """W[dst] = S^T W[src], i.e. W[dst, k] = sum_{j >= k} W[src, j]."""
    s = 0.0
    for i in range(n - 1, -1, -1):
        s += W[src, i]
        W[dst, i] = s


@njit(**_JIT)
def _cholesky(DC, d, L, n):
    """Lower Cholesky factor of DC + diag(d) into L; False if not numerically positive definite."""
    for j in range(n):
        s = DC[j, j] + d[j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, n):
            s = DC[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return True


@njit(**_JIT)
def _solve_m(L, W, src, out, off, n):
    """out[off : off + n] = M^-1 W[src] with M = S^T Mphi S, L the Cholesky factor of Mphi."""
    for k in range(n - 1):
        W[Y, k] = W[src, k] - W[src, k + 1]
    W[Y, n - 1] = W[src, n - 1]
    for i in range(n):
        s = W[Y, i]
        for k in range(i):
            s -= L[i, k] * W[Z, k]
        W[Z, i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = W[Z, i]
        for k in range(i + 1, n):
            s -= L[k, i] * W[Z, k]
        W[Z, i] = s / L[i, i]
    out[off] = W[Z, 0]
    for k in range(1, n):
        out[off + k] = W[Z, k] - W[Z, k - 1]


@njit(**_JIT)
def m_times(DC, d, a, off, n, W, dst):
    """W[dst] = M(q) a[off : off + n] = S^T (DC + diag(d)) S a."""
    _cumsum_x(a, off, n, W, T0)
    for i in range(n):
        acc = d[i] * W[T0, i]
        for j in range(n):
            acc += DC[i, j] * W[T0, j]
        W[T1, i] = acc
    _rev_cumsum_row(W, T1, dst, n)


# ---------------------------------------------------------------------------------------------
# the three derivative passes (phi coordinates)


@njit(**_JIT)
def _pass0(D, G, grav, n, W, DC, DS):
    """DC = D * cos(Delta), DS = D * sin(Delta), W[H] = DS w1^2 + grav G cos(phi)."""
    for a in range(n):
        W[CP, a] = np.cos(W[PHI, a])
        W[SP, a] = np.sin(W[PHI, a])
    for a in range(n):
        DC[a, a] = D[a, a]
        DS[a, a] = 0.0
        ca = W[CP, a]
        sa = W[SP, a]
        for b in range(a + 1, n):
            cb = W[CP, b]
            sb = W[SP, b]
            dc = D[a, b] * (ca * cb + sa * sb)  # D cos(phi_a - phi_b)
            ds = D[a, b] * (sa * cb - ca * sb)  # D sin(phi_a - phi_b)
            DC[a, b] = dc
            DC[b, a] = dc
            DS[a, b] = ds
            DS[b, a] = -ds
    for a in range(n):
        acc = 0.0
        for b in range(n):
            acc += DS[a, b] * (W[W1, b] * W[W1, b])
        W[H, a] = acc + grav * G[a] * W[CP, a]


@njit(**_JIT)
def _pass1(G, grav, n, W, DC, DS):
    """W[H] = Mphi' w2 + d/dt[DS w1^2 + grav G cos phi], using d/dt(D cos Delta) = -DS Delta' and
    d/dt(D sin Delta) = DC Delta'."""
    for a in range(n):
        acc = 0.0
        w1a = W[W1, a]
        for b in range(n):
            w1b = W[W1, b]
            w2b = W[W2, b]
            d1 = w1a - w1b
            acc += DS[a, b] * (2.0 * w1b * w2b - d1 * w2b) + DC[a, b] * (d1 * w1b * w1b)
        W[H, a] = acc - grav * G[a] * W[SP, a] * w1a


@njit(**_JIT)
def _pass2(G, grav, n, W, DC, DS):
    """W[R] = 2 Mphi' w3 + Mphi'' w2 + d^2/dt^2[DS w1^2 + grav G cos phi], with
    (D cos Delta)'' = -DC Delta'^2 - DS Delta'' and (D sin Delta)'' = -DS Delta'^2 + DC Delta''."""
    for a in range(n):
        acc = 0.0
        w1a = W[W1, a]
        w2a = W[W2, a]
        for b in range(n):
            dc = DC[a, b]
            ds = DS[a, b]
            wb1 = W[W1, b]
            wb2 = W[W2, b]
            wb3 = W[W3, b]
            d1 = w1a - wb1
            d2 = w2a - wb2
            acc += (
                -2.0 * ds * d1 * wb3
                - (dc * d1 * d1 + ds * d2) * wb2
                + (dc * d2 - ds * d1 * d1) * wb1 * wb1
                + 4.0 * dc * d1 * wb1 * wb2
                + ds * (2.0 * wb2 * wb2 + 2.0 * wb1 * wb3)
            )
        W[R, a] = acc - grav * G[a] * (W[CP, a] * w1a * w1a + W[SP, a] * w2a)


# ---------------------------------------------------------------------------------------------
# one state


@njit(**_JIT)
def scratch(n):
    """W (16, N) and the three (N, N) matrices DC, DS, L."""
    return np.empty((16, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))


@njit(**_JIT)
def xi_core(D, d, G, grav, ke, fq, n, x, xi, W, DC, DS, L):
    """xi = (q, dq, ddq, dddq) from x = (q, theta, dq, dtheta). Returns False when the mass
    matrix is not numerically positive definite. Leaves W[W1], W[W2], W[CP], W[SP], DC, DS and
    the Cholesky factor L of Mphi for the torque."""
    _cumsum_x(x, 0, n, W, PHI)
    _cumsum_x(x, 2 * n, n, W, W1)
    _pass0(D, G, grav, n, W, DC, DS)
    ok = _cholesky(DC, d, L, n)
    _rev_cumsum_row(W, H, HQ, n)  # eta = C q' + g
    for i in range(n):
        W[RHS, i] = ke[i] * (x[n + i] - x[i]) - W[HQ, i] - fq[i] * x[2 * n + i]
        xi[i] = x[i]
        xi[n + i] = x[2 * n + i]
    _solve_m(L, W, RHS, xi, 2 * n, n)
    _cumsum_x(xi, 2 * n, n, W, W2)
    _pass1(G, grav, n, W, DC, DS)
    _rev_cumsum_row(W, H, HQ, n)
    for i in range(n):
        W[RHS, i] = ke[i] * (x[3 * n + i] - x[2 * n + i]) - fq[i] * xi[2 * n + i] - W[HQ, i]
    _solve_m(L, W, RHS, xi, 3 * n, n)
    return ok


@njit(**_JIT)
def torque_core(m, n, x, xi, w, scr, u):
    """u = J Ke^-1 (M w + sigma) + Ke (theta - q) + Ftheta theta', given xi from xi_core (whose
    scratch must be untouched since); sigma = S^T r + Fq dddq + Ke ddq. ``m``: the model's
    constants (:func:`unpack_model`); ``scr``: the scratch ``(W, DC, DS, L)`` of :func:`scratch`."""
    _, d, G, grav, ke, fq, fth, jr = m
    W, DC, DS = scr[0], scr[1], scr[2]
    _cumsum_x(xi, 3 * n, n, W, W3)
    _pass2(G, grav, n, W, DC, DS)
    _rev_cumsum_row(W, R, RQ, n)
    m_times(DC, d, w, 0, n, W, MW)
    for i in range(n):
        sigma = W[RQ, i] + fq[i] * xi[3 * n + i] + ke[i] * xi[2 * n + i]
        u[i] = (
            jr[i] / ke[i] * (W[MW, i] + sigma) + ke[i] * (x[n + i] - x[i]) + fth[i] * x[3 * n + i]
        )


@njit(**_JIT)
def _open_loop(m, n, x, u, scr, dx):
    """dx = f(x, u) for the open-loop plant (``m``, ``scr`` as :func:`torque_core`'s). Returns
    False on a singular mass matrix."""
    D, d, G, grav, ke, fq, fth, jr = m
    W, DC, DS, L = scr
    _cumsum_x(x, 0, n, W, PHI)
    _cumsum_x(x, 2 * n, n, W, W1)
    _pass0(D, G, grav, n, W, DC, DS)
    ok = _cholesky(DC, d, L, n)
    _rev_cumsum_row(W, H, HQ, n)
    for i in range(n):
        spring = ke[i] * (x[n + i] - x[i])
        W[RHS, i] = spring - W[HQ, i] - fq[i] * x[2 * n + i]
        dx[i] = x[2 * n + i]
        dx[n + i] = x[3 * n + i]
        dx[3 * n + i] = (u[i] - spring - fth[i] * x[3 * n + i]) / jr[i]
    _solve_m(L, W, RHS, dx, 2 * n, n)
    return ok


# ---------------------------------------------------------------------------------------------
# batched public kernels (leading batch axis)


@njit(**_JIT)
def mass_matrix_batch(model, q, out):
    """out[b] = M(q[b]); q (B, N), out (B, N, N)."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    nb, n = q.shape
    W, DC, DS, L = scratch(n)
    for bi in range(nb):
        _cumsum_x(q[bi], 0, n, W, PHI)
        _pass0(D, G, grav, n, W, DC, DS)
        # out = S^T (DC + diag d) S: first column sums from the right, then rows from below
        for a in range(n):
            s = 0.0
            for b in range(n - 1, -1, -1):
                s += DC[a, b] + (d[a] if a == b else 0.0)
                L[a, b] = s
        for b in range(n):
            s = 0.0
            for a in range(n - 1, -1, -1):
                s += L[a, b]
                out[bi, a, b] = s


@njit(**_JIT)
def bias_forces_batch(model, q, dq, out):
    """out[b] = C(q, dq) dq + g(q)."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    nb, n = q.shape
    W, DC, DS, L = scratch(n)
    for bi in range(nb):
        _cumsum_x(q[bi], 0, n, W, PHI)
        _cumsum_x(dq[bi], 0, n, W, W1)
        _pass0(D, G, grav, n, W, DC, DS)
        _rev_cumsum_row(W, H, HQ, n)
        for i in range(n):
            out[bi, i] = W[HQ, i]


@njit(**_JIT)
def state_derivative_batch(model, x, u, out):
    """out[b] = f(x[b], u[b]). Returns the number of states with a singular mass matrix."""
    m = unpack_model(model)
    nb = x.shape[0]
    n = u.shape[1]
    W, DC, DS, L = scratch(n)
    bad = 0
    for bi in range(nb):
        if not _open_loop(m, n, x[bi], u[bi], (W, DC, DS, L), out[bi]):
            bad += 1
    return bad


@njit(**_JIT)
def xi_batch(model, x, out):
    """out[b] = xi(x[b])."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    nb = x.shape[0]
    n = x.shape[1] // 4
    W, DC, DS, L = scratch(n)
    bad = 0
    for bi in range(nb):
        if not xi_core(D, d, G, grav, ke, fq, n, x[bi], out[bi], W, DC, DS, L):
            bad += 1
    return bad


@njit(**_JIT)
def state_from_xi_one(D, d, G, grav, ke, fq, n, s, o, W, DC, DS):
    """o = x with xi(x) = s. Leaves W[W1], W[W2], W[CP], W[SP], DC, DS as xi_core does."""
    _cumsum_x(s, 0, n, W, PHI)
    _cumsum_x(s, n, n, W, W1)
    _cumsum_x(s, 2 * n, n, W, W2)
    _pass0(D, G, grav, n, W, DC, DS)
    _rev_cumsum_row(W, H, HQ, n)
    m_times(DC, d, s, 2 * n, n, W, MW)
    for i in range(n):
        o[i] = s[i]
        o[n + i] = s[i] + (W[MW, i] + W[HQ, i] + fq[i] * s[n + i]) / ke[i]
        o[2 * n + i] = s[n + i]
    _pass1(G, grav, n, W, DC, DS)
    _rev_cumsum_row(W, H, HQ, n)
    m_times(DC, d, s, 3 * n, n, W, MW)
    for i in range(n):
        o[3 * n + i] = s[n + i] + (W[MW, i] + W[HQ, i] + fq[i] * s[2 * n + i]) / ke[i]


@njit(**_JIT)
def state_from_xi_batch(model, xi, out):
    """out[b] = x such that xi(x) = xi[b] (explicit inverse, docs/theory.md#feedback-linearization):
    theta = q + Ke^-1 (M ddq + eta + Fq dq), theta' = dq + Ke^-1 (M dddq + S^T h1 + Fq ddq)."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    n = ke.shape[0]
    W, DC, DS, L = scratch(n)
    for bi in range(xi.shape[0]):
        state_from_xi_one(D, d, G, grav, ke, fq, n, xi[bi], out[bi], W, DC, DS)


@njit(**_JIT)
def peak_torque_exact_batch(model, K, xi_a, xi_b, v, out):
    """out[b] = max_i |u_i| over the two states xi_a[b], xi_b[b] (the ends of a control period)
    under w = K xi + v[b]: the linearizing torque computed from xi without any linear solve."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    n = ke.shape[0]
    W, DC, DS, L = scratch(n)
    x = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    for bi in range(v.shape[0]):
        peak = 0.0
        for which in range(2):
            s = xi_a[bi] if which == 0 else xi_b[bi]
            state_from_xi_one(D, d, G, grav, ke, fq, n, s, x, W, DC, DS)
            for i in range(n):
                acc = v[bi, i]
                for k in range(4):
                    acc += K[i, k] * s[k * n + i]
                w[i] = acc
            torque_core((D, d, G, grav, ke, fq, fth, jr), n, x, s, w, (W, DC, DS, L), u)
            for i in range(n):
                peak = max(peak, abs(u[i]))
        out[bi] = peak


@njit(**_JIT)
def linearizing_torque_batch(model, x, w, out):
    """out[b] = u with q'''' = w[b] exactly at x[b]. Returns the count of singular states."""
    D, d, G, grav, ke, fq, fth, jr = unpack_model(model)
    nb = x.shape[0]
    n = w.shape[1]
    W, DC, DS, L = scratch(n)
    xi = np.empty(4 * n)
    bad = 0
    for bi in range(nb):
        if not xi_core(D, d, G, grav, ke, fq, n, x[bi], xi, W, DC, DS, L):
            bad += 1
        torque_core((D, d, G, grav, ke, fq, fth, jr), n, x[bi], xi, w[bi], (W, DC, DS, L), out[bi])
    return bad


# ---------------------------------------------------------------------------------------------
# closed loop in plant mode


@njit(**_JIT)
def _closed_loop_rhs(ctrl, plant, same, K, v, umax, x, scr, work, dx):
    """dx = f_plant(x, clip(u_ctrl(x, K xi_ctrl(x) + v))). Returns (ok, max_i |u_i|).
    ``scr``: ``(W, DC, DS, L)``; ``work``: ``(xi, w, u)`` of :func:`rk4_scratch`."""
    D, d, G, grav, ke, fq, fth, jr = ctrl
    W, DC, DS, L = scr
    xi, w, u = work
    n = ke.shape[0]
    ok = xi_core(D, d, G, grav, ke, fq, n, x, xi, W, DC, DS, L)
    for i in range(n):
        acc = v[i]
        for k in range(4):
            acc += K[i, k] * xi[k * n + i]
        w[i] = acc
    torque_core(ctrl, n, x, xi, w, scr, u)
    peak = 0.0
    for i in range(n):
        if u[i] > umax[i]:
            u[i] = umax[i]
        elif u[i] < -umax[i]:
            u[i] = -umax[i]
        if abs(u[i]) > peak:
            peak = abs(u[i])
    if same:
        # the plant is the controller's model: reuse ddq from xi
        for i in range(n):
            dx[i] = x[2 * n + i]
            dx[n + i] = x[3 * n + i]
            dx[2 * n + i] = xi[2 * n + i]
            dx[3 * n + i] = (u[i] - ke[i] * (x[n + i] - x[i]) - fth[i] * x[3 * n + i]) / jr[i]
    else:
        ok = _open_loop(plant, n, x, u, scr, dx) and ok
    return ok, peak


@njit(**_JIT)
def rk4_scratch(n):
    """(xi, w, u, stages (5, 4N): k1..k4 and the stage state)."""
    return np.empty(4 * n), np.empty(n), np.empty(n), np.empty((5, 4 * n))


@njit(**_JIT)
def rk4_step(ctrl, plant, same, K, v, umax, xc, h, scr, work, ks):
    """One classical RK4 step of the closed loop, in place on ``xc``. Returns (ok, peak |u|)
    where ok is False on a non-finite result or a singular mass matrix. ``scr``, ``work``: as
    :func:`_closed_loop_rhs`'s; ``ks`` (5, 4N): the stages k1..k4 and the stage state."""
    m = xc.shape[0]
    k1, k2, k3, k4, xs = ks[0], ks[1], ks[2], ks[3], ks[4]
    ok1, p1 = _closed_loop_rhs(ctrl, plant, same, K, v, umax, xc, scr, work, k1)
    for j in range(m):
        xs[j] = xc[j] + 0.5 * h * k1[j]
    ok2, p2 = _closed_loop_rhs(ctrl, plant, same, K, v, umax, xs, scr, work, k2)
    for j in range(m):
        xs[j] = xc[j] + 0.5 * h * k2[j]
    ok3, p3 = _closed_loop_rhs(ctrl, plant, same, K, v, umax, xs, scr, work, k3)
    for j in range(m):
        xs[j] = xc[j] + h * k3[j]
    ok4, p4 = _closed_loop_rhs(ctrl, plant, same, K, v, umax, xs, scr, work, k4)
    finite = True
    for j in range(m):
        xc[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        if not np.isfinite(xc[j]):
            finite = False
    return (ok1 and ok2 and ok3 and ok4 and finite), max(max(p1, p2), max(p3, p4))


@njit(**_JIT)
def rk4_closed_loop_batch(ctrl_model, plant_model, same, K, v, umax, x, h, nsub, out, peak):
    """Integrate the closed loop over nsub RK4 steps of size h with v held constant.

    Args:
        x: (B, 4N) start states. out: (B, 4N) end states. v: (B, N). peak: (B,) running peak |u|
            (updated in place, evaluated at every RK4 stage). Returns the number of states that
            became non-finite or met a singular mass matrix (their rows are left as computed).
    """
    ctrl = unpack_model(ctrl_model)
    plant = unpack_model(plant_model)
    nb = x.shape[0]
    n = v.shape[1]
    scr = scratch(n)
    xi, w, u, ks = rk4_scratch(n)
    work = (xi, w, u)
    bad = 0
    for bi in range(nb):
        xc = out[bi]
        for j in range(4 * n):
            xc[j] = x[bi, j]
        for _ in range(nsub):
            ok, pk = rk4_step(ctrl, plant, same, K, v[bi], umax, xc, h, scr, work, ks)
            if pk > peak[bi]:
                peak[bi] = pk
            if not ok:
                bad += 1
                break
    return bad


@njit(**_JIT)
def closed_loop_rhs_single(ctrl_model, plant_model, same, K, v, umax, x, dx):
    """dx for one state (used by the solve_ivp reference integrator). Returns ok."""
    ctrl = unpack_model(ctrl_model)
    plant = unpack_model(plant_model)
    n = v.shape[0]
    xi = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    ok, _ = _closed_loop_rhs(ctrl, plant, same, K, v, umax, x, scratch(n), (xi, w, u), dx)
    return ok


@njit(**_JIT)
def closed_loop_rhs_batch(ctrl_model, plant_model, same, K, v, umax, x, dx):
    """dx (B, 4N) for the states x (B, 4N) under their inputs v (B, N) (the stacked reference
    integrator). Returns the number of states that met a singular mass matrix."""
    ctrl = unpack_model(ctrl_model)
    plant = unpack_model(plant_model)
    n = v.shape[1]
    scr = scratch(n)
    work = (np.empty(4 * n), np.empty(n), np.empty(n))
    bad = 0
    for b in range(x.shape[0]):
        ok, _ = _closed_loop_rhs(ctrl, plant, same, K, v[b], umax, x[b], scr, work, dx[b])
        if not ok:
            bad += 1
    return bad
