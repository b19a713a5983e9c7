"""The demonstrator comparison (planners.compare, scripts/compare_planners.py, ej-gym compare):
measurements of one demonstration, the CSV state and resuming, the OMPL benchmark log and its
SQLite database, and the --test smoke mode end to end."""

from __future__ import annotations

import csv
import math
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ej_gym.cli import main as cli_main
from ej_gym.cli import make_demonstrator
from planners import compare as cmp

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


# -- demonstrator specs and settings ---------------------------------------------------------------


def test_parse_demonstrator_names():
    assert cmp.parse_demonstrator("rrtconnect") == cmp.DemonstratorSpec(
        "RRTConnect", "geometric", planner="RRTConnect"
    )
    assert cmp.parse_demonstrator(" BITSTAR ").planner == "BITstar"
    assert cmp.parse_demonstrator("Kinodynamic").kind == "kinodynamic"
    assert cmp.parse_demonstrator("witness").label == "witness"
    assert cmp.parse_demonstrator("sb3") == cmp.DemonstratorSpec("sb3", "sb3")
    assert cmp.parse_demonstrator("sb3:runs/ppo.zip").path == "runs/ppo.zip"
    with pytest.raises(ValueError, match=r"unknown 'nosuch'.*RRTConnect"):
        cmp.parse_demonstrator("nosuch")
    with pytest.raises(ValueError, match="policy path"):
        cmp.parse_demonstrator("sb3:")
    with pytest.raises(ValueError, match="empty"):
        cmp.parse_demonstrator("  ")


def test_config_canonicalises_and_validates():
    cfg = cmp.ComparisonConfig(demonstrators=("rrt", "RRT", "witness"), seeds=(3, 1))
    assert cfg.demonstrators == ("RRT", "witness")
    assert cfg.seeds == (3, 1) and cfg.synthesis
    assert not cmp.ComparisonConfig(synthesis_time=None, synthesis_demos=None).synthesis
    for kwargs, field in (
        ({"samples": 0}, "samples"),
        ({"seeds": (1, 1)}, "seeds"),
        ({"seeds": (-1,)}, "seeds"),
        ({"plan_time": 0.0}, "plan_time"),
        ({"kinodynamic_time": math.inf}, "kinodynamic_time"),
        ({"synthesis_demos": 0}, "synthesis_demos"),
        ({"synthesis_seeds": 2}, "synthesis_seeds"),
        ({"executor": "threads"}, "executor"),
        ({"demonstrators": ()}, "demonstrators"),
    ):
        with pytest.raises(ValueError, match=f"ComparisonConfig.{field}"):
            cmp.ComparisonConfig(**kwargs)


def test_init_samples_are_shared_and_stable(planar2r):
    p1, x1 = cmp.init_sample(planar2r, 0, 5)
    p2, x2 = cmp.init_sample(planar2r, 0, 5)
    p3, _ = cmp.init_sample(planar2r, 1, 5)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(x1, x2)
    assert not np.array_equal(p1, p3)
    assert planar2r.init.contains(p1)


# -- one demonstration -----------------------------------------------------------------------------


class _NoDemonstration:
    last_failure = None
    last_stats = {"planning_time": 0.25}

    def demonstrate(self, x0, rng):
        self.last_failure = "no path\nwithin the limit"
        return None


class _Crashes:
    last_failure = None

    def demonstrate(self, x0, rng):
        raise RuntimeError("boom")


