"""Compiled (numba) kernels of the reach-avoid task, batched over arms.

One call advances B arms by one control period in the exact mode (per-link zero-order-hold blocks)
and evaluates the task at chosen sub-samples: forward kinematics, exact link clearances
(:func:`ej_gym.task.geometry.config_link_distances`), the end-effector's goal margin, collision. The
single and the vector environment both go through these kernels, so their transitions agree by
construction (and a test checks it).

The goal encoding, forward kinematics, clearances and the goal margin are
:mod:`ej_gym.task.arrays`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, prange

from ej_gym.model import arm_kernels as _ak
from ej_gym.task.arrays import (
    GOAL_BOX,
    GOAL_DISK,
    GOAL_POLYGON,
    evaluate_batch,
    evaluate_one,
    goal_margin,
    link_distance,
    point_segment_squared,
    row_clearances,
)

__all__ = [
    "EXACT_STATE",
    "F_COLLISION",
    "F_IN_GOAL",
    "F_TERMINATED",
    "F_TRUNCATED",
    "GOAL_BOX",
    "GOAL_DISK",
    "GOAL_POLYGON",
    "N_FLAGS",
    "N_STATS",
    "PLANT_STATE",
    "XI_BOUND",
    "evaluate_batch",
    "exact_task_step",
    "exact_task_step_chunked",
    "exact_task_step_rows",
    "goal_margin",
    "link_distance",
    "plant_task_step_parallel",
    "plant_task_step_rows",
    "write_observation",
    "write_observations",
]

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


# rows of the exact step's scratch T (13, N): cos and sin of the absolute angles, their
# derivatives w1..w3, the accumulated h0, h1, r, Mphi w2, Mphi w3 and S w (torque_terms), and the
# cosines and sines of the last sub-sample's absolute angles (_evaluate_row, reused by
# torque_terms at the period's end)
(_T_CP, _T_SP, _T_W1, _T_W2, _T_W3, _T_H0, _T_H1, _T_R, _T_P2, _T_P3, _T_SW, _T_ECP,
 _T_ESP) = range(13)  # fmt: skip


@njit(**_JIT)
def _evaluate_row(q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, b,
                  lower, trig):  # fmt: skip
    """:func:`ej_gym.task.arrays.evaluate_row` that also keeps the absolute angles' cosines and
    sines: arm ``b`` at link angles ``q`` (N,), writing ``joints[b]`` and ``clear[b]`` in place;
    returns (collision, min clearance, margin). ``lower``: scratch (K,). ``trig``: (13, N) scratch,
    whose rows ``_T_ECP`` and ``_T_ESP`` get the cosines and sines of the absolute angles
    (:func:`torque_terms` reuses them)."""
    n = q.shape[0]
    phi = 0.0
    joints[b, 0, 0] = 0.0
    joints[b, 0, 1] = 0.0
    for k in range(n):
        phi += q[k]
        c = np.cos(phi)
        s = np.sin(phi)
        trig[_T_ECP, k] = c
        trig[_T_ESP, k] = s
        joints[b, k + 1, 0] = joints[b, k, 0] + lengths[k] * c
        joints[b, k + 1, 1] = joints[b, k, 1] + lengths[k] * s
    return row_clearances(q, half_widths, table, verts, kind, gdata, gverts, joints, clear, b,
                          lower)  # fmt: skip


@njit(**_JIT)
def min_clearance(q, lengths, half_widths, table, verts, joints, lower, link_lower):
    """The smallest link clearance (distance minus half-width, m) at link angles ``q`` (N,):
    ``min_k clear_k`` of :func:`_evaluate_row`, bit for bit, without every link's distance.

    Each link's clearance is bounded below by its obstacles' bounding-circle bounds (those of
    :func:`link_distance`) minus its half-width; the link with the smallest bound is evaluated
    first, and a link whose bound exceeds the smallest clearance found is skipped (its
    clearance cannot be smaller, and the minimum does not depend on the order). The collision
    test ``some clear_k <= 0`` is ``min_clearance <= 0``. Scratch: ``joints`` (N+1, 2),
    ``lower`` (K,), ``link_lower`` (N,).
    """
    n = q.shape[0]
    n_obst = table.shape[0]
    phi = 0.0
    joints[0, 0] = 0.0
    joints[0, 1] = 0.0
    for k in range(n):
        phi += q[k]
        joints[k + 1, 0] = joints[k, 0] + lengths[k] * np.cos(phi)
        joints[k + 1, 1] = joints[k, 1] + lengths[k] * np.sin(phi)
    first = 0
    low = np.inf
    for k in range(n):
        ax = joints[k, 0]
        ay = joints[k, 1]
        bx = joints[k + 1, 0]
        by = joints[k + 1, 1]
        lb = np.inf
        for o in range(n_obst):
            d2 = point_segment_squared(table[o, 3], table[o, 4], ax, ay, bx, by)
            lb = min(lb, np.sqrt(d2) - table[o, 5])
        link_lower[k] = lb - half_widths[k]
        if link_lower[k] < low:
            first = k
            low = link_lower[k]
    best = np.inf
    for j in range(n):
        k = first if j == 0 else (j - 1 if j <= first else j)
        if j > 0 and link_lower[k] > best:
            continue
        dist = link_distance(joints[k, 0], joints[k, 1], joints[k + 1, 0], joints[k + 1, 1],
                             table, verts, lower)  # fmt: skip
        c = dist - half_widths[k]
        if c < best:
            best = c
    return best


# columns of the per-arm statistics written by the task-step kernels
(
    S_REWARD,
    S_PROGRESS,
    S_SUCCESS,
    S_COLLISION_PENALTY,
    S_ACTION_PENALTY,
    S_TERMINATED,
    S_TRUNCATED,
    S_COLLISION,
    S_IN_GOAL,
    S_MIN_CLEARANCE,
    S_PEAK_TORQUE,
) = range(11)
N_STATS = 11

# columns of the per-arm boolean results written by the task-step kernels
F_TERMINATED, F_TRUNCATED, F_COLLISION, F_IN_GOAL = range(4)
N_FLAGS = 4


_TORQUE_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy", "fastmath": _ak.FASTMATH}


@njit(**_TORQUE_JIT)
def torque_terms(arm, n, xi, b, out, T, trig=_T_CP):
    """The ``w``-independent terms of the linearizing torque at the state ``xi`` (4N,): with
    them ``u = J Ke^-1 (M w + c0) + c1`` (:func:`torque_peak`).

    The torque of ``arm_kernels._torque_core`` at ``x = state_from_xi(xi)``, in one pass over the
    link pairs. In absolute angles ``phi = S q`` with ``w_k = S q^(k)`` (k = 1, 2, 3) and
    ``Mphi = D * cos(Delta) + diag(d)``, ``M = S^T Mphi S`` (module docstring of
    :mod:`ej_gym.model.arm_kernels`)::

        h0 = (D * sin Delta) w1^2 + grav G cos(phi)             (eta = C q' + g = S^T h0)
        h1 = d/dt h0 + Mphi' w2                                  (arm_kernels._pass1)
        r  = d^2/dt^2 h0 + 2 Mphi' w3 + Mphi'' w2                (arm_kernels._pass2)
        Ke (theta - q) = S^T (Mphi w2 + h0) + Fq dq,
        theta' = dq + Ke^-1 (S^T (Mphi w3 + h1) + Fq ddq),
        c0 = S^T r + Fq dddq + Ke ddq,   c1 = Ke (theta - q) + Ftheta theta'.

    ``D * cos Delta`` is symmetric and ``D * sin Delta`` antisymmetric, so each pair a < b is
    visited once and adds to rows a and b (the diagonal adds nothing but ``Mphi``'s). Equal to
    ``_torque_core`` up to rounding (a test compares them). ``arm``: the model's constants
    (:func:`ej_gym.model.arm_kernels.unpack_model`). ``out``: ``(m_out, c0_out, c1_out, ...)``:
    writes ``Mphi`` into ``m_out[b]`` (B, N, N), ``c0`` and ``c1`` into ``c0_out[b]``,
    ``c1_out[b]`` (B, N). ``T``: scratch (13, N). ``trig``: the row of ``T`` holding the
    cosines (the next one the sines) of the absolute angles of ``xi``: ``_T_CP`` (the default)
    computes them there; ``_T_ECP`` uses those :func:`_evaluate_row` left for the same angles.
    """
    D, d, G, grav, ke, fq, fth = arm[0], arm[1], arm[2], arm[3], arm[4], arm[5], arm[6]
    m_out, c0_out, c1_out = out[0], out[1], out[2]
    ph = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    for i in range(n):
        ph += xi[i]
        s1 += xi[n + i]
        s2 += xi[2 * n + i]
        s3 += xi[3 * n + i]
        if trig == _T_CP:
            T[_T_CP, i] = np.cos(ph)
            T[_T_SP, i] = np.sin(ph)
        T[_T_W1, i] = s1
        T[_T_W2, i] = s2
        T[_T_W3, i] = s3
    for a in range(n):
        ga = grav * G[a]
        mdiag = D[a, a] + d[a]
        m_out[b, a, a] = mdiag
        T[_T_H0, a] = ga * T[trig, a]
        T[_T_H1, a] = -ga * T[trig + 1, a] * T[_T_W1, a]
        T[_T_R, a] = -ga * (T[trig, a] * T[_T_W1, a] * T[_T_W1, a] + T[trig + 1, a] * T[_T_W2, a])
        T[_T_P2, a] = mdiag * T[_T_W2, a]
        T[_T_P3, a] = mdiag * T[_T_W3, a]
    for a in range(n):
        ca = T[trig, a]
        sa = T[trig + 1, a]
        wa1 = T[_T_W1, a]
        wa2 = T[_T_W2, a]
        wa3 = T[_T_W3, a]
        for c in range(a + 1, n):
            dab = D[a, c]
            dc = dab * (ca * T[trig, c] + sa * T[trig + 1, c])  # D cos(phi_a - phi_c)
            ds = dab * (sa * T[trig, c] - ca * T[trig + 1, c])  # D sin(phi_a - phi_c)
            m_out[b, a, c] = dc
            m_out[b, c, a] = dc
            wb1 = T[_T_W1, c]
            wb2 = T[_T_W2, c]
            wb3 = T[_T_W3, c]
            d1 = wa1 - wb1
            d2 = wa2 - wb2
            d11 = d1 * d1
            T[_T_H0, a] += ds * wb1 * wb1
            T[_T_H0, c] -= ds * wa1 * wa1
            T[_T_H1, a] += ds * (2.0 * wb1 * wb2 - d1 * wb2) + dc * d1 * wb1 * wb1
            T[_T_H1, c] -= ds * (2.0 * wa1 * wa2 + d1 * wa2) + dc * d1 * wa1 * wa1
            T[_T_R, a] += (
                -2.0 * ds * d1 * wb3
                - (dc * d11 + ds * d2) * wb2
                + (dc * d2 - ds * d11) * wb1 * wb1
                + 4.0 * dc * d1 * wb1 * wb2
                + ds * (2.0 * wb2 * wb2 + 2.0 * wb1 * wb3)
            )
            T[_T_R, c] += (
                -2.0 * ds * d1 * wa3
                - (dc * d11 + ds * d2) * wa2
                + (ds * d11 - dc * d2) * wa1 * wa1
                - 4.0 * dc * d1 * wa1 * wa2
                - ds * (2.0 * wa2 * wa2 + 2.0 * wa1 * wa3)
            )
            T[_T_P2, a] += dc * wb2
            T[_T_P2, c] += dc * wa2
            T[_T_P3, a] += dc * wb3
            T[_T_P3, c] += dc * wa3
    sa_ = 0.0
    sb_ = 0.0
    sr_ = 0.0
    for i in range(n - 1, -1, -1):
        sa_ += T[_T_P2, i] + T[_T_H0, i]
        sb_ += T[_T_P3, i] + T[_T_H1, i]
        sr_ += T[_T_R, i]
        dq = xi[n + i]
        ddq = xi[2 * n + i]
        c0_out[b, i] = sr_ + fq[i] * xi[3 * n + i] + ke[i] * ddq
        c1_out[b, i] = sa_ + fq[i] * dq + fth[i] * (dq + (sb_ + fq[i] * ddq) / ke[i])


@njit(**_TORQUE_JIT)
def torque_peak(m, c0, c1, b, jr, ke, w, n, T):
    """``max_i |u_i|`` of ``u = J Ke^-1 (M w + c0) + c1`` (N m) from the terms of arm ``b``
    written by :func:`torque_terms` (``M w = S^T Mphi S w``). ``T``: scratch (13, N)."""
    s = 0.0
    for i in range(n):
        s += w[i]
        T[_T_SW, i] = s
    peak = 0.0
    acc = 0.0
    for a in range(n - 1, -1, -1):
        t = 0.0
        for c in range(n):
            t += m[b, a, c] * T[_T_SW, c]
        acc += t
        u = jr[a] / ke[a] * (acc + c0[b, a]) + c1[b, a]
        peak = max(peak, abs(u))
    return peak


@njit(**_JIT)
def exact_task_step_rows(lo, hi, consts, action, state, torque):
    """The whole exact-mode transition of B arms in one call (the env's hot path).

    Updates in place the state ``xi`` (B, 4N), ``joints`` (B, N+1, 2), ``clear`` (B, N), ``margin``
    (B,), ``steps`` (B,) int64; writes the observation ``obs`` (B, 5N+6) float32, ``stats``
    (B, N_STATS) (columns ``S_*``) and the physical input ``v_out`` (B, N).

    Args:
        lo, hi: the arms advanced.
        consts: the constants, the tuple :func:`unpack_exact_constants` returns: ``action_scale``,
            the sub-sample maps ``sub_phi``, ``sub_gamma``, the task's geometry and Goal
            (``lengths, half_widths, table, verts, kind, gdata, gverts``), the packed ``model``,
            the gain ``K``, ``track_torque`` (evaluate the linearizing torque at both ends of
            the period), ``weights`` (4,) (progress, success, collision, action), ``limits`` (4,)
            ``(max_steps, dt / t_max, clearance cap, goal dwell periods)`` and ``goal_point``.
        action: (B, N) normalised actions (finite; clipped to [-1, 1] here).
        state: the per-arm arrays :data:`EXACT_STATE` names, ``(xi, joints, clear, margin, steps,
            obs, stats, v_out, goal_steps, collision, xi_start)``: ``goal_steps`` (B,) int64
            counts the consecutive periods ending in the Goal (see ``_finish``), ``collision``
            (B,) bool is written (whether the period collided), ``xi_start`` (B, 4N) too
            (``xi`` at the period's start).
        torque: ``(torque_m, torque_c0, torque_c1, torque_valid)``, the per-arm cache, (B, N, N),
            (B, N), (B, N), (B,) bool, of the torque's ``w``-independent terms at the current
            state (:func:`torque_terms`; the end of the previous period is the start of this
            one: only ``M w`` changes with the new ``v``). An arm whose ``torque_valid`` is
            False (after a reset) computes them afresh.

    Returns:
        -1 when some action of the arms ``lo:hi`` is not finite (then nothing is changed),
        else the number of arms with an entry of the new ``xi`` not below :data:`XI_BOUND` in
        magnitude (NaN included; the caller checks those, ``ArmTask._exact_failures``).

    Only the arms ``lo:hi`` are advanced (the parallel kernel splits the batch). Rows are
    indexed in place (no per-arm array views: each costs reference counting at N = 5).
    """
    (action_scale, sub_phi, sub_gamma, lengths, half_widths, table, verts, kind, gdata, gverts,
     model, K, track_torque, weights, limits, goal_point) = consts  # fmt: skip
    (xi, joints, clear, margin, steps, obs, stats, v_out, goal_steps, collision,
     xi_start) = state  # fmt: skip
    torque_m, torque_c0, torque_c1, torque_valid = torque
    nb, n = action.shape
    ns = sub_phi.shape[0]
    qs = np.empty(n)
    xs = np.empty(4 * n)
    xn = np.empty(4 * n)
    w = np.empty(n)
    T = np.empty((13, n))
    for b in range(lo, hi):
        for i in range(n):
            if not np.isfinite(action[b, i]):
                return -1
    arm = _ak.unpack_model(model)
    ke, jr = arm[4], arm[7]
    lower = np.empty(table.shape[0])
    js = np.empty((n + 1, 2))
    link_lower = np.empty(n)
    n_bad = 0
    for b in range(lo, hi):
        asq = 0.0
        for i in range(n):
            a = min(1.0, max(-1.0, action[b, i]))
            asq += a * a
            v_out[b, i] = a * action_scale[i]
        for j in range(4 * n):
            xs[j] = xi[b, j]
            xi_start[b, j] = xs[j]
        coll = False
        mc = np.inf
        new_margin = 0.0
        for s in range(ns):
            for i in range(n):
                vb = v_out[b, i]
                for k in range(4):
                    acc = sub_gamma[s, i, k] * vb
                    for m in range(4):
                        acc += sub_phi[s, i, k, m] * xs[m * n + i]
                    xn[k * n + i] = acc
                qs[i] = xn[i]
            if s < ns - 1:  # a sub-sample inside the period: its smallest clearance only
                mcs = min_clearance(qs, lengths, half_widths, table, verts, js, lower, link_lower)
                c = mcs <= 0.0
            else:
                c, mcs, mg = _evaluate_row(
                    qs, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, b,
                    lower, T,
                )  # fmt: skip
                new_margin = mg
            coll = coll or c
            mc = min(mc, mcs)
        peak = np.nan
        if track_torque:
            # the start's terms are cached from the previous period's end (the same state)
            if not torque_valid[b]:
                torque_terms(arm, n, xs, b, torque, T)
            peak = 0.0
            for which in range(2):
                st = xs if which == 0 else xn
                for i in range(n):
                    acc = v_out[b, i]
                    for k in range(4):
                        acc += K[i, k] * st[k * n + i]
                    w[i] = acc
                if which == 1:
                    # the period end's angles: their cosines and sines are the last
                    # sub-sample's, left in T by _evaluate_row
                    torque_terms(arm, n, xn, b, torque, T, _T_ECP)
                peak = max(peak, torque_peak(torque_m, torque_c0, torque_c1, b, jr, ke, w, n, T))
            torque_valid[b] = True
        within = True
        for j in range(4 * n):
            xi[b, j] = xn[j]
            if not abs(xn[j]) < XI_BOUND:
                within = False
        if not within:
            n_bad += 1
        collision[b] = coll
        _finish(b, (new_margin, coll, mc, peak, asq, False), state, (weights, limits, goal_point))
    return n_bad


def pack_exact_constants(consts):
    """The constants of :func:`exact_task_step_rows` in one flat float64 array, for
    :func:`exact_task_step` (one array to unbox per call instead of sixteen: numba's call
    overhead is per argument, and at B = 1 it is a large part of a step); unpacked in the
    kernel by :func:`unpack_exact_constants`.

    Args:
        consts: the tuple :func:`unpack_exact_constants` returns, in its order:
            ``(action_scale, sub_phi, sub_gamma, lengths, half_widths, table, verts, kind,
            gdata, gverts, model, K, track_torque, weights, limits, goal_point)``.
    """
    (action_scale, sub_phi, sub_gamma, lengths, half_widths, table, verts, kind, gdata, gverts,
     model, K, track_torque, weights, limits, goal_point) = consts  # fmt: skip
    n = lengths.shape[0]
    ns = sub_phi.shape[0]
    head = [n, ns, table.shape[0], verts.shape[0], gdata.shape[0], gverts.shape[0], kind,
            1.0 if track_torque else 0.0]  # fmt: skip
    arrays = (action_scale, sub_phi, sub_gamma, lengths, half_widths, table, verts, gdata,
              gverts, model, K, weights, limits, goal_point)  # fmt: skip
    parts = [np.asarray(head, dtype=np.float64)]
    parts += [np.ascontiguousarray(a, dtype=np.float64).ravel() for a in arrays]
    return np.concatenate(parts)


@njit(**_JIT)
def unpack_exact_constants(c):
    """Views of the arrays packed by :func:`pack_exact_constants`."""
    n = int(c[0])
    ns = int(c[1])
    n_obst = int(c[2])
    n_verts = int(c[3])
    n_gdata = int(c[4])
    n_gverts = int(c[5])
    kind = int(c[6])
    track = c[7] > 0.5
    o = 8
    action_scale = c[o : o + n]
    o += n
    sub_phi = c[o : o + ns * n * 16].reshape((ns, n, 4, 4))
    o += ns * n * 16
    sub_gamma = c[o : o + ns * n * 4].reshape((ns, n, 4))
    o += ns * n * 4
    lengths = c[o : o + n]
    o += n
    half_widths = c[o : o + n]
    o += n
    table = c[o : o + n_obst * 6].reshape((n_obst, 6))
    o += n_obst * 6
    verts = c[o : o + n_verts * 2].reshape((n_verts, 2))
    o += n_verts * 2
    gdata = c[o : o + n_gdata]
    o += n_gdata
    gverts = c[o : o + n_gverts * 2].reshape((n_gverts, 2))
    o += n_gverts * 2
    n_model = 2 + n * n + 6 * n
    model = c[o : o + n_model]
    o += n_model
    K = c[o : o + 4 * n].reshape((n, 4))
    o += 4 * n
    weights = c[o : o + 4]
    o += 4
    limits = c[o : o + 4]
    o += 4
    goal_point = c[o : o + 2]
    return (action_scale, sub_phi, sub_gamma, lengths, half_widths, table, verts, kind, gdata,
            gverts, model, K, track, weights, limits, goal_point)  # fmt: skip


EXACT_STATE = ("xi", "joints", "clear", "margin", "steps", "obs", "stats", "v_out",
               "goal_steps", "collision", "xi_start")  # fmt: skip
"""The per-arm arrays of the exact step's ``state`` tuple, in order."""


# Parameters: 19 positional arrays on purpose: this is the single env's call from Python on
# every step, and numba unboxes positional arrays faster than the same arrays in tuples
# (scripts/bench.py times the step); inside, they are the tuples of the rows kernel.
@njit(**_JIT)
def exact_task_step(lo, hi, packed, action, xi, joints, clear, margin, steps, obs, stats, v_out,
                    goal_steps, collision, xi_start, torque_m, torque_c0, torque_c1,
                    torque_valid):  # fmt: skip
    """:func:`exact_task_step_rows` with its constants packed by :func:`pack_exact_constants`
    and the arrays of :data:`EXACT_STATE` and the torque cache given one by one (the same
    computation; the same return value): the serial kernel, for small batches."""
    state = (xi, joints, clear, margin, steps, obs, stats, v_out, goal_steps, collision, xi_start)
    torque = (torque_m, torque_c0, torque_c1, torque_valid)
    return exact_task_step_rows(lo, hi, unpack_exact_constants(packed), action, state, torque)


# The same rows on numba's threads. A separate kernel, not a flag of exact_task_step: parallel=True
# is fixed when a kernel compiles, and the thread pool's start and join would cost the small
# batches (and the single env) more than the step itself; both run exact_task_step_rows.
@njit(cache=True, error_model="numpy", parallel=True)
def exact_task_step_chunked(n_chunks, packed, action, state, torque):
    """:func:`exact_task_step_rows` with the arms split into ``n_chunks`` contiguous chunks run
    on numba's threads (each arm's arithmetic is the same as in the serial kernel); -1 when some
    action is not finite (then nothing is changed), else the same count."""
    consts = unpack_exact_constants(packed)
    nb, n = action.shape
    for b in range(nb):
        for i in range(n):
            if not np.isfinite(action[b, i]):
                return -1
    n_bad = 0
    for c in prange(n_chunks):
        n_bad += exact_task_step_rows(
            c * nb // n_chunks, (c + 1) * nb // n_chunks, consts, action, state, torque
        )
    return n_bad


@njit(**_JIT)
def _finish(b, outcome, state, reward):
    """Reward, termination, statistics and observation of arm b after its transition.

    ``outcome``: ``(new_margin, collided, min clearance, peak torque, |a|^2, failed)`` of the
    period; ``state``: the arrays of :data:`EXACT_STATE` (their first eight, ``xi`` to
    ``goal_steps``, are used); ``reward``: ``(weights, limits, goal_point)``.
    ``goal_steps[b]`` counts the consecutive periods ending in the Goal; the episode terminates
    in the Goal once it reaches ``limits[3]`` (1: on entering it)."""
    new_margin, coll, mc, peak, asq, failed = outcome
    xi, joints, clear, margin, steps, obs, stats = state[:7]
    goal_steps = state[8]
    weights, limits, goal_point = reward
    n = clear.shape[1]
    steps[b] += 1
    in_goal = new_margin >= 0.0
    if not in_goal:
        goal_steps[b] = 0
    elif not failed:
        goal_steps[b] += 1
    settled = in_goal and goal_steps[b] >= limits[3]
    progress = 0.0 if failed else weights[0] * (new_margin - margin[b])
    success = weights[1] if in_goal else 0.0
    crash = -weights[2] if coll else 0.0
    act = -weights[3] * asq / n
    margin[b] = new_margin
    terminated = (settled or coll) and not failed
    stats[b, S_REWARD] = progress + success + crash + act
    stats[b, S_PROGRESS] = progress
    stats[b, S_SUCCESS] = success
    stats[b, S_COLLISION_PENALTY] = crash
    stats[b, S_ACTION_PENALTY] = act
    stats[b, S_TERMINATED] = 1.0 if terminated else 0.0
    stats[b, S_TRUNCATED] = 1.0 if (failed or (steps[b] >= limits[0] and not terminated)) else 0.0
    stats[b, S_COLLISION] = 1.0 if coll else 0.0
    stats[b, S_IN_GOAL] = 1.0 if in_goal else 0.0
    stats[b, S_MIN_CLEARANCE] = mc
    stats[b, S_PEAK_TORQUE] = peak
    time_scale = limits[1]
    cap = limits[2]
    for j in range(4 * n):
        obs[b, j] = min(XI_BOUND, max(-XI_BOUND, xi[b, j]))
    obs[b, 4 * n] = joints[b, n, 0]
    obs[b, 4 * n + 1] = joints[b, n, 1]
    obs[b, 4 * n + 2] = goal_point[0]
    obs[b, 4 * n + 3] = goal_point[1]
    obs[b, 4 * n + 4] = min(cap, max(-cap, new_margin))
    for k in range(n):
        obs[b, 4 * n + 5 + k] = min(clear[b, k], cap)
    obs[b, 5 * n + 5] = min(1.0, steps[b] * time_scale)


@njit(**_JIT)
def plant_task_step_rows(lo, hi, action, plant, task, reward, state):
    """The whole plant-mode transition of B arms in one call.

    Args:
        lo, hi: the arms advanced (the parallel kernel splits the batch).
        action: (B, N) normalised actions (finite; clipped to [-1, 1] here).
        plant: ``(action_scale, ctrl_model, plant_model, same, K, umax, h, per_check, n_checks,
            track_torque)``: the packed models of the controller and the plant (``same``: the
            same one), the gain, the torque limits, and the RK4 steps: each period is
            ``n_checks`` intervals of ``per_check`` steps of size ``h``, after each of which the
            task is evaluated at ``q`` of the new state.
        task: ``(lengths, half_widths, table, verts, kind, gdata, gverts)``.
        reward: ``(weights, limits, goal_point)`` as in :func:`exact_task_step_rows`.
        state: :data:`PLANT_STATE`: ``x`` (B, 4N) and the arrays of :data:`EXACT_STATE` up to
            ``goal_steps``, then ``failure`` (B,) bool.

    A non-finite state or a singular mass matrix marks the arm in ``failure``: its state, xi
    and geometry stay those of the period's start and the step is truncated. Other outputs as
    :func:`exact_task_step_rows`.
    """
    action_scale, ctrl_model, plant_model, same, K, umax, h, per_check, n_checks, track = plant
    lengths, half_widths, table, verts, kind, gdata, gverts = task
    x, xi, joints, clear, margin, steps, obs, stats, v_out, goal_steps, failure = state
    nb, n = action.shape
    ctrl = _ak.unpack_model(ctrl_model)
    plant_m = _ak.unpack_model(plant_model)
    D, d, G, grav, ke, fq, fth, jr = ctrl
    W, DC, DS, L = _ak.scratch(n)
    xi_s, w, u, ks = _ak.rk4_scratch(n)
    xc = np.empty(4 * n)
    xin = np.empty(4 * n)
    jn = np.empty((n + 1, 2))
    cn = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    for b in range(lo, hi):
        asq = 0.0
        for i in range(n):
            a = min(1.0, max(-1.0, action[b, i]))
            asq += a * a
            v_out[b, i] = a * action_scale[i]
        for j in range(4 * n):
            xc[j] = x[b, j]
        ok = True
        peak = 0.0
        coll = False
        mc = np.inf
        mg = 0.0
        for _ in range(n_checks):
            for _ in range(per_check):
                good, pk = _ak.rk4_step(
                    ctrl, plant_m, same, K, v_out[b], umax, xc, h, (W, DC, DS, L), (xi_s, w, u),
                    ks,
                )  # fmt: skip
                peak = max(peak, pk)
                if not good:
                    ok = False
                    break
            if not ok:
                break
            if not _ak.xi_core(D, d, G, grav, ke, fq, n, xc, xin, W, DC, DS, L):
                ok = False
                break
            for j in range(4 * n):
                if not np.isfinite(xin[j]):
                    ok = False
            if not ok:
                break
            c, m_c, mg = evaluate_one(
                xin[:n], lengths, half_widths, table, verts, kind, gdata, gverts, jn, cn, idx
            )
            coll = coll or c
            mc = min(mc, m_c)
        failure[b] = not ok
        if ok:
            for j in range(4 * n):
                x[b, j] = xc[j]
                xi[b, j] = xin[j]
            for k in range(n + 1):
                joints[b, k, 0] = jn[k, 0]
                joints[b, k, 1] = jn[k, 1]
            for k in range(n):
                clear[b, k] = cn[k]
        else:
            coll = False
            mg = margin[b]
            mc = np.inf
            for k in range(n):
                mc = min(mc, clear[b, k])
        if not track:
            peak = np.nan
        _finish(b, (mg, coll, mc, peak, asq, not ok), state[1:], reward)


PLANT_STATE = ("x", "xi", "joints", "clear", "margin", "steps", "obs", "stats", "v_out",
               "goal_steps", "failure")  # fmt: skip
"""The per-arm arrays of the plant step's ``state`` tuple, in order."""


# On numba's threads, a separate kernel for the reason given at exact_task_step_chunked.
@njit(cache=True, error_model="numpy", parallel=True)
def plant_task_step_parallel(n_chunks, action, plant, task, reward, state):
    """:func:`plant_task_step_rows` with the arms split into ``n_chunks`` contiguous chunks run on
    numba's threads (each arm's arithmetic is the same as in the serial kernel)."""
    nb = action.shape[0]
    for c in prange(n_chunks):
        plant_task_step_rows(
            c * nb // n_chunks, (c + 1) * nb // n_chunks, action, plant, task, reward, state
        )


XI_BOUND = 1.0e6
"""Observation bound on each ``xi`` entry (rad, rad/s, rad/s^2, rad/s^3); entries beyond it are
clipped in the observation (the state itself is not)."""


@njit(**_JIT)
def write_observation(xi, joints, clear, margin, steps, goal_point, time_scale, cap, out):
    """One observation row (layout in the env docstring); ``xi`` clipped to +-XI_BOUND, the goal
    margin to +-cap, clearances to at most cap, the time fraction to at most 1."""
    n = clear.shape[0]
    for j in range(4 * n):
        out[j] = min(XI_BOUND, max(-XI_BOUND, xi[j]))
    out[4 * n] = joints[n, 0]
    out[4 * n + 1] = joints[n, 1]
    out[4 * n + 2] = goal_point[0]
    out[4 * n + 3] = goal_point[1]
    out[4 * n + 4] = min(cap, max(-cap, margin))
    for k in range(n):
        out[4 * n + 5 + k] = min(clear[k], cap)
    out[5 * n + 5] = min(1.0, steps * time_scale)


@njit(**_JIT)
def write_observations(rows, xi, joints, clear, margin, steps, goal_point, time_scale, cap, obs):
    """:func:`write_observation` of the arms ``rows`` (int64) into ``obs`` in one call."""
    for r in rows:
        write_observation(
            xi[r], joints[r], clear[r], margin[r], steps[r], goal_point, time_scale, cap, obs[r]
        )
