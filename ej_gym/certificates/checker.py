"""The proof checker: each certified set re-proven from its ball's start and signal and the
scenario, row by row, with outward rounding (docs/theory.md#the-checker).

The prover (:mod:`~ej_gym.certificates.rollout`, :mod:`~ej_gym.certificates.box`) is large and
fast: an optimiser, compiled kernels, rows it drops. This module is small and certain: it rebuilds
the inequalities a set stands on, (I1)-(I6) for the single ball and the per-link set, (B1)-(B6)
for the Init-slice box, at the *stored* set and its stored arrival period, and decides each with
bounds that hold in exact arithmetic. It has no optimiser, no compiled code and no parallelism,
and no decision depends on the order of a floating-point sum.

Trusted: the scenario and design given (a :class:`~ej_gym.model.linear.LinearDesign` verified
its LMIs and its gains ``g`` when built); ``scipy.linalg.expm``, through
:meth:`~ej_gym.model.linear.LinearDesign.discretize`, to within :data:`EXPM_TOLERANCE` of the
exact ``Phi(tau)`` in each link's ``P``-norm (``||Phi_hat - Phi||_P``, and relatively for
``Gamma``; the sub-sample times ``tau = i dt / S`` as rounded included); IEEE-754 binary64
arithmetic (round to nearest) and ``cos``, ``sin``, ``exp`` within 2 ulps. Not trusted: the
optimisers, the prover's kernels and margins, the stored ``xi0`` (recomputed by the caller), the
coverage code.

Rounding, checked. (R1) A nonnegative quantity computed from nonnegative upper bounds in at most
4000 roundings is at least ``(1 - u)^4000`` times its exact value, so :func:`_up` (times
``1 + 2^-40``) bounds it from above, whatever the order of its sums. (R2) Quantities with signs
are :class:`~ej_gym.model.intervals.Interval` values. (R3) The nominal is computed in floating
point with a running bound of its error in each link's ``P``-norm: the exact closed loop contracts
that norm (``||Phi||_P <= 1``, the LMI), so the error after ``m`` steps is at most the sum of the
local errors (rounding, by ``gamma_8`` times the magnitudes; ``expm``, by its tolerance), and a
component is within ``kappa_c`` times it, ``kappa_c^2 >= (P^-1)_cc`` proven by an interval
``LDL^T`` of ``P - e_c e_c^T / kappa_c^2``. The columns of ``Phi(t_m)`` (and ``Phi(t_m) z``) are
rollouts from unit vectors with no input, bounded alike.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.model.intervals import Interval
from ej_gym.task.geometry import DiskRegion, Obstacle, PolygonRegion, WorkspaceGoal
from ej_gym.task.scenario import JointBoxGoal

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.rollout import Certificate
    from ej_gym.certificates.sets import CertifiedSet, InitSliceBox, QuadraticSet
    from ej_gym.model.linear import LinearDesign
    from ej_gym.task.scenario import Scenario

__all__ = ["CHECKER_VERSION", "EXPM_TOLERANCE", "CheckContext", "check_ball"]

CHECKER_VERSION = "1"
"""The checker's version, reported with every verdict (it changes when a row changes)."""
EXPM_TOLERANCE = 1e-14
"""Trusted: ``||Phi_hat(tau) - Phi(tau)||_P <= EXPM_TOLERANCE`` (the operator norm of each
link's ``P``) and ``||Gamma_hat - Gamma||_P <= EXPM_TOLERANCE ||Gamma_hat||_P``."""
DEFAULT_SAMPLES = 8
"""Sub-samples per period of a set that does not record its own."""
_U = 2.0**-53
_TINY = 2.0**-1000
_GAMMA8 = 16.0 * _U  # > gamma_8: a sum of at most 8 rounded products
_DISK_EDGES = 64


def _up(x: Any) -> np.ndarray:
    """(R1): an upper bound of a nonnegative expression of at most 4000 roundings."""
    return np.asarray(x, dtype=np.float64) * (1.0 + 2.0**-40) + _TINY


def _down(x: Any) -> np.ndarray:
    """(R1): a lower bound of a nonnegative expression of at most 4000 roundings."""
    return np.maximum(np.asarray(x, dtype=np.float64) * (1.0 - 2.0**-40) - _TINY, 0.0)


def _isqrt(x: Interval) -> Interval:
    """``sqrt`` of an interval of (clipped) nonnegative numbers (IEEE sqrt: one rounding)."""
    lo = _down(np.sqrt(np.maximum(x.lo, 0.0)))
    return Interval.hull(lo, np.maximum(_up(np.sqrt(np.maximum(x.hi, 0.0))), lo))


def _exp_up(x: np.ndarray) -> np.ndarray:
    """An upper bound of ``exp`` of every exact value ``<= x`` (``exp`` within 2 ulps)."""
    return np.exp(np.asarray(x, dtype=np.float64)) * (1.0 + 8 * _U)


def _minus(a: Any, b: Any) -> np.ndarray:
    """A lower bound of the exact ``a - b`` for floats ``a`` (a lower bound) and ``b`` (an upper
    bound), infinities allowed."""
    with np.errstate(invalid="ignore"):
        return np.nextafter(np.asarray(a, dtype=np.float64) - b, -np.inf)


