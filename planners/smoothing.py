"""From a joint-space path to the input signal ``v``: shortcutting, a rest-to-rest spline in time
within the joint speed and acceleration limits, and ``v = q_des'''' - K xi_des`` (paper eq. 33,
docs/theory.md#demonstrations).

The time parameterisation is one spline through all waypoints, of degree 7 with continuous
derivatives up to order 6 (so in particular C4: ``q''''`` and hence ``v`` are continuous) and with
``q' = q'' = q''' = 0`` at both ends. Why degree 7 rather than a quintic: a rest
state is ``xi = (q, 0, 0, 0)``, so for the nominal to equal the reference exactly from a rest
``x0`` (``xi(x0) = xi_des(0)``) the reference must also start and end with zero jerk: three
conditions per end, which an interpolating spline of odd degree ``k`` provides for ``k - 1 = 6``.
Between two waypoints it reduces to the smootherstep of :mod:`ej_gym.model.reference`. A spline
through the waypoints does not follow the straight segments between them; :func:`fit_rest_spline`
leaves that check to the caller (which densifies the waypoints or falls back to rest-to-rest
segments, whose geometric path is exactly the polyline).

Timing: the knots start spaced by the per-segment rest-to-rest durations
(:func:`ej_gym.model.reference.segment_durations`) and are retimed interval by interval
(:func:`fit_rest_spline`); then the whole spline is stretched uniformly in time (which keeps its
geometric path) by the smallest factor that brings the exact peak speed and acceleration of every
joint within the limits (peaks from the roots of the next derivative).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.interpolate import BSpline, PPoly, make_interp_spline

from ej_gym.model.reference import segment_durations, tracking_signal, waypoint_reference

__all__ = [
    "RestSpline",
    "fit_rest_spline",
    "path_length",
    "reduce_vertices",
    "remove_redundant",
    "rest_to_rest_signal",
    "shortcut_path",
    "spline_signal",
]


def path_length(path: np.ndarray) -> float:
    """Euclidean joint-space length of a polyline ``(W, N)``, rad."""
    path = np.asarray(path, dtype=np.float64)
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def remove_redundant(path: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """Drop repeated waypoints and waypoints on the straight line through their neighbours."""
    path = np.asarray(path, dtype=np.float64)
    keep = [path[0]]
    for k in range(1, path.shape[0]):
        if np.max(np.abs(path[k] - keep[-1])) > tol:
            keep.append(path[k])
    out = [keep[0]]
    for k in range(1, len(keep) - 1):
        a, b, c = out[-1], keep[k], keep[k + 1]
        ab, ac = b - a, c - a
        s = float(ab @ ac) / max(float(ac @ ac), 1e-300)
        if not (0.0 < s < 1.0 and np.max(np.abs(ab - s * ac)) <= tol):
            out.append(b)
    if len(keep) > 1:
        out.append(keep[-1])
    return np.array(out)


def shortcut_path(
    path: np.ndarray,
    segment_collides: Callable[[np.ndarray, np.ndarray], bool],
    rng: np.random.Generator,
    iterations: int = 200,
) -> tuple[np.ndarray, int]:
    """Random shortcutting: pick two points along the path (uniform in arc length), and replace the
    part between them by the straight segment when that segment is collision-free; then
    :func:`reduce_vertices`.

    Args:
        path: (W, N) waypoints, rad; every straight segment assumed collision-free.
        segment_collides: ``f(qa, qb) -> bool`` for a straight joint-space segment.
        rng: the only source of randomness (same rng state, same result).
        iterations: number of attempts.

    Returns:
        ``(path, accepted)``: the shortened path (the same ends) and how many shortcuts were taken.
    """
    path = remove_redundant(path)
    accepted = 0
    for _ in range(int(iterations)):
        if path.shape[0] < 3:
            break
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s1, s2 = np.sort(rng.uniform(0.0, cum[-1], size=2))
        i = min(int(np.searchsorted(cum, s1, side="right")) - 1, path.shape[0] - 2)
        j = min(int(np.searchsorted(cum, s2, side="right")) - 1, path.shape[0] - 2)
        if j <= i:  # both on one segment: nothing to gain
            continue
        pa = path[i] + (s1 - cum[i]) / max(seg[i], 1e-300) * (path[i + 1] - path[i])
        pb = path[j] + (s2 - cum[j]) / max(seg[j], 1e-300) * (path[j + 1] - path[j])
        if segment_collides(pa, pb):
            continue
        # collinear and repeated points change no arc length: they are removed once at the end
        path = np.vstack([path[: i + 1], pa, pb, path[j + 1 :]])
        accepted += 1
    return reduce_vertices(remove_redundant(path), segment_collides), accepted


def reduce_vertices(
    path: np.ndarray, segment_collides: Callable[[np.ndarray, np.ndarray], bool]
) -> np.ndarray:
    """Greedy vertex reduction: from each kept waypoint jump to the farthest later waypoint that
    the straight segment reaches collision-free (deterministic)."""
    path = np.asarray(path, dtype=np.float64)
    out = [path[0]]
    i = 0
    last = path.shape[0] - 1
    while i < last:
        j = last
        while j > i + 1 and segment_collides(path[i], path[j]):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def _peak_abs(spline: BSpline) -> np.ndarray:
    """Exact max over the spline's domain of ``|f_j|`` per component j (roots of ``f_j'``)."""
    t, c, k = spline.t, spline.c, spline.k
    a, b = t[k], t[-k - 1]
    out = np.empty(c.shape[1])
    for j in range(c.shape[1]):
        pp = PPoly.from_spline(BSpline(t, c[:, j], k, extrapolate=False))
        cand = [a, b, *pp.x.tolist()]
        if k >= 1:
            roots = pp.derivative().roots(extrapolate=False)
            cand.extend(r for r in np.atleast_1d(roots) if np.isfinite(r))
        x = np.clip(np.asarray(cand, dtype=np.float64), a, b)
        out[j] = float(np.max(np.abs(pp(x, extrapolate=True))))
    return out


@dataclasses.dataclass(frozen=True)
class RestSpline:
    """A rest-to-rest reference ``q_des(t)``, ``t in [0, duration]``, resting after.

    Attributes:
        spline: degree-7 B-spline in the normalised parameter ``u = t / scale``.
        scale: time stretch factor, s per unit of u.
        duration: s.
        knots: (W,) times of the waypoints, s.
        peak_speed, peak_acceleration: (N,) exact peaks of ``|q'|`` and ``|q''|``.
    """

    spline: BSpline
    scale: float
    duration: float
    knots: np.ndarray
    peak_speed: np.ndarray
    peak_acceleration: np.ndarray

    def reference(self, t: np.ndarray) -> np.ndarray:
        """(M, 5N) ``(q, q', q'', q''', q'''')`` at times t, flat per derivative like ``xi``."""
        t = np.asarray(t, dtype=np.float64)
        u = np.clip(t / self.scale, self.spline.t[0], self.spline.t[-1])
        n = self.spline.c.shape[1]
        out = np.empty((t.shape[0], 5, n))
        for d in range(5):
            out[:, d] = self.spline(u, nu=d) / self.scale**d
        after = t > self.duration
        out[after, 0] = self.spline(self.spline.t[-1])
        out[after, 1:] = 0.0
        out[t < 0.0, 1:] = 0.0
        return out.reshape(t.shape[0], 5 * n)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """(M, N) ``q_des`` at times t."""
        u = np.clip(np.asarray(t, dtype=np.float64) / self.scale, 0.0, self.spline.t[-1])
        return self.spline(u)


def _sampled_ratios(
    spline: BSpline, knots: np.ndarray, vmax: np.ndarray, amax: np.ndarray, per_segment: int = 48
) -> np.ndarray:
    """Per knot interval, the sampled peak of ``max_j max(|q_j'| / vmax_j, sqrt(|q_j''| /
    amax_j))``: the factor by which that interval is timed too fast."""
    m = knots.shape[0] - 1
    frac = (np.arange(per_segment) + 0.5) / per_segment
    t = (knots[:-1, None] + np.diff(knots)[:, None] * frac[None, :]).ravel()
    speed = np.abs(spline(t, nu=1)) / vmax
    accel = np.sqrt(np.abs(spline(t, nu=2)) / amax)
    return np.maximum(speed, accel).max(axis=1).reshape(m, per_segment).max(axis=1)


def fit_rest_spline(
    waypoints: np.ndarray,
    max_joint_speed: np.ndarray,
    max_joint_acceleration: np.ndarray,
    slowdown: float = 1.0,
    retime_iterations: int = 12,
) -> RestSpline:
    """The degree-7 C6 spline through the waypoints, at rest (zero velocity, acceleration and
    jerk) at both ends, timed within the limits (then stretched by ``slowdown`` >= 1).

    Timing: the knot intervals start as the rest-to-rest durations; ``retime_iterations`` times,
    each interval is rescaled by the square root of its sampled limit ratio relative to the
    largest (the intervals that bind keep their length, the others speed up), keeping the
    candidate with the shortest duration after the uniform stretch; the final stretch uses the
    exact peaks.

    Args:
        waypoints: (W >= 2, N), rad, consecutive ones distinct.
        max_joint_speed, max_joint_acceleration: (N,) or scalars, rad/s and rad/s^2.
        slowdown: extra stretch factor (>= 1).
        retime_iterations: rounds of the per-interval retiming (0: rest-to-rest spacing).
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    n = wp.shape[1]
    vmax = np.broadcast_to(np.asarray(max_joint_speed, dtype=np.float64), (n,))
    amax = np.broadcast_to(np.asarray(max_joint_acceleration, dtype=np.float64), (n,))
    dur0 = dur = segment_durations(wp, vmax, amax)
    if np.any(dur <= 0):
        raise ValueError("fit_rest_spline: consecutive waypoints must differ")
    zero = np.zeros(n)
    ends = [(1, zero), (2, zero), (3, zero)]
    best_total, best_u = np.inf, None
    for it in range(max(0, int(retime_iterations)) + 1):
        u = np.concatenate([[0.0], np.cumsum(dur)])
        spline = make_interp_spline(u, wp, k=7, bc_type=(ends, ends))
        ratios = _sampled_ratios(spline, u, vmax, amax)
        total = float(u[-1] * ratios.max())
        if total < best_total:
            best_total, best_u = total, u
        if it < retime_iterations:
            dur = np.maximum(dur * np.sqrt(ratios / ratios.max()), 0.05 * dur0)
    assert best_u is not None  # the first iteration's total is finite
    u = best_u / best_u[-1]
    spline = make_interp_spline(u, wp, k=7, bc_type=(ends, ends))
    speed = _peak_abs(spline.derivative(1))
    accel = _peak_abs(spline.derivative(2))
    scale = max(float(np.max(speed / vmax)), float(np.sqrt(np.max(accel / amax))))
    scale *= max(1.0, float(slowdown)) * (1.0 + 1e-9)
    return RestSpline(
        spline=spline,
        scale=scale,
        duration=scale,
        knots=u * scale,
        peak_speed=speed / scale,
        peak_acceleration=accel / scale**2,
    )


def spline_signal(ref: RestSpline, K: np.ndarray, dt: float, steps: int) -> np.ndarray:
    """``v = q_des'''' - K xi_des`` per control period (at its middle), (steps, N)."""
    t_mid = (np.arange(int(steps)) + 0.5) * float(dt)
    n = ref.spline.c.shape[1]
    return tracking_signal(ref.reference(t_mid), K, n)


def rest_to_rest_signal(
    waypoints: np.ndarray,
    max_joint_speed: np.ndarray,
    max_joint_acceleration: np.ndarray,
    K: np.ndarray,
    dt: float,
    steps: int,
    slowdown: float = 1.0,
) -> tuple[np.ndarray, float, Callable[[np.ndarray], np.ndarray]]:
    """Rest-to-rest smootherstep segments (:mod:`ej_gym.model.reference`) through the waypoints.

    Returns:
        ``(v (steps, N), duration s, positions(t) -> (M, N))``.
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    dur = segment_durations(wp, max_joint_speed, max_joint_acceleration) * max(1.0, slowdown)
    t_mid = (np.arange(int(steps)) + 0.5) * float(dt)
    n = wp.shape[1]
    v = tracking_signal(waypoint_reference(wp, dur, t_mid), K, n)

    def positions(t: np.ndarray) -> np.ndarray:
        return waypoint_reference(wp, dur, np.asarray(t, dtype=np.float64))[:, :n]

    return v, float(dur.sum()), positions
