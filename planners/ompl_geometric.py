"""Demonstrations from OMPL geometric planners in joint space (docs/theory.md#demonstrations).

:class:`OMPLDemonstrator` plans a collision-free joint-space path from the start configuration to
one of a set of goal configurations, shortcuts it, times it as one rest-to-rest spline within the
scenario's joint speed and acceleration limits (:mod:`planners.smoothing`), turns it into the
tracking signal ``v = q_des'''' - K xi_des`` per control period, and then simulates the nominal
from ``x0`` with the exact closed loop and checks it (collision-free at sub-samples with the real
link half-widths, in Goal at the end): a demonstration is never assumed valid.

The planning problem (state space, validity, motions, Goal, planner) and what follows it
(shortcutting, timing, signal, check): ``docs/api/planners.md#geometric-planning``.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.demonstrators.info import DemonstratorInfo
from ej_gym.demonstrators.nominal_checks import DemonstrationFailure, check_nominal
from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.model.inverse_kinematics import damped_least_squares_ik
from ej_gym.task.arrays import lever_weights
from ej_gym.task.geometry import DiskRegion, WorkspaceGoal
from ej_gym.task.scenario import JointBoxGoal, Scenario
from planners import kernels as _kn
from planners.demonstrator_options import (
    DEFAULT_INFLATIONS,
    OMPLDemonstratorOptions,
    inflation_levels,
    with_settings,
)
from planners.registration import GEOMETRIC_INFO
from planners.smoothing import (
    fit_rest_spline,
    path_length,
    remove_redundant,
    rest_to_rest_signal,
    shortcut_path,
    spline_signal,
)

if TYPE_CHECKING:
    from ej_gym.model.simulate import ExactClosedLoop

__all__ = [
    "DEFAULT_INFLATIONS",
    "DemonstrationFailure",
    "OMPLDemonstrator",
    "OMPLDemonstratorOptions",
    "check_nominal",
    "geometric_planner_names",
    "sample_goal_configurations",
]


def geometric_planner_names() -> list[str]:
    """Names of the planner classes in ``ompl.geometric`` (sorted)."""
    from ompl import base as ob
    from ompl import geometric as og

    names = []
    for name in dir(og):
        obj = getattr(og, name)
        if isinstance(obj, type) and issubclass(obj, ob.Planner) and obj is not ob.Planner:
            names.append(name)
    return sorted(names)


class _Geometry:
    """Plain arrays of the scenario geometry for the compiled kernels."""

    def __init__(self, scenario: Scenario, inflation: float) -> None:
        task = scenario.task_arrays
        self.n = task.n_links
        self.lengths, self.real, self.table, self.verts = task[:4]
        self.inflated = task.inflated(inflation).half_widths
        self.weights = lever_weights(self.lengths)

    def collides(self, q: np.ndarray, widths: np.ndarray) -> bool:
        joints = np.empty((self.n + 1, 2))
        q = np.ascontiguousarray(q, dtype=np.float64)
        return bool(_kn.state_collides(q, self.lengths, widths, self.table, self.verts, joints))

    def batch_collides(self, qs: np.ndarray, widths: np.ndarray) -> np.ndarray:
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        return _kn.batch_collides(qs, self.lengths, widths, self.table, self.verts)

    def segment_collides(self, qa: np.ndarray, qb: np.ndarray, step: float) -> bool:
        return bool(
            _kn.segment_collides(
                np.ascontiguousarray(qa, dtype=np.float64),
                np.ascontiguousarray(qb, dtype=np.float64),
                step,
                self.weights,
                self.lengths,
                self.inflated,
                self.table,
                self.verts,
            )
        )

    def checker(self) -> tuple[Any, list[int]]:
        """The OMPL validity callable (inflated widths) and its call counter ``[count]``."""
        n = self.n
        buf = np.empty(n)
        joints = np.empty((n + 1, 2))
        lengths, widths, table, verts = self.lengths, self.inflated, self.table, self.verts
        kernel = _kn.state_collides
        idx = range(n)
        count = [0]

        def is_valid(state: Any) -> bool:
            for i in idx:
                buf[i] = state[i]
            count[0] += 1
            return not kernel(buf, lengths, widths, table, verts, joints)

        return is_valid, count

    def motion_checker(self, step: float) -> tuple[Any, list[int]]:
        """A compiled straight-motion check for OMPL's motion validator: ``f(s1, s2) -> bool``,
        True when the samples of ``s1 -> s2`` after ``s1`` (displacement bound at most ``step``
        between neighbours, :func:`planners.kernels.segment_check`) are collision-free with the
        inflated widths; and its counter of the states checked ``[count]``."""
        n = self.n
        qa, qb = np.empty(n), np.empty(n)
        kernel = _kn.segment_check
        weights, lengths, widths = self.weights, self.lengths, self.inflated
        table, verts = self.table, self.verts
        idx = range(n)
        count = [0]

        def check_motion(s1: Any, s2: Any) -> bool:
            for i in idx:
                qa[i] = s1[i]
                qb[i] = s2[i]
            hit, checked = kernel(qa, qb, step, weights, lengths, widths, table, verts, 1)
            count[0] += checked
            return not hit

        return check_motion, count


def _ik_configurations(
    scenario: Scenario, target: np.ndarray, q: np.ndarray, iterations: int = 30
) -> np.ndarray:
    """Damped Gauss-Newton pulling the end-effector of each row of ``q`` (B, N) to ``target``
    ((2,) or one per row, (B, 2)): :func:`ej_gym.model.inverse_kinematics.damped_least_squares_ik`
    with ``lambda^2 = 1e-3 (sum of link lengths)^2`` and steps of at most 0.5 rad per joint."""
    lengths = scenario.arm.link_lengths
    damping = math.sqrt(1e-3) * float(lengths.sum())
    q_out, _ = damped_least_squares_ik(
        np.array(q, dtype=np.float64), lengths, target, damping=damping, iterations=iterations,
        max_step=0.5, step_norm="max",
    )  # fmt: skip
    return q_out


def sample_goal_configurations(
    scenario: Scenario,
    q0: np.ndarray,
    rng: np.random.Generator,
    half_widths: np.ndarray,
    count: int,
    depth: float,
    candidates: int = 512,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Collision-free configurations deep in Goal, nearest to ``q0`` first, (K <= count, N).

    A workspace goal: ``candidates`` random configurations (uniform in ``[-pi, pi]^N``) pulled by
    damped Gauss-Newton steps to put the end-effector at random targets within ``(1 - depth)``
    times the centre's margin of the goal's centre (a polygon's vertex mean), each joint shifted
    by multiples of ``2 pi`` into ``bounds``; kept when the goal margin is at least ``depth``
    times the centre's and the links of ``half_widths`` are collision-free.
    A :class:`~ej_gym.task.scenario.JointBoxGoal`: its centre and uniform samples of the box shrunk
    about the centre by ``1 - depth``.
    """
    sc = scenario
    n = sc.n_links
    lo, hi = bounds if bounds is not None else (np.full(n, -math.pi), np.full(n, math.pi))
    if isinstance(sc.goal, JointBoxGoal):
        c = sc.goal.center
        half = 0.5 * (sc.goal.q_high - sc.goal.q_low) * (1.0 - depth)
        cand = np.vstack([c, c + rng.uniform(-1.0, 1.0, size=(candidates, n)) * half])
        depth_ok = np.ones(cand.shape[0], dtype=bool)
        inside = np.ones(cand.shape[0], dtype=bool)
    else:
        assert isinstance(sc.goal, WorkspaceGoal)
        region = sc.goal.region()  # the disk or convex polygon the workspace Goal equals
        target = np.asarray(
            region.center if isinstance(region, DiskRegion) else region.vertices.mean(axis=0),
            dtype=np.float64,
        )
        centre_margin = float(sc.goal.margin(target.reshape(1, 2))[0])
        seeds = rng.uniform(-math.pi, math.pi, size=(candidates, n))
        # targets spread over the disk of radius (1 - depth) * margin about the centre
        radius = (1.0 - depth) * centre_margin * np.sqrt(rng.uniform(size=candidates))
        angle = rng.uniform(0.0, 2.0 * math.pi, size=candidates)
        targets = target + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        cand = _wrap_into(_ik_configurations(sc, targets, seeds), lo, hi)
        depth_ok = sc.goal_margin(cand) >= depth * centre_margin
        inside = np.all((cand >= lo) & (cand <= hi), axis=1)
    ok = depth_ok & inside
    task = sc.task_arrays
    widths = np.ascontiguousarray(half_widths, dtype=np.float64)
    ok[ok] = ~_kn.batch_collides(
        np.ascontiguousarray(cand[ok]), task.lengths, widths, task.table, task.verts
    )
    good = cand[ok]
    order = np.argsort(np.linalg.norm(good - np.asarray(q0)[None, :], axis=1), kind="stable")
    return good[order[: int(count)]]


