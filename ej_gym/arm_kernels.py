"""Compiled (numba) kernels for the elastic-arm dynamics and its exact feedback linearization.

Pure functions of plain arrays; :mod:`ej_gym.dynamics` wraps them in the public ``ElasticArm``.
A *model* is the tuple ``(D, d, G, grav, ke, fq, fth, jr)`` built by
:func:`ej_gym.dynamics.model_constants`:

- ``D`` (N, N): constant symmetric matrix, ``sum over bodies of m * L L^T`` (lever arms ``L``);
- ``d`` (N,): rotational inertias carried by each link (``I_k + Jm_{k+1}``);
- ``G`` (N,): first mass moments ``sum over bodies of m * L``;
- ``grav``: gravitational acceleration along -y, m/s^2;
- ``ke, fq, fth, jr`` (N,): stiffness, link damping, motor damping, reflected motor inertia.

With absolute angles ``phi = S q`` (``S`` lower-triangular ones) and ``Delta_ab = phi_a - phi_b``
the link equation ``M q'' + C q' + g + Ke (q - theta) + Fq q' = 0`` has the closed form
(DESIGN.md section 2)::

    M = S^T (D * cos(Delta) + diag(d)) S,   C q' = S^T (D * sin(Delta)) (phi')^2,
    g = S^T (grav * G * cos(phi)).

Time derivatives along the motion are taken by hand (``d/dt cos(Delta) = -sin(Delta) Delta'``,
etc.): exact up to floating-point rounding, no finite differences. Solves with ``M`` use
``M^-1 b = S^-1 Mphi^-1 S^-T b`` and a Cholesky factorisation of ``Mphi = D * cos(Delta) + diag(d)``
(``S^-T b`` is a backward difference and ``S^-1 z`` a forward difference).

State layout: ``x = (q, theta, dq, dtheta)`` and ``xi = (q, dq, ddq, dddq)``, each flat of length 4N.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# ---------------------------------------------------------------------------------------------
# small linear-algebra helpers


@njit(cache=True)
def _cumsum(a, out):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i]
        out[i] = s


@njit(cache=True)
def _rev_cumsum(a, out):
    """out = S^T a, i.e. out_k = sum_{j >= k} a_j."""
    s = 0.0
    for i in range(a.shape[0] - 1, -1, -1):
        s += a[i]
        out[i] = s


@njit(cache=True)
def _cholesky_solve(A, b, L, out):
    """Solve A out = b for symmetric positive definite A; L is (N, N) scratch. Returns False if
    A is not numerically positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return True


@njit(cache=True)
def _solve_m(Mphi, b, L, y, z, out):
    """Solve M(q) out = b with M = S^T Mphi S. y, z are (N,) scratch."""
    n = b.shape[0]
    for k in range(n - 1):
        y[k] = b[k] - b[k + 1]
    y[n - 1] = b[n - 1]
    ok = _cholesky_solve(Mphi, y, L, z)
    out[0] = z[0]
    for k in range(1, n):
        out[k] = z[k] - z[k - 1]
    return ok


# ---------------------------------------------------------------------------------------------
# the three derivative passes


@njit(cache=True)
def _pass0(D, d, G, grav, phi, w1, cphi, sphi, Mphi, h0):
    """Mphi(phi) and h0 = (D*sin Delta) w1^2 + grav G cos(phi) (phi coordinates)."""
    n = phi.shape[0]
    for a in range(n):
        cphi[a] = np.cos(phi[a])
        sphi[a] = np.sin(phi[a])
    for a in range(n):
        acc = 0.0
        for b in range(n):
            c0 = cphi[a] * cphi[b] + sphi[a] * sphi[b]  # cos(phi_a - phi_b)
            s0 = sphi[a] * cphi[b] - cphi[a] * sphi[b]  # sin(phi_a - phi_b)
            Mphi[a, b] = D[a, b] * c0
            acc += D[a, b] * s0 * w1[b] * w1[b]
        Mphi[a, a] += d[a]
        h0[a] = acc + grav * G[a] * cphi[a]


