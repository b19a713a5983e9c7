"""The obstacle world: obstacles as pymunk shapes and packed arrays, with exact link and point
clearances (:class:`ObstacleWorld`), and the obstacles of a pymunk space
(:func:`obstacles_from_space`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import pymunk

from ej_gym.task.geometry.kernels import (
    batch_collides,
    batch_link_distances,
    batch_point_distances,
    config_collides,
)
from ej_gym.task.geometry.registry import Obstacle
from ej_gym.task.geometry.shapes import (
    Circle,
    Polygon,
    Segment,
    _convex_ccw,
    as_points,
    check_keys,
    obstacle_from_dict,
)

__all__ = [
    "LinkNearest",
    "ObstacleWorld",
    "PointNearest",
    "obstacle_core",
    "obstacles_from_space",
    "pack_obstacles",
]

# Relative inflation of the bounding radii used for culling (culling then never changes a result).
_CULL_INFLATE = 1e-9


# ---------------------------------------------------------------------------------------------
# The world
# ---------------------------------------------------------------------------------------------


class LinkNearest(NamedTuple):
    """Per-link nearest obstacle (arrays of shape ``(..., N)``)."""

    distance: np.ndarray
    """Distance of the link segment (zero width) to the nearest obstacle, m (+inf: none)."""
    clearance: np.ndarray
    """``distance - half_width``, m (<= 0: collision)."""
    obstacle: np.ndarray
    """Index into ``ObstacleWorld.obstacles`` of the binding obstacle, int64 (-1: none)."""


class PointNearest(NamedTuple):
    """Per-point nearest obstacle (arrays of shape ``(...)``)."""

    distance: np.ndarray
    """Distance to the nearest obstacle, m (0 inside, +inf: no obstacles)."""
    obstacle: np.ndarray
    """Index of the nearest obstacle, int64 (-1: none)."""


def obstacle_core(obstacle: Obstacle, owner: str = "obstacle") -> tuple[np.ndarray, float]:
    """An obstacle's :meth:`~ej_gym.task.geometry.registry.Obstacle.core`, checked: a finite
    point, two distinct finite points, or a strictly convex polygon (returned counter-clockwise),
    and a finite radius ``>= 0``.

    Raises:
        ValueError: naming ``owner`` and what is wrong with the core.
    """
    try:
        verts, radius = obstacle.core()
        v = np.array(verts, dtype=np.float64)
        r = float(radius)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{owner}: core() must return (vertices (M, 2), radius): {exc}") from None
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 1:
        raise ValueError(f"{owner}: core vertices must have shape (M, 2), M >= 1, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}: core vertices must be finite")
    if not (np.isfinite(r) and r >= 0.0):
        raise ValueError(f"{owner}: core radius must be finite and >= 0, got {r}")
    if v.shape[0] == 2 and np.array_equal(v[0], v[1]):
        raise ValueError(f"{owner}: a segment core needs two distinct endpoints")
    if v.shape[0] >= 3:
        v = np.array(_convex_ccw(v, owner, "core"))
    return np.ascontiguousarray(v), r


def pack_obstacles(obstacles: Sequence[Obstacle]) -> tuple[np.ndarray, np.ndarray]:
    """The packed ``(table (K, 6), vertices (V, 2))`` of the obstacles' cores (layout in
    :mod:`ej_gym.task.geometry.kernels`).

    Raises:
        ValueError: an obstacle's core is malformed (:func:`obstacle_core`).
    """
    rows: list[list[float]] = []
    chunks: list[np.ndarray] = []
    start = 0
    for i, ob in enumerate(obstacles):
        v, radius = obstacle_core(ob, f"obstacles[{i}] ({type(ob).__name__})")
        center = v.mean(axis=0)
        bound = float(np.max(np.hypot(v[:, 0] - center[0], v[:, 1] - center[1]))) + radius
        bound = bound * (1.0 + _CULL_INFLATE) + _CULL_INFLATE
        rows.append([start, start + len(v), radius, center[0], center[1], bound])
        chunks.append(v)
        start += len(v)
    table = np.array(rows, dtype=np.float64).reshape(-1, 6)
    verts = np.ascontiguousarray(
        np.concatenate(chunks) if chunks else np.zeros((0, 2)), dtype=np.float64
    )
    table.setflags(write=False)
    verts.setflags(write=False)
    return table, verts


class ObstacleWorld:
    """A static set of convex obstacles with exact, batched link-clearance queries.

    Args:
        obstacles: the obstacles (any registered
            :class:`~ej_gym.task.geometry.registry.Obstacle`: :class:`Circle`,
            :class:`Polygon`, :class:`Segment`, ...); their order defines the indices reported
            by :meth:`nearest`.

    Attributes:
        obstacles: the obstacles, a tuple.
        space: a ``pymunk.Space`` holding one static shape per obstacle (rendering, inspection).
        shapes: those pymunk shapes, in obstacle order.
        table, vertices: packed read-only arrays for :func:`config_collides` and
            :func:`config_link_distances` (see the layout comment in the source).

    Raises:
        TypeError: an item is not an :class:`~ej_gym.task.geometry.registry.Obstacle`.
        ValueError: an obstacle's core is malformed.
    """

    def __init__(self, obstacles: Sequence[Obstacle] = ()) -> None:
        obs = tuple(obstacles)
        for i, ob in enumerate(obs):
            if not isinstance(ob, Obstacle):
                raise TypeError(
                    f"ObstacleWorld.obstacles[{i}]: expected an Obstacle (Circle, Polygon, "
                    f"Segment, ...), got {type(ob).__name__}"
                )
        self.obstacles: tuple[Obstacle, ...] = obs
        self.space = pymunk.Space()
        self.shapes: tuple[pymunk.Shape, ...] = tuple(
            ob.to_pymunk(self.space.static_body) for ob in obs
        )
        if self.shapes:
            self.space.add(*self.shapes)
        self.table, self.vertices = pack_obstacles(obs)

    def __len__(self) -> int:
        return len(self.obstacles)

    def __repr__(self) -> str:
        return f"ObstacleWorld({list(self.obstacles)!r})"

    def to_dict(self) -> dict[str, Any]:
        """``{"obstacles": [obstacle.to_dict(), ...]}``."""
        return {"obstacles": [ob.to_dict() for ob in self.obstacles]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObstacleWorld:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming the key."""
        check_keys(data, "ObstacleWorld", {"obstacles"}, set())
        return cls([obstacle_from_dict(d) for d in data["obstacles"]])

    @classmethod
    def from_space(cls, space: pymunk.Space, *, skip_moving: bool = False) -> ObstacleWorld:
        """The world of a pymunk space's static shapes (:func:`obstacles_from_space`)."""
        return cls(obstacles_from_space(space, skip_moving=skip_moving))

    # -- argument checks ------------------------------------------------------------------

    @staticmethod
    def _joints(joints: Any) -> tuple[np.ndarray, tuple[int, ...]]:
        j = np.asarray(joints, dtype=np.float64)
        if j.ndim < 2 or j.shape[-1] != 2 or j.shape[-2] < 2:
            raise ValueError(f"joints: must have shape (..., N + 1, 2) with N >= 1, got {j.shape}")
        if not np.all(np.isfinite(j)):
            raise ValueError("joints: every coordinate must be finite")
        lead = j.shape[:-2]
        return np.ascontiguousarray(j.reshape((-1, *j.shape[-2:]))), lead

    @staticmethod
    def _half_widths(half_widths: Any, n_links: int) -> np.ndarray:
        w = np.asarray(half_widths, dtype=np.float64)
        if w.ndim == 0:
            w = np.full(n_links, float(w))
        if w.shape != (n_links,):
            raise ValueError(f"half_widths: must have shape ({n_links},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0.0):
            raise ValueError(f"half_widths: must be finite and >= 0, got {w.tolist()}")
        return np.ascontiguousarray(w)

    # -- queries --------------------------------------------------------------------------

    def _link_query(self, joints: Any) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
        j, lead = self._joints(joints)
        n = j.shape[1] - 1
        dist = np.empty((j.shape[0], n))
        idx = np.empty((j.shape[0], n), dtype=np.int64)
        batch_link_distances(j, self.table, self.vertices, dist, idx)
        return dist.reshape((*lead, n)), idx.reshape((*lead, n)), lead

    def link_distances(self, joints: Any) -> np.ndarray:
        """Exact distance of each link segment (zero width) to the nearest obstacle.

        Args:
            joints: joint positions ``(..., N + 1, 2)``, m; link k is ``[p_k, p_{k+1}]``.

        Returns:
            ``(..., N)``, m; 0 where a link meets an obstacle, +inf with no obstacles.

        Raises:
            ValueError: bad shape or non-finite coordinates.
        """
        return self._link_query(joints)[0]

    def link_clearances(self, joints: Any, half_widths: Any) -> np.ndarray:
        """``link_distances(joints) - half_widths``, m; ``<= 0`` means collision.

        Args:
            joints: ``(..., N + 1, 2)``, m.
            half_widths: ``(N,)`` (or a scalar for all links), m, >= 0.
        """
        dist = self.link_distances(joints)
        return dist - self._half_widths(half_widths, dist.shape[-1])

    def nearest(self, joints: Any, half_widths: Any) -> LinkNearest:
        """Per-link distance, clearance and index of the binding (nearest) obstacle.

        On ties (including several obstacles at distance 0) the lowest index is reported.

        Args:
            joints: ``(..., N + 1, 2)``, m.
            half_widths: ``(N,)`` (or a scalar), m, >= 0.
        """
        dist, idx, _ = self._link_query(joints)
        w = self._half_widths(half_widths, dist.shape[-1])
        return LinkNearest(distance=dist, clearance=dist - w, obstacle=idx)

    def in_collision(self, joints: Any, half_widths: Any) -> np.ndarray:
        """Whether each configuration collides: some link has clearance ``<= 0``.

        Equal, element for element, to ``(link_clearances(joints, w) <= 0).any(-1)``, but with
        early exit.

        Args:
            joints: ``(..., N + 1, 2)``, m.
            half_widths: ``(N,)`` (or a scalar), m, >= 0.

        Returns:
            Boolean array of shape ``(...)`` (0-d for one configuration).
        """
        j, lead = self._joints(joints)
        w = self._half_widths(half_widths, j.shape[1] - 1)
        return batch_collides(j, w, self.table, self.vertices).reshape(lead)

    def collides(self, joints: np.ndarray, half_widths: np.ndarray) -> bool:
        """Low-overhead check of ONE configuration, for per-state validity checkers.

        No argument conversion: ``joints`` must be a C-contiguous float64 ``(N + 1, 2)`` array and
        ``half_widths`` a float64 ``(N,)`` array. Non-finite joints count as a collision. Same
        result as :meth:`in_collision`. From numba code call :func:`config_collides` with
        ``world.table`` and ``world.vertices`` directly.
        """
        return config_collides(joints, half_widths, self.table, self.vertices)

    def point_nearest(self, points: Any) -> PointNearest:
        """Exact distance of points to the nearest obstacle (0 inside) and its index.

        Args:
            points: ``(..., 2)``, m.
        """
        p = as_points(points, "ObstacleWorld.point_distances")
        lead = p.shape[:-1]
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        dist = np.empty(flat.shape[0])
        idx = np.empty(flat.shape[0], dtype=np.int64)
        batch_point_distances(flat, self.table, self.vertices, dist, idx)
        return PointNearest(distance=dist.reshape(lead), obstacle=idx.reshape(lead))

    def point_distances(self, points: Any) -> np.ndarray:
        """Exact distance of points ``(..., 2)`` to the nearest obstacle, m (0 inside)."""
        return self.point_nearest(points).distance


def obstacles_from_space(space: pymunk.Space, *, skip_moving: bool = False) -> tuple[Obstacle, ...]:
    """The obstacles of a pymunk space: each shape of a static body, in ``space.shapes`` order.

    A ``pymunk.Circle`` becomes a :class:`Circle` (its offset moved to world coordinates), a
    ``pymunk.Segment`` a :class:`Segment` with its radius, a ``pymunk.Poly`` a :class:`Polygon`
    with its rounding radius (vertices in world coordinates, counter-clockwise). The inverse of
    :attr:`ObstacleWorld.space` for the built-in shapes: ``obstacles_from_space(world.space) ==
    world.obstacles`` up to the order of a polygon's vertices. A registered shape of another kind
    comes back as the built-in shape of its core (a rectangle as a :class:`Polygon`).

    Args:
        space: the pymunk space.
        skip_moving: leave out the shapes of dynamic and kinematic bodies instead of refusing
            them (an obstacle is static).

    Raises:
        TypeError: ``space`` is not a ``pymunk.Space``, or a shape is of a kind pymunk added
            after these three.
        ValueError: a shape on a moving body (unless ``skip_moving``), or one that is not a
            valid obstacle (a zero-radius circle, a degenerate polygon), naming the shape.
    """
    if not isinstance(space, pymunk.Space):
        raise TypeError(
            f"obstacles_from_space: expected a pymunk.Space, got {type(space).__name__}"
        )
    out: list[Obstacle] = []
    for i, shape in enumerate(space.shapes):
        body = shape.body
        where = f"obstacles_from_space: space.shapes[{i}] ({type(shape).__name__})"
        if body is None or body.body_type != pymunk.Body.STATIC:
            if skip_moving:
                continue
            raise ValueError(
                f"{where}: is attached to a moving body; an obstacle is static (pass "
                "skip_moving=True to leave such shapes out)"
            )

        def world(p: Any, body: pymunk.Body = body) -> np.ndarray:
            w = body.local_to_world(p)
            return np.array([float(w[0]), float(w[1])])

        try:
            if isinstance(shape, pymunk.Circle):
                out.append(Circle(world(shape.offset), float(shape.radius)))
            elif isinstance(shape, pymunk.Segment):
                out.append(Segment(world(shape.a), world(shape.b), float(shape.radius)))
            elif isinstance(shape, pymunk.Poly):
                verts = np.array([world(v) for v in shape.get_vertices()])
                out.append(Polygon(verts, float(shape.radius)))
            else:
                raise TypeError(f"{where}: unsupported pymunk shape type")
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return tuple(out)
