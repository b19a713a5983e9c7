"""Tests of ej_gym.task.geometry against independent references (shapely, pymunk, closed forms)."""

from __future__ import annotations

import math

import numba
import numpy as np
import pymunk
import pytest
from shapely.geometry import LineString, Point
from shapely.geometry import Polygon as ShPolygon

from ej_gym.task.geometry import (
    Circle,
    DiskRegion,
    ObstacleWorld,
    Polygon,
    PolygonRegion,
    Segment,
    config_collides,
    config_link_distances,
    obstacle_from_dict,
    point_segment_distance,
    region_from_dict,
    segment_circle_distance,
    segment_polygon_distance,
    segment_segment_distance,
)

ATOL = 1e-12


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def random_convex(rng: np.random.Generator, center=None, scale: float = 1.0) -> np.ndarray:
    """A random strictly convex polygon: points on a circle mapped by a random affine map."""
    m = int(rng.integers(3, 8))
    while True:
        ang = np.sort(rng.uniform(0, 2 * np.pi, m))
        gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
        if gaps.min() > 0.2 and gaps.max() < np.pi - 0.1:
            break
    pts = np.c_[np.cos(ang), np.sin(ang)]
    lin = rng.normal(size=(2, 2))
    while abs(np.linalg.det(lin)) < 0.3:
        lin = rng.normal(size=(2, 2))
    center = rng.uniform(-1, 1, 2) if center is None else np.asarray(center)
    verts = center + scale * pts @ lin.T
    return verts[::-1] if rng.random() < 0.5 else verts


