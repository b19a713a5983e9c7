"""Synthesis loop, executors and verification by simulation (no planner needed: the witness path
demonstrator of the presets)."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import sys

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.cli import witness_waypoints
from ej_gym.coverage import BoxCoverage, make_coverage
from ej_gym.demonstrators.protocol import Demonstration, WaypointDemonstrator
from ej_gym.synthesis import (
    COVERAGE_METHODS,
    STAGES,
    STRATEGIES,
    SynthesisReport,
    sample_covered_states,
    synthesize,
    verify_controller,
)
from ej_gym.synthesis.executors import (
    Executor,
    LocalExecutor,
    ProcessExecutor,
    RayExecutor,
    make_executor,
)
from ej_gym.task.scenario import InitSet, load_scenario
from tests.ej_gym.coverage.deep_boxes import carved_coverage


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


@pytest.fixture(scope="module")
def small(planar):
    """planar-2r with a reduced Init box (half-widths 0.03 rad) that a few balls cover."""
    c = planar.init.center
    return planar.replace(init=InitSet(q_low=c - 0.03, q_high=c + 0.03))


def witness(scenario):
    return WaypointDemonstrator(scenario, witness_waypoints(scenario))


class FlakyDemonstrator:
    """Refuses (returns None) about half the starts, raises on index-seeded rare ones."""

    def __init__(self, scenario):
        self.inner = witness(scenario)
        self.last_failure = None

    def demonstrate(self, x0, rng):
        u = rng.random()
        if u < 0.4:
            self.last_failure = "refused on purpose"
            return None
        if u < 0.5:
            raise RuntimeError("boom on purpose")
        demo = self.inner.demonstrate(x0, rng)
        self.last_failure = self.inner.last_failure
        return demo


class NotADemonstration:
    last_failure = None

    def demonstrate(self, x0, rng):
        return "nope"


def in_certified_box(lo, hi, ball):
    """Whether the box ``[lo, hi]`` of Init points lies in the ball's certified box (exact
    interval tests; its speeds 0 beyond the box's dimensions)."""
    bb = ball.box_bounds()
    if bb is None:
        return False
    blo, bhi = bb
    d = min(len(blo), len(lo))
    inside = np.all(lo[:d] >= blo[:d]) and np.all(hi[:d] <= bhi[:d])
    return bool(inside and np.all(lo[d:] == 0) and np.all(hi[d:] == 0))


def square(x):
    return x * x


def assert_consistent(ctrl, report: SynthesisReport):
    recs = report.records
    assert [r.index for r in recs] == list(range(len(recs)))
    assert report.n_successes + report.n_failures == report.n_demonstrations == len(recs)
    assert report.n_successes == len(ctrl)
    assert [r.ball_index for r in recs if r.success] == list(range(len(ctrl)))
    assert sum(report.failures_by_stage.values()) == report.n_failures
    cert = [r.certified_fraction for r in recs]
    assert all(b >= a for a, b in itertools.pairwise(cert)), "certified decreased"
    est = [r.estimated_fraction for r in recs if r.estimated_fraction is not None]
    assert all(b >= a for a, b in itertools.pairwise(est)), "estimated decreased"
    for r in recs:
        lo, hi = r.estimated_ci
        assert 0 <= lo <= r.estimated_fraction <= hi <= 1
        assert set(r.times) == set(STAGES) and all(t >= 0 for t in r.times.values())
        if r.success:
            assert r.failure is None and r.failure_stage is None
            if r.delta == 0:  # a box-only certificate: no ball radius, no ball arrival time
                assert ctrl.balls[r.ball_index].box is not None and r.arrival_time is None
            else:
                assert r.delta > 0 and r.arrival_time is not None
        else:
            assert r.failure and r.failure_stage in ("demonstrate", "certify", "controller")
            assert r.delta is None and r.ball_index is None
    if recs and report.coverage.get("n_deep_counts", 0) == 0:
        assert report.certified_fraction == recs[-1].certified_fraction
    elif recs:  # the last round's deferred deep counts are made at the end
        assert report.certified_fraction >= recs[-1].certified_fraction
    assert set(report.stage_times) == {*STAGES, "executor"}
    d = report.to_dict()
    json.dumps(d)  # JSON-ready
    for key in ("settings", "records", "stop_reason", "certified_fraction", "estimated",
                "wall_time", "stage_times", "n_successes", "failures_by_stage"):  # fmt: skip
        assert key in d
    assert d["settings"]["scenario_fingerprint"] == ctrl.scenario.fingerprint()
    # the controller's balls are valid and cover their own centres
    for ball in ctrl.balls:
        assert ctrl.covers(ball.x0)
        assert ball.box is not None and np.all(ball.box > 0)