class OMPLDemonstrator:
    """Demonstrations from an OMPL geometric planner (the design: ``docs/api/planners.md``).

    Args:
        scenario: the task.
        planner: the name of a planner class in ``ompl.geometric``
            (:func:`geometric_planner_names`); None: the options'.
        time_limit: planning time limit per demonstration, s; None: the options'.
        inflation, goal_samples, simplify, seed_offset: as the options' fields of these names
            (positional, as before the options existed); None: the options'.
        options: the settings (:class:`~planners.demonstrator_options.OMPLDemonstratorOptions`,
            which documents each; default its defaults).
        **settings: any field of the options by name, overriding ``options``
            (``inflation=0.06``, ``certify=False``, ...).

    Attributes:
        options: the settings it was made with (every argument folded in).
        planner, time_limit, goal_samples, ...: each setting, as the options hold it;
            ``inflations``: the inflation schedule as a tuple, m; ``inflation``: the level in use.
        last_failure: why the last call returned None (None after a success).
        last_stats: statistics of the last call (also on failure, as far as it got).
        info: its capabilities (:data:`planners.registration.GEOMETRIC_INFO`: a time limit, a
            path hint, a ``certify`` switch).

    Raises:
        TypeError: a setting that is no field of the options.
        ValueError: an unknown planner name (listing the available ones) or bad settings.
    """

    info: DemonstratorInfo = GEOMETRIC_INFO

    def __init__(
        self,
        scenario: Scenario,
        planner: str | None = None,
        time_limit: float | None = None,
        inflation: float | Sequence[float] | None = None,
        goal_samples: int | None = None,
        simplify: bool | None = None,
        seed_offset: int | None = None,
        *,
        options: OMPLDemonstratorOptions | None = None,
        **settings: Any,
    ) -> None:
        positional = {
            "planner": planner, "time_limit": time_limit, "inflation": inflation,
            "goal_samples": goal_samples, "simplify": simplify, "seed_offset": seed_offset,
        }  # fmt: skip
        o = with_settings(
            OMPLDemonstratorOptions, options, "OMPLDemonstrator", settings, positional
        )
        names = geometric_planner_names()
        if o.planner not in names:
            raise ValueError(
                f"OMPLDemonstrator: unknown planner {o.planner!r}; available: {', '.join(names)}"
            )
        levels = inflation_levels(o.inflation)
        self.options = o
        self.scenario = scenario
        self.planner = o.planner
        self.time_limit = float(o.time_limit)
        self.inflations = levels
        self.goal_samples = int(o.goal_samples)
        self.simplify = bool(o.simplify)
        self.seed_offset = int(o.seed_offset)
        self.shortcut_iterations = int(o.shortcut_iterations)
        self.goal_depth = float(o.goal_depth)
        self.ik_candidates = int(o.ik_candidates)
        self.goal_pool = int(o.goal_pool)
        self._goal_pools: dict[float, np.ndarray] = {}
        self.timing = o.timing
        self.spline_refinements = int(o.spline_refinements)
        self.max_slowdowns = int(o.max_slowdowns)
        self.planner_options = dict(o.planner_options or {})
        self.check_substeps = int(o.check_substeps)
        self.attempts = int(o.attempts)
        self.optimize = bool(o.optimize)
        self.certify = bool(o.certify)
        self.certify_samples = int(o.certify_samples)
        self.last_failure: str | None = None
        self.last_stats: dict[str, Any] = {}
        joint_bounds = o.joint_bounds
        n = scenario.n_links
        self._geos = [_Geometry(scenario, level) for level in levels]
        self._use_level(0)
        if joint_bounds is None:
            self._bounds = (np.full(n, -math.pi), np.full(n, math.pi))
        else:
            lo, hi = (np.broadcast_to(np.asarray(b, dtype=np.float64), (n,)) for b in joint_bounds)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
                raise ValueError("OMPLDemonstrator: joint_bounds must be finite with low < high")
            self._bounds = (lo.copy(), hi.copy())
        self._loop: ExactClosedLoop | None = None

    def _use_level(self, k: int) -> None:
        """Plan with the ``k``-th inflation: the geometry, ``inflation`` and the motion
        resolution (the joint step, Euclidean rad, whose displacement bound is the inflation)."""
        self._geo = self._geos[k]
        self.inflation = self.inflations[k]
        self.motion_resolution = self.inflation / float(np.linalg.norm(self._geo.weights))

    # -- public --------------------------------------------------------------------------
    @property
    def takes_path_hint(self) -> bool:
        """True: :meth:`demonstrate` takes a ``path_hint`` (``info.path_hint``)."""
        return self.info.path_hint

    @property
    def description(self) -> str:
        """One line: ``OMPL <planner> (geometric)``."""
        return f"OMPL {self.planner} (geometric)"

    def demonstrate(
        self, x0: np.ndarray, rng: np.random.Generator, path_hint: np.ndarray | None = None
    ) -> Demonstration | None:
        """Plan from ``x0``'s configuration to Goal and return the checked demonstration, or None
        with :attr:`last_failure` set.

        Args:
            x0: (4N,) the initial state.
            rng: the demonstration's randomness (planner seeds, goal configurations).
            path_hint: (K, N) waypoints of an earlier path to Goal, K >= 2, rad (None: plan).
                Before any planning, the path with its first waypoint replaced by ``x0``'s
                configuration is tried: when every segment of it is collision-free with the
                first usable inflation (the check of the shortcutting) and its timed nominal
                passes the same checks as a planned one, it is the demonstration
                (``stats["reused_path"]`` True, ``planning_time`` 0, ``rng`` untouched);
                otherwise the demonstrator plans as without a hint (``stats["reused_path"]``
                False). A reused path is an ordinary nominal: synthesis certifies it from
                scratch like any other.

        Raises:
            ValueError: ``x0`` or ``path_hint`` of the wrong shape or not finite.
        """
        self.last_stats = {"planner": self.planner}
        if path_hint is not None:
            n = self.scenario.n_links
            hint = np.asarray(path_hint, dtype=np.float64)
            if hint.ndim != 2 or hint.shape[0] < 2 or hint.shape[1] != n:
                raise ValueError(
                    f"OMPLDemonstrator.demonstrate: path_hint must be (K, {n}) waypoints with "
                    f"K >= 2, got shape {hint.shape}"
                )
            if not np.all(np.isfinite(hint)):
                raise ValueError("OMPLDemonstrator.demonstrate: path_hint must be finite")
            path_hint = hint
        try:
            demo = self._demonstrate(x0, rng, path_hint)
        except DemonstrationFailure as exc:
            self.last_failure = str(exc)
            return None
        self.last_failure = None
        return demo

    def goal_configurations(self, q0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Goal configurations (K, N), nearest to ``q0`` first (``docs/api/planners.md``, Goal).

        With ``goal_pool > 0`` they are drawn from a pool of ``goal_pool`` inverse-kinematics
        candidates made once per inflation level (seeded by the level, so the same for every
        copy of the demonstrator): half of them the nearest to ``q0``, half uniform from the
        rest of the pool with ``rng``. With ``goal_pool = 0`` each call samples
        ``ik_candidates`` new ones with ``rng``.
        """
        if self.goal_pool == 0:
            return sample_goal_configurations(
                self.scenario, q0, rng, self._geo.inflated, self.goal_samples, self.goal_depth,
                self.ik_candidates, self._bounds,
            )  # fmt: skip
        key = self.inflation
        pool = self._goal_pools.get(key)
        if pool is None:
            gen = np.random.default_rng([0x60A1, round(key * 1e9)])
            pool = sample_goal_configurations(
                self.scenario, np.zeros(self.scenario.n_links), gen, self._geo.inflated,
                self.goal_pool, self.goal_depth, self.goal_pool, self._bounds,
            )  # fmt: skip
            self._goal_pools[key] = pool
        if pool.shape[0] <= self.goal_samples:
            order = np.argsort(np.linalg.norm(pool - q0[None], axis=1), kind="stable")
            return pool[order]
        order = np.argsort(np.linalg.norm(pool - q0[None], axis=1), kind="stable")
        near = self.goal_samples - self.goal_samples // 2
        rest = order[near:]
        pick = rng.choice(rest.size, size=self.goal_samples - near, replace=False)
        chosen = np.concatenate([order[:near], np.sort(rest[pick])])
        return pool[chosen]

    # -- internals -----------------------------------------------------------------------
    def _demonstrate(
        self, x0: np.ndarray, rng: np.random.Generator, path_hint: np.ndarray | None = None
    ) -> Demonstration:
        sc = self.scenario
        n = sc.n_links
        stats = self.last_stats
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"OMPLDemonstrator.demonstrate: x0 must be a finite ({4 * n},) state")
        q0 = x0[:n].copy()
        usable = [k for k, g in enumerate(self._geos) if not g.collides(q0, g.inflated)]
        if not usable:
            self._use_level(len(self._geos) - 1)
            raise DemonstrationFailure(
                f"start configuration within inflation = {self.inflations[-1]} m of an obstacle"
            )
        reasons: list[str] = []
        total = 0.0
        if path_hint is not None:
            self._use_level(usable[0])
            try:
                return self._reuse(x0, q0, path_hint, stats)
            except DemonstrationFailure as exc:
                reasons.append(f"inflation {self.inflation} m, reused path: {exc}")
        for k in usable:
            self._use_level(k)
            for attempt in range(self.attempts):
                stats.clear()
                stats.update(
                    planner=self.planner, attempt=attempt, failed_attempts=list(reasons),
                    inflation=self.inflation,
                )  # fmt: skip
                if path_hint is not None:
                    stats["reused_path"] = False
                try:
                    demo = self._attempt(x0, q0, rng, stats)
                except DemonstrationFailure as exc:
                    reasons.append(
                        f"inflation {self.inflation} m, attempt {attempt + 1}/{self.attempts}: "
                        f"{exc}"
                    )
                    total += float(stats.get("planning_time", 0.0))
                    stats["total_planning_time"] = total
                    if self.goal_pool and stats.get("goal_configurations") == 0:
                        break  # the pool is fixed: the next attempt would find none either
                    continue
                total += float(stats.get("planning_time", 0.0))
                stats["total_planning_time"] = demo.stats["total_planning_time"] = total
                return demo
        raise DemonstrationFailure("; ".join(reasons))

    def _attempt(
        self, x0: np.ndarray, q0: np.ndarray, rng: np.random.Generator, stats: dict[str, Any]
    ) -> Demonstration:
        seed = int(rng.integers(1, 2**31 - 1))
        goals = self.goal_configurations(q0, rng)
        stats["goal_configurations"] = int(goals.shape[0])
        if goals.shape[0] == 0:
            raise DemonstrationFailure(
                "no collision-free goal configuration found by inverse kinematics"
            )
        ompl_seed = (seed + self.seed_offset) % (2**31 - 2) + 1
        stats["seed"] = ompl_seed
        raw, plan = self._plan(q0, goals, ompl_seed)
        stats.update(plan)
        if raw is None:
            raise DemonstrationFailure(
                f"{self.planner}: no exact solution within {self.time_limit} s "
                f"(status {plan['status']})"
            )
        t0 = time.perf_counter()
        step = self.inflation
        path = remove_redundant(raw)
        if self.simplify:
            path, accepted = shortcut_path(
                path,
                lambda a, b: self._geo.segment_collides(a, b, step),
                rng,
                self.shortcut_iterations,
            )
            stats["shortcuts"] = accepted
        stats["simplify_time"] = time.perf_counter() - t0
        stats["raw_path_length"] = path_length(raw)
        stats["path_length"] = path_length(path)
        stats["waypoints"] = path.tolist()
        return self._signal_and_check(x0, path, stats)

    def _reuse(
        self, x0: np.ndarray, q0: np.ndarray, hint: np.ndarray, stats: dict[str, Any]
    ) -> Demonstration:
        """The demonstration along ``hint`` from ``q0`` (:meth:`demonstrate`), at the current
        inflation level; raises :class:`DemonstrationFailure` when the path collides or its
        nominal fails a check."""
        stats.clear()
        stats.update(
            planner=self.planner, attempt=0, failed_attempts=[], inflation=self.inflation,
            reused_path=True, planning_time=0.0, total_planning_time=0.0,
        )  # fmt: skip
        path = remove_redundant(np.vstack([q0[None], hint[1:]]))
        step = self.inflation
        for a, b in itertools.pairwise(path):
            if self._geo.segment_collides(a, b, step):
                raise DemonstrationFailure("a segment collides")
        stats["raw_path_length"] = stats["path_length"] = path_length(path)
        stats["waypoints"] = path.tolist()
        return self._signal_and_check(x0, path, stats)

    def _plan(
        self, q0: np.ndarray, goals: np.ndarray, seed: int
    ) -> tuple[np.ndarray | None, dict[str, Any]]:
        """Run the OMPL planner; every OMPL object lives and dies inside this call."""
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        n = self.scenario.n_links
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed))
        lo = np.minimum(self._bounds[0], np.minimum(q0, goals.min(axis=0)))
        hi = np.maximum(self._bounds[1], np.maximum(q0, goals.max(axis=0)))
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        checker, count = self._geo.checker()
        ss.setStateValidityChecker(checker)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(
            min(0.5, self.motion_resolution / space.getMaximumExtent())
        )
        motions: list[int] = [0]
        if self.planner in _EDGE_PLANNERS:
            # one compiled call per motion instead of one Python call per state along it
            check_motion, motions = self._geo.motion_checker(self.inflation)

            class _Motions(ob.MotionValidator):
                def checkMotion(self, s1: Any, s2: Any, *last_valid: Any) -> bool:
                    if last_valid:
                        raise RuntimeError("OMPLDemonstrator: checkMotion with lastValid")
                    return check_motion(s1, s2)

            validator = _Motions(si)
            si.setMotionValidator(validator)
        start = space.allocState()
        for i in range(n):
            start[i] = float(q0[i])
        ss.setStartState(start)
        goal = ob.GoalStates(si)
        if self.planner in _ONE_GOAL_PLANNERS:
            goals = goals[:1]
        for g in goals:
            st = space.allocState()
            for i in range(n):
                st[i] = float(g[i])
            goal.addState(st)
        ss.setGoal(goal)
        planner = getattr(og, self.planner)(si)
        for key, value in self.planner_options.items():
            setter = getattr(planner, f"set{key}", None)
            if setter is None:
                raise ValueError(f"OMPLDemonstrator: {self.planner} has no option {key!r}")
            setter(value)
        if not self.optimize:
            # an optimising planner stops once its path "satisfies" the objective: any path does
            objective = ob.PathLengthOptimizationObjective(si)
            objective.setCostThreshold(ob.Cost(math.inf))
            ss.setOptimizationObjective(objective)
        ss.setPlanner(planner)
        ss.setup()
        pdef = ss.getProblemDefinition()
        ptc = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(self.time_limit),
            ob.exactSolnPlannerTerminationCondition(pdef),
        )
        t0 = time.perf_counter()
        status = ss.solve(ptc)
        elapsed = time.perf_counter() - t0
        info: dict[str, Any] = {
            "planning_time": elapsed,
            "status": status.asString(),
            "validity_checks": int(count[0] + motions[0]),
        }
        if not ss.haveExactSolutionPath():
            return None, info
        states = ss.getSolutionPath().getStates()
        path = np.array([[s[i] for i in range(n)] for s in states], dtype=np.float64)
        info["raw_waypoints"] = int(path.shape[0])
        return path, info

    def _signal_and_check(
        self, x0: np.ndarray, path: np.ndarray, stats: dict[str, Any]
    ) -> Demonstration:
        """Time the path, build ``v`` and check the nominal; on a failed check or ``|v|`` above
        ``action_scale`` slow the timing down (x1.3, ``max_slowdowns`` times) while it fits in
        ``t_max``."""
        sc = self.scenario
        K, dt, steps = sc.design.K, sc.control_period, sc.max_steps
        vmax, amax = sc.max_joint_speed, sc.max_joint_acceleration
        wp = path
        spline = None
        if self.timing == "spline":
            for _ in range(self.spline_refinements + 1):
                spline = fit_rest_spline(wp, vmax, amax)
                bad = self._spline_violations(spline)
                if bad.size == 0:
                    break
                segs = np.unique(np.clip(np.searchsorted(spline.knots, bad) - 1, 0, len(wp) - 2))
                mids = 0.5 * (wp[segs] + wp[segs + 1])
                wp = np.insert(wp, segs + 1, mids, axis=0)
                spline = None
        timing = "spline" if spline is not None else "rest_to_rest"
        stats["timing"] = timing
        stats["n_waypoints"] = int((wp if spline is not None else path).shape[0])
        reasons = []
        for slow_k in range(self.max_slowdowns + 1):
            slowdown = 1.3**slow_k
            if spline is not None:
                ref = fit_rest_spline(wp, vmax, amax, slowdown) if slow_k else spline
                duration = ref.duration
            else:
                _, duration, _ = rest_to_rest_signal(path, vmax, amax, K, dt, 1, slowdown)
            stats.update(duration=float(duration), slowdown=slowdown)
            if duration > sc.t_max:
                reasons.append(
                    f"the {timing} motion takes {duration:.2f} s, more than t_max = {sc.t_max} s"
                )
                break
            if spline is not None:
                v = spline_signal(ref, K, dt, steps)
            else:
                v = rest_to_rest_signal(path, vmax, amax, K, dt, steps, slowdown)[0]
            peak = float(np.max(np.abs(v) / sc.action_scale))
            stats["peak_action"] = peak
            if peak > 1.0:
                reasons.append(f"|v| / action_scale = {peak:.3f} > 1 (slowdown {slowdown:.2f})")
                continue
            try:
                return self._check(x0, v, stats)
            except DemonstrationFailure as exc:
                reasons.append(f"{exc} (slowdown {slowdown:.2f})")
        raise DemonstrationFailure("; ".join(reasons))

    def _spline_violations(self, spline: Any) -> np.ndarray:
        """Times where the spline comes within ``inflation / 2`` of an obstacle, sampled so that
        the displacement bound between samples is ``inflation / 2`` (so the spline keeps
        ``inflation / 4`` of real clearance where none is reported)."""
        rate = float(np.sum(self._geo.weights * spline.peak_speed))  # m/s bound on point speed
        step = 0.5 * self.inflation
        m = max(2, math.ceil(spline.duration * rate / step) + 1)
        t = np.linspace(0.0, spline.duration, m)
        widths = np.ascontiguousarray(self._geo.real + 0.5 * self.inflation)
        hit = self._geo.batch_collides(spline.positions(t), widths)
        return t[hit]

    def _check(self, x0: np.ndarray, v: np.ndarray, stats: dict[str, Any]) -> Demonstration:
        from ej_gym.model.simulate import closed_loop

        if self._loop is None:
            sc = self.scenario
            self._loop = closed_loop(sc.design, sc.control_period, self.check_substeps)
        return check_nominal(
            self.scenario, self._loop, x0, v, stats, self.certify, self.certify_samples
        )


_EDGE_PLANNERS = frozenset({"RRT", "RRTConnect"})
"""Planners whose motions are checked by one compiled call per motion
(:meth:`_Geometry.motion_checker`): they call only the two-state ``checkMotion``."""

_ONE_GOAL_PLANNERS = frozenset({"PRM", "PRMstar", "LazyPRM", "LazyPRMstar", "SPARS", "SPARStwo"})
"""Planners that check for solutions in a second thread, which takes further goal states from
the goal (a validity check, a call into Python): while the planning thread holds the GIL that
deadlocks, so these get one goal state (then the second thread never calls Python)."""


def _wrap_into(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Shift each joint by multiples of 2 pi into ``[lo, hi]`` where the interval allows it (the
    arm's shape is unchanged: angles are relative)."""
    two_pi = 2.0 * math.pi
    out = lo + np.mod(q - lo, two_pi)
    return np.where((hi - lo) >= two_pi - 1e-12, out, q)
