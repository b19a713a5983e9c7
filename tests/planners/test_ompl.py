"""OMPL demonstrators (planners.ompl_geometric, planners.ompl_control) and the path smoothing
(the steering demonstrator: tests/planners/test_kinodynamic.py).

Every demonstration is certified from scratch by
:func:`ej_gym.certificates.rollout.certify_rollout`: the demonstrator's own check is never taken on
trust.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("ompl", reason="the planners extra (OMPL) is not installed")

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.protocol import Demonstration, Demonstrator
from ej_gym.model.reference import rest_to_rest
from ej_gym.task.geometry import Circle, Segment
from ej_gym.task.scenario import JointBoxGoal, ScenarioWarning, load_scenario
from planners import kernels as kn
from planners.ompl_control import KinodynamicDemonstrator, control_planner_names
from planners.ompl_geometric import (
    OMPLDemonstrator,
    geometric_planner_names,
    sample_goal_configurations,
)
from planners.smoothing import (
    fit_rest_spline,
    path_length,
    remove_redundant,
    shortcut_path,
)

PLANNERS = ["RRT", "RRTConnect", "RRTstar", "PRM", "BITstar", "KPIECE1"]


@pytest.fixture(scope="module")
def paper5r():
    return load_scenario("paper-5r")


def _certify(scenario, demo):
    cert = certify_rollout(scenario, demo.x0, demo.v, trajectory=demo.trajectory)
    assert cert.valid, cert.summary()
    assert cert.delta > 0
    return cert


def _check_demo(scenario, demo):
    assert isinstance(demo, Demonstration)
    assert demo.v.shape == (scenario.max_steps, scenario.n_links)
    assert np.all(np.abs(demo.v) <= scenario.action_scale * (1 + 1e-12))
    assert demo.trajectory.shape == (scenario.max_steps + 1, 4 * scenario.n_links)
    return _certify(scenario, demo)


# -- the geometric demonstrator ------------------------------------------------------------


def test_planner_names_construct():
    names = geometric_planner_names()
    for name in PLANNERS:
        assert name in names
    assert {"EST", "KPIECE1", "RRT"} <= set(control_planner_names())
    assert "SST" not in control_planner_names()  # no constructor in the 2.0.1 bindings


@pytest.mark.parametrize("planner", PLANNERS)
def test_each_planner_certified_on_planar_2r(planar2r, planner):
    d = OMPLDemonstrator(planar2r, planner, time_limit=2.0)
    demo = d.demonstrate(planar2r.rest_state(planar2r.init.center), np.random.default_rng(3))
    assert demo is not None, d.last_failure
    assert d.last_failure is None
    _check_demo(planar2r, demo)
    st = demo.stats
    for key in (
        "planning_time",
        "simplify_time",
        "path_length",
        "duration",
        "planner",
        "n_waypoints",
        "validity_checks",
    ):
        assert key in st
    assert st["planner"] == planner
    assert 0 < st["duration"] <= planar2r.t_max
    assert st["validity_checks"] > 0
    assert st["path_length"] <= st["raw_path_length"] + 1e-9


def test_rrtconnect_paper_5r_from_several_init_states(paper5r):
    d = OMPLDemonstrator(paper5r, "RRTConnect")
    starts = np.vstack([paper5r.init.center, paper5r.init.sample(np.random.default_rng(1), 3).q])
    for k, q in enumerate(starts):
        demo = d.demonstrate(paper5r.rest_state(q), np.random.default_rng(k))
        assert demo is not None, d.last_failure
        _check_demo(paper5r, demo)
        np.testing.assert_array_equal(demo.x0, paper5r.rest_state(q))


def test_spline_nominal_tracks_the_reference(planar2r):
    d = OMPLDemonstrator(planar2r)
    x0 = planar2r.rest_state(planar2r.init.center)
    demo = d.demonstrate(x0, np.random.default_rng(0))
    assert demo is not None, d.last_failure
    assert demo.stats["timing"] == "spline"
    n = planar2r.n_links
    # the reference starts at rest (xi_des(0) = xi(x0)); v sampled at the periods' middles keeps
    # the nominal within a milliradian of it, ending near the last waypoint, almost at rest
    np.testing.assert_allclose(demo.trajectory[0], planar2r.dynamics.xi(x0), atol=1e-12)
    end = demo.trajectory[-1]
    np.testing.assert_allclose(end[:n], demo.stats["waypoints"][-1], atol=1e-3)
    assert np.max(np.abs(end[n : 2 * n])) < 1e-2
    assert planar2r.goal_margin(end[:n]) > 0


def test_rest_to_rest_timing(paper5r):
    d = OMPLDemonstrator(paper5r, timing="rest_to_rest")
    demo = d.demonstrate(paper5r.rest_state(paper5r.init.center), np.random.default_rng(2))
    assert demo is not None, d.last_failure
    assert demo.stats["timing"] == "rest_to_rest"
    _check_demo(paper5r, demo)


def test_same_seed_same_signal(paper5r):
    x0 = paper5r.rest_state(paper5r.init.center)
    for planner in ("RRTConnect", "RRTstar"):
        d = OMPLDemonstrator(paper5r, planner)
        a = d.demonstrate(x0, np.random.default_rng(11))
        b = d.demonstrate(x0, np.random.default_rng(12))
        c = OMPLDemonstrator(paper5r, planner).demonstrate(x0, np.random.default_rng(11))
        assert a is not None and b is not None and c is not None
        np.testing.assert_array_equal(a.v, c.v)
        assert a.stats["seed"] == c.stats["seed"] != b.stats["seed"]
        assert not np.array_equal(a.v, b.v)
    # seed_offset gives another stream for the same rng
    e = OMPLDemonstrator(paper5r, seed_offset=1).demonstrate(x0, np.random.default_rng(11))
    assert e is not None and e.stats["seed"] != a.stats["seed"]


def test_a_path_hint_is_reused_when_it_holds_and_planned_around_when_not(paper5r):
    sc = paper5r
    d = OMPLDemonstrator(sc)
    first = d.demonstrate(sc.rest_state(sc.init.center), np.random.default_rng(4))
    assert first is not None, d.last_failure
    hint = np.array(first.stats["waypoints"])
    q = sc.init.sample(np.random.default_rng(5), 1).q[0]
    x0 = sc.rest_state(q)
    rng = np.random.default_rng(6)
    state = rng.bit_generator.state
    demo = d.demonstrate(x0, rng, path_hint=hint)
    assert demo is not None, d.last_failure
    st = demo.stats
    assert st["reused_path"] is True and st["planning_time"] == 0.0
    assert rng.bit_generator.state == state  # nothing planned, nothing drawn
    np.testing.assert_array_equal(demo.x0, x0)
    # the path from the new start, the hint's later waypoints unchanged
    np.testing.assert_array_equal(st["waypoints"][0], q)
    np.testing.assert_array_equal(np.array(st["waypoints"][1:]), hint[1:])
    _check_demo(sc, demo)  # certified from scratch like any other
    # a hint through an obstacle: planned as without one, from the same draws
    blocked = np.array([q, -q, hint[-1]])
    planned = d.demonstrate(x0, np.random.default_rng(6))
    again = d.demonstrate(x0, np.random.default_rng(6), path_hint=blocked)
    assert planned is not None and again is not None
    assert again.stats["reused_path"] is False and planned.stats.get("reused_path") is None
    assert "reused path: a segment collides" in again.stats["failed_attempts"][0]
    np.testing.assert_array_equal(again.v, planned.v)
    for bad, what in ((hint[:1], "K >= 2"), (hint[:, :2], "K >= 2"), (hint * np.nan, "finite")):
        with pytest.raises(ValueError, match=f"path_hint must be .*{what}"):
            d.demonstrate(x0, np.random.default_rng(0), path_hint=bad)


def test_inflation_schedule_uses_the_largest_clear_level(paper5r):
    """A start close to an obstacle plans with a smaller inflation; larger inflation keeps more
    clearance, which is what the certified radius is made of."""
    sc = paper5r
    gen = np.random.default_rng(3)
    starts = gen.uniform(sc.init.q_low, sc.init.q_high, size=(200, sc.n_links))
    start_clearance = sc.link_clearances(starts).min(axis=1)
    close = starts[int(np.argmin(np.where(start_clearance > 0.07, start_clearance, np.inf)))]
    wide = starts[int(np.argmax(start_clearance))]
    d = OMPLDemonstrator(sc, inflation=(0.2, 0.06))
    assert d.inflations == (0.2, 0.06)
    demo_close = d.demonstrate(sc.rest_state(close), np.random.default_rng(0))
    assert demo_close is not None and demo_close.stats["inflation"] == 0.06
    demo_wide = d.demonstrate(sc.rest_state(wide), np.random.default_rng(0))
    assert demo_wide is not None and demo_wide.stats["inflation"] == 0.2
    small = OMPLDemonstrator(sc, inflation=0.06).demonstrate(
        sc.rest_state(wide), np.random.default_rng(0)
    )
    assert small is not None
    assert _check_demo(sc, demo_wide).delta > _check_demo(sc, small).delta
    for bad in (0.0, -0.1, (0.1, 0.2), (), ("a",), float("nan")):
        with pytest.raises(ValueError, match="inflation"):
            OMPLDemonstrator(sc, inflation=bad)
    with pytest.raises(ValueError, match="goal_pool"):
        OMPLDemonstrator(sc, goal_pool=-1)


def test_goal_pool_is_shared_by_copies(paper5r):
    import pickle

    x0 = paper5r.rest_state(paper5r.init.center)
    d = OMPLDemonstrator(paper5r)
    a = d.goal_configurations(x0[:5], np.random.default_rng(1))
    clone = pickle.loads(pickle.dumps(OMPLDemonstrator(paper5r)))
    b = clone.goal_configurations(x0[:5], np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (d.goal_samples, 5)
    assert np.all(paper5r.goal_margin(a) > 0)
    # the nearest half first, nearest to q0 first
    dist = np.linalg.norm(a - x0[:5], axis=1)
    near = d.goal_samples - d.goal_samples // 2
    assert np.all(np.diff(dist[:near]) >= 0) and dist[:near].max() <= dist[near:].min() + 1e-12


def test_unknown_planner_lists_available(planar2r):
    with pytest.raises(ValueError, match="unknown planner 'NoSuchPlanner'") as info:
        OMPLDemonstrator(planar2r, "NoSuchPlanner")
    for name in PLANNERS:
        assert name in str(info.value)
    with pytest.raises(ValueError, match=r"available: .*RRT"):
        KinodynamicDemonstrator(planar2r, planner="SST")


def test_goal_inside_an_obstacle_returns_none(planar2r):
    goal = planar2r.goal
    with pytest.warns(ScenarioWarning, match="goal: lies inside the obstacles"):
        blocked = planar2r.replace(obstacles=(*planar2r.obstacles, Circle(goal.center, 0.2)))
    x0 = blocked.rest_state(blocked.init.center)
    # fresh inverse kinematics each attempt: every attempt at every inflation level is made
    d = OMPLDemonstrator(blocked, time_limit=0.2, attempts=2, goal_pool=0, inflation=(0.1, 0.02))
    assert d.demonstrate(x0, np.random.default_rng(0)) is None
    assert "no collision-free goal configuration" in d.last_failure
    for level in ("0.1", "0.02"):
        assert f"inflation {level} m, attempt 2/2" in d.last_failure
    # a fixed goal pool: one attempt per level (another would find the same empty pool)
    d = OMPLDemonstrator(blocked, time_limit=0.2, attempts=2)
    assert d.demonstrate(x0, np.random.default_rng(0)) is None
    assert "inflation 0.02 m, attempt 1/2" in d.last_failure
    assert "attempt 2/2" not in d.last_failure


def _walled_off(scenario):
    """Two radial walls through the base's neighbourhood that keep link 1 in the sector of
    angles (-2.0, 0.9) rad, from which the end-effector cannot reach the goal at 160 deg."""
    walls = [
        Segment(
            [0.1 * math.cos(a), 0.1 * math.sin(a)], [1.6 * math.cos(a), 1.6 * math.sin(a)], 0.02
        )
        for a in (0.9, -2.0)
    ]
    return scenario.replace(obstacles=(*scenario.obstacles, *walls))


def test_unreachable_goal_returns_none_and_the_loop_goes_on(planar2r):
    walled = _walled_off(planar2r)
    d = OMPLDemonstrator(walled, "RRTConnect", time_limit=0.2, attempts=1)
    x0 = walled.rest_state(walled.init.center)
    # goal configurations exist (link 1 on the far side of the walls), but no path does
    assert (
        sample_goal_configurations(
            walled,
            walled.init.center,
            np.random.default_rng(0),
            walled.link_half_widths + 0.02,
            4,
            0.5,
        ).shape[0]
        > 0
    )
    assert d.demonstrate(x0, np.random.default_rng(0)) is None
    assert "no exact solution within 0.2 s" in d.last_failure
    assert d.last_stats["planning_time"] >= 0.2
    # the same demonstrator goes on working on another task afterwards
    ok = OMPLDemonstrator(planar2r).demonstrate(x0, np.random.default_rng(0))
    assert ok is not None
    assert d.demonstrate(x0, np.random.default_rng(1)) is None


def test_joint_box_goal(planar2r):
    q_goal = np.array([1.95, 1.68])  # end-effector in the preset's goal disk, collision-free
    assert planar2r.in_goal(q_goal) and not planar2r.in_collision(q_goal)
    sc = planar2r.replace(goal=JointBoxGoal(q_goal - 0.1, q_goal + 0.1))
    d = OMPLDemonstrator(sc)
    demo = d.demonstrate(sc.rest_state(sc.init.center), np.random.default_rng(0))
    assert demo is not None, d.last_failure
    _check_demo(sc, demo)


def test_protocol_and_lazy_import(planar2r):
    assert isinstance(OMPLDemonstrator(planar2r), Demonstrator)
    assert isinstance(KinodynamicDemonstrator(planar2r), Demonstrator)
    code = "import sys, planners; assert 'ompl' not in sys.modules and 'numba' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
    import planners

    assert planners.OMPLDemonstrator is OMPLDemonstrator
    assert planners.KinodynamicDemonstrator is KinodynamicDemonstrator


def test_no_nanobind_leak_warnings_at_exit():
    code = textwrap.dedent(
        """
        import numpy as np
        from ej_gym.task.scenario import load_scenario
        from planners import KinodynamicDemonstrator, OMPLDemonstrator, SteeringDemonstrator
        sc = load_scenario("planar-2r")
        x0 = sc.rest_state(sc.init.center)
        assert OMPLDemonstrator(sc).demonstrate(x0, np.random.default_rng(0)) is not None
        k = KinodynamicDemonstrator(sc, time_limit=0.2)
        k.demonstrate(x0, np.random.default_rng(0))
        s = SteeringDemonstrator(sc, time_limit=2.0)
        assert s.demonstrate(x0, np.random.default_rng(0)) is not None
        print("planned")
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "planned" in proc.stdout
    assert "nanobind: leaked" not in proc.stderr
    assert "leaked" not in proc.stderr


