"""Rounds proposed ahead of the coverage (``lookahead``) and the adaptive count schedule inside a
synthesis run: determinism, soundness of every ball, resume replaying the recorded counts, and
runs recorded before these settings existed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ej_gym.cli import witness_waypoints
from ej_gym.coverage import make_coverage
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.synthesis import synthesize
from ej_gym.task.scenario import load_scenario


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


def witness(scenario):
    return WaypointDemonstrator(scenario, witness_waypoints(scenario))


class _Clock:
    """The synthesis loop's ``time`` whose ``perf_counter`` moves ``step`` s per call (the
    schedule's decisions become a function of the run)."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def perf_counter(self) -> float:
        self.now += self.step
        return self.now


@pytest.fixture
def eager_ahead(monkeypatch):
    """Rounds proposed ahead from the 4th record on whatever the gain, so a short run has some."""
    import ej_gym.synthesis.loop as loop

    monkeypatch.setattr(loop, "AHEAD_WINDOW", 4)
    monkeypatch.setattr(loop, "AHEAD_SHARE", 1.0)


def _key(report):
    return [(r.index, tuple(r.start), r.success, r.delta, r.certified_fraction)
            for r in report.records]  # fmt: skip


@pytest.mark.slow
def test_lookahead_is_deterministic_across_executors_and_every_ball_is_proven(planar, eager_ahead):
    kwargs = dict(max_demonstrations=24, seed=5, workers=2, target_coverage=1.0, lookahead=2)
    ctrl, rep = synthesize(planar, witness(planar), executor="local", **kwargs)
    assert rep.schedule["lookahead"] == 2 and rep.schedule["ahead_rounds"] > 0
    again_ctrl, again = synthesize(planar, witness(planar), executor="process", **kwargs)
    assert _key(again) == _key(rep) and again_ctrl == ctrl
    assert again.schedule["ahead_rounds"] == rep.schedule["ahead_rounds"]
    # each round proposed ahead left out the boxes of the rounds in flight: no start repeats
    starts = [tuple(r.start) for r in rep.records]
    assert len(set(starts)) == len(starts)
    # lookahead moves start points only: every ball's sets are proven by the checker
    assert len(ctrl) > 0 and ctrl.check() == [] and again_ctrl.check() == []
    none_ctrl, none = synthesize(planar, witness(planar), executor="local", **{
        **kwargs, "lookahead": 0})  # fmt: skip
    assert none.schedule["ahead_rounds"] == 0 and none_ctrl.check() == []
    # the first rounds (before any was proposed ahead) are the same
    assert _key(none)[:4] == _key(rep)[:4]


def test_a_run_with_lookahead_resumes_exactly(planar, eager_ahead):
    kwargs = dict(seed=2, workers=2, target_coverage=1.0, executor="local")
    saved = []
    full_ctrl, full = synthesize(
        planar, witness(planar), max_demonstrations=16, checkpoint_every=0.0,
        checkpoint=lambda c, r: saved.append((c, r)), **kwargs,
    )  # fmt: skip
    assert full.schedule["ahead_rounds"] > 0
    mid = next((c, r) for c, r in saved if len(r.records) >= 8)  # a round in flight then
    ctrl, rep = synthesize(planar, witness(planar), max_demonstrations=16, resume=mid, **kwargs)
    assert _key(rep) == _key(full) and ctrl == full_ctrl


@pytest.fixture
def deep_run(planar, monkeypatch):
    """A run of planar-2r with deep counts and the adaptive schedule on, timed by a fake clock
    (so its chunks of counts come at the same points every time): its controller, report and
    the checkpoints it wrote."""
    import ej_gym.synthesis.loop as loop

    def run(**extra):
        monkeypatch.setattr(loop, "time", _Clock(1.0))
        cov = make_coverage(
            "boxes", planar, max_boxes=60, min_gain=0.0, deep_boxes=10, deep_per_add=2
        )
        settings = dict(seed=1, workers=1, target_coverage=1.0, executor="local",
                        max_demonstrations=30, coverage=cov)  # fmt: skip
        settings.update(extra)
        return synthesize(planar, witness(planar), **settings)

    return run


