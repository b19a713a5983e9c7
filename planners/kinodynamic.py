"""Kinodynamic planning over the full state with exact steering (registered as ``kinodynamic``).

:class:`SteeringDemonstrator` runs an ``ompl.geometric`` planner (RRTConnect by default) over the
linear coordinates ``xi = (q, dq, ddq, dddq)`` whose motion validator is the exact steering of the
linearized arm (:mod:`ej_gym.model.steering`): the motion between two states is the
minimum-effort signal that joins them exactly, over the shortest duration within the speed,
acceleration, input and torque bounds, checked for collisions with inflated links at the
certificate's sub-samples. OMPL's control planners cannot take a steering function from Python
(``DirectedControlSampler`` has no Python constructor and ``StatePropagator.steer`` cannot be
overridden), so the steering enters as the motion of a geometric planner; OMPL provides the
state space, the sampler, the nearest-neighbour structure and the termination conditions. The
path found is shortcut, retimed and smoothed with steered motions, the arm arrives at rest deep
in the Goal and holds, and the demonstration passes
:func:`ej_gym.demonstrators.nominal_checks.check_nominal`. The design is described in
``docs/api/planners.md`` (kinodynamic planning with exact steering).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from ej_gym.demonstrators.info import DemonstratorInfo
from ej_gym.demonstrators.nominal_checks import DemonstrationFailure, check_nominal
from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.model.steering import (
    LinearSteering,
    SteeringBounds,
    SteeringInfeasible,
    linear_steering,
)
from ej_gym.task.scenario import Scenario
from planners import kernels as _kn
from planners.demonstrator_options import (
    SteeringDemonstratorOptions,
    inflation_levels,
    with_settings,
)
from planners.ompl_geometric import geometric_planner_names, sample_goal_configurations
from planners.registration import STEERING_INFO

__all__ = ["Segment", "SteeringDemonstrator", "SteeringDemonstratorOptions"]

_PASS_SPEEDS: tuple[float, ...] = (0.9, 0.7, 0.5, 0.3, 0.0)
"""Shares of the speed bound tried for a path state's velocity when retiming."""

_MIN_SHORTCUT = 8
"""The shortest part of a trajectory, in control periods, that smoothing replaces."""


def _locate(segments: list[Segment], k: int) -> tuple[int, int]:
    """``(segment, boundary)`` of period boundary ``k`` of the concatenated motion (the end of a
    segment rather than the start of the next)."""
    for i, seg in enumerate(segments):
        if k <= seg.steps:
            return i, k
        k -= seg.steps
    return len(segments) - 1, segments[-1].steps


@numba.njit(cache=True)
def _first_collision(qs, stride, lengths, half_widths, table, verts):
    """Whether any row of ``qs`` (M, N) collides: every ``stride``-th row first, then the rest
    (an early exit at the first collision)."""
    n = qs.shape[1]
    joints = np.empty((n + 1, 2))
    m = qs.shape[0]
    for phase in range(stride):
        for r in range(phase, m, stride):
            if _kn.state_collides(qs[r], lengths, half_widths, table, verts, joints):
                return True
    return False


class Segment:
    """A piece of a plan: its signal ``v`` (steps, N) and the exact states at its period
    boundaries ``states`` (steps + 1, 4N), flat layout; ``start`` and ``end`` are the first and
    last of them."""

    __slots__ = ("states", "steps", "v")

    def __init__(self, states: np.ndarray, v: np.ndarray) -> None:
        self.states = states
        self.v = v
        self.steps = int(v.shape[0])

    @property
    def start(self) -> np.ndarray:
        """The state it starts from (4N,)."""
        return self.states[0]

    @property
    def end(self) -> np.ndarray:
        """The state it ends in (4N,)."""
        return self.states[-1]

    def piece(self, first: int, last: int) -> Segment:
        """The part from period boundary ``first`` to ``last`` (``0 <= first < last <= steps``)."""
        return Segment(self.states[first : last + 1], self.v[first:last])