# -- the kinodynamic demonstrator ----------------------------------------------------------


def test_kinodynamic_on_planar_2r(planar2r):
    d = KinodynamicDemonstrator(planar2r, time_limit=20.0)
    demo = d.demonstrate(planar2r.rest_state(planar2r.init.center), np.random.default_rng(1))
    assert demo is not None, d.last_failure
    cert = _check_demo(planar2r, demo)
    assert demo.stats["planner"] == "control.RRT"
    assert demo.stats["duration"] <= planar2r.t_max
    assert cert.arrival_time <= planar2r.t_max
    # after the planned motion the signal is the hold v = -K_0 q_h
    hold = -planar2r.design.K[:, 0] * np.asarray(demo.stats["hold_target"])
    np.testing.assert_allclose(demo.v[-1], hold)
    # seeded: solved within the time limit, the same rng gives the same signal
    again = d.demonstrate(planar2r.rest_state(planar2r.init.center), np.random.default_rng(1))
    assert again is not None
    np.testing.assert_array_equal(again.v, demo.v)


def test_kinodynamic_failure_is_reported(planar2r):
    walled = _walled_off(planar2r)
    d = KinodynamicDemonstrator(walled, time_limit=0.1)
    assert d.demonstrate(walled.rest_state(walled.init.center), np.random.default_rng(0)) is None
    assert "no exact solution within 0.1 s" in d.last_failure
    with pytest.raises(ValueError, match="control must be"):
        KinodynamicDemonstrator(planar2r, control="torque")


