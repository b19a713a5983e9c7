"""Compiled (numba) kernels of the reach-avoid task, batched over arms.

One call advances B arms by one control period in the exact mode (per-link zero-order-hold blocks)
and evaluates the task at chosen sub-samples: forward kinematics, exact link clearances
(:func:`ej_gym.geometry.config_link_distances`), the end-effector's goal margin, collision. The
single and the vector environment both go through these kernels, so their transitions agree by
construction (and a test checks it).

The goal encoding, forward kinematics, clearances and the goal margin are :mod:`ej_gym.task`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, prange

from ej_gym import arm_kernels as _ak
from ej_gym.task import (
    GOAL_BOX,
    GOAL_DISK,
    GOAL_POLYGON,
    evaluate_batch,
    evaluate_one,
    evaluate_row,
    goal_margin,
    link_distance,
)

__all__ = [
    "F_COLLISION",
    "F_IN_GOAL",
    "F_TERMINATED",
    "F_TRUNCATED",
    "GOAL_BOX",
    "GOAL_DISK",
    "GOAL_POLYGON",
    "N_FLAGS",
    "N_STATS",
    "XI_BOUND",
    "evaluate_batch",
    "exact_task_step_parallel",
    "exact_task_step_rows",
    "goal_margin",
    "link_distance",
    "plant_task_step_parallel",
    "plant_task_step_rows",
    "write_observation",
    "write_observations",
]

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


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
def _torque_from_cache(d, ke, fq, fth, jr, n, x, xi, w, W, DC, u):
    """The last step of ``arm_kernels.torque_core`` (same arithmetic, same compiler flags) from
    its cached inputs: ``x``, ``W[RQ]`` and ``DC`` of the state ``xi``; only ``M w`` is new."""
    _ak.m_times(DC, d, w, 0, n, W, _ak.MW)
    for i in range(n):
        sigma = W[_ak.RQ, i] + fq[i] * xi[3 * n + i] + ke[i] * xi[2 * n + i]
        mw = W[_ak.MW, i]
        u[i] = jr[i] / ke[i] * (mw + sigma) + ke[i] * (x[n + i] - x[i]) + fth[i] * x[3 * n + i]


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
    flags,
    v_out,
    torque_x,
    torque_rq,
    torque_dc,
    torque_valid,
    goal_steps,
):
    """The whole exact-mode transition of B arms in one call (the env's hot path).

    Updates in place the state ``xi`` (B, 4N), ``joints`` (B, N+1, 2), ``clear`` (B, N), ``margin``
    (B,), ``steps`` (B,) int64; writes the observation ``obs`` (B, 5N+6) float32, ``stats``
    (B, N_STATS) (columns ``S_*``), the boolean results ``flags`` (B, N_FLAGS) (columns ``F_*``:
    terminated, truncated, collision, in goal) and the physical input ``v_out`` (B, N).

    Args:
        action: (B, N) normalised actions (finite; clipped to [-1, 1] here).
        weights: (4,) reward weights (progress, success, collision, action).
        limits: (4,) ``(max_steps, dt / t_max, clearance cap, goal dwell periods)``.
        track_torque: evaluate the linearizing torque at both ends of the period.
        torque_x, torque_rq, torque_dc, torque_valid: per-arm cache, (B, 4N), (B, N), (B, N, N),
            (B,) bool, of the torque's ``w``-independent terms at the current state (the end of
            the previous period is the start of this one: only ``M w`` changes with the new
            ``v``). An arm whose ``torque_valid`` is False (after a reset) computes them afresh.
        goal_steps: (B,) int64, consecutive periods ending in the Goal (see ``_finish``).

    Only the arms ``lo:hi`` are advanced (the parallel kernel splits the batch). Rows are
    indexed in place (no per-arm array views: each costs reference counting at N = 5).
    """
    nb, n = action.shape
    ns = sub_phi.shape[0]
    qs = np.empty(n)
    xs = np.empty(4 * n)
    xn = np.empty(4 * n)
    x = np.empty(4 * n)
    w = np.empty(n)
    u = np.empty(n)
    D, d, G, grav, ke, fq, fth, jr = _ak.unpack_model(model)
    W, DC, DS, L = _ak.scratch(n)
    lower = np.empty(table.shape[0])
    for b in range(lo, hi):
        asq = 0.0
        for i in range(n):
            a = min(1.0, max(-1.0, action[b, i]))
            asq += a * a
            v_out[b, i] = a * action_scale[i]
        for j in range(4 * n):
            xs[j] = xi[b, j]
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
            c, mcs, mg = evaluate_row(
                qs, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, b, lower
            )
            coll = coll or c
            mc = min(mc, mcs)
            new_margin = mg
        peak = np.nan
        if track_torque:
            peak = 0.0
            for which in range(2):
                st = xs if which == 0 else xn
                for i in range(n):
                    acc = v_out[b, i]
                    for k in range(4):
                        acc += K[i, k] * st[k * n + i]
                    w[i] = acc
                if which == 0 and torque_valid[b]:
                    for j in range(4 * n):
                        x[j] = torque_x[b, j]
                    for i in range(n):
                        W[_ak.RQ, i] = torque_rq[b, i]
                        for k in range(n):
                            DC[i, k] = torque_dc[b, i, k]
                    _torque_from_cache(d, ke, fq, fth, jr, n, x, st, w, W, DC, u)
                else:
                    _ak.state_from_xi_one(D, d, G, grav, ke, fq, n, st, x, W, DC, DS)
                    _ak.torque_core(d, G, grav, ke, fq, fth, jr, n, x, st, w, W, DC, DS, u)
                for i in range(n):
                    peak = max(peak, abs(u[i]))
            for j in range(4 * n):
                torque_x[b, j] = x[j]
            for i in range(n):
                torque_rq[b, i] = W[_ak.RQ, i]
                for k in range(n):
                    torque_dc[b, i, k] = DC[i, k]
            torque_valid[b] = True
        for j in range(4 * n):
            xi[b, j] = xn[j]
        _finish(b, new_margin, coll, mc, peak, asq, False, xi, joints, clear, margin, steps,
                weights, limits, goal_point, obs, stats, flags, goal_steps)  # fmt: skip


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
    flags,
    v_out,
    torque_x,
    torque_rq,
    torque_dc,
    torque_valid,
    goal_steps,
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
            flags,
            v_out,
            torque_x,
            torque_rq,
            torque_dc,
            torque_valid,
            goal_steps,
        )


@njit(**_JIT)
def _finish(b, new_margin, coll, mc, peak, asq, failed, xi, joints, clear, margin, steps, weights,
            limits, goal_point, obs, stats, flags, goal_steps):  # fmt: skip
    """Reward, termination, statistics and observation of arm b after its transition.

    ``goal_steps[b]`` counts the consecutive periods ending in the Goal; the episode terminates
    in the Goal once it reaches ``limits[3]`` (1: on entering it)."""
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
    truncated = failed or (steps[b] >= limits[0] and not terminated)
    flags[b, F_TERMINATED] = terminated
    flags[b, F_TRUNCATED] = truncated
    flags[b, F_COLLISION] = coll
    flags[b, F_IN_GOAL] = in_goal
    stats[b, S_REWARD] = progress + success + crash + act
    stats[b, S_PROGRESS] = progress
    stats[b, S_SUCCESS] = success
    stats[b, S_COLLISION_PENALTY] = crash
    stats[b, S_ACTION_PENALTY] = act
    stats[b, S_TERMINATED] = 1.0 if terminated else 0.0
    stats[b, S_TRUNCATED] = 1.0 if truncated else 0.0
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
    flags,
    v_out,
    failure,
    goal_steps,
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
                    ctrl, plant, same, K, v_out[b], umax, xc, h, W, DC, DS, L, xi_s, w, u, ks
                )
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
        if not track_torque:
            peak = np.nan
        _finish(b, mg, coll, mc, peak, asq, not ok, xi, joints, clear, margin, steps, weights,
                limits, goal_point, obs, stats, flags, goal_steps)  # fmt: skip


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
    flags,
    v_out,
    failure,
    goal_steps,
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
            flags,
            v_out,
            failure,
            goal_steps,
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
