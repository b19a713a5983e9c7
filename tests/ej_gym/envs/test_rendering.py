"""ArmRenderer: frames in both modes, what they show, pickling, and the lazy pygame import."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ej_gym.envs import rendering
from ej_gym.envs.rendering import ArmRenderer
from ej_gym.task.geometry import Circle, PolygonRegion
from ej_gym.task.scenario import JointBoxGoal, load_scenario

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


@pytest.fixture(autouse=True)
def _dummy_video(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper-5r")


def _pixel(renderer: ArmRenderer, frame: np.ndarray, point) -> tuple[int, ...]:
    x, y = np.round(renderer.world_to_pixel(point)).astype(int)
    return tuple(int(c) for c in frame[y, x])


def _tube(scenario, q):
    poses = np.stack([scenario.joint_positions(q + 0.05 * k) for k in range(4)])
    radii = np.tile(np.linspace(0.01, 0.05, scenario.n_links + 1), (4, 1))
    return poses, radii


@pytest.mark.parametrize(("width", "height"), [(600, 600), (320, 240)])
@pytest.mark.requires("pygame")
def test_rgb_array_shape_dtype_and_content(scenario, width, height):
    r = ArmRenderer(scenario, width=width, height=height)
    q = scenario.init.center
    frame = r.render(q)
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (height, width, 3)
    assert frame.dtype == np.uint8
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) >= 6
    joints = scenario.joint_positions(q)
    for k in range(scenario.n_links):
        assert _pixel(r, frame, 0.5 * (joints[k] + joints[k + 1])) == rendering.LINK
    circle = next(ob for ob in scenario.obstacles if isinstance(ob, Circle))
    assert _pixel(r, frame, circle.center) == rendering.OBSTACLE
    assert _pixel(r, frame, scenario.goal.center) == rendering.GOAL
    assert _pixel(r, frame, joints[-1]) == rendering.END_EFFECTOR
    corner = frame[-1, -1]
    assert tuple(int(c) for c in corner) == rendering.BACKGROUND
    r.close()


@pytest.mark.requires("pygame")
def test_frame_depends_on_q_trail_tube_text_and_motors(scenario):
    r = ArmRenderer(scenario, width=300, height=300)
    q = scenario.init.center
    base = r.render(q)
    assert not np.array_equal(base, r.render(q + 0.2))
    np.testing.assert_array_equal(base, r.render(q))  # deterministic, background reused
    trail = scenario.joint_positions(q[None] + np.linspace(0, 0.5, 20)[:, None])[:, -1]
    with_trail = r.render(q, trail=trail)
    assert not np.array_equal(base, with_trail)
    assert np.any(np.all(with_trail == rendering.TRAIL, axis=-1))
    poses, radii = _tube(scenario, q)
    with_tube = r.render(q, tube=(poses, radii))
    assert not np.array_equal(base, with_tube)
    # the equivalent sequence-of-pairs form draws the same frame
    pairs = list(zip(poses, radii, strict=True))
    np.testing.assert_array_equal(with_tube, r.render(q, tube=pairs))
    assert not np.array_equal(base, r.render(q, motor_angles=q + 0.3))
    assert not np.array_equal(base, r.render(q, info_text=["t = 1.23 s", "delta = 0.05"]))
    assert not np.array_equal(base, r.render(q, info_text="t = 1.23 s"))
    np.testing.assert_array_equal(base, r.render(q, trail=np.zeros((0, 2)), tube=[]))


@pytest.mark.requires("pygame")
def test_tube_forms_and_errors(scenario):
    q = scenario.init.center
    poses, radii = _tube(scenario, q)
    norm = ArmRenderer.tube_poses((poses, radii[:, 0]))  # one radius per pose
    assert len(norm) == 4 and norm[0][1].shape == (scenario.n_links + 1,)
    single = ArmRenderer.tube_poses((poses[0], 0.02))
    assert len(single) == 1 and np.all(single[0][1] == 0.02)
    with pytest.raises(ValueError, match="radii"):
        ArmRenderer.tube_poses((poses, np.ones((4, 2))))
    with pytest.raises(ValueError, match="radii >= 0"):
        ArmRenderer.tube_poses((poses, -radii))
    with pytest.raises(ValueError, match="tube"):
        ArmRenderer.tube_poses(3.0)


@pytest.mark.requires("pygame")
def test_input_validation(scenario):
    with pytest.raises(ValueError, match="render_mode"):
        ArmRenderer(scenario, render_mode="ansi")
    with pytest.raises(ValueError, match="width"):
        ArmRenderer(scenario, width=4)
    with pytest.raises(ValueError, match="fps"):
        ArmRenderer(scenario, fps=0)
    r = ArmRenderer(scenario, width=64, height=64)
    with pytest.raises(ValueError, match="q must have shape"):
        r.render(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        r.render(np.full(scenario.n_links, np.nan))
    with pytest.raises(ValueError, match="trail"):
        r.render(scenario.init.center, trail=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="motor_angles"):
        r.render(scenario.init.center, motor_angles=np.zeros(2))


@pytest.mark.requires("pygame")
def test_other_goal_kinds(scenario):
    joint_goal = scenario.replace(goal=JointBoxGoal(q_low=np.full(5, 0.2), q_high=np.full(5, 0.4)))
    r = ArmRenderer(joint_goal, width=300, height=300)
    frame = r.render(joint_goal.init.center)
    ghost_mid = joint_goal.joint_positions(joint_goal.goal.center)[1:3].mean(axis=0)
    px = _pixel(r, frame, ghost_mid)
    assert px != rendering.BACKGROUND and px[1] > px[0] and px[1] > px[2]  # greenish ghost
    square = PolygonRegion(vertices=[[-1.0, 0.2], [-0.8, 0.2], [-0.8, 0.4], [-1.0, 0.4]])
    r2 = ArmRenderer(scenario.replace(goal=square), width=300, height=300)
    assert _pixel(r2, r2.render(scenario.init.center), [-0.9, 0.3]) == rendering.GOAL


@pytest.mark.requires("pygame")
def test_rgb_array_defaults_to_dummy_driver_without_display(scenario, monkeypatch):
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    frame = ArmRenderer(scenario, width=64, height=48).render(scenario.init.center)
    assert frame.shape == (48, 64, 3)
    if sys.platform.startswith("linux"):
        assert os.environ["SDL_VIDEODRIVER"] == "dummy"


@pytest.mark.requires("pygame")
def test_human_mode_under_dummy_driver(scenario):
    r = ArmRenderer(scenario, width=200, height=150, render_mode="human", fps=1000)
    q = scenario.init.center
    assert r.render(q) is None
    assert r.render(q + 0.1, trail=np.zeros((3, 2)), info_text="t = 0") is None
    import pygame

    assert pygame.display.get_surface().get_size() == (200, 150)
    r.close()
    r.close()
    assert r.render(q) is None  # reopens after close
    r.close()
    ArmRenderer(scenario).close()  # never rendered


@pytest.mark.requires("pygame")
def test_pickle_after_rendering(scenario):
    r = ArmRenderer(scenario, width=160, height=120)
    q = scenario.init.center
    first = r.render(q, info_text="x")
    clone = pickle.loads(pickle.dumps(r))
    np.testing.assert_array_equal(first, clone.render(q, info_text="x"))
    np.testing.assert_array_equal(first, r.render(q, info_text="x"))
    h = ArmRenderer(scenario, width=100, height=100, render_mode="human", fps=1000)
    h.render(q)
    h2 = pickle.loads(pickle.dumps(h))
    h.close()
    assert h2.render(q) is None
    h2.close()


def test_import_does_not_import_pygame():
    code = (
        "import sys, ej_gym.envs.rendering; assert 'pygame' not in sys.modules, 'pygame imported'"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=Path(__file__).resolve().parents[3],
    )
    assert result.returncode == 0, result.stderr
