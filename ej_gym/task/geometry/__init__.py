"""Planar workspace geometry: static obstacles, goal regions, and exact link clearances.

A planar N-link arm is described by its joint positions ``p_0 .. p_N`` (``p_0`` the base), an
array of shape ``(N + 1, 2)`` in metres; link ``k`` is the segment ``[p_k, p_{k+1}]``, a capsule of
half-width ``w_k``. Obstacles are convex and static, each a convex core (a point, a segment or a
convex polygon) grown by a radius: :class:`Circle`, :class:`Polygon` (convex, optionally rounded),
:class:`Segment` (a capsule of radius ``r >= 0``) and any shape registered in
:mod:`~ej_gym.task.geometry.registry`. :class:`ObstacleWorld` holds them as pymunk shapes (for
rendering and inspection) and as packed arrays for the compiled (numba) kernels;
:func:`obstacles_from_space` reads them back from a pymunk space.

What "exact" means here:
    Every distance is a closed-form expression (projections, cross products, one square root),
    not an iterative or bisected approximation. Distances between disjoint convex sets are
    attained at a vertex of one set and an edge of the other, so the segment-polygon distance is
    a minimum over finitely many point-segment distances plus an intersection test; a zero
    result means the sets intersect or touch. The formulas are evaluated in IEEE double
    precision, so a computed distance ``d_hat`` differs from the true distance ``d`` by rounding
    only: ``|d_hat - d| <= c * eps * L`` with ``eps = 2.2e-16``, ``L`` the largest coordinate
    magnitude involved (m) and ``c`` a small constant (about 10); for coordinates of order 1 m
    that is about 1e-15 m. Near-degenerate crossings (segments meeting at a grazing angle) are
    covered by the same bound: when the orientation test misclassifies a crossing, some
    endpoint lies within that rounding distance of the other segment. A caller that needs a
    sound inequality (the certificate of docs/theory.md#rollout-certificate) subtracts a rounding
    margin, e.g.
    ``clearance - 1e-12 * max(1, L)``, before comparing, or inflates the half-widths by it.

Conventions:
    * A link is a zero-width segment for :meth:`ObstacleWorld.link_distances`; an obstacle counts
      with its radius (the distance to its core minus the radius, floored at 0).
    * ``clearance = distance - half_width``; touching is a collision: a configuration is in
      collision iff some link has ``clearance <= 0`` (equivalently ``distance <= half_width``).
    * Regions are closed sets; ``margin`` is the exact signed distance to the region boundary,
      positive inside, and ``contains(p) == (margin(p) >= 0)``.
"""

from ej_gym.task.geometry.kernels import (
    config_collides,
    config_link_distances,
    point_segment_distance,
    segment_circle_distance,
    segment_core_closest_pair,
    segment_polygon_distance,
    segment_segment_distance,
)
from ej_gym.task.geometry.registry import (
    GOAL_SHAPES,
    OBSTACLE_SHAPES,
    GoalShape,
    Obstacle,
    WorkspaceGoal,
    register_goal,
    register_obstacle,
)
from ej_gym.task.geometry.shapes import (
    Circle,
    DiskRegion,
    Polygon,
    PolygonRegion,
    Region,
    Segment,
    obstacle_from_dict,
    region_from_dict,
)
from ej_gym.task.geometry.world import (
    LinkNearest,
    ObstacleWorld,
    PointNearest,
    obstacles_from_space,
)

__all__ = [
    "GOAL_SHAPES",
    "OBSTACLE_SHAPES",
    "Circle",
    "DiskRegion",
    "GoalShape",
    "LinkNearest",
    "Obstacle",
    "ObstacleWorld",
    "PointNearest",
    "Polygon",
    "PolygonRegion",
    "Region",
    "Segment",
    "WorkspaceGoal",
    "config_collides",
    "config_link_distances",
    "obstacle_from_dict",
    "obstacles_from_space",
    "point_segment_distance",
    "region_from_dict",
    "register_goal",
    "register_obstacle",
    "segment_circle_distance",
    "segment_core_closest_pair",
    "segment_polygon_distance",
    "segment_segment_distance",
]
