"""The fields of a scenario, declared once: :data:`SCENARIO_FIELDS` lists every field with its
unit, its meaning, the check of its Python value and the reader of its TOML value. The
:class:`~ej_gym.task.scenario.Scenario` dataclass checks its attributes through it, and
:func:`read_scenario` reads a TOML table through it, recording every problem before it reports
them together. A new field is an attribute of the dataclass and one entry here."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ej_gym.model.params import ARM_PRESETS, ArmParameters, arm_preset
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.task.design_spec import DesignSpec
from ej_gym.task.geometry.registry import (
    GOAL_SHAPES,
    OBSTACLE_SHAPES,
    GoalShape,
    Obstacle,
    ShapeKind,
    closest_name,
)
from ej_gym.task.goals import JointBoxGoal
from ej_gym.task.init_set import InitSet
from ej_gym.task.scenario_errors import ScenarioError, foreign_error
from ej_gym.task.scenario_values import (
    Problems,
    ProblemsRecorded,
    check_keys,
    number,
    vector,
)

__all__ = [
    "ARM_FIELDS",
    "DEFAULT_ACTION_SCALE",
    "DEFAULT_CONTROL_PERIOD",
    "DEFAULT_HALF_WIDTH_RATIO",
    "DEFAULT_MAX_JOINT_ACCELERATION",
    "DEFAULT_MAX_JOINT_SPEED",
    "DEFAULT_T_MAX",
    "MAX_CONTROL_STEPS",
    "SCENARIO_FIELDS",
    "FieldContext",
    "ScenarioField",
    "check_fields",
    "read_obstacle",
    "read_scenario",
]

MAX_CONTROL_STEPS = 10**7
"""The most control periods ``t_max / control_period`` a scenario may have (more is an error)."""

DEFAULT_T_MAX = 8.0
"""Default horizon ``t_max``, s (400 control periods of the default length)."""
DEFAULT_CONTROL_PERIOD = 0.02
"""Default ``control_period``, s."""
DEFAULT_ACTION_SCALE = 4000.0
"""Default ``action_scale``, rad/s^4: covers ``|K_0| pi + |K_1| 1.5 + |K_2| 3`` for the default
design at the default speed and acceleration limits, with room for the jerk and snap terms
(``docs/scenarios.md``)."""
DEFAULT_MAX_JOINT_SPEED = 1.5
"""Default ``max_joint_speed``, rad/s."""
DEFAULT_MAX_JOINT_ACCELERATION = 3.0
"""Default ``max_joint_acceleration``, rad/s^2."""
DEFAULT_HALF_WIDTH_RATIO = 0.06
"""Default ``link_half_widths`` as a fraction of each link's length (0.03 m for a 0.5 m link)."""

ARM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ArmParameters))
"""The keys of ``[arm]`` besides ``preset``: the :class:`ArmParameters` fields."""


@dataclasses.dataclass
class FieldContext:
    """What a field's check and reader see besides the value.

    Attributes:
        source: the file or class the errors name.
        arm: the scenario's arm once it is valid (None before, or when it is not): the
            per-link fields are checked against its number of links.
        problems: where readers record the problems of nested tables (unknown and missing
            keys), to report every one at once.
    """

    source: str
    arm: ArmParameters | None = None
    problems: Problems | None = None

    @property
    def n_links(self) -> int | None:
        """The arm's number of links, or None while it is unknown."""
        return None if self.arm is None else self.arm.n_links


