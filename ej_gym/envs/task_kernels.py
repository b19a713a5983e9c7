"""Compiled (numba) kernels of the reach-avoid task, batched over arms.

One call advances B arms by one control period in the exact mode (per-link zero-order-hold blocks)
and evaluates the task at chosen sub-samples: forward kinematics, exact link clearances
(:func:`ej_gym.geometry.config_link_distances`), the end-effector's goal margin, collision. The
single and the vector environment both go through these kernels, so their transitions agree by
construction (and a test checks it).

Goal encoding (``goal_kind``, ``goal_data``, ``goal_verts``):

- 0, disk: ``goal_data = (cx, cy, r)``; margin ``r - |p - c|``.
- 1, convex polygon: ``goal_verts`` (M, 2) counter-clockwise; margin ``min_e dist(p, line_e)``
  inside and ``-min_e dist(p, edge_e)`` outside (exact signed distance to the boundary).
- 2, joint box: ``goal_data = (low_1..low_N, high_1..high_N)``; margin
  ``min_i min(q_i - low_i, high_i - q_i)`` (signed max-norm distance to the box's boundary).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ej_gym import arm_kernels as _ak
from ej_gym.geometry import config_link_distances

__all__ = [
    "GOAL_BOX",
    "GOAL_DISK",
    "GOAL_POLYGON",
    "evaluate_batch",
    "exact_task_step_parallel",
    "exact_task_step_rows",
    "plant_task_step_parallel",
    "plant_task_step_rows",
]

GOAL_DISK, GOAL_POLYGON, GOAL_BOX = 0, 1, 2

_JIT = {"cache": True, "error_model": "numpy"}


@njit(**_JIT)
def _point_segment(px, py, ax, ay, bx, by):
    dx = bx - ax
    dy = by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(1.0, max(0.0, t))
    ex = px - (ax + t * dx)
    ey = py - (ay + t * dy)
    return np.sqrt(ex * ex + ey * ey)


@njit(**_JIT)
def goal_margin(kind, gdata, gverts, px, py, q):
    """Signed goal margin (m for workspace goals, rad for a joint box), positive inside."""
    if kind == GOAL_DISK:
        dx = px - gdata[0]
        dy = py - gdata[1]
        return gdata[2] - np.sqrt(dx * dx + dy * dy)
    if kind == GOAL_POLYGON:
        m = gverts.shape[0]
        inner = np.inf
        for e in range(m):
            ax = gverts[e, 0]
            ay = gverts[e, 1]
            bx = gverts[(e + 1) % m, 0]
            by = gverts[(e + 1) % m, 1]
            ex = bx - ax
            ey = by - ay
            d = (ex * (py - ay) - ey * (px - ax)) / np.sqrt(ex * ex + ey * ey)
            inner = min(inner, d)
        if inner >= 0.0:
            return inner
        best = np.inf
        for e in range(m):
            d = _point_segment(
                px, py, gverts[e, 0], gverts[e, 1], gverts[(e + 1) % m, 0], gverts[(e + 1) % m, 1]
            )
            best = min(best, d)
        return -best
    n = q.shape[0]
    best = np.inf
    for i in range(n):
        best = min(best, min(q[i] - gdata[i], gdata[n + i] - q[i]))
    return best


@njit(**_JIT)
def _evaluate_one(q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, dist, idx):
    """FK into ``joints``, clearances into ``dist``; returns (collision, min clearance, margin)."""
    n = q.shape[0]
    phi = 0.0
    joints[0, 0] = 0.0
    joints[0, 1] = 0.0
    for k in range(n):
        phi += q[k]
        joints[k + 1, 0] = joints[k, 0] + lengths[k] * np.cos(phi)
        joints[k + 1, 1] = joints[k, 1] + lengths[k] * np.sin(phi)
    config_link_distances(joints, table, verts, dist, idx)
    collision = False
    min_clear = np.inf
    for k in range(n):
        c = dist[k] - half_widths[k]
        dist[k] = c
        if c <= 0.0:
            collision = True
        if c < min_clear:
            min_clear = c
    margin = goal_margin(kind, gdata, gverts, joints[n, 0], joints[n, 1], q)
    return collision, min_clear, margin


@njit(**_JIT)
def evaluate_batch(
    q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, collision, margin
):
    """Evaluate the task at link angles ``q`` (B, N).

    Writes ``joints`` (B, N+1, 2), per-link ``clear`` (B, N) (distance minus half-width, m),
    ``collision`` (B,) bool (some clearance <= 0) and goal ``margin`` (B,).
    """
    nb, n = q.shape
    idx = np.empty(n, dtype=np.int64)
    for b in range(nb):
        c, _, m = _evaluate_one(
            q[b], lengths, half_widths, table, verts, kind, gdata, gverts, joints[b], clear[b], idx
        )
        collision[b] = c
        margin[b] = m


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


@njit(**_JIT)
def exact_task_step_rows(
    lo,
    hi,
    xi,
    joints,
    clear,
    margin,
    steps,
    action,
    action_scale,
    sub_phi,
    sub_gamma,
    lengths,
    half_widths,
    table,
    verts,
    kind,
    gdata,
    gverts,
    model,
    K,
    track_torque,
    weights,
    limits,
    goal_point,
    obs,
    stats,
    v_out,
):
    """The whole exact-mode transition of B arms in one call (the env's hot path).

    Updates in place the state ``xi`` (B, 4N), ``joints`` (B, N+1, 2), ``clear`` (B, N), ``margin``
    (B,), ``steps`` (B,) int64; writes the observation ``obs`` (B, 5N+6) float32, ``stats``
    (B, N_STATS) (columns ``S_*``) and the physical input ``v_out`` (B, N).

    Args:
        action: (B, N) normalised actions (finite; clipped to [-1, 1] here).
        weights: (4,) reward weights (progress, success, collision, action).
        limits: (3,) ``(max_steps, dt / t_max, clearance cap)``.
        track_torque: evaluate the linearizing torque at both ends of the period.

    Only the arms ``lo:hi`` are advanced (the parallel kernel splits the batch).
    """
    nb, n = action.shape
    ns = sub_phi.shape[0]
    idx = np.empty(n, dtype=np.int64)
    qs = np.empty(n)
    xn = np.empty(4 * n)
    x = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    D, d, G, grav, ke, fq, fth, jr = _ak.unpack_model(model)
    W, DC, DS, L = _ak._scratch(n)
    for b in range(lo, hi):
        asq = 0.0
        for i in range(n):
            a = min(1.0, max(-1.0, action[b, i]))
            asq += a * a
            v_out[b, i] = a * action_scale[i]
        coll = False
        mc = np.inf
        new_margin = 0.0
        for s in range(ns):
            phi = sub_phi[s]
            gam = sub_gamma[s]
            for i in range(n):
                for k in range(4):
                    acc = gam[i, k] * v_out[b, i]
                    for m in range(4):
                        acc += phi[i, k, m] * xi[b, m * n + i]
                    xn[k * n + i] = acc
                qs[i] = xn[i]
            c, mcs, mg = _evaluate_one(
                qs,
                lengths,
                half_widths,
                table,
                verts,
                kind,
                gdata,
                gverts,
                joints[b],
                clear[b],
                idx,
            )
            coll = coll or c
            mc = min(mc, mcs)
            new_margin = mg
        peak = np.nan
        if track_torque:
            peak = 0.0
            for which in range(2):
                st = xi[b] if which == 0 else xn
                _ak._state_from_xi_one(D, d, G, grav, ke, fq, n, st, x, W, DC, DS)
                for i in range(n):
                    acc = v_out[b, i]
                    for k in range(4):
                        acc += K[i, k] * st[k * n + i]
                    w[i] = acc
                _ak._torque_core(d, G, grav, ke, fq, fth, jr, n, x, st, w, W, DC, DS, u)
                for i in range(n):
                    peak = max(peak, abs(u[i]))
        for j in range(4 * n):
            xi[b, j] = xn[j]
        _finish(b, new_margin, coll, mc, peak, asq, False, xi, joints, clear, margin, steps,
                weights, limits, goal_point, obs, stats)  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def exact_task_step_parallel(
    n_chunks,
    xi,
    joints,
    clear,
    margin,
    steps,
    action,
    action_scale,
    sub_phi,
    sub_gamma,
    lengths,
    half_widths,
    table,
    verts,
    kind,
    gdata,
    gverts,
    model,
    K,
    track_torque,
    weights,
    limits,
    goal_point,
    obs,
    stats,
    v_out,
):
    """:func:`exact_task_step_rows` with the arms split into ``n_chunks`` contiguous chunks run on
    numba's threads (each arm's arithmetic is the same as in the serial kernel)."""
    nb = action.shape[0]
    for c in prange(n_chunks):
        exact_task_step_rows(
            c * nb // n_chunks,
            (c + 1) * nb // n_chunks,
            xi,
            joints,
            clear,
            margin,
            steps,
            action,
            action_scale,
            sub_phi,
            sub_gamma,
            lengths,
            half_widths,
            table,
            verts,
            kind,
            gdata,
            gverts,
            model,
            K,
            track_torque,
            weights,
            limits,
            goal_point,
            obs,
            stats,
            v_out,
        )


@njit(**_JIT)
def _finish(b, new_margin, coll, mc, peak, asq, failed, xi, joints, clear, margin, steps, weights,
            limits, goal_point, obs, stats):  # fmt: skip
    """Reward, termination, statistics and observation of arm b after its transition."""
    n = clear.shape[1]
    steps[b] += 1
    in_goal = new_margin >= 0.0
    progress = 0.0 if failed else weights[0] * (new_margin - margin[b])
    success = weights[1] if in_goal else 0.0
    crash = -weights[2] if coll else 0.0
    act = -weights[3] * asq / n
    margin[b] = new_margin
    terminated = (in_goal or coll) and not failed
    st = stats[b]
    st[S_REWARD] = progress + success + crash + act
    st[S_PROGRESS] = progress
    st[S_SUCCESS] = success
    st[S_COLLISION_PENALTY] = crash
    st[S_ACTION_PENALTY] = act
    st[S_TERMINATED] = 1.0 if terminated else 0.0
    st[S_TRUNCATED] = 1.0 if (failed or (steps[b] >= limits[0] and not terminated)) else 0.0
    st[S_COLLISION] = 1.0 if coll else 0.0
    st[S_IN_GOAL] = 1.0 if in_goal else 0.0
    st[S_MIN_CLEARANCE] = mc
    st[S_PEAK_TORQUE] = peak
    write_observation(
        xi[b], joints[b], clear[b], new_margin, steps[b], goal_point, limits[1], limits[2], obs[b]
    )


@njit(**_JIT)
def plant_task_step_rows(
    lo,
    hi,
    x,
    xi,
    joints,
    clear,
    margin,
    steps,
    action,
    action_scale,
    ctrl_model,
    plant_model,
    same,
    K,
    umax,
    h,
    per_check,
    n_checks,
    lengths,
    half_widths,
    table,
    verts,
    kind,
    gdata,
    gverts,
    track_torque,
    weights,
    limits,
    goal_point,
    obs,
    stats,
    v_out,
    failure,
):
    """The whole plant-mode transition of B arms in one call.

    Each period is ``n_checks`` intervals of ``per_check`` RK4 steps of size ``h``; after each
    interval the task is evaluated at ``q`` of the new state. A non-finite state or a singular
    mass matrix marks the arm in ``failure`` (B,) bool: its state, xi and geometry stay those of
    the period's start and the step is truncated. Other outputs as :func:`exact_task_step_rows`; the
    extra in-place state is ``x`` (B, 4N).

    Only the arms ``lo:hi`` are advanced (the parallel kernel splits the batch).
    """
    nb, n = action.shape
    ctrl = _ak.unpack_model(ctrl_model)
    plant = _ak.unpack_model(plant_model)
    D, d, G, grav, ke, fq, fth, jr = ctrl
    W, DC, DS, L = _ak._scratch(n)
    xi_s, w, u, ks = _ak._rk4_scratch(n)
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
                    ctrl, plant, same, K, v_out[b], umax, xc, h, W, DC, DS, L, xi_s, w, u, ks
                )
                peak = max(peak, pk)
                if not good:
                    ok = False
                    break
            if not ok:
                break
            if not _ak._xi_core(D, d, G, grav, ke, fq, n, xc, xin, W, DC, DS, L):
                ok = False
                break
            for j in range(4 * n):
                if not np.isfinite(xin[j]):
                    ok = False
            if not ok:
                break
            c, m_c, mg = _evaluate_one(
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
        if not track_torque:
            peak = np.nan
        _finish(b, mg, coll, mc, peak, asq, not ok, xi, joints, clear, margin, steps, weights,
                limits, goal_point, obs, stats)  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def plant_task_step_parallel(
    n_chunks,
    x,
    xi,
    joints,
    clear,
    margin,
    steps,
    action,
    action_scale,
    ctrl_model,
    plant_model,
    same,
    K,
    umax,
    h,
    per_check,
    n_checks,
    lengths,
    half_widths,
    table,
    verts,
    kind,
    gdata,
    gverts,
    track_torque,
    weights,
    limits,
    goal_point,
    obs,
    stats,
    v_out,
    failure,
):
    """:func:`plant_task_step_rows` with the arms split into ``n_chunks`` contiguous chunks run on
    numba's threads (each arm's arithmetic is the same as in the serial kernel)."""
    nb = action.shape[0]
    for c in prange(n_chunks):
        plant_task_step_rows(
            c * nb // n_chunks,
            (c + 1) * nb // n_chunks,
            x,
            xi,
            joints,
            clear,
            margin,
            steps,
            action,
            action_scale,
            ctrl_model,
            plant_model,
            same,
            K,
            umax,
            h,
            per_check,
            n_checks,
            lengths,
            half_widths,
            table,
            verts,
            kind,
            gdata,
            gverts,
            track_torque,
            weights,
            limits,
            goal_point,
            obs,
            stats,
            v_out,
            failure,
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
