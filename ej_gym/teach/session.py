"""The model of a teaching session: pose, waypoints, certification and the growing controller.

:class:`TeachSession` holds everything ``ej-gym teach`` shows and does, with no pygame in it:
the current pose (what the sliders show), the start (a rest state of Init, ``x0``), the waypoints
recorded after it, the last :class:`TeachResult`, the
:class:`~ej_gym.certificates.controller.CertifiedController` the certified demonstrations accumulate
into and the :class:`~ej_gym.coverage.base.Coverage` of Init they reach. Its actions
(:meth:`~TeachSession.set_joint`, :meth:`~TeachSession.drag_end_effector`,
:meth:`~TeachSession.add_waypoint`, :meth:`~TeachSession.certify`, :meth:`~TeachSession.save`, ...)
are what the window's sliders, buttons and keys call (:mod:`ej_gym.teach.app`), so a script or a
test can drive a session without a window.

How a demonstration is certified and how the end-effector drag moves the joints:
``docs/teach.md#the-session-model``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import Certificate, certify_rollout
from ej_gym.coverage.estimate import CoverageEstimate, IncrementalEstimate
from ej_gym.coverage.registry import make_coverage
from ej_gym.model.dynamics import joint_positions
from ej_gym.model.inverse_kinematics import damped_least_squares_ik, end_effector_jacobian
from ej_gym.task.scenario import Scenario
from ej_gym.teach.record import (
    TaughtDemonstration,
    WaypointRecording,
    save_waypoint_file,
)

__all__ = [
    "JOINT_LIMIT",
    "TeachFiles",
    "TeachResult",
    "TeachSession",
    "dls_ik",
    "end_effector_jacobian",
]

JOINT_LIMIT: float = float(np.pi)
"""Sliders and dragging keep every relative joint angle in ``[-JOINT_LIMIT, JOINT_LIMIT]``, rad."""


def dls_ik(
    q: np.ndarray,
    link_lengths: np.ndarray,
    target: np.ndarray,
    *,
    damping: float,
    iterations: int = 20,
    max_step: float = 0.25,
    tol: float = 1e-5,
    limit: float = JOINT_LIMIT,
) -> tuple[np.ndarray, float]:
    """Damped-least-squares inverse kinematics of the end-effector position from ``q``
    (:func:`ej_gym.model.inverse_kinematics.damped_least_squares_ik` with Euclidean steps).

    Args:
        q: (N,) start configuration, rad.
        link_lengths: (N,), m.
        target: (2,) wanted end-effector position, m.
        damping: lambda > 0, m (larger: smaller, safer steps near singular poses).
        iterations: most iterations.
        max_step: largest joint step per iteration (Euclidean norm), rad.
        tol: stop when the end-effector is this close to the target, m.
        limit: joints are clipped to ``[-limit, limit]``, rad.

    Returns:
        ``(q, error)``: the configuration (N,) and its end-effector distance to the target, m.
    """
    q_out, err = damped_least_squares_ik(
        np.asarray(q, dtype=np.float64).reshape(-1), link_lengths, target, damping=damping,
        iterations=iterations, max_step=max_step, tol=tol, limit=limit,
    )  # fmt: skip
    return q_out, float(err)


@dataclasses.dataclass(frozen=True, eq=False)
class TeachResult:
    """The outcome of :meth:`TeachSession.certify`.

    Attributes:
        path: (W + 1, N) the start followed by the waypoints, rad.
        x0: (4N,) the rest state at the start, or None when no signal was made.
        v: (steps, N) the tracking signal, rad/s^4, or None when no signal was made (no
            waypoints, or the motion does not fit in ``t_max``).
        duration: the motion's duration at the joint limits, s (0 without waypoints).
        certificate: the :class:`~ej_gym.certificates.rollout.Certificate` of the nominal, or None.
        failure: why no ball was added (None when one was added or it already was).
        ball_index: index of the demonstration's ball in the controller (also when it was
            already there), or None.
        added: whether this call added the ball.
        collision: ``(time s, link 0-based, clearance m)`` of the nominal's first sampled
            collision, or None.
        coverage: Monte Carlo estimate of Init's covered fraction after this call.
        certified_fraction: certified (lower bound) covered fraction after this call.
        elapsed: wall time of the call, s.
    """

    path: np.ndarray
    x0: np.ndarray | None
    v: np.ndarray | None
    duration: float
    certificate: Certificate | None
    failure: str | None
    ball_index: int | None
    added: bool
    collision: tuple[float, int, float] | None
    coverage: CoverageEstimate
    certified_fraction: float
    elapsed: float

    @property
    def valid(self) -> bool:
        """Whether the nominal was certified (a positive radius)."""
        return self.certificate is not None and self.certificate.valid

    @property
    def nominal_q(self) -> np.ndarray:
        """(M, N) nominal joint angles at the certificate's sub-samples, rad (empty without)."""
        if self.certificate is None:
            return np.zeros((0, self.path.shape[1]))
        return self.certificate.nominal_xi[:, : self.path.shape[1]]

    @property
    def times(self) -> np.ndarray:
        """(M,) times of :attr:`nominal_q`, s."""
        if self.certificate is None:
            return np.zeros(0)
        return self.certificate.times

    def summary(self) -> dict[str, Any]:
        """Plain-Python summary (what the waypoint file stores as ``certificate``)."""
        out: dict[str, Any] = {"valid": self.valid, "failure": self.failure}
        if self.certificate is not None:
            c = self.certificate
            out.update(
                delta=c.delta,
                deltas=None if c.deltas is None else c.deltas.tolist(),
                binding=c.binding,
                binding_time=c.binding_time,
                binding_link=c.binding_link,
                arrival_time=c.arrival_time,
                design_fingerprint=c.design_fingerprint,
            )
        out["duration"] = self.duration
        return out


