"""Init-slice box certificates: the largest box of Init states that one signal ``v(t)`` provably
steers to the Goal without collision (docs/theory.md#box-certificate).

A nominal rollout starts at ``xi0`` (linear coordinates, flat layout ``[q, dq, ddq, dddq]``) and
applies the piecewise-constant ``v`` through the exact linearization and ``w = K xi + v``. The
certified set is the box ``{|q - q0| <= h, |dq - dq0| <= k}`` of Init-slice states (``k = 0`` and
``dq = 0`` at rest) about the nominal's own Init coordinates, with the states within its
off-slice tolerance of the slice; every claim is about the arm model (plant equal to the model,
no torque limits). The proof bounds the exact joint tube of the linear error dynamics (B1), its
growth over each sub-sample's window and the nominal's own motion there (B2, B3), and writes rows
for the workspace displacement (B4), the clearance of every link from every obstacle (B5) and the
Goal at the arrival time (B6), each convex and nondecreasing in ``(h, k)``. A log-barrier program
maximises the box's log-volume under them; its point is then checked against every kept row
exactly and shrunk until all hold, so soundness never depends on the solver, and every comparison
fails closed on NaN. The independent checker (:mod:`ej_gym.certificates.checker`) decides every
row again with outward rounding. The proofs: docs/theory.md#joint-tube,
docs/theory.md#continuous-time, docs/theory.md#workspace-displacement,
docs/theory.md#directional-clearance, docs/theory.md#goal-rows; the program and its verification:
docs/theory.md#box-program, docs/theory.md#box-verification.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import scipy.linalg

from ej_gym.certificates.box_program import (
    BoxRows,
    box_scales,
    concat_row_parts,
    concat_rows,
    optimise_box,
    split_box,
)
from ej_gym.certificates.sets.base import OFF_SLICE_TOLERANCE
from ej_gym.model.linear import LinearDesign
from ej_gym.task.geometry import DiskRegion, PolygonRegion, segment_core_closest_pair
from ej_gym.task.geometry.registry import WorkspaceGoal
from ej_gym.task.scenario import JointBoxGoal, Scenario

__all__ = [
    "OFF_SLICE_TOLERANCE",
    "BoxCertificate",
    "certify_box",
    "goal_rows",
    "transition_at_samples",
    "window_growth",
]

_BOX_SHRINK = 1.0 - 1e-8
_COARSE = 4  # sub-sample stride of the pass that chooses the arrival time and the box's shape
_CHUNK = 32 * _COARSE  # sub-samples per chunk of that pass
_DISK_EDGES = 64  # edges of the polygon inscribed in a disk Goal (loses radius * 1.2e-3)
_E_INFLATE = 1e-6
_TRANSITIONS: dict[tuple[str, float], np.ndarray] = {}
_GROWTH: dict[tuple[str, float], np.ndarray] = {}


def transition_at_samples(design: LinearDesign, h: float, count: int) -> np.ndarray:
    """``Phi_j(m h) = expm(Acl_j m h)`` for ``m = 0 .. count - 1``, shape (count, N, 4, 4),
    by repeated products of the exact one-step matrix (cached per design and ``h``)."""
    key = (design.fingerprint(), float(h))
    have = _TRANSITIONS.get(key)
    if have is not None and have.shape[0] >= count:
        return have[:count]
    step = design.discretize(h)[0]  # (N, 4, 4)
    n = design.n_links
    out = np.empty((max(count, 1), n, 4, 4))
    out[0] = np.eye(4)
    for m in range(1, out.shape[0]):
        out[m] = step @ out[m - 1]
    out.setflags(write=False)
    _TRANSITIONS[key] = out
    if len(_TRANSITIONS) > 16:
        _TRANSITIONS.pop(next(iter(_TRANSITIONS)))
    return out[:count]


def window_growth(design: LinearDesign, r: float) -> np.ndarray:
    """``E_j = expm(|Acl_j| r) - I`` inflated by a relative 1e-6, (N, 4, 4): an elementwise bound
    on ``|expm(Acl_j tau) - I|`` for every ``|tau| <= r`` (B2); where that exceeds 1 (a fast
    design), the smaller bound of the diagonally scaled coordinates
    (:func:`~ej_gym.certificates.robust_tube.scaled_growth`). Cached per design and ``r``."""
    key = (design.fingerprint(), float(r))
    out = _GROWTH.get(key)
    if out is None:
        acl = np.abs(np.asarray(design.closed_loop_matrices))
        with np.errstate(over="ignore", invalid="ignore"):
            e = np.stack([scipy.linalg.expm(a * r) for a in acl]) - np.eye(4)
        out = np.maximum(e, 0.0) * (1.0 + _E_INFLATE)
        if not (np.all(np.isfinite(out)) and np.max(out) <= 1.0):
            # a fast design: the bound in diagonally scaled coordinates is far smaller
            from ej_gym.certificates.robust_tube import scaled_growth

            out = scaled_growth(np.asarray(design.closed_loop_matrices), float(r))
        out.setflags(write=False)
        _GROWTH[key] = out
        if len(_GROWTH) > 16:
            _GROWTH.pop(next(iter(_GROWTH)))
    return out


class BoxCertificate(NamedTuple):
    """What :func:`certify_box` proves.

    Attributes:
        box: (D,) certified half-widths in Init coordinates (rad; rad/s for the speed entries when
            ``D = 2N``), or None when no box is proven.
        arrival_time: the period end ``T'`` at which every box state is in the Goal, s.
        binding: ``"goal"``, ``"unsafe"`` or ``"cap"``: what stops the box from growing.
        binding_time: time of the binding row, s; ``binding_link``: its link (0-based, -1 none).
        n_rows: rows kept after dropping those that hold at the caps.
        arrival_sample: the sub-sample index of ``T'`` (-1 when none).
    """

    box: np.ndarray | None
    arrival_time: float | None
    binding: str | None
    binding_time: float | None
    binding_link: int
    n_rows: int
    arrival_sample: int = -1


@numba.njit(cache=True)
def _tube(phi, ehalf, blocks, z, gain, v_right, v_left, h, off, tol):
    """The tube terms of (B1)-(B3) per sub-sample and joint, each (M, N): the exact tube
    ``|Phi11|``, ``|Phi12|``, ``|(Phi z)_1| + sum_{c >= off} tol_c |Phi_1c|`` (``tol`` (4,))
    and its window bound
    ``b11, b12`` (``sup |Phi_1c|`` on the window, (B2)) with the fixed part ``d0`` (the window's
    ``|(Phi z)_1|`` bound, the off-slice term and the nominal's motion (B3), with
    ``w = K_j xi_j + v`` of the interval on either side, ``gain`` the (N, 4) ``K``)."""
    m_all = phi.shape[0]
    n = phi.shape[1]
    b11e = np.empty((m_all, n))
    b12e = np.empty((m_all, n))
    fe = np.empty((m_all, n))
    b11 = np.empty((m_all, n))
    b12 = np.empty((m_all, n))
    d0 = np.empty((m_all, n))
    pz = np.empty(4)
    win = np.empty(4)
    for m in range(m_all):
        for j in range(n):
            for a in range(4):
                acc = 0.0
                for b in range(4):
                    acc += phi[m, j, a, b] * z[j, b]
                pz[a] = acc
            for c in range(4):
                acc = abs(phi[m, j, 0, c])
                for i in range(4):
                    acc += ehalf[j, 0, i] * abs(phi[m, j, i, c])
                win[c] = acc
            b11e[m, j] = abs(phi[m, j, 0, 0])
            b12e[m, j] = abs(phi[m, j, 0, 1])
            exact_off = 0.0
            window_off = 0.0
            for c in range(off, 4):
                exact_off += tol[c] * abs(phi[m, j, 0, c])
                window_off += tol[c] * win[c]
            fe[m, j] = abs(pz[0]) + exact_off
            b11[m, j] = win[0]
            b12[m, j] = win[1]
            grow = 0.0
            for a in range(4):
                grow += ehalf[j, 0, a] * abs(pz[a])
            fbar = abs(pz[0]) + grow + window_off
            # (B3): |ddq_j| on each half window, y = xi' = (dq, ddq, dddq, w)
            kxi = 0.0
            for a in range(4):
                kxi += gain[j, a] * blocks[m, j, a]
            right = ehalf[j, 1, 3] * abs(kxi + v_right[m, j])
            left = ehalf[j, 1, 3] * abs(kxi + v_left[m, j])
            for a in range(3):
                right += ehalf[j, 1, a] * abs(blocks[m, j, a + 1])
                left += ehalf[j, 1, a] * abs(blocks[m, j, a + 1])
            accel = abs(blocks[m, j, 2]) + max(right, left)
            d0[m, j] = 0.5 * h * abs(blocks[m, j, 1]) + 0.125 * h * h * accel + fbar
    return b11e, b12e, fe, b11, b12, d0


# -- geometry rows (B4-B5) -------------------------------------------------------------------------


@numba.njit(cache=True)
def _seg_point_distance(ax, ay, bx, by, px, py):
    ux = bx - ax
    uy = by - ay
    l2 = ux * ux + uy * uy
    t = 0.0 if l2 <= 0.0 else ((px - ax) * ux + (py - ay) * uy) / l2
    t = min(1.0, max(0.0, t))
    return math.hypot(ax + t * ux - px, ay + t * uy - py)


@numba.njit(cache=True)
def _grow_int(a, size):
    # element loops, not slice assignment: a slice assignment compiles numba's broadcasting
    # error path (string formatting), seconds of compile time for the same copy
    out = np.empty(size, np.int64)
    for i in range(a.shape[0]):
        out[i] = a[i]
    return out


@numba.njit(cache=True)
def _grow_float(a, size):
    out = np.empty(size)
    for i in range(a.shape[0]):
        out[i] = a[i]
    return out


@numba.njit(cache=True)
def _grow_rows(a, size):
    out = np.zeros((size, a.shape[1]))
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[i, j] = a[i, j]
    return out


@numba.njit(cache=True)
def _obstacle_rows(
    q, dq, half_h, lengths, half_widths, table, verts, d0, b11, b12, caps, epsilon, window
):  # fmt: skip
    """Rows (B5) of the sub-samples ``m_start, m_start + stride, ...`` before ``m_stop``
    (``window = (m_start, m_stop, stride)``) that do not hold at the caps (``caps = (cap_h,
    cap_k)``), and the first of those sub-samples whose rows fail at a zero box (``m_stop`` when
    none). Returns ``(count, first_infeasible, sample, link, s, G, c, W)`` (the first ``count``
    entries are valid)."""
    cap_h, cap_k = caps
    m_start, m_stop, stride = window
    n = lengths.shape[0]
    n_obst = table.shape[0]
    size = 256
    out_m = np.empty(size, np.int64)
    out_k = np.empty(size, np.int64)
    out_s = np.empty(size)
    out_g = np.empty(size)
    out_c = np.zeros((size, n))
    out_w = np.zeros((size, n))
    capcum = np.empty(n)
    joints = np.empty((n + 1, 2))
    dcap = np.empty(n)
    count = 0
    bad = m_stop
    for m in range(m_start, m_stop, stride):
        phi = 0.0
        joints[0, 0] = 0.0
        joints[0, 1] = 0.0
        for i in range(n):
            phi += q[m, i]
            joints[i + 1, 0] = joints[i, 0] + lengths[i] * math.cos(phi)
            joints[i + 1, 1] = joints[i, 1] + lengths[i] * math.sin(phi)
        acc = 0.0
        for j in range(n):
            dcap[j] = d0[m, j] + b11[m, j] * cap_h[j] + b12[m, j] * cap_k[j]
            acc += dcap[j]
            capcum[j] = acc
        reach = 0.0  # sum_{i < k} l_i, the path length from the base to joint k
        lever_sum = 0.0  # sum_{j < k} reach_j dcap_j
        quad_sum = 0.0  # sum_{j < k} l_j capcum_j^2
        for k in range(n):
            ax = joints[k, 0]
            ay = joints[k, 1]
            bx = joints[k + 1, 0]
            by = joints[k + 1, 1]
            # obstacle-free bounds of the rows at the caps (an obstacle farther than them gives
            # no row): the norm bound sum_j |p - joint_j| dcap_j + sum_i L_i capcum_i^2 / 2 over
            # both endpoints, and above it the same with |p - joint_j| <= the path length from
            # joint j (largest at the far endpoint), computed in O(1) per link from prefix sums
            lever_sum += reach * dcap[k]
            reach += lengths[k]
            loose = reach * capcum[k] - lever_sum + 0.5 * (quad_sum + lengths[k] * capcum[k] ** 2)
            quad_sum += lengths[k] * capcum[k] ** 2
            worst = -1.0  # the norm bound, computed when the loose bound does not suffice
            for o in range(n_obst):
                start = int(table[o, 0])
                stop = int(table[o, 1])
                # the bounding circle's distance bounds the obstacle's from below
                lower = _seg_point_distance(ax, ay, bx, by, table[o, 3], table[o, 4]) - table[o, 5]
                if lower - half_widths[k] - epsilon > loose:
                    continue  # every row of this obstacle holds at the caps
                if worst < 0.0:
                    worst = 0.0
                    for e in range(2):
                        px = ax if e == 0 else bx
                        py = ay if e == 0 else by
                        s = 0.0 if e == 0 else lengths[k]
                        lin = 0.0
                        quad = 0.0
                        cum = 0.0
                        for j in range(k + 1):
                            lin += math.hypot(px - joints[j, 0], py - joints[j, 1]) * dcap[j]
                            cum += dcap[j]
                            quad += (lengths[j] if j < k else s) * cum * cum
                        worst = max(worst, lin + 0.5 * quad)
                if lower - half_widths[k] - epsilon > worst:
                    continue  # every row of this obstacle holds at the caps
                pair = segment_core_closest_pair(ax, ay, bx, by, verts, start, stop)
                dist, sx, sy, ox, oy = pair
                if dist <= 0.0:
                    if m < bad:
                        bad = m
                    continue
                nx = (sx - ox) / dist
                ny = (sy - oy) / dist
                support = -np.inf
                for i in range(start, stop):
                    support = max(support, nx * verts[i, 0] + ny * verts[i, 1])
                b = support + table[o, 2] + half_widths[k]
                for e in range(2):
                    px = ax if e == 0 else bx
                    py = ay if e == 0 else by
                    s = 0.0 if e == 0 else lengths[k]
                    g = nx * px + ny * py - b - epsilon
                    # (B3') the nominal's own motion enters d0 as (h/2)|dq_j| per joint; to first
                    # order the point moves by (h/2)|n . J dq|: refund the difference
                    signed = 0.0
                    unsigned = 0.0
                    for j in range(k + 1):
                        cj = -nx * (py - joints[j, 1]) + ny * (px - joints[j, 0])
                        signed += cj * dq[m, j]
                        unsigned += abs(cj * dq[m, j])
                    g += half_h * (unsigned - abs(signed))
                    if count == size:  # grow the output (rows that hold at the caps are few)
                        size *= 2
                        out_m = _grow_int(out_m, size)
                        out_k = _grow_int(out_k, size)
                        out_s = _grow_float(out_s, size)
                        out_g = _grow_float(out_g, size)
                        out_c = _grow_rows(out_c, size)
                        out_w = _grow_rows(out_w, size)
                    lin0 = 0.0
                    lincap = 0.0
                    quad0 = 0.0
                    quadcap = 0.0
                    cum0 = 0.0
                    cumcap = 0.0
                    for j in range(k + 1):
                        c = abs(-nx * (py - joints[j, 1]) + ny * (px - joints[j, 0]))
                        lin0 += c * d0[m, j]
                        lincap += c * dcap[j]
                        cum0 += d0[m, j]
                        cumcap += dcap[j]
                        # (B4'): n . r = (cos d - 1) n . u + (sin d - d) n . u_perp, with
                        # -d^2/2 <= cos d - 1 <= 0 and |sin d - d| <= min(|d|/6, 1/2) d^2, so
                        # n . r >= -(d^2/2) max(n . u, 0) - min(Phi/6, 1/2) d^2 |n . u_perp|
                        ux = (joints[j + 1, 0] - joints[j, 0]) / lengths[j]
                        uy = (joints[j + 1, 1] - joints[j, 1]) / lengths[j]
                        along = max(nx * ux + ny * uy, 0.0)
                        across = abs(-nx * uy + ny * ux)
                        third = min(capcum[j] / 6.0, 0.5)  # |sin d - d| <= min(|d|/6, 1/2) d^2
                        w = (lengths[j] if j < k else s) * (0.5 * along + across * third)
                        out_w[count, j] = w
                        quad0 += w * cum0 * cum0
                        quadcap += w * cumcap * cumcap
                    if lin0 + quad0 >= g:
                        if m < bad:
                            bad = m
                    if lincap + quadcap < g:
                        for j in range(k + 1):
                            out_w[count, j] = 0.0
                        continue  # holds for every box within the caps
                    out_m[count] = m
                    out_k[count] = k
                    out_s[count] = s
                    out_g[count] = g
                    for j in range(k + 1):
                        out_c[count, j] = abs(-nx * (py - joints[j, 1]) + ny * (px - joints[j, 0]))
                    count += 1
    return count, bad, out_m, out_k, out_s, out_g, out_c, out_w


# -- the box program ------------------------------------------------------------------------------


def _goal_edges(goal) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals ``nu`` (F, 2) and offsets ``beta`` (F,) of a workspace Goal's edges:
    a point is inside iff ``nu . x <= beta`` for every edge. A disk is replaced by its inscribed
    regular polygon (shrunk by a relative 1e-12 against the rounding of its vertices), which lies
    inside it."""
    if isinstance(goal, WorkspaceGoal):
        goal = goal.region()
    if isinstance(goal, DiskRegion):
        ang = 2.0 * np.pi * np.arange(_DISK_EDGES) / _DISK_EDGES
        verts = np.asarray(goal.center) + goal.radius * (1.0 - 1e-12) * np.stack(
            [np.cos(ang), np.sin(ang)], axis=1
        )
    elif isinstance(goal, PolygonRegion):
        verts = np.asarray(goal.vertices, dtype=np.float64)  # CCW
    else:
        raise TypeError(f"certify_box: unsupported goal type {type(goal).__name__}")
    edge = np.roll(verts, -1, axis=0) - verts
    nu = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.hypot(edge[:, 0], edge[:, 1])[:, None]
    return np.ascontiguousarray(nu), np.sum(nu * verts, axis=1)


