"""``ej-gym synthesize`` and ``ej-gym verify`` end to end (subprocesses), and their helpers."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.cli import main, make_demonstrator, witness_waypoints
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.task.scenario import load_scenario

PNG = b"\x89PNG\r\n\x1a\n"
FILES = (
    "controller.npz",
    "report.json",
    "summary.md",
    "nominal_trajectories.png",
    "coverage.png",
    "rollout.gif",
)


def ej_gym(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "ej_gym.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


@pytest.fixture(scope="module")
def synthesized(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "run"
    proc = ej_gym(
        "synthesize", "--scenario", "planar-2r", "--demonstrator", "witness", "--max-demos", "6",
        "--workers", "2", "--executor", "process", "--seed", "1", "--out", str(out),
        "--no-progress",
    )  # fmt: skip
    # 6 demonstrations do not reach the target: a distinct exit status, not 0 and not 2
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "target 0.99 NOT reached" in proc.stdout
    return out, proc


def test_synthesize_writes_every_file(synthesized):
    out, proc = synthesized
    assert "demonstrator: witness path" in proc.stdout
    assert "certified coverage (lower bound)" in proc.stdout
    assert "estimated coverage (Monte Carlo" in proc.stdout
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in ("nominal_trajectories.png", "coverage.png"):
        assert (out / name).read_bytes()[:8] == PNG, name
    assert (out / "rollout.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image

    with Image.open(out / "rollout.gif") as im:
        assert min(im.size) >= 480 and im.n_frames == 60
    rep = json.loads((out / "report.json").read_text())
    keys = ("settings", "records", "stop_reason", "certified_fraction", "estimated", "wall_time",
            "stage_times", "n_demonstrations", "n_successes", "files")  # fmt: skip
    for key in keys:
        assert key in rep, key
    assert rep["n_demonstrations"] == 6 and rep["stop_reason"] == "max_demonstrations"
    assert rep["settings"]["executor"] == "process" and rep["settings"]["workers"] == 2
    assert len(rep["records"]) == 6
    ctrl = CertifiedController.load(out / "controller.npz", load_scenario("planar-2r"))
    assert len(ctrl) == rep["n_successes"] > 0
    summary = (out / "summary.md").read_text()
    assert "| certified coverage (lower bound) |" in summary
    assert "| demonstrations | 6 |" in summary and "## Time per stage" in summary
    assert "| reused paths | off |" in summary and "| final recounts | off |" in summary


def test_verify_succeeds_on_the_synthesized_controller(synthesized):
    out, _ = synthesized
    proc = ej_gym(
        "verify", str(out / "controller.npz"), "--samples", "30", "--box-samples", "20", "--json"
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # --json: the report lines on stderr, stdout (the whole process's) one JSON object
    assert "30/30 succeeded" in proc.stderr
    assert "box corners and faces (plant mode): 20/20 states of" in proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["command"] == "verify" and summary["n_succeeded"] == 30 == summary["n_samples"]
    assert summary["box_states"] == 20 and summary["box_failures"] == []


def test_verify_rejects_a_corrupted_controller(synthesized, tmp_path):
    out, _ = synthesized
    data = bytearray((out / "controller.npz").read_bytes())
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(data[: len(data) // 2]))  # truncated
    proc = ej_gym("verify", str(bad))
    assert proc.returncode != 0
    assert "cannot load the controller" in proc.stderr and str(bad) in proc.stderr
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a controller at all")
    assert main(["verify", str(garbage)]) == 2
    assert main(["verify", str(tmp_path / "missing.npz")]) == 2


def test_unknown_demonstrator_and_bad_waypoints(tmp_path, capsys):
    assert main(["synthesize", "--scenario", "planar-2r", "--demonstrator", "oracle",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert "unknown demonstrator 'oracle'" in capsys.readouterr().err
    sc = load_scenario("planar-2r")
    with pytest.raises(ValueError, match="no such file"):
        make_demonstrator(f"waypoints:{tmp_path / 'none.npy'}", sc)
    np.save(tmp_path / "wp.npy", witness_waypoints(sc))
    dem, text = make_demonstrator(f"waypoints:{tmp_path / 'wp.npy'}", sc)
    assert isinstance(dem, WaypointDemonstrator) and "wp.npy" in text
    np.savetxt(tmp_path / "wp.csv", witness_waypoints(sc), delimiter=",")
    dem, _ = make_demonstrator(f"waypoints:{tmp_path / 'wp.csv'}", sc)
    np.testing.assert_allclose(dem.waypoints, witness_waypoints(sc))


def test_default_demonstrator_falls_back_to_the_witness(monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "planners.ompl_geometric", None)  # as if OMPL were missing
    with caplog.at_level("INFO", logger="ej_gym.cli"):  # the CLI's report line, whatever the order
        dem, text = make_demonstrator(None, load_scenario("planar-2r"))
    assert isinstance(dem, WaypointDemonstrator) and text.startswith("witness path")
    assert "using the witness path demonstrator" in caplog.text
    with pytest.raises(ValueError, match="needs the planners package"):
        make_demonstrator("rrt", load_scenario("planar-2r"))


def test_ej_gym_does_not_import_planners():
    code = (
        "import sys, ej_gym, ej_gym.cli, ej_gym.synthesis, ej_gym.synthesis.executors, "
        "ej_gym.plotting.animation; "
        "bad = [m for m in sys.modules if m == 'planners' or m.startswith('planners.')]; "
        "assert not bad, bad; assert 'ray' not in sys.modules"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_synthesize_under_torque_limits_and_model_error_makes_robust_balls(tmp_path):
    out = tmp_path / "robust"
    proc = ej_gym(
        "synthesize", "--scenario", "planar-2r", "--demonstrator", "witness", "--max-demos", "2",
        "--workers", "1", "--executor", "local", "--torque-limits", "400,200",
        "--uncertainty", "stiffness=1e-6", "--out", str(out), "--no-progress",
    )  # fmt: skip
    assert proc.returncode == 3, proc.stdout + proc.stderr
    claim = "robust box (every plant within 1e-06 relative error; torque within 200, 400 N m)"
    assert f"certificate: {claim}" in proc.stdout
    assert f"| certificate | {claim} |" in (out / "summary.md").read_text()
    ctrl = CertifiedController.load(out / "controller.npz")
    assert len(ctrl) >= 1
    for ball in ctrl.balls:
        assert [s.kind for s in ball.sets] == ["robust-box"]
        assumptions = ball.sets[0].assumptions()
        assert assumptions["torque_limits"] == [400.0, 200.0]
        assert assumptions["uncertainty"]["stiffness"] == [1e-6, 1e-6]
        assert set(assumptions["uncertainty"]) == {"stiffness"}


def test_a_run_whose_limits_refuse_every_demonstration_says_which_link_binds(tmp_path):
    out = tmp_path / "tight"
    proc = ej_gym(
        "synthesize", "--scenario", "paper-5r", "--demonstrator", "witness", "--max-demos", "1",
        "--workers", "1", "--executor", "local", "--torque-limits", "1", "--out", str(out),
        "--no-progress",
    )  # fmt: skip
    assert proc.returncode == 3, proc.stdout + proc.stderr
    line = "nothing certified; most often: the torque limit of link 1 binds on the nominal itself"
    assert line in proc.stdout and "above the limit 1 N m (by " in proc.stdout
    summary = (out / "summary.md").read_text()
    assert "| most frequent failure | the torque limit of link 1 binds" in summary
