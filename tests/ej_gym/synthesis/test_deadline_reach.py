"""The time limit is a deadline that the demonstrations in flight respect; the colliding part of
Init bounds what a run can certify, and a target beyond it stops the run at once; the progress
bar's time to the target and its final text."""

from __future__ import annotations

import json
import math
import time
import warnings

import numpy as np
import pytest

from ej_gym.cli import main, witness_waypoints
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.synthesis import STOP_REASONS, synthesize
from ej_gym.synthesis.progress import Progress, time_to_target
from ej_gym.synthesis.reach import init_collisions
from ej_gym.task.scenario import InitSet, load_scenario


class Slow:
    """The witness demonstrator, taking ``seconds`` per demonstration and noting when each
    started (wall clock)."""

    def __init__(self, scenario, seconds):
        self.inner = WaypointDemonstrator(scenario, witness_waypoints(scenario))
        self.seconds = seconds
        self.started = []

    def demonstrate(self, x0, rng):
        self.started.append(time.time())
        time.sleep(self.seconds)
        return self.inner.demonstrate(x0, rng)


@pytest.fixture(scope="module")
def planar():
    sc = load_scenario("planar-2r")
    # compile what a run compiles, so that the timed runs below spend their time demonstrating
    synthesize(sc, WaypointDemonstrator(sc, witness_waypoints(sc)), max_demonstrations=1,
               estimate_samples=100, final_estimate_samples=100)  # fmt: skip
    return sc


@pytest.fixture(scope="module")
def colliding(planar):
    """planar-2r with an Init wide enough that about 12 % of it collides."""
    c = planar.init.center
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenario says so itself
        return planar.replace(init=InitSet(q_low=c - 0.6, q_high=c + 0.6))


def test_no_demonstration_starts_after_the_deadline(planar):
    """Four demonstrations per round, one after the other (local executor), 0.5 s each, and a
    0.8 s deadline: the first round stops within one demonstration's time (those not started
    are dropped, not recorded); the records stay the run's first demonstrations in order."""
    dem = Slow(planar, 0.5)
    t0 = time.time()
    ctrl, report = synthesize(
        planar, dem, max_demonstrations=None, time_limit=0.8, workers=4, executor="local",
        estimate_samples=100, final_estimate_samples=100,
    )  # fmt: skip
    assert report.stop_reason == "time_limit"
    deadline = t0 + 0.8
    assert dem.started and all(t <= deadline + 0.25 for t in dem.started), [
        t - t0 for t in dem.started
    ]
    assert 1 <= report.n_demonstrations < 4
    assert [r.index for r in report.records] == list(range(report.n_demonstrations))
    assert len(ctrl) == report.n_successes


def test_a_run_stopped_by_its_deadline_resumes_as_one_run(planar):
    """The dropped demonstrations are demonstrated by the resumed run: it gives what one run
    with the larger demonstration budget gives."""
    kw = dict(workers=4, executor="local", estimate_samples=100, final_estimate_samples=100)
    part, part_report = synthesize(planar, Slow(planar, 0.5), max_demonstrations=None,
                                   time_limit=0.8, **kw)  # fmt: skip
    n = part_report.n_demonstrations
    assert part_report.stop_reason == "time_limit" and n < 4
    fast = Slow(planar, 0.0)  # the same demonstrator, without the wait
    whole, _ = synthesize(planar, fast, max_demonstrations=6, resume=(part, part_report), **kw)
    single, _ = synthesize(planar, fast, max_demonstrations=6, **kw)
    assert whole == single


def test_the_colliding_part_of_init_bounds_the_reach(colliding):
    """The bound is an upper confidence bound of the collision-free fraction: above a large
    independent sample's fraction, and above what a run certifies."""
    reach = init_collisions(colliding)
    assert 0 < reach.n_colliding < reach.n_samples
    q = colliding.init.sample(np.random.default_rng(12345), 100_000).q
    free = 1.0 - colliding.in_collision(q).mean()
    assert reach.free_fraction - 0.03 < free <= reach.free_high
    assert not reach.reachable(0.99) and reach.reachable(free - 0.01)
    _, report = synthesize(
        colliding, WaypointDemonstrator(colliding, witness_waypoints(colliding)),
        target_coverage=0.5, max_demonstrations=4, estimate_samples=100,
        final_estimate_samples=100,
    )  # fmt: skip
    assert report.certified_fraction <= reach.free_high
    assert report.init_collisions == reach.to_dict()
    # without obstacles nothing collides
    assert init_collisions(colliding.replace(obstacles=())).free_high == 1.0


