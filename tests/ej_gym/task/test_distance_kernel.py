"""The one segment-obstacle distance kernel (``segment_core_scan``) against the closest pair the
box certificate computed itself before it called the geometry's kernel (a copy of that function
is kept here as the reference), and against itself by squared norms.

The box certificate reads the pair only when the distance is positive (it normalises ``s - o``
to a direction) and tests ``distance <= 0`` otherwise, so equal distances, and equal pairs where
the distance is positive, bit for bit, mean ``certify_box`` computes the same boxes as before.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ej_gym.task.geometry.kernels import (
    segment_core_closest_pair,
    segment_core_squared,
)


# The box certificate's closest pair before it used segment_core_closest_pair (verbatim).
@numba.njit(cache=False)
def closest_pair_before(ax, ay, bx, by, verts, start, stop):
    """Closest pair between segment ab and the convex core verts[start:stop] (point, segment or
    CCW polygon): (distance, sx, sy, ox, oy); distance 0 when they meet."""
    m = stop - start
    best = np.inf
    sx = sy = ox = oy = 0.0
    # link endpoints against the core's edges (or its single point)
    for e in range(2):
        px = ax if e == 0 else bx
        py = ay if e == 0 else by
        if m == 1:
            cx = verts[start, 0]
            cy = verts[start, 1]
            d = math.hypot(px - cx, py - cy)
            if d < best:
                best, sx, sy, ox, oy = d, px, py, cx, cy
            continue
        n_edges = 1 if m == 2 else m
        for i in range(n_edges):
            i0 = start + i
            i1 = start + (i + 1) % m
            vx = verts[i0, 0]
            vy = verts[i0, 1]
            ex = verts[i1, 0] - vx
            ey = verts[i1, 1] - vy
            l2 = ex * ex + ey * ey
            t = 0.0 if l2 <= 0.0 else ((px - vx) * ex + (py - vy) * ey) / l2
            t = min(1.0, max(0.0, t))
            cx = vx + t * ex
            cy = vy + t * ey
            d = math.hypot(px - cx, py - cy)
            if d < best:
                best, sx, sy, ox, oy = d, px, py, cx, cy
    # the core's vertices against the link
    ux = bx - ax
    uy = by - ay
    l2 = ux * ux + uy * uy
    for i in range(m):
        cx = verts[start + i, 0]
        cy = verts[start + i, 1]
        t = 0.0 if l2 <= 0.0 else ((cx - ax) * ux + (cy - ay) * uy) / l2
        t = min(1.0, max(0.0, t))
        px = ax + t * ux
        py = ay + t * uy
        d = math.hypot(px - cx, py - cy)
        if d < best:
            best, sx, sy, ox, oy = d, px, py, cx, cy
    # a crossing, or a link endpoint inside the polygon, makes the distance 0
    if m >= 3:
        for e in range(2):
            px = ax if e == 0 else bx
            py = ay if e == 0 else by
            inside = True
            for i in range(m):
                i0 = start + i
                i1 = start + (i + 1) % m
                cr = (verts[i1, 0] - verts[i0, 0]) * (py - verts[i0, 1]) - (
                    verts[i1, 1] - verts[i0, 1]
                ) * (px - verts[i0, 0])
                if cr < 0.0:
                    inside = False
                    break
            if inside:
                return 0.0, px, py, px, py
    if m >= 2:
        n_edges = 1 if m == 2 else m
        for i in range(n_edges):
            i0 = start + i
            i1 = start + (i + 1) % m
            cx0 = verts[i0, 0]
            cy0 = verts[i0, 1]
            cx1 = verts[i1, 0]
            cy1 = verts[i1, 1]
            o1 = ux * (cy0 - ay) - uy * (cx0 - ax)
            o2 = ux * (cy1 - ay) - uy * (cx1 - ax)
            vx = cx1 - cx0
            vy = cy1 - cy0
            o3 = vx * (ay - cy0) - vy * (ax - cx0)
            o4 = vx * (by - cy0) - vy * (bx - cx0)
            if ((o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0)) and (
                (o3 > 0.0 and o4 < 0.0) or (o3 < 0.0 and o4 > 0.0)
            ):
                return 0.0, ax, ay, ax, ay
    return best, sx, sy, ox, oy


def _cores(rng: np.random.Generator):
    """Points, segments, convex polygons (CCW), with links placed to stress ties: an endpoint
    in a vertex's normal cone, links parallel to an edge, through a vertex, zero-length."""
    for trial in range(24000):
        kind = trial % 4
        if kind == 0:
            verts = rng.normal(size=(1, 2))
        elif kind == 1:
            verts = rng.normal(size=(2, 2))
        else:
            m = int(rng.integers(3, 8))
            ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, m))
            if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.05:
                continue
            verts = rng.uniform(0.1, 1.0) * np.stack([np.cos(ang), np.sin(ang)], 1)
            verts = verts + rng.normal(size=2)
        if trial % 5 == 0:  # quantised coordinates: exact ties and exact touching
            verts = np.round(verts * 8.0) / 8.0
            if len(verts) == 2 and np.array_equal(verts[0], verts[1]):
                continue
            if len(verts) >= 3 and len(np.unique(verts, axis=0)) < len(verts):
                continue
        verts = np.ascontiguousarray(verts, dtype=np.float64)
        style = trial % 6
        v = verts[int(rng.integers(len(verts)))]
        if style == 0:  # an endpoint near a vertex
            a = v + rng.normal(size=2) * 0.3
            b = a + rng.normal(size=2)
        elif style == 1:  # parallel to an edge
            w = verts[(int(rng.integers(len(verts))) + 1) % len(verts)]
            off = rng.normal(size=2) * 0.2
            a, b = v + off, w + off + (w - v) * rng.uniform(-0.5, 0.5)
        elif style == 2:  # through a vertex
            d = rng.normal(size=2)
            a, b = v - d, v + d * rng.uniform(0.2, 2.0)
        elif style == 3:  # zero length
            a = rng.normal(size=2) * 2.0
            b = a.copy()
        else:
            a, b = rng.normal(size=(2, 2)) * 2.0
        if trial % 5 == 0:
            a, b = np.round(a * 8.0) / 8.0, np.round(b * 8.0) / 8.0
        yield a, b, verts


def test_closest_pair_is_the_box_certificates_own_bit_for_bit() -> None:
    rng = np.random.default_rng(2024)
    positive = zero = 0
    for a, b, verts in _cores(rng):
        args = (a[0], a[1], b[0], b[1], verts, 0, len(verts))
        before = closest_pair_before(*args)
        now = segment_core_closest_pair(*args)
        assert now[0] == before[0], (args, before, now)
        if before[0] > 0.0:
            positive += 1
            assert now == before, (args, before, now)
            assert math.isclose(now[0], math.hypot(now[1] - now[3], now[2] - now[4]), rel_tol=1e-15)
        else:
            zero += 1
    assert positive > 10000 and zero > 500  # both branches were exercised


def test_squared_norms_give_the_same_distance_to_rounding() -> None:
    rng = np.random.default_rng(7)
    for a, b, verts in _cores(rng):
        args = (a[0], a[1], b[0], b[1], verts, 0, len(verts))
        d = segment_core_closest_pair(*args)[0]
        s = segment_core_squared(*args)
        assert (d == 0.0) == (s == 0.0)
        scale = max(1.0, float(np.abs(verts).max()), float(np.abs(a).max()), float(np.abs(b).max()))
        assert abs(math.sqrt(s) - d) <= 1e-14 * scale
