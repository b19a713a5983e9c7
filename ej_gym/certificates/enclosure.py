"""Proven enclosures of the linear coordinates ``xi(x)`` of float states, and the off-slice
tolerance of Init-slice sets (docs/theory.md#membership-of-float-states).

:func:`xi_enclosure` evaluates the closed form of ``x -> xi`` (the same formulas as
:func:`ej_gym.model.arm_kernels.xi_core`, docs/theory.md#feedback-linearization) in the rigorous
interval arithmetic of :mod:`ej_gym.model.intervals`: the returned box holds the *exact*
``xi(x)`` of the given float state, whatever rounding the compiled kernels do. With
``phi = S q``, ``w1 = S q'``, ``Mphi = D * cos(Delta) + diag(d)`` and ``M = S^T Mphi S``:

    q''  = M^-1 (Ke (theta - q) - S^T h0 - Fq q'),   h0 = (D * sin Delta) w1^2 + grav G cos phi,
    q''' = M^-1 (Ke (theta' - q') - Fq q'' - S^T h1), h1 = Mphi' w2 + d/dt h0,  w2 = S q'',

each solve ``M^-1 b = S^-1 Mphi^-1 S^-T b`` with the enclosure of
:func:`~ej_gym.model.intervals.solve_enclosure` and the floor ``lambda_min(Mphi) >= min(d)``
(``D * cos(Delta)`` is a Gram matrix, so positive semidefinite, for every configuration).

Off the slice. Init's states have ``xi = (q, 0, 0, 0)`` or ``(q, q', 0, 0)``, but a float state
built from an Init point (:meth:`~ej_gym.task.scenario.Scenario.initial_state`) lands on the
slice only up to the rounding of ``theta`` and ``theta'``, which ``M^-1 Ke`` amplifies (most on
long arms with light distal links). :func:`off_slice_tolerance` is the tolerance an Init-slice
set of a scenario allows in the coordinates Init fixes: the largest enclosure bound of
``|q'|``, ``|q''|``, ``|q'''|`` (each proven) over a fixed set of Init states (every corner of
Init when there are at most 1024, else 1024 random ones, its centre and 1024 uniform samples,
seed 0), times 100, and at least ``1e-9``. Soundness never depends on the tolerance: a set
proves exactly the states within its stored tolerance of the slice, and a state is covered only
when its whole enclosure lies in the set.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from ej_gym.model.intervals import Interval, solve_enclosure

if TYPE_CHECKING:
    from ej_gym.model.dynamics import ElasticArm
    from ej_gym.task.scenario import Scenario

__all__ = ["OFF_SLICE_FACTOR", "OFF_SLICE_FLOOR", "off_slice_tolerance", "xi_enclosure"]

OFF_SLICE_FACTOR = 100.0
"""The off-slice tolerance's margin over the largest proven bound seen on Init's test states."""
OFF_SLICE_FLOOR = 1e-9
"""The smallest off-slice tolerance (rad/s, rad/s^2, rad/s^3)."""
_CHUNK = 2_000_000  # states x N^3 per chunk of the batched enclosure


def _solve_m(mphi: Interval, b: Interval, floor: float) -> tuple[Interval, Interval]:
    """``(S^-1 z, z)`` with ``z`` enclosing ``Mphi^-1 S^-T b`` (``S^-1 z`` encloses ``M^-1 b``;
    ``z = S M^-1 b`` is returned too: it is ``w2`` for ``b`` the ``q''`` right-hand side)."""
    rev = Interval(b.mid[..., ::-1], b.rad[..., ::-1]).diff(-1)  # reversed: b_k - b_{k+1}
    y = Interval(rev.mid[..., ::-1], rev.rad[..., ::-1])
    z = solve_enclosure(mphi, y, spd_floor=np.full(b.shape[:-1], floor))
    return z.diff(-1), z


def _enclose(dyn: ElasticArm, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (B, 4N) of the exact ``xi`` of float states ``x`` (B, 4N)."""
    D, d, G, grav, ke, fq = (np.asarray(c, dtype=np.float64) for c in dyn.constants[:6])
    n = dyn.n_links
    q, th, dq, dth = (Interval.exact(x[:, k * n : (k + 1) * n]) for k in range(4))
    phi = q.cumsum(-1)
    w1 = dq.cumsum(-1)
    c, s = phi.cos(), phi.sin()

    def outer(a: Interval, b: Interval) -> Interval:
        return Interval(a.mid[:, :, None], a.rad[:, :, None]) * Interval(
            b.mid[:, None, :], b.rad[:, None, :]
        )

    dc = Interval.exact(D) * (outer(c, c) + outer(s, s))  # D cos(phi_a - phi_b)
    ds = Interval.exact(D) * (outer(s, c) - outer(c, s))  # D sin(phi_a - phi_b)
    eye = np.eye(n, dtype=bool)
    mphi = dc + Interval.exact(np.where(eye, d, 0.0))
    rad_norm = float(np.sqrt(np.max(np.sum(mphi.rad**2, axis=(-1, -2)), initial=0.0)))
    floor = (float(np.min(d)) - rad_norm) * (1.0 - 1e-12)
    if not floor > 0:
        raise ValueError("xi_enclosure: the mass matrix enclosure is too wide")

    def row(a: Interval) -> Interval:  # (B, N) -> (B, 1, N)
        return Interval(a.mid[:, None, :], a.rad[:, None, :])

    def col(a: Interval) -> Interval:  # (B, N) -> (B, N, 1)
        return Interval(a.mid[:, :, None], a.rad[:, :, None])

    h0 = (ds * row(w1.square())).sum(-1) + Interval.exact(grav * G) * c
    rhs = Interval.exact(ke) * (th - q) - h0.rev_cumsum(-1) - Interval.exact(fq) * dq
    ddq, w2 = _solve_m(mphi, rhs, floor)
    d1 = col(w1) - row(w1)  # w1_a - w1_b
    h1 = (
        ds * (Interval.exact(2.0) * row(w1) * row(w2) - d1 * row(w2)) + dc * (d1 * row(w1.square()))
    ).sum(-1) - Interval.exact(grav * G) * s * w1
    rhs1 = Interval.exact(ke) * (dth - dq) - Interval.exact(fq) * ddq - h1.rev_cumsum(-1)
    dddq, _ = _solve_m(mphi, rhs1, floor)
    lo = np.concatenate([x[:, :n], x[:, 2 * n : 3 * n], ddq.lo, dddq.lo], axis=1)
    hi = np.concatenate([x[:, :n], x[:, 2 * n : 3 * n], ddq.hi, dddq.hi], axis=1)
    return lo, hi