class _Motions:
    """The steered motions of one scenario at one inflation level (plain arrays; no OMPL)."""

    def __init__(
        self,
        scenario: Scenario,
        table: LinearSteering,
        bounds: SteeringBounds,
        inflation: float,
        scale: np.ndarray,
        weights: np.ndarray,
    ) -> None:
        task = scenario.task_arrays
        self.lengths, _, self.table, self.verts = task[:4]
        self.widths = np.ascontiguousarray(task.half_widths + inflation * weights)
        self.steering = table
        self.bounds = bounds
        self.n = scenario.n_links
        self.scale = scale  # z = xi * scale (flat layout)
        self.limits = bounds.limits.reshape(-1)  # (3N,) the bounds of xi[N:]
        self.joints = np.empty((self.n + 1, 2))
        self.stride = max(1, table.substeps)
        self.checks = 0
        self.steers = 0

    def decode(self, state: Any) -> np.ndarray:
        """The flat ``xi`` (4N,) of an OMPL state in ``z`` coordinates."""
        m = 4 * self.n
        return np.fromiter((state[i] for i in range(m)), dtype=np.float64, count=m) / self.scale

    def state_valid(self, xi: np.ndarray) -> bool:
        """Collision-free with the inflated widths and within the derivative bounds (flat xi)."""
        n = self.n
        if not np.all(np.abs(xi[n:]) <= self.limits):
            return False
        q = np.ascontiguousarray(xi[:n])
        return not _kn.state_collides(
            q, self.lengths, self.widths, self.table, self.verts, self.joints
        )

    def segment(self, a: np.ndarray, b: np.ndarray) -> Segment | None:
        """The steered motion ``a -> b`` (flat states) when it exists within the bounds and its
        sub-samples are collision-free with the inflated widths, else None."""
        self.steers += 1
        tab = self.steering
        try:
            found = tab.best(a, b, self.bounds)
        except SteeringInfeasible:
            return None
        qs = tab.sub_angles(found)
        self.checks += qs.shape[0]
        if _first_collision(qs, self.stride, self.lengths, self.widths, self.table, self.verts):
            return None
        return Segment(found.states, found.v)


