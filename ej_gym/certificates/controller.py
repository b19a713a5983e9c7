"""A certified controller: certified balls of initial states, each with the open-loop signal that
provably steers its sets to the Goal without collision, their replay in the env, and the
versioned, checksummed controller file (format in docs/certificates.md#controller-files).

What is guaranteed: every state in a ball's certified set that applies **the same signal** ``v``
(one row per control period, held, open loop) through the exact feedback linearization and the
linear feedback ``w = K xi + v`` **of the controller's design** reaches the Goal at the
certificate's arrival time without any link touching an obstacle before, under the model
assumptions each set states (:meth:`~ej_gym.certificates.sets.CertifiedSet.assumptions`; the
built-in kinds: the arm model, no torque limits). Nothing is claimed after the signal ends (the
replay then holds the arm, :class:`ReplayPolicy`). The env applies
``v = action_scale * clip(action, -1, 1)``, so :meth:`CertifiedController.add` rejects a signal
the env would clip, and the replay reproduces ``v`` bit for bit where a float64 action allows it
(otherwise within one rounding unit, far inside the certificates' ``epsilon`` margins).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import stat
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.enclosure import xi_enclosure
from ej_gym.certificates.rollout import Certificate
from ej_gym.certificates.sets import CertifiedSet, set_from_fields
from ej_gym.model.linear import LinearDesign
from ej_gym.model.simulate import closed_loop
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.task.scenario import Scenario

__all__ = [
    "FORMAT",
    "READ_VERSIONS",
    "VERSION",
    "CertifiedController",
    "ReplayPolicy",
    "ReplayResult",
    "exact_actions",
]

FORMAT = "ej-gym-controller"
"""The ``format`` field of a saved controller's metadata."""
VERSION = 4
"""The file format version written by :meth:`CertifiedController.save`."""
READ_VERSIONS = (1, 2, 3, 4)
"""The file format versions :meth:`CertifiedController.load` reads (1: no boxes; 2: the three
built-in kinds as ``delta``, ``deltas`` and ``box`` fields; 3: a list of certified sets; 4: each
set also records what its check needs: the arrival period, the sub-samples per period, the
margin ``epsilon`` and, for a box, its off-slice tolerance)."""

_META_KEYS = {
    "format",
    "version",
    "ej_gym_version",
    "n_links",
    "n_balls",
    "scenario",
    "design",
    "balls",
    "checksum",
}


def exact_actions(v: np.ndarray, action_scale: np.ndarray) -> np.ndarray:
    """Normalised actions ``a`` with ``action_scale * a == v`` exactly where a float64 ``a``
    allows it (else the closest), shape of ``v``. ``v / action_scale`` is tried with its two
    neighbours in float64; the one whose product with the scale is closest to ``v`` wins."""
    v = np.asarray(v, dtype=np.float64)
    scale = np.asarray(action_scale, dtype=np.float64)
    a0 = v / scale
    cands = np.stack([a0, np.nextafter(a0, -np.inf), np.nextafter(a0, np.inf)])
    err = np.abs(cands * scale - v)
    best = np.argmin(err, axis=0)  # ties keep a0 (index 0)
    out = np.take_along_axis(cands, best[None], axis=0)[0]
    # never leave [-1, 1] because of the nudge (v itself is within the scale)
    return np.clip(out, -1.0, 1.0)


class ReplayResult(NamedTuple):
    """Outcome of :meth:`CertifiedController.run`."""

    reached_goal: bool
    """The episode ended with the end-effector in the Goal (``info["in_goal"]``)."""
    collided: bool
    """Some step reported a collision (``info["collision"]``)."""
    steps: int
    """Env steps taken."""
    total_reward: float
    """Sum of the rewards."""


class ReplayPolicy:
    """Open-loop replay of one ball's certified signal as normalised env actions.

    Step ``k < steps`` returns the action of ``v[k]`` (see the module docstring on exactness).
    After the recorded signal ends (``k >= steps``) it returns the *hold* action
    ``clip(-K_0 q_end / action_scale, -1, 1)``, ``K_0`` the design's position gains and ``q_end``
    the nominal's link angles at the signal's end: with that constant ``v`` the nominal closed
    loop has its equilibrium at rest at ``q_end`` and converges to it. The certificate covers only
    the recorded horizon (up to its arrival time), so the hold is a convenience, not a claim.

    Use either ``action(step)`` (stateless) or call the policy: ``policy(obs)`` returns the action
    of an internal step counter and advances it (``reset()`` rewinds it), ``policy(obs, step)``
    the action of ``step``. ``obs`` is ignored (open loop).

    Attributes:
        ball_index: index of the ball in its controller.
        ball: the :class:`~ej_gym.certificates.ball.CertifiedBall`.
        actions: (steps, N) normalised actions, float64, read-only.
        hold_action: (N,) the action after the signal ends.
    """

    def __init__(
        self, ball_index: int, ball: CertifiedBall, actions: np.ndarray, hold_action: np.ndarray
    ) -> None:
        self.ball_index = int(ball_index)
        self.ball = ball
        self.actions = np.array(actions, dtype=np.float64)
        self.actions.setflags(write=False)
        self.hold_action = np.array(hold_action, dtype=np.float64)
        self.hold_action.setflags(write=False)
        self._step = 0

    @property
    def steps(self) -> int:
        """Number of certified control periods (rows of the signal)."""
        return int(self.actions.shape[0])

    def action(self, step: int) -> np.ndarray:
        """The normalised action of control period ``step`` (0-based), (N,), a fresh array."""
        step = int(step)
        if step < 0:
            raise ValueError(f"ReplayPolicy.action: step must be >= 0, got {step}")
        if step < self.steps:
            return self.actions[step].copy()
        return self.hold_action.copy()

    def __call__(self, obs: Any = None, step: int | None = None) -> np.ndarray:
        """The input ``v`` (N,) for this control period, rad/s^4 (``step`` defaults to the call
        count)."""
        if step is None:
            step = self._step
            self._step += 1
        return self.action(step)

    def reset(self) -> None:
        """Rewind the internal step counter used by ``policy(obs)``."""
        self._step = 0

    def __repr__(self) -> str:
        return f"ReplayPolicy(ball_index={self.ball_index}, steps={self.steps})"