@dataclasses.dataclass(frozen=True)
class ScenarioField:
    """One field of a scenario.

    Attributes:
        name: the attribute and TOML key.
        unit: its unit (``""`` for none).
        doc: one line: what it is.
        check: ``check(value, context) -> value``: the validated (and normalised) Python value;
            raises :class:`ScenarioError` naming the field.
        read: ``read(toml_value, context) -> value``: the Python value of a TOML value
            (default: the value itself, then ``check``).
        write: ``write(value) -> toml_value`` for ``to_dict`` (default: ``.tolist()`` of an
            array, the value otherwise); ``None`` values are left out.
        required: whether the field has no default.
        per_link: whether it holds one value per link (resampled with the arm by
            :meth:`Scenario.with_overrides <ej_gym.task.scenario.Scenario.with_overrides>`).
    """

    name: str
    unit: str
    doc: str
    check: Callable[[Any, FieldContext], Any]
    read: Callable[[Any, FieldContext], Any] | None = None
    write: Callable[[Any], Any] | None = None
    required: bool = False
    per_link: bool = False

    def read_value(self, raw: Any, context: FieldContext) -> Any:
        """The checked Python value of a TOML value."""
        value = raw if self.read is None else self.read(raw, context)
        return self.check(value, context)

    def write_value(self, value: Any) -> Any:
        """The TOML value of a Python value (``None`` stays ``None``)."""
        if value is None:
            return None
        if self.write is not None:
            return self.write(value)
        return value.tolist() if isinstance(value, np.ndarray) else value


# ---------------------------------------------------------------------------------------------
# checks of the Python values
# ---------------------------------------------------------------------------------------------


def _check_name(value: Any, ctx: FieldContext) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ScenarioError(ctx.source, "name", f"must be a non-empty string, got {value!r}")
    if any(ord(c) < 32 or ord(c) == 127 for c in value):
        raise ScenarioError(
            ctx.source,
            "name",
            f"must not contain control characters (NUL, newline, ...): {value!r}",
        )
    return value


def _check_description(value: Any, ctx: FieldContext) -> str:
    if not isinstance(value, str):
        raise ScenarioError(ctx.source, "description", f"must be a string, got {value!r}")
    return value


def _seconds(name: str) -> Callable[[Any, FieldContext], float]:
    def check(value: Any, ctx: FieldContext) -> float:
        x = number(value, ctx.source, name)
        if x <= 0:
            raise ScenarioError(ctx.source, name, f"must be > 0 (s), got {x}")
        return x

    return check


def _per_link(name: str, *, optional: bool = False) -> Callable[[Any, FieldContext], Any]:
    def check(value: Any, ctx: FieldContext) -> np.ndarray | None:
        if value is None and optional:
            return None
        if value is None and name == "link_half_widths" and ctx.arm is not None:
            value = DEFAULT_HALF_WIDTH_RATIO * ctx.arm.link_lengths
        return vector(value, ctx.source, name, ctx.n_links, sign="positive", broadcast=True)

    return check


def _check_arm(value: Any, ctx: FieldContext) -> ArmParameters:
    if not isinstance(value, ArmParameters):
        raise ScenarioError(ctx.source, "arm", f"must be ArmParameters, got {type(value).__name__}")
    return value


def _check_init(value: Any, ctx: FieldContext) -> InitSet:
    if not isinstance(value, InitSet):
        raise ScenarioError(ctx.source, "init", f"must be an InitSet, got {type(value).__name__}")
    n = ctx.n_links
    if n is not None and value.n_joints != n:
        raise ScenarioError(
            ctx.source, "init.q_low", f"has {value.n_joints} entries but the arm has {n} links"
        )
    return value


def _kind_names(table: Mapping[str, ShapeKind]) -> str:
    return ", ".join(kind.cls.__name__ for kind in table.values())


def _check_goal(value: Any, ctx: FieldContext) -> GoalShape:
    if not isinstance(value, GoalShape):
        raise ScenarioError(
            ctx.source,
            "goal",
            f"must be a {_kind_names(GOAL_SHAPES)} or another registered Goal shape, got "
            f"{type(value).__name__}",
        )
    n = ctx.n_links
    if isinstance(value, JointBoxGoal) and n is not None and value.n_joints != n:
        raise ScenarioError(
            ctx.source, "goal.q_low", f"has {value.n_joints} entries but the arm has {n} links"
        )
    return value


