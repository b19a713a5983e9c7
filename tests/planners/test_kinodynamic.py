"""The kinodynamic demonstrator with exact steering (planners.kinodynamic): its demonstrations
are certified from scratch, follow the steered segments exactly (the nominal passes through the
planned states), keep the speed and acceleration bounds, arrive at rest and hold; failures are
reported within the time budget; it is registered as ``kinodynamic``."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytest.importorskip("ompl", reason="the planners extra (OMPL) is not installed")

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators import capabilities, make
from ej_gym.demonstrators.protocol import Demonstrator
from ej_gym.model.simulate import closed_loop
from ej_gym.task.geometry import Segment
from planners.compare.specs import init_sample
from planners.kinodynamic import SteeringDemonstrator
from planners.ompl_control import KinodynamicDemonstrator


def _nominal(sc, demo, substeps=8):
    return closed_loop(sc.design, sc.control_period, substeps).rollout(
        sc.dynamics.xi(demo.x0), demo.v
    )


def test_paper_5r_demonstrations_are_certified_and_exact(paper):
    sc = paper
    n = sc.n_links
    dem = SteeringDemonstrator(sc, time_limit=5.0)
    for sample in range(2):
        _, x0 = init_sample(sc, 0, sample)
        demo = dem.demonstrate(x0, np.random.default_rng([0, sample, 1]))
        assert demo is not None, dem.last_failure
        st = demo.stats
        assert st["planner"] == "kinodynamic.RRTConnect"
        assert st["total_planning_time"] <= 5.0 + 0.2
        assert demo.v.shape == (sc.max_steps, n)
        assert np.all(np.abs(demo.v) <= sc.action_scale)
        cert = certify_rollout(sc, demo.x0, demo.v, trajectory=demo.trajectory)
        assert cert.valid and cert.delta > 0
        # the nominal passes through the planned states at the segments' ends
        xi = _nominal(sc, demo, 1)
        bounds = np.cumsum(st["segment_steps"])
        np.testing.assert_allclose(xi[bounds, :n], np.array(st["waypoints"])[1:], atol=1e-8)
        assert bounds[-1] * sc.control_period == pytest.approx(st["duration"])
        # it arrives at rest at the goal configuration and holds there
        q_goal = np.asarray(st["hold_target"])
        rest = xi[bounds[-1] :]
        np.testing.assert_allclose(rest[:, :n], np.tile(q_goal, (rest.shape[0], 1)), atol=1e-8)
        np.testing.assert_allclose(xi[bounds[-1] :, n:], 0.0, atol=1e-8)
        np.testing.assert_allclose(demo.v[-1], -sc.design.K[:, 0] * q_goal)
        assert sc.goal_margin(q_goal) > 0
        # the speed and acceleration bounds hold along the whole nominal (its sub-samples)
        fine = _nominal(sc, demo)
        assert np.all(np.abs(fine[:, n : 2 * n]) <= sc.max_joint_speed * (1 + 1e-6))
        assert np.all(np.abs(fine[:, 2 * n : 3 * n]) <= sc.max_joint_acceleration * (1 + 1e-6))
    # reproducible: the same generator gives the same signal
    _, x0 = init_sample(sc, 0, 1)
    again = dem.demonstrate(x0, np.random.default_rng([0, 1, 1]))
    assert again is not None
    np.testing.assert_array_equal(again.v, demo.v)


def _walled_off(scenario):
    walls = [
        Segment([0.1 * math.cos(a), 0.1 * math.sin(a)], [1.6 * math.cos(a), 1.6 * math.sin(a)],
                0.02)
        for a in (0.9, -2.0)
    ]  # fmt: skip
    return scenario.replace(obstacles=(*scenario.obstacles, *walls))


def test_failure_is_reported_within_the_budget(planar2r):
    walled = _walled_off(planar2r)
    dem = SteeringDemonstrator(walled, time_limit=0.4, inflation=0.02)
    assert dem.demonstrate(walled.rest_state(walled.init.center), np.random.default_rng(0)) is None
    # the last level's two attempts share the budget (the second what the first left)
    assert "attempt 1: RRTConnect: no exact solution within 0.2 s" in dem.last_failure
    assert re.search(r"attempt 2: RRTConnect: no exact solution within 0\.[12]\d* s",
                     dem.last_failure)  # fmt: skip
    assert 0.35 <= dem.last_stats["total_planning_time"] <= 0.4 + 0.1


def test_planar_2r_and_settings(planar2r):
    dem = SteeringDemonstrator(planar2r, time_limit=3.0)
    x0 = planar2r.rest_state(planar2r.init.center)
    demo = dem.demonstrate(x0, np.random.default_rng(2))
    assert demo is not None, dem.last_failure
    assert certify_rollout(planar2r, demo.x0, demo.v).valid
    for kwargs, match in (
        ({"planner": "SST"}, "unknown planner 'SST'"),
        ({"time_limit": 0.0}, "time_limit"),
        ({"sample_fractions": (0.1, 2.0, 0.0)}, "sample_fractions"),
        ({"metric_time": -1.0}, "metric_time"),
        ({"attempts": 0}, "attempts"),
        ({"inflation": (0.02, 0.06)}, "must decrease"),
        ({"smoothing_iterations": -1}, "smoothing_iterations"),
    ):
        with pytest.raises(ValueError, match=match):
            SteeringDemonstrator(planar2r, **kwargs)
    with pytest.raises(ValueError, match="x0 must be a finite"):
        dem.demonstrate(x0[:3], np.random.default_rng(0))


def test_registered_names_and_capabilities(planar2r):
    dem = make("kinodynamic", planar2r, time_limit=1.0)
    assert isinstance(dem, SteeringDemonstrator) and isinstance(dem, Demonstrator)
    assert dem.planner == "RRTConnect" and dem.time_limit == 1.0
    info = capabilities(dem)
    assert info.kind == "kinodynamic" and info.time_limit and info.certify_option
    assert not info.path_hint
    old = make("kinodynamic-control", planar2r, time_limit=1.0)
    assert isinstance(old, KinodynamicDemonstrator)
    assert make("Kinodynamic", planar2r, planner="RRT").planner == "RRT"


def test_a_goal_inside_an_obstacle_is_a_reported_failure(planar2r):
    from ej_gym.task.geometry import Circle
    from ej_gym.task.scenario import ScenarioWarning

    goal = planar2r.goal
    with pytest.warns(ScenarioWarning, match="goal: lies inside the obstacles"):
        blocked = planar2r.replace(obstacles=(*planar2r.obstacles, Circle(goal.center, 0.2)))
    dem = SteeringDemonstrator(blocked, time_limit=1.0, inflation=(0.06, 0.02))
    assert (
        dem.demonstrate(blocked.rest_state(blocked.init.center), np.random.default_rng(0)) is None
    )
    assert "no collision-free goal configuration" in dem.last_failure
    assert "attempt 2" not in dem.last_failure  # a fixed pool: one attempt per level