def test_a_target_out_of_reach_stops_the_run_at_once(colliding, caplog):
    dem = WaypointDemonstrator(colliding, witness_waypoints(colliding))
    with caplog.at_level("WARNING", logger="ej_gym.synthesis"):
        ctrl, report = synthesize(colliding, dem, target_coverage=0.99, max_demonstrations=50,
                                  estimate_samples=100, final_estimate_samples=100)  # fmt: skip
    assert report.stop_reason == "target_unreachable" and report.n_demonstrations == 0
    assert report.stop_message == STOP_REASONS["target_unreachable"] and len(ctrl) == 0
    assert "% of Init collides" in caplog.text and "at most 0.8" in caplog.text
    # a resumed run raises instead (the run it continues is kept)
    part, part_report = synthesize(colliding, dem, target_coverage=0.5, max_demonstrations=1,
                                   estimate_samples=100, final_estimate_samples=100)  # fmt: skip
    with pytest.raises(ValueError, match="out of reach"):
        synthesize(colliding, dem, target_coverage=0.99, max_demonstrations=3,
                   resume=(part, part_report), estimate_samples=100,
                   final_estimate_samples=100)  # fmt: skip


def test_the_cli_says_so_up_front_and_exits_4(colliding, tmp_path, capsys):
    path = tmp_path / "wide.toml"
    path.write_text(colliding.to_toml())
    out = tmp_path / "run"
    code = main(
        [
            "synthesize",
            "--scenario",
            str(path),
            "--demonstrator",
            "witness",
            "--executor",
            "local",
            "--no-progress",
            "--out",
            str(out),
            "--design",
            "lqr",
        ]
    )  # fmt: skip  (a design replaced: still one warning)
    captured = capsys.readouterr()
    assert code == 4
    assert "% of Init collides" in captured.out
    assert "the target is out of reach" in captured.out
    report = json.loads((out / "report.json").read_text())
    assert report["stop_reason"] == "target_unreachable"
    assert report["init_collisions"]["n_colliding"] > 0
    # the scenario's own warning once, as one line
    warned = [line for line in captured.err.splitlines() if "warning:" in line]
    assert len(warned) == 1 and warned[0].startswith("ej-gym synthesize: warning:")
    assert "UserWarning" not in captured.err and "ScenarioWarning" not in captured.err


def test_time_to_target_follows_diminishing_returns():
    """Uncovered share decaying as exp(-t / 5): the time left is fitted, not the linear
    extrapolation of the percentage (which would say about a second)."""
    history = [(float(t), 1.0 - math.exp(-t / 5.0)) for t in range(11)]
    left = time_to_target(history, 0.99)
    assert left == pytest.approx(5.0 * math.log(100.0) - 10.0, rel=1e-9)
    assert time_to_target(history[:1], 0.99) is None  # no progress seen yet
    assert time_to_target([(0.0, 0.5), (1.0, 0.5)], 0.99) is None
    assert time_to_target([(0.0, 0.5), (1.0, 0.995)], 0.99) == 0.0
    assert time_to_target(history, 1.0) is None


def test_the_bar_shows_the_real_certified_fraction():
    bar = Progress(False, 0.99, "x", time_limit=120.0)
    for t in range(5):
        bar.update(1.0 - 0.5 ** (t + 1), t + 1, t + 1, float(t + 1), None)
    text = bar.text(0.9963, 5, 5, 5.0, 0.998)
    assert "cert 99.63% of 99%" in text and "to target" not in text
    assert "deadline in 01:55" in text and "est 99.80%" in text
    running = bar.text(0.97, 5, 5, 5.0, None)
    assert "to target 00:0" in running or "to target 00:1" in running


def test_a_report_without_settings_or_records_is_refused_as_such(planar):
    """Not "setting 'scenario_fingerprint' differs": the report has no settings at all."""
    dem = WaypointDemonstrator(planar, witness_waypoints(planar))
    ctrl, report = synthesize(planar, dem, max_demonstrations=1, estimate_samples=100,
                              final_estimate_samples=100)  # fmt: skip
    data = report.to_dict()
    for key, words in (("settings", "has no settings"), ("records", "no list of records")):
        broken = {k: v for k, v in data.items() if k != key}
        with pytest.raises(ValueError, match=words) as info:
            synthesize(planar, dem, max_demonstrations=2, resume=(ctrl, broken))
        assert "differs" not in str(info.value)


def test_box_only_balls_give_the_files_but_no_gif(colliding, tmp_path):
    """Balls certified by their box alone (no single-ball radius) have no tube to draw: the
    files are written, rollout.gif is left out (it once failed the whole command)."""
    from ej_gym.cli.synthesize import write_outputs
    from ej_gym.coverage.registry import make_coverage
    from ej_gym.task.scenario import DesignSpec

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = colliding.replace(design_spec=DesignSpec(method="lqr", alpha=0.5))
    cov = make_coverage("boxes", sc)
    ctrl, report = synthesize(sc, WaypointDemonstrator(sc, witness_waypoints(sc)),
                              target_coverage=0.5, max_demonstrations=2, coverage=cov,
                              estimate_samples=100, final_estimate_samples=100)  # fmt: skip
    assert len(ctrl) > 0 and all(ball.delta == 0.0 for ball in ctrl.balls)
    files = write_outputs(tmp_path, sc, ctrl, report, cov, "witness")
    assert "rollout" not in files and not (tmp_path / "rollout.gif").exists()
    assert (tmp_path / "nominal_trajectories.png").is_file() and (
        tmp_path / "coverage.png"
    ).is_file()
