"""The box program of the Init-slice box certificate: maximise the box's log-volume under its
rows (:mod:`ej_gym.certificates.box`), a log-barrier Newton method on an active set of the rows
nearest to binding, whose point is then checked against every row and scaled down until all hold
(each row's largest scale is the root of a quadratic), so the point returned satisfies every row
whatever the solver did (docs/theory.md#box-program, docs/theory.md#box-verification).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

__all__ = [
    "BoxRows",
    "box_scales",
    "concat_row_parts",
    "concat_rows",
    "optimise_box",
    "row_scales",
    "split_box",
]


class BoxRows(NamedTuple):
    """Rows ``c . d + (1/2) W . Phi^2 <= G`` with ``d = d0 + b11 h + b12 k`` (all (K, N))."""

    g: np.ndarray
    c: np.ndarray
    w: np.ndarray
    d0: np.ndarray
    b11: np.ndarray
    b12: np.ndarray
    sample: np.ndarray
    link: np.ndarray
    goal: np.ndarray

    def take(self, idx: np.ndarray) -> BoxRows:
        """The rows ``idx``."""
        return BoxRows(*(a[idx] for a in self))


def concat_rows(a: BoxRows, b: BoxRows) -> BoxRows:
    """The rows of ``a`` then those of ``b``."""
    return BoxRows(*(np.concatenate([x, y]) for x, y in zip(a, b, strict=True)))


def concat_row_parts(parts: list[BoxRows]) -> BoxRows:
    """The rows of every part, in order."""
    return BoxRows(*(np.concatenate(cols) for cols in zip(*parts, strict=True)))


def split_box(x: np.ndarray, n: int, velocity: bool) -> tuple[np.ndarray, np.ndarray]:
    """A box's half-widths as ``(h, k)``: the angles' and the speeds' (zeros at rest)."""
    return x[:n], (x[n:] if velocity else np.zeros(n))


@numba.njit(cache=True)
def row_scales(g, c, w, d0, b11, b12, h, k):
    """Per row, the largest ``t >= 0`` with the row holding at ``t (h, k)`` (inf when unbounded):
    the row is ``alpha + beta t + gamma t^2 <= g`` with ``alpha, beta, gamma >= 0``, so ``t`` is
    the positive root ``2 slack / (beta + sqrt(beta^2 + 4 gamma slack))``, ``slack = g - alpha``
    (0 when ``slack <= 0``)."""
    rows, n = c.shape
    out = np.empty(rows)
    for r in range(rows):
        cum0 = 0.0
        cum1 = 0.0
        alpha = 0.0
        beta = 0.0
        gamma = 0.0
        for j in range(n):
            e0 = d0[r, j]
            e1 = b11[r, j] * h[j] + b12[r, j] * k[j]
            cum0 += e0
            cum1 += e1
            alpha += c[r, j] * e0 + w[r, j] * cum0 * cum0
            beta += c[r, j] * e1 + 2.0 * w[r, j] * cum0 * cum1
            gamma += w[r, j] * cum1 * cum1
        slack = g[r] - alpha
        if slack <= 0.0:
            out[r] = 0.0
            continue
        den = beta + math.sqrt(beta * beta + 4.0 * gamma * slack)
        out[r] = 2.0 * slack / den if den > 0.0 else np.inf
    return out


def box_scales(rows: BoxRows, x: np.ndarray, n: int, velocity: bool) -> np.ndarray:
    """Largest ``t >= 0`` with every row holding at ``t x`` (per row; inf when unbounded)."""
    h, k = split_box(x, n, velocity)
    return row_scales(
        rows.g, rows.c, rows.w, rows.d0, rows.b11, rows.b12, np.ascontiguousarray(h),
        np.ascontiguousarray(k),
    )  # fmt: skip


