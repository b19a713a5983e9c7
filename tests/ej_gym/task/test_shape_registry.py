"""A new obstacle shape and a new Goal shape, defined in this file only, used in a scenario file,
the env, the certificate and a rendered frame: the shape registry's promise that a shape is
one class.

The obstacle is a regular polygon given by its centre, circumradius, vertex count and rotation,
optionally rounded; the Goal a rotated rectangle of end-effector positions. Each is checked
against an independent reference (shapely) and against the same set given as a built-in shape,
which the kernels, the certificate and the drawing must treat bit for bit alike.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pymunk
import pytest
from shapely.geometry import LineString
from shapely.geometry import Polygon as ShPolygon

import ej_gym  # noqa: F401  (registers the env)
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.envs import rendering
from ej_gym.envs.rendering import ArmRenderer
from ej_gym.task.geometry import (
    GOAL_SHAPES,
    OBSTACLE_SHAPES,
    Circle,
    Obstacle,
    ObstacleWorld,
    Polygon,
    PolygonRegion,
    WorkspaceGoal,
    register_goal,
    register_obstacle,
)
from ej_gym.task.scenario import Scenario, ScenarioError, load_scenario
from tests.ej_gym.demos import witness_demo

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


# ---------------------------------------------------------------------------------------------
# the new shapes: everything a shape needs is here
# ---------------------------------------------------------------------------------------------


def _real(value: Any, owner: str, field: str, *, low: float, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{owner}.{field}: must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (x <= low if strict else x < low):
        raise ValueError(f"{owner}.{field}: must be finite and {'>' if strict else '>='} {low}")
    return x


@dataclasses.dataclass(frozen=True)
class RegularPolygon(Obstacle):
    """A regular ``count``-gon of circumradius ``radius`` (m) about ``center``, its first vertex
    at ``angle`` (rad), grown by ``rounding`` (m)."""

    center: tuple[float, float]
    radius: float
    count: int
    angle: float = 0.0
    rounding: float = 0.0

    def __post_init__(self) -> None:
        c = tuple(_real(v, "RegularPolygon", "center", low=-math.inf, strict=False)
                  for v in self.center)  # fmt: skip
        if len(c) != 2:
            raise ValueError("RegularPolygon.center: must be 2 numbers")
        object.__setattr__(self, "center", c)
        object.__setattr__(
            self, "radius", _real(self.radius, "RegularPolygon", "radius", low=0.0, strict=True)
        )
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 3:
            raise ValueError(f"RegularPolygon.count: must be an integer >= 3, got {self.count!r}")
        object.__setattr__(
            self, "angle", _real(self.angle, "RegularPolygon", "angle", low=-math.inf, strict=False)
        )
        object.__setattr__(
            self,
            "rounding",
            _real(self.rounding, "RegularPolygon", "rounding", low=0.0, strict=False),
        )

    def core(self) -> tuple[np.ndarray, float]:
        phi = self.angle + 2.0 * np.pi * np.arange(self.count) / self.count
        verts = np.asarray(self.center) + self.radius * np.stack([np.cos(phi), np.sin(phi)], 1)
        return verts, self.rounding


@dataclasses.dataclass(frozen=True)
class RectangleGoal(WorkspaceGoal):
    """A rectangle of end-effector positions: centre (m), side lengths (m), rotation (rad)."""

    center: tuple[float, float]
    size: tuple[float, float]
    angle: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", tuple(float(v) for v in self.center))
        size = tuple(float(v) for v in self.size)
        if len(size) != 2 or min(size) <= 0.0:
            raise ValueError(f"RectangleGoal.size: must be 2 lengths > 0, got {self.size!r}")
        object.__setattr__(self, "size", size)

    def region(self) -> PolygonRegion:
        c, s = math.cos(self.angle), math.sin(self.angle)
        half = 0.5 * np.array(self.size)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        return PolygonRegion(np.asarray(self.center) + corners @ np.array([[c, s], [-s, c]]))


@pytest.fixture(scope="module", autouse=True)
def _registered() -> Iterator[None]:
    register_obstacle("regular_polygon")(RegularPolygon)
    register_goal("rectangle")(RectangleGoal)
    yield
    OBSTACLE_SHAPES.pop("regular_polygon")
    GOAL_SHAPES.pop("rectangle")


# ---------------------------------------------------------------------------------------------
# the scenarios: planar-3r's binding obstacle (the circle at 40 deg) replaced by a rounded
# hexagon inside it, and the goal disk by a square inside it
# ---------------------------------------------------------------------------------------------

HEXAGON = {
    "type": "regular_polygon",
    "center": [0.804, 0.675],
    "radius": 0.1,
    "count": 6,
    "angle": 0.3,
    "rounding": 0.05,
}


def _scenario_text(obstacle: dict[str, Any] | None, goal: dict[str, Any] | None = None) -> str:
    """planar-3r's TOML with its first obstacle (and its goal) replaced."""
    data = load_scenario("planar-3r").to_dict()
    obstacles = data["obstacles"][1:]
    data["obstacles"] = ([obstacle] if obstacle else []) + obstacles
    if goal is not None:
        data["goal"] = goal
    data["name"] = "planar-3r with a registered shape"
    from ej_gym.task.scenario_toml import toml_dumps

    return toml_dumps(data)


