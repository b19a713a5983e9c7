"""What differs between two scenarios, part by part, and nothing when they are the same task."""

from __future__ import annotations

from ej_gym.model.params import ArmParameters
from ej_gym.task.compare import scenario_differences
from ej_gym.task.geometry import DiskRegion
from ej_gym.task.scenario import DesignSpec, InitSet, load_scenario


def test_each_kind_of_edit_is_named():
    sc = load_scenario("planar-2r")
    assert scenario_differences(sc, load_scenario("planar-2r")) == []
    assert scenario_differences(sc.replace(name="renamed", description="x"), sc) == []
    init = sc.init
    goal = sc.goal
    arm = sc.arm.to_dict()
    arm["stiffness"] = [2 * k for k in arm["stiffness"]]
    edits = {
        "obstacles": sc.replace(obstacles=sc.obstacles[1:]),
        "Init": sc.replace(init=InitSet(init.q_low + 0.01, init.q_high)),
        "Goal": sc.replace(goal=DiskRegion(goal.center, 3 * goal.radius)),
        "arm": sc.replace(arm=ArmParameters.from_dict(arm)),
        "design": sc.replace(design_spec=DesignSpec(alpha=0.25)),
        "t_max": sc.replace(t_max=6.0),
    }
    for part, edited in edits.items():
        diffs = scenario_differences(edited, sc)
        assert [p for p, _ in diffs] == [part], (part, diffs)
        assert edited.fingerprint() != sc.fingerprint()
    detail = dict(scenario_differences(edits["obstacles"], sc))["obstacles"]
    assert detail.startswith("4 obstacles vs 5") and "only in the reference" in detail
    assert "stiffness" in dict(scenario_differences(edits["arm"], sc))["arm"]
    assert "radius" in dict(scenario_differences(edits["Goal"], sc))["Goal"]
    both = sc.replace(obstacles=(), t_max=6.0)
    assert [p for p, _ in scenario_differences(both, sc)] == ["obstacles", "t_max"]
    other = [p for p, _ in scenario_differences(sc, load_scenario("planar-3r"))]
    assert {"arm", "Init"} <= set(other)