def _check_design(value: Any, ctx: FieldContext) -> DesignSpec:
    if not isinstance(value, DesignSpec):
        raise ScenarioError(
            ctx.source, "design_spec", f"must be a DesignSpec, got {type(value).__name__}"
        )
    return value


def _check_uncertainty(value: Any, ctx: FieldContext) -> ModelUncertainty | None:
    if value is None:
        return None
    if not isinstance(value, ModelUncertainty):
        raise ScenarioError(
            ctx.source, "uncertainty",
            f"must be a ModelUncertainty, got {type(value).__name__}",
        )  # fmt: skip
    n = ctx.n_links
    if n is not None and value.n_links != n:
        raise ScenarioError(
            ctx.source, "uncertainty", f"has bounds for {value.n_links} links, the arm {n}"
        )
    return value


def _read_uncertainty(raw: Any, ctx: FieldContext) -> ModelUncertainty | None:
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        raise ScenarioError(ctx.source, "uncertainty", "must be a table of parameter = bound")
    if ctx.n_links is None:
        raise ScenarioError(ctx.source, "uncertainty", "needs a valid arm first")
    try:
        return ModelUncertainty.from_dict(raw, ctx.n_links)
    except ValueError as exc:
        field, _, reason = str(exc).partition(": ")
        raise ScenarioError(ctx.source, field, reason) from None


def _check_obstacles(value: Any, ctx: FieldContext) -> tuple[Obstacle, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | tuple):
        raise ScenarioError(ctx.source, "obstacles", "must be a sequence of obstacles")
    obstacles = tuple(value)
    for i, ob in enumerate(obstacles):
        if not isinstance(ob, Obstacle):
            raise ScenarioError(
                ctx.source,
                f"obstacles[{i}]",
                f"must be a {_kind_names(OBSTACLE_SHAPES)} or another registered Obstacle, "
                f"got {ob!r}",
            )
    return obstacles


# ---------------------------------------------------------------------------------------------
# readers of the TOML values (nested tables)
# ---------------------------------------------------------------------------------------------


def _problems(ctx: FieldContext) -> Problems:
    return ctx.problems if ctx.problems is not None else Problems(ctx.source)


def _finish(sink: Problems, ctx: FieldContext) -> None:
    """Raise what a reader found: into the caller's record (ProblemsRecorded), or as an error."""
    if not sink:
        return
    if ctx.problems is not None:
        raise ProblemsRecorded
    raise sink.error()


def _read_arm(raw: Any, ctx: FieldContext) -> ArmParameters:
    sink = _problems(ctx)
    mark = sink.mark()
    if isinstance(raw, Mapping) and "preset" in raw:
        check_keys(raw, ctx.source, "arm", ("preset",), ARM_FIELDS, sink)
    else:
        required = tuple(f for f in ARM_FIELDS if f != "gravity")
        if not check_keys(raw, ctx.source, "arm", required, ("gravity", "preset"), sink):
            _finish(sink, ctx)
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "preset":
            if value not in ARM_PRESETS:
                hint = closest_name(value, ARM_PRESETS) if isinstance(value, str) else None
                near = f" (did you mean {hint!r}?)" if hint else ""
                known = ", ".join(sorted(ARM_PRESETS))
                sink.add("arm.preset", f"unknown arm preset {value!r}{near}; known: {known}")
            continue
        if key not in ARM_FIELDS:
            continue
        check: Callable[[], Any] = (
            functools.partial(number, value, ctx.source, "arm.gravity")
            if key == "gravity"
            else functools.partial(vector, value, ctx.source, f"arm.{key}")
        )
        ok, checked = sink.attempt(check)
        if ok:
            values[key] = checked
    if sink.changed_since(mark):
        _finish(sink, ctx)
    try:
        if "preset" in raw:
            base = arm_preset(raw["preset"])
            return base.replace(**values) if values else base
        return ArmParameters.from_dict(values)
    except ValueError as exc:
        raise foreign_error(ctx.source, "arm", exc) from None