def test_settle_goal_distance(planar2r):
    d = KinodynamicDemonstrator(planar2r)
    q_goal = np.array([1.95, 1.68])
    goals = q_goal[None]
    at_rest = np.concatenate([q_goal, np.zeros(6)])
    assert d.goal_distance(at_rest, goals) == (0.0, -2)  # the hold where it stands
    far = np.concatenate([planar2r.init.center, np.zeros(6)])
    short, g = d.goal_distance(far, goals)
    assert short > 1 and g == -1  # not in Goal at all
    fast = at_rest.copy()
    fast[2:4] = 2.0  # 2 rad/s in the goal: the hold overshoots
    short, g = d.goal_distance(fast, goals)
    assert 0 < short <= 1 and g == -1


# -- kernels and smoothing -----------------------------------------------------------------


def test_kernels_match_the_scenario_geometry(paper5r):
    rng = np.random.default_rng(0)
    qs = rng.uniform(-math.pi, math.pi, size=(4000, paper5r.n_links))
    lengths = np.ascontiguousarray(paper5r.arm.link_lengths)
    w = np.ascontiguousarray(paper5r.link_half_widths)
    got = kn.batch_collides(qs, lengths, w, paper5r.world.table, paper5r.world.vertices)
    np.testing.assert_array_equal(got, paper5r.in_collision(qs))
    assert 0.05 < got.mean() < 0.95
    joints = np.empty((paper5r.n_links + 1, 2))
    kn.forward_kinematics(qs[0], lengths, joints)
    np.testing.assert_allclose(joints, paper5r.joint_positions(qs[0]), atol=1e-12)


