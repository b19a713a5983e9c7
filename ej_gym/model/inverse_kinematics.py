"""Inverse kinematics of the planar arm's end-effector: damped least squares, batched.

One iteration from configurations ``q`` (B, N) with end-effector errors ``e = target - p_ee(q)``
takes the step ``dq = J^T (J J^T + lambda^2 I)^-1 e`` (``J`` the (2, N) end-effector Jacobian,
``lambda`` the damping), scaled down to a largest size ``max_step`` (Euclidean or largest-entry
norm), and optionally clipped to joint limits (a joint that the step would push past its limit
while it is at the limit is locked and the step recomputed without it). Used by the teach
session's end-effector dragging and by the planners' goal-configuration sampling.
"""

from __future__ import annotations

import numpy as np

__all__ = ["damped_least_squares_ik", "end_effector_jacobian"]


def _tip_from_joints(q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(B, N, 2): the end-effector position minus each joint's position (joint 0: the base)."""
    phi = np.cumsum(q, axis=1)
    seg = np.stack([np.cos(phi), np.sin(phi)], axis=-1) * lengths[:, None]  # (B, N, 2)
    return np.cumsum(seg[:, ::-1], axis=1)[:, ::-1]


def end_effector_jacobian(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """The Jacobian of the end-effector position with respect to the joint angles, m/rad:
    (2, N) for ``q`` (N,), (B, 2, N) for ``q`` (B, N).

    Column ``j`` is ``p_ee - p_j`` turned by +90 degrees (``p_j`` joint ``j``'s position, the base
    for ``j = 0``): turning joint ``j`` rotates everything beyond it about ``p_j``.
    """
    q = np.asarray(q, dtype=np.float64)
    lengths = np.asarray(link_lengths, dtype=np.float64)
    r = _tip_from_joints(np.atleast_2d(q), lengths)
    jac = np.stack([-r[..., 1], r[..., 0]], axis=1)  # (B, 2, N)
    return jac[0] if q.ndim == 1 else jac


def damped_least_squares_ik(
    q: np.ndarray,
    link_lengths: np.ndarray,
    target: np.ndarray,
    *,
    damping: float,
    iterations: int = 20,
    max_step: float = 0.25,
    step_norm: str = "euclidean",
    tol: float | None = None,
    limit: float | None = None,
) -> tuple[np.ndarray, np.ndarray | float]:
    """Pull the end-effector of each configuration to its target (see the module docstring).

    Args:
        q: (N,) or (B, N) start configurations, rad.
        link_lengths: (N,), m.
        target: (2,) wanted end-effector position, or one per configuration (B, 2), m.
        damping: ``lambda > 0``, m (larger: smaller, safer steps near singular poses).
        iterations: most iterations.
        max_step: largest joint step per iteration, rad, in ``step_norm``.
        step_norm: ``"euclidean"`` or ``"max"`` (the largest joint's step).
        tol: a configuration stops moving once its end-effector is this close to the target, m
            (None: every configuration takes all ``iterations``).
        limit: joints are kept in ``[-limit, limit]``, rad (None: no limits).

    Returns:
        ``(q, error)``: the configurations (the shape of ``q``) and their end-effector distances
        to the targets, m (a float for ``q`` (N,), else (B,)).

    Raises:
        ValueError: a bad ``step_norm`` or a non-positive ``damping``.
    """
    if step_norm not in ("euclidean", "max"):
        raise ValueError(f"step_norm: must be 'euclidean' or 'max', got {step_norm!r}")
    if not damping > 0:
        raise ValueError(f"damping: must be > 0, got {damping!r}")
    q_in = np.asarray(q, dtype=np.float64)
    qb = np.array(np.atleast_2d(q_in), dtype=np.float64)
    lengths = np.asarray(link_lengths, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    lam2 = float(damping) ** 2
    eye = lam2 * np.eye(2)
    n = qb.shape[1]

    def error(qq: np.ndarray) -> np.ndarray:
        return target - _tip_from_joints(qq, lengths)[:, 0]  # (B, 2)

    err = error(qb)
    for _ in range(int(iterations)):
        active = np.ones(qb.shape[0], dtype=bool)
        if tol is not None:
            active = np.hypot(err[:, 0], err[:, 1]) > tol
            if not active.any():
                break
        r = _tip_from_joints(qb, lengths)
        jac = np.stack([-r[..., 1], r[..., 0]], axis=1)  # (B, 2, N)
        free = np.ones(qb.shape, dtype=bool)
        for _ in range(n if limit is not None else 1):  # lock joints stuck at their limits
            j = jac * free[:, None, :]
            jt = np.swapaxes(j, 1, 2)
            dq = (jt @ np.linalg.solve(j @ np.swapaxes(j, 1, 2) + eye, err[..., None]))[..., 0]
            if limit is None:
                break
            stuck = free & (np.abs(qb + dq) > limit) & (np.abs(qb) >= limit - 1e-9)
            if not stuck.any():
                break
            free &= ~stuck
        if step_norm == "max":
            norm = np.max(np.abs(dq), axis=1, keepdims=True)
        else:
            norm = np.linalg.norm(dq, axis=1, keepdims=True)
        dq = dq * np.minimum(1.0, max_step / np.maximum(norm, 1e-300))
        moved = qb + dq
        if limit is not None:
            moved = np.clip(moved, -limit, limit)
        qb = np.where(active[:, None], moved, qb)
        err = error(qb)
    dist = np.hypot(err[:, 0], err[:, 1])
    if q_in.ndim == 1:
        return qb[0], float(dist[0])
    return qb, dist