def test_measure_witness_demonstration(planar2r):
    sc = planar2r
    demonstrator = make_demonstrator("witness", sc)[0]
    r = cmp.measure_demonstration(sc, demonstrator, "witness", 0, 0)
    assert r.key == ("witness", 0, 0)
    assert r.demonstrated and r.certified and r.failure is None and r.failure_stage is None
    assert r.delta > 0 and len(r.deltas) == sc.n_links
    assert 0.0 < r.box_fraction <= 1.0 and 0.0 <= r.ball_certified_fraction <= 1.0
    assert r.path_length > 0 and 0 < r.duration <= sc.t_max and r.goal_time <= r.arrival_time
    assert r.peak_action <= 1.0 + 1e-12
    # peak torque: at least the torque at every period start, recomputed here by hand
    from ej_gym.certificates.rollout import certify_rollout

    x0 = cmp.init_sample(sc, 0, 0)[1]
    demo = demonstrator.demonstrate(x0, np.random.default_rng([0, 0, 1]))
    cert = certify_rollout(sc, demo.x0, demo.v)
    xi = cert.nominal_xi[:: cert.samples_per_period][:-1]
    u = sc.dynamics.linearizing_torque(
        sc.dynamics.state_from_xi(xi), sc.design.feedback(xi, demo.v)
    )
    assert np.max(np.abs(u)) <= r.peak_torque <= 1.05 * np.max(np.abs(u))
    # the per-link box: its half-widths deltas / sqrt(P_11), intersected with Init
    half = np.array(r.deltas) / np.sqrt(sc.design.overshoot_factor)
    q0 = np.array(r.q0)
    lo = np.maximum(sc.init.q_low, q0 - half)
    hi = np.minimum(sc.init.q_high, q0 + half)
    expect = np.prod((hi - lo) / (sc.init.q_high - sc.init.q_low))
    assert r.box_fraction == pytest.approx(expect, rel=1e-12)
    # the Init-slice box: the certificate's box about the Init point, intersected with Init
    full = certify_rollout(sc, demo.x0, demo.v, per_link=True)
    lo = np.maximum(sc.init.q_low, q0 - full.box)
    hi = np.minimum(sc.init.q_high, q0 + full.box)
    expect = np.prod((hi - lo) / (sc.init.q_high - sc.init.q_low))
    assert 0 < r.init_box_fraction == pytest.approx(expect, rel=1e-9)


def test_measure_the_kinodynamic_row(planar2r):
    """The kinodynamic demonstrator (exact steering) is measured like the others."""
    from ej_gym.demonstrators import make

    dem = make("kinodynamic", planar2r, time_limit=3.0)
    r = cmp.measure_demonstration(planar2r, dem, "kinodynamic", 0, 1)
    assert r.certified, r.failure
    assert 0 < r.planning_time <= 3.0 + 0.2 and r.planner_duration is not None
    assert 0 < r.init_box_fraction <= 1 and 0 < r.box_fraction <= 1
    assert r.duration <= planar2r.t_max


def test_measure_failures_are_results(planar2r):
    r = cmp.measure_demonstration(planar2r, _NoDemonstration(), "none", 2, 3)
    assert not r.demonstrated and not r.certified
    assert r.failure_stage == "demonstrate" and r.failure == "no path within the limit"
    assert r.planning_time == 0.25 and r.delta is None
    r = cmp.measure_demonstration(planar2r, _Crashes(), "crash", 0, 0)
    assert r.failure == "raised RuntimeError: boom"
    # a row round-trips through the CSV formatting
    assert cmp.RunResult.from_row(r.to_row()) == r


# -- CSV state -------------------------------------------------------------------------------------


def test_table_cuts_a_partial_line_and_rejects_other_layouts(tmp_path):
    path = tmp_path / "t.csv"
    fields = ("demonstrator", "seed", "failure")
    cmp.append_table(path, fields, [{"demonstrator": "RRT", "seed": 0, "failure": 'a, "b"'}])
    cmp.append_table(path, fields, [{"demonstrator": "PRM", "seed": 1, "failure": None}])
    with path.open("ab") as fh:
        fh.write(b"KPIECE1,2,half a li")
    rows, cut = cmp.load_table(path, fields)
    assert cut and [r["demonstrator"] for r in rows] == ["RRT", "PRM"]
    assert rows[0]["failure"] == 'a, "b"' and rows[1]["failure"] == ""
    assert path.read_bytes().endswith(b"\n")
    assert cmp.load_table(path, fields) == (rows, False)
    with pytest.raises(ValueError, match="columns"):
        cmp.load_table(path, ("demonstrator", "seed"))
    path.write_text("demonstrator,seed,failure\nRRT,0\n")
    with pytest.raises(ValueError, match="line 2 has 2 fields"):
        cmp.load_table(path, fields)


def test_median_iqr():
    assert cmp.median_iqr([5.0, 1.0, None, 3.0, 2.0, 4.0, math.nan]) == "3 [2, 4]"
    assert cmp.median_iqr([]) == "-"


# -- the OMPL benchmark log and database -----------------------------------------------------------


