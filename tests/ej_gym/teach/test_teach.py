"""ej-gym teach: the session model, the pygame window driven by scripted events, the waypoint file
and its replay by TeachDemonstrator.

The window runs headless (SDL's dummy video driver). The demonstrations are scripted as a user
would make them: real ``pygame.event`` events (mouse presses, drags and releases on the sliders,
the end-effector and the buttons, key presses) go through :meth:`TeachApp.step`, which hands them
to :meth:`TeachApp.handle_event`. One demonstration follows the presets' witness path (known
valid) and must certify, with its ball checked by simulation; one puts a waypoint inside an
obstacle and must be refused.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.falsify import psi_sphere
from ej_gym.cli import main, make_demonstrator, witness_waypoints
from ej_gym.demonstrators.protocol import Demonstrator
from ej_gym.model.simulate import ExactClosedLoop
from ej_gym.task.scenario import load_scenario
from ej_gym.teach import (
    WAYPOINT_FORMAT,
    TaughtDemonstration,
    TeachApp,
    TeachDemonstrator,
    TeachSession,
    WaypointRecording,
    dls_ik,
    load_waypoint_file,
    save_waypoint_file,
)
from ej_gym.teach.app import compute_layout, status_lines
from ej_gym.teach.session import end_effector_jacobian

pg = pytest.importorskip("pygame", reason="ej-gym teach needs pygame (the render extra)")

CHECK_SAMPLES = 8


def post(kind: int, **fields) -> None:
    pg.event.post(pg.event.Event(kind, **fields))


def key(app: TeachApp, k: int, mod: int = 0) -> None:
    post(pg.KEYDOWN, key=k, mod=mod)
    app.step()


def click(app: TeachApp, pos: tuple[int, int]) -> None:
    post(pg.MOUSEBUTTONDOWN, pos=pos, button=1)
    post(pg.MOUSEBUTTONUP, pos=pos, button=1)
    app.step()


def drag(app: TeachApp, start: tuple[int, int], end: tuple[int, int], steps: int = 4) -> None:
    post(pg.MOUSEBUTTONDOWN, pos=start, button=1)
    for s in np.linspace(0, 1, steps + 1)[1:]:
        p = (round(start[0] + s * (end[0] - start[0])), round(start[1] + s * (end[1] - start[1])))
        post(pg.MOUSEMOTION, pos=p, rel=(0, 0), buttons=(1, 0, 0))
    post(pg.MOUSEBUTTONUP, pos=end, button=1)
    app.step()


def set_sliders(app: TeachApp, q: np.ndarray) -> None:
    """Drag every slider from its knob to the pixel of the wanted angle."""
    for i, value in enumerate(q):
        drag(app, app.slider_pos(i, app.session.q[i]), app.slider_pos(i, value))


def exact_valid(scenario, cert, xi0s):
    """Valid (B,): in Goal at the arrival time, no sampled collision before (exact mode)."""
    traj = ExactClosedLoop(cert.design, cert.dt, CHECK_SAMPLES).rollout(xi0s, cert.v)
    times = cert.dt * np.arange(traj.shape[0]) / CHECK_SAMPLES
    q = traj[..., : scenario.n_links]
    upto = times <= cert.arrival_time + 1e-12
    clear = scenario.link_clearances(q[upto]).min(axis=(0, 2))
    margin = scenario.goal_margin(q[int(np.argmin(np.abs(times - cert.arrival_time)))])
    return (clear > 0) & (margin >= 0)


@pytest.fixture(scope="module")
def taught(paper, tmp_path_factory):
    """The witness path taught through the window: sliders, 'A' per waypoint, Enter, Save."""
    out = tmp_path_factory.mktemp("teach")
    session = TeachSession(paper)
    app = TeachApp(session, out_dir=out)
    app.step()
    assert np.array_equal(session.q, paper.init.center)  # the first slider pose is the start
    targets = witness_waypoints(paper)
    for wp in targets:
        set_sliders(app, wp)
        key(app, pg.K_a)
    key(app, pg.K_RETURN)
    result = session.last_result
    for _ in range(5):
        app.step(0.1)  # the nominal replay runs
    click(app, app.button_center("save"))
    frame = app.frame()
    app.close()
    return {"session": session, "app": app, "result": result, "out": out, "targets": targets,
            "frame": frame}  # fmt: skip


# -- the package ---------------------------------------------------------------------------------


def test_importing_ej_gym_and_teach_does_not_import_pygame():
    code = "import sys, ej_gym, ej_gym.teach, ej_gym.cli; assert 'pygame' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# -- inverse kinematics --------------------------------------------------------------------------


def test_end_effector_jacobian_matches_finite_differences(paper):
    rng = np.random.default_rng(0)
    lengths = paper.arm.link_lengths
    for _ in range(5):
        q = rng.uniform(-2, 2, paper.n_links)
        jac = end_effector_jacobian(q, lengths)
        h = 1e-6
        fd = np.stack(
            [
                (paper.end_effector(q + h * e) - paper.end_effector(q - h * e)) / (2 * h)
                for e in np.eye(paper.n_links)
            ],
            axis=1,
        )
        np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_dls_ik_reaches_reachable_targets_and_approaches_unreachable_ones(paper):
    lengths = paper.arm.link_lengths
    q0 = paper.init.center
    for target in ([0.6, 0.4], [1.0, -0.2], [0.2, -1.1]):
        q, err = dls_ik(q0, lengths, target, damping=0.075, iterations=200)
        assert err < 1e-4 and np.linalg.norm(paper.end_effector(q) - target) < 1e-4
        assert np.all(np.abs(q) <= np.pi)
    # the Goal side in one jump: the base joint runs into its -pi limit (a local method), but the
    # joints stay in range and the tip gets much closer
    target = np.array([-0.9, 0.3])
    q, err = dls_ik(q0, lengths, target, damping=0.075, iterations=200)
    assert np.all(np.abs(q) <= np.pi)
    assert err < 0.2 * np.linalg.norm(paper.end_effector(q0) - target)
    far = np.array([3.0, 0.0])  # beyond the 1.5 m reach: stretched towards it
    q, err = dls_ik(q0, lengths, far, damping=0.075, iterations=300)
    assert err == pytest.approx(1.5, abs=0.02)
    assert paper.end_effector(q)[0] > 1.45


# -- the session model ---------------------------------------------------------------------------


def test_session_pose_and_waypoint_actions(paper):
    s = TeachSession(paper)
    np.testing.assert_array_equal(s.start, paper.init.center)
    np.testing.assert_array_equal(s.x0, paper.rest_state(paper.init.center))
    assert s.waypoints.shape == (0, 5) and s.path.shape == (1, 5)
    assert s.set_joint(0, 10.0) == pytest.approx(np.pi)  # clipped to the slider range
    s.set_pose(paper.init.center)
    assert not s.add_waypoint()  # equals the start: not recorded
    s.nudge_joint(1, 0.1)
    assert s.add_waypoint() and s.waypoints.shape == (1, 5)
    s.nudge_joint(2, 0.1)
    assert s.add_waypoint() and not s.add_waypoint()
    assert s.undo()
    np.testing.assert_array_equal(s.q, s.waypoints[-1])  # the pose follows the path's end
    s.clear()
    assert s.waypoints.shape == (0, 5) and np.array_equal(s.q, s.start)
    assert not s.undo()
    res = s.certify()
    assert res.certificate is None and "no waypoints" in res.failure and len(s.controller) == 0
    with pytest.raises(ValueError, match="joint index 5 out of range"):
        s.set_joint(5, 0.0)
    with pytest.raises(ValueError, match="not in Init"):
        s.set_start(paper.init.q_high + 0.1)
    with pytest.raises(ValueError, match="controller"):
        TeachSession(paper, controller=CertifiedController(load_scenario("planar-3r")))


def test_random_start_is_a_rest_state_of_init_and_the_pose_starts_there(paper):
    s = TeachSession(paper, seed=3)
    starts = [s.resample_start() for _ in range(20)]
    assert np.all(paper.init.contains(np.array(starts)))
    assert len({tuple(q) for q in starts}) == 20
    np.testing.assert_array_equal(s.q, starts[-1])
    np.testing.assert_array_equal(s.path[0], starts[-1])
    s.reset_start()
    np.testing.assert_array_equal(s.start, paper.init.center)


def test_motion_too_long_for_t_max_is_refused_with_the_reason(paper):
    s = TeachSession(paper)
    for q in [np.full(5, 3.0), np.full(5, -3.0), np.full(5, 3.0)]:
        s.set_pose(q)
        s.add_waypoint()
    assert s.motion_duration() > paper.t_max
    res = s.certify()
    assert res.v is None and "t_max" in res.failure and len(s.controller) == 0
    assert any("t_max" in text for text, _ in status_lines(s))


# -- the scripted demonstration that succeeds ----------------------------------------------------


def test_scripted_demonstration_records_the_slider_poses(taught, paper):
    s = taught["session"]
    app = taught["app"]
    wp = s.waypoints
    assert wp.shape == taught["targets"].shape
    # each slider lands within one pixel of the wanted angle
    px = 2 * np.pi / (app.layout.sliders[0][2] - 1)
    assert np.max(np.abs(wp - taught["targets"])) <= px
    np.testing.assert_array_equal(s.path[0], paper.init.center)


def test_scripted_demonstration_is_certified_and_added(taught, paper):
    s, res = taught["session"], taught["result"]
    cert = res.certificate
    assert res.valid and res.failure is None and res.added and res.ball_index == 0
    assert cert.delta > 0.01 and cert.deltas is not None and np.all(cert.deltas > 0)
    assert cert.binding in ("goal", "unsafe")
    assert cert.binding == "goal" or 0 <= cert.binding_link < paper.n_links
    assert 0 <= cert.binding_time <= cert.arrival_time <= paper.t_max
    np.testing.assert_array_equal(res.x0, paper.rest_state(paper.init.center))
    assert len(s.controller) == 1 and s.coverage.contains(paper.init.center)
    again = s.coverage.estimated_fraction(s.coverage_samples)
    # the same samples tested against the ball's whole set (its box included) directly
    pts = s.coverage.sample(s.coverage_samples, 0)
    truth = s.controller.balls[0].contains_xi(s.coverage.to_xi(pts), s.coverage.design).mean()
    assert res.coverage == again and 0 < again.fraction == truth < 0.2
    lines = [text for text, _ in status_lines(s)]
    assert any(f"delta = {cert.delta:.4f}" in t for t in lines)
    assert any("binding" in t for t in lines) and any("Init coverage" in t for t in lines)


def test_certified_ball_is_sound_by_simulation(taught, paper):
    """States inside the ball (its boundary and inside, full xi and the rest slice) replayed in
    the exact mode all reach the Goal without a collision."""
    cert = taught["result"].certificate
    rng = np.random.default_rng(5)
    parts = []
    for rest in (False, True):
        parts.append(psi_sphere(cert.design, rng, 24, cert.delta, rest=rest))
        inner = psi_sphere(cert.design, rng, 24, cert.delta, rest=rest)
        parts.append(inner * rng.uniform(0, 1, (24, 1)))
    xi0s = cert.xi0 + np.concatenate(parts)
    assert np.all(cert.design.psi(xi0s, cert.xi0) <= cert.delta * (1 + 1e-12))
    assert exact_valid(paper, cert, xi0s).all()
    # the check is not vacuous: far outside the ball some state fails
    far = cert.xi0 + psi_sphere(cert.design, rng, 64, 40 * cert.delta, rest=True)
    assert not exact_valid(paper, cert, far).all()


def test_saved_controller_loads_covers_the_start_and_verifies(taught, paper):
    s, out = taught["session"], taught["out"]
    ctrl = CertifiedController.load(out / "controller.npz", paper)
    assert ctrl == s.controller and len(ctrl) == 1
    assert ctrl.covers(s.x0)
    b = ctrl.balls[0]
    ball = taught["result"].certificate.ball()
    assert b.delta == ball.delta and np.array_equal(b.deltas, ball.deltas)
    assert np.array_equal(b.v, ball.v) and np.array_equal(b.x0, ball.x0)
    assert main(["verify", str(out / "controller.npz"), "--samples", "6"]) == 0
    assert not s.unsaved


def test_window_shows_the_panel_and_the_nominal(taught):
    frame = taught["frame"]
    lay = taught["app"].layout
    assert frame.shape == (lay.height, lay.width, 3)
    arm = frame[lay.arm[1] : lay.arm[1] + lay.arm[3], : lay.arm[2]]
    # orange nominal ghosts and the magenta binding mark are in the arm view
    orange = (arm[..., 0] > 200) & (arm[..., 1] > 100) & (arm[..., 1] < 180) & (arm[..., 2] < 120)
    assert orange.sum() > 500
    magenta = (arm[..., 0] > 150) & (arm[..., 1] < 60) & (arm[..., 2] > 120)
    assert magenta.sum() > 20


def test_waypoint_file_round_trip_and_replay_by_teach_demonstrator(taught, paper):
    path = taught["out"] / "waypoints.json"
    data = json.loads(path.read_text())
    assert data["format"] == WAYPOINT_FORMAT and data["version"] == 1
    rec = load_waypoint_file(path, paper)
    assert len(rec.demonstrations) == 1
    demo = rec.demonstrations[0]
    np.testing.assert_array_equal(demo.waypoints, taught["session"].waypoints)  # bit for bit
    assert demo.recorded_valid and demo.certificate["delta"] == taught["result"].certificate.delta
    teach = TeachDemonstrator(paper, path)
    assert isinstance(teach, Demonstrator)
    x0 = taught["session"].x0
    out = teach.demonstrate(x0, np.random.default_rng(0))
    assert out is not None and teach.last_failure is None and out.stats["planner"] == "teach"
    np.testing.assert_array_equal(out.v, taught["result"].v)  # the same signal as taught
    clone = pickle.loads(pickle.dumps(teach))
    np.testing.assert_array_equal(clone.demonstrate(x0, np.random.default_rng(1)).v, out.v)
    demonstrator, description = make_demonstrator(f"teach:{path}", paper)
    assert isinstance(demonstrator, TeachDemonstrator) and "hand demonstrations" in description


def test_teach_demonstrator_picks_the_nearest_recorded_start(paper, tmp_path):
    wp = witness_waypoints(paper)
    lo, hi = paper.init.q_low, paper.init.q_high
    demos = [
        TaughtDemonstration(lo + 0.1 * (hi - lo), wp, {"valid": True}),
        TaughtDemonstration(hi - 0.1 * (hi - lo), wp[1:], {"valid": True}),
        TaughtDemonstration(paper.init.center, wp[2:], {"valid": False}),
    ]
    path = save_waypoint_file(tmp_path / "w.json", WaypointRecording.for_scenario(paper, demos))
    teach = TeachDemonstrator(paper, path)
    assert teach.choose(lo) == 0 and teach.choose(hi) == 1
    assert teach.choose(paper.init.center) in (0, 1)  # the invalid one is not replayed
    assert TeachDemonstrator(paper, path, index=2).choose(lo) == 2
    d = teach.demonstrate(paper.rest_state(hi), np.random.default_rng(0))
    assert d.stats["demonstration"] == 1 and d.stats["n_waypoints"] == 3
    with pytest.raises(ValueError, match="index"):
        TeachDemonstrator(paper, path, index=3)
    with pytest.raises(ValueError, match="n_links"):
        TeachDemonstrator(load_scenario("planar-3r"), path)
    moved = paper.replace(t_max=9.0)
    with pytest.raises(ValueError, match="scenario: recorded for"):
        TeachDemonstrator(moved, path)
    with pytest.raises(ValueError, match="no such"):
        make_demonstrator(f"teach:{tmp_path / 'missing.json'}", paper)


def _good_file() -> dict:
    return {
        "format": WAYPOINT_FORMAT,
        "version": 1,
        "scenario": {"name": "paper-5r", "fingerprint": "x"},
        "n_links": 5,
        "demonstrations": [{"start": [0.0] * 5, "waypoints": [[0.1] * 5], "certificate": None}],
    }


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="ej-gym-controller"), "format"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.update(version=True), "version"),
        (lambda d: d.pop("n_links"), "n_links: missing"),
        (lambda d: d.update(n_links=0), "n_links"),
        (lambda d: d.update(scenario="paper-5r"), "scenario"),
        (lambda d: d.update(demonstrations=[]), "demonstrations"),
        (lambda d: d["demonstrations"][0].pop("waypoints"), r"demonstrations\[0\]\.waypoints"),
        (lambda d: d["demonstrations"][0].update(start=[0.0] * 4), r"start: has 4 joints"),
        (
            lambda d: d["demonstrations"][0].update(waypoints=[[0.1] * 5, [0.2] * 6]),
            r"waypoints\[1\]: has 6 joints, expected n_links = 5",
        ),
        (lambda d: d["demonstrations"][0].update(waypoints=[]), "waypoints: must be a non-empty"),
        (lambda d: d["demonstrations"][0].update(start=[0.0, "a", 0, 0, 0]), "must be a number"),
        (lambda d: d["demonstrations"][0].update(certificate=3), "certificate"),
    ],
)
def test_malformed_waypoint_files_are_rejected_naming_the_field(tmp_path, mutate, match):
    data = _good_file()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match):
        load_waypoint_file(path)


def test_corrupt_non_finite_and_foreign_waypoint_files_are_rejected(tmp_path, paper):
    path = tmp_path / "w.json"
    path.write_text('{"format": "ej-gym-teach-waypoints", "vers')
    with pytest.raises(ValueError, match="not a JSON waypoint file"):
        load_waypoint_file(path)
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match="not a JSON waypoint file"):
        load_waypoint_file(path)
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        load_waypoint_file(path)
    data = _good_file()
    data["demonstrations"][0]["start"] = [0.0, float("nan"), 0.0, 0.0, 0.0]
    path.write_text(json.dumps(data))  # json writes NaN, which Python reads back
    with pytest.raises(ValueError, match="finite"):
        load_waypoint_file(path)
    path.write_text(json.dumps(_good_file()))
    with pytest.raises(ValueError, match=r"scenario: recorded for 'paper-5r' \(fingerprint x\)"):
        load_waypoint_file(path, paper)
    with pytest.raises(FileNotFoundError):
        load_waypoint_file(tmp_path / "missing.json")


# -- the scripted demonstration that collides ----------------------------------------------------


def test_waypoint_inside_an_obstacle_is_not_certified(paper, tmp_path):
    session = TeachSession(paper)
    app = TeachApp(session, out_dir=tmp_path)
    app.step()
    circle = paper.obstacles[0]  # the disk at 40 deg
    target = app.world_to_window(circle.center)
    drag(app, app.end_effector_pos(), target, steps=12)  # drag the tip into the disk
    assert np.linalg.norm(session.end_effector() - circle.center) < circle.radius
    assert paper.in_collision(session.q)
    click(app, app.button_center("add"))
    assert session.waypoints.shape == (1, 5) and "IN COLLISION" in session.message
    for wp in witness_waypoints(paper)[2:]:  # then on into the Goal
        session.set_pose(wp)
        key(app, pg.K_a)
    click(app, app.button_center("certify"))
    res = session.last_result
    assert res.certificate is not None and not res.valid and res.ball_index is None
    assert "collides" in res.failure and res.collision is not None
    t_hit, link, clearance = res.collision
    assert 0 < t_hit < paper.t_max and 0 <= link < paper.n_links and clearance <= 0
    assert len(session.controller) == 0 and session.coverage_estimate.n_covered == 0
    assert any("NOT CERTIFIED" in text for text, _ in status_lines(session))
    files = session.save(tmp_path)
    rec = load_waypoint_file(files.waypoints, paper)
    assert not rec.demonstrations[0].recorded_valid
    assert len(CertifiedController.load(files.controller, paper)) == 0
    app.close()


# -- window input -----------------------------------------------------------------------------


def test_keys_select_nudge_undo_clear_and_quit(paper):
    session = TeachSession(paper)
    app = TeachApp(session)
    app.step()
    key(app, pg.K_DOWN)
    key(app, pg.K_DOWN)
    assert app.selected == 2
    before = session.q[2]
    key(app, pg.K_RIGHT)
    key(app, pg.K_RIGHT, pg.KMOD_SHIFT)
    assert session.q[2] == pytest.approx(before + 0.11)
    key(app, pg.K_a)
    key(app, pg.K_4)
    assert app.selected == 3
    key(app, pg.K_LEFT)
    key(app, pg.K_INSERT)
    assert session.waypoints.shape == (2, 5)
    key(app, pg.K_BACKSPACE)
    assert session.waypoints.shape == (1, 5)
    key(app, pg.K_c)
    assert session.waypoints.shape == (0, 5)
    key(app, pg.K_r)
    assert session.start_label == "random Init point" and paper.init.contains(session.start)
    key(app, pg.K_i)
    np.testing.assert_array_equal(session.start, paper.init.center)
    key(app, pg.K_s)
    assert "no output folder" in session.message
    key(app, pg.K_t)
    assert session.auto_record
    drag(app, app.slider_pos(0, session.q[0]), app.slider_pos(0, session.q[0] + 0.3))
    assert session.waypoints.shape == (1, 5)  # auto-record: a waypoint at the end of the drag
    post(pg.KEYDOWN, key=pg.K_ESCAPE, mod=0)
    assert app.step() is False and not app.running
    app.close()


def test_button_needs_press_and_release_on_it(paper):
    session = TeachSession(paper)
    app = TeachApp(session)
    app.step()
    session.nudge_joint(0, 0.2)
    post(pg.MOUSEBUTTONDOWN, pos=app.button_center("add"), button=1)
    post(pg.MOUSEBUTTONUP, pos=app.button_center("clear"), button=1)  # released elsewhere
    app.step()
    assert session.waypoints.shape == (0, 5)
    click(app, app.button_center("add"))
    assert session.waypoints.shape == (1, 5)
    click(app, app.button_center("undo"))
    assert session.waypoints.shape == (0, 5)
    post(pg.QUIT)
    assert app.step() is False
    app.close()


def test_end_effector_drag_follows_the_mouse(paper):
    session = TeachSession(paper)
    app = TeachApp(session)
    app.step()
    target_world = np.array([0.55, 0.1])
    drag(app, app.end_effector_pos(), app.world_to_window(target_world), steps=10)
    # within a pixel of where the mouse was released
    assert np.linalg.norm(session.end_effector() - target_world) < 1.5 / app.renderer.scale
    q = session.q
    drag(app, (5, 5), (300, 300))  # a drag that does not start on the tip moves nothing
    np.testing.assert_array_equal(session.q, q)
    app.close()


def test_arm_view_draws_at_30_fps_and_more(taught, paper):
    session = TeachSession(paper)
    for wp in witness_waypoints(paper):
        session.set_pose(wp)
        session.add_waypoint()
    app = TeachApp(session)
    app.action("certify")
    assert app.playing
    for _ in range(3):
        app.step(0.05)
    app.draw_times.clear()
    for _ in range(40):
        app.step(1 / 30)
        session.nudge_joint(0, 0.001)  # the pose changes every frame, the panel redraws
    assert float(np.median(app.draw_times)) < 1 / 30
    app.close()


def test_layout_fits_many_joints():
    for n in (2, 5, 20):
        lay = compute_layout(n)
        bottom = max(y + h for _, y, _, h in lay.rows)
        assert bottom < min(y for _, y, _, _ in lay.buttons.values()) < lay.status_top
        assert lay.status_top + 17 * 15 <= lay.help[1] and lay.help[1] + lay.help[3] == lay.height
        assert all(x + w <= lay.width for x, _, w, _ in lay.sliders)


# -- extending a controller and the command line ---------------------------------------------


def test_extend_a_loaded_controller_and_merge(taught, paper, tmp_path):
    loaded = CertifiedController.load(taught["out"] / "controller.npz", paper)
    s = TeachSession(paper, controller=loaded)
    assert s.n_loaded == 1 and s.coverage.contains(paper.init.center)
    s.set_start(paper.init.center + 0.02)
    for wp in taught["targets"]:
        s.set_pose(wp)
        s.add_waypoint()
    res = s.certify()
    assert res.valid and res.added and res.ball_index == 1 and len(s.controller) == 2
    assert s.certify().ball_index == 1 and len(s.controller) == 2  # the same again: not re-added
    other = CertifiedController.load(taught["out"] / "controller.npz", paper)
    assert s.merge(other) == 1 and len(s.controller) == 3
    # the incrementally kept estimate is the coverage's own Monte Carlo estimate
    assert s.coverage_estimate == s.coverage.estimated_fraction(s.coverage_samples)
    files = s.save(tmp_path)
    again = CertifiedController.load(files.controller, paper)
    assert again == s.controller and bool(again.covers(s.x0))
    assert len(load_waypoint_file(files.waypoints, paper).demonstrations) == 1


def test_cli_teach_headless_replays_extends_and_saves(taught, tmp_path, paper, capsys):
    shot = tmp_path / "shot.png"
    out = tmp_path / "out"
    rc = main([
        "teach", "--replay", str(taught["out"] / "waypoints.json"), "--controller",
        str(taught["out"] / "controller.npz"), "--out", str(out), "--max-frames", "3",
        "--screenshot", str(shot),
    ])  # fmt: skip
    assert rc == 0 and shot.stat().st_size > 10_000
    # the replayed demonstration is the loaded ball: not added twice, nothing new to save
    assert "already in the controller as ball 0" in capsys.readouterr().out
    assert not (out / "controller.npz").exists()
    rc = main(["teach", "--replay", str(taught["out"] / "waypoints.json"), "--out", str(out),
               "--max-frames", "2", "--json"])  # fmt: skip
    assert rc == 0
    from tests.ej_gym.cli.test_cli_output import check_against_docs

    summary = json.loads(capsys.readouterr().out)  # --json: stdout holds the summary alone
    check_against_docs("teach", summary)
    assert summary["frames"] == 2 and summary["balls_added"] == 1 == summary["n_balls"]
    assert str(out / "controller.npz") in summary["saved"]
    ctrl = CertifiedController.load(out / "controller.npz", paper)
    assert ctrl == CertifiedController.load(taught["out"] / "controller.npz", paper)
    assert main(["teach", "--scenario", "paper-5r", "--controller", str(tmp_path / "no.npz"),
                 "--max-frames", "1"]) == 2  # fmt: skip


def test_cli_teach_without_a_display_says_so(monkeypatch, capsys, tmp_path):
    """Without a display a window asked for is refused, naming what to give instead; with no
    window asked for (a bounded number of frames) it runs headless by itself."""
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    if sys.platform.startswith(("win", "darwin")):
        pytest.skip("a display is always configured there")
    assert main(["teach", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "needs a display" in err and "--max-frames" in err
    assert main(["teach", "--max-frames", "1", "--out", str(tmp_path)]) == 0
    assert "running headless" in capsys.readouterr().out
    assert "SDL_VIDEODRIVER" not in os.environ  # put back as it was
