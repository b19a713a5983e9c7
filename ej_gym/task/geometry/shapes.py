"""The built-in obstacles and goal regions of the planar workspace: :class:`Circle`,
:class:`Polygon` (optionally rounded), :class:`Segment` (a capsule), :class:`DiskRegion`,
:class:`PolygonRegion`, validated at construction and registered in
:mod:`~ej_gym.task.geometry.registry` (conventions in :mod:`ej_gym.task.geometry`)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from ej_gym.task.geometry.registry import (
    GOAL_SHAPES,
    OBSTACLE_SHAPES,
    OMIT_DEFAULT,
    Obstacle,
    WorkspaceGoal,
    register_goal,
    register_obstacle,
    shape_from_dict,
)

__all__ = [
    "Circle",
    "DiskRegion",
    "Obstacle",
    "Polygon",
    "PolygonRegion",
    "Region",
    "Segment",
    "as_points",
    "check_keys",
    "obstacle_from_dict",
    "region_from_dict",
]

# Relative tolerance below which two consecutive polygon edges count as collinear.
_COLLINEAR_RTOL = 1e-12

# ---------------------------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------------------------


def _as_point(value: Any, owner: str, field: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{owner}.{field}: not a numeric 2-vector ({exc})") from None
    if arr.shape != (2,):
        raise ValueError(f"{owner}.{field}: must have shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{field}: must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _as_scalar(value: Any, owner: str, field: str, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}.{field}: must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{owner}.{field}: must be finite, got {x}")
    if positive and x <= 0.0:
        raise ValueError(f"{owner}.{field}: must be > 0, got {x}")
    if not positive and x < 0.0:
        raise ValueError(f"{owner}.{field}: must be >= 0, got {x}")
    return x


def _convex_ccw(value: Any, owner: str, field: str = "vertices") -> np.ndarray:
    """Validate a strictly convex simple polygon and return its vertices counter-clockwise."""
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{owner}.{field}: not a numeric (M, 2) array ({exc})") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{owner}.{field}: must have shape (M, 2), got {v.shape}")
    if v.shape[0] < 3:
        raise ValueError(f"{owner}.{field}: a polygon needs at least 3 vertices, got {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}.{field}: every vertex must be finite")
    e = np.roll(v, -1, axis=0) - v  # e[i] = v[i+1] - v[i]
    lengths = np.hypot(e[:, 0], e[:, 1])
    if np.any(lengths == 0.0):
        i = int(np.argmin(lengths))
        raise ValueError(
            f"{owner}.{field}: repeated consecutive vertices {i} and {(i + 1) % len(v)} "
            "(zero-length edge)"
        )
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]
    dot = e[:, 0] * e_next[:, 0] + e[:, 1] * e_next[:, 1]
    if np.any(np.abs(cross) <= _COLLINEAR_RTOL * lengths * np.roll(lengths, -1)):
        i = int(np.argmin(np.abs(cross) / (lengths * np.roll(lengths, -1))))
        raise ValueError(
            f"{owner}.{field}: vertex {(i + 1) % len(v)} is collinear with its neighbours "
            "(degenerate polygon)"
        )
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise ValueError(f"{owner}.{field}: polygon is not convex (turns change sign)")
    turning = float(np.sum(np.arctan2(cross, dot)))
    if abs(abs(turning) - 2.0 * math.pi) > 1e-6:
        raise ValueError(
            f"{owner}.{field}: polygon is self-intersecting (winds {turning / (2 * math.pi):.0f} "
            "times)"
        )
    if cross[0] < 0:
        v = v[::-1]
    v = np.ascontiguousarray(v)
    v.setflags(write=False)
    return v


def check_keys(data: Any, owner: str, required: set[str], optional: set[str]) -> None:
    """Raise ``ValueError`` naming ``owner`` unless ``data`` is a mapping with the required keys
    and no others."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{owner}: expected a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - required - optional - {"type"})
    if unknown:
        raise ValueError(
            f"{owner}: unknown key(s) {unknown}; known: {sorted(required | optional | {'type'})}"
        )
    missing = sorted(required - set(data))
    if missing:
        raise ValueError(f"{owner}: missing key(s) {missing}")