def _equivalent_polygon(shape: RegularPolygon) -> dict[str, Any]:
    verts, rounding = shape.core()
    return {"type": "polygon", "vertices": verts.tolist(), "radius": rounding}


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("shapes")
    hexagon = RegularPolygon(**{k: v for k, v in HEXAGON.items() if k != "type"})
    texts = {
        "new": _scenario_text(HEXAGON),
        "builtin": _scenario_text(_equivalent_polygon(hexagon)),
    }
    out = {}
    for name, text in texts.items():
        out[name] = root / f"{name}.toml"
        out[name].write_text(text)
    return out


# ---------------------------------------------------------------------------------------------
# the obstacle
# ---------------------------------------------------------------------------------------------


def test_a_registered_obstacle_reads_checks_and_writes_its_toml(files) -> None:
    sc = load_scenario(files["new"])
    shape = sc.obstacles[0]
    assert isinstance(shape, RegularPolygon) and shape.count == 6
    assert Scenario.from_toml(sc.to_toml()) == sc  # written back exactly
    assert sc.to_dict()["obstacles"][0] == {**HEXAGON, "center": [0.804, 0.675]}
    # its keys are its fields: a typo names the closest one, a bad value its field
    bad = _scenario_text({**HEXAGON, "cuont": 6})
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.cuont: unknown field \(did you mean "
                                            r"'count'\?\)"):  # fmt: skip
        Scenario.from_toml(bad)
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.count: must be an integer >= 3"):
        Scenario.from_toml(_scenario_text({**HEXAGON, "count": 2}))
    typo = r"obstacles\[0\]\.type: unknown obstacle type 'regular_polygn' \(did you mean "
    with pytest.raises(ScenarioError, match=typo + r"'regular_polygon'"):
        Scenario.from_toml(_scenario_text({**HEXAGON, "type": "regular_polygn"}))


def test_its_exact_distance_against_shapely_and_its_pymunk_shape() -> None:
    shape = RegularPolygon((0.3, -0.2), 0.25, 5, angle=0.4, rounding=0.07)
    verts, rounding = shape.core()
    reference = ShPolygon(verts).buffer(rounding, quad_segs=512)  # arcs to within 2e-7 m
    world = ObstacleWorld([shape])
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.0, 1.0, (400, 2))
    b = a + rng.normal(size=(400, 2)) * 0.3
    dist = world.link_distances(np.stack([a, b], axis=1))[:, 0]
    ref = np.array([LineString([p, q]).distance(reference) for p, q in zip(a, b, strict=True)])
    np.testing.assert_allclose(dist, ref, rtol=0, atol=1e-6)
    assert np.any(dist == 0.0) and np.any(dist > 0.1)
    (poly,) = world.shapes
    assert isinstance(poly, pymunk.Poly) and poly.radius == rounding
    got = np.array([tuple(v) for v in poly.get_vertices()])  # pymunk starts the hull elsewhere
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(verts, axis=0), atol=1e-12)


def test_the_env_reaches_it_through_the_kernels(files) -> None:
    trajectories = []
    for name in ("new", "builtin"):
        env = gym.make("ej_gym/ElasticArm-v0", scenario=str(files[name]))
        obs, _ = env.reset(seed=3)
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(60):
            obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
            seen.append(np.concatenate([obs, [reward, info["min_clearance"]]]))
            if term or trunc:
                break
        env.close()
        trajectories.append(np.concatenate([np.ravel(s) for s in seen]))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


def test_the_certificate_proves_its_clearance(files) -> None:
    new, builtin = load_scenario(files["new"]), load_scenario(files["builtin"])
    base = load_scenario("planar-3r")
    x0, v = witness_demo(base)
    cert = certify_rollout(new, x0, v)
    same = certify_rollout(builtin, x0, v)
    assert cert.delta == same.delta and np.array_equal(cert.box, same.box)
    # the hexagon lies inside the circle it replaces: the certificate is at least the
    # circle's, and the obstacle still matters (without it the certificate is larger still)
    with_circle = certify_rollout(base, x0, v)
    without = certify_rollout(new.replace(obstacles=new.obstacles[1:]), x0, v)
    assert with_circle.delta < cert.delta < without.delta
    assert cert.box is not None and np.all(cert.box > 0)