# -- synthesis ----------------------------------------------------------------------------


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_reaches_a_modest_target_on_a_reduced_init(small, strategy):
    cov = make_coverage(COVERAGE_METHODS[strategy], small)
    ctrl, report = synthesize(
        small, witness(small), target_coverage=0.5, max_demonstrations=30, strategy=strategy,
        coverage=cov,
    )  # fmt: skip
    assert report.stop_reason == "target" and report.target_reached
    assert report.certified_fraction >= 0.5
    assert 1 <= report.n_demonstrations < 30
    assert report.records[0].start == tuple(small.init.center)  # first proposal: the centre
    assert report.settings["strategy"] == strategy
    assert_consistent(ctrl, report)
    assert cov.certified_fraction() == report.certified_fraction
    if strategy == "balls":  # the partition is a function of the balls alone
        again = make_coverage("boxes", small, balls=ctrl.balls)
        assert again.certified_fraction() == pytest.approx(report.certified_fraction)
    # every certified cell lies in its ball: the generic corner test and sampled points
    lo, hi, which = cov.cells()
    volume = 0.0
    gen = np.random.default_rng(0)
    reference = make_coverage("dyadic", small)
    for a, b, k in zip(lo, hi, which, strict=True):
        if k < 0:
            continue
        ball = ctrl.balls[k]
        assert in_certified_box(a, b, ball) or any(reference.cell_in_ball_reference(a, b, ball))
        pts = a + (b - a) * gen.random((50, a.size))
        assert np.all(ball.contains_xi(cov.to_xi(pts), cov.design))
        volume += float(np.prod((b - a) / (cov.high - cov.low)))
    assert volume == pytest.approx(report.certified_fraction, rel=1e-9)


def test_cell_strategy_reaches_full_coverage_and_splits_to_the_ball_size(small):
    """Cells are demonstrated from their centres and split to their ball's size: Init is tiled
    by certified cells, each demonstrated once, with few demonstrations wasted."""
    cov = make_coverage("dyadic", small)
    _, report = synthesize(small, witness(small), target_coverage=1.0, max_demonstrations=200,
                           coverage=cov, strategy="cells")  # fmt: skip
    assert report.stop_reason == "target" and report.certified_fraction == 1.0
    lo, hi, which = cov.cells()
    assert np.all(which >= 0)
    starts = np.array([r.start for r in report.records])
    centres = 0.5 * (lo + hi)
    # every demonstration starts at the centre of a dyadic cell: (z - low) / W = (k + 1/2) 2^-l
    u = (starts - cov.low) / (cov.high - cov.low)
    for level in range(12):
        k = u * 2.0**level - 0.5
        on = np.all(np.abs(k - np.round(k)) < 1e-6, axis=1)
        u = u[~on]
    assert u.shape[0] == 0, f"starts off every cell centre: {u}"
    # a final cell is certified by its own ball or a neighbour's; few demonstrations are wasted
    own = sum(bool(np.any(np.all(np.isclose(starts, c), axis=1))) for c in centres)
    assert own >= 1
    assert report.n_demonstrations <= 2 * len(centres) + 1


def test_box_strategy_reaches_full_coverage_exactly(small):
    """The default strategy tiles the reduced Init exactly: certified fraction 1.0, nothing left
    uncovered, the certified pieces' volumes sum to Init's, each inside its ball."""
    cov = make_coverage("boxes", small)
    assert cov.method == "boxes"
    ctrl, report = synthesize(small, witness(small), target_coverage=1.0, max_demonstrations=200,
                              coverage=cov)  # fmt: skip
    assert report.settings["strategy"] == "boxes" and report.settings["boxes_given_up"] == 0
    assert report.stop_reason == "target" and report.certified_fraction == 1.0
    assert cov.n_uncovered == 0 and report.coverage["n_uncovered_boxes"] == 0
    assert_consistent(ctrl, report)
    lo, hi, ball, _ = cov.certified_pieces()
    np.testing.assert_allclose(np.prod(hi - lo, axis=1).sum(), np.prod(cov.high - cov.low))
    gen = np.random.default_rng(1)
    for a, b, k in zip(lo, hi, ball, strict=True):
        pts = a + (b - a) * gen.random((20, a.size))
        assert np.all(ctrl.balls[k].contains_xi(cov.to_xi(pts), cov.design))
    # every demonstration starts at the centre of a box of the partition it saw
    assert report.records[0].start == tuple(small.init.center)
    assert report.n_demonstrations <= 30
    with pytest.raises(ValueError, match="method='dyadic'"):
        synthesize(small, witness(small), max_demonstrations=1, strategy="cells",
                   coverage=make_coverage("boxes", small))  # fmt: skip