def test_segment_check_is_conservative(paper5r):
    """A segment reported free with the widths increased by ``step / 2`` is free everywhere with
    the real widths (no point is more than ``step / 2`` from a checked configuration)."""
    rng = np.random.default_rng(1)
    lengths = np.ascontiguousarray(paper5r.arm.link_lengths)
    step = 0.02
    w = np.ascontiguousarray(paper5r.link_half_widths + step / 2)
    weights = kn.lever_weights(lengths)
    table, verts = paper5r.world.table, paper5r.world.vertices
    free = 0
    for _ in range(300):
        qa = rng.uniform(-1.5, 1.5, size=paper5r.n_links)
        qb = qa + rng.normal(scale=0.4, size=paper5r.n_links)
        if kn.segment_collides(qa, qb, step, weights, lengths, w, table, verts):
            continue
        free += 1
        dense = qa + np.linspace(0, 1, 2001)[:, None] * (qb - qa)
        assert not paper5r.in_collision(dense).any()
    assert free > 30


def test_segment_check_counts_samples_and_can_skip_the_start(paper5r):
    """``segment_check`` agrees with ``segment_collides``, checks ``m + 1 - first`` samples of a
    free segment (``m`` from the displacement bound, computed here independently), and skipping
    a free start changes nothing else."""
    rng = np.random.default_rng(2)
    lengths = np.ascontiguousarray(paper5r.arm.link_lengths)
    w = np.ascontiguousarray(paper5r.link_half_widths)
    weights = kn.lever_weights(lengths)
    table, verts = paper5r.world.table, paper5r.world.vertices
    step = 0.05
    seen = {True: 0, False: 0}
    for _ in range(200):
        qa = rng.uniform(-1.5, 1.5, size=paper5r.n_links)
        qb = qa + rng.normal(scale=0.3, size=paper5r.n_links)
        hit0, k0 = kn.segment_check(qa, qb, step, weights, lengths, w, table, verts, 0)
        assert hit0 == kn.segment_collides(qa, qb, step, weights, lengths, w, table, verts)
        m = max(1, math.ceil(float(np.sum(weights * np.abs(qb - qa))) / step))
        if not hit0:
            assert k0 == m + 1
        if paper5r.in_collision(qa[None])[0]:
            continue
        hit1, k1 = kn.segment_check(qa, qb, step, weights, lengths, w, table, verts, 1)
        assert hit1 == hit0
        assert k1 == k0 - 1
        seen[bool(hit0)] += 1
    assert seen[True] > 10 and seen[False] > 10