@njit(cache=True)
def _pass1(D, G, grav, cphi, sphi, w1, w2, h1):
    """h1 = d/dt[Mphi] w2 + d/dt[(D*sin Delta) w1^2 + grav G cos phi] (phi coordinates)."""
    n = w1.shape[0]
    for a in range(n):
        acc = 0.0
        for b in range(n):
            c0 = cphi[a] * cphi[b] + sphi[a] * sphi[b]
            s0 = sphi[a] * cphi[b] - cphi[a] * sphi[b]
            d1 = w1[a] - w1[b]
            c1 = -s0 * d1
            s1 = c0 * d1
            acc += D[a, b] * (c1 * w2[b] + s1 * w1[b] * w1[b] + 2.0 * s0 * w1[b] * w2[b])
        h1[a] = acc - grav * G[a] * sphi[a] * w1[a]


@njit(cache=True)
def _pass2(D, G, grav, cphi, sphi, w1, w2, w3, r):
    """r = 2 Mphi' w3 + Mphi'' w2 + d^2/dt^2[(D*sin Delta) w1^2 + grav G cos phi]."""
    n = w1.shape[0]
    for a in range(n):
        acc = 0.0
        for b in range(n):
            c0 = cphi[a] * cphi[b] + sphi[a] * sphi[b]
            s0 = sphi[a] * cphi[b] - cphi[a] * sphi[b]
            d1 = w1[a] - w1[b]
            d2 = w2[a] - w2[b]
            c1 = -s0 * d1
            s1 = c0 * d1
            c2 = -c0 * d1 * d1 - s0 * d2
            s2 = -s0 * d1 * d1 + c0 * d2
            wb1 = w1[b]
            wb2 = w2[b]
            acc += D[a, b] * (
                2.0 * c1 * w3[b]
                + c2 * wb2
                + s2 * wb1 * wb1
                + 4.0 * s1 * wb1 * wb2
                + s0 * (2.0 * wb2 * wb2 + 2.0 * wb1 * w3[b])
            )
        r[a] = acc - grav * G[a] * (cphi[a] * w1[a] * w1[a] + sphi[a] * w2[a])


# ---------------------------------------------------------------------------------------------
# workspace: scratch arrays for one state


@njit(cache=True)
def _scratch(n):
    return np.empty((14, n)), np.empty((2, n, n))


@njit(cache=True)
def _xi_core(model, x, xi, V, Mm):
    """Compute xi = (q, dq, ddq, dddq) from x = (q, theta, dq, dtheta). Returns False when the
    mass matrix is not numerically positive definite. Leaves in V: phi, w1, w2, cphi, sphi, and
    in Mm[0] the matrix Mphi (used by the torque)."""
    D, d, G, grav, ke, fq, fth, jr = model
    n = ke.shape[0]
    q = x[0:n]
    th = x[n : 2 * n]
    dq = x[2 * n : 3 * n]
    dth = x[3 * n : 4 * n]
    phi, w1, w2, cphi, sphi = V[0], V[1], V[2], V[3], V[4]
    h, hq, rhs, y, z = V[5], V[6], V[7], V[8], V[9]
    Mphi, L = Mm[0], Mm[1]
    _cumsum(q, phi)
    _cumsum(dq, w1)
    _pass0(D, d, G, grav, phi, w1, cphi, sphi, Mphi, h)
    _rev_cumsum(h, hq)  # eta = C q' + g
    for i in range(n):
        rhs[i] = ke[i] * (th[i] - q[i]) - hq[i] - fq[i] * dq[i]
        xi[i] = q[i]
        xi[n + i] = dq[i]
    ddq = xi[2 * n : 3 * n]
    ok = _solve_m(Mphi, rhs, L, y, z, ddq)
    _cumsum(ddq, w2)
    _pass1(D, G, grav, cphi, sphi, w1, w2, h)
    _rev_cumsum(h, hq)
    for i in range(n):
        rhs[i] = ke[i] * (dth[i] - dq[i]) - fq[i] * ddq[i] - hq[i]
    dddq = xi[3 * n : 4 * n]
    ok2 = _solve_m(Mphi, rhs, L, y, z, dddq)
    return ok and ok2


