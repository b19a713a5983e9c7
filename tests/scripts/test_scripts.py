"""Every script and CLI entry point runs end to end (as a subprocess, like a user would)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )


def test_bench_smoke():
    res = run("scripts/bench.py", "--test")
    assert res.returncode == 0, res.stderr
    assert "plant RK4 step" in res.stdout and "pin crba+rnea" in res.stdout


def test_demo_prints_linearization_error():
    res = run("-m", "ej_gym.cli", "demo", "--horizon", "1.0", "--duration", "0.8")
    assert res.returncode == 0, res.stderr
    assert "linearization error" in res.stdout
    # the tight reference integrator follows the linear chain closely
    line = next(ln for ln in res.stdout.splitlines() if "reference DOP853" in ln)
    assert float(line.split(":")[1]) < 1e-6


def test_demo_bad_argument_is_a_clean_error():
    res = run("-m", "ej_gym.cli", "demo", "--arm", "no-such-arm")
    assert res.returncode == 2
    assert "unknown preset" in res.stderr


def test_tightness_smoke(tmp_path):
    res = run("scripts/tightness.py", "--test", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    row = next(ln for ln in res.stdout.splitlines() if ln.startswith("| planar-2r"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # soundness along the corners: no box fails below its certified scale
    assert 0.0 < float(cells[2].split()[0]) <= 1.0
    assert 0.0 < float(cells[4].split()[0]) <= 1.0
    assert "Made by" in (tmp_path / "tightness.md").read_text()


def test_synthesis_table_smoke(tmp_path):
    res = run("scripts/synthesis_table.py", "--test", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| planar-2r")]
    assert len(rows) == 2
    import json

    runs = json.loads((tmp_path / "synthesis_runs.json").read_text())
    assert {r["certificate"] for r in runs} == {"per-link", "single ball"}
    assert {r["design"] for r in runs} == {"SDP", "LQR"}
    for r in runs:
        assert 0.0 <= r["certified"] <= r["estimated"] + 0.05  # a lower bound, roughly below
        assert r["demonstrations"] >= r["certified_balls"] >= 1
    assert (tmp_path / "synthesis_coverage.png").stat().st_size > 10_000


def test_long_runs_smoke(tmp_path):
    """The long-run table script runs the CLI and tabulates its records (4 demonstrations)."""
    res = run(
        "scripts/long_runs.py", "--test", "--only", "planar-10r", "--out", str(tmp_path),
        "--runs", str(tmp_path / "runs"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "runs" / "planar-10r" / "controller.npz").is_file()  # kept with --runs
    text = (tmp_path / "long_runs.md").read_text()
    assert text.startswith("| scenario | 25 % |") and "| planar-10r (300 s) |" in text
    assert "(4 demonstrations)" in text
    assert (tmp_path / "planar-10r-summary.md").read_text().startswith("# ej-gym synthesize")


def test_long_runs_level_cells_count_the_final_recounts():
    """A level that only the final recounts reached is reported at their end, marked so; the
    others as the records reached them."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("long_runs", ROOT / "scripts/long_runs.py")
    assert spec is not None and spec.loader is not None
    long_runs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(long_runs)
    records = [
        {"index": i, "certified_fraction": f, "elapsed": 10.0 * (i + 1)}
        for i, f in enumerate((0.5, 0.9, 0.97))
    ]
    levels = (0.5, 0.95, 0.98, 0.99)
    assert long_runs.level_cells(records, levels) == ["1, 10.0 s", "3, 30.0 s", "not reached", "-"]
    recounts = {"certified_after": 0.985, "elapsed": 36.5}
    assert long_runs.level_cells(records, levels, recounts) == [
        "1, 10.0 s", "3, 30.0 s", "3, 36.5 s (final recounts)", "not reached",
    ]  # fmt: skip


