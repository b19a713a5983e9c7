"""Adding a demonstrator needs no edit in ej_gym: a toy demonstrator defined in this file only is
registered with its DemonstratorInfo, made through ej_gym.demonstrators.make, checked by the
shared nominal checks and synthesised from; its declared capabilities are what the synthesis
jobs, the report and the CLI factory read. Also: the nominal checks themselves, and the
registration modules that packages name by entry points."""

from __future__ import annotations

import importlib.metadata
import sys
import types

import numpy as np
import pytest

from ej_gym.cli import make_demonstrator
from ej_gym.demonstrators import DemonstratorInfo, capabilities
from ej_gym.demonstrators import registry as demonstrators
from ej_gym.demonstrators.nominal_checks import DemonstrationFailure, check_nominal, check_signal
from ej_gym.demonstrators.waypoints import witness_demonstration, witness_waypoints
from ej_gym.synthesis import synthesize

TOY_INFO = DemonstratorInfo(
    kind="toy", description="toy demonstrator at speed {speed}", path_hint=True,
    certify_option=True, defaults={"speed": 1.0},
)  # fmt: skip


class ToyDemonstrator:
    """The witness path from any rest state, through the shared nominal checks; it records the
    path hints it was offered."""

    info = TOY_INFO

    def __init__(self, scenario, speed=1.0, certify=True):
        self.scenario = scenario
        self.speed = speed
        self.certify = certify
        self.last_failure = None
        self.hints = []

    def demonstrate(self, x0, rng, path_hint=None):
        from ej_gym.demonstrators.waypoints import waypoint_demonstration

        self.hints.append(path_hint is not None)
        sc = self.scenario
        path = np.vstack([x0[: sc.n_links], witness_waypoints(sc)])
        _, v = waypoint_demonstration(sc, path)
        try:
            demo = check_nominal(sc, None, x0, v, {"planner": "toy"}, certify=self.certify)
        except DemonstrationFailure as exc:
            self.last_failure = str(exc)
            return None
        # waypoints in the stats make its demonstrations reusable paths for the next ones
        return type(demo)(demo.x0, demo.v, demo.trajectory, {**demo.stats, "waypoints": path})


TOY = f"{__name__}:ToyDemonstrator"


@pytest.fixture
def registry(monkeypatch):
    monkeypatch.setattr(demonstrators, "_REGISTRY", dict(demonstrators._REGISTRY))
    monkeypatch.setattr(demonstrators, "_PLUGINS_LOADED", demonstrators._PLUGINS_LOADED)
    return demonstrators


def test_a_toy_demonstrator_registers_and_synthesises(registry, planar2r):
    entry = registry.register("Toy", TOY, info=TOY_INFO)
    assert registry.entry("toy") is entry and "Toy" in registry.names()
    assert (entry.kind, entry.path_hint, entry.time_limit) == ("toy", True, False)
    toy = registry.make("TOY", planar2r)
    assert isinstance(toy, ToyDemonstrator) and toy.speed == 1.0
    assert capabilities(toy) is TOY_INFO
    assert registry.describe("toy", toy) == "toy demonstrator at speed 1.0"
    # the CLI factory passes certify=False (synthesis certifies) because the info says it may
    dem, text = make_demonstrator("toy", planar2r, plan_time=3.0, certify=False)
    assert dem.certify is False and text == "toy demonstrator at speed 1.0"
    ctrl, report = synthesize(
        planar2r, dem, max_demonstrations=4, target_coverage=0.999, seed=3, reuse_paths=True,
        estimate_samples=200, final_estimate_samples=500,
    )  # fmt: skip
    assert len(report.records) == 4 and report.n_successes >= 1
    assert len(ctrl.balls) == report.n_successes
    # the jobs read the declared capability: odd demonstrations after a success got a hint
    assert dem.hints[0] is False and any(dem.hints[1::2])
    assert report.settings["demonstrator"]["class"].endswith("ToyDemonstrator")


def test_capabilities_of_objects_that_declare_none(planar2r):
    class Bare:
        last_failure = None
        info = "not an info"

        def demonstrate(self, x0, rng):
            return None

    assert capabilities(Bare()) == DemonstratorInfo() and not capabilities(object()).path_hint


