"""``scripts/bench_scaleout.py``: its measures of a report against hand-computed values, and its
``--test`` mode end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.scripts.scripts_helper import ROOT, load_script

bench = load_script("bench_scaleout")


def _report(workers, elapsed_by_round, busy, first_round, executor_wait):
    records = [
        {"round": k, "elapsed": t} for k, times in enumerate(elapsed_by_round) for t in times
    ]
    return {
        "records": records,
        "settings": {"workers": workers},
        "schedule": {"first_round": first_round, "warm_up_seconds": 0.5, "ahead_rounds": 3},
        "stage_times": {
            "demonstrate": busy,
            "certify": 0.0,
            "refine": 0.0,
            "executor": executor_wait,
        },
        "certified_fraction": 0.5,
        "wall_time": 20.0,
    }


def test_the_measures_of_a_report():
    # 2 workers; 4 demonstrations after the first round's two, between t = 2 and t = 6 s; jobs
    # 8 s in all; the first round handed over at t = 1 s: W = 5 s, B/n = 4 s, serial 1 s
    rep = _report(2, [[1.5, 2.0], [3.0, 4.0], [5.0, 6.0]], 8.0, 1.0, 4.0)
    m = bench.measure(rep)
    assert m["demos"] == 6 and m["wall"] == pytest.approx(5.0)
    assert m["dps"] == pytest.approx(4 / 4.0)
    assert m["busy"] == pytest.approx(8.0 / (2 * 5.0))
    assert m["serial"] == pytest.approx(1.0 / (1.0 + 8.0))
    assert m["parent"] == pytest.approx(1.0 / 5.0) and m["ahead"] == 3
    assert bench.amdahl(0.0, 16) == pytest.approx(16.0)
    assert bench.amdahl(0.05, 16) == pytest.approx(1.0 / (0.05 + 0.95 / 16))
    assert bench.amdahl(1.0, 64) == pytest.approx(1.0)


def test_the_two_versus_one_fit():
    base = bench.measure(_report(1, [[1.0], [2.0]], 1.0, 0.5, 1.0))
    one = {**base, "scenario": "a", "executor": "process", "lookahead": 1, "workers": 1,
           "dps": 2.0, "serial": 0.1}  # fmt: skip
    two = {**one, "workers": 2, "dps": 3.0}
    bench.fits([one, two])
    assert one["ratio"] is None and one["s16"] is None
    assert two["ratio"] == pytest.approx(1.5)
    s = 2.0 / 1.5 - 1.0  # T(2) / T(1) = s + (1 - s) / 2
    assert two["serial_fit"] == pytest.approx(s)
    assert two["s16_fit"] == pytest.approx(1.0 / (s + (1 - s) / 16))
    assert two["s64"] == pytest.approx(bench.amdahl(0.1, 64))
    text = bench.table([one, two])
    assert "| 1.50x |" in text and text.count("\n") == 4


@pytest.mark.slow
def test_bench_scaleout_test_mode_prints_its_table(tmp_path):
    res = subprocess.run(
        [sys.executable, "scripts/bench_scaleout.py", "--test", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| planar-2r |")]
    assert len(rows) == 4  # 1 and 2 workers, lookahead 1 and 0
    assert (tmp_path / "scaleout.md").read_text() in res.stdout
    runs = json.loads((tmp_path / "scaleout.json").read_text())
    assert {(r["workers"], r["lookahead"]) for r in runs} == {(1, 1), (2, 1), (1, 0), (2, 0)}
    assert all(r["demos"] == 6 and r["dps"] > 0 and 0 <= r["serial"] <= 1 for r in runs)


def test_merge_keeps_the_runs_not_redone_and_orders_them():
    def row(sc, ex, w, la, dps):
        return {"scenario": sc, "executor": ex, "workers": w, "lookahead": la, "dps": dps}

    old = [row("planar-20r", "process", 1, 1, 5.0), row("planar-20r", "process", 2, 1, 7.0),
           row("planar-20r", "process", 1, 0, 4.0)]  # fmt: skip
    new = [row("planar-20r", "process", 2, 1, 7.5), row("planar-10r", "ray", 1, 1, 9.0)]
    merged = bench.merge_rows(old, new)
    assert [
        (r["scenario"], r["executor"], r["workers"], r["lookahead"], r["dps"]) for r in merged
    ] == [
        ("planar-10r", "ray", 1, 1, 9.0),
        ("planar-20r", "process", 1, 1, 5.0),
        ("planar-20r", "process", 2, 1, 7.5),
        ("planar-20r", "process", 1, 0, 4.0),
    ]