class TeachFiles(NamedTuple):
    """Paths written by :meth:`TeachSession.save`."""

    controller: Path
    waypoints: Path | None


def _describe_failure(scenario: Scenario, cert: Certificate) -> tuple[str, tuple | None]:
    """Why a certificate is invalid, and the nominal's first sampled collision (or None)."""
    clear = cert.clearance
    hit = np.flatnonzero(np.any(clear <= 0.0, axis=1))
    upto = cert.times <= scenario.t_max + 1e-12
    if hit.size:
        m = int(hit[0])
        k = int(np.argmin(clear[m]))
        t = float(cert.times[m])
        collision = (t, k, float(clear[m, k]))
        if cert.goal_time is None or cert.goal_time > t:
            where = "at the start" if m == 0 else f"at t = {t:.2f} s"
            return f"link {k + 1} collides {where} (clearance {clear[m, k]:.3f} m)", collision
    else:
        collision = None
    if cert.goal_time is None:
        best = float(np.max(cert.goal_margin[upto]))
        return (
            f"the nominal never reaches the Goal within t_max = {scenario.t_max:g} s (best goal "
            f"margin {best:.3f})"
        ), collision
    if collision is not None:
        return (
            f"link {collision[1] + 1} collides at t = {collision[0]:.2f} s before the nominal "
            "could rest in the Goal"
        ), collision
    return (
        f"no positive radius: the nominal enters the Goal at {cert.goal_time:.2f} s but its "
        f"clearance (min {float(np.min(clear[upto])):.3f} m) or goal margin leaves no room"
    ), None