def _read_init(raw: Any, ctx: FieldContext) -> InitSet:
    sink = _problems(ctx)
    mark = sink.mark()
    check_keys(raw, ctx.source, "init", ("q_low", "q_high"), ("dq_low", "dq_high"), sink)
    if sink.changed_since(mark):
        _finish(sink, ctx)
    try:
        return InitSet(**raw)
    except ScenarioError as exc:
        raise exc.nested(ctx.source, "init") from None


def _read_shape(
    raw: Any, ctx: FieldContext, field: str, table: Mapping[str, ShapeKind], what: str
) -> Any:
    sink = _problems(ctx)
    if not isinstance(raw, Mapping):
        raise ScenarioError(ctx.source, field, f"expected a table, got {type(raw).__name__}")
    if "type" not in raw:
        sink.missing.append(f"{field}.type")
        _finish(sink, ctx)
    name = raw["type"]
    if not isinstance(name, str) or name not in table:
        hint = closest_name(name, table) if isinstance(name, str) else None
        near = f" (did you mean {hint!r}?)" if hint else ""
        raise ScenarioError(
            ctx.source,
            f"{field}.type",
            f"unknown {what} type {name!r}{near}; known: {', '.join(table)}",
        )
    kind = table[name]
    mark = sink.mark()
    check_keys(raw, ctx.source, field, ("type", *kind.required), kind.optional, sink)
    if sink.changed_since(mark):
        _finish(sink, ctx)
    try:
        return kind.cls(**{k: v for k, v in raw.items() if k != "type"})
    except ScenarioError as exc:
        raise exc.nested(ctx.source, field) from None
    except ValueError as exc:
        raise foreign_error(ctx.source, field, exc) from None


def _read_goal(raw: Any, ctx: FieldContext) -> GoalShape:
    return _read_shape(raw, ctx, "goal", GOAL_SHAPES, "goal")


def read_obstacle(raw: Any, source: str, field: str) -> Obstacle:
    """An obstacle from its TOML table (any registered type), every key problem reported.

    Raises:
        ScenarioError: ``"<source>: <field>.<key>: <reason>"``.
    """
    return _read_shape(raw, FieldContext(source), field, OBSTACLE_SHAPES, "obstacle")


def _read_obstacles(raw: Any, ctx: FieldContext) -> tuple[Obstacle, ...]:
    if not isinstance(raw, list | tuple):
        raise ScenarioError(ctx.source, "obstacles", "must be an array of tables")
    sink = _problems(ctx)
    out: list[Obstacle] = []
    failed = False
    for i, item in enumerate(raw):
        read = functools.partial(
            _read_shape, item, ctx, f"obstacles[{i}]", OBSTACLE_SHAPES, "obstacle"
        )
        ok, ob = sink.attempt(read)
        if ok and ob is not None:
            out.append(ob)
        failed |= not ok
    if failed:
        _finish(sink, ctx)
    return tuple(out)


def _read_design(raw: Any, ctx: FieldContext) -> DesignSpec:
    try:
        return DesignSpec.from_dict(raw)
    except ScenarioError as exc:
        raise exc.nested(ctx.source, "design_spec") from None


# ---------------------------------------------------------------------------------------------
# the declared fields
# ---------------------------------------------------------------------------------------------

