"""The shape registry: one place that defines an obstacle or a Goal shape.

A shape is a frozen dataclass registered under its TOML ``type`` with :func:`register_obstacle`
or :func:`register_goal`. From that one class follow, without an edit anywhere else:

- its TOML keys: the dataclass fields (a field with a default is optional), checked by
  :func:`shape_from_dict` (an unknown or a missing key is an error naming it);
- its checks: the class's ``__post_init__``, raising ``ValueError("<Class>.<field>: <reason>")``
  (the scenario reports it as ``obstacles[i].<field>: <reason>``);
- for an obstacle, its geometry: :meth:`Obstacle.core`, a convex core (a point, a segment or a
  strictly convex polygon) and a radius, the obstacle being exactly the points within the radius
  of the core. Every exact distance (the environment's clearances, the collision checks, the
  box certificate's closest pairs) is computed from the packed cores by the one kernel
  :func:`~ej_gym.task.geometry.kernels.segment_core_scan`; the certificate's bounds (the support
  function ``max_{c in core} n.c + radius`` of docs/theory.md#box-certificate, the bounding
  circle) and the drawing (pygame frames, matplotlib figures) are read off the core too, as is
  the pymunk shape;
- for a Goal, its exact signed margin (:meth:`GoalShape.margin`); a workspace Goal also names
  the disk or convex polygon it equals (:meth:`WorkspaceGoal.region`), which the compiled
  kernels, the certificates and the drawing evaluate.
"""

from __future__ import annotations

import abc
import dataclasses
import difflib
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

if TYPE_CHECKING:
    import pymunk

    from ej_gym.task.geometry.shapes import DiskRegion, PolygonRegion

__all__ = [
    "GOAL_SHAPES",
    "OBSTACLE_SHAPES",
    "GoalShape",
    "Obstacle",
    "ShapeKind",
    "WorkspaceGoal",
    "closest_name",
    "register_goal",
    "register_obstacle",
    "shape_from_dict",
    "shape_kind",
    "shape_to_dict",
]

OMIT_DEFAULT = "ej_gym_omit_default"
"""Dataclass field metadata key: ``to_dict`` leaves the field out while it equals its default."""


@dataclasses.dataclass(frozen=True)
class ShapeKind:
    """A registered shape.

    Attributes:
        name: its TOML ``type``.
        cls: the dataclass.
        required: the TOML keys without a default (besides ``type``).
        optional: the keys with one.
    """

    name: str
    cls: type
    required: tuple[str, ...]
    optional: tuple[str, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        """Every key of the table, ``type`` first."""
        return ("type", *self.required, *self.optional)


OBSTACLE_SHAPES: dict[str, ShapeKind] = {}
"""The obstacle shapes by TOML ``type``, in registration order (``circle``, ``polygon``,
``segment``, then any registered later)."""

GOAL_SHAPES: dict[str, ShapeKind] = {}
"""The Goal shapes by TOML ``type`` (``disk``, ``polygon``, ``joint_box``, then any registered
later)."""


def closest_name(name: str, known: Any) -> str | None:
    """The known name closest to a mistyped ``name`` (``difflib``, cutoff 0.6), or ``None``."""
    match = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.6)
    return match[0] if match else None


# ---------------------------------------------------------------------------------------------
# The base classes
# ---------------------------------------------------------------------------------------------