def _iv(a: Interval, idx: Any) -> Interval:
    return Interval(a.mid[idx], a.rad[idx])


def _isum(parts: list[Interval]) -> Interval:
    """The sum of intervals (each addition rounded outward)."""
    out = parts[0]
    for p in parts[1:]:
        out = out + p
    return out


def _cat(parts: list[Interval], axis: int) -> Interval:
    return Interval(
        np.concatenate([p.mid for p in parts], axis), np.concatenate([p.rad for p in parts], axis)
    )


def _ldl_positive(a: Interval) -> bool:
    """Whether every symmetric matrix of ``a`` (n, n) is positive definite: every pivot of the
    interval ``LDL^T`` factorisation is positive."""
    n = a.shape[0]
    low: dict[tuple[int, int], Interval] = {}
    piv: list[Interval] = []
    for k in range(n):
        d = _iv(a, (k, k))
        for j in range(k):
            d = d - low[k, j] * low[k, j] * piv[j]
        if not float(d.lo) > 0.0:
            return False
        piv.append(d)
        for i in range(k + 1, n):
            t = _iv(a, (i, k))
            for j in range(k):
                t = t - low[i, j] * low[k, j] * piv[j]
            low[i, k] = t / d
    return True


@functools.lru_cache(maxsize=16)
def _gains(design: LinearDesign) -> np.ndarray:
    """``kappa`` (N, 4) with ``|e_c| <= kappa_c ||e||_{P_j}`` proven (module docstring (R3))."""
    out = np.empty((design.n_links, 4))
    for j, p in enumerate(np.asarray(design.P)):
        q = np.linalg.inv(p)
        for c in range(4):
            kap = float(np.sqrt(max(q[c, c], 0.0))) * (1.0 + 1e-9) + 1e-300
            for _ in range(8):
                rank1 = np.zeros((4, 4))
                rank1[c, c] = 1.0
                inv2 = Interval.exact(1.0) / (Interval.exact(kap) * Interval.exact(kap))
                if _ldl_positive(Interval.exact(p) - Interval.exact(rank1) * inv2):
                    break
                kap *= 1.01
            else:
                raise ValueError(f"checker: cannot bound component {c} of link {j} by its P-norm")
            out[j, c] = kap
    return out


def _p_norm_up(design: LinearDesign, r: np.ndarray) -> np.ndarray:
    """Upper bounds of ``||r_j||_{P_j}`` for elementwise bounds ``r`` (..., N, 4) >= 0."""
    absp = np.abs(np.asarray(design.P))
    return _up(np.sqrt(_up(np.einsum("...ja,jab,...jb->...j", r, absp, r))))


def _rollout(
    design: LinearDesign, start: np.ndarray, v: np.ndarray | None, dt: float, s: int, periods: int
) -> tuple[np.ndarray, np.ndarray]:
    """The float rollout ``X`` (periods S + 1, B, N, 4) from ``start`` (B, N, 4) under ``v``
    (periods, N) or no input, and ``err`` (periods S + 1, B, N): bounds of its error in each
    link's P-norm ((R3); period ends by the recursion, sub-samples from each period's start)."""
    taus = dt * np.arange(1, s + 1) / s
    phi_p, gam_p = design.discretize(dt)
    phi_s, gam_s = design.discretize(taus)

    def local(phi: np.ndarray, gam: np.ndarray, y: np.ndarray, vk: np.ndarray) -> np.ndarray:
        """||fl(phi y + gam v) - (Phi y + Gamma v)||_P: the rounding (gamma_8 times the
        magnitudes, elementwise) and the trusted expm error (EXPM_TOLERANCE in the P-norm)."""
        mag = np.einsum("...ab,...b->...a", np.abs(phi), np.abs(y))
        vmag = np.abs(gam) * np.abs(vk)[..., None]
        rounding = _p_norm_up(design, _up(_GAMMA8 * (mag + vmag)))
        expm = EXPM_TOLERANCE * (_p_norm_up(design, np.abs(y)) + _p_norm_up(design, vmag))
        return _up(rounding + expm)

    b, n = start.shape[0], design.n_links
    vs = np.zeros((periods, n)) if v is None else np.asarray(v, dtype=np.float64)[:periods]
    ys = np.empty((periods, b, n, 4))
    y = np.asarray(start, dtype=np.float64)
    for k in range(periods):
        ys[k] = y
        y = np.einsum("jab,...jb->...ja", phi_p, y) + gam_p * vs[k][..., None]
    # the error at each period start: the sum of the local errors before it (a running sum of
    # at most `periods` nonnegative terms, rounded up by gamma_periods)
    steps = local(phi_p, gam_p, ys, np.broadcast_to(vs[:, None, :], (periods, b, n)))
    es = np.concatenate([np.zeros((1, b, n)), np.cumsum(steps, axis=0)[:-1]])
    es = _up(es * (1.0 + 2.0 * (periods + 8) * _U))
    vk = np.broadcast_to(vs[:, None, None, :], (periods, s, b, n))
    sub = np.einsum("ijab,kxjb->kixja", phi_s, ys) + gam_s[None, :, None] * vk[..., None]
    loc = local(phi_s[None, :, None], gam_s[None, :, None], ys[:, None], vk)
    out = np.concatenate([np.asarray(start)[None], sub.reshape(periods * s, b, n, 4)])
    err = np.concatenate([np.zeros((1, b, n)), _up(es[:, None] + loc).reshape(-1, b, n)])
    return out, err