@njit(cache=True)
def _torque_core(model, x, xi, w, V, Mm, u):
    """u = J Ke^-1 (M w + sigma) + Ke (theta - q) + Ftheta theta', given xi from _xi_core (whose
    scratch V, Mm must be untouched since)."""
    D, d, G, grav, ke, fq, fth, jr = model
    n = ke.shape[0]
    q = x[0:n]
    th = x[n : 2 * n]
    dth = x[3 * n : 4 * n]
    ddq = xi[2 * n : 3 * n]
    dddq = xi[3 * n : 4 * n]
    w1, w2, cphi, sphi = V[1], V[2], V[3], V[4]
    w3, r, rq, sw, t = V[10], V[11], V[12], V[13], V[5]
    Mphi = Mm[0]
    _cumsum(dddq, w3)
    _pass2(D, G, grav, cphi, sphi, w1, w2, w3, r)
    _rev_cumsum(r, rq)
    # M w = S^T Mphi S w
    _cumsum(w, sw)
    for a in range(n):
        acc = 0.0
        for b in range(n):
            acc += Mphi[a, b] * sw[b]
        t[a] = acc
    _rev_cumsum(t, r)  # r now holds M w
    for i in range(n):
        sigma = rq[i] + fq[i] * dddq[i] + ke[i] * ddq[i]
        u[i] = jr[i] / ke[i] * (r[i] + sigma) + ke[i] * (th[i] - q[i]) + fth[i] * dth[i]


@njit(cache=True)
def _link_accel(model, x, u, V, Mm, dx):
    """dx = f(x, u) for the open-loop plant. Returns False on a singular mass matrix."""
    D, d, G, grav, ke, fq, fth, jr = model
    n = ke.shape[0]
    q = x[0:n]
    th = x[n : 2 * n]
    dq = x[2 * n : 3 * n]
    dth = x[3 * n : 4 * n]
    phi, w1, cphi, sphi = V[0], V[1], V[3], V[4]
    h, hq, rhs, y, z = V[5], V[6], V[7], V[8], V[9]
    Mphi, L = Mm[0], Mm[1]
    _cumsum(q, phi)
    _cumsum(dq, w1)
    _pass0(D, d, G, grav, phi, w1, cphi, sphi, Mphi, h)
    _rev_cumsum(h, hq)
    for i in range(n):
        rhs[i] = ke[i] * (th[i] - q[i]) - hq[i] - fq[i] * dq[i]
        dx[i] = dq[i]
        dx[n + i] = dth[i]
        dx[3 * n + i] = (u[i] - ke[i] * (th[i] - q[i]) - fth[i] * dth[i]) / jr[i]
    return _solve_m(Mphi, rhs, L, y, z, dx[2 * n : 3 * n])


# ---------------------------------------------------------------------------------------------
# batched public kernels (leading batch axis)


@njit(cache=True)
def mass_matrix_batch(model, q, out):
    """out[b] = M(q[b]); q (B, N), out (B, N, N)."""
    D, d = model[0], model[1]
    nb, n = q.shape
    phi = np.empty(n)
    mphi = np.empty((n, n))
    tmp = np.empty((n, n))
    for bi in range(nb):
        _cumsum(q[bi], phi)
        for a in range(n):
            for b in range(n):
                mphi[a, b] = D[a, b] * np.cos(phi[a] - phi[b])
            mphi[a, a] += d[a]
        # tmp = Mphi S (column sums from the right), out = S^T tmp
        for a in range(n):
            s = 0.0
            for b in range(n - 1, -1, -1):
                s += mphi[a, b]
                tmp[a, b] = s
        for b in range(n):
            s = 0.0
            for a in range(n - 1, -1, -1):
                s += tmp[a, b]
                out[bi, a, b] = s


