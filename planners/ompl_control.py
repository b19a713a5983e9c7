"""Demonstrations from OMPL's control planners with sampled controls, in the linear coordinates
(registered as ``kinodynamic-control``; the ``kinodynamic`` demonstrator, which steers exactly, is
:mod:`planners.kinodynamic`).

The state space, the two control parameterisations (``control``), validity, the Goal test and the
demonstration: ``docs/api/planners.md#kinodynamic-planning-with-sampled-controls``.
"""

from __future__ import annotations

import math
import re
import time
from typing import Any, cast

import numpy as np

from ej_gym.demonstrators.info import DemonstratorInfo
from ej_gym.demonstrators.nominal_checks import DemonstrationFailure, check_nominal
from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.model.simulate import ExactClosedLoop, block_to_flat, closed_loop
from ej_gym.task.geometry import DiskRegion, WorkspaceGoal
from ej_gym.task.scenario import JointBoxGoal, Scenario
from planners import kernels as _kn
from planners.demonstrator_options import KinodynamicDemonstratorOptions, with_settings
from planners.ompl_geometric import sample_goal_configurations
from planners.registration import CONTROL_INFO

__all__ = ["KinodynamicDemonstrator", "KinodynamicDemonstratorOptions", "control_planner_names"]

_ONE_SI_ARG = re.compile(
    r"^__init__\(self, (\w+: )?ompl\._ompl\.control\.SpaceInformation(, /)?\) -> None"
)


def control_planner_names() -> list[str]:
    """Names of the planner classes in ``ompl.control`` that construct from a SpaceInformation
    alone (``oc.SST`` has no constructor in the 2.0.1 bindings; the Syclop planners need a
    decomposition)."""
    from ompl import base as ob
    from ompl import control as oc

    names = []
    for name in dir(oc):
        obj = getattr(oc, name)
        if not (isinstance(obj, type) and issubclass(obj, ob.Planner)):
            continue
        init_doc = cast(Any, obj).__init__.__doc__  # the pybind11 overloads' signatures
        if _ONE_SI_ARG.match(init_doc or ""):
            names.append(name)
    return sorted(names)


