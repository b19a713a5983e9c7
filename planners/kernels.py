"""Compiled (numba) geometry kernels of the OMPL demonstrators: forward kinematics
(:func:`ej_gym.task.arrays.forward_kinematics`) plus the exact collision test of
:func:`ej_gym.task.geometry.config_collides`, for one configuration, a straight joint-space segment,
or a batch; and the proof that a hold settles in the goal.

Resolution of the segment checks. A joint change ``dq`` moves every point of the arm by at most
``sum_j R_j |dq_j|``, ``R_j`` the sum of the link lengths from joint ``j`` to the tip (the partial
derivative of a point's position with respect to ``q_j`` has norm equal to its distance from joint
``j``, at most ``R_j``; mean-value theorem along the segment). Samples whose displacement bound
between neighbours is at most ``step`` therefore leave no point of the motion more than
``step / 2`` away from a checked configuration; a link whose distance to the obstacles exceeds
``hw + inflation`` at every sample keeps more than ``hw + inflation - step / 2`` everywhere.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ej_gym.task.arrays import GOAL_BOX, forward_kinematics, goal_margin, lever_weights
from ej_gym.task.geometry import config_collides, config_link_distances

__all__ = [
    "batch_collides",
    "forward_kinematics",
    "lever_weights",
    "propagate_checked",
    "segment_check",
    "segment_collides",
    "settle_distance",
    "settle_goal_distance",
    "state_collides",
    "sub_sample",
]


@numba.njit(cache=True)
def state_collides(
    q: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
    joints: np.ndarray,
) -> bool:
    """Whether configuration ``q`` collides with links of the given half-widths (FK + exact test;
    ``joints`` is an ``(N + 1, 2)`` scratch buffer)."""
    forward_kinematics(q, lengths, joints)
    return config_collides(joints, half_widths, table, verts)


def segment_collides(
    qa: np.ndarray,
    qb: np.ndarray,
    step: float,
    weights: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
) -> bool:
    """Whether the straight joint-space segment ``qa -> qb`` collides at any of its samples, taken
    so that the displacement bound ``sum_j R_j |dq_j|`` between neighbours is at most ``step``
    (both ends included). A Python function over :func:`segment_check` (one compiled kernel
    serves both)."""
    return bool(segment_check(qa, qb, step, weights, lengths, half_widths, table, verts, 0)[0])


@numba.njit(cache=True)
def segment_check(
    qa: np.ndarray,
    qb: np.ndarray,
    step: float,
    weights: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
    first: int,
) -> tuple[bool, int]:
    """The samples ``first, ..., m`` of the segment ``qa -> qb`` (sample ``i`` at ``i / m`` of
    the way, ``m = max(1, ceil(sum_j R_j |qb_j - qa_j| / step))``, so the displacement bound
    between neighbours is at most ``step``), checked in order up to the first collision: returns
    whether one collides and how many were checked. ``first = 1`` skips ``qa`` (a motion
    validator's start state is valid already)."""
    n = qa.shape[0]
    reach = 0.0
    for j in range(n):
        reach += weights[j] * abs(qb[j] - qa[j])
    m = max(1, math.ceil(reach / step))
    joints = np.empty((n + 1, 2))
    q = np.empty(n)
    checked = 0
    for i in range(first, m + 1):
        s = i / m
        for j in range(n):
            q[j] = qa[j] + s * (qb[j] - qa[j])
        checked += 1
        if state_collides(q, lengths, half_widths, table, verts, joints):
            return True, checked
    return False, checked


@numba.njit(cache=True)
def batch_collides(
    qs: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
) -> np.ndarray:
    """Per-row collision flags of configurations ``qs`` (M, N)."""
    n = qs.shape[1]
    joints = np.empty((n + 1, 2))
    out = np.empty(qs.shape[0], dtype=np.bool_)
    for b in range(qs.shape[0]):
        out[b] = state_collides(qs[b], lengths, half_widths, table, verts, joints)
    return out


@numba.njit(cache=True)
def settle_goal_distance(
    xi: np.ndarray,
    q_eq: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
    kind: int,
    gdata: np.ndarray,
    gverts: np.ndarray,
    P: np.ndarray,
    gain: np.ndarray,
    lever: np.ndarray,
    required: float,
) -> float:
    """Zero when holding ``v = -K_0 q_eq`` from ``xi`` provably keeps the arm collision-free
    (links of ``half_widths``) with the goal margin at least ``required`` at all later times;
    else a positive shortfall.

    Under that hold, ``xi`` and the rest state ``(q_eq, 0, 0, 0)`` are closed-loop trajectories
    under the same ``v``, so the per-link CAF ``psi_j`` of their difference does not increase:
    ``|q_j(t) - q_eq_j| <= g_j psi_j`` at all later t, and a point of link k stays within
    ``sum_{j <= k} R_kj g_j psi_j`` of its position at ``q_eq`` (``lever[k, j] = R_kj``,
    docs/theory.md#rollout-certificate). Clearance and goal margin at ``q_eq`` must exceed that.
    """
    n = lengths.shape[0]
    dev = np.empty(n)
    e = np.empty(4)
    for j in range(n):
        e[0] = xi[j] - q_eq[j]
        for a in range(1, 4):
            e[a] = xi[a * n + j]
        s = 0.0
        for a in range(4):
            for b in range(4):
                s += e[a] * P[j, a, b] * e[b]
        dev[j] = gain[j] * math.sqrt(max(s, 0.0))
    joints = np.empty((n + 1, 2))
    forward_kinematics(q_eq, lengths, joints)
    dist = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    config_link_distances(joints, table, verts, dist, idx)
    short = 0.0
    tip_disp = 0.0
    for k in range(n):
        disp = 0.0
        for j in range(k + 1):
            disp += lever[k, j] * dev[j]
        clear = dist[k] - half_widths[k] - disp
        if not clear > 0.0:
            short += 1e-6 - clear
        tip_disp = disp
    if kind == GOAL_BOX:
        for i in range(n):
            m = min(q_eq[i] - gdata[i], gdata[n + i] - q_eq[i]) - dev[i]
            if m < required:
                short += required - m
    else:
        m = goal_margin(kind, gdata, gverts, joints[n, 0], joints[n, 1], q_eq) - tip_disp
        if m < required:
            short += required - m
    return short


@numba.njit(cache=True)
def sub_sample(
    sub_phi: np.ndarray,
    sub_gamma: np.ndarray,
    s: int,
    z: np.ndarray,
    v: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out = sub_phi[s] z + sub_gamma[s] v``: the state at sub-sample ``s`` of a period from
    ``z`` under the held ``v``."""
    d = z.shape[0]
    for r in range(d):
        acc = 0.0
        for k in range(d):
            acc += sub_phi[s, r, k] * z[k]
        for k in range(v.shape[0]):
            acc += sub_gamma[s, r, k] * v[k]
        out[r] = acc


@numba.njit(cache=True)
def propagate_checked(
    z: np.ndarray,
    c: np.ndarray,
    F: np.ndarray,
    G: np.ndarray,
    vmax: np.ndarray,
    v: np.ndarray,
    sub_phi: np.ndarray,
    sub_gamma: np.ndarray,
    lengths: np.ndarray,
    half_widths: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
    out: np.ndarray,
) -> bool:
    """One control period of ``z' = Phi z + Gamma v`` with ``v = clip(F z + G c, -vmax, vmax)``
    held over it (written into ``v``; the first N entries of z are q, rad), checking the links at
    every sub-sample (``sub_phi`` (S, D, D), ``sub_gamma`` (S, D, N), the last one the period's
    end). Writes the period's end into ``out`` and returns True, or fills ``out`` with NaN (an
    invalid state) and returns False at the first colliding sub-sample."""
    d = z.shape[0]
    n = lengths.shape[0]
    for i in range(n):
        acc = 0.0
        for r in range(d):
            acc += F[i, r] * z[r]
        for r in range(c.shape[0]):
            acc += G[i, r] * c[r]
        v[i] = min(vmax[i], max(-vmax[i], acc))
    joints = np.empty((n + 1, 2))
    for s in range(sub_phi.shape[0]):
        sub_sample(sub_phi, sub_gamma, s, z, v, out)
        if state_collides(out[:n], lengths, half_widths, table, verts, joints):
            for r in range(d):
                out[r] = np.nan
            return False
    return True


@numba.njit(cache=True)
def _hold_ok(
    xi: np.ndarray,
    target: np.ndarray,
    hold: tuple[np.ndarray, np.ndarray, np.ndarray, int],
    geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    goal: tuple[int, np.ndarray, np.ndarray, float],
    caf: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> float:
    """0 when the hold ``v = -K_0 target`` from ``xi`` is proven safe (see
    :func:`settle_distance`, whose tuples it takes), else a shortfall in (0, 1]."""
    hold_gain, sub_phi, sub_gamma, periods = hold
    lengths, half_widths, table, verts = geometry
    kind, gdata, gverts, required = goal
    P, gain, lever = caf
    n = lengths.shape[0]
    d = xi.shape[0]
    joints = np.empty((n + 1, 2))
    v = np.empty(n)
    for i in range(n):
        v[i] = -hold_gain[i] * target[i]
    x = xi.copy()
    y = np.empty(d)
    for p in range(periods):
        for s in range(sub_phi.shape[0]):
            sub_sample(sub_phi, sub_gamma, s, x, v, y)
            if state_collides(y[:n], lengths, half_widths, table, verts, joints):
                return 1.0 - p / periods
            m = goal_margin(kind, gdata, gverts, joints[n, 0], joints[n, 1], y[:n])
            if m < required:
                return 1.0 - p / periods
        x[:] = y
    short = settle_goal_distance(
        x, target, lengths, half_widths, table, verts, kind, gdata, gverts, P, gain, lever,
        required,
    )  # fmt: skip
    return 0.0 if short <= 0.0 else min(1.0, 1e-6 + short)


@numba.njit(cache=True)
def settle_distance(
    xi: np.ndarray,
    goals: np.ndarray,
    basin: float,
    tries: int,
    hold: tuple[np.ndarray, np.ndarray, np.ndarray, int],
    geometry: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    goal: tuple[int, np.ndarray, np.ndarray, float],
    caf: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[float, int]:
    """Whether a hold ``v = -K_0 q_h`` from ``xi`` provably ends the task: ``(0, h)`` with
    ``h = -2`` for the hold at ``xi``'s own configuration, ``h >= 0`` for row h of ``goals``;
    else ``(shortfall > 0, -1)``.

    The end-effector must already be ``required`` deep in Goal at ``xi`` (else the shortfall is
    ``1 +`` the missing depth). Candidates: ``xi``'s own configuration, then up to ``tries`` rows
    of ``goals`` within ``basin`` rad (max-norm), nearest first. A candidate is proven when the
    hold, simulated exactly over ``periods`` control periods (``sub_phi``, ``sub_gamma``: the
    sub-sample maps in the xi layout), keeps every sub-sample collision-free and ``required``
    deep in Goal, and at the window's end :func:`settle_goal_distance` proves the same for all
    later times. The shortfall of a failed candidate is in (0, 1] (the earlier, the larger).

    Args:
        xi: (D,) the state, ``D >= 4N``, its first N entries the joint angles, rad.
        goals: (K, N) candidate hold configurations, rad.
        basin: the max-norm distance within which a row of ``goals`` is tried, rad.
        tries: the most rows of ``goals`` tried.
        hold: ``(hold_gain, sub_phi, sub_gamma, periods)``: ``K_0`` (N,), the sub-sample maps
            (S, D, D) and (S, D, N), and the simulated control periods.
        geometry: ``(lengths, half_widths, table, verts)`` of the task (the inflated widths).
        goal: ``(kind, gdata, gverts, required)``: the Goal as compiled
            (:mod:`ej_gym.task.arrays`) and the margin the arm must keep in it.
        caf: ``(P, gain, lever)``: the per-link CAF matrices (N, 4, 4), its joint-deviation
            gains (N,) and the lever arms (N, N) of :func:`settle_goal_distance`.
    """
    lengths = geometry[0]
    kind, gdata, gverts, required = goal
    n = lengths.shape[0]
    joints = np.empty((n + 1, 2))
    forward_kinematics(xi[:n], lengths, joints)
    m0 = goal_margin(kind, gdata, gverts, joints[n, 0], joints[n, 1], xi[:n])
    if m0 < required:
        return 1.0 + (required - m0), -1
    best = _hold_ok(xi, xi[:n].copy(), hold, geometry, goal, caf)
    if best <= 0.0:
        return 0.0, -2
    k_goals = goals.shape[0]
    dist = np.empty(k_goals)
    for g in range(k_goals):
        m = 0.0
        for i in range(n):
            m = max(m, abs(xi[i] - goals[g, i]))
        dist[g] = m
    order = np.argsort(dist)
    for t in range(min(tries, k_goals)):
        g = order[t]
        if dist[g] > basin:
            break
        short = _hold_ok(xi, goals[g], hold, geometry, goal, caf)
        if short <= 0.0:
            return 0.0, g
        best = min(best, short)
    return best, -1