@pytest.mark.requires("ompl")
def test_benchmark_log_makes_the_database(tmp_path):
    props = [("time", "REAL"), ("solved", "BOOLEAN"), ("outcome", "ENUM"), ("delta", "REAL"),
             ("per link box fraction", "REAL")]  # fmt: skip
    planners = [
        {"name": "RRT", "settings": {"kind": "geometric"}, "properties": props,
         "runs": [[0.5, True, 0, 0.2, 0.01], [1.0, False, 1, None, math.nan]]},
        {"name": "witness", "settings": {}, "properties": props,
         "runs": [[0.1, True, 0, 0.05, 1e-4]],
         "progress": {"properties": [("time", "REAL"), ("certified coverage", "REAL")],
                      "runs": [[[0.1, 0.3], [0.2, 0.5]]]}},
    ]  # fmt: skip
    text = cmp.benchmark_log_text(
        "planar 2r test", planners, setup="a setup\nof two lines", time_limit=2.0,
        total_time=1.6, enums={"outcome": ("certified", "no demonstration")},
        experiment_properties={"samples": ("INTEGER", 2)}, version="2.0.1",
    )  # fmt: skip
    log = tmp_path / "x.log"
    log.write_text(text)
    db = cmp.build_benchmark_database([log], tmp_path / "x.db")
    con = sqlite3.connect(db)
    cols = {r[1] for r in con.execute("PRAGMA table_info(runs)")}
    assert {"time", "solved", "delta", "per_link_box_fraction", "outcome"} <= cols
    experiments = con.execute("SELECT name, timelimit, samples FROM experiments").fetchall()
    assert experiments == [("planar_2r_test", 2.0, 2)]
    rows = con.execute(
        "SELECT p.name, r.time, r.solved, r.delta, r.per_link_box_fraction FROM runs r "
        "JOIN plannerConfigs p ON p.id = r.plannerid ORDER BY r.id"
    ).fetchall()
    assert rows == [("RRT", 0.5, 1, 0.2, 0.01), ("RRT", 1.0, 0, None, None),
                    ("witness", 0.1, 1, 0.05, 1e-4)]  # fmt: skip
    assert con.execute("SELECT time, certified_coverage FROM progress").fetchall() == [
        (0.1, 0.3), (0.2, 0.5)
    ]  # fmt: skip
    assert con.execute("SELECT description FROM enums WHERE value = 1").fetchone() == (
        "no demonstration",
    )
    with pytest.raises(ValueError, match="2 values for 5 properties"):
        cmp.benchmark_log_text(
            "x", [{"name": "a", "properties": props, "runs": [[1.0, True]]}], setup="",
            time_limit=1.0, total_time=1.0,
        )  # fmt: skip
    with pytest.raises(ValueError, match="property name"):
        cmp.benchmark_log_text(
            "x", [{"name": "a", "properties": [("a;b", "REAL")], "runs": []}], setup="",
            time_limit=1.0, total_time=1.0,
        )  # fmt: skip


# -- the smoke mode end to end, and resuming -------------------------------------------------------


def _keys(out: Path) -> list[tuple[str, str, str]]:
    with (out / "runs.csv").open(newline="") as fh:
        return [(r["demonstrator"], r["seed"], r["sample"]) for r in csv.DictReader(fh)]


