"""Obstacles from a pymunk space (obstacles_from_space, ObstacleWorld.from_space), both ways
with ObstacleWorld's own pymunk export, and against pymunk's point queries."""

from __future__ import annotations

import numpy as np
import pymunk
import pytest

from ej_gym.task.geometry import (
    Circle,
    ObstacleWorld,
    Polygon,
    Segment,
    obstacles_from_space,
)
from ej_gym.task.scenario import Scenario, load_scenario


def _same_polygon(a: Polygon, b: Polygon) -> bool:
    """Equal up to the vertex the (counter-clockwise) cycle starts at."""
    if a.vertices.shape != b.vertices.shape or a.radius != b.radius:
        return False
    return any(
        np.array_equal(np.roll(a.vertices, k, axis=0), b.vertices) for k in range(len(a.vertices))
    )


def _same(a, b) -> bool:
    if isinstance(a, Polygon) and isinstance(b, Polygon):
        return _same_polygon(a, b)
    return a == b


def test_export_then_import_gives_the_obstacles_back() -> None:
    obs = [
        Circle([0.5, 0.5], 0.2),
        Polygon([[0, 0], [0, 1], [1, 1], [1, 0]]),
        Polygon([[2, 0], [3, 0], [2.5, 1]], radius=0.05),
        Segment([1, 2], [2, 2], 0.1),
        Segment([-1, 0], [-1, 1]),
    ]
    world = ObstacleWorld(obs)
    back = obstacles_from_space(world.space)
    assert len(back) == len(obs)
    assert all(_same(a, b) for a, b in zip(back, world.obstacles, strict=True))
    again = ObstacleWorld.from_space(world.space)
    probe = np.random.default_rng(0).uniform(-1.5, 3.5, (200, 2))
    np.testing.assert_array_equal(again.point_distances(probe), world.point_distances(probe))


def test_every_preset_round_trips_through_pymunk() -> None:
    for name in ("paper-5r", "planar-2r"):
        sc = load_scenario(name)
        back = obstacles_from_space(sc.world.space)
        assert all(_same(a, b) for a, b in zip(back, sc.obstacles, strict=True))
        again = sc.replace(obstacles=back)
        assert isinstance(again, Scenario)
        q = sc.init.sample(1, 300).q
        np.testing.assert_array_equal(again.link_clearances(q), sc.link_clearances(q))


def test_a_users_space_becomes_the_same_obstacles() -> None:
    space = pymunk.Space()
    body = pymunk.Body(body_type=pymunk.Body.STATIC)
    body.position = (1.0, -0.5)
    body.angle = 0.4
    shapes = [
        pymunk.Circle(body, 0.15, offset=(0.2, 0.1)),
        pymunk.Segment(body, (0.0, 0.0), (0.5, 0.3), 0.04),
        pymunk.Poly(body, [(0, 0), (0.3, 0), (0.3, 0.2), (0, 0.2)], radius=0.02),
        pymunk.Poly.create_box(space.static_body, (0.4, 0.1), radius=0.0),
    ]
    space.add(body, *shapes[:3])
    space.add(shapes[3])
    mover = pymunk.Body(1.0, 1.0)
    space.add(mover, pymunk.Circle(mover, 0.1))
    with pytest.raises(ValueError, match=r"space\.shapes\[4\] \(Circle\): is attached to a moving"):
        obstacles_from_space(space)
    obs = obstacles_from_space(space, skip_moving=True)
    assert [type(o) for o in obs] == [Circle, Segment, Polygon, Polygon]
    assert obs[0].radius == 0.15 and obs[1].radius == 0.04 and obs[2].radius == 0.02
    world = ObstacleWorld(obs)
    # distances of points to each obstacle against pymunk's own query on the user's shapes
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1.0, 2.5, (300, 2))
    for k, shape in enumerate(shapes):
        one = ObstacleWorld([obs[k]])
        mine = one.point_distances(pts)
        ref = np.array([max(0.0, shape.point_query(tuple(p)).distance) for p in pts])
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9)
    # and the world's export is the same shapes again
    assert all(_same(a, b) for a, b in zip(obstacles_from_space(world.space), obs, strict=True))


def test_import_errors_name_the_shape() -> None:
    with pytest.raises(TypeError, match=r"expected a pymunk\.Space"):
        obstacles_from_space([])  # type: ignore[arg-type]
    space = pymunk.Space()
    space.add(pymunk.Segment(space.static_body, (0, 0), (1, 0), -0.0))
    space.add(pymunk.Circle(space.static_body, 0.0))
    with pytest.raises(ValueError, match=r"space\.shapes\[1\] \(Circle\): Circle\.radius: must be"):
        obstacles_from_space(space)
    assert obstacles_from_space(pymunk.Space()) == ()
