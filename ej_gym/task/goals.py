"""The Goal kinds: the workspace regions of :mod:`ej_gym.task.geometry` (``disk``, ``polygon``)
and the joint-space box :class:`JointBoxGoal` (``joint_box``), every kind registered in
:data:`~ej_gym.task.geometry.registry.GOAL_SHAPES`, with the points of a Goal tested at load."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from ej_gym.task.geometry import DiskRegion, PolygonRegion
from ej_gym.task.geometry.registry import GoalShape, WorkspaceGoal, register_goal
from ej_gym.task.init_set import check_box_bounds
from ej_gym.task.scenario_values import points, vector

__all__ = [
    "Goal",
    "JointBoxGoal",
    "box_test_points",
    "region_test_points",
    "workspace_extent",
]

Goal = GoalShape
"""A Goal: a workspace region for the end-effector (m, a
:class:`~ej_gym.task.geometry.registry.WorkspaceGoal`) or a joint-space one (rad, such as
:class:`JointBoxGoal`)."""

INIT_CHECK_SAMPLES = 1000
"""Uniform samples (seed 0) of a box tested at load, besides its corners."""
INIT_CHECK_CORNERS = 1024
"""The most box corners tested at load (all of them up to 10 joints, else a seeded subset)."""


@register_goal("joint_box")
@dataclasses.dataclass(frozen=True, eq=False)
class JointBoxGoal(GoalShape):
    """A goal given as a box in joint space (closed).

    Attributes:
        q_low, q_high: (N,) bounds, rad, finite, ``q_low < q_high`` (a goal needs an interior).

    Raises:
        ScenarioError: naming the field and the reason (joints numbered from 1).
    """

    space: ClassVar[str] = "joint"

    q_low: np.ndarray
    q_high: np.ndarray

    def __post_init__(self) -> None:
        src = "JointBoxGoal"
        lo = vector(self.q_low, src, "q_low")
        hi = vector(self.q_high, src, "q_high")
        check_box_bounds(lo, hi, src, ("q_low", "q_high"), strict=True)
        object.__setattr__(self, "q_low", lo)
        object.__setattr__(self, "q_high", hi)

    @property
    def n_joints(self) -> int:
        """N."""
        return int(self.q_low.shape[0])

    @property
    def center(self) -> np.ndarray:
        """Centre of the box, (N,), rad."""
        return 0.5 * (self.q_low + self.q_high)

    def margin(self, q: Any) -> np.ndarray:
        """``min_i min(q_i - q_low_i, q_high_i - q_i)``, rad, shape ``(...)``.

        The exact signed max-norm distance to the box boundary: positive inside (distance to the
        nearest face), 0 on the boundary, minus the max-norm distance to the box outside.
        """
        q = points(q, self.n_joints, "JointBoxGoal.margin")
        return np.minimum(q - self.q_low, self.q_high - q).min(axis=-1)

    def contains(self, q: Any) -> np.ndarray:
        """Whether each configuration lies in the closed box, shape ``(...)``."""
        return self.margin(q) >= 0.0

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "joint_box", "q_low": [...], "q_high": [...]}``."""
        return {"type": "joint_box", "q_low": self.q_low.tolist(), "q_high": self.q_high.tolist()}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, JointBoxGoal):
            return NotImplemented
        return np.array_equal(self.q_low, other.q_low) and np.array_equal(self.q_high, other.q_high)

    def __hash__(self) -> int:
        return hash((self.q_low.tobytes(), self.q_high.tobytes()))


def box_test_points(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(corners, samples)`` of the box ``[lo, hi]`` tested at load: every distinct corner up to
    10 joints, else :data:`INIT_CHECK_CORNERS` seeded ones; :data:`INIT_CHECK_SAMPLES` uniform
    samples, seed 0."""
    n = lo.shape[0]
    rng = np.random.default_rng(0)
    if 2**n <= INIT_CHECK_CORNERS:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
    else:
        bits = rng.integers(0, 2, size=(INIT_CHECK_CORNERS, n))
    corners = np.unique(np.where(bits == 1, hi, lo), axis=0)
    samples = rng.uniform(lo, hi, size=(INIT_CHECK_SAMPLES, n))
    return corners, samples


def region_test_points(goal: WorkspaceGoal) -> np.ndarray:
    """Points of a workspace Goal tested at load, (M, 2), m: for a disk 512 points of a Vogel
    spiral and 64 on the circle; for a convex polygon its vertices, 16 points on each edge and
    the points of a 32 x 32 grid over its bounding box that lie inside."""
    region = goal.region()
    if isinstance(region, DiskRegion):
        k = np.arange(512) + 0.5
        r = region.radius * np.sqrt(k / 512.0)
        theta = k * math.pi * (3.0 - math.sqrt(5.0))
        ring = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
        r = np.concatenate([r, np.full(64, region.radius)])
        theta = np.concatenate([theta, ring])
        return region.center + r[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    assert isinstance(region, PolygonRegion)
    v = region.vertices
    t = np.linspace(0.0, 1.0, 16, endpoint=False)[:, None, None]
    edges = (v + t * (np.roll(v, -1, axis=0) - v)).reshape(-1, 2)
    lo, hi = v.min(axis=0), v.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 32), np.linspace(lo[1], hi[1], 32))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    return np.concatenate([edges, grid[region.margin(grid) >= 0.0]])


def workspace_extent(goal: WorkspaceGoal) -> tuple[float, float]:
    """``(nearest, farthest)`` distance of a workspace Goal's points from the base (the
    origin), m (``nearest`` 0 when the Goal holds the base)."""
    region = goal.region()
    if isinstance(region, DiskRegion):
        dist = float(np.hypot(*region.center))
        return max(0.0, dist - region.radius), dist + region.radius
    assert isinstance(region, PolygonRegion)
    nearest = max(0.0, -float(region.margin(np.zeros((1, 2)))[0]))
    farthest = float(np.hypot(region.vertices[:, 0], region.vertices[:, 1]).max())
    return nearest, farthest