class KinodynamicDemonstrator:
    """Demonstrations from an OMPL control planner with ``v`` as the control (the design:
    ``docs/api/planners.md#kinodynamic-planning-with-sampled-controls``).

    Args:
        scenario: the task.
        time_limit: planning time limit per demonstration, s; None: the options'.
        options: the settings
            (:class:`~planners.demonstrator_options.KinodynamicDemonstratorOptions`, which
            documents each; default its defaults).
        **settings: any field of the options by name, overriding ``options``
            (``planner="RRT"``, ``control="v"``, ...).

    Attributes:
        options: the settings it was made with (every argument folded in).
        planner, time_limit, goal_samples, ...: each setting, as the options hold it;
            ``settle_periods``: ``settle_time`` in control periods.
        last_failure: why the last call returned None (None after a success).
        last_stats: statistics of the last call.
        info: its capabilities (:data:`planners.registration.CONTROL_INFO`).

    Raises:
        TypeError: a setting that is no field of the options.
        ValueError: an unknown planner (listing the available ones) or bad settings.
    """

    info: DemonstratorInfo = CONTROL_INFO

    def __init__(
        self,
        scenario: Scenario,
        time_limit: float | None = None,
        *,
        options: KinodynamicDemonstratorOptions | None = None,
        **settings: Any,
    ) -> None:
        o = with_settings(
            KinodynamicDemonstratorOptions, options, "KinodynamicDemonstrator", settings,
            {"time_limit": time_limit},
        )  # fmt: skip
        names = control_planner_names()
        if o.planner not in names:
            raise ValueError(
                f"KinodynamicDemonstrator: unknown planner {o.planner!r}; available: "
                f"{', '.join(names)}"
            )
        control = o.control
        self.options = o
        self.control = control
        self.certify = bool(o.certify)
        self.certify_samples = int(o.certify_samples)
        self.scenario = scenario
        self.time_limit = float(o.time_limit)
        self.control_duration = (int(o.control_duration[0]), int(o.control_duration[1]))
        self.planner = o.planner
        self.inflation = float(o.inflation)
        self.goal_depth = float(o.goal_depth)
        self.goal_samples = int(o.goal_samples)
        self.basin = float(o.basin)
        self.settle_periods = max(1, round(float(o.settle_time) / scenario.control_period))
        self.settle_tries = int(o.settle_tries)
        self.goal_bias = float(o.goal_bias)
        self.derivative_bounds = tuple(float(b) for b in o.derivative_bounds)
        self.derivative_weight = float(o.derivative_weight)
        self.control_fraction = float(o.control_fraction)
        self.time_dimension = bool(o.time_dimension)
        self.time_weight = float(o.time_weight)
        self.propagation_substeps = int(o.propagation_substeps)
        self.check_substeps = int(o.check_substeps)
        self.seed_offset = int(o.seed_offset)
        self.last_failure: str | None = None
        self.last_stats: dict[str, Any] = {}
        n = scenario.n_links
        self._n = n
        amax = np.asarray(scenario.max_joint_acceleration, dtype=np.float64)
        jerk = 10.0 * amax if o.jerk_scale is None else np.broadcast_to(o.jerk_scale, (n,))
        units = [np.asarray(scenario.max_joint_speed, dtype=np.float64), amax, jerk]
        w = self.derivative_weight
        scaled = [u * b / w for u, b in zip(units, self.derivative_bounds, strict=True)]
        self._zscale = np.ascontiguousarray(np.concatenate([np.ones(n), *scaled]))
        design = scenario.design
        dt = scenario.control_period
        taus = dt * np.arange(1, self.propagation_substeps + 1) / self.propagation_substeps
        sub_phi, sub_gamma = block_to_flat(*design.discretize(taus))  # (S, 4N, 4N), (S, 4N, N)
        taus = dt * np.arange(1, int(o.settle_substeps) + 1) / int(o.settle_substeps)
        hold_phi, hold_gamma = block_to_flat(*design.discretize(taus))
        self._xsub_phi = np.ascontiguousarray(hold_phi)
        self._xsub_gamma = np.ascontiguousarray(hold_gamma)
        inv = 1.0 / self._zscale
        self._sub_phi = np.ascontiguousarray(
            inv[None, :, None] * sub_phi * self._zscale[None, None]
        )
        self._sub_gamma = np.ascontiguousarray(inv[None, :, None] * sub_gamma)
        self._hold_gain = np.ascontiguousarray(design.K[:, 0], dtype=np.float64)
        # the input of a period from the control c and the period's start: v = F xi + G c
        idx = np.arange(n)
        self._F = np.zeros((n, 4 * n))
        if control == "v":
            self._G = np.eye(n)
            self._cmax = self.control_fraction * np.asarray(scenario.action_scale, dtype=float)
        else:
            # v = -K xi + w with w = -a0 (dq - u) - a1 ddq - a2 dddq: a velocity servo with a
            # triple pole at -servo_bandwidth, evaluated at the period's start
            p = float(o.servo_bandwidth)
            servo = np.array([0.0, -(p**3), -3.0 * p**2, -3.0 * p])
            for k in range(4):
                self._F[idx, k * n + idx] = -design.K[:, k] + servo[k]
            self._G = np.eye(n) * p**3
            self._cmax = self.control_fraction * np.asarray(scenario.max_joint_speed, dtype=float)
        self._Fz = np.ascontiguousarray(self._F * self._zscale[None, :])
        self._vclip = np.ascontiguousarray(
            np.broadcast_to(np.asarray(scenario.action_scale, dtype=np.float64), (n,))
        )
        task = scenario.task_arrays.inflated(self.inflation)
        self._lengths, self._inflated, self._table, self._verts = task[:4]
        self._gkind, self._gdata, self._gverts = task.goal_kind, task.goal_data, task.goal_verts
        self._lever = task.lever
        self._P = np.ascontiguousarray(design.P, dtype=np.float64)
        self._gain = np.ascontiguousarray(design.joint_deviation_gain, dtype=np.float64)
        goal = scenario.goal
        if isinstance(goal, JointBoxGoal):
            self._required = self.goal_depth * 0.5 * float(np.min(goal.q_high - goal.q_low))
        else:
            assert isinstance(goal, WorkspaceGoal)
            region = goal.region()  # the disk or convex polygon the workspace Goal equals
            if isinstance(region, DiskRegion):
                self._required = self.goal_depth * float(region.radius)
            else:
                centre = region.vertices.mean(axis=0).reshape(1, 2)
                self._required = self.goal_depth * float(region.margin(centre)[0])
        self._goals = np.zeros((0, n))
        self._loop: ExactClosedLoop | None = None

    # -- public --------------------------------------------------------------------------
    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """Plan controls from ``x0`` to a safely settling state; the checked demonstration, or
        None with :attr:`last_failure` set."""
        self.last_stats = {"planner": f"control.{self.planner}"}
        try:
            demo = self._demonstrate(x0, rng)
        except DemonstrationFailure as exc:
            self.last_failure = str(exc)
            return None
        self.last_failure = None
        return demo

    def goal_distance(self, xi: np.ndarray, goals: np.ndarray | None = None) -> tuple[float, int]:
        """``(shortfall, h)`` of the goal at ``xi`` (:func:`planners.kernels.settle_distance`):
        ``(0, -2)`` when the hold at ``xi``'s own configuration is proven safe, ``(0, g)`` for the
        hold at row g of ``goals`` (default: the last demonstration's goal configurations), else
        a positive shortfall and -1."""
        goals = self._goals if goals is None else np.ascontiguousarray(goals, dtype=np.float64)
        xi = np.ascontiguousarray(xi, dtype=np.float64)
        short, g = _kn.settle_distance(
            xi, goals, self.basin, self.settle_tries,
            (self._hold_gain, self._xsub_phi, self._xsub_gamma, self.settle_periods),
            (self._lengths, self._inflated, self._table, self._verts),
            (self._gkind, self._gdata, self._gverts, self._required),
            (self._P, self._gain, self._lever),
        )  # fmt: skip
        return float(short), int(g)

    # -- internals -----------------------------------------------------------------------
    def _demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration:
        sc = self.scenario
        n = self._n
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"KinodynamicDemonstrator: x0 must be a finite ({4 * n},) state")
        xi0 = sc.dynamics.xi(x0)
        joints = np.empty((n + 1, 2))
        if _kn.state_collides(
            np.ascontiguousarray(xi0[:n]), self._lengths, self._inflated, self._table,
            self._verts, joints,
        ):  # fmt: skip
            raise DemonstrationFailure(
                f"start configuration within inflation = {self.inflation} m of an obstacle"
            )
        seed = (int(rng.integers(1, 2**31 - 1)) + self.seed_offset) % (2**31 - 2) + 1
        self.last_stats["seed"] = seed
        goals = sample_goal_configurations(
            sc, xi0[:n], rng, self._inflated, self.goal_samples, max(self.goal_depth, 0.5)
        )
        self._goals = np.ascontiguousarray(goals)
        self.last_stats["goal_configurations"] = int(goals.shape[0])
        if goals.shape[0] == 0:
            raise DemonstrationFailure(
                "no collision-free goal configuration found by inverse kinematics"
            )
        controls, steps, target, info = self._plan(xi0, seed)
        self.last_stats.update(info)
        if controls is None or steps is None or target is None:  # None together: no solution
            raise DemonstrationFailure(
                f"control.{self.planner}: no exact solution within {self.time_limit} s "
                f"(status {info['status']}, goal shortfall {info['goal_gap']:.3g})"
            )
        total = int(np.sum(steps))
        if total > sc.max_steps:
            raise DemonstrationFailure(
                f"the planned motion takes {total} periods, more than max_steps = {sc.max_steps}"
            )
        hold = -self._hold_gain * target
        v = np.vstack(
            [self._replay(xi0, controls, steps), np.tile(hold, (sc.max_steps - total, 1))]
        )
        self.last_stats["duration"] = total * sc.control_period
        self.last_stats["n_controls"] = int(controls.shape[0])
        self.last_stats["hold_target"] = target.tolist()
        peak = float(np.max(np.abs(v) / sc.action_scale))
        self.last_stats["peak_action"] = peak
        if peak > 1.0:
            raise DemonstrationFailure(f"the hold needs |v| / action_scale = {peak:.3f} > 1")
        return self._check(x0, xi0, v)

    def _plan(
        self, xi0: np.ndarray, seed: int
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, dict[str, Any]]:
        """Run the control planner; every OMPL object lives and dies inside this call.

        Returns ``(controls (M, N), periods (M,), hold target (N,), info)``, or ``(None, None,
        None, info)`` when no exact solution was found."""
        from ompl import base as ob
        from ompl import control as oc
        from ompl import util as ou

        sc = self.scenario
        n = self._n
        nx = 4 * n
        has_time = self.time_dimension
        dim = nx + (1 if has_time else 0)
        dt = sc.control_period
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed))
        z0 = np.zeros(dim)
        z0[:nx] = xi0 / self._zscale
        lo = np.empty(dim)
        hi = np.empty(dim)
        lo[:n] = np.minimum(-math.pi, z0[:n])
        hi[:n] = np.maximum(math.pi, z0[:n])
        w = self.derivative_weight
        lo[n:nx] = np.minimum(-w, z0[n:nx])
        hi[n:nx] = np.maximum(w, z0[n:nx])
        tw = self.time_weight
        t_last = sc.max_steps * dt * tw
        if has_time:
            lo[nx], hi[nx] = 0.0, sc.max_steps * dt * tw
        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        for i in range(dim):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        # the projection of the cell-based planners (KPIECE1, ...): the first joint angles
        comps = list(range(min(n, 3)))
        space.registerDefaultProjection(
            ob.RealVectorOrthogonalProjectionEvaluator(space, [0.1] * len(comps), comps)
        )
        cspace = oc.RealVectorControlSpace(space, n)
        cbounds = ob.RealVectorBounds(n)
        for i in range(n):
            cbounds.setLow(i, float(-self._cmax[i]))
            cbounds.setHigh(i, float(self._cmax[i]))
        cspace.setBounds(cbounds)
        ss = oc.SimpleSetup(cspace)

        zb = np.empty(dim)
        zx = zb[:nx]
        zq = zb[:n]
        out = np.empty(dim)
        ox = out[:nx]
        cb = np.empty(n)
        vb = np.empty(n)
        Fz, G, vclip = self._Fz, self._G, self._vclip
        idx_d = range(dim)
        idx_n = range(n)
        lengths, widths, table, verts = self._lengths, self._inflated, self._table, self._verts
        sub_phi, sub_gamma = self._sub_phi, self._sub_gamma
        kernel = _kn.propagate_checked
        collides = _kn.state_collides
        joints = np.empty((n + 1, 2))
        counts = {"validity_checks": 0, "propagations": 0, "goal_checks": 0}
        t_step = dt * tw

        def propagate(start: Any, control: Any, duration: float, result: Any) -> None:
            for i in idx_d:
                zb[i] = start[i]
            for i in idx_n:
                cb[i] = control[i]
            periods = max(1, round(duration / dt))
            counts["propagations"] += periods
            for _ in range(periods):
                ok = kernel(
                    zx, cb, Fz, G, vclip, vb, sub_phi, sub_gamma, lengths, widths, table, verts,
                    ox,
                )  # fmt: skip
                if has_time:
                    out[nx] = zb[nx] + t_step
                zb[:] = out
                if not ok:
                    break
            for i in idx_d:
                result[i] = float(zb[i])

        def is_valid(state: Any) -> bool:
            counts["validity_checks"] += 1
            for i in idx_d:
                zb[i] = state[i]
            if not np.all((zb >= lo) & (zb <= hi)):  # NaN fails too
                return False
            return not collides(zq, lengths, widths, table, verts, joints)

        ss.setStateValidityChecker(is_valid)
        ss.setStatePropagator(propagate)
        si = ss.getSpaceInformation()
        si.setPropagationStepSize(dt)
        si.setMinMaxControlDuration(*self.control_duration)

        demo = self
        goals = self._goals
        zscale = self._zscale
        gbuf = np.empty(dim)
        goal_rng = np.random.default_rng(seed)

        def shortfall(state: Any) -> tuple[float, int]:
            for i in idx_d:
                gbuf[i] = state[i]
            if not np.all(np.isfinite(gbuf)):
                return math.inf, -1
            return demo.goal_distance(gbuf[:nx] * zscale, goals)

        class SettleGoal(ob.GoalSampleableRegion):
            def distanceGoal(self, state: Any) -> float:
                counts["goal_checks"] += 1
                return shortfall(state)[0]

            def sampleGoal(self, state: Any) -> None:
                # a rest state at a goal configuration (a target for the goal bias)
                q = goals[int(goal_rng.integers(goals.shape[0]))]
                for i in idx_d:
                    state[i] = float(q[i]) if i < n else 0.0
                if has_time:
                    state[nx] = float(goal_rng.uniform(0.0, t_last))

            def maxSampleCount(self) -> int:
                return int(goals.shape[0])

        goal = SettleGoal(si)
        goal.setThreshold(1e-9)  # distanceGoal is exactly 0 in the goal
        start = space.allocState()
        for i in idx_d:
            start[i] = float(z0[i])
        ss.setStartState(start)
        ss.setGoal(goal)
        planner = getattr(oc, self.planner)(si)
        if hasattr(planner, "setGoalBias"):
            planner.setGoalBias(self.goal_bias)
        ss.setPlanner(planner)
        ss.setup()
        pdef = ss.getProblemDefinition()
        ptc = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(self.time_limit),
            ob.exactSolnPlannerTerminationCondition(pdef),
        )
        t0 = time.perf_counter()
        status = ss.solve(ptc)
        info: dict[str, Any] = {"planning_time": time.perf_counter() - t0, **counts}
        info["status"] = status.asString()
        info["goal_gap"] = float(pdef.getSolutionDifference())
        if not pdef.hasExactSolution():
            return None, None, None, info
        path = ss.getSolutionPath()
        m = path.getControlCount()
        controls = np.array([[path.getControl(k)[i] for i in idx_n] for k in range(m)])
        steps = np.array([max(1, round(path.getControlDuration(k) / dt)) for k in range(m)])
        last = path.getState(path.getStateCount() - 1)
        _, g = shortfall(last)
        info["path_states"] = int(path.getStateCount())
        if g == -1:
            return None, None, None, info
        target = np.array([last[i] for i in idx_n]) if g == -2 else goals[g].copy()
        return controls.reshape(m, n), steps.astype(np.int64), target, info

    def _replay(self, xi0: np.ndarray, controls: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The input per period, ``v_k = clip(F xi_k + G c)``, along the exact rollout."""
        sc = self.scenario
        if self._loop is None:
            self._loop = closed_loop(sc.design, sc.control_period, self.check_substeps)
        xi = np.array(xi0, dtype=np.float64)
        out = []
        for c, k in zip(controls, steps, strict=True):
            for _ in range(int(k)):
                v = np.clip(self._F @ xi + self._G @ c, -self._vclip, self._vclip)
                out.append(v)
                xi = self._loop.step(xi, v)
        return np.array(out).reshape(-1, self._n)

    def _check(self, x0: np.ndarray, xi0: np.ndarray, v: np.ndarray) -> Demonstration:
        """Simulate the nominal exactly and check it (:func:`check_nominal`)."""
        sc = self.scenario
        if self._loop is None:
            self._loop = closed_loop(sc.design, sc.control_period, self.check_substeps)
        return check_nominal(
            sc, self._loop, x0, v, self.last_stats, self.certify, self.certify_samples
        )