@numba.njit(cache=True)
def _goal_scales(q, samples, lengths, nu, beta, b11, b12, d0, h, k, cap_h, cap_k, epsilon):
    """Per sub-sample in ``samples``, the smallest scale ``t`` over the goal rows (B6) of a
    workspace Goal along the box ``(h, k)``: the same rows as :func:`goal_rows` with ``cap``
    (edges that hold at the caps by the norm bound are left out; inf when none is left). It
    ranks the arrival candidates and proves nothing."""
    n = lengths.shape[0]
    f = nu.shape[0]
    out = np.full(samples.shape[0], np.inf)
    joints = np.empty((n + 1, 2))
    lever = np.empty((n, 2))
    for ci in range(samples.shape[0]):
        m = samples[ci]
        phi = 0.0
        joints[0, 0] = 0.0
        joints[0, 1] = 0.0
        for i in range(n):
            phi += q[m, i]
            joints[i + 1, 0] = joints[i, 0] + lengths[i] * math.cos(phi)
            joints[i + 1, 1] = joints[i, 1] + lengths[i] * math.sin(phi)
        norm = 0.0
        cum = 0.0
        for j in range(n):
            lever[j, 0] = joints[n, 0] - joints[j, 0]
            lever[j, 1] = joints[n, 1] - joints[j, 1]
            acap = d0[m, j] + b11[m, j] * cap_h[j] + b12[m, j] * cap_k[j]
            cum += acap
            norm += math.hypot(lever[j, 0], lever[j, 1]) * acap + 0.5 * lengths[j] * cum * cum
        for e in range(f):
            g = beta[e] - nu[e, 0] * joints[n, 0] - nu[e, 1] * joints[n, 1] - epsilon
            if not g < norm:
                continue
            cum0 = 0.0
            cum1 = 0.0
            alpha = 0.0
            lin = 0.0
            gamma = 0.0
            for j in range(n):
                c = abs(-nu[e, 0] * lever[j, 1] + nu[e, 1] * lever[j, 0])
                w = 0.5 * lengths[j]
                e0 = d0[m, j]
                e1 = b11[m, j] * h[j] + b12[m, j] * k[j]
                cum0 += e0
                cum1 += e1
                alpha += c * e0 + w * cum0 * cum0
                lin += c * e1 + 2.0 * w * cum0 * cum1
                gamma += w * cum1 * cum1
            slack = g - alpha
            if slack <= 0.0:
                t = 0.0
            else:
                den = lin + math.sqrt(lin * lin + 4.0 * gamma * slack)
                t = 2.0 * slack / den if den > 0.0 else np.inf
            out[ci] = min(out[ci], t)
    return out