def _window_growth(design: LinearDesign, r: float) -> np.ndarray:
    """(B2): ``E_j >= expm(|Acl_j| r) - I`` elementwise, (N, 4, 4): the exponential series of a
    nonnegative matrix, rounded up, after scaling to norm <= 1/2 and doubling back
    (``E(2B) = 2 E(B) + E(B)^2``)."""
    out = []
    for a in np.abs(np.asarray(design.closed_loop_matrices)) * r:
        beta = float(_up(np.max(np.sum(a, axis=1))))
        halvings = max(0, int(np.ceil(np.log2(max(beta, 1e-300) / 0.5))))
        b = a / 2.0**halvings  # exact
        beta = beta / 2.0**halvings
        term, total = np.eye(4), np.zeros((4, 4))
        for k in range(1, 25):
            term = _up(term @ b / k)
            total = _up(total + term)
        tail = beta**25 / 1.5511210043330986e25 / (1.0 - beta)  # sum_{k>=25} beta^k / k!
        e = _up(total + _up(tail))
        for _ in range(halvings):
            e = _up(2.0 * e + _up(e @ e))
        out.append(e)
    return np.stack(out)


class _Nominal:
    """The checked nominal of one ball at ``samples`` sub-samples per period, up to period
    ``periods``: ``q``, ``dq``, ``ddq``, ``dddq`` as intervals (M, N), the float blocks and the
    clearance lower bounds with their directions."""

    def __init__(self, ctx: CheckContext, ball: CertifiedBall, samples: int, periods: int) -> None:
        design, n = ctx.design, ctx.scenario.n_links
        start = np.asarray(ball.xi0).reshape(4, n).T[None]  # (1, N, 4)
        x, err = _rollout(design, start, ball.v, ball.dt, samples, periods)
        self.blocks = x[:, 0]  # (M, N, 4)
        self.rad = _up(err[:, 0, :, None] * _gains(design)[None])  # (M, N, 4)
        self.v = np.asarray(ball.v)
        self.samples = samples
        self.h = ball.dt / samples
        self.times = ball.dt * np.arange(self.blocks.shape[0]) / samples
        self.xi = [Interval(self.blocks[..., c], self.rad[..., c]) for c in range(4)]
        self.clear, self.nu, self.joints = _clearances(ctx.scenario, self.xi[0])


def _clearances(scenario: Scenario, q: Interval) -> tuple[np.ndarray, Interval, Interval]:
    """Per sub-sample, link and obstacle: a lower bound of the link capsule's clearance (m,
    (M, N, O)), the unit directions ``nu`` used (interval (M, N, O, 2)) and the joints (interval
    (M, N + 1, 2)). ``dist(segment, O) >= min(nu . a, nu . b) - max_c nu . c - radius`` for any
    unit ``nu`` (support function); ``nu`` points from the closest pair's obstacle point to its
    link point (float; any choice is sound)."""
    lengths = Interval.exact(np.asarray(scenario.arm.link_lengths, dtype=np.float64))
    phi = q.cumsum(-1)
    zero = Interval.exact(np.zeros((*q.shape[:-1], 1)))
    jx = _cat([zero, (lengths * phi.cos()).cumsum(-1)], -1)
    jy = _cat([zero, (lengths * phi.sin()).cumsum(-1)], -1)
    joints = Interval(np.stack([jx.mid, jy.mid], -1), np.stack([jx.rad, jy.rad], -1))
    m, n = q.shape
    obstacles = scenario.obstacles
    clear = np.full((m, n, max(1, len(obstacles))), np.inf)
    nus = np.zeros((m, n, max(1, len(obstacles)), 2))
    nurad = np.zeros_like(nus)
    a, b = joints.mid[:, :-1], joints.mid[:, 1:]  # (M, N, 2) float link endpoints
    half = np.asarray(scenario.link_half_widths, dtype=np.float64)
    for o, ob in enumerate(obstacles):
        core, radius = _core(ob)
        d = _direction(a, b, core)
        norm = _isqrt(Interval.exact(d[..., 0] ** 2) + Interval.exact(d[..., 1] ** 2))
        nu = [Interval.exact(d[..., i]) / norm for i in range(2)]
        ends = [_dot(nu, _iv(joints, (slice(None), slice(k, k + n)))) for k in (0, 1)]
        support = np.max(np.stack([_dot(nu, Interval.exact(c)).hi for c in core]), axis=0)
        sep = Interval(np.minimum(ends[0].lo, ends[1].lo)) - Interval(support)
        clear[..., o] = (sep - Interval.exact(radius) - Interval.exact(half)).lo
        nus[..., o, :] = np.stack([nu[0].mid, nu[1].mid], -1)
        nurad[..., o, :] = np.stack([nu[0].rad, nu[1].rad], -1)
    return clear, Interval(nus, nurad), joints