def ref_point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Textbook closest-point formula, written independently of the module."""
    e = b - a
    if not np.any(e):
        return float(np.linalg.norm(p - a))
    t = min(1.0, max(0.0, float(np.dot(p - a, e) / np.dot(e, e))))
    return float(np.linalg.norm(p - (a + t * e)))


def closest_on_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e = b - a
    t = min(1.0, max(0.0, float(np.dot(p - a, e) / np.dot(e, e))))
    return a + t * e


def random_segment_pairs(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, ...]]:
    """Random, crossing, touching, parallel, collinear and degenerate segment pairs."""
    cases = []
    for i in range(n):
        a, b, c, d = rng.uniform(-1, 1, (4, 2))
        kind = i % 8
        if kind == 1:  # touching: c on [a, b]
            c = a + rng.uniform(0, 1) * (b - a)
        elif kind == 2:  # parallel
            off = rng.normal(size=2) * 0.3
            c, d = a + off + rng.uniform(-0.5, 0.5) * (b - a), b + off
        elif kind == 3:  # collinear (overlapping or not)
            s, t = rng.uniform(-1.5, 2.5, 2)
            c, d = a + s * (b - a), a + t * (b - a)
        elif kind == 4:  # shared endpoint
            c = b.copy()
        elif kind == 5:  # degenerate second segment (a point)
            d = c.copy()
        elif kind == 6:  # exactly touching, exactly representable
            a, b = np.array([0.0, 0.0]), np.array([2.0, 0.0])
            c, d = np.array([1.0, 0.0]), np.array([1.0, rng.choice([1.0, -1.0])])
        cases.append((a, b, c, d))
    return cases


def shapely_geom(p: np.ndarray, q: np.ndarray):
    return Point(p) if np.array_equal(p, q) else LineString([p, q])


def random_world(rng: np.random.Generator) -> list:
    obs = []
    for _ in range(int(rng.integers(3, 7))):
        kind = rng.integers(3)
        c = rng.uniform(-1.2, 1.2, 2)
        if kind == 0:
            obs.append(Circle(c, rng.uniform(0.05, 0.3)))
        elif kind == 1:
            obs.append(Polygon(random_convex(rng, center=c, scale=rng.uniform(0.05, 0.3))))
        else:
            obs.append(Segment(c, c + rng.uniform(-0.4, 0.4, 2), rng.uniform(0.0, 0.05)))
    return obs


def arm_joints(rng: np.random.Generator, shape: tuple[int, ...], n: int, length: float = 0.35):
    q = rng.uniform(-np.pi, np.pi, (*shape, n))
    phi = np.cumsum(q, axis=-1)
    joints = np.zeros((*shape, n + 1, 2))
    joints[..., 1:, 0] = np.cumsum(length * np.cos(phi), axis=-1)
    joints[..., 1:, 1] = np.cumsum(length * np.sin(phi), axis=-1)
    return joints


def shapely_obstacle_distance(ob, a: np.ndarray, b: np.ndarray) -> float:
    link = LineString([a, b])
    if isinstance(ob, Circle):
        return max(0.0, link.distance(Point(ob.center)) - ob.radius)
    if isinstance(ob, Segment):
        return max(0.0, link.distance(LineString([ob.a, ob.b])) - ob.radius)
    return link.distance(ShPolygon(ob.vertices))


def pymunk_link_collides(world: ObstacleWorld, joints: np.ndarray, half_widths) -> bool:
    body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    for k in range(len(joints) - 1):
        link = pymunk.Segment(body, tuple(joints[k]), tuple(joints[k + 1]), float(half_widths[k]))
        link.cache_bb()
        for shape in world.shapes:
            try:
                contacts = link.shapes_collide(shape)
            except AssertionError:  # pymunk 7 raises when the shapes do not touch
                continue
            if contacts.points:
                return True
    return False


# ---------------------------------------------------------------------------------------------
# exact primitives
# ---------------------------------------------------------------------------------------------


def test_point_segment_distance_against_closed_form() -> None:
    rng = np.random.default_rng(1)
    p, a, b = rng.uniform(-2, 2, (3, 500, 2))
    b[::7] = a[::7]  # degenerate segments
    got = point_segment_distance(p, a, b)
    ref = [ref_point_segment(*x) for x in zip(p, a, b, strict=True)]
    np.testing.assert_allclose(got, ref, rtol=0, atol=ATOL)
    ref_sh = [shapely_geom(x, y).distance(Point(z)) for z, x, y in zip(p, a, b, strict=True)]
    np.testing.assert_allclose(got, ref_sh, rtol=0, atol=ATOL)


def test_segment_segment_distance_against_shapely() -> None:
    rng = np.random.default_rng(2)
    cases = random_segment_pairs(rng, 1600)
    a, b, c, d = (np.array(x) for x in zip(*cases, strict=True))
    got = segment_segment_distance(a, b, c, d)
    ref = np.array([shapely_geom(*x[:2]).distance(shapely_geom(*x[2:])) for x in cases])
    np.testing.assert_allclose(got, ref, rtol=0, atol=ATOL)
    # crossing pairs are exactly zero; symmetric in the two segments and in orientation
    assert np.all(got[ref == 0.0] <= 1e-15)
    np.testing.assert_array_equal(got, segment_segment_distance(c, d, a, b))
    np.testing.assert_allclose(got, segment_segment_distance(b, a, d, c), rtol=0, atol=1e-15)
    # exactly touching (kind 6) is exactly 0
    assert np.all(got[6::8] == 0.0)
    # a proper crossing is exactly 0
    assert segment_segment_distance([-1, -1], [1, 1], [-1, 1], [1, -1]) == 0.0


def test_segment_polygon_distance_against_shapely() -> None:
    rng = np.random.default_rng(3)
    n_checked = 0
    for i in range(150):
        verts = random_convex(rng)
        sh = ShPolygon(verts)
        m = len(verts)
        segs = [rng.uniform(-2, 2, (2, 2)) for _ in range(6)]
        w = rng.dirichlet(np.ones(m), 2)
        segs.append(w @ verts)  # inside
        j = int(rng.integers(m))
        v0, v1 = verts[j], verts[(j + 1) % m]
        s, t = rng.uniform(-1, 2, 2)
        segs.append(np.stack([v0 + s * (v1 - v0), v0 + t * (v1 - v0)]))  # along an edge line
        segs.append(np.stack([v0, v0 + rng.normal(size=2)]))  # from a vertex
        segs.append(np.stack([w[0] @ verts, rng.uniform(-3, 3, 2)]))  # from inside outwards
        segs.append(np.stack([v0, v0]))  # degenerate, on a vertex
        poly = Polygon(verts) if i % 2 else verts
        for a, b in segs:
            got = float(segment_polygon_distance(a, b, poly))
            ref = shapely_geom(a, b).distance(sh)
            assert abs(got - ref) <= ATOL, (verts, a, b, got, ref)
            n_checked += 1
    assert n_checked == 150 * 11
    # batched over leading axes
    verts = random_convex(rng)
    a, b = rng.uniform(-2, 2, (2, 4, 5, 2))
    got = segment_polygon_distance(a, b, verts)
    assert got.shape == (4, 5)
    ref = [[LineString([x, y]).distance(ShPolygon(verts)) for x, y in zip(ra, rb, strict=True)]
           for ra, rb in zip(a, b, strict=True)]  # fmt: skip
    np.testing.assert_allclose(got, ref, rtol=0, atol=ATOL)


def test_segment_circle_distance_analytic_and_pymunk() -> None:
    rng = np.random.default_rng(4)
    space = pymunk.Space()
    for _ in range(300):
        center = rng.uniform(-1, 1, 2)
        radius = rng.uniform(0.05, 0.8)
        a, b = rng.uniform(-1.5, 1.5, (2, 2))
        got = float(segment_circle_distance(a, b, center, radius))
        closest = closest_on_segment(center, a, b)
        analytic = max(0.0, float(np.hypot(*(closest - center))) - radius)
        assert abs(got - analytic) <= ATOL
        shape = Circle(center, radius).to_pymunk(space.static_body)
        space.add(shape)
        signed = shape.point_query(tuple(closest)).distance
        assert abs(got - max(0.0, signed)) <= 1e-12
        space.remove(shape)
    # tangent exactly: 0
    assert segment_circle_distance([-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], 1.0) == 0.0


# ---------------------------------------------------------------------------------------------
# ObstacleWorld
# ---------------------------------------------------------------------------------------------


def test_world_link_distances_and_nearest_against_shapely() -> None:
    rng = np.random.default_rng(5)
    for _ in range(4):
        obs = random_world(rng)
        world = ObstacleWorld(obs)
        joints = arm_joints(rng, (60,), 4)
        half = rng.uniform(0.0, 0.05, 4)
        res = world.nearest(joints, half)
        np.testing.assert_array_equal(res.distance, world.link_distances(joints))
        np.testing.assert_array_equal(res.clearance, world.link_clearances(joints, half))
        for b in range(len(joints)):
            for k in range(4):
                ref = np.array([shapely_obstacle_distance(o, *joints[b, k : k + 2]) for o in obs])
                assert abs(res.distance[b, k] - ref.min()) <= ATOL
                assert res.clearance[b, k] == res.distance[b, k] - half[k]
                order = np.sort(ref)
                if order[1] - order[0] > 1e-9:
                    assert res.obstacle[b, k] == int(np.argmin(ref))
                else:
                    assert ref[res.obstacle[b, k]] <= order[0] + 1e-9


def test_in_collision_consistent_and_matches_pymunk() -> None:
    rng = np.random.default_rng(6)
    n_compared = 0
    n_coll = 0
    for _ in range(3):
        world = ObstacleWorld(random_world(rng))
        joints = arm_joints(rng, (250,), 4)
        half = rng.uniform(0.01, 0.06, 4)
        coll = world.in_collision(joints, half)
        clear = world.link_clearances(joints, half)
        np.testing.assert_array_equal(coll, (clear <= 0).any(axis=-1))
        for b in range(len(joints)):
            assert world.collides(np.ascontiguousarray(joints[b]), half) == coll[b]
            if np.min(np.abs(clear[b])) < 1e-6:
                continue  # too close to touching to compare with pymunk's tolerance
            assert pymunk_link_collides(world, joints[b], half) == coll[b]
            n_compared += 1
            n_coll += int(coll[b])
    assert n_compared > 600
    assert 50 < n_coll < n_compared - 50  # both outcomes exercised


def test_touching_counts_as_collision() -> None:
    world = ObstacleWorld(
        [
            Circle([0.0, 1.0], 1.0),
            Polygon([[3.0, 0.0], [4.0, 0.0], [4.0, 1.0], [3.0, 1.0]]),
            Segment([6.0, 1.0], [7.0, 1.0], 0.5),
        ]
    )
    tangent = np.array([[-1.0, 0.0], [1.0, 0.0]])  # touches the circle from below
    along_edge = np.array([[2.0, 0.0], [5.0, 0.0]])  # runs along the polygon's bottom edge
    capsule = np.array([[6.5, 0.5], [6.5, -1.0]])  # ends on the capsule's surface
    for j, ob in zip((tangent, along_edge, capsule), range(3), strict=True):
        d = world.nearest(j, [0.0])
        assert d.distance[0] == 0.0 and d.obstacle[0] == ob
        assert bool(world.in_collision(j, [0.0]))
        assert world.collides(j, np.zeros(1))
    shifted = tangent - [0.0, 1e-3]
    assert not world.in_collision(shifted, [0.0])
    assert bool(world.in_collision(shifted, [1e-3]))  # distance == half-width: touching


def test_link_inside_polygon_and_circle() -> None:
    world = ObstacleWorld([Polygon([[-1, -1], [1, -1], [1, 1], [-1, 1]]), Circle([5, 0], 2)])
    joints = np.array([[[-0.5, 0.0], [0.5, 0.0]], [[4.5, 0.0], [5.5, 0.5]]])
    np.testing.assert_array_equal(world.link_distances(joints), [[0.0], [0.0]])
    np.testing.assert_array_equal(world.point_distances([[0.2, 0.3], [5, 1]]), [0.0, 0.0])


def test_point_distances_against_pymunk_and_shapely() -> None:
    rng = np.random.default_rng(7)
    obs = random_world(rng)
    world = ObstacleWorld(obs)
    pts = rng.uniform(-1.6, 1.6, (400, 2))
    got = world.point_nearest(pts)
    for p, d, k in zip(pts, got.distance, got.obstacle, strict=True):
        info = world.space.point_query_nearest(tuple(p), 1e9, pymunk.ShapeFilter())
        assert abs(d - max(0.0, info.distance)) <= 1e-12
        ref = []
        for o in obs:
            if isinstance(o, Circle):
                ref.append(max(0.0, Point(p).distance(Point(o.center)) - o.radius))
            elif isinstance(o, Segment):
                ref.append(max(0.0, Point(p).distance(LineString([o.a, o.b])) - o.radius))
            else:
                ref.append(Point(p).distance(ShPolygon(o.vertices)))
        assert abs(d - min(ref)) <= ATOL
        assert ref[k] <= min(ref) + 1e-9
    np.testing.assert_array_equal(world.point_distances(pts), got.distance)


def test_batched_equals_per_item() -> None:
    rng = np.random.default_rng(8)
    world = ObstacleWorld(random_world(rng))
    joints = arm_joints(rng, (3, 4), 5)
    half = np.full(5, 0.03)
    dist = world.link_distances(joints)
    coll = world.in_collision(joints, half)
    near = world.nearest(joints, half)
    assert dist.shape == (3, 4, 5) and coll.shape == (3, 4) and near.obstacle.shape == (3, 4, 5)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(world.link_distances(joints[i, j]), dist[i, j])
            assert world.in_collision(joints[i, j], half) == coll[i, j]
            assert world.in_collision(joints[i, j], half).shape == ()
            np.testing.assert_array_equal(world.nearest(joints[i, j], half).obstacle, near[2][i, j])
            for k in range(5):
                one = world.link_distances(joints[i, j, k : k + 2])
                assert one.shape == (1,) and one[0] == dist[i, j, k]
    pts = joints.reshape(-1, 2)
    np.testing.assert_array_equal(
        world.point_distances(joints), world.point_distances(pts).reshape(3, 4, 6)
    )


def test_empty_world() -> None:
    world = ObstacleWorld([])
    joints = np.zeros((2, 3, 2))
    joints[:, :, 0] = [0.0, 1.0, 2.0]
    assert np.all(np.isinf(world.link_distances(joints)))
    res = world.nearest(joints, [0.1, 0.1])
    assert np.all(res.obstacle == -1) and np.all(np.isinf(res.clearance))
    assert not world.in_collision(joints, [0.1, 0.1]).any()
    assert np.all(np.isinf(world.point_distances([[0.0, 0.0]])))
    assert len(world) == 0 and len(world.space.shapes) == 0


def test_fast_paths_and_numba_callable() -> None:
    rng = np.random.default_rng(9)
    world = ObstacleWorld(random_world(rng))
    joints = arm_joints(rng, (200,), 3)
    half = np.full(3, 0.02)

    @numba.njit
    def checker(j, w, table, verts):  # what a compiled OMPL checker would do
        d = np.empty(j.shape[0] - 1)
        idx = np.empty(j.shape[0] - 1, dtype=np.int64)
        config_link_distances(j, table, verts, d, idx)
        return config_collides(j, w, table, verts), d

    ref = world.in_collision(joints, half)
    dist = world.link_distances(joints)
    for b in range(len(joints)):
        c, d = checker(np.ascontiguousarray(joints[b]), half, world.table, world.vertices)
        assert c == ref[b]
        np.testing.assert_array_equal(d, dist[b])
    bad = np.ascontiguousarray(joints[0]).copy()
    bad[1, 0] = np.nan
    assert world.collides(bad, half)  # non-finite fails safe
    with pytest.raises(ValueError, match="joints: every coordinate must be finite"):
        world.in_collision(bad, half)


def test_world_pymunk_space_and_dict_roundtrip() -> None:
    obs = [
        Circle([0.5, 0.5], 0.2),
        Polygon([[0, 0], [0, 1], [1, 1], [1, 0]]),  # clockwise: normalised
        Segment([1, 2], [2, 2], 0.1),
    ]
    world = ObstacleWorld(obs)
    assert world.obstacles[1].vertices.tolist() == [[1, 0], [1, 1], [0, 1], [0, 0]]
    assert isinstance(world.shapes[0], pymunk.Circle)
    assert isinstance(world.shapes[1], pymunk.Poly)
    assert isinstance(world.shapes[2], pymunk.Segment)
    assert all(s.body is world.space.static_body for s in world.shapes)
    assert set(world.space.shapes) == set(world.shapes)
    for ob in obs:
        assert obstacle_from_dict(ob.to_dict()) == ob
        assert hash(obstacle_from_dict(ob.to_dict())) == hash(ob)
    again = ObstacleWorld.from_dict(world.to_dict())
    assert again.obstacles == world.obstacles
    np.testing.assert_array_equal(again.table, world.table)
    assert obstacle_from_dict({"type": "segment", "a": [0, 0], "b": [1, 0]}).radius == 0.0
    for region in (DiskRegion([0, 1], 0.5), PolygonRegion([[0, 0], [1, 0], [0, 1]])):
        assert region_from_dict(region.to_dict()) == region
    assert not world.table.flags.writeable and not world.vertices.flags.writeable


# ---------------------------------------------------------------------------------------------
# regions
# ---------------------------------------------------------------------------------------------


def test_polygon_region_margin_against_shapely() -> None:
    rng = np.random.default_rng(10)
    for _ in range(20):
        verts = random_convex(rng)
        region = PolygonRegion(verts)
        sh = ShPolygon(verts)
        pts = np.concatenate(
            [rng.uniform(-2.5, 2.5, (60, 2)), rng.dirichlet(np.ones(len(verts)), 20) @ verts]
        )
        margin = region.margin(pts)
        inside = region.contains(pts)
        np.testing.assert_array_equal(inside, margin >= 0)
        for p, m, c in zip(pts, margin, inside, strict=True):
            boundary = sh.exterior.distance(Point(p))
            sign = 1.0 if sh.covers(Point(p)) else -1.0
            assert abs(m - sign * boundary) <= ATOL
            if boundary > 1e-9:
                assert c == sh.contains(Point(p))
    region = PolygonRegion([[0, 0], [2, 0], [2, 1], [0, 1]])
    np.testing.assert_allclose(region.margin([[1, 0.5], [1, 0], [3, 2], [-1, 0.5]]),
                               [0.5, 0.0, -math.sqrt(2), -1.0])  # fmt: skip
    assert region.margin(np.zeros((2, 3, 2))).shape == (2, 3)


def test_disk_region_margin_analytic() -> None:
    rng = np.random.default_rng(11)
    region = DiskRegion([0.5, -0.25], 0.25)
    pts = rng.uniform(-1, 1, (5, 7, 2))
    ref = 0.25 - np.sqrt((pts[..., 0] - 0.5) ** 2 + (pts[..., 1] + 0.25) ** 2)
    np.testing.assert_allclose(region.margin(pts), ref, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(region.contains(pts), region.margin(pts) >= 0)
    assert region.contains([0.75, -0.25]) and region.margin([0.75, -0.25]) == 0.0
    assert not region.contains([0.75, -0.2500001])


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------

PENTAGRAM = [[math.cos(a), math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5]


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: Circle([0.0, np.nan], 1.0), r"Circle\.center: must be finite"),
        (lambda: Circle([0.0, 0.0, 0.0], 1.0), r"Circle\.center: must have shape"),
        (lambda: Circle("ab", 1.0), r"Circle\.center"),
        (lambda: Circle([0, 0], 0.0), r"Circle\.radius: must be > 0"),
        (lambda: Circle([0, 0], -1.0), r"Circle\.radius: must be > 0"),
        (lambda: Circle([0, 0], np.inf), r"Circle\.radius: must be finite"),
        (lambda: Circle([0, 0], np.nan), r"Circle\.radius: must be finite"),
        (lambda: Circle([0, 0], "1"), r"Circle\.radius: must be a real number"),
        (lambda: Circle([0, 0], True), r"Circle\.radius: must be a real number"),
        (lambda: Polygon([[0, 0], [1, 0]]), r"Polygon\.vertices: a polygon needs at least 3"),
        (lambda: Polygon([0, 0, 1]), r"Polygon\.vertices: must have shape \(M, 2\)"),
        (lambda: Polygon([[0, 0], [1, 0], [np.inf, 1]]), r"Polygon\.vertices: .*finite"),
        (lambda: Polygon([[0, 0], [2, 0], [1, 0.2], [1, 2]]), r"Polygon\.vertices: .*not convex"),
        (lambda: Polygon([[0, 0], [1, 1], [1, 0], [0, 1]]), r"not convex|self-intersecting"),
        (lambda: Polygon(PENTAGRAM), r"Polygon\.vertices: polygon is self-intersecting"),
        (lambda: Polygon([[0, 0], [1, 0], [1, 0], [0, 1]]), r"zero-length edge"),
        (lambda: Polygon([[0, 0], [1, 0], [2, 0], [0, 1]]), r"collinear"),
        (lambda: Polygon([[0, 0], [1, 0], [2, 0]]), r"collinear"),
        (lambda: Segment([0, 0], [0, 0], 0.1), r"Segment\.b: .*zero-length segment"),
        (lambda: Segment([0, 0], [1, 0], -0.1), r"Segment\.radius: must be >= 0"),
        (lambda: Segment([np.nan, 0], [1, 0]), r"Segment\.a: must be finite"),
        (lambda: Segment([0, 0], [1, 0], np.nan), r"Segment\.radius: must be finite"),
        (lambda: DiskRegion([0, 0], 0.0), r"DiskRegion\.radius: must be > 0"),
        (lambda: DiskRegion([0, np.inf], 1.0), r"DiskRegion\.center: must be finite"),
        (lambda: PolygonRegion([[0, 0], [2, 0], [1, 0.2], [1, 2]]), r"PolygonRegion\.vertices"),
        (lambda: PolygonRegion([[0, 0], [1, 0]]), r"PolygonRegion\.vertices: .*at least 3"),
    ],
)
def test_invalid_shapes(factory, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        factory()


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            {"type": "circle", "center": [0, 0], "radius": 1, "colour": "red"},
            r"unknown key.*colour",
        ),
        ({"type": "circle", "center": [0, 0]}, r"missing key.*radius"),
        ({"type": "blob", "center": [0, 0]}, r"unknown type 'blob'"),
        ({"center": [0, 0], "radius": 1}, r"missing key 'type'"),
        ({"type": "polygon", "vertices": [[0, 0], [1, 0]]}, r"at least 3"),
        ({"type": "segment", "a": [0, 0], "b": [1, 0], "width": 1}, r"unknown key.*width"),
    ],
)
def test_obstacle_from_dict_errors(data, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        obstacle_from_dict(data)


def test_region_from_dict_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown key.*extra"):
        region_from_dict({"type": "disk", "center": [0, 0], "radius": 1, "extra": 0})
    with pytest.raises(ValueError, match=r"unknown type 'circle'"):
        region_from_dict({"type": "circle", "center": [0, 0], "radius": 1})
    with pytest.raises(ValueError, match=r"missing key.*vertices"):
        region_from_dict({"type": "polygon"})
    with pytest.raises(ValueError, match=r"unknown key.*walls"):
        ObstacleWorld.from_dict({"obstacles": [], "walls": []})


def test_world_argument_errors() -> None:
    world = ObstacleWorld([Circle([0, 0], 0.5)])
    with pytest.raises(TypeError, match=r"obstacles\[1\]"):
        ObstacleWorld([Circle([0, 0], 0.5), "wall"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="joints: must have shape"):
        world.link_distances(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="joints: must have shape"):
        world.link_distances(np.zeros((1, 2)))  # no link
    with pytest.raises(ValueError, match="joints: every coordinate must be finite"):
        world.link_distances([[0.0, 0.0], [np.inf, 0.0]])
    with pytest.raises(ValueError, match=r"half_widths: must have shape \(2,\)"):
        world.link_clearances(np.zeros((3, 2)), [0.1])
    with pytest.raises(ValueError, match="half_widths: must be finite and >= 0"):
        world.in_collision(np.zeros((3, 2)), [0.1, -0.1])
    with pytest.raises(ValueError, match=r"points must have shape"):
        world.point_distances(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"points must be finite"):
        DiskRegion([0, 0], 1.0).margin([np.nan, 0])
    with pytest.raises(ValueError, match=r"points must have shape"):
        PolygonRegion([[0, 0], [1, 0], [0, 1]]).contains([1.0, 2.0, 3.0])


def test_polygon_region_margin_single_point_outside_and_inside():
    region = PolygonRegion(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
    assert float(region.margin(np.array([2.0, 0.5]))) == pytest.approx(-1.0)
    assert float(region.margin(np.array([0.5, 0.25]))) == pytest.approx(0.25)
    assert region.margin(np.array([2.0, 0.5])).shape == ()
