"""ej_gym.synthesis.warmup: the workers' warm-up runs beside the parent's set-up, compiles into
the shared cache, and leaves the run's results unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.cli import witness_waypoints
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.synthesis import synthesize
from ej_gym.synthesis.executors import LocalExecutor, ProcessExecutor
from ej_gym.synthesis.warmup import UNITS, WarmUnit, run_unit, start_warm_up, warm_up
from ej_gym.task.scenario import load_scenario


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


def witness(scenario):
    return WaypointDemonstrator(scenario, witness_waypoints(scenario))


def test_no_warm_up_in_process_or_with_one_worker(planar):
    kwargs = dict(samples_per_period=4, per_link=False)
    assert start_warm_up(LocalExecutor(), planar, witness(planar), **kwargs) is None
    assert warm_up(LocalExecutor(), planar, witness(planar), **kwargs) == []
    with ProcessExecutor(1) as ex:
        assert start_warm_up(ex, planar, witness(planar), **kwargs) is None


def test_run_unit_reports_each_unit_and_refuses_an_unknown_one(planar):
    for name in UNITS:
        rep = run_unit(WarmUnit(name, planar, witness(planar), 4, False))
        assert rep["name"] == name and rep["error"] is None and rep["seconds"] >= 0.0
    rep = run_unit(WarmUnit("demonstrate", planar, object(), 4, False))
    assert rep["error"] is not None and "AttributeError" in rep["error"]  # skipped, not raised
    with pytest.raises(ValueError, match="name must be one of"):
        run_unit(WarmUnit("compile-everything", planar, None, 4, False))


def test_the_warm_up_returns_at_once_and_its_units_run_before_later_items(planar):
    """The items handed after the warm-up start once the units have run; collecting twice waits
    once."""
    with ProcessExecutor(2) as ex:
        warm = start_warm_up(ex, planar, witness(planar), samples_per_period=4, per_link=False)
        assert warm is not None and warm.reports is None
        later = ex.submit(abs, [-1, -2])
        reports = warm.collect()
        assert [r["name"] for r in reports] == list(UNITS)
        assert all(r["error"] is None for r in reports)
        assert warm.collect() is reports and warm.seconds > 0.0
        assert later.result() == [1, 2]


@pytest.mark.slow
def test_a_run_with_the_warm_up_gives_the_in_process_run(planar):
    kwargs = dict(max_demonstrations=6, seed=3, workers=2)
    ctrl, rep = synthesize(planar, witness(planar), executor="local", **kwargs)
    pctrl, prep = synthesize(planar, witness(planar), executor="process", **kwargs)
    assert prep.schedule["warm_up_seconds"] > 0.0 and rep.schedule["warm_up_seconds"] == 0.0
    assert pctrl == ctrl
    for a, b in zip(pctrl.balls, ctrl.balls, strict=True):
        np.testing.assert_array_equal(a.deltas, b.deltas)
    assert [r.certified_fraction for r in prep.records] == [
        r.certified_fraction for r in rep.records
    ]
