"""Every script in ``examples/`` runs as a user runs it (a subprocess, its quick ``--test`` mode),
and the waypoint file shipped for the docs works with the commands that use it."""

from __future__ import annotations

import fnmatch
import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import ej_gym
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.teach import TeachDemonstrator, load_waypoint_file

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "ej_gym" / "teach" / "examples" / "paper-5r-witness.json"
HEADLESS = {"SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "MPLBACKEND": "Agg"}


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, **HEADLESS, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env=env
    )


def example(name: str, *args: str) -> subprocess.CompletedProcess:
    res = run(str(ROOT / "examples" / name), *args)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    return res


def has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def test_every_example_is_tested():
    here = Path(__file__).read_text()
    scripts = sorted(p.name for p in (ROOT / "examples").glob("*.py"))
    assert scripts, "examples/ has no scripts"
    for name in scripts:
        assert f'"{name}"' in here, f"examples/{name} has no test"


def test_certify_rollout_example_replays_states_inside_the_ball(tmp_path):
    res = example("certify_rollout.py", "--test", "--out", str(tmp_path))
    assert "valid: True" in res.stdout
    delta = float(re.search(r"delta = ([0-9.]+)", res.stdout).group(1))
    ok, n = map(int, re.search(r"(\d+)/(\d+) sampled", res.stdout).groups())
    assert n == 10 and ok == n  # every sampled state of the certified set reached the Goal
    ctrl = CertifiedController.load(tmp_path / "controller.npz")
    assert len(ctrl) == 1 and abs(ctrl.balls[0].delta - delta) < 1e-4
    # links numbered from 1, as in every message: the certificate's 0-based index plus one
    from ej_gym.demonstrators.waypoints import witness_demonstration

    paper = ej_gym.load_scenario("paper-5r")
    cert = certify_rollout(paper, *witness_demonstration(paper), per_link=True)
    assert cert.binding == "unsafe" and f"link {cert.binding_link + 1}," in res.stdout
    # the estimate comes with its interval, beside the certified lower bound
    found = re.search(
        r"certified \(a proven lower bound\) ([0-9.]+); estimated \(Monte Carlo, "
        r"\d+ samples\) ([0-9.]+) \[([0-9.]+), ([0-9.]+)\] 95 % CI",
        res.stdout,
    )
    assert found, res.stdout
    certified, est, low, high = map(float, found.groups())
    assert low <= est <= high and certified <= high


def test_synthesize_example_on_a_custom_scenario_file(tmp_path):
    toml = tmp_path / "my-3r.toml"
    toml.write_text(ej_gym.load_scenario("planar-3r").to_toml())
    res = example(
        "synthesize.py",
        "--scenario",
        str(toml),
        "--demonstrator",
        "witness",
        "--test",
        "--out",
        str(tmp_path),
    )
    assert "3 links" in res.stdout and "after 4 demonstrations" in res.stdout
    # it says the strategy it uses, the one its docstring describes
    assert "strategy 'boxes'" in res.stdout
    doc = (ROOT / "examples" / "synthesize.py").read_text().split('"""')[1]
    assert "uncovered box" in doc and "cell" not in doc
    frac = float(re.search(r"certified coverage \(lower bound\): ([0-9.]+)", res.stdout).group(1))
    assert 0.0 <= frac <= 1.0
    ctrl = CertifiedController.load(tmp_path / "controller.npz")
    assert ctrl.n_links == 3 and 1 <= len(ctrl) <= 4  # the demonstration budget is honoured


@pytest.mark.skipif(not has("ompl"), reason="OMPL (the planners extra) is not installed")
def test_synthesize_example_default_preset_with_a_planner():
    res = example("synthesize.py", "--test")
    assert "planar-2r" in res.stdout and "OMPL RRTConnect" in res.stdout


@pytest.mark.skipif(not has("stable_baselines3"), reason="SB3 (the rl extra) is not installed")
def test_train_ppo_example(tmp_path):
    res = example("train_ppo.py", "--test", "--out", str(tmp_path))
    assert (tmp_path / "model.zip").is_file()
    assert re.search(r"episode: \d+ steps, reached the Goal: (True|False)", res.stdout)


@pytest.mark.skipif(not has("ompl"), reason="OMPL (the planners extra) is not installed")
def test_compare_planners_example_prints_both_planners():
    res = example("compare_planners.py", "--test")
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| RRT")]
    assert [r.split("|")[1].strip() for r in rows] == ["RRT", "RRTConnect"]
    for r in rows:
        certified, total = map(int, r.split("|")[2].split("/"))
        assert total == 3 and 0 <= certified <= 3


def test_replay_controller_example_writes_frames(tmp_path):
    import matplotlib.image as mpimg

    res = example("replay_controller.py", "--test", "--out", str(tmp_path))
    assert "reached the Goal: True, collision: False" in res.stdout
    last = mpimg.imread(tmp_path / "last_frame.png")
    strip = mpimg.imread(tmp_path / "frames.png")
    assert last.shape[:2] == (160, 160) and strip.shape[:2] == (160, 6 * 160)
    assert np.ptp(last) > 0  # a drawing, not a blank frame
    # the frames differ: the arm moved
    assert not np.array_equal(strip[:, :160], strip[:, -160:])


