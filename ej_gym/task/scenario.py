"""Scenarios: the arm, its obstacles, ``Init``, ``Goal``, the horizon, the control period, the
linear design and the action scaling (:class:`Scenario`), loaded from TOML presets or files
(:func:`load_scenario`) or built in Python.

A :class:`Scenario` is a frozen, validated bundle. Every error is a :class:`ScenarioError` (a
``ValueError``) whose message reads ``"<file or 'Scenario'>: <dotted.field>: <reason>"``, e.g.
``"paper-5r.toml: init.q_low: has 4 entries but the arm has 5 links"``; a file with several
mistakes reports all of them in one error, and an unknown field (a typo) names the closest known
one. A scenario that is legal but cannot work as meant loads with a :class:`ScenarioWarning`.
``docs/scenarios.md`` describes every field of the TOML form and the shipped presets. The parts
live in their own modules: the fields (:mod:`~ej_gym.task.scenario_fields`), ``Init``
(:mod:`~ej_gym.task.init_set`), the Goal kinds (:mod:`~ej_gym.task.goals`), the design
(:mod:`~ej_gym.task.design_spec`), the TOML text (:mod:`~ej_gym.task.scenario_toml`), the load
checks (:mod:`~ej_gym.task.scenario_checks`), the presets (:mod:`~ej_gym.task.scenario_presets`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.model.dynamics import ElasticArm, joint_positions
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ArmParameters
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.task import scenario_bounds, scenario_checks
from ej_gym.task.arrays import TaskArrays, task_arrays
from ej_gym.task.design_spec import DESIGN_OPTIONS, DesignSpec
from ej_gym.task.geometry import ObstacleWorld
from ej_gym.task.geometry.registry import Obstacle
from ej_gym.task.goals import Goal, JointBoxGoal
from ej_gym.task.init_set import InitSample, InitSet
from ej_gym.task.scenario_errors import LOAD_SOURCE, ScenarioError, ScenarioWarning, warn_scenario
from ej_gym.task.scenario_fields import (
    DEFAULT_ACTION_SCALE,
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_HALF_WIDTH_RATIO,
    DEFAULT_MAX_JOINT_ACCELERATION,
    DEFAULT_MAX_JOINT_SPEED,
    DEFAULT_T_MAX,
    MAX_CONTROL_STEPS,
    SCENARIO_FIELDS,
    check_fields,
    read_obstacle,
    read_scenario,
)
from ej_gym.task.scenario_presets import SCENARIO_PRESETS, scenario_preset_path
from ej_gym.task.scenario_resample import resampled_fields
from ej_gym.task.scenario_toml import parse_toml, read_toml_file, toml_dumps
from ej_gym.task.scenario_values import arrays_equal, points

__all__ = [
    "DEFAULT_ACTION_SCALE",
    "DEFAULT_CONTROL_PERIOD",
    "DEFAULT_HALF_WIDTH_RATIO",
    "DEFAULT_MAX_JOINT_ACCELERATION",
    "DEFAULT_MAX_JOINT_SPEED",
    "DEFAULT_T_MAX",
    "DESIGN_OPTIONS",
    "MAX_CONTROL_STEPS",
    "SCENARIO_PRESETS",
    "DesignSpec",
    "Goal",
    "InitSample",
    "InitSet",
    "JointBoxGoal",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "load_scenario",
    "scenario_preset_path",
]


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class Scenario:
    """A reach-avoid task for a planar elastic-joint arm, validated at construction.

    Attributes:
        name: a non-empty label without control characters (it names files and figures).
        arm: the arm's physical parameters (N links).
        obstacles: the static obstacles (:class:`~ej_gym.task.geometry.Circle`, ``Polygon``,
            ``Segment`` or any registered :class:`~ej_gym.task.geometry.registry.Obstacle`), a
            tuple; may be empty.
        link_half_widths: (N,) half-width of each link's capsule, m, > 0; default (``None``)
            :data:`DEFAULT_HALF_WIDTH_RATIO` times each link's length.
        init: ``Init`` (:class:`InitSet` with N joints).
        goal: ``Goal``: a :class:`~ej_gym.task.geometry.DiskRegion`, ``PolygonRegion`` (or
            another registered workspace Goal) for the end-effector (m), or a
            :class:`JointBoxGoal` (rad).
        t_max: horizon ``T_max``, s; ``t_max > control_period``; default 8.
        control_period: the period over which ``v`` is held constant, s, > 0; default 0.02.
            At most :data:`MAX_CONTROL_STEPS` periods fit in ``t_max``.
        design_spec: how to build the linear design (:class:`DesignSpec`); default SDP with
            ``alpha = 0.5``.
        action_scale: (N,) physical ``v`` per unit action, rad/s^4, > 0 (an action in ``[-1, 1]``
            maps to ``v = action_scale * action``); default :data:`DEFAULT_ACTION_SCALE`.
        max_joint_speed: (N,) rad/s, > 0, for the planners' time parameterisation; default 1.5.
        max_joint_acceleration: (N,) rad/s^2, > 0, likewise; default 3.
        torque_limits: (N,) N m, > 0, or ``None`` (unlimited, the default). Applied in the
            env's plant mode; with limits every certificate also proves that the commanded
            torque stays within them (docs/theory.md#torque-limits).
        uncertainty: relative bounds on the plant's parameters
            (:class:`~ej_gym.model.uncertainty.ModelUncertainty`, the TOML table
            ``[uncertainty]``), or ``None`` (the plant is the model, the default); with bounds
            every certificate holds for every plant within them (docs/theory.md#robust-tube).
        description: free text.

    Per-link arrays may be given as one number for every link. Every field is declared, with
    its check, in :data:`~ej_gym.task.scenario_fields.SCENARIO_FIELDS`; every field's problem is
    reported at once.

    Cross-field checks: ``t_max > control_period`` and ``t_max / control_period <=
    MAX_CONTROL_STEPS``; the Init centre is collision-free and not in the goal; Init's states
    are finite; the goal is reachable (a workspace goal meets the annulus ``r_min <= |p| <=
    reach`` the end-effector can reach).

    Warnings (:class:`ScenarioWarning`, legal but cannot work as meant): some Init
    configurations collide (the box's corners and 1000 uniform samples, seed 0, are tested;
    the message gives the colliding fraction); Init has zero volume; every tested point of a
    workspace goal that the end-effector can reach lies within the tip link's half-width of an
    obstacle (or every tested configuration of a joint-space goal collides); ``t_max`` is not a
    whole number of control periods (episodes are cut to :attr:`max_steps`).

    Raises:
        ScenarioError: ``"Scenario: <field>: <reason>"`` (from a file: the file's name instead).
    """

    name: str
    arm: ArmParameters
    obstacles: tuple[Obstacle, ...] = ()
    link_half_widths: np.ndarray = None  # type: ignore[assignment]
    init: InitSet
    goal: Goal
    t_max: float = DEFAULT_T_MAX
    control_period: float = DEFAULT_CONTROL_PERIOD
    design_spec: DesignSpec = DesignSpec()  # noqa: RUF009 (frozen, immutable)
    action_scale: np.ndarray = DEFAULT_ACTION_SCALE  # type: ignore[assignment]
    max_joint_speed: np.ndarray = DEFAULT_MAX_JOINT_SPEED  # type: ignore[assignment]
    max_joint_acceleration: np.ndarray = DEFAULT_MAX_JOINT_ACCELERATION  # type: ignore[assignment]
    torque_limits: np.ndarray | None = None
    uncertainty: ModelUncertainty | None = None
    description: str = ""

    # -- validation ------------------------------------------------------------------------
    def __post_init__(self) -> None:
        src = "Scenario"
        values = {f.name: getattr(self, f.name) for f in SCENARIO_FIELDS}
        for name, value in check_fields(values, src).items():
            object.__setattr__(self, name, value)
        period, t_max = self.control_period, self.t_max
        if t_max <= period:
            raise ScenarioError(
                src, "t_max", f"must exceed control_period = {period} s, got {t_max}"
            )
        if t_max / period > MAX_CONTROL_STEPS:
            raise ScenarioError(
                src,
                "t_max, control_period",
                f"t_max / control_period = {t_max / period:.4g} control periods, more than the "
                f"{MAX_CONTROL_STEPS:.0e} allowed (t_max = {t_max} s, control_period = "
                f"{period} s): shorten t_max or lengthen control_period",
            )
        scenario_checks.check_goal_reachable(self, src)
        scenario_checks.check_init_center(self, src)
        scenario_checks.check_initial_states(self, src)
        source = LOAD_SOURCE.get()
        for field, reason in scenario_checks.diagnose(self):
            warn_scenario(f"{source}: {field}: {reason}")

    # -- derived quantities ----------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """N."""
        return self.arm.n_links

    @property
    def reach(self) -> float:
        """Sum of the link lengths, m."""
        return self.arm.reach

    @property
    def max_steps(self) -> int:
        """Whole control periods within ``t_max``: ``floor(t_max / control_period)``."""
        return math.floor(self.t_max / self.control_period * (1 + 1e-12))

    @functools.cached_property
    def world(self) -> ObstacleWorld:
        """The obstacles as an :class:`~ej_gym.task.geometry.ObstacleWorld` (pymunk static
        shapes)."""
        return ObstacleWorld(self.obstacles)

    @functools.cached_property
    def task_arrays(self) -> TaskArrays:
        """The task packed for the compiled kernels (:class:`~ej_gym.task.arrays.TaskArrays`; built
        once, read-only, shared by the env, the certificate and the planners)."""
        return task_arrays(self)

    @functools.cached_property
    def dynamics(self) -> ElasticArm:
        """The arm's dynamics and feedback linearization."""
        return ElasticArm(self.arm)

    @functools.cached_property
    def design(self) -> LinearDesign:
        """The linear design built from :attr:`design_spec` (once; shared between equal specs).

        Raises:
            ScenarioError: ``"Scenario: design_spec: <reason>"`` if it cannot be built.
        """
        try:
            return self.design_spec.build(self.n_links)
        except (ValueError, RuntimeError) as exc:
            raise ScenarioError("Scenario", "design_spec", str(exc)) from None

    # -- geometry and goal -----------------------------------------------------------------
    def joint_positions(self, q: Any) -> np.ndarray:
        """Forward kinematics, (..., N + 1, 2), m (row 0 the base, row N the end-effector)."""
        return joint_positions(points(q, self.n_links, "Scenario"), self.arm.link_lengths)

    def end_effector(self, q: Any) -> np.ndarray:
        """End-effector position, (..., 2), m."""
        return self.joint_positions(q)[..., -1, :]

    def link_clearances(self, q: Any) -> np.ndarray:
        """Exact clearance of each link capsule from the obstacles, (..., N), m (<= 0: collision;
        +inf without obstacles)."""
        return self.world.link_clearances(self.joint_positions(q), self.link_half_widths)

    def in_collision(self, q: Any) -> np.ndarray:
        """Whether each configuration collides (some link clearance <= 0), shape ``(...)``."""
        return self.world.in_collision(self.joint_positions(q), self.link_half_widths)

    def goal_margin(self, q: Any) -> np.ndarray:
        """Signed distance to the goal's boundary, positive inside, shape ``(...)``: of the
        end-effector in m for a workspace goal, the joint-space margin in rad (the max-norm
        distance for a :class:`JointBoxGoal`) for a joint-space goal."""
        if self.goal.space != "workspace":
            return self.goal.margin(points(q, self.n_links, "Scenario"))
        ee = self.end_effector(q)
        # (M, 2) in, reshaped after: PolygonRegion.margin fails on a single point outside.
        return self.goal.margin(ee.reshape(-1, 2)).reshape(ee.shape[:-1])

    def in_goal(self, q: Any) -> np.ndarray:
        """Whether each configuration is in the (closed) goal, shape ``(...)``."""
        return self.goal_margin(q) >= 0.0

    # -- states ------------------------------------------------------------------------------
    def rest_state(self, q: Any) -> np.ndarray:
        """The equilibrium ``x = (q, theta, 0, 0)`` at link angles ``q`` (static balance), (4N,)
        or (B, 4N)."""
        return self.dynamics.rest_state(q)

    def initial_state(self, q: Any, dq: Any = None) -> np.ndarray:
        """The state with link angles ``q``, velocities ``dq`` and zero link acceleration and jerk
        (``xi = (q, dq, 0, 0)``); with ``dq = None`` the rest state."""
        if dq is None:
            return self.rest_state(q)
        q = np.asarray(q, dtype=np.float64)
        dq = np.broadcast_to(np.asarray(dq, dtype=np.float64), q.shape)
        xi = np.concatenate([q, dq, np.zeros_like(q), np.zeros_like(q)], axis=-1)
        return self.dynamics.state_from_xi(xi)

    # -- certificate size bounds -------------------------------------------------------------
    def lever_radius_bound(self, q: Any) -> np.ndarray:
        """Largest CAF radius the lever-arm certificate can grant a demonstration from rest at q.

        Shape ``(...)`` (``+inf`` with no obstacles); the bound is proven at
        :func:`ej_gym.task.scenario_bounds.lever_radius_bound`.
        """
        return scenario_bounds.lever_radius_bound(self, q)

    def ball_fraction_bound(self, q: Any = None) -> np.ndarray:
        """Upper bound on the fraction of the Init box one demonstration from rest at q
        certifies: :func:`ej_gym.task.scenario_bounds.ball_fraction_bound`, where it is proven.

        Args:
            q: (..., N) rest configurations, rad; default the Init centre.
        """
        return scenario_bounds.ball_fraction_bound(self, q)

    # -- copies --------------------------------------------------------------------------
    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed, validated like a new instance."""
        return dataclasses.replace(self, **changes)

    def with_overrides(
        self,
        *,
        n_links: int | None = None,
        obstacles: Any = None,
        control_period: float | None = None,
        t_max: float | None = None,
        **changes: Any,
    ) -> Scenario:
        """A validated copy for environment ``make`` kwargs.

        Args:
            n_links: a different number of links: the arm, the per-link fields and Init are
                resampled (:func:`~ej_gym.task.scenario_resample.resampled_fields`); a workspace
                goal is kept, a joint-space goal must then be given as ``goal=``. The name gets
                the suffix ``[n_links=N]``.
            obstacles: ``None`` keeps them, ``False`` removes them all (name suffix
                ``[no obstacles]``), a sequence (obstacles or their dicts) replaces them.
            control_period, t_max: s.
            **changes: any other field, as in :meth:`replace`.

        Only the Init centre must be collision-free (as for every scenario): a resampled box
        may reach into the obstacles, and a :class:`ScenarioWarning` then says how much.

        Raises:
            ScenarioError: if the result is invalid (e.g. the resampled Init centre collides).
        """
        new: dict[str, Any] = {}
        suffix = ""
        if obstacles is False:
            new["obstacles"] = ()
            suffix += "[no obstacles]"
        elif obstacles is not None:
            if isinstance(obstacles, str | bytes | Mapping) or not isinstance(obstacles, Sequence):
                raise ScenarioError("Scenario", "obstacles", "must be False, None or a sequence")
            new["obstacles"] = tuple(
                read_obstacle(ob, "Scenario", f"obstacles[{i}]") if isinstance(ob, Mapping) else ob
                for i, ob in enumerate(obstacles)
            )
        if control_period is not None:
            new["control_period"] = control_period
        if t_max is not None:
            new["t_max"] = t_max
        if n_links is not None and n_links != self.n_links:
            if (
                isinstance(n_links, bool)
                or not isinstance(n_links, numbers.Integral)
                or n_links < 1
            ):
                raise ScenarioError(
                    "Scenario", "n_links", f"must be a positive integer, got {n_links!r}"
                )
            new.update(resampled_fields(self, int(n_links), changes))
            suffix += f"[n_links={int(n_links)}]"
        if suffix and "name" not in changes:
            new["name"] = self.name + suffix
        new.update(changes)
        return self.replace(**new)

    # -- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats, strings), the keys of the TOML file.

        :meth:`from_dict` inverts it exactly; the arm is written out in full.
        """
        out: dict[str, Any] = {}
        for field in SCENARIO_FIELDS:
            value = field.write_value(getattr(self, field.name))
            if value is not None:
                out[field.name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "Scenario") -> Scenario:
        """Build from the TOML/dict form; every error names ``source``, the field and the reason.

        ``name``, ``arm``, ``init`` and ``goal`` are required; every other field has the
        default of the class (see its attributes). ``arm`` is either every
        :class:`ArmParameters` field (``gravity`` optional), or ``preset = "<name>"`` (one of
        :data:`~ej_gym.model.params.ARM_PRESETS`) with any of those fields to replace. Every
        problem is reported at once: each unknown field (with the closest known name), every
        missing required field (nested ones included, in one problem ``"<source>: name,
        goal.radius: missing"``) and each field's invalid value; the checks across fields
        follow once the fields are valid. Warnings (:class:`ScenarioWarning`) name ``source``
        too.

        Raises:
            ScenarioError: naming ``source``, the fields and the reasons.
        """
        src = str(source)
        try:
            kwargs = read_scenario(data, src)
            token = LOAD_SOURCE.set(src)
            try:
                return cls(**kwargs)
            finally:
                LOAD_SOURCE.reset(token)
        except ScenarioError as exc:
            if exc.source == src:
                raise
            raise exc.with_source(src) from None

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>") -> Scenario:
        """Parse TOML text (the layout in ``docs/scenarios.md``; a leading byte-order mark is
        ignored).

        Raises:
            ScenarioError: ``"<source>: malformed TOML: ..."`` or a validation error.
        """
        return cls.from_dict(parse_toml(text, source), source=source)

    def to_toml(self) -> str:
        """TOML text that :meth:`from_toml` reads back to an equal scenario (floats by repr)."""
        header = f"# ej_gym scenario {self.name!r} (written by Scenario.to_toml)\n"
        return header + toml_dumps(self.to_dict())

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_toml` to ``path`` (UTF-8); returns the path."""
        out = Path(path)
        out.write_text(self.to_toml(), encoding="utf-8")
        return out

    def fingerprint(self) -> str:
        """Short stable hex digest (16 hex digits, SHA-256) of :meth:`to_dict`."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(("ej_gym.Scenario.v1" + text).encode()).hexdigest()[:16]

    # -- identity ------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return all(
            arrays_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    def __hash__(self) -> int:
        return hash(self.fingerprint())

    def __repr__(self) -> str:
        return (
            f"Scenario(name={self.name!r}, n_links={self.n_links}, "
            f"obstacles={len(self.obstacles)}, goal={type(self.goal).__name__}, "
            f"t_max={self.t_max}, control_period={self.control_period})"
        )

    def __getstate__(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            if isinstance(value, np.ndarray):  # pickle brings arrays back writeable
                value.setflags(write=False)
            object.__setattr__(self, key, value)


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a preset by name (:data:`SCENARIO_PRESETS`) or a scenario TOML file by path.

    A string that is not a preset name is taken as a path if it ends in ``.toml``, contains a
    path separator or names an existing file; otherwise it is an unknown preset.

    Raises:
        ValueError: unknown preset name (listing the known ones).
        FileNotFoundError: a path that does not exist.
        IsADirectoryError: a folder given as the scenario file.
        ScenarioError: a file that is not a regular file (a FIFO, a device) or not UTF-8 text,
            malformed TOML or an invalid scenario, naming the file and the fields.

    Warns:
        ScenarioWarning: a valid scenario that cannot work as meant (see :class:`Scenario`),
            naming the file, the field and the reason.
    """
    if isinstance(name_or_path, str) and name_or_path in SCENARIO_PRESETS:
        path = scenario_preset_path(name_or_path)
    else:
        text = os.fspath(name_or_path)
        looks_like_path = (
            not isinstance(name_or_path, str)
            or text.endswith(".toml")
            or os.sep in text
            or "/" in text
            or os.path.lexists(text)
        )
        if not looks_like_path:
            scenario_preset_path(text)  # raises the unknown-preset error
        path = Path(text)
    return Scenario.from_toml(read_toml_file(path), source=str(path))