class TeachSession:
    """A teaching session on one scenario (see the module docstring).

    Args:
        scenario: the task.
        controller: a controller to extend (its balls are kept and counted in the coverage);
            default an empty one for ``scenario``.
        start: (N,) start configuration in Init, rad; default the Init centre.
        seed: seed of the random starts (:meth:`resample_start`).
        per_link: certify per-link radii too (default True).
        coverage_samples: Monte Carlo samples of the coverage estimate.
        refine_limit: a taught ball refines the coverage's partition (which is what raises the
            certified fraction) while the coverage holds at most this many balls; beyond, it only
            certifies existing cells. A refining add tests the new cells against every ball,
            which grows linearly with the coverage and is too slow for a button press beyond it.
            Loaded and merged balls never refine (they are added in bulk). The Monte Carlo
            estimate is exact membership and always counts every ball.

    Attributes:
        scenario, controller, coverage, per_link, coverage_samples, refine_limit.
        demonstrations: every demonstration :meth:`certify` ran, in order (with its summary).
        last_result: the last :class:`TeachResult`, or None.
        coverage_estimate: the current estimate of the covered fraction (Monte Carlo).
        message: a one-line account of the last action (for the status line).
        version: incremented by every change of the pose, start, waypoints or results.
        auto_record: whether the view records a waypoint at the end of every drag.
        n_loaded: balls the controller had when the session began.
        unsaved: whether something changed since the last :meth:`save`.

    Raises:
        ValueError: a controller for another scenario, or a start outside Init.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        controller: CertifiedController | None = None,
        start: np.ndarray | None = None,
        seed: int = 0,
        per_link: bool = True,
        coverage_samples: int = 20_000,
        refine_limit: int = 64,
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"TeachSession: scenario must be a Scenario, got {type(scenario)}")
        if controller is None:
            controller = CertifiedController(scenario)
        elif controller.scenario.fingerprint() != scenario.fingerprint():
            raise ValueError(
                f"TeachSession: controller: made for scenario {controller.scenario.name!r} "
                f"({controller.scenario.fingerprint()}), not {scenario.name!r} "
                f"({scenario.fingerprint()})"
            )
        if int(coverage_samples) < 1:
            raise ValueError(
                f"TeachSession: coverage_samples: must be >= 1, got {coverage_samples}"
            )
        self.scenario = scenario
        self.controller = controller
        self.per_link = bool(per_link)
        self.coverage_samples = int(coverage_samples)
        self.refine_limit = int(refine_limit)
        self.coverage = make_coverage("boxes", scenario, controller.design)
        for ball in controller.balls:
            self.coverage.add(ball, refine=False)
        # the estimate of Coverage.estimated_fraction(n) (seed 0), updated per new ball
        self._estimator = IncrementalEstimate(self.coverage, self.coverage_samples, 0)
        self.coverage_estimate = self._estimator.estimate
        self.n_loaded = len(controller)
        self._n = scenario.n_links
        self._lengths = np.asarray(scenario.arm.link_lengths, dtype=np.float64)
        self._damping = 0.05 * float(scenario.reach)
        self._rng = np.random.default_rng(seed)
        self._start = self._check_start(scenario.init.center if start is None else start)
        self.start_label = "Init centre" if start is None else "given"
        self._q = self._start.copy()
        self._waypoints: list[np.ndarray] = []
        self.demonstrations: list[TaughtDemonstration] = []
        self.last_result: TeachResult | None = None
        self.message = (
            f"start at the Init centre; {self.n_loaded} ball(s) loaded"
            if self.n_loaded
            else "start at the Init centre: move the sliders, add waypoints, certify"
        )
        self.version = 0
        self.auto_record = False
        self.unsaved = False

    # -- state --------------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """Number of links N."""
        return self._n

    @property
    def q(self) -> np.ndarray:
        """(N,) the current pose (the sliders), rad (a copy)."""
        return self._q.copy()

    @property
    def start(self) -> np.ndarray:
        """(N,) the start configuration (a rest state of Init), rad (a copy)."""
        return self._start.copy()

    @property
    def x0(self) -> np.ndarray:
        """(4N,) the start's rest state (static balance)."""
        return self.scenario.rest_state(self._start)

    @property
    def waypoints(self) -> np.ndarray:
        """(W, N) the waypoints recorded after the start, rad."""
        return np.array(self._waypoints).reshape(-1, self._n)

    @property
    def path(self) -> np.ndarray:
        """(W + 1, N) the start followed by the waypoints, rad."""
        return np.vstack([self._start[None, :], self.waypoints])

    def end_effector(self, q: np.ndarray | None = None) -> np.ndarray:
        """(2,) end-effector position of ``q`` (default the current pose), m."""
        return joint_positions(self._q if q is None else np.asarray(q), self._lengths)[-1]

    def pose_clearances(self) -> np.ndarray:
        """(N,) exact clearance of each link of the current pose from the obstacles, m."""
        return np.asarray(self.scenario.link_clearances(self._q), dtype=np.float64)

    def pose_in_goal(self) -> bool:
        """Whether the current pose's end-effector (or joints, for a joint-box goal) is in the
        goal."""
        return bool(self.scenario.in_goal(self._q))

    def motion_duration(self) -> float:
        """Duration of the motion through the waypoints at the joint limits, s (0 without)."""
        from ej_gym.model.reference import segment_durations

        if not self._waypoints:
            return 0.0
        sc = self.scenario
        return float(
            segment_durations(self.path, sc.max_joint_speed, sc.max_joint_acceleration).sum()
        )

    def _changed(self, message: str | None = None) -> None:
        self.version += 1
        if message is not None:
            self.message = message

    # -- pose actions ---------------------------------------------------------------------------
    def _joint_index(self, index: int) -> int:
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise ValueError(f"TeachSession: joint index must be an integer, got {index!r}")
        if not 0 <= index < self._n:
            raise ValueError(f"TeachSession: joint index {index} out of range [0, {self._n})")
        return int(index)

    def set_joint(self, index: int, angle: float) -> float:
        """Set joint ``index`` (0-based) to ``angle`` (rad, clipped to the joint range); returns
        the angle set."""
        i = self._joint_index(index)
        a = float(angle)
        if not np.isfinite(a):
            raise ValueError(f"TeachSession.set_joint: angle must be finite, got {angle!r}")
        a = float(np.clip(a, -JOINT_LIMIT, JOINT_LIMIT))
        if a != self._q[i]:
            self._q[i] = a
            self._changed()
        return a

    def nudge_joint(self, index: int, delta: float) -> float:
        """Add ``delta`` (rad) to joint ``index``; returns the new angle."""
        i = self._joint_index(index)
        return self.set_joint(i, self._q[i] + float(delta))

    def set_pose(self, q: Any) -> None:
        """Set every joint (N,), rad (clipped to the joint range)."""
        arr = np.asarray(q, dtype=np.float64)
        if arr.shape != (self._n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"TeachSession.set_pose: q must be a finite ({self._n},) array")
        self._q = np.clip(arr, -JOINT_LIMIT, JOINT_LIMIT)
        self._changed()

    def drag_end_effector(self, target: Any, iterations: int = 20) -> float:
        """Move the end-effector towards ``target`` (2,) m by damped least squares from the
        current pose (``docs/teach.md#the-session-model``); returns the remaining distance, m."""
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (2,) or not np.all(np.isfinite(t)):
            raise ValueError("TeachSession.drag_end_effector: target must be a finite (2,) point")
        q, err = dls_ik(self._q, self._lengths, t, damping=self._damping, iterations=iterations)
        self._q = q
        self._changed()
        return err

    # -- waypoints ------------------------------------------------------------------------------
    def add_waypoint(self) -> bool:
        """Record the current pose as the next waypoint; False (nothing recorded) when it equals
        the previous point of the path."""
        last = self._waypoints[-1] if self._waypoints else self._start
        if np.array_equal(last, self._q):
            self._changed("not added: the pose equals the previous point of the path")
            return False
        self._waypoints.append(self._q.copy())
        note = ""
        clear = self.pose_clearances()
        if np.any(clear <= 0):
            note = f" (link {int(np.argmin(clear)) + 1} IN COLLISION)"
        elif self.pose_in_goal():
            note = " (in the Goal)"
        self.unsaved = True
        self._changed(f"waypoint {len(self._waypoints)} added{note}")
        return True

    def undo(self) -> bool:
        """Drop the last waypoint and move the pose back to the path's new end; False when
        there was none."""
        if not self._waypoints:
            self._changed("nothing to undo")
            return False
        self._waypoints.pop()
        self._q = (self._waypoints[-1] if self._waypoints else self._start).copy()
        self._changed(f"waypoint {len(self._waypoints) + 1} removed")
        return True

    def clear(self) -> None:
        """Drop every waypoint and move the pose back to the start."""
        n = len(self._waypoints)
        self._waypoints.clear()
        self._q = self._start.copy()
        self._changed(f"{n} waypoint(s) cleared")

    # -- the start -------------------------------------------------------------------------------
    def _check_start(self, q: Any) -> np.ndarray:
        arr = np.asarray(q, dtype=np.float64)
        if arr.shape != (self._n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"TeachSession: start must be a finite ({self._n},) array")
        if not bool(self.scenario.init.contains(arr)):
            raise ValueError(f"TeachSession: start {np.round(arr, 4).tolist()} is not in Init")
        return arr.copy()

    def set_start(self, q: Any, label: str = "given") -> None:
        """Start from configuration ``q`` (N,) in Init (rad); the pose moves there, the waypoints
        are kept (replaying them from another start is how the coverage grows)."""
        self._start = self._check_start(q)
        self._q = self._start.copy()
        self.start_label = label
        self._changed(f"start: {label}")

    def reset_start(self) -> None:
        """Start from the Init centre."""
        self.set_start(self.scenario.init.center, "Init centre")

    def resample_start(self) -> np.ndarray:
        """Start from a uniformly random configuration of Init (at rest); returns it."""
        q = self.scenario.init.sample(self._rng).q
        self.set_start(q, "random Init point")
        return q

    def load_demonstration(self, demo: TaughtDemonstration) -> None:
        """Continue from a recorded demonstration: its start (must be in Init) and waypoints
        replace the session's; the pose moves to its last waypoint."""
        if demo.start.shape != (self._n,):
            raise ValueError(
                f"TeachSession.load_demonstration: has {demo.start.shape[0]} joints, the "
                f"scenario {self._n}"
            )
        self.set_start(demo.start, "recorded start")
        self._waypoints = [np.array(w) for w in demo.waypoints]
        self._q = self._waypoints[-1].copy()
        self._changed(f"loaded a demonstration with {len(self._waypoints)} waypoint(s)")

    # -- certification ---------------------------------------------------------------------------
    def certify(self) -> TeachResult:
        """Turn the path into the rest-to-rest spline, simulate and certify the nominal, and add
        a valid certificate's ball to the controller and the coverage
        (``docs/teach.md#the-session-model``).

        Never raises for a bad demonstration: the reason is in :attr:`TeachResult.failure`.
        """
        from ej_gym.demonstrators.waypoints import waypoint_demonstration

        t0 = time.perf_counter()
        sc = self.scenario
        path = self.path
        duration = self.motion_duration()
        x0 = v = cert = None
        failure: str | None = None
        ball_index: int | None = None
        added = False
        collision = None
        if not self._waypoints:
            failure = "no waypoints: add at least one after the start"
        else:
            try:
                x0, v = waypoint_demonstration(sc, path)
            except ValueError as exc:
                failure = str(exc)
        if x0 is not None and v is not None:  # set together
            cert = certify_rollout(sc, x0, v, design=self.controller.design, per_link=self.per_link)
            if cert.valid:
                ball_index = self._find_ball(x0, v)
                if ball_index is None:
                    try:
                        ball_index = self.controller.add(cert.ball())
                    except ValueError as exc:
                        failure = f"certified, but the controller refuses the ball: {exc}"
                    else:
                        added = True
                        refine = len(self.coverage.balls) < self.refine_limit
                        self.coverage.add(cert.ball(), refine=refine)
                        self._count_ball(cert.ball())
            else:
                failure, collision = _describe_failure(sc, cert)
        result = TeachResult(
            path=path, x0=x0, v=v, duration=duration, certificate=cert, failure=failure,
            ball_index=ball_index, added=added, collision=collision,
            coverage=self.coverage_estimate,
            certified_fraction=self.coverage.certified_fraction(),
            elapsed=time.perf_counter() - t0,
        )  # fmt: skip
        repeated = bool(self.demonstrations) and self._same_as(self.demonstrations[-1])
        if v is not None and not repeated and (added or ball_index is None):
            self.demonstrations.append(
                TaughtDemonstration(self._start, self.waypoints, result.summary())
            )
            self.unsaved = True
        self.last_result = result
        if added and cert is not None:  # a ball is added from a certificate
            msg = f"certified: delta = {cert.delta:.4g}, ball {ball_index} added"
        elif ball_index is not None:
            msg = f"already in the controller as ball {ball_index}"
        else:
            msg = f"not certified: {failure}"
        self._changed(msg)
        return result

    def _find_ball(self, x0: np.ndarray, v: np.ndarray) -> int | None:
        """Index of a controller ball with exactly this ``x0`` and ``v`` (None if none)."""
        for i, ball in enumerate(self.controller.balls):
            if np.array_equal(ball.x0, x0) and np.array_equal(ball.v, v):
                return i
        return None

    def _count_ball(self, ball: CertifiedBall) -> None:
        """Update :attr:`coverage_estimate` for ``ball``, already added to the coverage (equal to
        ``coverage.estimated_fraction(coverage_samples)``, without retesting every ball)."""
        del ball  # the estimator follows the coverage's balls
        self.coverage_estimate = self._estimator.update()

    # -- controller ------------------------------------------------------------------------------
    def merge(self, other: CertifiedController) -> int:
        """Append another controller's balls (e.g. planner-made) to the controller and coverage;
        returns how many were added.

        Raises:
            ValueError: another scenario or design (see :meth:`CertifiedController.merge`).
        """
        before = len(self.controller)
        self.controller.merge(other)
        for ball in self.controller.balls[before:]:
            self.coverage.add(ball, refine=False)
            self._count_ball(ball)
        added = len(self.controller) - before
        self.unsaved = self.unsaved or added > 0
        self._changed(f"merged {added} ball(s)")
        return added

    def recording(self) -> WaypointRecording | None:
        """The demonstrations as a waypoint recording (the certified ones, then the current
        waypoints when they were not certified yet), or None when there are none."""
        demos = list(self.demonstrations)
        if self._waypoints and (not demos or not self._same_as(demos[-1])):
            demos.append(TaughtDemonstration(self._start, self.waypoints, None))
        if not demos:
            return None
        return WaypointRecording.for_scenario(self.scenario, demos)

    def _same_as(self, demo: TaughtDemonstration) -> bool:
        return np.array_equal(demo.start, self._start) and np.array_equal(
            demo.waypoints, self.waypoints
        )

    def save(self, out_dir: str | Path) -> TeachFiles:
        """Write ``controller.npz`` (:meth:`CertifiedController.save`) and, when there are
        demonstrations, ``waypoints.json`` (:mod:`ej_gym.teach.record`) into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        ctrl = self.controller.save(out / "controller.npz")
        rec = self.recording()
        wp = None if rec is None else save_waypoint_file(out / "waypoints.json", rec)
        self.unsaved = False
        extra = "" if wp is None else f" and {wp.name}"
        self._changed(f"saved {ctrl.name}{extra} ({len(self.controller)} balls) to {out}")
        return TeachFiles(ctrl, wp)

    def __repr__(self) -> str:
        return (
            f"TeachSession(scenario={self.scenario.name!r}, waypoints={len(self._waypoints)}, "
            f"balls={len(self.controller)})"
        )