def test_fitted_cell_order_certifies_early_with_small_balls(planar):
    """The witness balls are small against planar-2r's full Init: "fitted" (cells split to their
    ball's size first) certifies early, no later than breadth first, and every certified cell
    still lies in its ball."""
    dem = witness(planar)
    runs = {}
    for order in ("largest", "fitted"):
        cov = make_coverage("dyadic", planar)
        ctrl, report = synthesize(planar, dem, max_demonstrations=80, cell_order=order,
                                  max_splits=4, coverage=cov, strategy="cells")  # fmt: skip
        assert report.settings["cell_order"] == order
        assert_consistent(ctrl, report)
        lo, hi, which = cov.cells()
        for a, b, k in zip(lo, hi, which, strict=True):
            if k >= 0:
                ball = ctrl.balls[k]
                assert in_certified_box(a, b, ball) or any(cov.cell_in_ball_reference(a, b, ball))
        runs[order] = report
    first = {
        order: next((r.index for r in rep.records if r.certified_fraction > 0), 10**9)
        for order, rep in runs.items()
    }
    assert first["fitted"] < 40 and runs["fitted"].certified_fraction > 0.02
    assert first["fitted"] <= first["largest"]  # certified progress no later than breadth first
    with pytest.raises(ValueError, match="cell_order"):
        synthesize(planar, dem, max_demonstrations=1, cell_order="random", strategy="cells")


class Never:
    last_failure = "never"

    def demonstrate(self, x0, rng):
        return None


@pytest.mark.parametrize("strategy", ["boxes", "cells"])
def test_box_and_cell_strategies_give_up_regions_that_always_fail(planar, strategy):
    cov = make_coverage(COVERAGE_METHODS[strategy], planar)
    _, report = synthesize(
        planar, Never(), max_demonstrations=100, max_failed_splits=3, strategy=strategy,
        coverage=cov,
    )  # fmt: skip
    # the root fails, its 2 halves fail, their 4 halves fail: 1 + 2 + 4 demonstrations
    assert report.stop_reason == f"{strategy}_exhausted"
    assert report.n_demonstrations == 7 and report.n_successes == 0
    assert report.settings[f"{strategy}_given_up"] == 4
    assert report.certified_fraction == 0.0
    starts = np.array([r.start for r in report.records])
    assert len({tuple(p) for p in starts.tolist()}) == 7  # each region demonstrated once
    if strategy == "boxes":
        assert cov.n_uncovered == 4 and cov.report()["n_given_up_boxes"] == 4
        assert len(cov.uncovered_ids(skip_negative_tags=True)) == 0
        lo, hi = cov.uncovered_boxes()
        np.testing.assert_allclose(np.prod(hi - lo, axis=1), np.prod(cov.high - cov.low) / 4)
    with pytest.raises(ValueError, match="strategy"):
        synthesize(planar, Never(), max_demonstrations=1, strategy="grid")
    with pytest.raises(ValueError, match="max_splits"):
        synthesize(planar, Never(), max_demonstrations=1, max_splits=0)


def test_budget_ends_the_run_and_failures_are_recorded(planar):
    ctrl, report = synthesize(planar, FlakyDemonstrator(planar), max_demonstrations=10, seed=3)
    assert report.stop_reason == "max_demonstrations" and report.n_demonstrations == 10
    assert_consistent(ctrl, report)
    reasons = {r.failure for r in report.records if not r.success}
    assert "refused on purpose" in reasons
    assert "raised RuntimeError: boom on purpose" in reasons
    assert report.failures_by_stage.get("demonstrate", 0) >= 2
    assert 0 < report.n_successes < 10
    # the same seed gives the same run
    ctrl2, report2 = synthesize(planar, FlakyDemonstrator(planar), max_demonstrations=10, seed=3)
    assert ctrl2 == ctrl
    assert [r.failure for r in report2.records] == [r.failure for r in report.records]


def test_single_ball_option_and_bad_demonstration(planar):
    ctrl, report = synthesize(planar, witness(planar), max_demonstrations=2, per_link=False)
    assert all(b.deltas is None for b in ctrl.balls) and report.settings["per_link"] is False
    _, bad = synthesize(planar, NotADemonstration(), max_demonstrations=2)
    assert bad.n_successes == 0
    assert all("not a Demonstration" in r.failure for r in bad.records)