def goal_rows(
    scenario: Scenario,
    q: np.ndarray,
    samples: np.ndarray,
    b11: np.ndarray,
    b12: np.ndarray,
    d0: np.ndarray,
    epsilon: float,
    cap: np.ndarray | None = None,
) -> BoxRows:
    """The goal rows (B6) at the given sub-samples (exact tube ``b11, b12, d0`` (M, N)). With
    ``cap`` (D,), polygon edges that hold for every box within it by the norm bound
    ``sum_j |p - joint_j| a_j + sum_i l_i A_i^2 / 2`` are left out."""
    n = scenario.n_links
    lengths = np.asarray(scenario.arm.link_lengths, dtype=np.float64)
    ms = np.asarray(samples, dtype=np.int64)
    goal = scenario.goal
    if isinstance(goal, JointBoxGoal):
        qm = q[ms]  # (C, N)
        margin = np.minimum(qm - goal.q_low, goal.q_high - qm) - epsilon
        count = ms.shape[0] * n
        c = np.tile(np.eye(n), (ms.shape[0], 1))
        rep = np.repeat(ms, n)
        return BoxRows(
            margin.reshape(-1), c, np.zeros((count, n)), d0[rep], b11[rep], b12[rep], rep,
            np.full(count, -1), np.ones(count, dtype=bool),
        )  # fmt: skip
    joints = scenario.joint_positions(q[ms])  # (C, N + 1, 2)
    tip = joints[:, n]  # (C, 2)
    lever = tip[:, None, :] - joints[:, :n]  # (C, N, 2): p - joint_j
    w_all = np.broadcast_to(0.5 * lengths, (ms.shape[0], n))  # |R| <= sum_i l_i Phi_i^2 / 2
    nu, beta = _goal_edges(goal)
    f = nu.shape[0]
    g = (beta[None, :] - tip @ nu.T - epsilon).reshape(-1)  # (C * F,)
    # |nu . rot90(p - joint_j)| with rot90(x, y) = (-y, x)
    dots = (
        -nu[None, :, None, 0] * lever[:, None, :, 1] + nu[None, :, None, 1] * lever[:, None, :, 0]
    )
    c = np.abs(dots).reshape(-1, n)
    rep = np.repeat(ms, f)
    rows = BoxRows(
        g, c, np.repeat(w_all, f, axis=0), d0[rep], b11[rep], b12[rep], rep,
        np.full(rep.shape[0], -1), np.ones(rep.shape[0], dtype=bool),
    )  # fmt: skip
    if cap is None:
        return rows
    cap_k = cap[n:] if cap.shape[0] == 2 * n else np.zeros(n)
    acap = d0[ms] + b11[ms] * cap[:n] + b12[ms] * cap_k  # (C, N)
    big = np.cumsum(acap, axis=1)
    norm = np.sum(np.hypot(lever[..., 0], lever[..., 1]) * acap, axis=1) + np.sum(
        0.5 * lengths * big * big, axis=1
    )
    return rows.take(np.flatnonzero(g < np.repeat(norm, f)))


