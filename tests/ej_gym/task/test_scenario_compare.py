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


def test_a_claim_that_covers_the_task_is_no_difference():
    """Torque limits and an uncertainty are what a file proves: a file that proves limits or a
    parameter box for a task without them claims the task; a file that proves less than the
    task's limits or box does not."""
    import numpy as np

    from ej_gym.model.uncertainty import ModelUncertainty

    sc = load_scenario("planar-2r")
    limited = sc.replace(torque_limits=np.array([30.0, 20.0]))
    robust = sc.replace(uncertainty=ModelUncertainty.uniform(1e-3, 2))
    assert scenario_differences(limited, sc) == [] and scenario_differences(robust, sc) == []
    assert limited.fingerprint() != sc.fingerprint()
    (diff,) = scenario_differences(sc, limited)
    assert diff[0] == "torque limits" and "proves no torque limits" in diff[1]
    looser = sc.replace(torque_limits=np.array([30.0, 25.0]))
    assert (
        "above the task's on links [2]"
        in dict(scenario_differences(looser, limited))["torque limits"]
    )
    assert scenario_differences(sc.replace(torque_limits=np.array([10.0, 20.0])), limited) == []
    (diff,) = scenario_differences(
        sc.replace(uncertainty=ModelUncertainty.uniform(1e-4, 2)), robust
    )
    assert diff[0] == "uncertainty" and "link_masses" in diff[1]
    assert scenario_differences(sc, robust)[0][0] == "uncertainty"