@njit(cache=True)
def bias_forces_batch(model, q, dq, out):
    """out[b] = C(q, dq) dq + g(q)."""
    D, d, G, grav = model[0], model[1], model[2], model[3]
    nb, n = q.shape
    V, Mm = _scratch(n)
    for bi in range(nb):
        _cumsum(q[bi], V[0])
        _cumsum(dq[bi], V[1])
        _pass0(D, d, G, grav, V[0], V[1], V[3], V[4], Mm[0], V[5])
        _rev_cumsum(V[5], out[bi])


@njit(cache=True)
def state_derivative_batch(model, x, u, out):
    """out[b] = f(x[b], u[b]). Returns the number of states with a singular mass matrix."""
    nb = x.shape[0]
    n = u.shape[1]
    V, Mm = _scratch(n)
    bad = 0
    for bi in range(nb):
        if not _link_accel(model, x[bi], u[bi], V, Mm, out[bi]):
            bad += 1
    return bad


@njit(cache=True)
def xi_batch(model, x, out):
    """out[b] = xi(x[b])."""
    nb = x.shape[0]
    n = x.shape[1] // 4
    V, Mm = _scratch(n)
    bad = 0
    for bi in range(nb):
        if not _xi_core(model, x[bi], out[bi], V, Mm):
            bad += 1
    return bad


@njit(cache=True)
def state_from_xi_batch(model, xi, out):
    """out[b] = x such that xi(x) = xi[b] (explicit inverse, DESIGN.md section 3)."""
    D, d, G, grav, ke, fq, fth, jr = model
    nb = xi.shape[0]
    n = ke.shape[0]
    V, Mm = _scratch(n)
    phi, w1, w2, cphi, sphi, h, hq, t, mq = V[0], V[1], V[2], V[3], V[4], V[5], V[6], V[7], V[8]
    Mphi = Mm[0]
    for bi in range(nb):
        s = xi[bi]
        q = s[0:n]
        dq = s[n : 2 * n]
        ddq = s[2 * n : 3 * n]
        dddq = s[3 * n : 4 * n]
        _cumsum(q, phi)
        _cumsum(dq, w1)
        _cumsum(ddq, w2)
        _pass0(D, d, G, grav, phi, w1, cphi, sphi, Mphi, h)
        _rev_cumsum(h, hq)
        # M ddq
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += Mphi[a, b] * w2[b]
            t[a] = acc
        _rev_cumsum(t, mq)
        o = out[bi]
        for i in range(n):
            o[i] = q[i]
            o[n + i] = q[i] + (mq[i] + hq[i] + fq[i] * dq[i]) / ke[i]
            o[2 * n + i] = dq[i]
        # theta' = q' + Ke^-1 (M dddq + S^T h1 + Fq ddq)
        _pass1(D, G, grav, cphi, sphi, w1, w2, h)
        _rev_cumsum(h, hq)
        _cumsum(dddq, w2)  # reuse as S dddq
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += Mphi[a, b] * w2[b]
            t[a] = acc
        _rev_cumsum(t, mq)
        for i in range(n):
            o[3 * n + i] = dq[i] + (mq[i] + hq[i] + fq[i] * ddq[i]) / ke[i]


@njit(cache=True)
def linearizing_torque_batch(model, x, w, out):
    """out[b] = u with q'''' = w[b] exactly at x[b]. Returns the count of singular states."""
    nb = x.shape[0]
    n = w.shape[1]
    V, Mm = _scratch(n)
    xi = np.empty(4 * n)
    bad = 0
    for bi in range(nb):
        if not _xi_core(model, x[bi], xi, V, Mm):
            bad += 1
        _torque_core(model, x[bi], xi, w[bi], V, Mm, out[bi])
    return bad


# ---------------------------------------------------------------------------------------------
# closed loop in plant mode