SCENARIO_FIELDS: tuple[ScenarioField, ...] = (
    ScenarioField("name", "", "a non-empty label without control characters", _check_name,
                  required=True),
    ScenarioField("description", "", "free text", _check_description),
    ScenarioField("t_max", "s", "the horizon; t_max > control_period", _seconds("t_max")),
    ScenarioField("control_period", "s", "the period v is held constant over",
                  _seconds("control_period")),
    ScenarioField("link_half_widths", "m", "half-width of each link's capsule",
                  _per_link("link_half_widths"), per_link=True),
    ScenarioField("action_scale", "rad/s^4", "v per unit action", _per_link("action_scale"),
                  per_link=True),
    ScenarioField("max_joint_speed", "rad/s", "the demonstrators' speed limit",
                  _per_link("max_joint_speed"), per_link=True),
    ScenarioField("max_joint_acceleration", "rad/s^2", "the demonstrators' acceleration limit",
                  _per_link("max_joint_acceleration"), per_link=True),
    ScenarioField("torque_limits", "N m", "motor torque limits: applied in the plant mode and "
                  "proven by every certificate", _per_link("torque_limits", optional=True),
                  per_link=True),
    ScenarioField("uncertainty", "", "relative bounds on the plant's parameters that every "
                  "certificate holds for", _check_uncertainty, read=_read_uncertainty,
                  write=lambda u: u.to_dict()),
    ScenarioField("arm", "", "the arm's physical parameters", _check_arm, read=_read_arm,
                  write=lambda arm: arm.to_dict(), required=True),
    ScenarioField("init", "", "the set Init of start states", _check_init, read=_read_init,
                  write=lambda init: init.to_dict(), required=True),
    ScenarioField("goal", "", "the Goal", _check_goal, read=_read_goal,
                  write=lambda goal: goal.to_dict(), required=True),
    ScenarioField("design_spec", "", "the linear design", _check_design, read=_read_design,
                  write=lambda spec: spec.to_dict()),
    ScenarioField("obstacles", "", "the static obstacles", _check_obstacles,
                  read=_read_obstacles, write=lambda obs: [ob.to_dict() for ob in obs]),
)  # fmt: skip
"""Every field of a scenario, in the order of its TOML form."""

_BY_NAME = {f.name: f for f in SCENARIO_FIELDS}


def check_fields(values: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Check every field's value (the arm first: the per-link fields need its length).

    Args:
        values: a value for every field of :data:`SCENARIO_FIELDS`.
        source: named by the errors.

    Returns:
        The checked (normalised) values.

    Raises:
        ScenarioError: every field's problem at once.
    """
    problems = Problems(source)
    ctx = FieldContext(source)
    out: dict[str, Any] = {}
    ok, arm = problems.attempt(functools.partial(_check_arm, values["arm"], ctx))
    ctx.arm = arm if ok else None
    for field in SCENARIO_FIELDS:
        if field.name == "arm":
            if ok:
                out["arm"] = arm
            continue
        if ctx.arm is None and field.name in ("link_half_widths",):
            continue
        good, value = problems.attempt(functools.partial(field.check, values[field.name], ctx))
        if good:
            out[field.name] = value
    problems.raise_if_any()
    return out


def read_scenario(data: Any, source: str) -> dict[str, Any]:
    """The checked field values of a scenario's TOML table, for the dataclass.

    Every problem is found before any is reported: each unknown key (with the closest known
    name), every missing required key (one problem, ``"name, goal.radius: missing"``), and the
    first problem of each field's value (of each obstacle's), in the order of
    :data:`SCENARIO_FIELDS`.

    Raises:
        ScenarioError: naming ``source``, every field and reason.
    """
    problems = Problems(source)
    required = tuple(f.name for f in SCENARIO_FIELDS if f.required)
    optional = tuple(f.name for f in SCENARIO_FIELDS if not f.required)
    if not check_keys(data, source, "", required, optional, problems):
        raise problems.error()
    ctx = FieldContext(source, problems=problems)
    out: dict[str, Any] = {}
    order = sorted(SCENARIO_FIELDS, key=lambda f: f.name != "arm")
    for field in order:
        if field.name not in data:
            continue
        ok, value = problems.attempt(functools.partial(field.read_value, data[field.name], ctx))
        if ok:
            out[field.name] = value
        if field.name == "arm":
            ctx.arm = value if ok else None
    problems.raise_if_any(order=[f.name for f in SCENARIO_FIELDS])
    return out


def field(name: str) -> ScenarioField:
    """The declared field ``name``.

    Raises:
        KeyError: no such field.
    """
    return _BY_NAME[name]
