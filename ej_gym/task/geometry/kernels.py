"""Compiled (numba) exact distance kernels on the packed obstacle arrays of
:class:`~ej_gym.task.geometry.ObstacleWorld`, and the exact primitives they are built from
(conventions and the rounding argument in :mod:`ej_gym.task.geometry`).

Every obstacle is a convex core ``C`` (a point, a segment or a strictly convex polygon) grown by
a radius ``r >= 0``, so one kernel, :func:`segment_core_scan`, computes every segment-obstacle
distance: the environment's clearances, the collision checks, the point distances and the closest
pair the box certificate takes its directions from.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from ej_gym.task.geometry.shapes import Polygon

__all__ = [
    "batch_collides",
    "batch_link_distances",
    "batch_point_distances",
    "config_collides",
    "config_link_distances",
    "point_segment_distance",
    "point_segment_squared",
    "segment_circle_distance",
    "segment_core_closest_pair",
    "segment_core_scan",
    "segment_core_squared",
    "segment_obstacle_distance",
    "segment_polygon_distance",
    "segment_segment_distance",
]

# ---------------------------------------------------------------------------------------------
# Packed obstacle layout (built by ej_gym.task.geometry.world.pack_obstacles from each
# obstacle's core and radius):
#   vertices: (V, 2) float64, every obstacle's core vertices concatenated (polygons CCW);
#   table:    (K, 6) float64, row k = [start, stop, radius, bcx, bcy, bound_radius] where
#             vertices[start:stop] is obstacle k's core (1 vertex: a point, 2: a segment, >= 3:
#             a strictly convex polygon), radius the radius it is grown by, and the bounding
#             circle (bcx, bcy, bound_radius) contains the obstacle (inflated: culling only).
# ---------------------------------------------------------------------------------------------

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}
# the options of the squared-distance kernels, which ej_gym.task.arrays's link clearances call too
_SQUARED_JIT = _JIT


@numba.njit(**_JIT)
def _opposite(u: float, v: float) -> bool:
    return (u > 0.0 and v < 0.0) or (u < 0.0 and v > 0.0)


@numba.njit(**_JIT)
def _foot(px: float, py: float, vx: float, vy: float, ex: float, ey: float) -> float:
    """The parameter ``t`` in [0, 1] of the point ``v + t e`` of a segment nearest ``p``:
    ``clip(((p - v) . e) / |e|^2, 0, 1)`` (0 for a zero-length segment), with the division only
    when the projection falls inside."""
    dot = (px - vx) * ex + (py - vy) * ey
    if dot <= 0.0:
        return 0.0
    l2 = ex * ex + ey * ey
    if l2 <= 0.0:
        return 0.0
    if dot >= l2:
        return 1.0
    return dot / l2


@numba.njit(**_JIT)
def _norm(x: float, y: float, euclidean: bool) -> float:
    """``math.hypot(x, y)`` or ``x^2 + y^2``."""
    return math.hypot(x, y) if euclidean else x * x + y * y


@numba.njit(**_SQUARED_JIT)
def point_segment_squared(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """Squared distance from point ``p`` to segment ``ab``, m^2: ``|p - f|^2`` with ``f = a + t
    (b - a)`` the nearest point (:func:`_foot`), the candidate of :func:`segment_core_scan`."""
    ex = bx - ax
    ey = by - ay
    t = _foot(px, py, ax, ay, ex, ey)
    rx = px - (ax + t * ex)
    ry = py - (ay + t * ey)
    return rx * rx + ry * ry


@numba.njit(**_JIT)
def _candidate(
    px: float, py: float, vx: float, vy: float, ex: float, ey: float, euclidean: bool
) -> tuple[float, float, float]:
    """One point-segment candidate: ``(|p - f|, fx, fy)`` with ``f = v + t e`` the point of the
    segment ``v -> v + e`` nearest ``p`` (:func:`_foot`); the norm by ``math.hypot``
    (``euclidean``) or squared."""
    t = _foot(px, py, vx, vy, ex, ey)
    if t == 0.0 and not euclidean:
        rx = px - vx
        ry = py - vy
        return rx * rx + ry * ry, vx, vy
    fx = vx + t * ex
    fy = vy + t * ey
    return _norm(px - fx, py - fy, euclidean), fx, fy


@numba.njit(**_JIT)
def _point_core(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, euclidean: bool
) -> tuple[float, float, float, float, float]:
    """:func:`segment_core_scan` for a point core ``c``."""
    if not euclidean:
        return point_segment_squared(cx, cy, ax, ay, bx, by), 0.0, 0.0, 0.0, 0.0
    dv, px, py = _candidate(cx, cy, ax, ay, bx - ax, by - ay, euclidean)
    da = _norm(ax - cx, ay - cy, euclidean)
    db = _norm(bx - cx, by - cy, euclidean)
    if da <= db and da <= dv:
        return da, ax, ay, cx, cy
    if db <= dv:
        return db, bx, by, cx, cy
    return dv, px, py, cx, cy


@numba.njit(**_JIT)
def _segment_core(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    cx: float,
    cy: float,
    dx: float,
    dy: float,
    euclidean: bool,
) -> tuple[float, float, float, float, float]:
    """:func:`segment_core_scan` for a segment core ``cd``."""
    ux = bx - ax
    uy = by - ay
    ex = dx - cx
    ey = dy - cy
    if _opposite(ux * (cy - ay) - uy * (cx - ax), ux * (dy - ay) - uy * (dx - ax)) and (
        _opposite(ex * (ay - cy) - ey * (ax - cx), ex * (by - cy) - ey * (bx - cx))
    ):
        return 0.0, ax, ay, ax, ay
    da, afx, afy = _candidate(ax, ay, cx, cy, ex, ey, euclidean)
    db, bfx, bfy = _candidate(bx, by, cx, cy, ex, ey, euclidean)
    dc, cfx, cfy = _candidate(cx, cy, ax, ay, ux, uy, euclidean)
    dd, dfx, dfy = _candidate(dx, dy, ax, ay, ux, uy, euclidean)
    if not euclidean:
        return min(min(da, db), min(dc, dd)), 0.0, 0.0, 0.0, 0.0
    best, sx, sy, ox, oy = da, ax, ay, afx, afy
    if db < best:
        best, sx, sy, ox, oy = db, bx, by, bfx, bfy
    if dc < best:
        best, sx, sy, ox, oy = dc, cfx, cfy, cx, cy
    if dd < best:
        best, sx, sy, ox, oy = dd, dfx, dfy, dx, dy
    return best, sx, sy, ox, oy


@numba.njit(**_JIT)
def _polygon_core(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    start: int,
    stop: int,
    euclidean: bool,
) -> tuple[float, float, float, float, float]:
    """:func:`segment_core_scan` for a polygon core: the three groups of candidates, each keeping
    its first smallest (``a`` against the edges, ``b`` against them, the vertices against the
    segment), in one pass over the edges."""
    ux = bx - ax
    uy = by - ay
    da = db = dv = np.inf
    asx = asy = aox = aoy = 0.0
    bsx = bsy = box = boy = 0.0
    vsx = vsy = vox = voy = 0.0
    a_in = True
    b_in = True
    for i in range(start, stop):
        j = i + 1 if i + 1 < stop else start
        vx = verts[i, 0]
        vy = verts[i, 1]
        wx = verts[j, 0]
        wy = verts[j, 1]
        ex = wx - vx
        ey = wy - vy
        ca = ex * (ay - vy) - ey * (ax - vx)
        cb = ex * (by - vy) - ey * (bx - vx)
        if ca < 0.0:
            a_in = False
        if cb < 0.0:
            b_in = False
        if _opposite(ca, cb) and _opposite(
            ux * (vy - ay) - uy * (vx - ax), ux * (wy - ay) - uy * (wx - ax)
        ):
            return 0.0, ax, ay, ax, ay
        d, fx, fy = _candidate(ax, ay, vx, vy, ex, ey, euclidean)
        if d < da:
            da = d
            if euclidean:
                asx, asy, aox, aoy = ax, ay, fx, fy
        d, fx, fy = _candidate(bx, by, vx, vy, ex, ey, euclidean)
        if d < db:
            db = d
            if euclidean:
                bsx, bsy, box, boy = bx, by, fx, fy
        d, fx, fy = _candidate(vx, vy, ax, ay, ux, uy, euclidean)
        if d < dv:
            dv = d
            if euclidean:
                vsx, vsy, vox, voy = fx, fy, vx, vy
    if a_in:
        return 0.0, ax, ay, ax, ay
    if b_in:
        return 0.0, bx, by, bx, by
    if db < da:
        da, asx, asy, aox, aoy = db, bsx, bsy, box, boy
    if dv < da:
        da, asx, asy, aox, aoy = dv, vsx, vsy, vox, voy
    return da, asx, asy, aox, aoy


@numba.njit(**_JIT)
def segment_core_scan(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    verts: np.ndarray,
    start: int,
    stop: int,
    euclidean: bool,
) -> tuple[float, float, float, float, float]:
    """Distance from the segment ``ab`` to the convex core ``verts[start:stop]``: the one
    implementation of every obstacle distance.

    The core is a point (1 vertex), a segment (2) or a strictly convex counter-clockwise polygon
    (3 or more). The sets meet (distance 0) when the segment crosses an edge of the core (strict
    orientation tests both ways) or, for a polygon, an endpoint lies on the inner side of every
    edge line (touching included). Otherwise the distance between two disjoint convex sets is
    attained at a vertex of one and an edge of the other, so it is the smallest of the
    point-segment candidates (:func:`_candidate`): the endpoint ``a`` against each edge of the
    core (against its point, for a point core), then ``b`` likewise, then each core vertex
    against the segment; the first smallest wins. By squared norms the endpoint candidates of a
    point core are left out: they equal the vertex candidate's at ``t = 0`` and ``t = 1`` up to
    the rounding of ``a + (b - a)``.

    Args:
        ax, ay, bx, by: the segment, m (a zero-length segment is a point).
        verts: (V, 2) float64 core vertices, m.
        start, stop: the core's rows of ``verts``.
        euclidean: compare the candidates by ``math.hypot`` and track the pair (the closest pair
            of :func:`segment_core_closest_pair`), or by the squared norm, value only (the
            distance queries: one square root per obstacle, taken by the caller).

    Returns:
        ``(d, sx, sy, ox, oy)``: ``d`` the distance (``euclidean``) or its square, m or m^2, 0 when
        they meet; with ``euclidean`` and ``d > 0``, ``(sx, sy)`` on the segment and ``(ox, oy)``
        on the core attain it and ``d = hypot(sx - ox, sy - oy)``; otherwise the points carry no
        meaning.
    """
    m = stop - start
    if m == 1:
        return _point_core(ax, ay, bx, by, verts[start, 0], verts[start, 1], euclidean)
    if m == 2:
        return _segment_core(
            ax, ay, bx, by, verts[start, 0], verts[start, 1], verts[start + 1, 0],
            verts[start + 1, 1], euclidean,
        )  # fmt: skip
    return _polygon_core(ax, ay, bx, by, verts, start, stop, euclidean)


@numba.njit(**_SQUARED_JIT)
def segment_core_squared(
    ax: float, ay: float, bx: float, by: float, verts: np.ndarray, start: int, stop: int
) -> float:
    """Squared distance from segment ``ab`` to the core ``verts[start:stop]``, m^2 (0 when they
    meet): :func:`segment_core_scan` by squared norms."""
    return segment_core_scan(ax, ay, bx, by, verts, start, stop, False)[0]


@numba.njit(**_JIT)
def segment_core_closest_pair(
    ax: float, ay: float, bx: float, by: float, verts: np.ndarray, start: int, stop: int
) -> tuple[float, float, float, float, float]:
    """Distance and a closest pair between segment ``ab`` and the core ``verts[start:stop]``:
    ``(d, sx, sy, ox, oy)`` of :func:`segment_core_scan` by ``math.hypot`` (``d`` in m, 0 when
    they meet, and then the points carry no meaning)."""
    return segment_core_scan(ax, ay, bx, by, verts, start, stop, True)


@numba.njit(**_SQUARED_JIT)
def segment_obstacle_distance(
    ax: float, ay: float, bx: float, by: float, table: np.ndarray, verts: np.ndarray, k: int
) -> float:
    """Distance from segment ``ab`` to obstacle ``k`` of the packed arrays, m (0 when they meet;
    the obstacle's radius subtracted). The squared distances of the candidates are compared and
    one root is taken: the same value as the minimum of the roots, bit for bit (the root is
    correctly rounded and monotone)."""
    s = segment_core_squared(ax, ay, bx, by, verts, int(table[k, 0]), int(table[k, 1]))
    d = np.sqrt(s) - table[k, 2]
    return d if d > 0.0 else 0.0


@numba.njit(**_JIT)
def _point_obstacle(px: float, py: float, table: np.ndarray, verts: np.ndarray, k: int) -> float:
    """Distance from point ``p`` (a zero-length segment) to obstacle ``k``, m (0 inside)."""
    s = segment_core_squared(px, py, px, py, verts, int(table[k, 0]), int(table[k, 1]))
    d = np.sqrt(s) - table[k, 2]
    return d if d > 0.0 else 0.0


@numba.njit(**_JIT)
def _bound_lower(ax: float, ay: float, bx: float, by: float, table: np.ndarray, k: int) -> float:
    """Lower bound on the distance from segment ``ab`` to obstacle ``k``: its bounding circle's."""
    return math.sqrt(point_segment_squared(table[k, 3], table[k, 4], ax, ay, bx, by)) - table[k, 5]


@numba.njit(**_JIT)
def config_link_distances(
    joints: np.ndarray,
    table: np.ndarray,
    verts: np.ndarray,
    out_dist: np.ndarray,
    out_index: np.ndarray,
) -> None:
    """Per-link exact distance to the nearest obstacle for ONE configuration (numba kernel).

    Callable from other ``numba.njit`` code (e.g. a compiled OMPL validity checker).

    Args:
        joints: ``(N + 1, 2)`` float64 joint positions, m.
        table: ``ObstacleWorld.table``.
        verts: ``ObstacleWorld.vertices``.
        out_dist: ``(N,)`` float64, written with the distances, m (+inf with no obstacles).
        out_index: ``(N,)`` int64, written with the binding obstacle index (-1: none).
    """
    n_links = joints.shape[0] - 1
    n_obst = table.shape[0]
    for n in range(n_links):
        ax = joints[n, 0]
        ay = joints[n, 1]
        bx = joints[n + 1, 0]
        by = joints[n + 1, 1]
        best = np.inf
        arg = -1
        for k in range(n_obst):
            if best <= 0.0:
                break
            if _bound_lower(ax, ay, bx, by, table, k) > best:
                continue
            d = segment_obstacle_distance(ax, ay, bx, by, table, verts, k)
            if d < best:
                best = d
                arg = k
        out_dist[n] = best
        out_index[n] = arg


@numba.njit(**_JIT)
def config_collides(
    joints: np.ndarray, half_widths: np.ndarray, table: np.ndarray, verts: np.ndarray
) -> bool:
    """Whether ONE configuration is in collision (numba kernel, early exit).

    Collision means some link has ``distance <= half_width`` (touching counts). A non-finite
    joint coordinate counts as a collision, so the check fails safe.

    Args:
        joints: ``(N + 1, 2)`` float64 joint positions, m.
        half_widths: ``(N,)`` float64 link half-widths, m.
        table: ``ObstacleWorld.table``.
        verts: ``ObstacleWorld.vertices``.
    """
    n_links = joints.shape[0] - 1
    for n in range(n_links + 1):
        if not (abs(joints[n, 0]) < np.inf and abs(joints[n, 1]) < np.inf):
            return True
    n_obst = table.shape[0]
    for n in range(n_links):
        ax = joints[n, 0]
        ay = joints[n, 1]
        bx = joints[n + 1, 0]
        by = joints[n + 1, 1]
        hw = half_widths[n]
        for k in range(n_obst):
            if _bound_lower(ax, ay, bx, by, table, k) > hw:
                continue
            if not (segment_obstacle_distance(ax, ay, bx, by, table, verts, k) > hw):
                return True
    return False


@numba.njit(**_JIT)
def batch_link_distances(
    joints: np.ndarray, table: np.ndarray, verts: np.ndarray, out_d: np.ndarray, out_i: np.ndarray
) -> None:
    """:func:`config_link_distances` of each row of ``joints`` (B, N + 1, 2) into ``out_d``,
    ``out_i`` (B, N)."""
    for b in range(joints.shape[0]):
        config_link_distances(joints[b], table, verts, out_d[b], out_i[b])


@numba.njit(**_JIT)
def batch_collides(
    joints: np.ndarray, half_widths: np.ndarray, table: np.ndarray, verts: np.ndarray
) -> np.ndarray:
    """:func:`config_collides` of each row of ``joints`` (B, N + 1, 2), (B,) bool."""
    out = np.empty(joints.shape[0], dtype=np.bool_)
    for b in range(joints.shape[0]):
        out[b] = config_collides(joints[b], half_widths, table, verts)
    return out


@numba.njit(**_JIT)
def batch_point_distances(
    points: np.ndarray, table: np.ndarray, verts: np.ndarray, out_d: np.ndarray, out_i: np.ndarray
) -> None:
    """Distance of each point (B, 2) to the nearest obstacle (m) and its index into ``out_d``,
    ``out_i``."""
    for b in range(points.shape[0]):
        px = points[b, 0]
        py = points[b, 1]
        best = np.inf
        arg = -1
        for k in range(table.shape[0]):
            if best <= 0.0:
                break
            dx = px - table[k, 3]
            dy = py - table[k, 4]
            if math.sqrt(dx * dx + dy * dy) - table[k, 5] > best:
                continue
            d = _point_obstacle(px, py, table, verts, k)
            if d < best:
                best = d
                arg = k
        out_d[b] = best
        out_i[b] = arg


@numba.njit(**_JIT)
def _vec_pt_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(p.shape[0]):
        s = point_segment_squared(p[i, 0], p[i, 1], a[i, 0], a[i, 1], b[i, 0], b[i, 1])
        out[i] = math.sqrt(s)


@numba.njit(**_JIT)
def _vec_seg_seg(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, out: np.ndarray
) -> None:
    core = np.empty((2, 2))
    for i in range(a.shape[0]):
        core[0, 0] = c[i, 0]
        core[0, 1] = c[i, 1]
        core[1, 0] = d[i, 0]
        core[1, 1] = d[i, 1]
        out[i] = math.sqrt(segment_core_squared(a[i, 0], a[i, 1], b[i, 0], b[i, 1], core, 0, 2))


@numba.njit(**_JIT)
def _vec_seg_core(a: np.ndarray, b: np.ndarray, verts: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        s = segment_core_squared(a[i, 0], a[i, 1], b[i, 0], b[i, 1], verts, 0, verts.shape[0])
        out[i] = math.sqrt(s)


# ---------------------------------------------------------------------------------------------
# Public exact primitives (broadcast over leading axes)
# ---------------------------------------------------------------------------------------------


def _flat_points(*arrays: Any) -> tuple[tuple[int, ...], list[np.ndarray]]:
    arrs = [np.asarray(x, dtype=np.float64) for x in arrays]
    for x in arrs:
        if x.ndim < 1 or x.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2), got {x.shape}")
    shape = np.broadcast_shapes(*(x.shape for x in arrs))
    flat = [np.ascontiguousarray(np.broadcast_to(x, shape).reshape(-1, 2)) for x in arrs]
    return shape[:-1], flat


def point_segment_distance(p: Any, a: Any, b: Any) -> np.ndarray:
    """Exact distance from points ``p`` to segments ``[a, b]``, m.

    Args:
        p, a, b: shape ``(..., 2)`` each, broadcast together, m. A zero-length segment is a point.

    Returns:
        Shape ``(...)``.
    """
    shape, (pp, aa, bb) = _flat_points(p, a, b)
    out = np.empty(pp.shape[0])
    _vec_pt_seg(pp, aa, bb, out)
    return out.reshape(shape)


def segment_segment_distance(a: Any, b: Any, c: Any, d: Any) -> np.ndarray:
    """Exact distance between segments ``[a, b]`` and ``[c, d]``, m (0 when they meet).

    Args:
        a, b, c, d: shape ``(..., 2)`` each, broadcast together, m.

    Returns:
        Shape ``(...)``.
    """
    shape, (aa, bb, cc, dd) = _flat_points(a, b, c, d)
    out = np.empty(aa.shape[0])
    _vec_seg_seg(aa, bb, cc, dd, out)
    return out.reshape(shape)


def segment_polygon_distance(a: Any, b: Any, polygon: Any) -> np.ndarray:
    """Exact distance from segments ``[a, b]`` to a solid convex polygon, m.

    0 when the segment meets the polygon or lies inside it.

    Args:
        a, b: shape ``(..., 2)`` each, broadcast together, m.
        polygon: a :class:`~ej_gym.task.geometry.Polygon` or its vertices ``(M, 2)`` (validated,
            any orientation); a rounded polygon's radius is subtracted.

    Returns:
        Shape ``(...)``.
    """
    poly = polygon if isinstance(polygon, Polygon) else Polygon(polygon)
    shape, (aa, bb) = _flat_points(a, b)
    out = np.empty(aa.shape[0])
    _vec_seg_core(aa, bb, poly.vertices, out)
    return np.maximum(out - poly.radius, 0.0).reshape(shape) if poly.radius else out.reshape(shape)


def segment_circle_distance(a: Any, b: Any, center: Any, radius: float) -> np.ndarray:
    """Exact distance from segments ``[a, b]`` to a solid disk, m.

    ``max(0, point_segment_distance(center, a, b) - radius)``.

    Args:
        a, b, center: shape ``(..., 2)`` each, broadcast together, m.
        radius: disk radius, m, >= 0.

    Returns:
        Shape ``(...)``.
    """
    return np.maximum(point_segment_distance(center, a, b) - float(radius), 0.0)