def test_time_limit_and_no_uncovered_stops(planar):
    _, report = synthesize(planar, witness(planar), max_demonstrations=None, time_limit=0.0)
    assert report.stop_reason == "time_limit" and report.n_demonstrations == 0

    class Exhausted(BoxCoverage):
        def next_uncovered(self, rng=None, n_candidates=256):
            return None if self.balls else super().next_uncovered(rng, n_candidates)

    ctrl, report = synthesize(
        planar,
        witness(planar),
        max_demonstrations=5,
        coverage=Exhausted(planar),
        strategy="balls",
    )
    assert report.stop_reason == "no_uncovered" and report.n_demonstrations == 1
    assert len(ctrl) == 1


def test_argument_checks(planar):
    dem = witness(planar)
    with pytest.raises(ValueError, match="unbounded"):
        synthesize(planar, dem, max_demonstrations=None)
    with pytest.raises(ValueError, match="target_coverage"):
        synthesize(planar, dem, target_coverage=1.5)
    with pytest.raises(ValueError, match="seed"):
        synthesize(planar, dem, seed=-1)
    with pytest.raises(ValueError, match="empty Coverage"):
        ctrl, _ = synthesize(planar, dem, max_demonstrations=1)
        synthesize(planar, dem, coverage=make_coverage("boxes", planar, balls=ctrl.balls))
    with pytest.raises(ValueError, match="demonstrate"):
        synthesize(planar, object())

    class Unpicklable(WaypointDemonstrator):
        def __init__(self, sc):
            super().__init__(sc, witness_waypoints(sc))
            self.hook = lambda: None

    with pytest.raises(ValueError, match="does not pickle"):
        synthesize(planar, Unpicklable(planar), executor="process", workers=2)


# -- executors ----------------------------------------------------------------------------


def test_executors_preserve_order():
    items = list(range(7))
    with LocalExecutor() as ex:
        assert isinstance(ex, Executor) and ex.workers == 1
        assert ex.map(square, items) == [i * i for i in items]
        assert ex.map(square, []) == []
    with ProcessExecutor(2) as ex:
        assert ex.map(square, items) == [i * i for i in items]
        assert ex.map(square, []) == []
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("threads", 2)
    with pytest.raises(ValueError, match="workers"):
        ProcessExecutor(0)
    assert isinstance(make_executor("local", 4), LocalExecutor)
    assert make_executor("process", 3).workers == 3


def test_ray_missing_gives_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match="pip install ray"):
        RayExecutor(2)


@pytest.mark.requires("ray")
def test_local_process_and_ray_give_the_same_controller(planar):
    """Same seed and workers: identical balls whatever the executor (Ray: a local Ray of 2 CPUs)."""
    import ray

    kwargs = dict(max_demonstrations=6, seed=7, workers=2)
    runs = {}
    for name in ("local", "process"):
        runs[name] = synthesize(planar, witness(planar), executor=name, **kwargs)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with RayExecutor(2) as ex:
            runs["ray"] = synthesize(planar, witness(planar), executor=ex, **kwargs)
            assert ex.map(abs, [-3, 1, -2]) == [3, 1, 2]  # builtins: Ray workers lack tests/
    finally:
        ray.shutdown()
    ref_ctrl, ref_rep = runs["local"]
    assert len(ref_ctrl) >= 3
    for name, (ctrl, rep) in runs.items():
        assert rep.settings["executor"] == name and rep.settings["workers"] == 2
        assert ctrl == ref_ctrl, name
        for a, b in zip(ctrl.balls, ref_ctrl.balls, strict=True):
            np.testing.assert_array_equal(a.x0, b.x0)
            np.testing.assert_array_equal(a.v, b.v)
            np.testing.assert_array_equal(a.deltas, b.deltas)
            assert a.delta == b.delta
        assert [r.start for r in rep.records] == [r.start for r in ref_rep.records]
        assert [r.certified_fraction for r in rep.records] == [
            r.certified_fraction for r in ref_rep.records
        ]
        assert_consistent(ctrl, rep)