def certify_box(
    scenario: Scenario,
    design: LinearDesign,
    xi: np.ndarray,
    v: np.ndarray,
    *,
    samples_per_period: int,
    goal_ok: np.ndarray,
    epsilon: float = 1e-9,
    inflation: np.ndarray | None = None,
    max_box: np.ndarray | None = None,
    off_slice: np.ndarray | None = None,
) -> BoxCertificate:
    """Prove the largest box (log-volume) of Init states about the nominal's start (B1-B6).

    Args:
        scenario: the task (arm, obstacles, Goal, Init: its half-widths set the caps and the
            reference shape, and whether the box has speed entries).
        design: the linear design.
        xi: (M, 4N) exact nominal at the sub-samples ``t_m = m h``, ``h = dt / samples_per_period``.
        v: (steps, N) the signal, rad/s^4, one row per control period.
        samples_per_period: sub-samples per control period.
        goal_ok: (M,) whether sub-sample ``m`` is an admissible arrival time (the nominal in the
            Goal with margin, at or before ``t_max``); only period ends (``m`` a multiple of
            ``samples_per_period``, ``m > 0``) are ever used.
        epsilon: margin subtracted from every clearance and goal margin, m (rad for a joint box).
        inflation: (M, N) rad, or None: a proven bound on how much more than the model's own
            tube each joint angle can deviate on the window of each sub-sample (the robust
            tube's forced part, :mod:`ej_gym.certificates.robust_tube`), added to every row's
            angle deviations ``d_j`` and to the goal rows' ``a_j``; it must hold for every box
            within ``max_box``.
        max_box: (D,) or None: the box may not exceed this (the box the inflation was proven
            for).
        off_slice: (3,) the tolerance off the Init slice per derivative order (``dq``, ``ddq``,
            ``dddq``) of the states the box holds; default
            :data:`~ej_gym.certificates.sets.base.OFF_SLICE_TOLERANCE` for each.

    Returns:
        A :class:`BoxCertificate` (``box`` None when nothing is proven).
    """
    n = design.n_links
    s = int(samples_per_period)
    h = scenario.control_period / s
    m_all = xi.shape[0]
    velocity = bool(scenario.init.has_velocity)
    none = BoxCertificate(None, None, None, None, -1, 0)
    index = np.arange(xi.shape[0])
    goal_ok = np.asarray(goal_ok, dtype=bool) & (index % s == 0) & (index > 0)
    cand = np.flatnonzero(goal_ok)
    if cand.size == 0:
        return none
    m_stop = int(cand[-1]) + 1
    xi = xi[:m_stop]
    m_all = m_stop
    phi = transition_at_samples(design, h, m_all)  # (M, N, 4, 4)
    ehalf = window_growth(design, 0.5 * h)  # (N, 4, 4)
    blocks = xi.reshape(m_all, 4, n).transpose(0, 2, 1)  # (M, N, 4): (q, dq, ddq, dddq)
    z = -blocks[0].copy()  # the offset of an Init-slice state off the free coordinates
    z[:, 0] = 0.0
    if velocity:
        z[:, 1] = 0.0
    # (B1) exact tube, (B2) its bound on the window of each sub-sample, (B3) the nominal's own
    # motion on each window: q_j(t) - q_j(t_m) = tau dq_j(t_m) + rho_j, |rho_j| <= (h^2 / 8)
    # sup |ddq_j| (ddq is continuous; y = xi' obeys y' = Acl y per interval, with w = K xi + v
    # of the interval on either side)
    idx = np.arange(m_all)
    v_right = np.ascontiguousarray(v[np.minimum(idx // s, v.shape[0] - 1)], dtype=np.float64)
    v_left = np.ascontiguousarray(v[np.maximum((idx - 1) // s, 0)], dtype=np.float64)
    off = 2 if velocity else 1  # the first coordinate Init fixes
    tol = np.full(3, OFF_SLICE_TOLERANCE) if off_slice is None else np.asarray(off_slice, float)
    tol4 = np.concatenate([[0.0], tol])  # per derivative order (q, dq, ddq, dddq)
    b11_exact, b12_exact, f_exact, b11, b12, d0 = _tube(
        phi, ehalf, np.ascontiguousarray(blocks), np.ascontiguousarray(z),
        np.ascontiguousarray(design.K, dtype=np.float64), v_right, v_left, h, off, tol4,
    )  # fmt: skip
    if inflation is not None:
        extra = np.asarray(inflation, dtype=np.float64)[:m_all]
        d0 = d0 + extra
        f_exact = f_exact + extra
    dq_nom = np.ascontiguousarray(blocks[:, :, 1])
    init = scenario.init
    if velocity:
        assert init.dq_low is not None and init.dq_high is not None  # Init has a velocity box
        half = np.concatenate([init.half_widths, 0.5 * (init.dq_high - init.dq_low)])
    else:
        half = init.half_widths
    half = np.asarray(half, dtype=np.float64)
    lengths = np.ascontiguousarray(scenario.arm.link_lengths, dtype=np.float64)
    world = scenario.world
    q = np.ascontiguousarray(blocks[:, :, 0])
    fixed = (
        q, dq_nom, 0.5 * h, lengths,
        np.ascontiguousarray(scenario.link_half_widths, dtype=np.float64),
        np.ascontiguousarray(world.table, dtype=np.float64),
        np.ascontiguousarray(world.vertices, dtype=np.float64), np.ascontiguousarray(d0),
        np.ascontiguousarray(b11), np.ascontiguousarray(b12),
    )  # fmt: skip

    def rows_within(cap: np.ndarray, stop: int, stride: int, start: int = 0) -> tuple[BoxRows, int]:
        """The rows (B5) of every ``stride``-th sub-sample in ``[start, stop)`` that can bind for
        boxes within ``cap``, and the first of those sub-samples that fails even for a zero box."""
        cap_h = np.ascontiguousarray(cap[:n])
        cap_k = np.ascontiguousarray(cap[n:] if velocity else np.zeros(n))
        count, bad, r_m, r_k, _, r_g, r_c, r_w = _obstacle_rows(
            *fixed, (cap_h, cap_k), float(epsilon), (int(start), int(stop), int(stride))
        )
        r_m, r_k = r_m[:count], r_k[:count]
        rows = BoxRows(
            r_g[:count].copy(), np.array(r_c[:count]), np.array(r_w[:count]), d0[r_m], b11[r_m],
            b12[r_m], r_m, r_k, np.zeros(count, dtype=bool),
        )  # fmt: skip
        return rows, bad

    # the caps: beyond Init's far face a box covers no more of Init
    if velocity:
        origin = np.concatenate([blocks[0, :, 0], blocks[0, :, 1]])
        lo_i, hi_i = (
            np.concatenate([init.q_low, init.dq_low]),
            np.concatenate([init.q_high, init.dq_high]),
        )
    else:
        origin, lo_i, hi_i = blocks[0, :, 0], init.q_low, init.q_high
    cap = np.where(half > 0, np.maximum(origin - lo_i, hi_i - origin), 0.0)
    if max_box is not None:
        cap = np.minimum(cap, np.asarray(max_box, dtype=np.float64))
    active = cap > 0
    ref = np.where(active, half, 0.0)
    # the goal's scale of Init's own shape at every candidate arrival (it ranks them)
    if isinstance(scenario.goal, JointBoxGoal):
        goal_all = goal_rows(scenario, q, cand, b11_exact, b12_exact, f_exact, epsilon, cap=cap)
        t_goal_m = np.full(m_stop, np.inf)
        np.minimum.at(t_goal_m, goal_all.sample, box_scales(goal_all, ref, n, velocity))
    else:
        nu, beta = _goal_edges(scenario.goal)
        ref_h, ref_k = split_box(ref, n, velocity)
        cap_h, cap_k = split_box(cap, n, velocity)
        t_goal_m = np.full(m_stop, np.inf)
        t_goal_m[cand] = _goal_scales(
            q, cand.astype(np.int64), lengths, nu, beta, b11_exact, b12_exact, f_exact,
            np.ascontiguousarray(ref_h), np.ascontiguousarray(ref_k),
            np.ascontiguousarray(cap_h), np.ascontiguousarray(cap_k), float(epsilon),
        )  # fmt: skip
    # a coarse pass (every _COARSE-th sub-sample) chooses the arrival time and the box's shape;
    # it proves nothing by itself. It runs in chunks of time and stops once no later candidate
    # can score higher: a later arrival's score is at most the obstacle scale reached so far
    # (the prefix minimum only falls) and at most its goal scale.
    grid = cand[cand % _COARSE == 0]
    if grid.size == 0:
        grid = cand
    per_m = np.full(m_stop, np.inf)
    parts: list[BoxRows] = []
    bad = m_stop
    done = 0
    best_so_far = -np.inf
    while done < m_stop:
        stop = min(done + _CHUNK, m_stop)
        part, bad_part = rows_within(cap, stop, _COARSE, done)
        parts.append(part)
        if part.g.shape[0]:
            np.minimum.at(per_m, part.sample, box_scales(part, ref, n, velocity))
        done = stop
        if bad_part < stop:
            bad = bad_part
            break
        prefix = np.minimum.accumulate(per_m[:done])
        seen = grid[grid < done]
        if seen.size:
            best_so_far = float(np.max(np.minimum(prefix[seen], t_goal_m[seen])))
        later = grid[grid >= done]
        if later.size == 0 or min(prefix[-1], float(np.max(t_goal_m[later]))) <= best_so_far:
            break
    pool = cand[(cand < bad) & (cand < done)]
    on_grid = pool[pool % _COARSE == 0]
    pool = on_grid if on_grid.size else pool
    if pool.size == 0:
        return none
    # the arrival sub-sample: the best scale of Init's own shape over the candidates
    prefix = np.minimum.accumulate(per_m)
    t_goal = t_goal_m[pool]
    score = np.minimum(prefix[pool], t_goal)
    score = np.where(score > 0, score, 0.0)  # NaN fails closed
    pick = int(np.argmax(score))
    best_m, best_t = int(pool[pick]), float(score[pick])
    if not best_t > 0.0:
        return none
    # the goal rows (B6) at the arrival sub-sample, which the proof uses
    goal_at = goal_rows(
        scenario, q, np.array([best_m]), b11_exact, b12_exact, f_exact, epsilon, cap=cap
    )
    kept = [p if p.sample.shape[0] == 0 or p.sample[-1] <= best_m else
            p.take(np.flatnonzero(p.sample <= best_m)) for p in parts]  # fmt: skip
    rows = concat_row_parts([*kept, goal_at])
    t_cap = float(np.min(np.where(active, cap / np.maximum(ref, 1e-300), np.inf)))
    x = optimise_box(
        rows, np.where(active, 0.5 * min(best_t, t_cap) * ref, 0.0), cap, n, velocity,
        (1e-1, 1e-2),
    )  # fmt: skip
    # the proof: every sub-sample up to T', with caps just above the coarse box (they sharpen the
    # cubic remainder term of (B4), whose coefficient grows with the caps, and drop more rows)
    if np.all(x[active] > 0):
        cap = np.where(active, np.minimum(cap, 1.25 * x), 0.0)
    fine, bad = rows_within(cap, best_m + 1, 1)
    if bad <= best_m:
        # the nominal fails even a zero box between coarse sub-samples: only earlier arrivals
        early = goal_ok.copy()
        early[bad:] = False
        return certify_box(
            scenario, design, xi, v, samples_per_period=s, goal_ok=early, epsilon=epsilon,
            inflation=inflation, max_box=max_box, off_slice=off_slice,
        )  # fmt: skip
    rows = concat_rows(fine, goal_at)
    x = np.where(active, np.minimum(x, 0.99 * cap), 0.0)
    if rows.g.shape[0]:
        x = x * min(1.0, 0.99 * float(np.min(box_scales(rows, x, n, velocity))))
        x = optimise_box(rows, x, cap, n, velocity, (1e-3, 1e-4))
    x = np.where(active, np.minimum(x, cap), 0.0) * _BOX_SHRINK
    if not np.all(np.isfinite(x)) or (np.any(active) and not np.any(x > 0)):
        return none
    binding, b_time, b_link = "cap", None, -1
    if rows.g.shape[0]:
        t_rows = box_scales(rows, x, n, velocity)
        r = int(np.argmin(t_rows))
        if t_rows[r] < 1.0 + 1e-6 or not np.all(x[active] >= cap[active] * (1.0 - 1e-6)):
            binding = "goal" if rows.goal[r] else "unsafe"
            b_time = float(rows.sample[r] * h)
            b_link = -1 if rows.goal[r] else int(rows.link[r])
    return BoxCertificate(
        x, (best_m // s) * scenario.control_period, binding, b_time, b_link,
        int(rows.g.shape[0]), best_m,
    )  # fmt: skip