def _dot(nu: list[Interval], p: Interval) -> Interval:
    """``nu . p`` for ``nu`` two intervals (...) and ``p`` an interval (..., 2)."""
    return nu[0] * _iv(p, (..., 0)) + nu[1] * _iv(p, (..., 1))


def _core(ob: Obstacle) -> tuple[list[np.ndarray], float]:
    """The obstacle as its convex core's vertices and its radius (``O = core + B(radius)``,
    :meth:`~ej_gym.task.geometry.Obstacle.core`: every registered shape, rounded polygons
    included)."""
    verts, radius = ob.core()
    return [np.asarray(v, dtype=np.float64) for v in np.asarray(verts)], float(radius)


def _goal_region(scenario: Scenario) -> JointBoxGoal | DiskRegion | PolygonRegion:
    """The Goal as the set the rows are written for: a joint box, or a workspace Goal's disk or
    convex polygon (:meth:`~ej_gym.task.geometry.WorkspaceGoal.region`).

    Raises:
        ValueError: a joint-space Goal other than a joint box.
    """
    goal = scenario.goal
    if isinstance(goal, JointBoxGoal):
        return goal
    if isinstance(goal, WorkspaceGoal):
        return goal.region()
    raise ValueError(f"the checker has no Goal rows for a {type(goal).__name__} Goal")