class Obstacle(abc.ABC):
    """A static convex obstacle: the points within :meth:`core`'s radius of its convex core.

    Subclasses are frozen dataclasses registered with :func:`register_obstacle`; they define
    :meth:`core` and validate their fields in ``__post_init__``. Everything else (the exact
    distances, the pymunk shape, the dictionary form, the drawing, the certificate's bounds)
    follows from the core.
    """

    kind: ClassVar[str]
    """The TOML ``type``, set by :func:`register_obstacle`."""

    @abc.abstractmethod
    def core(self) -> tuple[np.ndarray, float]:
        """The convex core and the radius: ``(vertices (M, 2), radius)``, m.

        ``M = 1``: a point; ``M = 2``: a segment (distinct endpoints); ``M >= 3``: a strictly
        convex polygon, counter-clockwise. ``radius >= 0``. The obstacle must equal the set of
        points within ``radius`` of the core exactly (its distances are computed that way).
        """

    def to_pymunk(self, body: pymunk.Body) -> pymunk.Shape:
        """The pymunk shape of the core and radius, attached to ``body`` (normally the space's
        static body): a ``Circle``, a ``Segment`` or a ``Poly``."""
        import pymunk

        verts, radius = self.core()
        pts = [tuple(p) for p in np.asarray(verts, dtype=np.float64).tolist()]
        if len(pts) == 1:
            return pymunk.Circle(body, radius, offset=pts[0])
        if len(pts) == 2:
            return pymunk.Segment(body, pts[0], pts[1], radius)
        return pymunk.Poly(body, pts, radius=radius)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form ``{"type": kind, <field>: <value>, ...}`` (the TOML table)."""
        return shape_to_dict(self)


class GoalShape(abc.ABC):
    """A Goal: a closed set of end-effector positions (m) or of joint angles (rad).

    Subclasses are frozen dataclasses registered with :func:`register_goal`.
    """

    kind: ClassVar[str]
    """The TOML ``type``, set by :func:`register_goal`."""
    space: ClassVar[str]
    """``"workspace"`` (the end-effector's position, m) or ``"joint"`` (the joint angles, rad)."""

    @abc.abstractmethod
    def margin(self, points: Any) -> np.ndarray:
        """The exact signed distance to the Goal's boundary, positive inside, shape ``(...)``."""

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point lies in the closed Goal, shape ``(...)``."""
        return np.asarray(self.margin(points) >= 0.0)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form ``{"type": kind, <field>: <value>, ...}`` (the TOML table)."""
        return shape_to_dict(self)


class WorkspaceGoal(GoalShape):
    """A Goal of end-effector positions, m: equal to a disk or a convex polygon (:meth:`region`),
    which the kernels, the certificates and the drawing evaluate."""

    space: ClassVar[str] = "workspace"

    @abc.abstractmethod
    def region(self) -> DiskRegion | PolygonRegion:
        """The :class:`~ej_gym.task.geometry.DiskRegion` or
        :class:`~ej_gym.task.geometry.PolygonRegion` equal to this Goal (itself for those)."""

    def margin(self, points: Any) -> np.ndarray:
        """:meth:`region`'s exact signed margin, m."""
        return self.region().margin(points)


# ---------------------------------------------------------------------------------------------
# Registration and the dictionary form
# ---------------------------------------------------------------------------------------------

_T = TypeVar("_T", bound=type)


def _kind_of(cls: type, name: str) -> ShapeKind:
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"register: {cls.__name__} must be a dataclass")
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"register: the type name must be an identifier, got {name!r}")
    fields = [f for f in dataclasses.fields(cls) if f.init]
    required = tuple(
        f.name
        for f in fields
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    optional = tuple(f.name for f in fields if f.name not in required)
    if "type" in required + optional:
        raise ValueError(f"register: {cls.__name__} has a field named 'type' (the TOML tag)")
    return ShapeKind(name=name, cls=cls, required=required, optional=optional)


def _register(table: dict[str, ShapeKind], base: type, name: str, what: str) -> Callable[[_T], _T]:
    def decorate(cls: _T) -> _T:
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise TypeError(f"register_{what}: {cls!r} must subclass {base.__name__}")
        kind = _kind_of(cls, name)
        old = table.get(name)
        if old is not None and old.cls.__qualname__ != cls.__qualname__:
            raise ValueError(
                f"register_{what}: type {name!r} is taken by {old.cls.__name__}; "
                "choose another name"
            )
        cls.kind = name  # type: ignore[attr-defined]
        table[name] = kind
        return cls

    return decorate


def register_obstacle(name: str) -> Callable[[_T], _T]:
    """Class decorator: register an :class:`Obstacle` dataclass under the TOML ``type`` ``name``.

    Raises:
        TypeError: the class is not a dataclass subclassing :class:`Obstacle`.
        ValueError: ``name`` is taken by another class, or not an identifier.
    """
    return _register(OBSTACLE_SHAPES, Obstacle, name, "obstacle")


def register_goal(name: str) -> Callable[[_T], _T]:
    """Class decorator: register a :class:`GoalShape` dataclass under the TOML ``type`` ``name``.

    Raises:
        TypeError: the class is not a dataclass subclassing :class:`GoalShape`.
        ValueError: ``name`` is taken by another class, or not an identifier.
    """
    return _register(GOAL_SHAPES, GoalShape, name, "goal")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def shape_to_dict(shape: Any) -> dict[str, Any]:
    """``{"type": kind, <field>: <plain value>, ...}`` of a registered shape; a field whose
    metadata sets :data:`OMIT_DEFAULT` is left out while it equals its default."""
    out: dict[str, Any] = {"type": type(shape).kind}
    for f in dataclasses.fields(shape):
        if not f.init:
            continue
        value = getattr(shape, f.name)
        if f.metadata.get(OMIT_DEFAULT) and f.default is not dataclasses.MISSING:
            if value == f.default:
                continue
        out[f.name] = _plain(value)
    return out


def shape_from_dict(data: Any, table: Mapping[str, ShapeKind], what: str) -> Any:
    """Build a registered shape from its dictionary form.

    Args:
        data: a mapping with a ``"type"`` key and that shape's keys.
        table: :data:`OBSTACLE_SHAPES` or :data:`GOAL_SHAPES` (or a subset of one).
        what: ``"obstacle"`` or ``"region"``, for the messages.

    Raises:
        ValueError: not a mapping, a missing or unknown ``type``, an unknown key (with the
            closest known one), a missing key, or the shape's own check.
    """
    kind = shape_kind(data, table, what)
    unknown = sorted(set(data) - set(kind.keys))
    if unknown:
        hints = [h for h in (closest_name(k, kind.keys) for k in unknown) if h]
        hint = f" (did you mean {', '.join(repr(h) for h in hints)}?)" if hints else ""
        raise ValueError(
            f"{what} {kind.name!r}: unknown key(s) {unknown}{hint}; known: {sorted(kind.keys)}"
        )
    missing = sorted(set(kind.required) - set(data))
    if missing:
        raise ValueError(f"{what} {kind.name!r}: missing key(s) {missing}")
    return kind.cls(**{k: v for k, v in data.items() if k != "type"})


def shape_kind(data: Any, table: Mapping[str, ShapeKind], what: str) -> ShapeKind:
    """The registered kind ``data["type"]`` names.

    Raises:
        ValueError: not a mapping, no ``type``, or an unknown one (with the closest known name).
    """
    if not isinstance(data, Mapping) or "type" not in data:
        raise ValueError(f"{what}: missing key 'type' (one of {sorted(table)})")
    name = data["type"]
    if not isinstance(name, str) or name not in table:
        hint = closest_name(name, table) if isinstance(name, str) else None
        near = f" (did you mean {hint!r}?)" if hint else ""
        raise ValueError(f"{what}: unknown type {name!r}{near}; known: {sorted(table)}")
    return table[name]