class CertifiedController:
    """A set of certified balls of initial states with their open-loop signals.

    The guarantee holds only for the same ``v`` applied open loop in the exact closed loop of
    :attr:`design` (the model, ``w = K xi + v``, the scenario's control period) -- in
    :class:`~ej_gym.envs.ElasticArmEnv` that is ``simulation="exact"`` with the scenario's design
    (see the module docstring). Plant mode with model mismatch or torque limits is not covered.

    Args:
        scenario: the task.
        design: the linear design the balls were certified for (default ``scenario.design``).
        balls: initial balls, each validated by :meth:`add`.

    Attributes:
        scenario: the :class:`~ej_gym.task.scenario.Scenario`.
        design: the :class:`~ej_gym.model.linear.LinearDesign`.
        balls: tuple of :class:`~ej_gym.certificates.ball.CertifiedBall` (frozen records with
            ``x0``, ``xi0``, ``delta``, ``deltas``, ``v`` (steps, N) in rad/s^4 and ``dt``).
    """

    def __init__(
        self,
        scenario: Scenario,
        design: LinearDesign | None = None,
        balls: Iterable[CertifiedBall] = (),
    ) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(
                f"CertifiedController: scenario must be a Scenario, got {type(scenario).__name__}"
            )
        design = scenario.design if design is None else design
        if not isinstance(design, LinearDesign):
            raise ValueError(
                f"CertifiedController: design must be a LinearDesign, got {type(design).__name__}"
            )
        if design.n_links != scenario.n_links:
            raise ValueError(
                f"CertifiedController: design has {design.n_links} links, the scenario "
                f"{scenario.n_links}"
            )
        self._scenario = scenario
        self._design = design
        self._scale = np.broadcast_to(
            np.asarray(scenario.action_scale, dtype=np.float64), (scenario.n_links,)
        ).copy()
        self._velocity = bool(scenario.init.has_velocity)
        self._balls: list[CertifiedBall] = []
        self._hold: list[np.ndarray | None] = []
        for ball in balls:
            self.add(ball)

    # -- basic properties -------------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        """The scenario the controller was built for."""
        return self._scenario

    @property
    def design(self) -> LinearDesign:
        """The linear design every ball was certified with."""
        return self._design

    @property
    def balls(self) -> tuple[CertifiedBall, ...]:
        """The certified balls, in the order they were added."""
        return tuple(self._balls)

    @property
    def n_links(self) -> int:
        """Number of links N."""
        return self._scenario.n_links

    @property
    def scenario_fingerprint(self) -> str:
        """The fingerprint of :attr:`scenario` (a hash of its canonical form,
        :meth:`~ej_gym.task.scenario.Scenario.fingerprint`): what the balls claim is this task."""
        return self._scenario.fingerprint()

    @property
    def design_fingerprint(self) -> str:
        """The fingerprint of :attr:`design`."""
        return self._design.fingerprint()

    def assumptions(self) -> list[dict[str, Any]]:
        """The distinct model assumptions of the balls' sets
        (:meth:`~ej_gym.certificates.sets.CertifiedSet.assumptions`), in first-seen order."""
        out: list[dict[str, Any]] = []
        for ball in self._balls:
            for a in ball.assumptions():
                if a not in out:
                    out.append(a)
        return out

    def _claim(self) -> dict[str, Any] | None:
        """The one assumption every ball's sets share, or None (no balls, or several)."""
        claims = self.assumptions()
        return claims[0] if len(claims) == 1 else None

    @property
    def uncertainty(self) -> ModelUncertainty | None:
        """The parameter box every ball is certified for (the balls' robust sets all claim it),
        or None: the claim is for the arm model alone, or the balls claim different boxes (see
        :meth:`assumptions`)."""
        claim = self._claim()
        if claim is None or not claim.get("uncertainty"):
            return None
        return ModelUncertainty.from_dict(claim["uncertainty"], self.n_links)

    @property
    def torque_limits(self) -> np.ndarray | None:
        """(N,) the motor torque limits, N m, that every ball proves the commanded torque stays
        within, or None (no ball proves limits, or the balls prove different ones)."""
        claim = self._claim()
        if claim is None or claim.get("torque_limits") is None:
            return None
        return np.asarray(claim["torque_limits"], dtype=np.float64)

    def __len__(self) -> int:
        return len(self._balls)

    def __repr__(self) -> str:
        return (
            f"CertifiedController(scenario={self._scenario.name!r}, "
            f"design={self._design.fingerprint()}, balls={len(self._balls)})"
        )

    def __eq__(self, other: object) -> bool:
        """Same scenario, design and balls (every field equal, in order)."""
        if not isinstance(other, CertifiedController):
            return NotImplemented
        if self._scenario != other._scenario or self._design != other._design:
            return False
        if len(self._balls) != len(other._balls):
            return False
        return all(_balls_equal(a, b) for a, b in zip(self._balls, other._balls, strict=True))

    __hash__ = None  # type: ignore[assignment]  # mutable (add, merge)

    # -- building ---------------------------------------------------------------------------
    def add(self, ball: CertifiedBall) -> int:
        """Validate ``ball`` and append it; returns its index.

        The ball's ``xi0`` is replaced by ``xi(x0)`` computed here (after checking that the two
        agree to a relative 1e-9): every set is centred where covering and checking compute it.

        Raises:
            ValueError: naming the ball (its would-be index) when it is not a
                :class:`~ej_gym.certificates.ball.CertifiedBall`, has another number of links,
                another control period, an ``xi0`` that is not ``xi(x0)`` of the scenario's arm, no
                non-empty set, a set that does not fit the arm or Init, or a signal that needs
                ``|v / action_scale| > 1`` (the env would clip it).
        """
        idx = len(self._balls)
        name = f"CertifiedController.add: ball {idx}"
        if not isinstance(ball, CertifiedBall):
            raise ValueError(f"{name}: must be a CertifiedBall, got {type(ball).__name__}")
        n = self.n_links
        if ball.n_links != n or ball.x0.shape != (4 * n,):
            raise ValueError(f"{name}: has {ball.n_links} links, the scenario {n}")
        dt = self._scenario.control_period
        if not math.isclose(ball.dt, dt, rel_tol=1e-12, abs_tol=0.0):
            raise ValueError(f"{name}: control period {ball.dt} s, the scenario's is {dt} s")
        xi0 = self._scenario.dynamics.xi(ball.x0)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(xi0))))
        if not float(np.max(np.abs(xi0 - ball.xi0))) <= tol:
            raise ValueError(f"{name}: xi0 is not xi(x0) of the scenario's arm")
        if not np.array_equal(xi0, ball.xi0):
            ball = dataclasses.replace(ball, xi0=xi0)
        if ball.is_empty:
            raise ValueError(f"{name}: certifies no initial state other than x0 (every set empty)")
        init_dims = 2 * n if self._velocity else n
        for k, s in enumerate(ball.sets):
            try:
                s.check_shape(n, init_dims)
            except ValueError as exc:
                raise ValueError(f"{name}: set {k} ({s.kind}): {exc}") from None
        ratio = np.abs(ball.v) / self._scale
        worst = float(np.max(ratio))
        if worst > 1.0:
            step, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            raise ValueError(
                f"{name}: its signal needs |action| = |v / action_scale| = {worst:.6g} > 1 "
                f"(step {step}, link {i}: v = {ball.v[step, i]:.6g} rad/s^4, action_scale = "
                f"{self._scale[i]:.6g}); the env would clip it and the replay would not be the "
                "certified signal"
            )
        self._balls.append(ball)
        self._hold.append(None)
        return idx

    def merge(self, other: CertifiedController) -> None:
        """Append every ball of ``other`` (in place).

        Raises:
            ValueError: when ``other`` has another scenario or design (fingerprints).
        """
        if not isinstance(other, CertifiedController):
            raise ValueError(
                f"CertifiedController.merge: expected a CertifiedController, got "
                f"{type(other).__name__}"
            )
        if other._scenario.fingerprint() != self._scenario.fingerprint():
            raise ValueError(
                f"CertifiedController.merge: scenario mismatch: {other._scenario.name!r} "
                f"({other._scenario.fingerprint()}) vs {self._scenario.name!r} "
                f"({self._scenario.fingerprint()})"
            )
        if other._design.fingerprint() != self._design.fingerprint():
            raise ValueError(
                f"CertifiedController.merge: design mismatch: {other._design.fingerprint()} vs "
                f"{self._design.fingerprint()}"
            )
        for ball in other._balls:
            self.add(ball)

    @classmethod
    def from_certificates(
        cls,
        scenario: Scenario,
        certificates: Iterable[Certificate],
        *,
        design: LinearDesign | None = None,
    ) -> CertifiedController:
        """A controller of the balls of the *valid* ``certificates`` (invalid ones are skipped:
        they certify nothing).

        Each certificate must have been computed for ``scenario`` (not checkable: a
        :class:`~ej_gym.certificates.rollout.Certificate` does not record its scenario) and for
        ``design`` (default ``scenario.design``; checked by fingerprint).

        Raises:
            ValueError: a certificate of another design, or a ball rejected by :meth:`add`.
        """
        out = cls(scenario, design)
        fp = out._design.fingerprint()
        for j, cert in enumerate(certificates):
            if not isinstance(cert, Certificate):
                raise ValueError(
                    f"CertifiedController.from_certificates: item {j} is not a Certificate "
                    f"({type(cert).__name__})"
                )
            if cert.design_fingerprint != fp:
                raise ValueError(
                    f"CertifiedController.from_certificates: certificate {j} is for design "
                    f"{cert.design_fingerprint}, the controller's is {fp}"
                )
            if cert.valid:
                out.add(cert.ball())
        return out

    # -- queries ----------------------------------------------------------------------------
    def margins(self, x0: Any) -> np.ndarray:
        """Relative margin (``CertifiedBall.margin_xi``: ``> 0`` inside, ``< 0`` outside) of each
        state in each ball, shape ``(..., len(balls))``; ``-inf`` where a ball does not contain
        the state.

        Containment is decided soundly: a ball contains a float state when one of its sets
        contains the whole proven enclosure of the state's exact ``xi(x)``
        (:func:`~ej_gym.certificates.enclosure.xi_enclosure`,
        :meth:`~ej_gym.certificates.sets.CertifiedSet.contains_enclosure`); the margin ranks the
        balls that do."""
        x = np.asarray(x0, dtype=np.float64)
        n4 = 4 * self.n_links
        if x.ndim < 1 or x.shape[-1] != n4:
            raise ValueError(f"CertifiedController: x0 must have shape (..., {n4}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("CertifiedController: x0 must be finite")
        lead = x.shape[:-1]
        flat = x.reshape(-1, n4)
        out = np.full((flat.shape[0], len(self._balls)), -np.inf)
        if flat.shape[0] == 0 or not self._balls:
            return out.reshape(*lead, len(self._balls))
        lo, hi = xi_enclosure(self._scenario.dynamics, flat)
        mid = 0.5 * lo + 0.5 * hi
        for j, ball in enumerate(self._balls):
            inside = np.zeros(flat.shape[0], dtype=bool)
            for s in ball.sets:
                inside |= s.contains_enclosure(lo, hi, ball.xi0, self._design)
            m = ball.margin_xi(mid, self._design)
            out[:, j] = np.where(inside, np.maximum(m, 0.0), -np.inf)
        return out.reshape(*lead, len(self._balls))

    def covers(self, x0: Any) -> bool | np.ndarray:
        """Whether some ball contains the state ``x0`` (4N,) -- a bool -- or each of a batch
        (..., 4N) -- a bool array of shape (...), decided soundly (:meth:`margins`)."""
        single = np.ndim(x0) == 1
        m = self.margins(x0)
        out = np.isfinite(m).any(axis=-1) if m.shape[-1] else np.zeros(m.shape[:-1], bool)
        return bool(out) if single else out

    def select(self, x0: Any) -> int | np.ndarray | None:
        """The ball to replay from ``x0``: among the balls that contain it, the one with the
        largest relative margin (``margin_xi``; the first on ties).

        Returns:
            For one state (4N,): the ball's index, or ``None`` when no ball covers it. For a batch
            (..., 4N): an int array of shape (...) with ``-1`` for uncovered states.
        """
        single = np.ndim(x0) == 1
        m = self.margins(x0)
        if m.shape[-1] == 0:
            idx = np.full(m.shape[:-1], -1, dtype=np.int64)
        else:
            idx = np.where(np.isfinite(m).any(axis=-1), np.argmax(m, axis=-1), -1)
        if single:
            return None if int(idx) < 0 else int(idx)
        return idx.astype(np.int64)

    def hold_action(self, index: int) -> np.ndarray:
        """The action that holds the arm after ball ``index``'s signal (see
        :class:`ReplayPolicy`), (N,)."""
        index = self._index(index)
        hold = self._hold[index]
        if hold is None:
            ball = self._balls[index]
            loop = closed_loop(self._design, ball.dt, 1)
            xi = ball.xi0
            for k in range(ball.v.shape[0]):
                xi = loop.step(xi, ball.v[k])
            q_end = xi[: self.n_links]
            v_hold = -self._design.K[:, 0] * q_end
            hold = np.clip(v_hold / self._scale, -1.0, 1.0)
            hold.setflags(write=False)
            self._hold[index] = hold
        return hold.copy()

    def _index(self, index: int) -> int:
        i = int(index)
        if not 0 <= i < len(self._balls):
            raise ValueError(
                f"CertifiedController: ball index {index} out of range ({len(self._balls)} balls)"
            )
        return i

    def policy_for_ball(self, index: int) -> ReplayPolicy:
        """The :class:`ReplayPolicy` of ball ``index`` (whatever the initial state)."""
        index = self._index(index)
        ball = self._balls[index]
        return ReplayPolicy(
            index, ball, exact_actions(ball.v, self._scale), self.hold_action(index)
        )

    def policy(self, x0: Any) -> ReplayPolicy:
        """The replay of the ball :meth:`select` picks for the state ``x0`` (4N,).

        Raises:
            ValueError: when no ball covers ``x0`` (nothing is certified from there).
        """
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.ndim != 1:
            raise ValueError(f"CertifiedController.policy: x0 must be one state, got {x0.shape}")
        index = self.select(x0)
        if index is None:
            raise ValueError(
                "CertifiedController.policy: x0 is not covered by any of the "
                f"{len(self._balls)} certified balls"
            )
        assert isinstance(index, int)  # select returns an index for one state
        return self.policy_for_ball(index)

    def run(self, env: Any, x0: Any) -> ReplayResult:
        """Reset ``env`` at ``x0`` (``options={"x0": x0}``), replay :meth:`policy` until the episode
        terminates or is truncated, and report the outcome.

        ``env`` is an :class:`~ej_gym.envs.ElasticArmEnv` (possibly wrapped) of the same scenario
        and design; the guarantee needs ``simulation="exact"`` (or a plant equal to the model).
        A certificate's arrival time is the end of a control period, where the env checks the
        Goal: the replay reaches the Goal at that step or earlier (the env then ends the episode).

        Raises:
            ValueError: another scenario or design, or ``x0`` not covered.
        """
        base = env.unwrapped
        scen = getattr(base, "scenario", None)
        if not isinstance(scen, Scenario) or scen.fingerprint() != self._scenario.fingerprint():
            raise ValueError(
                "CertifiedController.run: the env's scenario is not the controller's "
                f"({self._scenario.name!r}, {self._scenario.fingerprint()})"
            )
        design = getattr(base, "design", None)
        if not isinstance(design, LinearDesign) or design != self._design:
            raise ValueError("CertifiedController.run: the env's design is not the controller's")
        policy = self.policy(x0)
        _, info = env.reset(options={"x0": np.asarray(x0, dtype=np.float64)})
        collided = bool(info.get("collision", False))
        total = 0.0
        steps = 0
        terminated = truncated = False
        in_goal = bool(info.get("in_goal", False))
        while not (terminated or truncated):
            _, reward, terminated, truncated, info = env.step(policy.action(steps))
            steps += 1
            total += float(reward)
            collided = collided or bool(info.get("collision", False))
            in_goal = bool(info.get("in_goal", False))
        return ReplayResult(in_goal and not collided, collided, steps, total)

    # -- proof check ------------------------------------------------------------------------
    def check(
        self, workers: int = 1, progress: Callable[[int], None] | None = None
    ) -> list[tuple[int, str]]:
        """Check every ball's sets with the independent proof checker
        (:mod:`ej_gym.certificates.checker`): each set's rows rebuilt from the ball's ``x0`` and
        ``v``, the scenario and :attr:`design`, and decided with outward rounding.

        Args:
            workers: processes (1: in this process; more: a process pool, balls in chunks; the
                verdicts do not depend on it).
            progress: called with 1 after each ball is checked (a progress bar's ``update``).

        Returns:
            ``[(ball index, why), ...]`` for the balls whose sets are not proven (empty: all).

        Raises:
            ValueError: ``workers`` not a positive integer.
        """
        return self._per_ball(_check_balls, workers, progress)

    def recertify(
        self, workers: int = 1, progress: Callable[[int], None] | None = None
    ) -> list[tuple[int, str]]:
        """The prover's view: recompute every ball's certificate from its ``x0`` and ``v`` under
        :attr:`design` and compare (a stored set larger than the recomputed certificate proves is
        not proven by it; :meth:`~ej_gym.certificates.sets.CertifiedSet.proven_by`). Unlike
        :meth:`check`, its verdict depends on the optimiser reaching the same optimum; it shows
        how a stored set compares with what today's prover makes of its demonstration.

        Args:
            workers: processes (1: in this process; more: a process pool).
            progress: called with 1 after each ball (a progress bar's ``update``).

        Returns:
            ``[(ball index, why), ...]`` for the balls that do not recertify (empty: all do).

        Raises:
            ValueError: ``workers`` not a positive integer.
        """
        return self._per_ball(_recertify_balls, workers, progress)

    def _per_ball(
        self,
        func: Callable[[tuple[Scenario, LinearDesign, list[CertifiedBall]]], list[str | None]],
        workers: int,
        progress: Callable[[int], None] | None,
    ) -> list[tuple[int, str]]:
        if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
            raise ValueError(
                f"CertifiedController: workers must be an integer >= 1, got {workers!r}"
            )
        balls = list(self._balls)
        size = max(1, min(16, -(-len(balls) // (4 * int(workers)))))
        jobs = [(self._scenario, self._design, balls[a : a + size])
                for a in range(0, len(balls), size)]  # fmt: skip
        found: list[str | None] = []

        def take(part: list[str | None]) -> None:
            found.extend(part)
            if progress is not None:
                progress(len(part))

        if workers > 1 and len(jobs) > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=int(workers)) as pool:
                for part in pool.map(func, jobs):
                    take(part)
        else:
            for job in jobs:
                take(func(job))
        return [(i, why) for i, why in enumerate(found) if why is not None]

    # -- files ------------------------------------------------------------------------------
    def _metadata(self) -> dict[str, Any]:
        from ej_gym import __version__

        return {
            "format": FORMAT,
            "version": VERSION,
            "ej_gym_version": __version__,
            "n_links": self.n_links,
            "n_balls": len(self._balls),
            "scenario": {
                "name": self._scenario.name,
                "fingerprint": self._scenario.fingerprint(),
                "dict": self._scenario.to_dict(),
            },
            "design": {"fingerprint": self._design.fingerprint(), "dict": self._design.to_dict()},
            "balls": [
                {
                    "sets": [{"kind": s.kind, **s.to_fields()} for s in b.sets],
                    "dt": b.dt,
                    "steps": int(b.v.shape[0]),
                }
                for b in self._balls
            ],
        }

    def save(self, path: str | os.PathLike[str], *, compress: bool = True) -> Path:
        """Write the controller to ``path`` (one ``.npz``; the format is in the module docstring).

        ``numpy`` appends ``.npz`` to a path without that suffix; the returned path is the file
        written.

        Args:
            path: the file.
            compress: deflate the arrays (the default). Uncompressed, the file is larger and
                written faster (for checkpoints of a long run); both load alike.
        """
        out = Path(path)
        if out.suffix != ".npz":
            out = out.with_name(out.name + ".npz")
        arrays = {}
        for i, b in enumerate(self._balls):
            arrays[f"ball_{i:05d}_x0"] = _le(b.x0)
            arrays[f"ball_{i:05d}_xi0"] = _le(b.xi0)
            arrays[f"ball_{i:05d}_v"] = _le(b.v)
        meta = self._metadata()
        meta["checksum"] = {"algorithm": "sha256", "hexdigest": _checksum(arrays, meta)}
        # numpy's stub lets a dict of arrays bind the bool allow_pickle; the keys are ball_*
        write = np.savez_compressed if compress else np.savez
        write(out, metadata=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
        return out

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        scenario: Scenario | None = None,
        *,
        design: LinearDesign | None = None,
        recertify: bool = False,
        workers: int = 1,
    ) -> CertifiedController:
        """Read a controller written by :meth:`save`, verifying it.

        Args:
            path: the ``.npz`` file.
            scenario: when given, the file must be for this scenario (fingerprint); the returned
                controller uses this object. Otherwise the stored scenario is rebuilt.
            design: when given, the file's design must equal it (fingerprint).
            recertify: check every ball's sets with the proof checker (:meth:`check`) and
                reject the file when one is not proven, naming the ball.
            workers: processes for the check (1: in this process), an integer >= 1.

        Every ball's ``xi0`` is recomputed from its ``x0`` (the stored one must agree to a
        relative 1e-9 and is not used).

        Raises:
            FileNotFoundError: no such file.
            ValueError: ``"<path>: <what> ..."``: not a regular file (a folder, a FIFO, a
                device), not a readable npz (truncated, garbage, a CRC error), missing or
                malformed metadata, another format or version, a checksum mismatch, a stored
                scenario/design dict that does not reproduce its stored fingerprint, a scenario
                or design mismatch, an invalid ball, a ``workers`` that is not an integer >= 1,
                or (with ``recertify``) a set the checker does not prove.
        """
        if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
            raise ValueError(
                f"CertifiedController.load: workers must be an integer >= 1, got {workers!r}"
            )
        p = Path(path)
        try:
            mode = p.stat().st_mode
        except FileNotFoundError:
            raise FileNotFoundError(f"{p}: no such file") from None
        except OSError as exc:
            raise ValueError(f"{p}: cannot be read ({exc.strerror or exc})") from None
        if not stat.S_ISREG(mode):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file (a FIFO or a device)"
            raise ValueError(f"{p}: {what}, not a controller file")
        arrays, meta = _read_npz(p)
        if not isinstance(meta, dict):
            raise ValueError(f"{p}: metadata is not a JSON object")
        if meta.get("format") != FORMAT:
            raise ValueError(
                f"{p}: not an ej-gym controller file (format {meta.get('format')!r}, expected "
                f"{FORMAT!r})"
            )
        version = meta.get("version")
        if version not in READ_VERSIONS or isinstance(version, bool):
            raise ValueError(
                f"{p}: unsupported controller file version {version!r} (this ej_gym reads "
                f"versions {', '.join(map(str, READ_VERSIONS))})"
            )
        missing = sorted(_META_KEYS - set(meta))
        if missing:
            raise ValueError(f"{p}: metadata lacks field(s) {missing}")
        checksum = meta["checksum"]
        if (
            not isinstance(checksum, dict)
            or checksum.get("algorithm") != "sha256"
            or not isinstance(checksum.get("hexdigest"), str)
        ):
            raise ValueError(f"{p}: malformed checksum entry {checksum!r}")
        body = {k: v for k, v in meta.items() if k != "checksum"}
        if _checksum(arrays, body) != checksum["hexdigest"]:
            raise ValueError(
                f"{p}: checksum mismatch (SHA-256 over the arrays and metadata): the file is "
                "corrupt or was edited"
            )
        # design and scenario: each stored dict must reproduce its stored fingerprint
        try:
            d_meta, s_meta = meta["design"], meta["scenario"]
            stored_design = LinearDesign.from_dict(d_meta["dict"])
            stored_dfp = str(d_meta["fingerprint"])
            s_dict, stored_sfp = s_meta["dict"], str(s_meta["fingerprint"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p}: malformed design or scenario metadata: {exc}") from None
        if stored_design.fingerprint() != stored_dfp:
            raise ValueError(
                f"{p}: the stored design does not reproduce its fingerprint {stored_dfp} "
                f"(got {stored_design.fingerprint()})"
            )
        if scenario is not None:
            if not isinstance(scenario, Scenario):
                raise ValueError(f"{p}: scenario must be a Scenario, got {type(scenario).__name__}")
            if scenario.fingerprint() != stored_sfp:
                raise ValueError(f"{p}: {_scenario_mismatch(s_dict, stored_sfp, scenario)}")
        try:
            stored_scenario = Scenario.from_dict(s_dict, source=f"{p}: scenario")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: stored scenario is invalid: {exc}") from None
        if stored_scenario.fingerprint() != stored_sfp:
            raise ValueError(
                f"{p}: the stored scenario does not reproduce its fingerprint {stored_sfp} "
                f"(got {stored_scenario.fingerprint()})"
            )
        if design is not None and (
            not isinstance(design, LinearDesign) or design.fingerprint() != stored_dfp
        ):
            got = design.fingerprint() if isinstance(design, LinearDesign) else type(design)
            raise ValueError(
                f"{p}: design mismatch: the file's balls are certified for design {stored_dfp} "
                f"(alpha = {stored_design.alpha}), the given design is {got}"
            )
        scen = stored_scenario if scenario is None else scenario
        balls_meta = meta["balls"]
        n_balls = meta["n_balls"]
        if isinstance(n_balls, bool) or not isinstance(n_balls, int) or n_balls < 0:
            raise ValueError(f"{p}: metadata 'n_balls' must be an integer >= 0, got {n_balls!r}")
        if not isinstance(balls_meta, list) or n_balls != len(balls_meta):
            raise ValueError(f"{p}: metadata 'balls' must list n_balls = {n_balls} entries")
        expected = {f"ball_{i:05d}_{k}" for i in range(n_balls) for k in ("x0", "xi0", "v")}
        if set(arrays) != expected:
            extra = sorted(set(arrays) - expected)[:3]
            lost = sorted(expected - set(arrays))[:3]
            raise ValueError(
                f"{p}: array entries do not match n_balls = {n_balls} (missing {lost}, "
                f"unexpected {extra})"
            )
        out = cls(scen, stored_design)
        for i, bm in enumerate(balls_meta):
            pre = f"ball_{i:05d}_"
            try:
                out.add(_ball_from_metadata(bm, version, arrays, pre))
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"{p}: ball {i}: {exc}") from None
        if recertify:
            bad = out.check(workers=int(workers))
            if bad:
                i, why = bad[0]
                more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
                raise ValueError(f"{p}: ball {i} is not proven: {why}{more}")
        return out


# -- helpers ---------------------------------------------------------------------------------


def _ball_from_metadata(
    bm: Any, version: int, arrays: dict[str, np.ndarray], pre: str
) -> CertifiedBall:
    """One ball from its metadata entry and arrays (file versions 1-3)."""
    if not isinstance(bm, dict):
        raise ValueError("its metadata entry is not a JSON object")
    steps = bm.get("steps")
    if isinstance(steps, bool) or not isinstance(steps, int):
        raise ValueError(f"steps must be an integer, got {steps!r}")
    dt = bm.get("dt")
    if isinstance(dt, bool) or not isinstance(dt, int | float):
        raise ValueError(f"dt must be a number, got {dt!r}")
    if isinstance(steps, int) and steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps!r}")
    if version >= 3:
        known = {"sets", "dt", "steps"}
        extra = sorted(set(bm) - known)
        if extra:
            raise ValueError(f"unknown field(s) {extra}; known: {sorted(known)}")
        raw = bm.get("sets")
        if not isinstance(raw, list):
            raise ValueError(f"sets must be a list, got {type(raw).__name__}")
        sets: list[CertifiedSet] = []
        for k, entry in enumerate(raw):
            try:
                sets.append(set_from_fields(entry))
            except ValueError as exc:
                raise ValueError(f"set {k}: {exc}") from None
        ball = CertifiedBall(
            arrays[pre + "x0"], arrays[pre + "xi0"], arrays[pre + "v"], dt, tuple(sets)
        )
    else:
        delta = bm["delta"]
        if isinstance(delta, bool) or not isinstance(delta, int | float):
            raise ValueError(f"delta must be a number, got {delta!r}")
        box = None if version < 2 or bm["box"] is None else bm["box"]
        ball = CertifiedBall.from_radii(
            arrays[pre + "x0"], arrays[pre + "xi0"], float(delta), bm["deltas"], arrays[pre + "v"],
            dt, box=box,
        )  # fmt: skip
    if steps != ball.v.shape[0]:
        raise ValueError(f"steps {steps} but v has {ball.v.shape[0]} rows")
    return ball


def _check_balls(job: tuple[Scenario, LinearDesign, list[CertifiedBall]]) -> list[str | None]:
    """The checker's verdict on each ball (None: every set proven)."""
    from ej_gym.certificates.checker import CheckContext, check_ball

    scenario, design, balls = job
    ctx = CheckContext(scenario, design)
    return [check_ball(b, ctx) for b in balls]


def _recertify_balls(
    job: tuple[Scenario, LinearDesign, list[CertifiedBall]],
) -> list[str | None]:
    """Why each ball is not proven by its recomputed certificate (None: it is)."""
    from ej_gym.certificates.checker import CheckContext

    scenario, design, balls = job
    ctx = CheckContext(scenario, design)
    out: list[str | None] = []
    for ball in balls:
        why: str | None = None
        try:
            for s in ball.sets:
                why = s.proven_by(ctx.certificate(ball, s))
                if why is not None:
                    break
        except ValueError as exc:
            why = f"its rollout cannot be certified ({exc})"
        out.append(why)
    return out


def _balls_equal(a: CertifiedBall, b: CertifiedBall) -> bool:
    return (
        a.dt == b.dt
        and len(a.sets) == len(b.sets)
        and all(x == y for x, y in zip(a.sets, b.sets, strict=True))
        and np.array_equal(a.x0, b.x0)
        and np.array_equal(a.xi0, b.xi0)
        and a.v.shape == b.v.shape
        and np.array_equal(a.v, b.v)
    )


def _le(arr: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(arr, dtype="<f8")


def _checksum(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> str:
    """SHA-256 over the arrays (sorted by name: name, dtype, shape, bytes) and the metadata JSON
    without its ``checksum`` entry."""
    h = hashlib.sha256(b"ej-gym-controller.v1\0")
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + b"\0" + arr.dtype.str.encode() + b"\0")
        h.update(json.dumps(list(arr.shape)).encode() + b"\0")
        h.update(arr.tobytes())
    body = {k: v for k, v in meta.items() if k != "checksum"}
    h.update(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def _read_npz(p: Path) -> tuple[dict[str, np.ndarray], Any]:
    """Every array entry and the parsed metadata; any read failure becomes a ValueError."""
    try:
        with open(p, "rb") as fh:  # closed whatever np.load does with a file it cannot read
            data = np.load(fh, allow_pickle=False)
            if not hasattr(data, "files"):
                raise ValueError("not an .npz archive")
            with data:
                names = list(data.files)
                if "metadata" not in names:
                    raise ValueError("no 'metadata' entry (not an ej-gym controller file)")
                raw = data["metadata"]
                arrays = {name: np.asarray(data[name]) for name in names if name != "metadata"}
    except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, ...
        raise ValueError(
            f"{p}: not a readable controller file (.npz): {type(exc).__name__}: {exc}"
        ) from None
    if raw.shape != () or raw.dtype.kind != "U":
        raise ValueError(f"{p}: metadata entry must be a JSON string")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: metadata is not valid JSON: {exc}") from None
    for name, arr in arrays.items():
        if arr.dtype != np.dtype("<f8"):
            raise ValueError(f"{p}: entry {name!r} has dtype {arr.dtype}, expected float64")
    return arrays, meta


def _scenario_mismatch(stored: Any, stored_fp: str, scenario: Scenario) -> str:
    """Message for a file of another scenario, saying so when only the design differs."""
    given = scenario.to_dict()
    name = stored.get("name") if isinstance(stored, dict) else None
    if isinstance(stored, dict):
        a = {k: v for k, v in stored.items() if k != "design_spec"}
        b = {k: v for k, v in given.items() if k != "design_spec"}
        if a == b:
            return (
                "design mismatch: the file's balls are certified for design_spec "
                f"{stored.get('design_spec')}, the given scenario has design_spec "
                f"{given['design_spec']} (a certificate holds only for its own design)"
            )
    return (
        f"scenario mismatch: the file is for scenario {name!r} (fingerprint {stored_fp}), "
        f"the given scenario is {scenario.name!r} (fingerprint {scenario.fingerprint()})"
    )