# -- the waypoint file shipped for the docs ----------------------------------------------------


def test_shipped_waypoint_file_is_package_data():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = data["tool"]["setuptools"]["package-data"]["ej_gym"]
    rel = SHIPPED.relative_to(ROOT / "ej_gym").as_posix()
    assert any(fnmatch.fnmatch(rel, p) for p in patterns), (rel, patterns)


def test_shipped_waypoint_file_replays_to_a_valid_certificate():
    paper = ej_gym.load_scenario("paper-5r")
    rec = load_waypoint_file(SHIPPED, paper)  # the scenario's name and fingerprint match
    assert len(rec.demonstrations) == 1
    demo = rec.demonstrations[0]
    np.testing.assert_array_equal(demo.start, paper.init.center)
    teach = TeachDemonstrator(paper, SHIPPED)
    x0 = paper.rest_state(demo.start)
    out = teach.demonstrate(x0, np.random.default_rng(0))
    assert out is not None and teach.last_failure is None
    cert = certify_rollout(paper, out.x0, out.v, per_link=True)
    assert cert.valid
    # the recorded summary is informative only, but it must describe this very replay
    # (to 1e-6 relative: the last digits of a certificate differ between CPUs)
    assert abs(cert.delta - demo.certificate["delta"]) <= 1e-6 * max(1.0, cert.delta)


def assert_same_json(got, want, where="$"):
    """The same JSON document: the same keys, lists and strings, and the same numbers to 1e-3
    relative (the certificate summary's per-link radii come from an optimisation whose result
    moves by up to about 1e-4 between CPUs), except the design's fingerprint: a hash of the
    design's computed floats, whose last bits differ between CPUs."""
    assert type(got) is type(want) or (
        isinstance(got, int | float) and isinstance(want, int | float)
    ), where
    if isinstance(want, dict):
        assert got.keys() == want.keys(), where
        for key in want:
            if key != "design_fingerprint":
                assert_same_json(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (a, b) in enumerate(zip(got, want, strict=True)):
            assert_same_json(a, b, f"{where}[{i}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-3, abs=1e-12), where
    else:
        assert got == want, where


@pytest.mark.slow
def test_teach_witness_example_writes_the_shipped_file(tmp_path):
    """The shipped file is what the example (the teach tool's own writer) produces, numbers to
    1e-3 relative; if the scenario's fingerprint changes, regenerate it with
    ``python examples/teach_witness.py --ship``."""
    example("teach_witness.py", "--out", str(tmp_path))
    assert_same_json(json.loads((tmp_path / "waypoints.json").read_text()),
                     json.loads(SHIPPED.read_text()))  # fmt: skip
    assert json.loads(SHIPPED.read_text())["format"] == "ej-gym-teach-waypoints"


@pytest.mark.slow
def test_docs_commands_with_the_shipped_file(tmp_path):
    """The teach page's and README's commands: replay in the window (headless), verify the saved
    controller, synthesise from the recording."""
    pytest.importorskip("pygame")
    teach_out = tmp_path / "teach"
    res = run(
        "-m",
        "ej_gym.cli",
        "teach",
        "--replay",
        str(SHIPPED),
        "--max-frames",
        "2",
        "--screenshot",
        str(tmp_path / "shot.png"),
        "--out",
        str(teach_out),
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "shot.png").is_file() and (teach_out / "controller.npz").is_file()
    res = run("-m", "ej_gym.cli", "verify", str(teach_out / "controller.npz"), "--samples", "8")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "8/8 succeeded" in res.stdout
    synth_out = tmp_path / "synth"
    res = run(
        "-m",
        "ej_gym.cli",
        "synthesize",
        "--demonstrator",
        f"teach:{SHIPPED}",
        "--max-demos",
        "2",
        "--workers",
        "1",
        "--executor",
        "local",
        "--no-progress",
        "--out",
        str(synth_out),
    )
    # the target is not reached with 2 demonstrations: any status but a usage error or a crash
    assert res.returncode != 2 and "Traceback" not in res.stderr, res.stdout + res.stderr
    assert len(CertifiedController.load(synth_out / "controller.npz")) == 2


def test_the_teach_replay_runs_headless_by_itself(tmp_path):
    """The documented replay command without a display, and without SDL_VIDEODRIVER set: it
    falls back to SDL's dummy driver (no window was asked for); a plain ``ej-gym teach`` there
    is refused with what to give instead."""
    pytest.importorskip("pygame")
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}  # fmt: skip
    env.update(PYTHONPATH=str(ROOT), SDL_AUDIODRIVER="dummy", MPLBACKEND="Agg")

    def teach(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "ej_gym.cli", "teach", *args], cwd=tmp_path,
                              capture_output=True, text=True, timeout=600, env=env)  # fmt: skip

    res = teach("--replay", str(SHIPPED), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "running headless" in res.stdout and "replayed" in res.stdout
    assert (tmp_path / "out" / "controller.npz").is_file()
    res = teach("--out", str(tmp_path / "other"))
    assert res.returncode == 2 and "needs a display" in res.stderr and "--replay" in res.stderr