class SteeringDemonstrator:
    """Demonstrations from a kinodynamic OMPL planner with exact steering (the design:
    ``docs/api/planners.md#kinodynamic-planning-with-exact-steering``).

    Args:
        scenario: the task.
        planner: an ``ompl.geometric`` planner class name (:func:`planners.ompl_geometric.
            geometric_planner_names`); None: the options'.
        time_limit: the planning time budget of one demonstration, s; None: the options'.
        inflation: the inflation, m, or a decreasing schedule of them; None: the options'.
        options: the settings (:class:`~planners.demonstrator_options.SteeringDemonstratorOptions`,
            which documents each; default its defaults).
        **settings: any field of the options by name, overriding ``options``.

    Attributes:
        options: the settings it was made with (every argument folded in).
        planner, time_limit, goal_samples, ...: each setting, as the options hold it;
            ``inflations``: the inflation schedule as a tuple, m.
        last_failure: why the last call returned None (None after a success).
        last_stats: statistics of the last call.
        info: its capabilities (:data:`planners.registration.STEERING_INFO`).

    Raises:
        TypeError: a setting that is no field of the options.
        ValueError: an unknown planner or bad settings.
    """

    info: DemonstratorInfo = STEERING_INFO

    def __init__(
        self,
        scenario: Scenario,
        planner: str | None = None,
        time_limit: float | None = None,
        inflation: float | Sequence[float] | None = None,
        *,
        options: SteeringDemonstratorOptions | None = None,
        **settings: Any,
    ) -> None:
        o = with_settings(
            SteeringDemonstratorOptions, options, "SteeringDemonstrator", settings,
            {"planner": planner, "time_limit": time_limit, "inflation": inflation},
        )  # fmt: skip
        names = geometric_planner_names()
        if o.planner not in names:
            raise ValueError(
                f"SteeringDemonstrator: unknown planner {o.planner!r}; available: "
                f"{', '.join(names)}"
            )
        fractions = o.sample_fractions  # three floats in [0, 1] (the options' check)
        self.options = o
        self.scenario = scenario
        self.planner = o.planner
        self.time_limit = float(o.time_limit)
        self.attempt_time = (
            0.1 * self.time_limit if o.attempt_time is None else float(o.attempt_time)
        )
        self.inflations = inflation_levels(o.inflation)
        self.goal_samples = int(o.goal_samples)
        self.goal_depth = float(o.goal_depth)
        self.goal_pool = int(o.goal_pool)
        self.attempts = int(o.attempts)
        self.metric_time = float(o.metric_time)
        self.sample_fractions = fractions
        self.shortcut = bool(o.shortcut)
        self.retime = bool(o.retime)
        self.split_time = float(o.split_time)
        self.smoothing_iterations = int(o.smoothing_iterations)
        self.planner_options = dict(o.planner_options or {})
        self.seed_offset = int(o.seed_offset)
        self.certify = bool(o.certify)
        self.certify_samples = int(o.certify_samples)
        self.substeps = int(o.substeps)
        self.last_failure: str | None = None
        self.last_stats: dict[str, Any] = {}
        sc = scenario
        n = sc.n_links
        seg_time = sc.t_max if o.max_segment_time is None else float(o.max_segment_time)
        if not (math.isfinite(seg_time) and seg_time > 0):
            raise ValueError(f"SteeringDemonstrator: max_segment_time must be > 0: {seg_time}")
        self.max_segment_steps = max(8, min(sc.max_steps, math.floor(seg_time / sc.control_period)))
        self.bounds = SteeringBounds.from_scenario(
            sc, max_jerk=o.max_jerk, speed_fraction=o.speed_fraction
        )
        jerk = (
            10.0 * self.bounds.max_acceleration if self.bounds.max_jerk is None
            else self.bounds.max_jerk
        )  # fmt: skip
        tau = self.metric_time
        self._scale = np.concatenate([np.ones(n), np.full(n, tau), np.full(n, tau**2),
                                      np.full(n, tau**3)])  # fmt: skip
        self._sample_half = np.concatenate([
            fractions[0] * self.bounds.max_speed * tau,
            fractions[1] * self.bounds.max_acceleration * tau**2,
            fractions[2] * jerk * tau**3,
        ])  # fmt: skip
        lever = sc.task_arrays.lever.sum(axis=1)  # link k: sum_j R[k, j]
        floor = float(o.lever_floor)
        self._weights = np.maximum(floor, lever / lever.max()) if o.lever_weighted else np.ones(n)
        self._goal_pools: dict[float, np.ndarray] = {}
        self._motions: dict[float, _Motions] = {}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_motions"] = {}  # rebuilt on first use (the steering tables are shared per process)
        return state

    @property
    def description(self) -> str:
        """One line: the planner and what it steers."""
        return f"kinodynamic OMPL {self.planner} with exact steering of the linearized arm"

    # -- public --------------------------------------------------------------------------
    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """Plan from ``x0`` to rest deep in the Goal; the checked demonstration, or None with
        :attr:`last_failure` set.

        Raises:
            ValueError: ``x0`` of the wrong shape or not finite.
        """
        self.last_stats = {"planner": f"kinodynamic.{self.planner}"}
        try:
            demo = self._demonstrate(x0, rng)
        except DemonstrationFailure as exc:
            self.last_failure = str(exc)
            return None
        self.last_failure = None
        return demo

    # -- internals -----------------------------------------------------------------------
    def _motion(self, inflation: float) -> _Motions:
        found = self._motions.get(inflation)
        if found is None:
            sc = self.scenario
            table = linear_steering(
                sc.design, sc.control_period, self.max_segment_steps, self.substeps
            )
            found = self._motions[inflation] = _Motions(
                sc, table, self.bounds, inflation, self._scale, self._weights
            )
        return found

    def _goals(self, inflation: float, q0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Goal configurations (K, N), nearest to ``q0`` first: half the nearest of the pool, half
        drawn with ``rng`` from the rest (or new ones with ``goal_pool = 0``)."""
        sc = self.scenario
        widths = self._motion(inflation).widths
        if self.goal_pool == 0:
            return sample_goal_configurations(
                sc, q0, rng, widths, self.goal_samples, self.goal_depth
            )
        pool = self._goal_pools.get(inflation)
        if pool is None:
            gen = np.random.default_rng([0x60A1, round(inflation * 1e9)])
            pool = sample_goal_configurations(
                sc, np.zeros(sc.n_links), gen, widths, self.goal_pool, self.goal_depth,
                self.goal_pool,
            )  # fmt: skip
            self._goal_pools[inflation] = pool
        order = np.argsort(np.linalg.norm(pool - q0[None], axis=1), kind="stable")
        if pool.shape[0] <= self.goal_samples:
            return pool[order]
        near = self.goal_samples - self.goal_samples // 2
        rest = order[near:]
        pick = rng.choice(rest.size, size=self.goal_samples - near, replace=False)
        return pool[np.concatenate([order[:near], np.sort(rest[pick])])]

    def _demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration:
        sc = self.scenario
        n = sc.n_links
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"SteeringDemonstrator: x0 must be a finite ({4 * n},) state")
        a0 = sc.dynamics.xi(x0)
        stats = self.last_stats
        reasons: list[str] = []
        total = 0.0
        usable = [f for f in self.inflations if self._motion(f).state_valid(a0)]
        if not usable:
            raise DemonstrationFailure(
                f"start state within inflation = {self.inflations[-1]} m of an obstacle or "
                "beyond the speed bounds"
            )
        for level, inflation in enumerate(usable):
            last_level = level == len(usable) - 1
            for attempt in range(self.attempts):
                left = self.time_limit - total
                if left <= 1e-3:
                    reasons.append(f"the planning time budget of {self.time_limit} s is spent")
                    raise DemonstrationFailure("; ".join(reasons))
                if last_level:  # the last level's attempts share what is left
                    limit = left / (self.attempts - attempt)
                else:
                    limit = min(left, self.attempt_time)
                stats.clear()
                stats.update(planner=f"kinodynamic.{self.planner}", attempt=attempt,
                             inflation=inflation, failed_attempts=list(reasons),
                             attempt_time_limit=limit)  # fmt: skip
                try:
                    demo = self._attempt(x0, a0, inflation, rng, stats, limit)
                except DemonstrationFailure as exc:
                    reasons.append(f"inflation {inflation} m, attempt {attempt + 1}: {exc}")
                    total += float(stats.get("planning_time", 0.0))
                    stats["total_planning_time"] = total
                    if stats.get("goal_configurations") == 0:
                        break  # the pool is fixed: the next attempt would find none either
                    continue
                total += float(stats.get("planning_time", 0.0))
                demo.stats["total_planning_time"] = total
                stats["total_planning_time"] = total
                return demo
        raise DemonstrationFailure("; ".join(reasons))

    def _attempt(
        self,
        x0: np.ndarray,
        a0: np.ndarray,
        inflation: float,
        rng: np.random.Generator,
        stats: dict[str, Any],
        limit: float,
    ) -> Demonstration:
        sc = self.scenario
        n = sc.n_links
        motions = self._motion(inflation)
        goals = self._goals(inflation, a0[:n].copy(), rng)
        stats["goal_configurations"] = int(goals.shape[0])
        if goals.shape[0] == 0:
            raise DemonstrationFailure(
                "no collision-free goal configuration found by inverse kinematics"
            )
        seed = (int(rng.integers(1, 2**31 - 1)) + self.seed_offset) % (2**31 - 2) + 1
        stats["seed"] = seed
        motions.checks = motions.steers = 0
        path, info = self._plan(motions, a0, goals, seed, limit)
        stats.update(info)
        stats["steered_motions"] = motions.steers
        if path is None:
            raise DemonstrationFailure(
                f"{self.planner}: no exact solution within {limit:.3g} s (status {info['status']})"
            )
        t0 = time.perf_counter()
        segments = self._segments(motions, path)
        if segments is None:
            raise DemonstrationFailure("a planned motion does not steer forward (directed motion)")
        stats["raw_segments"] = len(segments)
        if self.shortcut:
            segments = self._shortcut(motions, segments)
        stats["shortcut_duration"] = sum(s.steps for s in segments) * sc.control_period
        if self.retime:
            segments = self._retime(motions, segments)
        stats["retimed_duration"] = sum(s.steps for s in segments) * sc.control_period
        if self.smoothing_iterations:
            segments, accepted = self._smooth(motions, segments, rng)
            stats["smoothing_accepted"] = accepted
        stats["segments"] = len(segments)
        stats["segment_steps"] = [s.steps for s in segments]
        stats["simplify_time"] = time.perf_counter() - t0
        stats["steered_motions"] = motions.steers
        v = np.vstack([s.v for s in segments])
        steps = int(v.shape[0])
        if steps > sc.max_steps:
            raise DemonstrationFailure(
                f"the planned motion takes {steps} periods, more than max_steps = {sc.max_steps}"
            )
        q_goal = segments[-1].end[:n]
        hold = -sc.design.K[:, 0] * q_goal
        v = np.vstack([v, np.tile(hold, (sc.max_steps - steps, 1))])
        stats["duration"] = steps * sc.control_period
        stats["hold_target"] = q_goal.tolist()
        qs = np.vstack([segments[0].start[:n]] + [s.end[:n] for s in segments])
        stats["waypoints"] = qs.tolist()
        stats["path_length"] = float(np.sum(np.linalg.norm(np.diff(qs, axis=0), axis=1)))
        return check_nominal(sc, None, x0, v, stats, self.certify, self.certify_samples)

    def _segments(self, motions: _Motions, path: list[np.ndarray]) -> list[Segment] | None:
        """The steered segments between consecutive path states (None when one fails)."""
        out = []
        for a, b in itertools.pairwise(path):
            seg = motions.segment(a, b)
            if seg is None:
                return None
            out.append(seg)
        return out

    def _shortcut(self, motions: _Motions, segments: list[Segment]) -> list[Segment]:
        """Greedy shortcuts: from each state, the farthest later state joined by a valid steered
        motion (the existing segment when none is)."""
        states = [segments[0].start] + [s.end for s in segments]
        out: list[Segment] = []
        i = 0
        last = len(states) - 1
        while i < last:
            chosen = None
            for j in range(last, i + 1, -1):
                seg = motions.segment(states[i], states[j])
                if seg is not None and seg.steps < sum(s.steps for s in segments[i:j]):
                    chosen = (j, seg)
                    break
            if chosen is None:
                out.append(segments[i])
                i += 1
            else:
                out.append(chosen[1])
                i = chosen[0]
        return out

    def _retime(self, motions: _Motions, segments: list[Segment]) -> list[Segment]:
        """Faster passages through the path's states: each segment is split into pieces of at
        most ``split_time`` at states of its own (collision-free) motion, then
        each inner state's derivatives are replaced by the candidate of :data:`_PASS_SPEEDS`
        that makes the two steered motions through it shortest (a velocity along the path's
        tangent at that share of the speed bound, zero acceleration and jerk), two sweeps."""
        sc = self.scenario
        n = sc.n_links
        split = max(1, round(self.split_time / sc.control_period))
        states = [segments[0].start]
        for seg in segments:
            pieces = math.ceil(seg.steps / split)
            for p in range(1, pieces):  # states on the collision-free motion
                states.append(np.array(seg.states[(p * seg.steps) // pieces]))
            states.append(seg.end)
        segs: list[Segment | None] = [motions.segment(a, b) for a, b in itertools.pairwise(states)]
        if any(s is None for s in segs):
            return segments  # a split's halves do not steer: keep the path as it was
        vmax = self.bounds.max_speed
        for _ in range(2):
            for i in range(1, len(states) - 1):
                left, right = segs[i - 1], segs[i]
                assert left is not None and right is not None
                best = left.steps + right.steps
                tangent = states[i + 1][:n] - states[i - 1][:n]
                reach = float(np.max(np.abs(tangent) / vmax))
                if reach <= 0:
                    continue
                for share in _PASS_SPEEDS:
                    cand = states[i].copy()
                    cand[n:] = 0.0
                    cand[n : 2 * n] = share * tangent / reach
                    if not motions.state_valid(cand):
                        continue
                    a = motions.segment(states[i - 1], cand)
                    if a is None or a.steps >= best:
                        continue
                    b = motions.segment(cand, states[i + 1])
                    if b is not None and a.steps + b.steps < best:
                        best = a.steps + b.steps
                        states[i], segs[i - 1], segs[i] = cand, a, b
        return [s for s in segs if s is not None]

    def _smooth(
        self, motions: _Motions, segments: list[Segment], rng: np.random.Generator
    ) -> tuple[list[Segment], int]:
        """Random shortcuts of the trajectory: two period boundaries ``k1 < k2`` of the whole
        motion drawn with ``rng`` (at least :data:`_MIN_SHORTCUT` periods apart), the state at
        ``k1`` steered to the state at ``k2``; kept when the steered motion is valid and
        shorter than the part it replaces (``smoothing_iterations`` draws). Returns the new
        segments and how many shortcuts were kept."""
        segs = list(segments)
        accepted = 0
        for _ in range(self.smoothing_iterations):
            total = sum(s.steps for s in segs)
            if total <= _MIN_SHORTCUT:
                break
            k1, k2 = np.sort(rng.choice(total + 1, size=2, replace=False))
            if k2 - k1 < _MIN_SHORTCUT:
                continue
            (i, a), (j, b) = _locate(segs, int(k1)), _locate(segs, int(k2))
            new = motions.segment(segs[i].states[a], segs[j].states[b])
            if new is None or new.steps >= k2 - k1:
                continue
            head = [segs[i].piece(0, a)] if a > 0 else []
            tail = [segs[j].piece(b, segs[j].steps)] if b < segs[j].steps else []
            segs = segs[:i] + head + [new] + tail + segs[j + 1 :]
            accepted += 1
        return segs, accepted

    def _plan(
        self, motions: _Motions, a0: np.ndarray, goals: np.ndarray, seed: int, limit: float
    ) -> tuple[list[np.ndarray] | None, dict[str, Any]]:
        """Run the OMPL planner; every OMPL object lives and dies inside this call. Returns the
        path's states (flat xi), or None, and the planner's statistics."""
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        sc = self.scenario
        n = sc.n_links
        dim = 4 * n
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed))
        scale = self._scale
        z0 = a0 * scale
        lo = np.concatenate([np.full(n, -math.pi), -self._sample_half])
        hi = np.concatenate([np.full(n, math.pi), self._sample_half])
        lo[:n] = np.minimum(lo[:n], np.minimum(z0[:n], goals.min(axis=0)))
        hi[:n] = np.maximum(hi[:n], np.maximum(z0[:n], goals.max(axis=0)))
        lo[n:] = np.minimum(lo[n:], z0[n:])
        hi[n:] = np.maximum(hi[n:], z0[n:])
        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        for i in range(dim):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        counts = {"validity_checks": 0, "motion_checks": 0}

        def is_valid(state: Any) -> bool:
            counts["validity_checks"] += 1
            return motions.state_valid(motions.decode(state))

        ss.setStateValidityChecker(is_valid)
        si = ss.getSpaceInformation()

        class _Steered(ob.MotionValidator):
            def checkMotion(self, s1: Any, s2: Any, *last_valid: Any) -> bool:
                if last_valid:
                    raise RuntimeError("SteeringDemonstrator: checkMotion with lastValid")
                counts["motion_checks"] += 1
                return motions.segment(motions.decode(s1), motions.decode(s2)) is not None

        validator = _Steered(si)
        si.setMotionValidator(validator)
        start = space.allocState()
        for i in range(dim):
            start[i] = float(z0[i])
        ss.setStartState(start)
        goal = ob.GoalStates(si)
        for g in goals:
            st = space.allocState()
            for i in range(dim):
                st[i] = float(g[i]) if i < n else 0.0
            goal.addState(st)
        ss.setGoal(goal)
        planner = getattr(og, self.planner)(si)
        for key, value in self.planner_options.items():
            setter = getattr(planner, f"set{key}", None)
            if setter is None:
                raise ValueError(f"SteeringDemonstrator: {self.planner} has no option {key!r}")
            setter(value)
        objective = ob.PathLengthOptimizationObjective(si)
        objective.setCostThreshold(ob.Cost(math.inf))
        ss.setOptimizationObjective(objective)
        ss.setPlanner(planner)
        ss.setup()
        pdef = ss.getProblemDefinition()
        ptc = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(float(limit)),
            ob.exactSolnPlannerTerminationCondition(pdef),
        )
        t0 = time.perf_counter()
        status = ss.solve(ptc)
        info: dict[str, Any] = {
            "planning_time": time.perf_counter() - t0,
            "status": status.asString(),
            **counts,
        }
        if not ss.haveExactSolutionPath():
            return None, info
        states = ss.getSolutionPath().getStates()
        path = [motions.decode(s) for s in states]
        info["raw_waypoints"] = len(path)
        return path, info