def xi_enclosure(dynamics: ElasticArm, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box ``(lo, hi)`` holding the exact linear coordinates ``xi(x)`` of each float state.

    Args:
        dynamics: the arm (its closed-form constants).
        x: (4N,) or (B, 4N) states ``(q, theta, q', theta')``, finite.

    Returns:
        ``(lo, hi)`` of the shape of ``x``: ``lo <= xi(x) <= hi`` for the exact map (``q`` and
        ``q'`` are copied exactly).

    Raises:
        ValueError: a state of the wrong shape or not finite, or one whose solve cannot be
            enclosed (a mass matrix too ill-conditioned for binary64).
    """
    arr = np.asarray(x, dtype=np.float64)
    n = dynamics.n_links
    single = arr.ndim == 1
    flat = arr.reshape(-1, 4 * n) if arr.shape and arr.shape[-1] == 4 * n else None
    if flat is None:
        raise ValueError(f"xi_enclosure: x must have shape (..., {4 * n}), got {arr.shape}")
    if not np.all(np.isfinite(flat)):
        raise ValueError("xi_enclosure: x has non-finite entries")
    lo = np.empty_like(flat)
    hi = np.empty_like(flat)
    step = max(1, _CHUNK // max(1, n**3))
    with np.errstate(over="ignore", invalid="ignore"):
        for a in range(0, flat.shape[0], step):
            lo[a : a + step], hi[a : a + step] = _enclose(dynamics, flat[a : a + step])
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("xi_enclosure: the enclosure overflows (a state too far from rest)")
    if single:
        return lo[0], hi[0]
    return lo.reshape(arr.shape), hi.reshape(arr.shape)


def _init_test_points(scenario: Scenario) -> tuple[np.ndarray, np.ndarray | None]:
    init = scenario.init
    n = scenario.n_links
    lo = init.q_low if init.dq_low is None else np.concatenate([init.q_low, init.dq_low])
    hi = init.q_high if init.dq_high is None else np.concatenate([init.q_high, init.dq_high])
    dims = lo.shape[0]
    rng = np.random.default_rng(0)
    if dims <= 10:
        bits = (np.arange(2**dims)[:, None] >> np.arange(dims)[None, :]) & 1
    else:
        bits = rng.integers(0, 2, size=(1024, dims))
    pts = np.concatenate(
        [np.where(bits == 1, hi, lo), 0.5 * (lo + hi)[None], rng.uniform(lo, hi, (1024, dims))]
    )
    if init.dq_low is None:
        return pts, None
    return pts[:, :n], pts[:, n:]


@functools.lru_cache(maxsize=32)
def _tolerance(scenario: Scenario) -> tuple[float, float, float]:
    q, dq = _init_test_points(scenario)
    x = scenario.initial_state(q, dq)
    lo, hi = xi_enclosure(scenario.dynamics, x)
    n = scenario.n_links
    mag = np.maximum(np.abs(lo), np.abs(hi))
    out = [0.0, 0.0, 0.0]
    for order in (1, 2, 3):
        part = mag[:, order * n : (order + 1) * n]
        if order == 1 and dq is not None:
            continue  # a velocity Init frees q'
        out[order - 1] = max(OFF_SLICE_FLOOR, OFF_SLICE_FACTOR * float(np.max(part)))
    if dq is not None:
        out[0] = OFF_SLICE_FLOOR
    return out[0], out[1], out[2]


def off_slice_tolerance(scenario: Scenario) -> np.ndarray:
    """The off-slice tolerance of the scenario's Init-slice sets: (3,) bounds on ``|q'|``,
    ``|q''|``, ``|q'''|`` (rad/s, rad/s^2, rad/s^3; the first unused with a velocity Init) that
    the states Init's points make stay within (module docstring). Computed once per scenario."""
    return np.array(_tolerance(scenario))
