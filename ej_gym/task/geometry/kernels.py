"""Compiled (numba) exact distance kernels on the packed obstacle arrays of
:class:`~ej_gym.task.geometry.ObstacleWorld`, and the exact primitives they are built from
(conventions and the rounding argument in :mod:`ej_gym.task.geometry`)."""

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
    "segment_circle_distance",
    "segment_polygon_distance",
    "segment_segment_distance",
]

# ---------------------------------------------------------------------------------------------
# Compiled kernels. Packed obstacle layout:
#   vertices: (V, 2) float64, every obstacle's vertices concatenated (polygons CCW);
#   table:    (K, 6) float64, row k = [start, stop, radius, bcx, bcy, bound_radius] where
#             vertices[start:stop] belong to obstacle k (1: circle centre, 2: segment, >= 3:
#             polygon), radius is the circle/segment radius (0 for polygons) and the bounding
#             circle (bcx, bcy, bound_radius) contains the obstacle (inflated: culling only).
# ---------------------------------------------------------------------------------------------

# the options of the squared-distance kernels, which ej_gym.task.arrays's link clearances call too
_SQUARED_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


@numba.njit(cache=True)
def _pt_seg(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    return math.sqrt(point_segment_squared(px, py, ax, ay, bx, by))


@numba.njit(cache=True)
def _opposite(u: float, v: float) -> bool:
    return (u > 0.0 and v < 0.0) or (u < 0.0 and v > 0.0)


@numba.njit(**_SQUARED_JIT)
def point_segment_squared(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """Squared distance from point ``p`` to segment ``ab``, m^2 (:func:`_pt_seg` is its root)."""
    ex = bx - ax
    ey = by - ay
    dx = px - ax
    dy = py - ay
    dot = dx * ex + dy * ey
    if dot <= 0.0:
        return dx * dx + dy * dy
    l2 = ex * ex + ey * ey
    if dot >= l2:
        fx = px - bx
        fy = py - by
        return fx * fx + fy * fy
    t = dot / l2
    rx = dx - t * ex
    ry = dy - t * ey
    return rx * rx + ry * ry


@numba.njit(**_SQUARED_JIT)
def segment_segment_squared(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    """Squared distance between segments ``ab`` and ``cd``, m^2 (0 when they cross)."""
    ux = bx - ax
    uy = by - ay
    o1 = ux * (cy - ay) - uy * (cx - ax)
    o2 = ux * (dy - ay) - uy * (dx - ax)
    if _opposite(o1, o2):
        vx = dx - cx
        vy = dy - cy
        o3 = vx * (ay - cy) - vy * (ax - cx)
        o4 = vx * (by - cy) - vy * (bx - cx)
        if _opposite(o3, o4):
            return 0.0
    # Disjoint, touching or collinear: the distance is attained at an endpoint.
    s = point_segment_squared(ax, ay, cx, cy, dx, dy)
    s = min(s, point_segment_squared(bx, by, cx, cy, dx, dy))
    s = min(s, point_segment_squared(cx, cy, ax, ay, bx, by))
    return min(s, point_segment_squared(dx, dy, ax, ay, bx, by))


@numba.njit(**_SQUARED_JIT)
def segment_polygon_squared(
    ax: float, ay: float, bx: float, by: float, verts: np.ndarray, start: int, stop: int
) -> float:
    """Squared distance from segment ``ab`` to the solid convex CCW polygon
    ``verts[start:stop]``, m^2 (0 when they meet)."""
    a_in = True
    b_in = True
    best = np.inf
    ux = bx - ax
    uy = by - ay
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
        if _opposite(ca, cb):
            cv = ux * (vy - ay) - uy * (vx - ax)
            cw = ux * (wy - ay) - uy * (wx - ax)
            if _opposite(cv, cw):
                return 0.0
        best = min(best, point_segment_squared(ax, ay, vx, vy, wx, wy))
        best = min(best, point_segment_squared(bx, by, vx, vy, wx, wy))
        best = min(best, point_segment_squared(vx, vy, ax, ay, bx, by))
    if a_in or b_in:
        return 0.0
    return best


@numba.njit(**_SQUARED_JIT)
def segment_obstacle_distance(
    ax: float, ay: float, bx: float, by: float, table: np.ndarray, verts: np.ndarray, k: int
) -> float:
    """Distance from segment ``ab`` to obstacle ``k`` of the packed arrays, m (0 when they meet;
    the obstacle's radius subtracted). The squared distances of the primitives are compared
    and one root is taken: the same value as the minimum of the roots, bit for bit (the root
    is correctly rounded and monotone)."""
    start = int(table[k, 0])
    stop = int(table[k, 1])
    m = stop - start
    if m == 1:
        s = point_segment_squared(verts[start, 0], verts[start, 1], ax, ay, bx, by)
    elif m == 2:
        s = segment_segment_squared(
            ax, ay, bx, by, verts[start, 0], verts[start, 1], verts[start + 1, 0],
            verts[start + 1, 1],
        )  # fmt: skip
    else:
        s = segment_polygon_squared(ax, ay, bx, by, verts, start, stop)
    d = np.sqrt(s) - table[k, 2]
    return d if d > 0.0 else 0.0


@numba.njit(cache=True)
def _seg_seg(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    return math.sqrt(segment_segment_squared(ax, ay, bx, by, cx, cy, dx, dy))


@numba.njit(cache=True)
def _seg_poly(
    ax: float, ay: float, bx: float, by: float, verts: np.ndarray, start: int, stop: int
) -> float:
    """Distance from segment ab to the solid convex CCW polygon verts[start:stop]."""
    return math.sqrt(segment_polygon_squared(ax, ay, bx, by, verts, start, stop))


@numba.njit(cache=True)
def _point_obstacle(px: float, py: float, table: np.ndarray, verts: np.ndarray, k: int) -> float:
    start = int(table[k, 0])
    stop = int(table[k, 1])
    m = stop - start
    if m == 1:
        dx = px - verts[start, 0]
        dy = py - verts[start, 1]
        d = math.sqrt(dx * dx + dy * dy)
    elif m == 2:
        d = _pt_seg(
            px, py, verts[start, 0], verts[start, 1], verts[start + 1, 0], verts[start + 1, 1]
        )
    else:
        inside = True
        d = np.inf
        for i in range(start, stop):
            j = i + 1 if i + 1 < stop else start
            vx = verts[i, 0]
            vy = verts[i, 1]
            wx = verts[j, 0]
            wy = verts[j, 1]
            if (wx - vx) * (py - vy) - (wy - vy) * (px - vx) < 0.0:
                inside = False
            d = min(d, _pt_seg(px, py, vx, vy, wx, wy))
        if inside:
            d = 0.0
    d -= table[k, 2]
    return d if d > 0.0 else 0.0


@numba.njit(cache=True)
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
            lower = _pt_seg(table[k, 3], table[k, 4], ax, ay, bx, by) - table[k, 5]
            if lower > best:
                continue
            d = segment_obstacle_distance(ax, ay, bx, by, table, verts, k)
            if d < best:
                best = d
                arg = k
        out_dist[n] = best
        out_index[n] = arg


@numba.njit(cache=True)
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
            lower = _pt_seg(table[k, 3], table[k, 4], ax, ay, bx, by) - table[k, 5]
            if lower > hw:
                continue
            if not (segment_obstacle_distance(ax, ay, bx, by, table, verts, k) > hw):
                return True
    return False


@numba.njit(cache=True)
def batch_link_distances(
    joints: np.ndarray, table: np.ndarray, verts: np.ndarray, out_d: np.ndarray, out_i: np.ndarray
) -> None:
    """:func:`config_link_distances` of each row of ``joints`` (B, N + 1, 2) into ``out_d``,
    ``out_i`` (B, N)."""
    for b in range(joints.shape[0]):
        config_link_distances(joints[b], table, verts, out_d[b], out_i[b])


@numba.njit(cache=True)
def batch_collides(
    joints: np.ndarray, half_widths: np.ndarray, table: np.ndarray, verts: np.ndarray
) -> np.ndarray:
    """:func:`config_collides` of each row of ``joints`` (B, N + 1, 2), (B,) bool."""
    out = np.empty(joints.shape[0], dtype=np.bool_)
    for b in range(joints.shape[0]):
        out[b] = config_collides(joints[b], half_widths, table, verts)
    return out


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def _vec_pt_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(p.shape[0]):
        out[i] = _pt_seg(p[i, 0], p[i, 1], a[i, 0], a[i, 1], b[i, 0], b[i, 1])


@numba.njit(cache=True)
def _vec_seg_seg(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, out: np.ndarray
) -> None:
    for i in range(a.shape[0]):
        out[i] = _seg_seg(a[i, 0], a[i, 1], b[i, 0], b[i, 1], c[i, 0], c[i, 1], d[i, 0], d[i, 1])


@numba.njit(cache=True)
def _vec_seg_poly(a: np.ndarray, b: np.ndarray, verts: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.shape[0]):
        out[i] = _seg_poly(a[i, 0], a[i, 1], b[i, 0], b[i, 1], verts, 0, verts.shape[0])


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


def segment_polygon_distance(a: Any, b: Any, polygon: Polygon | Any) -> np.ndarray:
    """Exact distance from segments ``[a, b]`` to a solid convex polygon, m.

    0 when the segment meets the polygon or lies inside it.

    Args:
        a, b: shape ``(..., 2)`` each, broadcast together, m.
        polygon: a :class:`Polygon` or its vertices ``(M, 2)`` (validated, any orientation).

    Returns:
        Shape ``(...)``.
    """
    verts = polygon.vertices if isinstance(polygon, Polygon) else Polygon(polygon).vertices
    shape, (aa, bb) = _flat_points(a, b)
    out = np.empty(aa.shape[0])
    _vec_seg_poly(aa, bb, verts, out)
    return out.reshape(shape)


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