def _closest(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The point of segment ``ab`` closest to ``p`` (float, broadcast (..., 2))."""
    u = b - a
    l2 = np.sum(u * u, -1)
    t = np.clip(np.sum((p - a) * u, -1) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
    return a + t[..., None] * u


def _direction(a: np.ndarray, b: np.ndarray, core: list[np.ndarray]) -> np.ndarray:
    """From the core's point to the link's point of their closest pair (float; (1, 0) where
    they meet): the shortest of the endpoint-to-edge and vertex-to-link pairs."""
    edges = (
        [(core[0], core[0])]
        if len(core) == 1
        else list(zip(core, core[1:] + core[:1], strict=True))
    )
    best = np.full(a.shape, np.inf)
    best_d2 = np.full(a.shape[:-1], np.inf)
    diffs = [x - _closest(x, c, d) for c, d in edges[: 1 if len(core) == 2 else None]
             for x in (a, b)]  # fmt: skip
    diffs += [_closest(c, a, b) - c for c in core]
    for diff in diffs:
        d2 = np.sum(diff * diff, -1)
        take = d2 < best_d2
        best, best_d2 = np.where(take[..., None], diff, best), np.where(take, d2, best_d2)
    return np.where((best_d2 > 0.0)[..., None], best, np.array([1.0, 0.0]))


class CheckContext:
    """What the checker shares between the sets and balls of one controller: the scenario, the
    design, and caches (the transition bounds of a design, each ball's checked nominal).

    Args:
        scenario: the task the sets claim.
        design: the linear design of the balls.
    """

    def __init__(self, scenario: Scenario, design: LinearDesign) -> None:
        self.scenario = scenario
        self.design = design
        self._nominals: dict[tuple[int, int], _Nominal] = {}
        self._certificates: dict[tuple[int, bool], Certificate] = {}
        self._transitions: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def periods(self, ball: CertifiedBall) -> int:
        """The last admissible arrival period of ``ball``: its signal's length, at most
        ``max_steps``."""
        return min(int(ball.v.shape[0]), self.scenario.max_steps)

    def nominal(self, ball: CertifiedBall, samples: int) -> _Nominal:
        """The checked nominal of ``ball`` up to its last admissible period (cached)."""
        key = (id(ball), samples)
        if key not in self._nominals:
            self._nominals = {k: v for k, v in self._nominals.items() if k[0] == id(ball)}
            self._nominals[key] = _Nominal(self, ball, samples, self.periods(ball))
        return self._nominals[key]

    def transitions(self, samples: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """``Phi(t_m)`` as float (M, N, 4, 4) and its entries' error bounds, ``m < count``
        (rollouts of the unit vectors; kept for the longest count asked)."""
        have = self._transitions.get(samples)
        if have is None or have[0].shape[0] < count:
            n, dt = self.scenario.n_links, self.scenario.control_period
            eye = np.broadcast_to(np.eye(4)[:, None, :], (4, n, 4))  # column c of every link
            periods = -(-max(count - 1, 1) // samples)
            x, err = _rollout(self.design, eye, None, dt, samples, periods)
            rad = _up(err[..., None] * _gains(self.design)[None, None])  # (M, cols, N, rows)
            have = (x.transpose(0, 2, 3, 1), rad.transpose(0, 2, 3, 1))
            self._transitions[samples] = have
        return have[0][:count], have[1][:count]

    def certificate(self, ball: CertifiedBall, s: CertifiedSet) -> Certificate:
        """The prover's certificate of ``ball`` (for kinds without rows of their own)."""
        from ej_gym.certificates.rollout import certify_rollout
        from ej_gym.certificates.sets import InitSliceBox, PerLinkBall, RobustInitBox
        from ej_gym.model.uncertainty import ModelUncertainty

        key = (id(ball), isinstance(s, RobustInitBox))
        if key not in self._certificates:
            sub = s.proof.samples_per_period or DEFAULT_SAMPLES
            if isinstance(s, RobustInitBox):
                claim = s.assumptions()
                unc = claim["uncertainty"]
                cert = certify_rollout(
                    self.scenario, ball.x0, ball.v, design=self.design, robust=True,
                    uncertainty=None if unc is None else ModelUncertainty(
                        unc, self.scenario.n_links),
                    torque_limits=claim["torque_limits"], samples_per_period=sub,
                )  # fmt: skip
            else:
                cert = certify_rollout(
                    self.scenario, ball.x0, ball.v, design=self.design, robust=False,
                    per_link=ball.first(PerLinkBall) is not None,
                    box=any(isinstance(b, InitSliceBox) and not isinstance(b, RobustInitBox)
                            for b in ball.sets),
                    samples_per_period=sub,
                )  # fmt: skip
            self._certificates[key] = cert
        return self._certificates[key]


def check_ball(ball: CertifiedBall, context: CheckContext) -> str | None:
    """Why some set of ``ball`` is not proven (naming the set), or None when all are."""
    for k, s in enumerate(ball.sets):
        try:
            why = s.check(ball, context)
        except ValueError as exc:
            why = f"cannot be checked ({exc})"
        if why is not None:
            return f"set {k} ({s.kind}): {why}"
    return None


def _lever(scenario: Scenario, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A[k, j] >= R_jk g_j`` (0 for j > k) and ``Lambda_k >= ||A[k]||_2``, upper bounds."""
    lengths = np.asarray(scenario.arm.link_lengths, dtype=np.float64)
    n = lengths.shape[0]
    reach = np.array([[_up(lengths[j : k + 1].sum()) if j <= k else 0.0 for j in range(n)]
                      for k in range(n)])  # fmt: skip
    a = _up(reach * gains[None, :])
    return a, _up(np.sqrt(_up(np.sum(a * a, axis=1))))


def _goal_margin(scenario: Scenario, q: Interval, joints: Interval, eps: float) -> Interval:
    """Lower bounds (via ``.lo``) of the Goal margin minus ``eps`` at the poses (I6): the
    end-effector's signed distance to a disk's or polygon's boundary, or per joint (M, N) the
    joint box's."""
    goal = _goal_region(scenario)
    if isinstance(goal, JointBoxGoal):
        low = q - Interval.exact(goal.q_low)
        high = Interval.exact(goal.q_high) - q
        return Interval(np.minimum(low.lo, high.lo)) - Interval.exact(eps)
    tip = _iv(joints, (..., -1, slice(None)))
    if isinstance(goal, DiskRegion):
        dx, dy = (_iv(tip, (..., i)) - Interval.exact(goal.center[i]) for i in range(2))
        dist = _isqrt(dx.square() + dy.square())
        return Interval.exact(goal.radius) - dist - Interval.exact(eps)
    nu, beta = _polygon_edges(np.asarray(goal.vertices, dtype=np.float64))
    dists = [beta[e] - _dot(nu[e], tip) for e in range(len(nu))]
    return Interval(np.min(np.stack([d.lo for d in dists]), axis=0)) - Interval.exact(eps)


def _polygon_edges(verts: np.ndarray) -> tuple[list[list[Interval]], list[Interval]]:
    """Unit outward normals and offsets (intervals) of a CCW convex polygon's edge lines."""
    nus, betas = [], []
    for i in range(verts.shape[0]):
        a, b = verts[i], verts[(i + 1) % verts.shape[0]]
        dx = Interval.exact(b[0]) - Interval.exact(a[0])
        dy = Interval.exact(b[1]) - Interval.exact(a[1])
        norm = _isqrt(dx.square() + dy.square())
        nu = [dy / norm, -dx / norm]
        nus.append(nu)
        betas.append(nu[0] * Interval.exact(a[0]) + nu[1] * Interval.exact(a[1]))
    return nus, betas


def _fail(rows_ok: np.ndarray) -> int:
    """The first index where ``rows_ok`` (M,) is False, or M."""
    bad = np.flatnonzero(~rows_ok)
    return int(bad[0]) if bad.size else int(rows_ok.shape[0])


def _arrivals(s: CertifiedSet, ctx: CheckContext, ball: CertifiedBall) -> list[int] | str:
    """The arrival periods to try: the stored one (checked to be admissible), or all."""
    last = ctx.periods(ball)
    k = s.proof.arrival
    if k is None:
        return list(range(1, last + 1))
    if not 1 <= k <= last:
        return f"stored arrival period {k} is not admissible (1 .. {last})"
    return [k]


def _quiet(func: Any) -> Any:
    """Run ``func`` without numpy's overflow warnings: a non-finite bound fails its comparison."""

    @functools.wraps(func)
    def wrapped(*args: Any) -> Any:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            return func(*args)

    return wrapped


@_quiet
def check_quadratic(s: QuadraticSet, ball: CertifiedBall, ctx: CheckContext) -> str | None:
    """(I1)-(I6) for the single ball (``combine = "sum"``) or the per-link set (``"each"``) at
    the stored radii: the start, every sub-sample interval before the arrival and the Goal."""
    if s.is_empty:
        return None
    arrivals = _arrivals(s, ctx, ball)
    if isinstance(arrivals, str):
        return arrivals
    sub = s.proof.samples_per_period or DEFAULT_SAMPLES
    eps = float(s.proof.epsilon or 0.0)
    nom = ctx.nominal(ball, sub)
    design, sc = ctx.design, ctx.scenario
    gains = np.asarray(design.joint_deviation_gain, dtype=np.float64)
    a, lam = _lever(sc, gains)
    radii = np.asarray(s.radii, dtype=np.float64)
    load = _up(lam * radii[0]) if s.combine == "sum" else _up(a @ radii)  # (N,) at t = 0
    # (I5): ||y_j||_P of y = xi' = (dq, ddq, dddq, K xi + v) on each interval, y exact in y_iv
    m_int = nom.blocks.shape[0] - 1
    per = np.arange(m_int) // sub
    kxi = _isum([nom.xi[c][:m_int] * Interval.exact(np.asarray(design.K)[:, c]) for c in range(4)])
    w = kxi + Interval.exact(nom.v[per])
    y = [nom.xi[1][:m_int], nom.xi[2][:m_int], nom.xi[3][:m_int], w]
    quad = _isum([y[i] * y[k] * Interval.exact(np.asarray(design.P)[:, i, k])
                  for i in range(4) for k in range(4)])  # fmt: skip
    ynorm = _up(np.sqrt(np.maximum(quad.hi, 0.0)))  # (M - 1, N)
    motion = _up(0.5 * nom.h * ynorm @ a.T)  # (h/2) sum_j R_jk g_j ||y_j||
    clear = np.min(nom.clear, axis=2)  # (M, N)
    c_low = _minus(_minus(np.minimum(clear[:-1], clear[1:]), motion), eps)
    decay = _exp_up(-_down(float(design.alpha) * nom.times))  # >= exp(-alpha t), exact t
    room0 = _minus(clear[0], eps)
    if not np.all(load < room0):
        k = int(np.argmin(room0 - load))
        return f"{s.describe()}: the start row of link {k + 1} fails (I4)"
    need = _up(load[None] * decay[:-1, None])  # (M - 1, N)
    ok_int = np.all(need < c_low, axis=1)
    first_bad = _fail(ok_int)
    margin = _goal_margin(sc, nom.xi[0], nom.joints, eps).lo  # (M,) or (M, N)
    tried = [k for k in arrivals if k * sub <= first_bad]
    for k in tried:
        m = k * sub
        if isinstance(sc.goal, JointBoxGoal):
            need = _up(gains * (radii if s.combine == "each" else radii[0]) * decay[m])
            if np.all(need < margin[m]):
                return None
        elif _up(load[-1] * decay[m]) < margin[m]:
            return None
    if not tried:
        link = int(np.argmax(need[first_bad] - c_low[first_bad]))
        return (
            f"{s.describe()}: the obstacle row of link {link + 1} on the interval from "
            f"t = {nom.times[first_bad]:.4g} s fails (I5) before the arrival"
        )
    when = f"period {tried[0]}" if len(tried) == 1 else f"any of {len(tried)} periods"
    return f"{s.describe()}: the Goal row fails at the arrival ({when}) (I6)"


@_quiet
def check_box(s: InitSliceBox, ball: CertifiedBall, ctx: CheckContext) -> str | None:
    """(B1)-(B6) for the Init-slice box at the stored half-widths: every (sub-sample, link,
    obstacle) obligation up to the arrival, discharged by the norm row or by the two
    directional rows, and the Goal rows at the arrival."""
    if s.is_empty:
        return None
    arrivals = _arrivals(s, ctx, ball)
    if isinstance(arrivals, str):
        return arrivals
    sc, design = ctx.scenario, ctx.design
    n = sc.n_links
    sub = s.proof.samples_per_period or DEFAULT_SAMPLES
    eps = float(s.proof.epsilon or 0.0)
    dims = s.dims
    if dims not in (n, 2 * n):
        return f"a box of {dims} half-widths does not fit {n} links"
    half = np.asarray(s.half_widths, dtype=np.float64)
    hw, kw = half[:n], (half[n:] if dims == 2 * n else np.zeros(n))
    nom = ctx.nominal(ball, sub)
    count = nom.blocks.shape[0]
    h = nom.h
    phi, phi_rad = ctx.transitions(sub, count)  # (M, N, 4, 4)
    absphi = _up(np.abs(phi) + phi_rad)
    # the offset of a box state off its slice: z = -xi0 in the coordinates Init fixes
    off = dims // n
    z = -nom.blocks[0].copy()
    z[:, :off] = 0.0
    zt, zt_err = _rollout(design, z[None], None, ball.dt, sub, -(-(count - 1) // sub))
    pz = _up(np.abs(zt[:count, 0]) + zt_err[:count, 0, :, None] * _gains(design)[None])
    tol = np.concatenate([np.zeros(off), np.asarray(s.off_slice)[off - 1 :]])  # (4,)
    ehalf = _window_growth(design, 0.5 * h)  # (N, 4, 4)
    # (B1) exact tube and (B2) its window bound: |Phi_1c| and |Phi_1c| + sum_i E_1i |Phi_ic|
    win = _up(absphi[:, :, 0, :] + np.einsum("ji,mjic->mjc", ehalf[:, 0, :], absphi))
    exact_fix = _up(pz[..., 0] + absphi[:, :, 0, :] @ tol)
    fbar = _up(pz[..., 0] + np.einsum("ja,mja->mj", ehalf[:, 0, :], pz) + win @ tol)
    # (B3) the nominal's own motion on the window of each sub-sample
    mag = [_up(np.abs(nom.blocks[..., c]) + nom.rad[..., c]) for c in range(4)]
    idx = np.arange(count)
    sides = []
    for vrow in (nom.v[np.minimum(idx // sub, nom.v.shape[0] - 1)],
                 nom.v[np.maximum((idx - 1) // sub, 0)]):  # fmt: skip
        wk = _isum([Interval(nom.blocks[..., c], nom.rad[..., c]) * Interval.exact(
            np.asarray(design.K)[:, c]) for c in range(4)]) + Interval.exact(vrow)  # fmt: skip
        ymag = np.stack([mag[1], mag[2], mag[3], wk.mag], -1)
        sides.append(_up(np.einsum("ja,mja->mj", ehalf[:, 1, :], ymag)))
    accel = _up(mag[2] + np.maximum(sides[0], sides[1]))
    d0 = _up(0.5 * h * mag[1] + 0.125 * h * h * accel + fbar)
    d = _up(d0 + win[..., 0] * hw + win[..., 1] * kw)  # (M, N): |angle - q_j(t_m)| on the window
    ok = _obstacle_rows(sc, nom, d, nom.xi[1], eps)  # (M,)
    first_bad = _fail(ok)
    a_goal = _up(absphi[:, :, 0, 0] * hw + absphi[:, :, 0, 1] * kw + exact_fix)  # (M, N)
    tried = [k for k in arrivals if k * sub < first_bad]
    if tried and np.any(_goal_rows_hold(sc, nom, a_goal, np.array(tried) * sub, eps)):
        return None
    if not tried:
        return (
            f"{s.describe()}: an obstacle row at t = {nom.times[first_bad]:.4g} s fails (B5) "
            "before the arrival"
        )
    when = f"period {tried[0]}" if len(tried) == 1 else f"any of {len(tried)} periods"
    return f"{s.describe()}: a Goal row fails at the arrival ({when}) (B6)"


def _obstacle_rows(
    sc: Scenario, nom: _Nominal, d: np.ndarray, dq: Interval, eps: float
) -> np.ndarray:
    """(B4)-(B5): per sub-sample, whether every (link, obstacle) obligation holds for angle
    deviations ``|D_j| <= d_j`` (M, N) from the pose ``q(t_m)``: the norm row
    ``clearance - eps > sum_j R_jk d_j + sum_i l_i Phi_i^2 / 2``, else both directional rows."""
    m_all, n = d.shape
    ok = np.ones(m_all, dtype=bool)
    if not sc.obstacles:
        return ok
    lengths = np.asarray(sc.arm.link_lengths, dtype=np.float64)
    big_phi = _up(np.cumsum(d, axis=1))  # Phi_i = sum_{j <= i} d_j
    reach, _ = _lever(sc, np.ones(n))  # R[k, j] >= the path length from joint j to link k's end
    loose = _up(d @ reach.T + np.cumsum(0.5 * lengths * big_phi**2, axis=1))
    pending = nom.clear[:, :, : len(sc.obstacles)] <= _up(loose + eps)[..., None]  # (M, N, O)
    for o in range(len(sc.obstacles)):
        ms, ks = np.nonzero(pending[:, :, o])
        if ms.size:
            good = _directional(sc, nom, d, big_phi, dq, ms, ks, o, eps)
            ok[ms[~good]] = False
    return ok


def _directional(
    sc: Scenario, nom: _Nominal, d: np.ndarray, big_phi: np.ndarray, dq: Interval,
    ms: np.ndarray, ks: np.ndarray, o: int, eps: float,
) -> np.ndarray:  # fmt: skip
    """The two directional rows (B5) of obstacle ``o`` for each (sub-sample, link) pair
    ``(ms, ks)`` (T,): ``sum_j c_j d_j + sum_i W_i Phi_i^2 < G``; bool (T,)."""
    n = sc.n_links
    core, radius = _core(sc.obstacles[o])
    nu = [_iv(nom.nu, (ms, ks, o, i)) for i in range(2)]  # (T,)
    support = np.max(np.stack([_dot(nu, Interval.exact(c)).hi for c in core]), axis=0)
    half = np.asarray(sc.link_half_widths, dtype=np.float64)[ks]
    b = Interval(support) + Interval.exact(radius) + Interval.exact(half)
    lengths = np.asarray(sc.arm.link_lengths, dtype=np.float64)
    joints = _iv(nom.joints, (ms,))  # (T, N + 1, 2)
    upto = np.arange(n)[None, :] <= ks[:, None]  # (T, N): j <= k
    phi = _iv(nom.xi[0], (ms,)).cumsum(-1)
    cos, sin = phi.cos(), phi.sin()
    col = [Interval(x.mid[:, None], x.rad[:, None]) for x in nu]  # (T, 1)
    along = col[0] * cos + col[1] * sin  # nu . u_i
    across = col[1] * cos - col[0] * sin  # nu . u_perp_i, u_perp = (-sin, cos)
    third = np.minimum(_up(big_phi[ms] / 6.0), 0.5)
    bracket = _up(0.5 * np.maximum(along.hi, 0.0) + third * across.mag)  # (T, N)
    dqm = _iv(dq, (ms,))
    ok = np.ones(ms.shape[0], dtype=bool)
    rows = np.arange(ms.shape[0])
    for e in (0, 1):
        p = _iv(joints, (rows, ks + e))  # (T, 2)
        lever = Interval(p.mid[:, None], p.rad[:, None]) - _iv(joints, (slice(None), slice(0, n)))
        cs = col[1] * _iv(lever, (..., 0)) - col[0] * _iv(lever, (..., 1))  # nu . rot90(p - J_j)
        prod = cs * dqm
        low_abs = np.where(upto, np.maximum(np.abs(prod.mid) - prod.rad, 0.0), 0.0)
        signed = Interval(np.where(upto, prod.mid, 0.0), np.where(upto, prod.rad, 0.0)).sum(-1)
        refund = Interval(_down(np.sum(low_abs, -1))) - Interval(signed.mag)
        g = _dot(nu, p) - b - Interval.exact(eps) + Interval.exact(0.5 * nom.h) * refund
        s_len = np.where(e == 1, lengths[ks], 0.0)
        lev = np.where(np.arange(n)[None] < ks[:, None], lengths[None], 0.0)
        lev[rows, ks] = s_len
        value = _up(
            np.sum(np.where(upto, cs.mag * d[ms], 0.0), -1)
            + np.sum(lev * bracket * big_phi[ms] ** 2, -1)
        )
        ok &= value < g.lo
    return ok


def _goal_rows_hold(sc: Scenario, nom: _Nominal, a: np.ndarray, ms: np.ndarray, eps: float):
    """(B6) at the sub-samples ``ms`` (C,) with the exact tube ``|Delta q_j| <= a_j`` (M, N);
    bool (C,)."""
    goal = _goal_region(sc)
    if isinstance(goal, JointBoxGoal):
        margin = _goal_margin(sc, nom.xi[0], nom.joints, eps).lo[ms]
        return np.all(a[ms] < margin, axis=1)
    n = sc.n_links
    lengths = np.asarray(sc.arm.link_lengths, dtype=np.float64)
    joints = _iv(nom.joints, (ms,))  # (C, N + 1, 2)
    tip = _iv(joints, (slice(None), n))  # (C, 2)
    lever = Interval(tip.mid[:, None], tip.rad[:, None]) - _iv(joints, (slice(None), slice(0, n)))
    quad = _up(np.sum(0.5 * lengths * _up(np.cumsum(a[ms], axis=1)) ** 2, axis=1))  # (C,)
    if isinstance(goal, DiskRegion):
        # the regular 64-gon of radius r' = r (1 - 1e-12) about the centre lies in the disk: edge
        # e has the exact unit normal at angle 2 pi (e + 1/2) / 64 and offset r' cos(pi / 64)
        frac = (np.arange(_DISK_EDGES) + 0.5) / _DISK_EDGES  # exact
        ang = (Interval.exact(2.0 * np.pi) * Interval.exact(frac)).widen(4.0 * np.pi * _U)
        nu = [ang.cos(), ang.sin()]  # (E,): fl(2 pi) is within 2 pi u of 2 pi
        inner = Interval.exact(goal.radius * (1.0 - 1e-12)) * Interval.exact(np.cos(np.pi / 64))
        inner = inner.widen(4.0 * _U * goal.radius)  # cos(fl(pi / 64)) within 3 u
        beta = inner + nu[0] * Interval.exact(goal.center[0]) + nu[1] * Interval.exact(
            goal.center[1])  # fmt: skip
    else:
        nus, betas = _polygon_edges(np.asarray(goal.vertices, dtype=np.float64))
        nu = [_cat([Interval(x[i].mid[None], x[i].rad[None]) for x in nus], 0) for i in (0, 1)]
        beta = _cat([Interval(b.mid[None], b.rad[None]) for b in betas], 0)
    ne = [Interval(x.mid[None, :, None], x.rad[None, :, None]) for x in nu]  # (1, E, 1)
    lx = Interval(lever.mid[:, None, :, 0], lever.rad[:, None, :, 0])  # (C, 1, N)
    ly = Interval(lever.mid[:, None, :, 1], lever.rad[:, None, :, 1])
    cs = ne[1] * lx - ne[0] * ly  # (C, E, N)
    value = _up(np.sum(cs.mag * a[ms][:, None, :], -1) + quad[:, None])  # (C, E)
    tip_e = [Interval(tip.mid[:, None, i], tip.rad[:, None, i]) for i in (0, 1)]
    nu_e = [Interval(x.mid[None], x.rad[None]) for x in nu]
    room = Interval(beta.mid[None], beta.rad[None]) - _dot(nu_e, _pair(tip_e)) - Interval.exact(eps)
    return np.all(value < room.lo, axis=1)


def _pair(xy: list[Interval]) -> Interval:
    """Two intervals of one shape as one interval (..., 2)."""
    return Interval(np.stack([xy[0].mid, xy[1].mid], -1), np.stack([xy[0].rad, xy[1].rad], -1))