@numba.njit(cache=True)
def _merit(g, c, w, d0, b11, b12, x, cap, idx, n, vel, mu):
    """The barrier objective ``-sum log x - mu (sum log slack + sum log (cap - x))`` over the
    active dims ``idx`` (inf outside the strictly feasible set)."""
    total = 0.0
    for a in idx:
        if x[a] <= 0.0 or x[a] >= cap[a]:
            return np.inf
        total -= math.log(x[a]) + mu * math.log(cap[a] - x[a])
    for r in range(g.shape[0]):
        cum = 0.0
        val = 0.0
        for j in range(n):
            d = d0[r, j] + b11[r, j] * x[j] + (b12[r, j] * x[n + j] if vel else 0.0)
            cum += d
            val += c[r, j] * d + w[r, j] * cum * cum
        slack = g[r] - val
        if slack <= 0.0:
            return np.inf
        total -= mu * math.log(slack)
    return total


@numba.njit(cache=True)
def _barrier_newton(g, c, w, d0, b11, b12, x0, cap, idx, n, vel, mus):
    """Approximately maximise ``sum log x`` (dims ``idx``) s.t. the rows and ``x <= cap`` from the
    strictly feasible ``x0``, by a damped log-barrier Newton method (Cholesky steps, Armijo
    backtracking), 12 steps at most per barrier weight. Returns a point (not trusted)."""
    rows = g.shape[0]
    dims = idx.shape[0]
    x = x0.copy()
    pos = np.full(2 * n, -1)  # active position of each dim (-1: fixed at 0)
    for a in range(dims):
        pos[idx[a]] = a
    d = np.empty(n)
    cum = np.empty(n)
    u = np.empty(n)
    tail = np.empty(n)
    jac = np.empty(dims)
    slot = np.empty(dims, np.int64)  # joint of each active dim
    for a in range(dims):
        slot[a] = idx[a] % n
    for mu in mus:
        for _ in range(12):
            grad = np.zeros(dims)
            hmat = np.zeros((dims, dims))
            for r in range(rows):
                acc = 0.0
                val = 0.0
                for j in range(n):
                    d[j] = d0[r, j] + b11[r, j] * x[j] + (b12[r, j] * x[n + j] if vel else 0.0)
                    acc += d[j]
                    cum[j] = acc
                    val += c[r, j] * d[j] + w[r, j] * acc * acc
                slack = g[r] - val
                # u_j = d val / d d_j = c_j + 2 sum_{i >= j} W_i Phi_i; tail_j = 2 sum_{i >= j} W_i
                run_u = 0.0
                run_t = 0.0
                for j in range(n - 1, -1, -1):
                    run_u += 2.0 * w[r, j] * cum[j]
                    run_t += 2.0 * w[r, j]
                    u[j] = c[r, j] + run_u
                    tail[j] = run_t
                for a in range(dims):
                    j = slot[a]
                    jac[a] = b11[r, j] if idx[a] < n else b12[r, j]
                inv = 1.0 / slack
                for a in range(dims):
                    ga = u[slot[a]] * jac[a]
                    grad[a] += mu * ga * inv
                    for b in range(a + 1):
                        gb = u[slot[b]] * jac[b]
                        hab = jac[a] * tail[max(slot[a], slot[b])] * jac[b]
                        hmat[a, b] += mu * (ga * gb * inv * inv + hab * inv)
            for a in range(dims):
                xa = x[idx[a]]
                room = cap[idx[a]] - xa
                grad[a] += -1.0 / xa + mu / room
                hmat[a, a] += 1.0 / (xa * xa) + mu / (room * room)
            # Cholesky of the (symmetric positive definite) lower triangle, then the step
            ok = True
            for a in range(dims):
                for b in range(a + 1):
                    acc = hmat[a, b]
                    for e in range(b):
                        acc -= hmat[a, e] * hmat[b, e]
                    if a == b:
                        if not acc > 0.0:
                            ok = False
                            break
                        hmat[a, a] = math.sqrt(acc)
                    else:
                        hmat[a, b] = acc / hmat[b, b]
                if not ok:
                    break
            if not ok:
                break
            step = -grad.copy()
            for a in range(dims):
                acc = step[a]
                for e in range(a):
                    acc -= hmat[a, e] * step[e]
                step[a] = acc / hmat[a, a]
            for a in range(dims - 1, -1, -1):
                acc = step[a]
                for e in range(a + 1, dims):
                    acc -= hmat[e, a] * step[e]
                step[a] = acc / hmat[a, a]
            dec = 0.0
            for a in range(dims):
                dec -= grad[a] * step[a]
            if dec < 1e-7:
                break
            f0 = _merit(g, c, w, d0, b11, b12, x, cap, idx, n, vel, mu)
            t = 1.0
            moved = False
            while t > 1e-8:
                z = x.copy()
                for a in range(dims):
                    z[idx[a]] = x[idx[a]] + t * step[a]
                if _merit(g, c, w, d0, b11, b12, z, cap, idx, n, vel, mu) <= f0 - 0.25 * t * dec:
                    x = z
                    moved = True
                    break
                t *= 0.5
            if not moved:
                break
    return x