@njit(cache=True)
def _closed_loop_rhs(ctrl, plant, same, K, v, umax, x, V, Mm, xi, w, u, dx):
    """dx = f_plant(x, clip(u_ctrl(x, K xi_ctrl(x) + v))). Returns (ok, |u| peak over links)."""
    n = v.shape[0]
    ok = _xi_core(ctrl, x, xi, V, Mm)
    for i in range(n):
        acc = v[i]
        for k in range(4):
            acc += K[i, k] * xi[k * n + i]
        w[i] = acc
    _torque_core(ctrl, x, xi, w, V, Mm, u)
    peak = 0.0
    for i in range(n):
        if u[i] > umax[i]:
            u[i] = umax[i]
        elif u[i] < -umax[i]:
            u[i] = -umax[i]
        if abs(u[i]) > peak:
            peak = abs(u[i])
    if same:
        # reuse ddq from xi: the plant is the controller's model
        D, d, G, grav, ke, fq, fth, jr = plant
        for i in range(n):
            dx[i] = x[2 * n + i]
            dx[n + i] = x[3 * n + i]
            dx[2 * n + i] = xi[2 * n + i]
            dx[3 * n + i] = (u[i] - ke[i] * (x[n + i] - x[i]) - fth[i] * x[3 * n + i]) / jr[i]
    else:
        ok = _link_accel(plant, x, u, V, Mm, dx) and ok
    return ok, peak


@njit(cache=True)
def rk4_closed_loop_batch(ctrl, plant, same, K, v, umax, x, h, nsub, out, peak):
    """Integrate the closed loop over nsub RK4 steps of size h with v held constant.

    Args:
        x: (B, 4N) start states. out: (B, 4N) end states. v: (B, N). peak: (B,) running peak |u|
            (updated in place, evaluated at every RK4 stage). Returns the number of states that
            became non-finite or met a singular mass matrix (their rows are left as computed).
    """
    nb = x.shape[0]
    n = v.shape[1]
    V, Mm = _scratch(n)
    xi = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    k1 = np.empty(4 * n)
    k2 = np.empty(4 * n)
    k3 = np.empty(4 * n)
    k4 = np.empty(4 * n)
    xs = np.empty(4 * n)
    bad = 0
    for bi in range(nb):
        vb = v[bi]
        xc = out[bi]
        xc[:] = x[bi]
        good = True
        for _ in range(nsub):
            ok1, p1 = _closed_loop_rhs(ctrl, plant, same, K, vb, umax, xc, V, Mm, xi, w, u, k1)
            for j in range(4 * n):
                xs[j] = xc[j] + 0.5 * h * k1[j]
            ok2, p2 = _closed_loop_rhs(ctrl, plant, same, K, vb, umax, xs, V, Mm, xi, w, u, k2)
            for j in range(4 * n):
                xs[j] = xc[j] + 0.5 * h * k2[j]
            ok3, p3 = _closed_loop_rhs(ctrl, plant, same, K, vb, umax, xs, V, Mm, xi, w, u, k3)
            for j in range(4 * n):
                xs[j] = xc[j] + h * k3[j]
            ok4, p4 = _closed_loop_rhs(ctrl, plant, same, K, vb, umax, xs, V, Mm, xi, w, u, k4)
            finite = True
            for j in range(4 * n):
                xc[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
                if not np.isfinite(xc[j]):
                    finite = False
            pk = max(max(p1, p2), max(p3, p4))
            if pk > peak[bi]:
                peak[bi] = pk
            if not (ok1 and ok2 and ok3 and ok4 and finite):
                good = False
                break
        if not good:
            bad += 1
    return bad


@njit(cache=True)
def closed_loop_rhs_single(ctrl, plant, same, K, v, umax, x, dx):
    """dx for one state (used by the solve_ivp reference integrator). Returns ok."""
    n = v.shape[0]
    V, Mm = _scratch(n)
    xi = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    ok, _ = _closed_loop_rhs(ctrl, plant, same, K, v, umax, x, V, Mm, xi, w, u, dx)
    return ok