@pytest.mark.slow
@pytest.mark.requires("ray")
def test_the_command_joins_a_ray_cluster_by_its_address(planar, tmp_path):
    """``ej-gym synthesize --executor ray --ray-address ADDRESS`` from another process joins a
    running Ray cluster (here the local one this test starts, by its GCS address) and gives the
    same records as the in-process executor; ``--executor auto`` picks Ray with an address, and
    an address with another executor is refused before anything runs."""
    import subprocess

    import ray

    from ej_gym.cli import main

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    args = ["synthesize", "--scenario", "planar-2r", "--demonstrator", "witness", "--workers",
            "2", "--max-demos", "4", "--seed", "3", "--no-progress"]  # fmt: skip
    assert main([*args, "--executor", "process", "--ray-address", "auto"]) == 2
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        address = ray.get_runtime_context().gcs_address
        done = subprocess.run(
            [sys.executable, "-m", "ej_gym.cli", *args, "--executor", "auto", "--ray-address",
             address, "--out", str(tmp_path / "ray")],
            cwd=root, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        ray.shutdown()
    assert done.returncode == 3, done.stderr  # 3: stopped by its budget of demonstrations
    report = json.loads((tmp_path / "ray" / "report.json").read_text())
    assert report["settings"]["executor"] == "ray" and report["settings"]["workers"] == 2
    _, ref = synthesize(planar, witness(planar), executor="local", workers=2, seed=3,
                        max_demonstrations=4)  # fmt: skip
    assert [r["start"] for r in report["records"]] == [list(r.start) for r in ref.records]
    assert [r["certified_fraction"] for r in report["records"]] == [
        r.certified_fraction for r in ref.records
    ]


# -- verification ---------------------------------------------------------------------------


def test_sampled_states_are_covered_and_verified(small):
    ctrl, _ = synthesize(small, witness(small), target_coverage=0.5, max_demonstrations=10)
    states, points, which = sample_covered_states(ctrl, 40, rng=1)
    assert states.shape == (40, 4 * small.n_links) and points.shape == (40, 2)
    assert np.all(small.init.contains(points))
    assert np.all(ctrl.covers(states))
    assert set(which.tolist()) == set(range(len(ctrl)))  # every ball gets samples
    res = verify_controller(ctrl, 40, seed=1)
    assert res.all_succeeded and res.n_succeeded == 40, [r for r in res.reasons if r]
    with pytest.raises(ValueError, match="no balls"):
        verify_controller(CertifiedController(small))


def test_verify_detects_a_wrong_signal(small):
    """A ball whose signal is replaced by zeros (never reaching the Goal) fails verification."""
    import dataclasses

    ctrl, _ = synthesize(small, witness(small), max_demonstrations=1)
    ball = ctrl.balls[0]
    broken = CertifiedController(small, balls=[dataclasses.replace(ball, v=np.zeros_like(ball.v))])
    res = verify_controller(broken, 5, seed=0)
    assert res.n_succeeded == 0 and all("never in the Goal" in r for r in res.reasons)


def test_demonstration_record_is_json_ready(planar):
    demo = witness(planar).demonstrate(planar.rest_state(planar.init.center), None)
    assert isinstance(demo, Demonstration)
    _, report = synthesize(planar, witness(planar), max_demonstrations=1)
    d = report.records[0].to_dict()
    assert json.loads(json.dumps(d))["index"] == 0


def test_box_strategy_with_failures_is_the_same_on_local_and_process(planar):
    """Failed demonstrations split boxes; the run is still a function of seed and workers."""
    kwargs = dict(max_demonstrations=12, seed=5, workers=3, strategy="boxes")
    local = synthesize(planar, FlakyDemonstrator(planar), executor="local", **kwargs)
    process = synthesize(planar, FlakyDemonstrator(planar), executor="process", **kwargs)
    (c1, r1), (c2, r2) = local, process
    assert r1.n_failures > 0 and r1.n_successes > 0
    assert c1 == c2
    assert [r.start for r in r1.records] == [r.start for r in r2.records]
    assert [r.certified_fraction for r in r1.records] == [r.certified_fraction for r in r2.records]
    assert_consistent(c2, r2)


def test_flush_start_keeps_the_region_inside_the_expected_box_nearest_the_centre():
    """Each dimension of a flushed start: a box of ``share`` times the expected half-widths
    about it still holds the region's interval, and no such point is nearer Init's centre; a
    region too wide for it keeps its centre, and so does a fixed dimension."""
    from ej_gym.coverage.box_proposals import flush_start

    gen = np.random.default_rng(5)
    low, high = np.zeros(6), np.array([1.0, 1.0, 1.0, 2.0, 0.5, 0.0])
    for _ in range(200):
        a = gen.uniform(low, high)
        b = gen.uniform(low, high)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        lo[0], hi[0] = 0.0, gen.uniform(0.0, 0.2)  # at a face
        half = gen.uniform(0.05, 0.6, 6) * (high - low)
        share = gen.uniform(0.3, 1.0)
        p = flush_start(lo, hi, low, high, half, share)
        reach = share * half
        fits = (hi - lo <= 2 * reach) & (high > low)
        assert np.all(np.where(fits, (p - reach <= lo + 1e-12) & (hi <= p + reach + 1e-12), True))
        assert np.array_equal(p[~fits], 0.5 * (lo + hi)[~fits])
        mid = 0.5 * (low + high)
        feasible_lo, feasible_hi = hi - reach, lo + reach
        nearest = np.clip(mid, feasible_lo, feasible_hi)
        assert np.allclose(p[fits], nearest[fits])
        assert p[5] == 0.0
    # a thin region at the low face is demonstrated from share * half inside it
    p = flush_start(np.zeros(1), np.array([0.05]), np.zeros(1), np.ones(1), np.array([0.4]), 0.5)
    assert p[0] == pytest.approx(0.2)


def test_boxes_strategy_flushes_start_points_after_the_first_balls(planar):
    """Start points of the boxes strategy are flushed once balls with boxes exist (the median
    of the recent ones sets the expected size); with ``flush=0`` they are the regions' centres;
    a bad ``flush`` is refused."""
    from ej_gym.coverage import StrategySettings, synthetic_ball
    from ej_gym.coverage.box_proposals import BoxStartPoints

    cov = make_coverage("boxes", planar)
    starts = BoxStartPoints(cov, StrategySettings(max_splits=4, max_failed_splits=3))
    first = starts.propose(1)
    assert np.array_equal(first.points[0], cov.start_point(first.keys[0]))  # no ball yet
    lo, hi = cov.low, cov.high
    centre = 0.5 * (lo + hi)
    ball = synthetic_ball(planar, lo + 0.3 * (hi - lo), 0.0, None, box=0.2 * (hi - lo))
    starts.credit(first, 0)
    cov.add(ball)
    starts.settle(first, 0, ball)
    assert len(starts.recent) == 1 and np.allclose(starts.recent[0], 0.2)
    prop = starts.propose(2)
    for bid, p in zip(prop.keys, prop.points, strict=True):
        rlo, rhi = cov.start_region(bid)
        reach = starts.flush * 0.2 * (hi - lo)
        fits = rhi - rlo <= 2 * reach
        assert np.all(np.where(fits, (p - reach <= rlo + 1e-12) & (rhi <= p + reach + 1e-12), True))
        assert np.all(np.abs(p - centre) <= np.abs(0.5 * (rlo + rhi) - centre) + 1e-12)
    plain = BoxStartPoints(cov, StrategySettings(max_splits=4, max_failed_splits=3, flush=0.0))
    plain.recent = list(starts.recent)
    prop = plain.propose(2)
    for bid, p in zip(prop.keys, prop.points, strict=True):
        assert np.array_equal(p, cov.start_point(bid))
    for bad in (-0.1, 1.5, True, "x"):
        with pytest.raises(ValueError, match="flush"):
            BoxStartPoints(cov, StrategySettings(max_splits=4, max_failed_splits=3, flush=bad))


def test_deep_counts_run_beside_the_workers_and_keep_the_run_deterministic(planar):
    """With the cap binding, synthesis defers the coverage's deep counts to run beside each
    round's demonstrations: the same run twice gives the same records and fraction, the counts
    are made (none left pending at the end), the setting is restored, and the fraction is sound
    (a Monte Carlo of Init finds no less covered)."""
    runs = []
    for _ in range(2):
        cov = make_coverage(
            "boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2
        )
        ctrl, report = synthesize(planar, witness(planar), max_demonstrations=24, coverage=cov,
                                  executor="local")  # fmt: skip
        assert cov.defer_deep is False and cov.deep_pending == 0
        assert report.coverage["n_deep_counts"] > 0 and report.coverage["n_deep_boxes"] > 0
        assert_consistent(ctrl, report)
        runs.append((report, cov))
    (a, cov), (b, _) = runs
    assert [r.start for r in a.records] == [r.start for r in b.records]
    assert a.certified_fraction == b.certified_fraction > 0.0
    f = cov.certified_fraction()
    hit = cov.contains(cov.sample(4000, 2)).mean()
    assert hit >= f - 4 * np.sqrt(max(f * (1 - f), 1e-4) / 4000)


class _Clock:
    """A stand-in for the ``time`` module of the synthesis loop whose ``perf_counter`` moves
    ``step`` seconds per call: time-limited runs become deterministic."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def perf_counter(self) -> float:
        self.now += self.step
        return self.now


def test_final_recounts_take_the_share_of_the_time_limit_kept_for_them(planar, monkeypatch):
    """With ``recount_share``, once ``(1 - share) x time_limit`` has passed no round starts: the
    deep-counted boxes that certified boxes met since their count are recounted and the run
    ends. The report says how many, for how long and the fraction before (never below the last
    record's) and after (the report's), and the fraction stays sound. A signal during them
    stops the run as interrupted; a run stopped by its budget makes none, and without the share
    none are made."""
    import ej_gym.synthesis.loop as loop

    monkeypatch.setattr(loop, "time", _Clock(0.01))
    limit, share = 20.0, 0.5
    cov = make_coverage("boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2)
    ctrl, report = synthesize(
        planar, witness(planar), target_coverage=1.0, max_demonstrations=None, time_limit=limit,
        recount_share=share, coverage=cov, executor="local",
    )  # fmt: skip
    assert report.stop_reason == "time_limit" and report.settings["recount_share"] == share
    assert_consistent(ctrl, report)
    recs = report.records
    done = report.final_recounts
    assert done is not None and done["counts"] > 0 and done["seconds"] > 0.0
    # the deeper counts first: every deep-counted box once (none is left), then the recounts
    assert 0 < done["deeper_counts"] <= min(done["counts"], cov.report(1)["n_deep_boxes"])
    assert 0.0 < done["deeper_seconds"] <= done["seconds"]
    began = done["elapsed"] - done["seconds"]
    ends = [max(r.elapsed for r in recs if r.round == k) for k in range(recs[-1].round + 1)]
    # the loop went on after them; the rounds in flight then (one more proposed ahead) finish
    ahead = report.settings["lookahead"]
    assert ahead == 1
    assert all(t < (1.0 - share) * limit for t in ends[: -1 - ahead])
    assert ends[-1] < began and began >= (1.0 - share) * limit
    assert done["complete"] and done["elapsed"] < limit  # none left: the run ended early
    assert report.certified_fraction == done["certified_after"] >= done["certified_before"]
    assert done["certified_before"] >= recs[-1].certified_fraction
    assert json.loads(json.dumps(report.to_dict()))["final_recounts"] == done
    f = cov.certified_fraction()
    hit = cov.contains(cov.sample(4000, 3)).mean()
    assert hit >= f - 4 * np.sqrt(max(f * (1 - f), 1e-4) / 4000)
    from ej_gym.cli.summary import synthesis_summary_markdown

    text = synthesis_summary_markdown(planar, report, "witness")
    assert f"| final recounts | {done['counts']} in " in text
    assert f", the first {done['deeper_counts']} deeper (" in text
    assert done["target"] is False and report.stop_reason == "time_limit"
    # a target between the fractions before and after: the recounts stop once they reach it
    assert done["certified_after"] > done["certified_before"]
    goal = 0.5 * (done["certified_before"] + done["certified_after"])
    monkeypatch.setattr(loop, "time", _Clock(0.01))
    cov = make_coverage("boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2)
    _, reached = synthesize(
        planar, witness(planar), target_coverage=goal, max_demonstrations=None, time_limit=limit,
        recount_share=share, coverage=cov, executor="local",
    )  # fmt: skip
    hit = reached.final_recounts
    assert reached.stop_reason == "target" and reached.target_reached
    assert hit["target"] and not hit["complete"] and hit["certified_after"] >= goal
    assert hit["counts"] <= done["counts"]
    assert "(the target reached)" in synthesis_summary_markdown(planar, reached, "witness")
    # stopped by its budget: no recounts; no share: none either
    for settings in ({"max_demonstrations": 3, "recount_share": share}, {"recount_share": 0.0}):
        cov = make_coverage(
            "boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2
        )
        _, other = synthesize(
            planar, witness(planar), **{"max_demonstrations": None, **settings},
            time_limit=5.0, coverage=cov, executor="local",
        )  # fmt: skip
        assert other.final_recounts is None
        row = "off" if settings["recount_share"] == 0.0 else "none (a share of 0.5 kept"
        assert f"| final recounts | {row}" in synthesis_summary_markdown(planar, other, "w")
    # a signal during the recounts ends them after the chunk in progress, keeping its work
    cov = make_coverage("boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2)
    calls = []
    inner = cov.count_deeper

    def count_deeper(k, nodes, min_share):
        calls.append((k, nodes, min_share))
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return inner(1, nodes, min_share)  # one box per call: boxes stay due after the first

    cov.count_deeper = count_deeper
    _, stopped = synthesize(
        planar, witness(planar), target_coverage=1.0, max_demonstrations=None, time_limit=limit,
        recount_share=share, coverage=cov, executor="local",
    )  # fmt: skip
    part = stopped.final_recounts
    assert calls == [(loop.FINAL_CHUNK, loop.FINAL_NODES, loop.FINAL_SHARE)]
    assert part["complete"] is False and part["deeper_counts"] == 1
    assert stopped.stop_reason == "interrupted"
    assert part["certified_after"] == stopped.certified_fraction >= part["certified_before"]
    # a coverage without deep counts keeps no share: the demonstrations take the whole limit
    _, other = synthesize(
        planar, witness(planar), target_coverage=1.0, max_demonstrations=None, time_limit=5.0,
        recount_share=share, executor="local",
    )  # fmt: skip
    recs = other.records
    ends = [max(r.elapsed for r in recs if r.round == k) for k in range(recs[-1].round + 1)]
    assert other.final_recounts is None and ends[-2] >= (1.0 - share) * 5.0
    assert "| final recounts | none (no deep counts" in synthesis_summary_markdown(
        planar, other, "w"
    )
    for bad in (1.0, -0.1, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match="recount_share"):
            synthesize(planar, witness(planar), max_demonstrations=1, recount_share=bad)


def test_an_error_in_the_deep_counts_beside_the_workers_stops_the_run(planar, monkeypatch):
    """A deep count that raises in its thread is not lost: the run raises it after the round's
    demonstrations, and restores the coverage's setting."""
    cov = make_coverage("boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2)

    def broken(k: int, budget: float = math.inf) -> None:
        raise ArithmeticError("deep count failed")

    monkeypatch.setattr(cov, "_deepen", broken)
    with pytest.raises(ArithmeticError, match="deep count failed"):
        synthesize(planar, witness(planar), max_demonstrations=24, coverage=cov, executor="local")
    assert cov.defer_deep is False


def test_a_deep_counted_box_is_proposed_again_while_its_demonstrations_prove_more(planar):
    """:func:`after_box` keeps a deep-counted box (which cannot be split) while each
    demonstration from it is followed by a count that proves more of it: it waits for that
    count, is proposed again after it, and is given up after ``max_failed`` failed or fruitless
    demonstrations; without ``deep_left`` it is given up at once."""
    from ej_gym.coverage.box_proposals import DEEP_PROGRESS, after_box

    def coverage():
        cov = carved_coverage(planar, 3)
        ids = cov.deep_counts()[3]
        return cov, int(ids[np.argmax([cov.unproven_volume(int(i)) for i in ids])])

    cov, box = coverage()
    after_box(cov, box, 3)
    assert cov.box_tag(box) == -1 and cov.has_box(box)
    cov, box = coverage()
    seen: dict[int, float] = {}
    proposed = lambda: box in cov.uncovered_ids(skip_negative_tags=True)  # noqa: E731
    for step in range(4):  # each demonstration certifies the lower half of what is left
        a, b = cov.start_region(box)
        b[0] = 0.5 * (a[0] + b[0])
        cov.subtract(a, b)
        after_box(cov, box, 3, seen, succeeded=True)
        assert cov.box_tag(box) == 0 and cov.awaits_recount(box) and not proposed()
        cov.deepen(1)
        assert proposed(), step
    left = cov.unproven_volume(box)
    assert seen[box] > left / (1.0 - DEEP_PROGRESS)
    after_box(cov, box, 3, seen, succeeded=False)  # a failure: one generation
    assert cov.box_tag(box) == 1
    cov.deepen(1)
    after_box(cov, box, 3, seen, succeeded=True)  # nothing proven since: fruitless
    assert cov.box_tag(box) == 2
    cov.deepen(1)
    after_box(cov, box, 3, seen, succeeded=True)
    assert cov.box_tag(box) == -1 and box not in seen and not proposed()


def test_a_run_with_deep_counts_resumes_to_the_single_run_result(planar):
    """The deferred deep counts are part of the replay: a resumed run gives the records and the
    fraction of the run made in one go."""

    def cov():
        return make_coverage(
            "boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2
        )

    dem = witness(planar)
    part, part_report = synthesize(planar, dem, max_demonstrations=10, coverage=cov())
    whole, whole_report = synthesize(planar, dem, max_demonstrations=20, coverage=cov(),
                                     resume=(part, part_report.to_dict()))  # fmt: skip
    single, single_report = synthesize(planar, dem, max_demonstrations=20, coverage=cov())
    assert single_report.coverage["n_deep_counts"] > 0
    assert whole == single
    assert [r.start for r in whole_report.records] == [r.start for r in single_report.records]
    assert whole_report.certified_fraction == single_report.certified_fraction
