"""Smooth rest-to-rest joint references and the input signal ``v`` that tracks them.

A rest-to-rest motion from ``q0`` to ``q1`` in time ``T`` along the degree-7 "smootherstep"
``s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7`` has ``q', q'', q'''`` zero at both ends, so
``xi_des(0) = (q0, 0, 0, 0)`` is a rest state and the reference is C3 with a bounded ``q''''``.
The tracking input is paper eq. 33, ``v = q_des'''' - K xi_des`` (sampled per control period).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "rest_to_rest",
    "segment_durations",
    "tracking_signal",
    "waypoint_reference",
    "waypoint_signal",
]

_COEFFS = np.array([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])


def _poly_derivs(tau: np.ndarray, order: int) -> np.ndarray:
    """(order + 1, ...) values of s, s', ..., s^(order) at tau (derivatives in tau)."""
    out = []
    c = _COEFFS.copy()
    for _ in range(order + 1):
        out.append(np.polynomial.polynomial.polyval(tau, c))
        c = np.polynomial.polynomial.polyder(c)
    return np.array(out)


def rest_to_rest(q0: np.ndarray, q1: np.ndarray, duration: float, t: np.ndarray) -> np.ndarray:
    """Reference ``xi_des(t)`` and ``q_des''''(t)`` for a rest-to-rest move.

    Args:
        q0, q1: (N,) start and end joint angles, rad.
        duration: T > 0, s. After T the reference rests at ``q1``.
        t: (M,) times, s.

    Returns:
        (M, 5N): ``(q, q', q'', q''', q'''')`` at each time, flat per derivative like ``xi``.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"rest_to_rest: duration must be > 0, got {duration}")
    t = np.asarray(t, dtype=np.float64)
    tau = np.clip(t / duration, 0.0, 1.0)
    s = _poly_derivs(tau, 4)  # (5, M)
    s[1:, t > duration] = 0.0
    s[1:, t < 0] = 0.0
    scale = duration ** -np.arange(5.0)
    delta = q1 - q0
    out = (s * scale[:, None])[:, :, None] * delta[None, None, :]  # (5, M, N)
    out[0] += q0
    return np.moveaxis(out, 0, 1).reshape(t.shape[0], 5 * q0.shape[0])


def tracking_signal(reference: np.ndarray, K: np.ndarray, n_links: int) -> np.ndarray:
    """``v = q_des'''' - K xi_des`` (paper eq. 33) per row of a :func:`rest_to_rest` reference.

    Args:
        reference: (M, 5N) from :func:`rest_to_rest`.
        K: (N, 4) per-link feedback gains.
        n_links: N.

    Returns:
        (M, N) signal v, rad/s^4.
    """
    n = n_links
    ref = np.asarray(reference).reshape(-1, 5, n)
    xi_des = ref[:, :4, :]  # (M, 4, N)
    return ref[:, 4, :] - np.einsum("ik,mki->mi", np.asarray(K), xi_des)


def _smootherstep_peaks() -> tuple[float, float]:
    """Peak |s'| and |s''| of the degree-7 smootherstep on [0, 1] (dimensionless)."""
    tau = np.linspace(0.0, 1.0, 20001)
    d = _poly_derivs(tau, 2)
    return float(np.abs(d[1]).max()), float(np.abs(d[2]).max())


def segment_durations(
    waypoints: np.ndarray, max_joint_speed: np.ndarray, max_joint_acceleration: np.ndarray
) -> np.ndarray:
    """Shortest rest-to-rest durations between consecutive waypoints within the limits.

    A smootherstep segment over ``Delta`` in time ``T`` peaks at ``s'_max |Delta| / T`` (speed) and
    ``s''_max |Delta| / T^2`` (acceleration), so ``T = max(s'_max |Delta| / v_max,
    sqrt(s''_max |Delta| / a_max))`` over the joints.

    Args:
        waypoints: (W, N) joint configurations, rad.
        max_joint_speed: (N,) or scalar, rad/s. max_joint_acceleration: (N,) or scalar, rad/s^2.

    Returns:
        (W - 1,) durations, s (a zero-length segment gets a duration of 0).
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[0] < 2:
        raise ValueError("segment_durations: waypoints must be (W >= 2, N)")
    sp, ap = _smootherstep_peaks()
    delta = np.abs(np.diff(wp, axis=0))
    by_speed = sp * delta / np.asarray(max_joint_speed, dtype=np.float64)
    by_accel = np.sqrt(ap * delta / np.asarray(max_joint_acceleration, dtype=np.float64))
    return np.max(np.maximum(by_speed, by_accel), axis=1)


def waypoint_reference(waypoints: np.ndarray, durations: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rest-to-rest segments through the waypoints, one after the other, then rest at the last.

    Returns:
        (M, 5N) ``(q, q', q'', q''', q'''')`` at times ``t`` (like :func:`rest_to_rest`).
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    durations = np.asarray(durations, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    n = wp.shape[1]
    out = np.zeros((t.shape[0], 5 * n))
    out[:, :n] = wp[0]
    start = 0.0
    for k, dur in enumerate(durations):
        if dur <= 0:
            continue
        seg = rest_to_rest(wp[k], wp[k + 1], float(dur), t - start)
        active = t >= start
        out[active] = seg[active]
        start += float(dur)
    return out


def waypoint_signal(
    waypoints: np.ndarray, durations: np.ndarray, K: np.ndarray, dt: float, steps: int
) -> np.ndarray:
    """The tracking signal ``v = q_des'''' - K xi_des`` (paper eq. 33) of
    :func:`waypoint_reference`, sampled at the middle of each control period.

    Returns:
        (steps, N) signal, rad/s^4.
    """
    t_mid = (np.arange(steps) + 0.5) * dt
    ref = waypoint_reference(waypoints, durations, t_mid)
    return tracking_signal(ref, K, np.asarray(waypoints).shape[1])