def test_coverage_replay_reproduces_the_runs_fraction(tmp_path):
    """Replaying a run's balls with the default settings gives the run's certified fraction,
    exactly (the same balls in the same order); bad arguments are clean errors."""
    out = tmp_path / "run"
    res = run(
        "-m", "ej_gym.cli", "synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
        "--max-demos", "4", "--workers", "1", "--out", str(out), "--no-progress",
    )  # fmt: skip
    assert res.returncode == 3, res.stderr  # 3: the target was not reached
    import json

    report = json.loads((out / "report.json").read_text())
    res = run(
        "scripts/coverage_replay.py", str(out / "controller.npz"), "--every", "2", "--no-progress"
    )
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [int(r.split("|")[1]) for r in rows] == [2, 4]
    assert float(rows[-1].split("|")[2]) == round(report["certified_fraction"], 4)
    # grouped by the run's rounds, all of them, then the final recounts (none due here)
    res = run(
        "scripts/coverage_replay.py", str(out / "controller.npz"), "--report",
        str(out / "report.json"), "--recount", "5", "--gap", "300", "--no-progress",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert float(rows[0].split("|")[2]) == round(report["certified_fraction"], 4)
    assert "| final recounts, s | certified | deeper counts | recounts |" in res.stdout
    assert "0 deeper counts (3000 nodes" in res.stdout and "then 0 recounts" in res.stdout
    assert "every box due recounted" in res.stdout
    # the gap account: one row per part and the total, whose proven share is the fraction
    gap = [ln for ln in res.stdout.splitlines() if ln.startswith("| Init |")]
    assert "| part | boxes | volume | proven |" in res.stdout and len(gap) == 1
    assert float(gap[0].split("|")[4]) == round(report["certified_fraction"], 4)
    # --until 0: the first round alone (one worker: one ball)
    res = run(
        "scripts/coverage_replay.py", str(out / "controller.npz"), "--report",
        str(out / "report.json"), "--until", "0", "--every", "1", "--no-progress",
    )  # fmt: skip
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert res.returncode == 0 and [int(r.split("|")[1]) for r in rows] == [1]
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--gap", "-1")
    assert res.returncode == 2 and "--gap" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--final-nodes", "-1")
    assert res.returncode == 2 and "--final-nodes" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--final-share", "1")
    assert res.returncode == 2 and "--final-share" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--until", "3")
    assert res.returncode == 2 and "--until needs --report" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--report", str(tmp_path))
    assert res.returncode == 2 and "--report" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--deep-new-share", "2")
    assert res.returncode == 2 and "deep_new_share" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--deep-work-per-add", "0")
    assert res.returncode == 2 and "deep_work_per_add" in res.stderr
    res = run("scripts/coverage_replay.py", str(out / "controller.npz"), "--deep-threads", "0")
    assert res.returncode == 2 and "deep_threads" in res.stderr
    res = run("scripts/coverage_replay.py", str(tmp_path / "missing.npz"))
    assert res.returncode == 2 and "controller" in res.stderr


def test_link_scaling_smoke_and_its_table(tmp_path):
    """The link-scaling script runs the CLI per preset, tabulates the first record reaching each
    level, and writes its measures and figure."""
    import json

    from tests.scripts.scripts_helper import load_script

    res = run(
        "scripts/link_scaling.py", "--test", "--only", "planar-2r", "--only", "planar-10r",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "link_scaling.md").read_text()
    assert text.startswith("| scenario | N | time limit | 90 %: demos, s | 99 %: demos, s |")
    assert "| planar-2r | 2 | 120 s |" in text and "| planar-10r | 10 | 300 s |" in text
    measures = json.loads((tmp_path / "link_scaling.json").read_text())
    assert measures["test"] is True and [r["demos"] for r in measures["runs"]] == [4, 4]
    assert (tmp_path / "link_scaling.png").stat().st_size > 0
    scaling = load_script("link_scaling")
    records = [{"index": i, "certified_fraction": f, "elapsed": 2.0 * (i + 1)}
               for i, f in enumerate((0.5, 0.95, 0.991))]  # fmt: skip
    assert scaling.first_reach(records, 0.9) == (2, 4.0)
    assert scaling.first_reach(records, 0.99) == (3, 6.0)
    assert scaling.first_reach(records, 0.999) is None