class _ArrayEqMixin:
    """Value equality and hashing for frozen dataclasses holding numpy arrays."""

    def _key(self) -> tuple:
        return tuple(
            (f.name, v.tobytes() if isinstance(v, np.ndarray) else v)
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
            for v in (getattr(self, f.name),)
        )

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))


# ---------------------------------------------------------------------------------------------
# Obstacles
# ---------------------------------------------------------------------------------------------


@register_obstacle("circle")
@dataclasses.dataclass(frozen=True, eq=False)
class Circle(_ArrayEqMixin, Obstacle):
    """A solid disk obstacle.

    Attributes:
        center: centre, shape ``(2,)``, m. Finite.
        radius: radius, m. Finite and > 0.

    Raises:
        ValueError: naming the field and the reason.
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _as_point(self.center, "Circle", "center"))
        object.__setattr__(
            self, "radius", _as_scalar(self.radius, "Circle", "radius", positive=True)
        )

    def core(self) -> tuple[np.ndarray, float]:
        """The centre (a point core) and the radius."""
        return self.center[None, :], self.radius


@register_obstacle("polygon")
@dataclasses.dataclass(frozen=True, eq=False)
class Polygon(_ArrayEqMixin, Obstacle):
    """A solid strictly convex polygon obstacle, optionally rounded.

    Attributes:
        vertices: shape ``(M, 2)``, m, ``M >= 3``, in either order; stored counter-clockwise.
            Finite, no repeated or collinear consecutive vertices, convex and simple.
        radius: m, finite and >= 0 (default 0): the obstacle is every point within ``radius``
            of the polygon (a pymunk ``Poly``'s rounding radius). Left out of :meth:`to_dict`
            when 0.

    Raises:
        ValueError: naming the field and the reason.
    """

    vertices: np.ndarray
    radius: float = dataclasses.field(default=0.0, metadata={OMIT_DEFAULT: True})

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _convex_ccw(self.vertices, "Polygon"))
        object.__setattr__(
            self, "radius", _as_scalar(self.radius, "Polygon", "radius", positive=False)
        )

    def core(self) -> tuple[np.ndarray, float]:
        """The vertices (counter-clockwise) and the rounding radius."""
        return self.vertices, self.radius


@register_obstacle("segment")
@dataclasses.dataclass(frozen=True, eq=False)
class Segment(_ArrayEqMixin, Obstacle):
    """A capsule obstacle: all points within ``radius`` of the segment ``[a, b]``.

    Attributes:
        a: first endpoint, shape ``(2,)``, m. Finite.
        b: second endpoint, shape ``(2,)``, m. Finite and different from ``a``.
        radius: m. Finite and >= 0 (0: a zero-width wall).

    Raises:
        ValueError: naming the field and the reason.
    """

    a: np.ndarray
    b: np.ndarray
    radius: float = 0.0

    def __post_init__(self) -> None:
        a = _as_point(self.a, "Segment", "a")
        b = _as_point(self.b, "Segment", "b")
        if np.array_equal(a, b):
            raise ValueError(f"Segment.b: equals Segment.a {a.tolist()} (zero-length segment)")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(
            self, "radius", _as_scalar(self.radius, "Segment", "radius", positive=False)
        )

    def core(self) -> tuple[np.ndarray, float]:
        """The two endpoints (a segment core) and the radius."""
        return np.stack([self.a, self.b]), self.radius


def obstacle_from_dict(data: Mapping[str, Any]) -> Obstacle:
    """Inverse of ``to_dict`` of an obstacle.

    Args:
        data: a mapping with a ``"type"`` key (a registered obstacle type:
            :data:`~ej_gym.task.geometry.registry.OBSTACLE_SHAPES`, ``"circle"``, ``"polygon"``,
            ``"segment"``, ...) and that type's fields (``radius`` of a segment or a polygon
            defaults to 0).

    Raises:
        ValueError: unknown type, unknown or missing key (named), or an invalid value.
    """
    return shape_from_dict(data, OBSTACLE_SHAPES, "obstacle")


# ---------------------------------------------------------------------------------------------
# Goal regions
# ---------------------------------------------------------------------------------------------


def as_points(points: Any, owner: str) -> np.ndarray:
    """``points`` as a finite float64 array (..., 2); ``ValueError`` naming ``owner`` otherwise."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ValueError(f"{owner}: points must have shape (..., 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{owner}: points must be finite")
    return p


@register_goal("disk")
@dataclasses.dataclass(frozen=True, eq=False)
class DiskRegion(_ArrayEqMixin, WorkspaceGoal):
    """A closed disk goal region.

    Attributes:
        center: shape ``(2,)``, m. Finite.
        radius: m. Finite and > 0.
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _as_point(self.center, "DiskRegion", "center"))
        object.__setattr__(
            self, "radius", _as_scalar(self.radius, "DiskRegion", "radius", positive=True)
        )

    def margin(self, points: Any) -> np.ndarray:
        """Exact signed distance to the circle, m: ``radius - |p - center|``.

        Args:
            points: shape ``(..., 2)``, m.

        Returns:
            Shape ``(...)``; positive inside, 0 on the boundary, negative outside.
        """
        p = as_points(points, "DiskRegion.margin")
        return self.radius - np.hypot(p[..., 0] - self.center[0], p[..., 1] - self.center[1])

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point lies in the closed disk, shape ``(...)``."""
        return self.margin(points) >= 0.0

    def region(self) -> DiskRegion:
        """Itself."""
        return self


@register_goal("polygon")
@dataclasses.dataclass(frozen=True, eq=False)
class PolygonRegion(_ArrayEqMixin, WorkspaceGoal):
    """A closed strictly convex polygonal goal region.

    Attributes:
        vertices: shape ``(M, 2)``, m, ``M >= 3``; validated like :class:`Polygon`, stored CCW.
    """

    vertices: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _convex_ccw(self.vertices, "PolygonRegion"))

    def _line_distances(self, p: np.ndarray) -> np.ndarray:
        v = self.vertices
        e = np.roll(v, -1, axis=0) - v
        length = np.hypot(e[:, 0], e[:, 1])
        d = p[..., None, :] - v  # (..., M, 2)
        return (e[:, 0] * d[..., 1] - e[:, 1] * d[..., 0]) / length  # inward positive

    def margin(self, points: Any) -> np.ndarray:
        """Exact signed distance to the polygon boundary, m.

        Inside (all edge lines on the inner side) it is the minimum over edges of the distance to
        the edge's supporting line, which for a convex polygon equals the distance to the
        boundary; outside it is minus the distance to the polygon (minimum over edges of the
        point-segment distance).

        Args:
            points: shape ``(..., 2)``, m.

        Returns:
            Shape ``(...)``; positive inside, 0 on the boundary, negative outside.
        """
        p = as_points(points, "PolygonRegion.margin")
        inner = np.asarray(self._line_distances(p).min(axis=-1))
        outside = inner < 0.0
        if not np.any(outside):
            return inner
        v = self.vertices
        w = np.roll(v, -1, axis=0)
        dist = _np_point_segment(p[..., None, :], v, w).min(axis=-1)
        return np.where(outside, -dist, inner)

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point lies in the closed polygon, shape ``(...)``."""
        p = as_points(points, "PolygonRegion.contains")
        return self._line_distances(p).min(axis=-1) >= 0.0

    def region(self) -> PolygonRegion:
        """Itself."""
        return self


Region = DiskRegion | PolygonRegion


def region_from_dict(data: Mapping[str, Any]) -> WorkspaceGoal:
    """Inverse of ``to_dict`` of a workspace region (``"type"``: ``"disk"``, ``"polygon"`` or
    another registered workspace Goal type).

    Raises:
        ValueError: unknown type, unknown or missing key (named), or an invalid value.
    """
    workspace = {k: v for k, v in GOAL_SHAPES.items() if issubclass(v.cls, WorkspaceGoal)}
    return shape_from_dict(data, workspace, "region")


def _np_point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vectorised point-segment distance (numpy broadcasting), same formula as the kernel."""
    e = b - a
    d = p - a
    l2 = np.sum(e * e, axis=-1)
    safe = np.where(l2 > 0.0, l2, 1.0)
    t = np.clip(np.sum(d * e, axis=-1) / safe, 0.0, 1.0)
    t = np.where(l2 > 0.0, t, 0.0)
    r = d - t[..., None] * e
    return np.hypot(r[..., 0], r[..., 1])