@pytest.mark.parametrize("planner", ["RRT", "RRTConnect"])
def test_compiled_motion_validator_keeps_half_the_inflation(paper5r, planner):
    """The raw path of RRT and RRTConnect (motions checked by one compiled call each) is free
    everywhere with the links inflated by half the inflation it was planned with."""
    demo = OMPLDemonstrator(paper5r, planner=planner, simplify=False, certify=False)
    lengths = np.ascontiguousarray(paper5r.arm.link_lengths)
    table, verts = paper5r.world.table, paper5r.world.vertices
    rng = np.random.default_rng(3)
    checked = 0
    for i in range(12):
        if checked == 2:
            break
        x0 = paper5r.rest_state(rng.uniform(paper5r.init.q_low, paper5r.init.q_high))
        d = demo.demonstrate(x0, np.random.default_rng(i))
        if d is None:
            continue
        path = np.asarray(d.stats["waypoints"])
        assert d.stats["validity_checks"] > 0
        w = np.ascontiguousarray(paper5r.link_half_widths + d.stats["inflation"] / 2)
        for qa, qb in itertools.pairwise(path):
            dense = np.ascontiguousarray(qa + np.linspace(0, 1, 401)[:, None] * (qb - qa))
            assert not kn.batch_collides(dense, lengths, w, table, verts).any()
        checked += 1
    assert checked == 2