@pytest.mark.requires("ompl")
def test_test_mode_outputs_and_resume(tmp_path, capsys):
    out = tmp_path / "cmp"
    res = subprocess.run(
        [sys.executable, "scripts/compare_planners.py", "--test", "--no-progress", "--out",
         str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "4 new run(s), 0 resumed" in res.stdout
    keys = _keys(out)
    assert sorted(keys) == sorted((d, "0", str(k)) for d in ("RRT", "RRTConnect") for k in range(2))
    runs = [cmp.RunResult.from_row(r) for r in cmp.load_table(out / "runs.csv", cmp.RUN_FIELDS)[0]]
    assert all(r.certified and r.delta > 0 and r.peak_torque > 0 for r in runs)
    syn = [
        cmp.SynthesisResult.from_row(r)
        for r in cmp.load_table(out / "synthesis.csv", cmp.SYNTHESIS_FIELDS)[0]
    ]
    assert [s.demonstrator for s in syn] == ["RRT", "RRTConnect"]
    curves = cmp.load_table(out / "synthesis_curves.csv", cmp.CURVE_FIELDS)[0]
    assert len(curves) == sum(s.n_demonstrations for s in syn)
    for s in syn:
        assert 1 <= s.n_demonstrations <= 60 and s.stop_reason in ("target", "max_demonstrations",
                                                                   "time_limit")  # fmt: skip
        cov = [
            float(c["certified_fraction"]) for c in curves if c["demonstrator"] == s.demonstrator
        ]
        assert len(cov) == s.n_demonstrations and cov[-1] == pytest.approx(s.certified_fraction)
        for level, demos, wall in ((0.9, s.demos_to_90, s.time_to_90),
                                   (0.99, s.demos_to_99, s.time_to_99)):  # fmt: skip
            first = next((k + 1 for k, c in enumerate(cov) if c >= level), None)
            assert demos == first and (wall is None) == (first is None)
        assert (s.demos_to_99 is not None) == (s.stop_reason == "target")
    summary = (out / "summary.md").read_text()
    assert "python scripts/compare_planners.py --test" in summary
    for label in ("RRT", "RRTConnect"):
        row = next(ln for ln in summary.splitlines() if ln.startswith(f"| {label} | 2 |"))
        assert "2 (100%)" in row and " [" in row  # medians with interquartile ranges
        syn_row = next(ln for ln in summary.splitlines() if ln.startswith(f"| {label} | 0 | "))
        s = next(s for s in syn if s.demonstrator == label)
        assert f"| {s.n_demonstrations} | {s.n_successes} |" in syn_row
        assert ("not reached" in syn_row) == (s.demos_to_99 is None)
    for name in ("coverage_vs_demonstrations", "coverage_vs_time", "delta_distributions"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG
    con = sqlite3.connect(out / "benchmark.db")
    counts = dict(con.execute(
        "SELECT e.name, COUNT(*) FROM runs r JOIN experiments e ON e.id = r.experimentid "
        "GROUP BY e.name"
    ).fetchall())  # fmt: skip
    assert counts == {"planar-2r-demonstrations": 4, "planar-2r-synthesis": 2}
    cols = {r[1] for r in con.execute("PRAGMA table_info(runs)")}
    assert {"delta", "delta_link_1", "delta_link_2", "per_link_box_fraction",
            "ball_certified_fraction", "certified_coverage", "peak_torque"} <= cols  # fmt: skip
    deltas = sorted(d for (d,) in con.execute("SELECT delta FROM runs WHERE delta IS NOT NULL"))
    assert deltas == pytest.approx(sorted(r.delta for r in runs))
    (n_progress,) = con.execute("SELECT COUNT(*) FROM progress").fetchone()
    assert n_progress == len(curves)
    con.close()

    # rerun through `ej-gym compare` (in-process): nothing new, no duplicates
    capsys.readouterr()
    assert cli_main(["compare", "--test", "--no-progress", "--out", str(out)]) == 0
    assert "0 new run(s), 4 resumed" in capsys.readouterr().out
    assert sorted(_keys(out)) == sorted(keys)
    assert len(cmp.load_table(out / "synthesis.csv", cmp.SYNTHESIS_FIELDS)[0]) == 2

    # an interrupt mid-line: the partial row is dropped and run again
    data = (out / "runs.csv").read_bytes()
    (out / "runs.csv").write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 9])
    assert cmp.main(["--test", "--no-progress", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "1 new run(s), 3 resumed" in text and "partial trailing line" in text
    assert sorted(_keys(out)) == sorted(keys)

    # other settings in the same folder are refused, naming the setting
    assert cmp.main(["--test", "--plan-time", "2", "--out", str(out)]) == 2
    assert "plan_time = 1.0" in capsys.readouterr().err


@pytest.mark.requires("ompl")
def test_process_pool_gives_the_local_measurements(tmp_path):
    """The runs are pure functions of (demonstrator, seed, sample): a process pool of 2 gives
    the in-process results (timings aside)."""
    base = {"scenario": "planar-2r", "demonstrators": ("witness", "RRT"), "samples": 1,
            "synthesis_time": None, "synthesis_demos": None, "progress": False}  # fmt: skip
    local = cmp.run_comparison(cmp.ComparisonConfig(**base), tmp_path / "local")
    pool = cmp.run_comparison(
        cmp.ComparisonConfig(**base, executor="process", workers=2), tmp_path / "pool"
    )
    assert pool.new_runs == local.new_runs == 2 and not pool.synthesis

    def fixed(r):
        return (r.key, r.q0, r.certified, r.delta, r.deltas, r.path_length, r.peak_torque)

    assert sorted(map(fixed, pool.runs)) == sorted(map(fixed, local.runs))


@pytest.mark.requires("ompl")
def test_cli_forwards_to_the_comparison(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["compare", "--help"])
    assert exc.value.code == 0
    assert "usage: ej-gym compare" in capsys.readouterr().out
    out = tmp_path / "never"
    assert cli_main(["compare", "--test", "--demonstrators", "rrt,nosuch", "--out", str(out)]) == 2
    assert "unknown 'nosuch'" in capsys.readouterr().err
    assert cli_main(["compare", "--test", "--seeds", "0,x", "--out", str(out)]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert not out.exists()  # bad input writes nothing