@pytest.mark.slow
def test_resume_makes_the_recorded_count_events_again(deep_run):
    saved = []
    ctrl, rep = deep_run(checkpoint_every=0.0, checkpoint=lambda c, r: saved.append((c, r)))
    events = rep.schedule["events"]
    assert rep.schedule["adaptive_counts"] and len(events) >= 2
    assert any(e["certified_after"] > e["certified_before"] for e in events)
    assert [e["after"] for e in events] == sorted(e["after"] for e in events)
    kinds = rep.schedule["kinds"]
    assert sum(kinds[k]["chunks"] for k in ("deeper", "recount")) == len(events)
    data = json.loads(json.dumps(rep.to_dict()))
    assert data["schedule"]["events"] == events
    # resumed without the schedule from its last report: the recorded chunks are made again
    # after the same records, and it ends where the run did
    again_ctrl, again = deep_run(resume=(ctrl, data), adaptive_counts=False)
    assert _key(again) == _key(rep) and again_ctrl == ctrl
    assert again.schedule["events"] == events and again.schedule["kinds"] is None
    assert again.certified_fraction == rep.certified_fraction
    # from a checkpoint after the first chunk: the same records up to it
    mid = next((c, r) for c, r in saved if r.schedule["events"] and len(r.records) < 30)
    n = len(mid[1].records)
    _, part = deep_run(resume=mid, adaptive_counts=False)
    assert _key(part)[:n] == _key(rep)[:n]
    assert part.schedule["events"][: len(mid[1].schedule["events"])] == mid[1].schedule["events"]
    # without its events the replay cannot rebuild the run: it stops with a clear error or
    # ends below the run's certified fraction (the chunks' proven gain missing)
    stripped = {**data, "schedule": {**data["schedule"], "events": []}}
    try:
        _, bare = deep_run(resume=(ctrl, stripped), adaptive_counts=False)
    except ValueError as exc:
        assert "replay proposes another point" in str(exc)
    else:
        assert bare.certified_fraction < rep.certified_fraction
    # a recorded chunk that counts other boxes than it did, or one beyond the records: refused
    events = [dict(e) for e in data["schedule"]["events"]]
    events[0]["made"] += 1
    bad = {**data, "schedule": {**data["schedule"], "events": events}}
    with pytest.raises(ValueError, match=r"counted \d+ boxes, the run it continues \d+"):
        deep_run(resume=(ctrl, bad))
    late = [dict(e) for e in data["schedule"]["events"]]
    late[-1]["after"] = len(data["records"]) + 5
    with pytest.raises(ValueError, match="count events go beyond its records"):
        deep_run(resume=(ctrl, {**data, "schedule": {**data["schedule"], "events": late}}))


def test_a_run_recorded_before_lookahead_and_the_schedule_resumes(planar):
    kwargs = dict(seed=4, workers=2, target_coverage=1.0, executor="local")
    ctrl, rep = synthesize(planar, witness(planar), max_demonstrations=4, lookahead=0, **kwargs)
    old = rep.to_dict()
    del old["schedule"], old["settings"]["lookahead"], old["settings"]["adaptive_counts"]
    whole_ctrl, whole = synthesize(
        planar, witness(planar), max_demonstrations=8, lookahead=0, resume=(ctrl, old), **kwargs
    )
    assert len(whole.records) == 8 and whole.schedule["events"] == []
    single_ctrl, single = synthesize(
        planar, witness(planar), max_demonstrations=8, lookahead=0, **kwargs
    )
    assert _key(whole) == _key(single) and whole_ctrl == single_ctrl
    with pytest.raises(ValueError, match=r"setting 'lookahead' differs .*\(0 there, 1 here\)"):
        synthesize(planar, witness(planar), max_demonstrations=8, resume=(ctrl, old), **kwargs)


def test_the_schedule_stays_off_without_deep_counts_and_with_other_strategies(planar):
    _, rep = synthesize(planar, witness(planar), max_demonstrations=2, executor="local")
    assert rep.schedule["adaptive_counts"] is False and rep.schedule["kinds"] is None
    _, cells = synthesize(
        planar, witness(planar), max_demonstrations=2, executor="local", strategy="cells"
    )
    assert cells.schedule["lookahead"] == 0 and cells.settings["lookahead"] is None
    assert np.isfinite(cells.certified_fraction)
