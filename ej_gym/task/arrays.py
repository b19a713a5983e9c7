"""The reach-avoid task in compiled form, shared by the env, the certificate and the planners.

:class:`TaskArrays` holds what every compiled consumer of a :class:`~ej_gym.task.scenario.Scenario`
needs, built once per scenario (``Scenario.task_arrays``). The numba kernels here take its
fields: forward kinematics, the exact link clearances, the goal margin and the task's evaluation
at a batch of configurations.

Goal encoding (``goal_kind``, ``goal_data``, ``goal_verts``):

- :data:`GOAL_DISK`: ``goal_data = (cx, cy, r)``; margin ``r - |p - c|``.
- :data:`GOAL_POLYGON`: ``goal_verts`` (M, 2) counter-clockwise; margin ``min_e dist(p, line_e)``
  inside and ``-min_e dist(p, edge_e)`` outside (exact signed distance to the boundary).
- :data:`GOAL_BOX`: ``goal_data = (low_1..low_N, high_1..high_N)``; margin
  ``min_i min(q_i - low_i, high_i - q_i)`` (signed max-norm distance to the box's boundary).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit

from ej_gym.task.geometry import DiskRegion, PolygonRegion, WorkspaceGoal, config_link_distances
from ej_gym.task.geometry.kernels import point_segment_squared, segment_obstacle_distance
from ej_gym.task.goals import JointBoxGoal

if TYPE_CHECKING:
    from ej_gym.task.scenario import Scenario

__all__ = [
    "GOAL_BOX",
    "GOAL_DISK",
    "GOAL_POLYGON",
    "TaskArrays",
    "evaluate_batch",
    "evaluate_one",
    "evaluate_row",
    "forward_kinematics",
    "goal_encoding",
    "goal_margin",
    "lever_matrix",
    "lever_weights",
    "link_distance",
    "point_segment_squared",
    "row_clearances",
    "task_arrays",
]

GOAL_DISK, GOAL_POLYGON, GOAL_BOX = 0, 1, 2
"""Values of :attr:`TaskArrays.goal_kind`: a workspace disk, a convex polygon, a joint box."""

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


def lever_matrix(link_lengths: np.ndarray) -> np.ndarray:
    """Lever arms of the chain, m.

    ``R[k, j] = l_j + ... + l_k`` for ``j <= k`` (0 above the diagonal): the largest distance from
    joint ``j`` to any point of link ``k`` in any configuration (triangle inequality,
    docs/theory.md#rollout-certificate).

    Args:
        link_lengths: (N,) link lengths, m.

    Returns:
        (N, N) C-contiguous float64.
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    n = lengths.shape[0]
    c = np.concatenate([[0.0], np.cumsum(lengths)])
    k = np.arange(n)[:, None]
    j = np.arange(n)[None, :]
    return np.ascontiguousarray(np.where(j <= k, c[k + 1] - c[j], 0.0))


def lever_weights(link_lengths: np.ndarray) -> np.ndarray:
    """Lever weights ``R_j = l_j + ... + l_N``, (N,), m.

    The largest distance from joint ``j`` to any point of the arm in any configuration.
    """
    lengths = np.asarray(link_lengths, dtype=np.float64)
    return np.ascontiguousarray(np.cumsum(lengths[::-1])[::-1])


class TaskArrays(NamedTuple):
    """The task of one scenario as C-contiguous float64 arrays for the compiled kernels.

    Build it with :func:`task_arrays` (or read the cached
    :attr:`Scenario.task_arrays <ej_gym.task.scenario.Scenario.task_arrays>`); treat the arrays as
    read-only, they are shared.
    """

    lengths: np.ndarray
    """(N,) link lengths, m."""
    half_widths: np.ndarray
    """(N,) link half-widths, m."""
    table: np.ndarray
    """(K, 6) obstacle table (:attr:`ej_gym.task.geometry.ObstacleWorld.table`)."""
    verts: np.ndarray
    """(V, 2) obstacle vertices the table indexes, m."""
    goal_kind: int
    """:data:`GOAL_DISK`, :data:`GOAL_POLYGON` or :data:`GOAL_BOX`."""
    goal_data: np.ndarray
    """The goal's numbers (module docstring)."""
    goal_verts: np.ndarray
    """(M, 2) polygon goal vertices, m ((0, 2) for other goals)."""
    goal_point: np.ndarray
    """(2,) reference point of the goal in the workspace (centre, centroid, or the end-effector at
    a joint box's centre), m."""
    lever: np.ndarray
    """(N, N) :func:`lever_matrix` of the link lengths, m."""

    @property
    def n_links(self) -> int:
        """Number of links N."""
        return int(self.lengths.shape[0])

    def inflated(self, inflation: float) -> TaskArrays:
        """The same task with every link half-width increased by ``inflation`` (m)."""
        widths = np.ascontiguousarray(self.half_widths + float(inflation), dtype=np.float64)
        return self._replace(half_widths=widths)


def goal_encoding(scenario: Scenario) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """The goal as ``(kind, data, polygon vertices, reference point)`` (module docstring); a
    workspace Goal through the disk or polygon it equals (its ``region()``).

    Raises:
        TypeError: for a goal type the kernels do not know.
    """
    goal = scenario.goal
    if isinstance(goal, WorkspaceGoal):
        goal = goal.region()
    empty = np.zeros((0, 2))
    if isinstance(goal, DiskRegion):
        data = np.array([goal.center[0], goal.center[1], goal.radius], dtype=np.float64)
        return GOAL_DISK, data, empty, np.array(goal.center, dtype=np.float64)
    if isinstance(goal, PolygonRegion):
        verts = np.ascontiguousarray(goal.vertices, dtype=np.float64)
        return GOAL_POLYGON, np.zeros(0), verts, verts.mean(axis=0)
    if isinstance(goal, JointBoxGoal):
        data = np.concatenate([goal.q_low, goal.q_high]).astype(np.float64)
        ref = scenario.end_effector(goal.center)
        return GOAL_BOX, data, empty, np.asarray(ref, dtype=np.float64)
    raise TypeError(f"unsupported goal type {type(goal).__name__}")


def task_arrays(scenario: Scenario) -> TaskArrays:
    """Pack the scenario's task for the kernels (prefer the cached ``scenario.task_arrays``)."""
    world = scenario.world
    lengths = np.ascontiguousarray(scenario.arm.link_lengths, dtype=np.float64)
    kind, data, gverts, point = goal_encoding(scenario)
    arrays = TaskArrays(
        lengths=lengths,
        half_widths=np.ascontiguousarray(scenario.link_half_widths, dtype=np.float64),
        table=np.ascontiguousarray(world.table, dtype=np.float64),
        verts=np.ascontiguousarray(world.vertices, dtype=np.float64),
        goal_kind=int(kind),
        goal_data=np.ascontiguousarray(data, dtype=np.float64),
        goal_verts=np.ascontiguousarray(gverts, dtype=np.float64),
        goal_point=np.ascontiguousarray(point, dtype=np.float64),
        lever=lever_matrix(lengths),
    )
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return arrays


@njit(**_JIT)
def forward_kinematics(q, lengths, joints):
    """Joint positions of configuration ``q`` (N,) written into ``joints`` (N + 1, 2), m.

    The base is at the origin and each angle is relative to the previous link.
    """
    phi = 0.0
    x = 0.0
    y = 0.0
    joints[0, 0] = 0.0
    joints[0, 1] = 0.0
    for k in range(q.shape[0]):
        phi += q[k]
        x += lengths[k] * np.cos(phi)
        y += lengths[k] * np.sin(phi)
        joints[k + 1, 0] = x
        joints[k + 1, 1] = y


@njit(**_JIT)
def _point_segment(px, py, ax, ay, bx, by):
    dx = bx - ax
    dy = by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / den
        t = min(1.0, max(0.0, t))
    ex = px - (ax + t * dx)
    ey = py - (ay + t * dy)
    return np.sqrt(ex * ex + ey * ey)


@njit(**_JIT)
def goal_margin(kind, gdata, gverts, px, py, q):
    """Signed goal margin (m for workspace goals, rad for a joint box), positive inside."""
    if kind == GOAL_DISK:
        dx = px - gdata[0]
        dy = py - gdata[1]
        return gdata[2] - np.sqrt(dx * dx + dy * dy)
    if kind == GOAL_POLYGON:
        m = gverts.shape[0]
        inner = np.inf
        for e in range(m):
            ax = gverts[e, 0]
            ay = gverts[e, 1]
            bx = gverts[(e + 1) % m, 0]
            by = gverts[(e + 1) % m, 1]
            ex = bx - ax
            ey = by - ay
            d = (ex * (py - ay) - ey * (px - ax)) / np.sqrt(ex * ex + ey * ey)
            inner = min(inner, d)
        if inner >= 0.0:
            return inner
        best = np.inf
        for e in range(m):
            d = _point_segment(
                px, py, gverts[e, 0], gverts[e, 1], gverts[(e + 1) % m, 0], gverts[(e + 1) % m, 1]
            )
            best = min(best, d)
        return -best
    n = q.shape[0]
    best = np.inf
    for i in range(n):
        best = min(best, min(q[i] - gdata[i], gdata[n + i] - q[i]))
    return best


@njit(**_JIT)
def evaluate_one(q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, dist, idx):
    """FK into ``joints``, clearances into ``dist``; returns (collision, min clearance, margin)."""
    n = q.shape[0]
    forward_kinematics(q, lengths, joints)
    config_link_distances(joints, table, verts, dist, idx)
    collision = False
    min_clear = np.inf
    for k in range(n):
        c = dist[k] - half_widths[k]
        dist[k] = c
        if c <= 0.0:
            collision = True
        if c < min_clear:
            min_clear = c
    margin = goal_margin(kind, gdata, gverts, joints[n, 0], joints[n, 1], q)
    return collision, min_clear, margin


@njit(**_JIT)
def evaluate_batch(
    q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, collision, margin
):
    """Evaluate the task at link angles ``q`` (B, N).

    Writes ``joints`` (B, N+1, 2), per-link ``clear`` (B, N) (distance minus half-width, m),
    ``collision`` (B,) bool (some clearance <= 0) and goal ``margin`` (B,).
    """
    nb, n = q.shape
    idx = np.empty(n, dtype=np.int64)
    for b in range(nb):
        c, _, m = evaluate_one(
            q[b], lengths, half_widths, table, verts, kind, gdata, gverts, joints[b], clear[b], idx
        )
        collision[b] = c
        margin[b] = m


# -- link clearances, nearest bound first -------------------------------------------------------
#
# The same distances as :func:`ej_gym.task.geometry.config_link_distances`, bit for bit: both take
# each obstacle's distance from ``ej_gym.task.geometry.kernels.segment_obstacle_distance`` (squared
# distances compared, one square root per obstacle: the square root is correctly rounded and
# monotone, so ``min_j sqrt(s_j) = sqrt(min_j s_j)`` exactly) and the minimum does not depend on
# the order the obstacles are visited in (a test compares the two on random configurations).


@njit(**_JIT)
def link_distance(ax, ay, bx, by, table, verts, lower):
    """Exact distance from the link segment ab to the nearest obstacle, m (+inf with none): the
    per-link value of :func:`ej_gym.task.geometry.config_link_distances`, bit for bit.

    Every obstacle's bounding circle bounds its distance from below (the same bound as
    geometry's); the obstacle with the smallest bound is evaluated first, so that the bound
    prunes most of the others (the minimum does not depend on the order; on paper-5r 12 % faster
    than the table's order). ``lower``: scratch (K,).
    """
    n_obst = table.shape[0]
    if n_obst == 0:
        return np.inf
    first = 0
    low = np.inf
    for k in range(n_obst):
        lb = np.sqrt(point_segment_squared(table[k, 3], table[k, 4], ax, ay, bx, by)) - table[k, 5]
        lower[k] = lb
        if lb < low:
            first = k
            low = lb
    best = segment_obstacle_distance(ax, ay, bx, by, table, verts, first)
    for k in range(n_obst):
        if best <= 0.0:
            break
        if k == first or lower[k] > best:
            continue
        d = segment_obstacle_distance(ax, ay, bx, by, table, verts, k)
        if d < best:
            best = d
    return best


@njit(**_JIT)
def evaluate_row(q, lengths, half_widths, table, verts, kind, gdata, gverts, joints, clear, b,
                  lower):  # fmt: skip
    """:func:`evaluate_one` of arm ``b`` at link angles ``q`` (N,), writing ``joints[b]`` and
    ``clear[b]`` in place; returns (collision, min clearance, margin). ``lower``: scratch (K,)."""
    forward_kinematics(q, lengths, joints[b])
    return row_clearances(q, half_widths, table, verts, kind, gdata, gverts, joints, clear, b,
                          lower)  # fmt: skip


@njit(**_JIT)
def row_clearances(q, half_widths, table, verts, kind, gdata, gverts, joints, clear, b, lower):
    """The second half of :func:`evaluate_row`, for arm ``b`` whose joint positions
    ``joints[b]`` are written already: the link clearances into ``clear[b]``; returns
    (collision, min clearance, margin)."""
    n = q.shape[0]
    collision = False
    min_clear = np.inf
    for k in range(n):
        ax = joints[b, k, 0]
        ay = joints[b, k, 1]
        dist = link_distance(ax, ay, joints[b, k + 1, 0], joints[b, k + 1, 1], table, verts, lower)
        c = dist - half_widths[k]
        clear[b, k] = c
        if c <= 0.0:
            collision = True
        if c < min_clear:
            min_clear = c
    margin = goal_margin(kind, gdata, gverts, joints[b, n, 0], joints[b, n, 1], q)
    return collision, min_clear, margin