def test_fit_rest_spline_limits_rest_and_interpolation():
    rng = np.random.default_rng(0)
    wp = np.cumsum(rng.uniform(-1, 1, size=(6, 3)), axis=0)
    vmax, amax = np.array([1.5, 1.0, 2.0]), np.array([3.0, 2.0, 4.0])
    ref = fit_rest_spline(wp, vmax, amax)
    t = np.linspace(0, ref.duration, 20001)
    r = ref.reference(t).reshape(-1, 5, 3)
    assert np.all(np.abs(r[:, 1]).max(axis=0) <= vmax * (1 + 1e-6))
    assert np.all(np.abs(r[:, 2]).max(axis=0) <= amax * (1 + 1e-6))
    # the binding limit is attained: the timing is tight
    peak_v = np.max(np.abs(r[:, 1]).max(axis=0) / vmax)
    ratio = max(peak_v, np.sqrt(np.max(np.abs(r[:, 2]).max(axis=0) / amax)))
    assert ratio > 0.99
    for end in (0, -1):
        np.testing.assert_allclose(r[end, 1:4], 0.0, atol=1e-9)
    np.testing.assert_allclose(ref.positions(ref.knots), wp, atol=1e-9)
    after = ref.reference(np.array([ref.duration + 1.0])).reshape(5, 3)
    np.testing.assert_allclose(after[0], wp[-1], atol=1e-12)
    np.testing.assert_array_equal(after[1:], 0.0)


def test_two_waypoint_spline_is_the_smootherstep():
    wp = np.array([[0.0, 1.0], [1.0, -1.0]])
    ref = fit_rest_spline(wp, 1.5, 3.0)
    t = np.linspace(0, ref.duration, 101)
    np.testing.assert_allclose(
        ref.reference(t), rest_to_rest(wp[0], wp[1], ref.duration, t), atol=1e-9
    )


def test_shortcut_and_redundant_points():
    path = np.array([[0, 0], [0.5, 0], [1, 0], [1, 0], [1, 1], [0, 1], [0, 2]], dtype=float)
    np.testing.assert_array_equal(remove_redundant(path), [[0, 0], [1, 0], [1, 1], [0, 1], [0, 2]])

    def free(a, b):  # a wall on x < 0.5 for 0.4 < y < 0.6 makes shortcuts that cross it invalid
        s = np.linspace(0, 1, 201)[:, None]
        p = a + s * (b - a)
        return bool(np.any((p[:, 0] < 0.5) & (np.abs(p[:, 1] - 0.5) < 0.1)))

    short, accepted = shortcut_path(path, free, np.random.default_rng(0), 100)
    np.testing.assert_array_equal(short[0], path[0])
    np.testing.assert_array_equal(short[-1], path[-1])
    assert accepted > 0
    assert path_length(short) < path_length(path) - 0.5
    for a, b in itertools.pairwise(short):
        assert not free(a, b)
    again, _ = shortcut_path(path, free, np.random.default_rng(0), 100)
    np.testing.assert_array_equal(short, again)


def test_make_demonstrator_passes_certify_where_it_is_an_option(paper5r):
    """``ej-gym synthesize`` builds its demonstrator without the demonstrator's own certificate
    (synthesis certifies each demonstration in full); a demonstrator without the option is
    built as usual."""
    from ej_gym.cli.common import make_demonstrator

    assert make_demonstrator("rrt", paper5r, certify=False)[0].certify is False
    assert make_demonstrator("rrt", paper5r)[0].certify is True
    witness, _ = make_demonstrator("witness", paper5r, certify=False)
    assert witness is not None
