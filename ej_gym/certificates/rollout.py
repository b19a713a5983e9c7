"""Certificates of single rollouts: the radius ``delta`` of the ball of initial states that the same
input signal ``v(t)`` provably steers to the Goal without collision
(docs/theory.md#rollout-certificate).

Setting. A nominal rollout starts at ``x0`` (linear coordinates ``xi0 = xi(x0)``) and applies the
piecewise-constant signal ``v`` (one row per control period ``dt``) through the exact feedback
linearization and the linear feedback ``w = K xi + v`` of a verified
:class:`~ej_gym.model.linear.LinearDesign`. Every claim below is about the arm *model* (the plant
equals the controller's model, no torque saturation); under model mismatch nothing is claimed.

The proof, inequality by inequality (``e = xi' - xi`` for a second rollout ``xi'`` from
``xi0'`` under the same ``v``; per link ``i`` the block ``e_i`` obeys ``e_i' = Acl_i e_i``):

(I1) CAF decay. ``(Acl_i^T P_i + P_i Acl_i) <= -2 alpha P_i`` (verified at the design's
     construction) gives ``psi_i(t) <= exp(-alpha t) psi_i(0)`` for every link, where
     ``psi_i = sqrt(e_i^T P_i e_i)``.
(I2) Joint deviation. ``|e_1| <= sqrt((P^-1)_11) sqrt(e^T P e)`` (maximum of a linear function
     on an ellipsoid), so ``|Delta q_i(t)| <= g_i psi_i(t)`` with the design's certified
     ``g_i = joint_deviation_gain[i]``.
(I3) Workspace displacement. A point of link ``k`` moves by at most
     ``sum_{j <= k} R_jk |Delta q_j|`` where ``R_jk = l_j + ... + l_k``: the partial derivative of
     the point's position with respect to ``q_j`` has norm equal to its distance from joint ``j``,
     at most ``R_jk`` in every configuration (triangle inequality), and the mean-value theorem
     along ``q + s Delta q`` sums these. So the perturbed link lies in the nominal link
     (a segment) dilated by that radius.
(I4) Single ball. With ``sum_i psi_i(0)^2 <= delta^2``, Cauchy-Schwarz gives
     ``sum_j R_jk g_j psi_j(t) <= Lambda_k exp(-alpha t) delta`` with
     ``Lambda_k = ||(R_jk g_j)_{j <= k}||_2``. Per-link budgets ``psi_j(0) <= delta_j`` give
     ``sum_j R_jk g_j delta_j exp(-alpha t)`` instead (no Cauchy-Schwarz).
(I5) Clearance. ``c_k(t)``, the exact distance of the nominal link segment to the obstacles minus
     the link's half-width (:mod:`ej_gym.task.geometry`), is computed at sub-samples ``t_m`` spaced
     ``h = dt / samples_per_period``. Between two sub-samples ``a < b`` of one period the nominal
     moves: ``y = xi'`` (time derivative) obeys ``y' = Acl y`` there (``v`` is constant), so by
     (I1) ``||y_j(s)||_{P_j} <= ||y_j(a)||_{P_j}`` and by (I2) ``|q_j(t) - q_j(a)| <= (t - a)
     g_j ||y_j(a)||_{P_j}``, likewise ``|q_j(b) - q_j(t)| <= (b - t) g_j ||y_j(a)||_{P_j}``. Each
     ``t`` is within ``h / 2`` of ``a`` or ``b``, so with (I3)
     ``c_k(t) >= min(c_k(a), c_k(b)) - (h / 2) sum_{j <= k} R_jk g_j ||y_j(a)||_{P_j}`` on
     ``[a, b]``: the claim holds in continuous time, not only at samples. On ``[a, b]`` the
     deviation bound is at most its value at ``a`` (it decreases).
(I6) Goal. Only the ends of control periods ``T' = k dt`` (``1 <= k <= max_steps``) are
     arrival times, where the env checks the Goal (sound: one suffices). For a disk or polygon
     Goal the end-effector's exact signed distance ``m(T')`` to the Goal's boundary must exceed
     its displacement bound (link ``N``'s far end, ``Lambda_N``); for a joint-box Goal each
     joint's margin must exceed ``g_i exp(-alpha T') delta``.

Hence ``delta = max_{T'} min(delta_goal(T'), min_{t <= T'} delta_unsafe(t))`` with
``delta_unsafe`` over the intervals before ``T'`` (and the start point) and ``delta_goal(T')``
from (I6): every initial state with ``psi(xi0, xi0') <= delta`` reaches the Goal at ``T'`` (before
``T_max``) and never collides before. Floating point: every clearance and margin is reduced by
``epsilon`` (default 1e-9 m, many orders above the ~1e-15 m rounding of the closed-form distances
and the ~1e-13 rad error of the computed nominal), and the reported radii are multiplied by
``1 - 1e-8``; the independent checker (:mod:`ej_gym.certificates.checker`) verifies every row
with outward rounding. A certificate whose numbers are not finite is never valid: every
comparison fails closed on NaN, and a ``v`` whose nominal overflows is refused.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.box import certify_box
from ej_gym.certificates.enclosure import off_slice_tolerance
from ej_gym.certificates.sets import InitSliceBox, PerLinkBall, ProofRecord, RadiusBall
from ej_gym.model.linear import LinearDesign
from ej_gym.model.simulate import closed_loop
from ej_gym.task.arrays import evaluate_batch, lever_matrix
from ej_gym.task.scenario import JointBoxGoal, Scenario

__all__ = [
    "Certificate",
    "certify_rollout",
    "lever_matrix",
    "nominal_trajectory",
]

_RADIUS_SHRINK = 1.0 - 1e-8


@dataclasses.dataclass(frozen=True, eq=False)
class Certificate:
    """The certificate of one rollout (see the module docstring for the proof).

    Attributes:
        valid: True when ``delta > 0`` or a box is proven (the nominal itself reaches Goal safely
            with margin).
        delta: certified single-ball radius (psi units), 0 when invalid.
        delta_goal: the Goal term at the chosen arrival time.
        delta_unsafe: the obstacle term (minimum over ``[0, T']``).
        goal_time: the first period end at which the nominal is in the Goal, s (None if never).
        arrival_time: the chosen ``T'``, s (None if invalid), a period end.
        binding: ``"goal"`` or ``"unsafe"`` (which term limits delta), or None.
        binding_time: time where the limiting term binds, s.
        binding_link: 0-based link index when ``binding == "unsafe"``, else -1.
        deltas: per-link radii (when requested and valid), else None.
        design: the design used; ``design_fingerprint`` its fingerprint.
        x0, xi0, v, dt: the rollout.
        times: (M,) sub-sample times, s; nominal_xi: (M, 4N) nominal at those times.
        clearance: (M, N) nominal link clearances at the sub-samples, m; goal_margin: (M,).
        samples_per_period, epsilon: the settings used.
        box: (D,) half-widths of the certified Init-slice box about the start (rad, and rad/s
            for speed entries; :mod:`ej_gym.certificates.box`), or None.
        box_arrival_time: the box's arrival time ``T'``, s (a period end); ``box_binding``:
            ``"goal"``, ``"unsafe"`` or ``"cap"`` (the box reached Init's far faces);
            ``box_binding_time``, ``box_binding_link``: where it binds.
        assumptions: None for a claim about the arm model; for a robust certificate
            (:mod:`ej_gym.certificates.robust_tube`) the model it holds for
            (``{"model", "uncertainty", "torque_limits"}``, as
            :meth:`~ej_gym.certificates.sets.RobustInitBox.assumptions`): then ``box`` is the
            robust box, the only set claimed (``delta`` 0, ``deltas`` None).
        torque_bound: (N,) the largest commanded torque the robust tube allows, N m, or None.
        robust_reason: why a robust box could not be proven (None when it is, or not asked).
        off_slice: (3,) the box's tolerance off the Init slice per derivative order
            (:func:`~ej_gym.certificates.enclosure.off_slice_tolerance`), or None.
    """

    valid: bool
    delta: float
    delta_goal: float
    delta_unsafe: float
    goal_time: float | None
    arrival_time: float | None
    binding: str | None
    binding_time: float | None
    binding_link: int
    deltas: np.ndarray | None
    design: LinearDesign
    design_fingerprint: str
    x0: np.ndarray
    xi0: np.ndarray
    v: np.ndarray
    dt: float
    times: np.ndarray
    nominal_xi: np.ndarray
    clearance: np.ndarray
    goal_margin: np.ndarray
    samples_per_period: int
    epsilon: float
    box: np.ndarray | None = None
    box_arrival_time: float | None = None
    box_binding: str | None = None
    box_binding_time: float | None = None
    box_binding_link: int = -1
    assumptions: dict[str, Any] | None = None
    torque_bound: np.ndarray | None = None
    robust_reason: str | None = None
    off_slice: np.ndarray | None = None

    @property
    def arrival_step(self) -> int | None:
        """The control period whose end is the ball's arrival time (None if none)."""
        return None if self.arrival_time is None else round(self.arrival_time / self.dt)

    @property
    def box_arrival_step(self) -> int | None:
        """The control period whose end is the box's arrival time (None if none)."""
        t = self.box_arrival_time
        return None if t is None else round(t / self.dt)

    def __repr__(self) -> str:
        if not self.valid:
            return f"Certificate(valid=False, goal_time={self.goal_time})"
        parts = [f"valid=True, delta={self.delta:.4g}"]
        if self.binding is not None:
            parts.append(f"binding={self.binding!r} at {self.binding_time:.3g} s")
        if self.deltas is not None:
            parts.append(f"deltas={np.array2string(self.deltas, precision=3)}")
        if self.box is not None:
            parts.append(
                f"box={np.array2string(self.box, precision=3)} ({self.box_binding}, "
                f"arrival {self.box_arrival_time:.3g} s)"
            )
        return f"Certificate({', '.join(parts)})"

    def ball(self) -> CertifiedBall:
        """The certified set as a :class:`CertifiedBall` (raises if the certificate is invalid)."""
        if not self.valid:
            raise ValueError("Certificate.ball: the certificate is not valid (no radius, no box)")
        s, eps = self.samples_per_period, self.epsilon
        if self.assumptions is not None:
            from ej_gym.certificates.sets import RobustInitBox

            rec = ProofRecord(self.box_arrival_step, s, eps)
            box = RobustInitBox(
                self.box, self.assumptions["uncertainty"], self.assumptions["torque_limits"],
                proof=rec, off_slice=self.off_slice,
            )  # fmt: skip
            return CertifiedBall(self.x0, self.xi0, self.v, self.dt, (box,))
        sets: list[Any] = []
        if self.box is not None:
            rec = ProofRecord(self.box_arrival_step, s, eps)
            sets.append(InitSliceBox(self.box, rec, self.off_slice))
        if self.delta > 0:
            rec = ProofRecord(self.arrival_step, s, eps)
            if self.deltas is not None:
                sets.append(PerLinkBall(self.deltas, rec))
            sets.append(RadiusBall(self.delta, rec))
        return CertifiedBall(self.x0, self.xi0, self.v, self.dt, tuple(sets))

    def tube(self, scenario: Scenario, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """The certified workspace tube up to the arrival time, for rendering.

        Returns:
            ``(poses (M, N+1, 2), radii (M, N+1))``: nominal joint positions at every
            ``stride``-th sub-sample and, per joint, the proven bound (I3-I4) on how far any
            certified rollout's joint can be from it, ``Lambda_k exp(-alpha t) delta`` (0 at the
            base). Empty arrays when the certificate is invalid.
        """
        n = scenario.n_links
        if not self.valid:
            return np.zeros((0, n + 1, 2)), np.zeros((0, n + 1))
        if self.arrival_time is None:
            raise ValueError(
                "Certificate.tube: arrival_time is None (a box-only certificate has no ball tube)"
            )
        upto = np.flatnonzero(self.times <= self.arrival_time + 1e-12)[:: max(1, int(stride))]
        poses = scenario.joint_positions(self.nominal_xi[upto, :n])
        g = np.asarray(self.design.joint_deviation_gain)
        lam = np.sqrt(np.sum((scenario.task_arrays.lever * g[None, :]) ** 2, axis=1))
        shrink = np.exp(-self.design.alpha * self.times[upto]) * self.delta
        radii = np.zeros((upto.shape[0], n + 1))
        radii[:, 1:] = shrink[:, None] * lam[None, :]
        return poses, radii

    def summary(self) -> dict[str, Any]:
        """Plain-Python summary (what the CertifyRollouts wrapper puts in ``info``)."""
        return {
            "valid": self.valid,
            "delta": self.delta,
            "delta_goal": self.delta_goal,
            "delta_unsafe": self.delta_unsafe,
            "goal_time": self.goal_time,
            "arrival_time": self.arrival_time,
            "binding": self.binding,
            "binding_time": self.binding_time,
            "binding_link": self.binding_link,
            "deltas": None if self.deltas is None else self.deltas.tolist(),
            "box": None if self.box is None else self.box.tolist(),
            "box_arrival_time": self.box_arrival_time,
            "box_binding": self.box_binding,
            "assumptions": self.assumptions,
            "torque_bound": None if self.torque_bound is None else self.torque_bound.tolist(),
            "robust_reason": self.robust_reason,
            "design_fingerprint": self.design_fingerprint,
            "x0": self.x0.tolist(),
        }


def nominal_trajectory(
    design: LinearDesign, xi0: np.ndarray, v: np.ndarray, dt: float, samples_per_period: int
) -> tuple[np.ndarray, np.ndarray]:
    """Exact nominal ``xi`` at ``t_m = m dt / S`` (``S = samples_per_period``), (T S + 1, 4N), and
    the times."""
    xi = closed_loop(design, dt, samples_per_period).rollout(xi0, v)
    times = dt * np.arange(xi.shape[0]) / samples_per_period
    return xi, times


def _evaluate(scenario: Scenario, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact clearances (M, N) and goal margins (M,) of the nominal at joint angles q (M, N)."""
    t = scenario.task_arrays
    m, n = q.shape
    joints = np.empty((m, n + 1, 2))
    clear = np.empty((m, n))
    coll = np.empty(m, dtype=np.bool_)
    margin = np.empty(m)
    evaluate_batch(
        np.ascontiguousarray(q, dtype=np.float64), t.lengths, t.half_widths, t.table, t.verts,
        t.goal_kind, t.goal_data, t.goal_verts, joints, clear, coll, margin,
    )  # fmt: skip
    return clear, margin


def certify_rollout(
    scenario: Scenario,
    x0: np.ndarray,
    v: np.ndarray,
    *,
    design: LinearDesign | None = None,
    trajectory: np.ndarray | None = None,
    samples_per_period: int = 8,
    per_link: bool = False,
    box: bool = True,
    epsilon: float = 1e-9,
    uncertainty: Any = None,
    torque_limits: Any = None,
    robust: bool | None = None,
) -> Certificate:
    """Certify the rollout from ``x0`` under ``v`` (see the module docstring for every bound).

    Args:
        scenario: the task (arm, obstacles, Goal, ``t_max``, control period).
        x0: (4N,) initial state ``(q, theta, dq, dtheta)``.
        v: (steps, N) input per control period, rad/s^4 (physical units).
        design: the linear design; default the scenario's.
        trajectory: optionally the nominal ``xi`` at the control periods, (steps + 1, 4N), as the
            caller simulated it: it is recomputed here and must agree (never trusted).
        samples_per_period: geometry sub-samples per control period (finer: tighter (I5)).
        per_link: also compute per-link radii ``deltas`` maximising the covered volume (a small
            convex program: maximise ``sum log delta_j`` subject to the (I4)-(I6) constraints at
            the single ball's arrival time).
        box: also prove the largest box of Init-slice states about the start
            (:func:`ej_gym.certificates.box.certify_box`: exact joint tube, workspace bounds at
            the nominal's pose, every (time, link, obstacle) row kept).
        epsilon: safety margin subtracted from every clearance and goal margin, m (rad for a
            joint-box goal).
        uncertainty: a :class:`~ej_gym.model.uncertainty.ModelUncertainty` (default: the
            scenario's): prove the box for every plant within it (the robust tube,
            :mod:`ej_gym.certificates.robust_tube`).
        torque_limits: (N,) N m, or None (default: the scenario's): also prove the commanded
            torque stays within them.
        robust: make the robust certificate (only the robust box is then claimed); default
            (None): when an uncertainty is given or torque limits are (here or by the scenario).

    Returns:
        The :class:`Certificate`; ``valid`` is False (delta 0) when no positive radius is proven.

    Raises:
        ValueError: on malformed inputs, naming the argument (shapes, values that are not
            numbers or not finite, a ``v`` whose nominal rollout overflows, a design of another
            size, a trajectory that disagrees with the recomputed nominal).
    """
    design = scenario.design if design is None else design
    n = scenario.n_links
    dt = scenario.control_period
    if design.n_links != n:
        raise ValueError(f"certify_rollout: design has {design.n_links} links, scenario {n}")
    x0 = _numeric("x0", x0)
    v = _numeric("v", v)
    if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"certify_rollout: x0 must be a finite ({4 * n},) state")
    if v.ndim != 2 or v.shape[1] != n or v.shape[0] < 1 or not np.all(np.isfinite(v)):
        raise ValueError(f"certify_rollout: v must be a finite (steps, {n}) array, got {v.shape}")
    if int(samples_per_period) != samples_per_period or samples_per_period < 1:
        raise ValueError("certify_rollout: samples_per_period must be a positive integer")
    if not (np.isfinite(epsilon) and epsilon >= 0):
        raise ValueError("certify_rollout: epsilon must be >= 0")
    s = int(samples_per_period)
    xi0 = scenario.dynamics.xi(x0)
    with np.errstate(over="ignore", invalid="ignore"):
        xi, times = nominal_trajectory(design, xi0, v, dt, s)
    if not np.all(np.isfinite(xi)) or float(np.max(np.abs(xi))) > _MAX_XI:
        raise ValueError(
            f"certify_rollout: v: the nominal rollout overflows (|v| up to "
            f"{float(np.max(np.abs(v))):.3g} rad/s^4 drives |xi| beyond {_MAX_XI:g}); a signal "
            "that large certifies nothing"
        )
    if trajectory is not None:
        trajectory = np.asarray(trajectory, dtype=np.float64)
        if trajectory.shape != (v.shape[0] + 1, 4 * n):
            raise ValueError(
                f"certify_rollout: trajectory must be ({v.shape[0] + 1}, {4 * n}), "
                f"got {trajectory.shape}"
            )
        scale = max(1.0, float(np.max(np.abs(xi[::s]))))
        if np.max(np.abs(trajectory - xi[::s])) > 1e-6 * scale:
            raise ValueError("certify_rollout: trajectory disagrees with the exact nominal rollout")
    q = xi[:, :n]
    clear, margin = _evaluate(scenario, q)
    alpha = float(design.alpha)
    g = np.asarray(design.joint_deviation_gain, dtype=np.float64)
    R = scenario.task_arrays.lever
    A = R * g[None, :]  # A[k, j] = R_jk g_j
    lam = np.sqrt(np.sum(A**2, axis=1))  # Lambda_k
    h = dt / s

    # (I5): the nominal's motion inside each interval [t_m, t_m+1], m = 0..M-2, with the v of its
    # period; y = xi' = (dq, ddq, dddq, K xi + v) in the flat layout.
    m_int = xi.shape[0] - 1
    period = np.arange(m_int) // s
    w = design.feedback(xi[:-1], v[period])  # (M-1, N)
    y = np.concatenate([xi[:-1, n:], w], axis=1)
    yb = np.ascontiguousarray(y.reshape(-1, 4, n).transpose(2, 0, 1))  # (N, M-1, 4)
    y_norm = np.sqrt(np.maximum(np.sum((yb @ design.P) * yb, axis=2), 0.0)).T  # ||y_j||_{P_j}
    motion = 0.5 * h * (y_norm * g[None, :]) @ R.T  # (M-1, N): sum_j R_jk g_j ||y_j||
    c_low = np.minimum(clear[:-1], clear[1:]) - motion - epsilon
    decay = np.exp(alpha * times)
    du_int = np.min(np.maximum(c_low, 0.0) / lam[None, :], axis=1) * decay[:-1]
    du_start = float(np.min(np.maximum(clear[0] - epsilon, 0.0) / lam))
    # period ends up to max_steps: the only arrival times (the env checks the Goal there)
    index = np.arange(xi.shape[0])
    period_end = (index % s == 0) & (index > 0) & (index // s <= scenario.max_steps)
    # prefix minimum: U[m] = obstacle term over [0, t_m]
    prefix = np.minimum.accumulate(np.concatenate([[du_start], du_int]))
    # (I6)
    if isinstance(scenario.goal, JointBoxGoal):
        lo, hi = scenario.goal.q_low, scenario.goal.q_high
        per_joint = np.minimum(q - lo, hi - q) - epsilon  # (M, N)
        dg = np.min(np.maximum(per_joint, 0.0) / g[None, :], axis=1) * decay
        goal_ok = np.all(per_joint > 0, axis=1)
    else:
        dg = np.maximum(margin - epsilon, 0.0) / lam[-1] * decay
        goal_ok = margin - epsilon > 0
    in_goal = (margin >= 0.0) & period_end
    goal_time = float(times[np.argmax(in_goal)]) if np.any(in_goal) else None
    admissible = goal_ok & period_end
    both = np.minimum(dg, prefix)
    cand = np.where(admissible & (both > 0), both, 0.0)  # NaN fails closed
    best = int(np.argmax(cand))
    delta = float(cand[best])
    proof = None
    tol = off_slice_tolerance(scenario)
    if box:
        proof = certify_box(
            scenario, design, xi, v, samples_per_period=s, goal_ok=admissible, epsilon=epsilon,
            off_slice=tol,
        )  # fmt: skip
    limits = scenario.torque_limits if torque_limits is None else torque_limits
    if uncertainty is None:
        uncertainty = scenario.uncertainty
    if robust is None:
        robust = uncertainty is not None or limits is not None
    if robust:
        from ej_gym.certificates.robust_certificate import NominalRollout, certify_robust_box

        nominal = NominalRollout(x0, xi0, v, xi, times, clear, margin, admissible)
        return certify_robust_box(
            scenario, design, nominal, proof,
            uncertainty=uncertainty, torque_limits=limits, samples_per_period=s, epsilon=epsilon,
        )  # fmt: skip
    box_fields: dict[str, Any] = {}
    if proof is not None and proof.box is not None:
        box_fields = dict(
            box=proof.box,
            box_arrival_time=proof.arrival_time,
            box_binding=proof.binding,
            box_binding_time=proof.binding_time,
            box_binding_link=proof.binding_link,
            off_slice=tol,
        )
    valid = bool(delta > 0.0) or bool(box_fields)
    common: dict[str, Any] = dict(
        design=design,
        design_fingerprint=design.fingerprint(),
        x0=x0,
        xi0=xi0,
        v=v,
        dt=dt,
        times=times,
        nominal_xi=xi,
        clearance=clear,
        goal_margin=margin,
        samples_per_period=s,
        epsilon=float(epsilon),
        goal_time=goal_time,
    )
    if not delta > 0.0:
        return Certificate(
            valid=valid, delta=0.0, delta_goal=float(dg[best]), delta_unsafe=float(prefix[best]),
            arrival_time=None, binding=None, binding_time=None, binding_link=-1, deltas=None,
            **common, **box_fields,
        )  # fmt: skip
    if dg[best] <= prefix[best]:
        binding, b_time, b_link = "goal", float(times[best]), -1
    else:
        # the interval (or the start point) that attains the prefix minimum
        where = int(np.argmin(np.concatenate([[du_start], du_int[:best]])))
        if where == 0:
            b_time = 0.0
            b_link = int(np.argmin(np.maximum(clear[0] - epsilon, 0.0) / lam))
        else:
            b_time = float(times[where - 1])
            b_link = int(np.argmin(np.maximum(c_low[where - 1], 0.0) / lam))
        binding = "unsafe"
    deltas = None
    if per_link:
        deltas = _per_link_radii(
            A, c_low[:best], clear[0] - epsilon, decay, dg_constraint=_goal_rows(
                scenario, A, g, q[best], margin[best], epsilon, decay[best]
            ),
        )  # fmt: skip
    return Certificate(
        valid=True,
        delta=delta * _RADIUS_SHRINK,
        delta_goal=float(dg[best]),
        delta_unsafe=float(prefix[best]),
        arrival_time=float(times[best]),
        binding=binding,
        binding_time=b_time,
        binding_link=b_link,
        deltas=None if deltas is None else deltas * _RADIUS_SHRINK,
        **common,
        **box_fields,
    )


_MAX_XI = 1e12  # |xi| beyond this in a nominal: the signal overflows (rad, rad/s, ...)


def _numeric(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array, or a ValueError naming the argument."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"certify_rollout: {name} must be numeric ({exc})") from None


def _goal_rows(scenario, A, g, q_t, margin_t, epsilon, decay_t):
    """(rows, rhs) of the per-link goal constraints ``rows @ delta <= rhs`` at the arrival time."""
    n = A.shape[0]
    if isinstance(scenario.goal, JointBoxGoal):
        lo, hi = scenario.goal.q_low, scenario.goal.q_high
        per_joint = np.minimum(q_t - lo, hi - q_t) - epsilon
        return np.diag(g), per_joint * decay_t
    return A[n - 1 : n], np.array([(margin_t - epsilon) * decay_t])


def _per_link_radii(A, c_low, c_start, decay, dg_constraint):
    """Maximise ``sum_j log delta_j`` s.t. ``A delta <= b`` (obstacles, I4-I5) and the goal rows."""
    import cvxpy as cp

    n = A.shape[0]
    # b_k = min over the intervals before T' (and the start) of c_low * exp(alpha t); +inf for
    # a link no obstacle constrains (no obstacles), whose row is then left out
    b = np.maximum(c_start, 0.0)
    if c_low.shape[0]:
        b = np.minimum(b, np.min(np.maximum(c_low, 0.0) * decay[: c_low.shape[0], None], axis=0))
    rows, rhs = dg_constraint
    if not (np.all(b > 0) and np.all(rhs > 0)):  # NaN fails closed
        return None
    finite = np.isfinite(b)
    if not (np.all(np.isfinite(rhs)) and np.all(np.isfinite(A)) and np.all(np.isfinite(rows))):
        return None
    # scale to O(1) for the solver; a feasible point is then verified exactly
    scale = float(np.min(np.concatenate([b[finite], rhs])))
    d = cp.Variable(n, pos=True)
    cons = [rows @ d <= rhs / scale]
    if np.any(finite):
        cons.append(A[finite] @ d <= b[finite] / scale)
    prob = cp.Problem(cp.Maximize(cp.sum(cp.log(d))), cons)
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": harmless, the point is verified and shrunk below
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.SolverError:
        return None
    if d.value is None:
        return None
    sol = np.maximum(np.asarray(d.value, dtype=np.float64), 0.0) * scale
    if not np.all(np.isfinite(sol)) or not np.any(sol > 0):
        return None
    # make the solver's approximate point exactly feasible by uniform shrinking (sound)
    worst = float(np.max((rows @ sol) / rhs))
    if np.any(finite):
        worst = max(worst, float(np.max((A[finite] @ sol) / b[finite])))
    if not np.isfinite(worst):
        return None
    if worst > 1.0:
        sol = sol / (worst * (1.0 + 1e-9))
    return sol
