"""``scripts/agents_table.py``: the box share of Init against a Monte Carlo reference, and the
script end to end (the witness demonstrator, no OMPL or SB3 needed)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.coverage import make_coverage
from ej_gym.demonstrators.registry import make
from ej_gym.task.scenario import load_scenario
from tests.scripts.scripts_helper import ROOT, load_script


def _in_box(ball, xi):
    """Whether ``xi`` lies in the ball's Init-slice box set."""
    from ej_gym.certificates.sets import InitSliceBox

    return ball.first(InitSliceBox).contains_xi(xi, ball.xi0, None)


def _script():
    return load_script("agents_table")


def test_box_share_matches_a_monte_carlo_of_the_box():
    """The share of Init in a real certificate's box (a witness demonstration from an Init
    corner-ish start, so the box is clipped by Init's faces) equals the fraction of uniform Init
    samples inside the box (its ``InitSliceBox`` set), within 5 standard errors."""
    table = _script()
    sc = load_scenario("paper-5r")
    init = sc.init
    q0 = init.q_low + 0.3 * (init.q_high - init.q_low)
    x0 = sc.initial_state(q0)
    demo = make("witness", sc).demonstrate(x0, np.random.default_rng(0))
    assert demo is not None
    cert = certify_rollout(sc, demo.x0, demo.v, trajectory=demo.trajectory)
    ball = cert.ball()
    cov = make_coverage("boxes", sc)
    share = table.box_share(ball, cov.low, cov.high)
    n = sc.n_links
    rng = np.random.default_rng(1)
    m = 400_000
    xi = np.zeros((m, 4 * n))
    xi[:, :n] = rng.uniform(init.q_low, init.q_high, (m, n))
    inside = _in_box(ball, xi)
    p = float(np.mean(inside))
    assert p > 0.001  # the test means something
    assert share == pytest.approx(p, abs=5 * np.sqrt(p * (1 - p) / m) + 1e-6)
    # the box alone is part of what the coverage credits for this ball
    cov.add(ball)
    assert cov.certified_fraction() >= share * (1 - 1e-6)


def test_box_share_is_zero_without_a_box_and_clips_to_init():
    table = _script()
    sc = load_scenario("planar-2r")
    cov = make_coverage("boxes", sc)
    low, high = cov.low, cov.high

    class Ball:
        def __init__(self, lo, hi):
            self.bounds = (np.asarray(lo, float), np.asarray(hi, float))

        def box_bounds(self):
            return self.bounds

    mid = 0.5 * (low + high)
    half = 0.5 * (high - low)
    # a box over half of Init in each dimension, and one reaching beyond Init's faces
    assert table.box_share(Ball(mid - half / 2, mid + half / 2), low, high) == pytest.approx(0.25)
    assert table.box_share(Ball(low - 1.0, mid), low, high) == pytest.approx(0.25)
    assert table.box_share(Ball(high + 0.1, high + 0.2), low, high) == 0.0

    class NoBox:
        def box_bounds(self):
            return None

    assert table.box_share(NoBox(), low, high) == 0.0


def test_agents_table_script_runs(tmp_path):
    res = subprocess.run(
        [sys.executable, "scripts/agents_table.py", "--test", "--demonstrator", "witness",
         "--demonstrator", "again=witness", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    text = (tmp_path / "agents_table.md").read_text()
    assert text.startswith("| demonstrator | starts | certified | median box share of Init |")
    rows = [ln for ln in text.splitlines() if ln.startswith(("| witness", "| again"))]
    assert len(rows) == 2
    assert rows[1].split("|")[6].strip() == "1"  # the same demonstrations: ratio 1
    doc = json.loads((tmp_path / "agents_table.json").read_text())
    for r in doc["demonstrators"]["witness"]["rows"]:
        if r["certified"]:
            assert 0.0 < r["box_share"] <= 1.0 and r["ball_share"] >= r["box_share"] * (1 - 1e-6)
    bad = subprocess.run(
        [sys.executable, "scripts/agents_table.py", "--demonstrator", "=x"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert bad.returncode == 2 and "--demonstrator" in bad.stderr