def _solve(
    rows: BoxRows,
    x0: np.ndarray,
    cap: np.ndarray,
    active: np.ndarray,
    n: int,
    vel: bool,
    mus: tuple[float, ...] = (1e-1, 1e-2, 1e-3, 1e-4),
):
    """Approximately maximise ``sum log x`` (active dims) s.t. the rows and ``x <= cap`` from the
    strictly feasible ``x0``, by a log-barrier Newton method. Returns a point (not trusted)."""
    full = np.zeros(2 * n)
    full[: x0.shape[0]] = x0
    cap_full = np.zeros(2 * n)
    cap_full[: cap.shape[0]] = cap
    out = _barrier_newton(
        rows.g, rows.c, rows.w, rows.d0, rows.b11, rows.b12, full, cap_full,
        np.flatnonzero(active).astype(np.int64), n, vel, np.asarray(mus, dtype=np.float64),
    )  # fmt: skip
    return out[: x0.shape[0]]


def optimise_box(
    rows: BoxRows,
    x: np.ndarray,
    cap: np.ndarray,
    n: int,
    velocity: bool,
    mus: tuple[float, ...] = (1e-1, 1e-2, 1e-3, 1e-4),
) -> np.ndarray:
    """The box program on ``rows`` from the feasible ``x``: the solver's point on an active set of
    the rows nearest to binding, grown until it holds for all, then checked against EVERY row and
    scaled down until all hold (each row's largest scale is the root of a quadratic). The returned
    point satisfies every row and ``x <= cap`` whatever the solver did."""
    active = cap > 0
    if not np.any(active) or rows.g.shape[0] == 0:
        return np.where(active, cap, 0.0)
    chosen = np.zeros(rows.g.shape[0], dtype=bool)
    for _ in range(4):
        t_rows = box_scales(rows, x, n, velocity)
        t_min = float(np.min(t_rows))
        near = t_rows <= 1.5 * max(t_min, 1e-300)
        if np.sum(near | chosen) > 120:
            near = np.zeros_like(near)
            near[np.argsort(t_rows)[: max(1, 120 - int(chosen.sum()))]] = True
        chosen |= near
        start = np.where(active, np.minimum(x * min(1.0, 0.9 * t_min), 0.9 * cap), 0.0)
        if np.any(start[active] <= 0):
            break
        x = _solve(rows.take(np.flatnonzero(chosen)), start, cap, active, n, velocity, mus)
        t_rows = box_scales(rows, x, n, velocity)
        if np.all(t_rows >= 1.0):
            break
        chosen |= t_rows < 1.2
    x = np.where(active, np.minimum(x, cap), 0.0)
    return x * min(1.0, float(np.min(box_scales(rows, x, n, velocity))))
