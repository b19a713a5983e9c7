"""Planar workspace geometry: static obstacles, goal regions, and exact link clearances.

A planar N-link arm is described by its joint positions ``p_0 .. p_N`` (``p_0`` the base), an
array of shape ``(N + 1, 2)`` in metres; link ``k`` is the segment ``[p_k, p_{k+1}]``, a capsule of
half-width ``w_k``. Obstacles are convex and static, each a convex core (a point, a segment or a
convex polygon) grown by a radius: :class:`Circle`, :class:`Polygon` (convex, optionally rounded),
:class:`Segment` (a capsule of radius ``r >= 0``) and any shape registered in
:mod:`~ej_gym.task.geometry.registry`. :class:`ObstacleWorld` holds them as pymunk shapes (for
rendering and inspection) and as packed arrays for the compiled (numba) kernels;
:func:`obstacles_from_space` reads them back from a pymunk space.

What "exact" means for these distances (closed forms, their rounding bound, the margin a sound
caller subtracts) and the conventions (clearance, collision, regions):
``docs/theory.md#workspace-geometry``.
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
