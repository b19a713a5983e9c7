"""The settings of the OMPL demonstrators, one frozen dataclass each.

:class:`OMPLDemonstratorOptions` (:class:`~planners.ompl_geometric.OMPLDemonstrator`),
:class:`SteeringDemonstratorOptions` (:class:`~planners.kinodynamic.SteeringDemonstrator`) and
:class:`KinodynamicDemonstratorOptions` (:class:`~planners.ompl_control.KinodynamicDemonstrator`)
hold every setting with its default and check, on construction, each one that needs neither the
scenario nor OMPL (``ValueError`` naming the field); the demonstrator checks the rest. A
demonstrator takes ``options=`` and any field by keyword (a keyword overrides the options), so
``SteeringDemonstrator(scenario, time_limit=2.0)`` and
``SteeringDemonstrator(scenario, options=SteeringDemonstratorOptions(time_limit=2.0))`` are the
same demonstrator. This module imports neither OMPL nor the compiled kernels.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "DEFAULT_INFLATIONS",
    "KinodynamicDemonstratorOptions",
    "OMPLDemonstratorOptions",
    "SteeringDemonstratorOptions",
    "inflation_levels",
    "with_settings",
]

DEFAULT_INFLATIONS: tuple[float, ...] = (0.2, 0.12, 0.06, 0.02)
"""The default inflation schedule of the geometric and the steering demonstrators, m (largest
first)."""

_Options = TypeVar("_Options")


def with_settings(
    kind: type[_Options],
    options: _Options | None,
    owner: str,
    settings: Mapping[str, Any],
    named: Mapping[str, Any] | None = None,
) -> _Options:
    """``options`` (default ``kind()``) with the fields named in ``settings`` and ``named``
    replaced; the None values of ``named`` (a demonstrator's positional parameters, whose
    default None means "from the options") are left out.

    Raises:
        TypeError: ``options`` not a ``kind``, or a setting that is no field of ``kind`` (the
            message names it, ``owner`` and the fields).
        ValueError: a field out of its range (the options' own checks).
    """
    base = kind() if options is None else options
    if not isinstance(base, kind):
        raise TypeError(f"{owner}: options must be a {kind.__name__}, got {type(options)!r}")
    fields = {f.name for f in dataclasses.fields(kind)}  # type: ignore[arg-type]
    unknown = sorted(set(settings) - fields)
    if unknown:
        raise TypeError(
            f"{owner}: unknown setting {unknown[0]!r} (the settings are the fields of "
            f"{kind.__name__}: {', '.join(sorted(fields))})"
        )
    changes = {**settings, **{k: v for k, v in (named or {}).items() if v is not None}}
    return dataclasses.replace(base, **changes) if changes else base  # type: ignore[type-var]


def inflation_levels(inflation: Any) -> tuple[float, ...]:
    """The inflation schedule as a decreasing tuple of positive floats, m.

    Raises:
        ValueError: not numbers, not finite and positive, or not decreasing.
    """
    raw = [inflation] if np.ndim(inflation) == 0 else list(inflation)
    try:
        levels = tuple(float(v) for v in raw)
    except (TypeError, ValueError):
        msg = f"OMPLDemonstrator: inflation must be numbers, got {inflation!r}"
        raise ValueError(msg) from None
    if not levels or not all(math.isfinite(v) and v > 0 for v in levels):
        raise ValueError(f"OMPLDemonstrator: inflation must be > 0 (m), got {inflation}")
    if any(b >= a for a, b in itertools.pairwise(levels)):
        raise ValueError(f"OMPLDemonstrator: inflation levels must decrease, got {inflation}")
    return levels


def _frozen_inflation(options: Any) -> None:
    """Check ``options.inflation`` and keep a sequence of levels as a tuple."""
    inflation_levels(options.inflation)
    if np.ndim(options.inflation) != 0:
        object.__setattr__(options, "inflation", tuple(options.inflation))


def _positive_time(owner: str, name: str, value: Any) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{owner}: {name} must be > 0, got {value}")


@dataclasses.dataclass(frozen=True)
class OMPLDemonstratorOptions:
    """The settings of :class:`~planners.ompl_geometric.OMPLDemonstrator`.

    Attributes:
        planner: the name of a planner class in ``ompl.geometric`` (``RRT``, ``RRTConnect``,
            ``RRTstar``, ``PRM``, ``BITstar``, ``KPIECE1``, ...:
            :func:`~planners.ompl_geometric.geometric_planner_names`; checked by the
            demonstrator).
        time_limit: planning time limit per demonstration, s.
        inflation: added to every link half-width for the planner's validity checks, m (> 0);
            or a sequence of such values, tried largest first: a demonstration uses the largest
            one whose inflated links are collision-free at the start, and falls back to the next
            when all its planning attempts fail. Clearance is what the certificate's radius is
            made of, so the default starts large.
        goal_samples: number of goal configurations given to the planner.
        simplify: shortcut the planner's path (random shortcuts, ``shortcut_iterations``).
        seed_offset: added to the OMPL seed drawn from ``rng`` (distinct streams for the same
            rng).
        shortcut_iterations: attempts of the shortcutting.
        goal_depth: in (0, 1]: how deep in Goal the goal configurations are (fraction of the
            centre's margin).
        ik_candidates: random seeds of the inverse kinematics per demonstration (with
            ``goal_pool = 0``).
        goal_pool: inverse-kinematics candidates computed once per inflation level and reused
            by every demonstration (0: new candidates every demonstration); see
            :meth:`~planners.ompl_geometric.OMPLDemonstrator.goal_configurations`.
        timing: ``"spline"`` (one degree-7 C6 spline, rest at both ends; falls back to
            rest-to-rest segments when it cannot be made collision-free) or ``"rest_to_rest"``
            (smootherstep segments, stopping at every waypoint: exactly the planned polyline).
        spline_refinements: how many times the spline's waypoints are densified (midpoints of the
            segments where it came within ``inflation / 2`` of an obstacle) before the fallback.
        max_slowdowns: retries with a slower timing (x1.3 each) when ``|v|`` exceeds
            ``action_scale``.
        joint_bounds: ``(low, high)`` (N,) arrays overriding the state-space bounds, rad
            (checked by the demonstrator, which knows N).
        planner_options: ``{"Range": 0.5, ...}``: each calls ``planner.set<Name>(value)``.
        check_substeps: sub-samples per control period of the nominal's collision check.
        attempts: planning attempts per demonstration (each with a new seed from ``rng``, new
            goal configurations and a new time limit) until one gives a valid nominal.
        optimize: let optimising planners (RRTstar, BITstar, ...) improve their path for the
            whole time limit (not reproducible); by default every planner stops at its first
            exact solution (a path-length objective with an infinite cost threshold).
        certify: also require a certificate with ``delta > 0``
            (:func:`ej_gym.certificates.rollout.certify_rollout`, ``certify_samples`` geometry
            samples per period); its radius is ``stats["delta"]``. A valid nominal that only a
            finer certificate resolves (fast motion near an obstacle) is retried slower.
        certify_samples: the certificate's geometry samples per period.

    Raises:
        ValueError: a setting out of its range (the message names it).
    """

    planner: str = "RRTConnect"
    time_limit: float = 1.0
    inflation: float | Sequence[float] = DEFAULT_INFLATIONS
    goal_samples: int = 16
    simplify: bool = True
    seed_offset: int = 0
    shortcut_iterations: int = 200
    goal_depth: float = 0.5
    ik_candidates: int = 512
    goal_pool: int = 4096
    timing: str = "spline"
    spline_refinements: int = 4
    max_slowdowns: int = 3
    joint_bounds: tuple[np.ndarray, np.ndarray] | None = None
    planner_options: Mapping[str, Any] | None = None
    check_substeps: int = 8
    attempts: int = 3
    optimize: bool = False
    certify: bool = True
    certify_samples: int = 8

    def __post_init__(self) -> None:
        owner = "OMPLDemonstrator"
        _positive_time(owner, "time_limit", self.time_limit)
        _frozen_inflation(self)
        if int(self.goal_samples) < 1:
            raise ValueError(f"{owner}: goal_samples must be >= 1, got {self.goal_samples}")
        if not 0 < self.goal_depth <= 1:
            raise ValueError(f"{owner}: goal_depth must be in (0, 1], got {self.goal_depth}")
        if self.timing not in ("spline", "rest_to_rest"):
            raise ValueError(
                f"{owner}: timing must be 'spline' or 'rest_to_rest', got {self.timing!r}"
            )
        if isinstance(self.goal_pool, bool) or int(self.goal_pool) < 0:
            raise ValueError(f"{owner}: goal_pool must be an integer >= 0: {self.goal_pool}")
        if int(self.attempts) < 1:
            raise ValueError(f"{owner}: attempts must be >= 1, got {self.attempts}")


@dataclasses.dataclass(frozen=True)
class SteeringDemonstratorOptions:
    """The settings of :class:`~planners.kinodynamic.SteeringDemonstrator`.

    Attributes:
        planner: an ``ompl.geometric`` planner class name
            (:func:`~planners.ompl_geometric.geometric_planner_names`; checked by the
            demonstrator) run with the steered motions; ``RRTConnect`` or ``RRT`` suit directed
            motions best.
        time_limit: the planning time budget of one demonstration, s, over all its attempts
            (the planner's own time; shortcutting, retiming and the checks come on top).
        inflation: added to every link half-width for the planner's checks, m; or a decreasing
            sequence tried largest first (the largest whose links are clear at the start).
        attempt_time: the time limit of one attempt before the last inflation level, s
            (default a tenth of ``time_limit``); the last level's attempts share what is left.
        goal_samples: goal configurations given to the planner per attempt.
        goal_depth: in (0, 1]: how deep in the Goal the goal configurations are.
        goal_pool: inverse-kinematics candidates made once per inflation level (0: new ones per
            attempt).
        attempts: planning attempts per inflation level.
        metric_time: ``tau`` of the metric, s.
        sample_fractions: the share of the speed, acceleration and jerk bounds sampled.
        max_jerk: the jerk bound, rad/s^3 ((N,) or a number; None: none, then the jerk is
            sampled within ``10 max_joint_acceleration`` per second).
        speed_fraction: the share of the scenario's speed and acceleration bounds a motion may
            use (in (0, 1]; checked with the scenario's bounds).
        max_segment_time: the longest steered motion, s (default ``t_max``).
        substeps: collision sub-samples per control period of every motion (the certificate's).
        shortcut: shortcut the planned path with steered motions.
        retime: pass through the path's inner states faster
            (:meth:`~planners.kinodynamic.SteeringDemonstrator._retime`); segments longer than
            ``split_time`` are split at their middle state first.
        split_time: the longest segment left whole by the retiming, s.
        smoothing_iterations: random shortcuts of the timed trajectory
            (:meth:`~planners.kinodynamic.SteeringDemonstrator._smooth`).
        lever_weighted: inflate link ``k`` by the level times ``max(lever_floor, L_k / L_N)``
            (``L_k`` the sum of the lever arms that move it), else by the level alone.
        lever_floor: in [0, 1]: the least share of the level a link is inflated by.
        planner_options: ``{"Range": 2.0, ...}``: each calls ``planner.set<Name>(value)``.
        seed_offset: added to the OMPL seed drawn from ``rng``.
        certify: also require a certificate with ``delta > 0``.
        certify_samples: the certificate's sub-samples per period.

    Raises:
        ValueError: a setting out of its range (the message names it).
    """

    planner: str = "RRTConnect"
    time_limit: float = 5.0
    inflation: float | Sequence[float] = DEFAULT_INFLATIONS
    attempt_time: float | None = None
    goal_samples: int = 16
    goal_depth: float = 0.5
    goal_pool: int = 4096
    attempts: int = 2
    metric_time: float = 0.5
    sample_fractions: tuple[float, float, float] = (0.3, 0.1, 0.0)
    max_jerk: float | np.ndarray | None = None
    speed_fraction: float = 1.0
    max_segment_time: float | None = None
    substeps: int = 8
    shortcut: bool = True
    retime: bool = True
    split_time: float = 1.0
    smoothing_iterations: int = 60
    lever_weighted: bool = True
    lever_floor: float = 0.25
    planner_options: Mapping[str, Any] | None = None
    seed_offset: int = 0
    certify: bool = True
    certify_samples: int = 8

    def __post_init__(self) -> None:
        owner = "SteeringDemonstrator"
        _positive_time(owner, "time_limit", self.time_limit)
        if not 0 < self.goal_depth <= 1:
            raise ValueError(f"{owner}: goal_depth must be in (0, 1], got {self.goal_depth}")
        fractions = tuple(float(f) for f in self.sample_fractions)
        if len(fractions) != 3 or not all(0 <= f <= 1 for f in fractions):
            raise ValueError(
                f"{owner}: sample_fractions must be three numbers in [0, 1], got "
                f"{self.sample_fractions}"
            )
        object.__setattr__(self, "sample_fractions", fractions)
        _positive_time(owner, "metric_time", self.metric_time)
        for name in ("goal_samples", "attempts", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{owner}: {name} must be an integer >= 1: {value!r}")
        if isinstance(self.goal_pool, bool) or int(self.goal_pool) < 0:
            raise ValueError(f"{owner}: goal_pool must be an integer >= 0: {self.goal_pool}")
        attempt = 0.1 * self.time_limit if self.attempt_time is None else self.attempt_time
        if not (math.isfinite(attempt) and attempt > 0):
            raise ValueError(f"{owner}: attempt_time must be > 0, got {self.attempt_time}")
        _frozen_inflation(self)
        _positive_time(owner, "split_time", self.split_time)
        if isinstance(self.smoothing_iterations, bool) or int(self.smoothing_iterations) < 0:
            raise ValueError(
                f"{owner}: smoothing_iterations must be >= 0: {self.smoothing_iterations}"
            )
        if not 0 <= float(self.lever_floor) <= 1:
            raise ValueError(f"{owner}: lever_floor must be in [0, 1]: {self.lever_floor}")


@dataclasses.dataclass(frozen=True)
class KinodynamicDemonstratorOptions:
    """The settings of :class:`~planners.ompl_control.KinodynamicDemonstrator` (the control
    parameterisations and the Goal test are described in ``docs/api/planners.md``).

    Attributes:
        time_limit: planning time limit per demonstration, s.
        control_duration: ``(min, max)`` control periods one sampled control is held.
        planner: a planner class of ``ompl.control``
            (:func:`~planners.ompl_control.control_planner_names`; checked by the demonstrator).
        inflation: added to every link half-width for the planner's checks, m.
        goal_depth: in (0, 1]: the goal margin the settled arm keeps, as a fraction of the
            margin of the goal's centre.
        goal_samples: goal configurations (hold targets) per demonstration.
        basin: max-norm distance (rad) from a goal configuration within which the hold to it is
            tried.
        settle_time: simulated hold before the CAF bound takes over, s.
        settle_tries: goal configurations tried per state (nearest first).
        goal_bias: the planner's goal bias (fraction of samples drawn from the goal).
        derivative_bounds: ``(speed, acceleration, jerk)`` bounds, in units of
            ``max_joint_speed``, ``max_joint_acceleration`` and ``jerk_scale``.
        jerk_scale: (N,) or scalar, rad/s^3; default ``10 * max_joint_acceleration`` (1/s).
        derivative_weight: the scaled extent of each derivative bound (a joint angle counts
            1 per rad), i.e. the metric's weight on velocities, accelerations and jerks.
        control_fraction: the control box is ``control_fraction * action_scale`` (1: the whole
            action range).
        time_dimension: plan with the elapsed time as a state dimension (bounded by ``t_max``).
        time_weight: the time dimension's units per s.
        propagation_substeps: collision sub-samples per period while planning.
        check_substeps: sub-samples per period of the final nominal check.
        seed_offset: added to the OMPL seed drawn from ``rng``.
        control: ``"velocity"`` (a joint-velocity command through a velocity servo) or ``"v"``
            (the input itself).
        servo_bandwidth: the velocity servo's triple pole, rad/s (``control="velocity"``).
        settle_substeps: collision sub-samples per period of the simulated hold.
        certify: also require a certificate with ``delta > 0``
            (:func:`ej_gym.demonstrators.nominal_checks.check_nominal`).
        certify_samples: the certificate's sub-samples per period.

    Raises:
        ValueError: a setting out of its range (the message names it).
    """

    time_limit: float = 10.0
    control_duration: tuple[int, int] = (1, 10)
    planner: str = "RRT"
    inflation: float = 0.02
    goal_depth: float = 0.25
    goal_samples: int = 32
    basin: float = 0.6
    settle_time: float = 2.5
    settle_tries: int = 3
    goal_bias: float = 0.2
    derivative_bounds: tuple[float, float, float] = (2.0, 2.0, 2.0)
    jerk_scale: float | np.ndarray | None = None
    derivative_weight: float = 0.2
    control_fraction: float = 1.0
    time_dimension: bool = True
    time_weight: float = 0.5
    propagation_substeps: int = 4
    check_substeps: int = 8
    seed_offset: int = 0
    control: str = "velocity"
    servo_bandwidth: float = 8.0
    settle_substeps: int = 2
    certify: bool = True
    certify_samples: int = 8

    def __post_init__(self) -> None:
        owner = "KinodynamicDemonstrator"
        lo_d, hi_d = (int(c) for c in self.control_duration)
        if not 1 <= lo_d <= hi_d:
            raise ValueError(
                f"{owner}: control_duration must be 1 <= min <= max periods, "
                f"got {self.control_duration}"
            )
        _positive_time(owner, "time_limit", self.time_limit)
        if not 0 < self.goal_depth <= 1:
            raise ValueError(f"{owner}: goal_depth must be in (0, 1], got {self.goal_depth}")
        if not 0 < self.control_fraction <= 1:
            raise ValueError(f"{owner}: control_fraction must be in (0, 1]")
        if self.control not in ("v", "velocity"):
            raise ValueError(f"{owner}: control must be 'v' or 'velocity', got {self.control!r}")