def test_register_takes_info_or_keywords_not_both(registry):
    with pytest.raises(ValueError, match=r"give the capabilities in info.*kind"):
        registry.register("x", TOY, info=TOY_INFO, kind="geometric")
    e = registry.register("y", TOY, kind="geometric", time_limit=True, planner="RRT")
    expect = DemonstratorInfo(kind="geometric", time_limit=True, defaults={"planner": "RRT"})
    assert e.info == expect
    with pytest.raises(ValueError, match=r"DemonstratorInfo\.time_limit: must be a bool"):
        DemonstratorInfo(time_limit="yes")
    with pytest.raises(ValueError, match="argument_required: needs an argument"):
        DemonstratorInfo(argument_required=True)
    with pytest.raises(ValueError, match="info: must be a DemonstratorInfo"):
        demonstrators.DemonstratorEntry("z", TOY, info={"kind": "x"})


def test_registration_modules_from_entry_points(registry, monkeypatch, planar2r):
    """An entry naming a module registers its DEMONSTRATORS (with their info), again after the
    registry is reset; a broken one is skipped with a warning."""
    module = types.ModuleType("toy_registration_xyz")
    module.DEMONSTRATORS = (demonstrators.DemonstratorEntry("toy-plugin", TOY, TOY_INFO),)
    monkeypatch.setitem(sys.modules, "toy_registration_xyz", module)
    group = demonstrators.ENTRY_POINT_GROUP

    def fake_entry_points(**kwargs):
        return [
            importlib.metadata.EntryPoint("toys", "toy_registration_xyz", group),
            importlib.metadata.EntryPoint("nothing", "no_such_registration_xyz", group),
        ]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    for _ in range(2):
        monkeypatch.setattr(demonstrators, "_REGISTRY", {})
        monkeypatch.setattr(demonstrators, "_PLUGINS_LOADED", False)
        with pytest.warns(UserWarning, match="'nothing' skipped: registration module"):
            assert "toy-plugin" in demonstrators.names()
        assert demonstrators.entry("TOY-PLUGIN").info is TOY_INFO
        assert isinstance(demonstrators.make("toy-plugin", planar2r), ToyDemonstrator)


def test_source_checkout_entries_name_planners():
    """The checkout's pyproject names planners' registration module, so its demonstrators are
    found without reinstalling an editable install."""
    entries = demonstrators._source_entry_points()
    assert entries.get("planners") == "planners.registration"


# -- the nominal checks ---------------------------------------------------------------------------


def test_check_nominal_accepts_the_witness_and_names_each_failure(planar2r):
    sc = planar2r
    x0, v = witness_demonstration(sc)
    stats = {"planner": "w"}
    demo = check_nominal(sc, None, x0, v, stats, certify=True)
    assert demo.stats["delta"] > 0 and demo.stats["min_clearance"] > 0
    assert demo.stats["final_goal_margin"] > 0 and demo.trajectory.shape == (v.shape[0] + 1, 8)
    assert check_signal(sc, v) == pytest.approx(demo.stats["peak_action"])
    with pytest.raises(DemonstrationFailure, match="ends outside Goal"):
        check_nominal(sc, None, x0, v[:5], certify=False)  # stops long before the Goal
    with pytest.raises(DemonstrationFailure, match="action_scale"):
        check_nominal(sc, None, x0, v * 0 + 2 * sc.action_scale, certify=False)
    with pytest.raises(DemonstrationFailure, match="more than max_steps"):
        check_nominal(sc, None, x0, np.vstack([v, v]), certify=False)
    with pytest.raises(DemonstrationFailure, match="not a finite"):
        check_signal(sc, np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="x0 must be a finite"):
        check_nominal(sc, None, x0[:3], v)
    # a hold at a colliding configuration: the arm swings from x0 into the obstacle
    q_hit = sc.init.center + np.array([-0.6, 0.0])
    assert np.min(sc.link_clearances(q_hit)) < 0
    hold = np.tile(-sc.design.K[:, 0] * q_hit, (sc.max_steps, 1))
    with pytest.raises(DemonstrationFailure, match="nominal collides"):
        check_nominal(sc, None, x0, hold, certify=False, check_action=False)