@pytest.mark.requires("pygame")
def test_a_frame_draws_it(files) -> None:
    new, builtin = load_scenario(files["new"]), load_scenario(files["builtin"])
    frames = []
    for sc in (new, builtin):
        r = ArmRenderer(sc, width=400, height=400)
        frames.append(r.render(sc.init.center))
    np.testing.assert_array_equal(frames[0], frames[1])
    r = ArmRenderer(new, width=400, height=400)
    shape = new.obstacles[0]

    def pixel(point) -> tuple[int, ...]:
        x, y = np.round(r.world_to_pixel(np.asarray(point))).astype(int)
        return tuple(int(c) for c in frames[0][y, x])

    centre = np.asarray(shape.center)
    assert pixel(centre) == rendering.OBSTACLE
    # 1 cm inside the rounded rim at a vertex, and 2 cm outside it
    direction = np.array([math.cos(shape.angle), math.sin(shape.angle)])
    assert pixel(centre + (shape.radius + shape.rounding - 0.01) * direction) == rendering.OBSTACLE
    assert pixel(centre + (shape.radius + shape.rounding + 0.02) * direction) != rendering.OBSTACLE


# ---------------------------------------------------------------------------------------------
# the Goal
# ---------------------------------------------------------------------------------------------

SQUARE = {"type": "rectangle", "center": [-0.94, 0.342], "size": [0.14, 0.14], "angle": 0.5}


def test_a_registered_goal_in_the_scenario_the_env_and_a_frame(tmp_path: Path) -> None:
    square = RectangleGoal(**{k: v for k, v in SQUARE.items() if k != "type"})
    texts = {
        "new": _scenario_text(None, SQUARE),
        "builtin": _scenario_text(None, square.region().to_dict()),
    }
    scenarios = {}
    for name, text in texts.items():
        (tmp_path / f"{name}.toml").write_text(text)
        scenarios[name] = load_scenario(tmp_path / f"{name}.toml")
    new, builtin = scenarios["new"], scenarios["builtin"]
    assert isinstance(new.goal, RectangleGoal)
    assert Scenario.from_toml(new.to_toml()) == new
    q = new.init.sample(0, 500).q
    np.testing.assert_array_equal(new.goal_margin(q), builtin.goal_margin(q))
    np.testing.assert_array_equal(new.task_arrays.goal_verts, builtin.task_arrays.goal_verts)
    x0, v = witness_demo(load_scenario("planar-3r"))
    # the certificates evaluate the Goal through the kernels' encoding and its region
    a, b = certify_rollout(new, x0, v), certify_rollout(builtin, x0, v)
    assert a.delta == b.delta and a.delta > 0
    np.testing.assert_array_equal(a.box, b.box)
    pytest.importorskip("pygame")
    frames = [
        ArmRenderer(sc, width=300, height=300).render(sc.init.center) for sc in (new, builtin)
    ]
    np.testing.assert_array_equal(frames[0], frames[1])


# ---------------------------------------------------------------------------------------------
# the registry's own checks
# ---------------------------------------------------------------------------------------------


def test_registration_errors() -> None:
    with pytest.raises(TypeError, match="must subclass Obstacle"):
        register_obstacle("blob")(RectangleGoal)
    with pytest.raises(ValueError, match="type 'circle' is taken by Circle"):

        @register_obstacle("circle")
        @dataclasses.dataclass(frozen=True)
        class Other(Obstacle):
            r: float

            def core(self) -> tuple[np.ndarray, float]:
                return np.zeros((1, 2)), self.r

    with pytest.raises(ValueError, match="must be an identifier"):
        register_obstacle("two words")(RegularPolygon)
    assert "blob" not in OBSTACLE_SHAPES and OBSTACLE_SHAPES["circle"].cls is Circle


def test_a_malformed_core_is_refused_by_name() -> None:
    @dataclasses.dataclass(frozen=True)
    class Bowtie(Obstacle):
        def core(self) -> tuple[np.ndarray, float]:
            return np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]), 0.0

    with pytest.raises(ValueError, match=r"obstacles\[1\] \(Bowtie\)\.core: polygon is not convex"):
        ObstacleWorld([Circle([0, 0], 1.0), Bowtie()])
    assert Polygon([[0, 0], [1, 0], [0, 1]]).to_dict() == {
        "type": "polygon",
        "vertices": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
    }  # a radius of 0 is left out, as before the polygon had one
