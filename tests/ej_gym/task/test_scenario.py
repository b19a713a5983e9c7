"""Scenario: presets and their documented properties, round trips, every error path, overrides."""

from __future__ import annotations

import dataclasses
import itertools
import math
import pickle
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import ej_gym
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.waypoints import witness_demonstration
from ej_gym.model.dynamics import joint_positions
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ArmParameters, arm_preset, uniform_arm
from ej_gym.task.geometry import Circle, DiskRegion, Polygon, PolygonRegion, Segment
from ej_gym.task.scenario import (
    DESIGN_OPTIONS,
    SCENARIO_PRESETS,
    DesignSpec,
    InitSet,
    JointBoxGoal,
    Scenario,
    ScenarioError,
    ScenarioWarning,
    load_scenario,
    scenario_preset_path,
)
from ej_gym.task.scenario_toml import toml_dumps

# The documented figures (module docstring and preset files): ball fraction at the Init centre.
CENTRE_FRACTION = {
    "paper-5r": 0.115,
    "planar-2r": 0.165,
    "planar-3r": 0.146,
    "planar-10r": 0.102,
    "planar-20r": 0.099,
    "planar-30r": 0.017,
}
# The witness path: arcs (phi0 rad, kappa rad/m); start = Init centre, end = goal configuration.
WITNESS = [(-0.9, 0.8), (-1.35, 2.6), (-1.2, 2.65), (0.3, 2.55), (1.2, 2.1)]
GOAL_ARC = WITNESS[-1]


def arc_config(lengths: np.ndarray, phi0: float, kappa: float) -> np.ndarray:
    """Joint angles of the arm tracing the arc: link k points along ``phi0 + kappa * s_k``."""
    mid = np.cumsum(lengths) - 0.5 * lengths
    return np.diff(np.concatenate([[0.0], phi0 + kappa * mid]))


def line(qa: np.ndarray, qb: np.ndarray, step: float = 2e-3) -> np.ndarray:
    """Dense straight line in joint space (max joint change ``step`` rad between samples)."""
    m = int(np.ceil(np.abs(qb - qa).max() / step)) + 1
    return qa + np.linspace(0.0, 1.0, m)[:, None] * (qb - qa)


def box_points(init: InitSet, rng: np.random.Generator, m: int = 20000) -> np.ndarray:
    """Random points, random points on the faces, and corners (all if N <= 12) of the box."""
    n = init.n_joints
    lo, hi = init.q_low, init.q_high
    inside = init.sample(rng, m).q
    faces = init.sample(rng, m).q
    idx = rng.integers(0, n, m)
    faces[np.arange(m), idx] = np.where(rng.integers(0, 2, m) == 1, hi[idx], lo[idx])
    if n <= 12:
        bits = np.array(np.meshgrid(*[[0, 1]] * n, indexing="ij")).reshape(n, -1).T
    else:
        bits = rng.integers(0, 2, size=(8192, n))
    return np.concatenate([inside, faces, lo + bits * (hi - lo)])


@pytest.fixture(scope="module", params=SCENARIO_PRESETS)
def preset(request: pytest.FixtureRequest) -> Scenario:
    return load_scenario(request.param)


# ---------------------------------------------------------------------------------------------
# presets
# ---------------------------------------------------------------------------------------------


def test_preset_list_matches_shipped_files() -> None:
    shipped = {p.stem for p in scenario_preset_path("paper-5r").parent.glob("*.toml")}
    assert shipped == set(SCENARIO_PRESETS)


def test_preset_basics(preset: Scenario) -> None:
    assert preset.name in SCENARIO_PRESETS
    assert preset.arm == arm_preset(preset.name)
    assert math.isclose(preset.reach, 1.5)
    assert len(preset.obstacles) >= 3
    assert {type(ob) for ob in preset.obstacles} == {Circle, Polygon, Segment}
    assert isinstance(preset.goal, DiskRegion)
    assert preset.design_spec == DesignSpec("sdp", 0.5, {"gain_bound": 10.0})
    assert preset.control_period == 0.02 and preset.t_max == 8.0 and preset.max_steps == 400
    assert preset.torque_limits is None and not preset.init.has_velocity
    assert preset.description
    for name in ("link_half_widths", "action_scale", "max_joint_speed", "max_joint_acceleration"):
        assert getattr(preset, name).shape == (preset.n_links,)


def test_preset_init_box_is_collision_free(preset: Scenario) -> None:
    pts = box_points(preset.init, np.random.default_rng(1))
    assert preset.link_clearances(pts).min() > 0.04  # documented: >= 5 cm on 10^6 samples
    assert not preset.in_goal(pts).any()


def test_preset_straight_line_to_goal_collides(preset: Scenario) -> None:
    q_goal = arc_config(preset.arm.link_lengths, *GOAL_ARC)
    assert preset.in_goal(q_goal) and not preset.in_collision(q_goal)
    assert preset.in_collision(line(preset.init.center, q_goal)).any()


def test_paper_straight_line_collides_for_sampled_goal_configurations(paper: Scenario) -> None:
    rng = np.random.default_rng(0)
    q0 = paper.init.center
    qs = rng.uniform(-np.pi, np.pi, size=(100_000, 5))
    qs[:, 0] = rng.uniform(q0[0] - 2 * np.pi, q0[0] + 2 * np.pi, size=100_000)
    goals = qs[paper.in_goal(qs) & ~paper.in_collision(qs)]
    assert len(goals) > 200
    s = np.linspace(0.0, 1.0, 1001)[:, None, None]
    lines = q0 + s * (goals - q0)  # (1001, M, 5)
    assert paper.in_collision(lines).any(axis=0).all()


def test_preset_witness_path_is_free_and_fits_the_limits(preset: Scenario) -> None:
    """A collision-free path exists; run rest-to-rest within the limits it fits t_max and the
    action range (smootherstep segments, v = q'''' - K xi)."""
    lengths = preset.arm.link_lengths
    waypoints = [arc_config(lengths, *w) for w in WITNESS]
    assert np.allclose(waypoints[0], preset.init.center, atol=5e-4)
    assert preset.in_goal(waypoints[-1])
    coeffs = np.array([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])
    tau = np.linspace(0.0, 1.0, 801)
    derivs = []
    for _ in range(5):
        derivs.append(np.polynomial.polynomial.polyval(tau, coeffs))
        coeffs = np.polynomial.polynomial.polyder(coeffs)
    peak = [np.abs(d).max() for d in derivs]
    k = preset.design.K
    total, v_peak = 0.0, 0.0
    for qa, qb in itertools.pairwise(waypoints):
        assert not preset.in_collision(line(qa, qb)).any()
        delta = qb - qa
        duration = max(
            (peak[1] * np.abs(delta) / preset.max_joint_speed).max(),
            np.sqrt(peak[2] * np.abs(delta) / preset.max_joint_acceleration).max(),
        )
        total += duration
        xi = [qa + np.outer(derivs[0], delta)]
        xi += [np.outer(derivs[j], delta) / duration**j for j in (1, 2, 3)]
        v = np.outer(derivs[4], delta) / duration**4 - sum(k[:, j] * xi[j] for j in range(4))
        v_peak = max(v_peak, float((np.abs(v) / preset.action_scale).max()))
    assert total < preset.t_max
    assert v_peak < 1.0


def test_preset_witness_demonstration_is_certified(preset: Scenario) -> None:
    """The witness demonstration from the Init centre certifies a ball and a box about the centre
    (the nominal reaches the Goal within t_max), and its nominal, checked with the scenario's own
    geometry, is collision-free up to the arrival and in the Goal there."""
    x0, v = witness_demonstration(preset)
    assert np.allclose(x0[: preset.n_links], preset.init.center)
    cert = certify_rollout(preset, x0, v)
    assert cert.valid and cert.delta > 0.0
    assert cert.arrival_time is not None and cert.arrival_time <= preset.t_max
    assert cert.box is not None and cert.box.shape == (preset.n_links,)
    assert np.all(cert.box > 0.0)
    assert np.all(cert.box <= 0.5 * (preset.init.q_high - preset.init.q_low) * (1 + 1e-12))
    upto = cert.times <= cert.arrival_time + 1e-12
    q = cert.nominal_xi[upto, : preset.n_links]
    assert preset.link_clearances(q).min() > 0.0
    assert preset.in_goal(q[-1])


def test_action_scale_covers_the_documented_range(preset: Scenario) -> None:
    k = np.abs(preset.design.K)
    need = (
        k[:, 0] * np.pi
        + k[:, 1] * preset.max_joint_speed
        + k[:, 2] * (preset.max_joint_acceleration)
    )
    assert np.all(preset.action_scale >= need)


def test_preset_ball_fraction_bound(preset: Scenario) -> None:
    fraction = float(preset.ball_fraction_bound())
    assert fraction <= 0.25
    assert fraction == pytest.approx(CENTRE_FRACTION[preset.name], abs=5e-4)
    # the formula, by hand
    n = preset.n_links
    delta = float(preset.lever_radius_bound(preset.init.center))
    p11 = preset.design.P[:, 0, 0]
    v_n = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
    volume = v_n * delta**n / np.prod(np.sqrt(p11))
    assert fraction == pytest.approx(volume / preset.init.volume, rel=1e-9)


def test_lever_bound_by_hand_and_below_the_nearest_collision(paper: Scenario) -> None:
    q0 = paper.init.center
    lengths = paper.arm.link_lengths
    g = paper.design.joint_deviation_gain
    c = paper.link_clearances(q0)
    by_hand = min(
        c[k] / math.sqrt(sum((lengths[j : k + 1].sum() * g[j]) ** 2 for j in range(k + 1)))
        for k in range(5)
    )
    delta = float(paper.lever_radius_bound(q0))
    assert delta == pytest.approx(by_hand, rel=1e-6)
    # Soundness of the lever inequality: no rest configuration within psi <= delta collides,
    # neither does any configuration of the ball's projection |dq_j| <= g_j psi_j.
    rng = np.random.default_rng(3)
    u = rng.normal(size=(20000, 5))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = rng.uniform(0.0, 1.0, size=(20000, 1)) ** (1 / 5)
    for scale in (1.0 / np.sqrt(paper.design.P[:, 0, 0]), g):
        assert not paper.in_collision(q0 + delta * r * u * scale).any()
        assert not paper.in_collision(q0 + delta * u * scale).any()  # the boundary
    # and it is not vacuous: turning joint 1 towards the post collides within psi = 2 delta
    e1 = np.zeros(5)
    e1[0] = -2.0 * delta / math.sqrt(paper.design.P[0, 0, 0])
    assert paper.in_collision(q0 + np.linspace(0.0, 1.0, 2001)[:, None] * e1).any()


def test_ball_fraction_edge_cases(paper: Scenario) -> None:
    free = paper.with_overrides(obstacles=False)
    assert np.isinf(free.lever_radius_bound(free.init.center))
    assert np.isinf(free.ball_fraction_bound())
    q = paper.init.center.copy()
    assert paper.lever_radius_bound(np.stack([q, q]))[0] == paper.lever_radius_bound(q)


def test_design_is_built_once_and_shared(paper: Scenario) -> None:
    assert isinstance(paper.design, LinearDesign) and paper.design.method == "sdp"
    assert paper.design is paper.design
    assert load_scenario("paper-5r").design is paper.design  # cached per (spec, n_links)
    assert paper.design.alpha == 0.5
    assert paper.design.overshoot_factor[0] == pytest.approx(1.186, abs=1e-3)


def test_states_and_geometry_helpers(paper: Scenario) -> None:
    q = paper.init.center
    x = paper.rest_state(q)
    assert np.allclose(x, paper.dynamics.rest_state(q))
    assert np.allclose(paper.dynamics.xi(x), np.concatenate([q, np.zeros(15)]), atol=1e-12)
    dq = np.full(5, 0.1)
    xi = paper.dynamics.xi(paper.initial_state(q, dq))
    assert np.allclose(xi, np.concatenate([q, dq, np.zeros(10)]), atol=1e-10)
    batch = paper.init.sample(0, (3, 4)).q
    assert paper.link_clearances(batch).shape == (3, 4, 5)
    assert paper.in_collision(batch).shape == (3, 4)
    assert np.allclose(paper.end_effector(q), joint_positions(q, paper.arm.link_lengths)[-1])
    assert paper.goal_margin(q) < 0 and not paper.in_goal(q)


# ---------------------------------------------------------------------------------------------
# Init, goals and the design spec
# ---------------------------------------------------------------------------------------------


def test_init_set() -> None:
    init = InitSet([0.0, -1.0], [1.0, 1.0])
    assert init.n_joints == 2 and not init.has_velocity
    assert np.allclose(init.center, [0.5, 0.0]) and init.volume == 2.0
    assert np.allclose(init.half_widths, [0.5, 1.0])
    assert init.contains([0.5, 0.5]) and not init.contains([1.5, 0.0])
    assert not init.contains([0.5, 0.5], dq=[0.1, 0.0])
    sample = init.sample(np.random.default_rng(0), 1000)
    assert sample.q.shape == (1000, 2) and np.all(sample.dq == 0) and init.contains(sample.q).all()
    assert init.sample(0).q.shape == (2,)
    moving = InitSet([0.0, 0.0], [1.0, 1.0], dq_low=[-0.1, -0.1], dq_high=[0.1, 0.2])
    s = moving.sample(1, 500)
    assert moving.has_velocity and moving.contains(s.q, s.dq).all()
    assert moving.contains([0.5, 0.5]) and not moving.contains([0.5, 0.5], [0.0, 0.3])
    assert InitSet.from_dict(moving.to_dict()) == moving and hash(moving) == hash(moving)
    fixed = InitSet([0.0, 1.0], [0.0, 2.0])
    assert fixed.volume == 0.0


def test_joint_box_goal_margin() -> None:
    goal = JointBoxGoal([0.0, 0.0], [1.0, 2.0])
    assert goal.margin([0.5, 1.0]) == pytest.approx(0.5)
    assert goal.margin([0.1, 1.0]) == pytest.approx(0.1)
    assert goal.margin([1.5, 3.0]) == pytest.approx(-1.0)  # minus the max-norm distance
    assert goal.contains([1.0, 2.0]) and not goal.contains([1.0, 2.1])
    assert np.allclose(goal.center, [0.5, 1.0])


def test_joint_box_goal_scenario(paper: Scenario) -> None:
    q_goal = arc_config(paper.arm.link_lengths, *GOAL_ARC)
    s = paper.replace(goal=JointBoxGoal(q_goal - 0.05, q_goal + 0.05))
    assert s.in_goal(q_goal) and not s.in_goal(s.init.center)
    assert s.goal_margin(q_goal) == pytest.approx(0.05)
    assert Scenario.from_dict(s.to_dict()) == s


def test_polygon_goal_scenario(paper: Scenario) -> None:
    c = paper.goal.center
    square = c + 0.1 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    s = paper.replace(goal=PolygonRegion(square))
    q_goal = arc_config(paper.arm.link_lengths, *GOAL_ARC)
    assert s.in_goal(q_goal)
    assert Scenario.from_toml(s.to_toml()) == s


def test_design_spec_methods() -> None:
    lqr = DesignSpec("lqr", 0.0, {"Q": [1, 1, 1, 1], "R": 2.0})
    assert lqr.build(3).method == "lqr" and lqr.build(3).n_links == 3
    place = DesignSpec("place", 0.5, {"poles": [-2, -3, [-4, 1], [-4, -1]]})
    assert np.allclose(np.sort(place.build(2).closed_loop_poles[0].real), [-4, -4, -3, -2])
    assert DesignSpec.from_dict(place.to_dict()) == place
    assert hash(place) == hash(DesignSpec.from_dict(place.to_dict()))
    assert DesignSpec() == DesignSpec("sdp", 0.5) != DesignSpec("sdp", 0.4)


# ---------------------------------------------------------------------------------------------
# round trips and the TOML writer
# ---------------------------------------------------------------------------------------------


def test_round_trips(preset: Scenario, tmp_path: Path) -> None:
    assert Scenario.from_dict(preset.to_dict()) == preset
    path = preset.save(tmp_path / "copy.toml")
    again = load_scenario(path)
    assert again == preset and again.fingerprint() == preset.fingerprint()
    assert load_scenario(str(path)) == preset
    assert hash(again) == hash(preset)
    unpickled = pickle.loads(pickle.dumps(preset))
    assert unpickled == preset and unpickled.design == preset.design


def test_round_trip_with_optional_fields(paper: Scenario) -> None:
    s = paper.replace(
        torque_limits=np.full(5, 20.0),
        init=InitSet(paper.init.q_low, paper.init.q_high, [-0.1] * 5, [0.1] * 5),
        design_spec=DesignSpec(
            "lqr", 0.5, {"Q": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 3, 0], [0, 0, 0, 4]]}
        ),
        description="multi\nline 'quoted' \"text\" with \\ and unicode \u00b5",
        obstacles=(),
    )
    back = Scenario.from_toml(s.to_toml())
    assert back == s and back.description == s.description
    assert back.to_dict() == s.to_dict()


def test_fingerprint_changes_with_content(paper: Scenario) -> None:
    assert paper.replace(t_max=7.0).fingerprint() != paper.fingerprint()
    assert paper.replace(name="x") != paper


@pytest.mark.parametrize(
    "value",
    [
        0.1 + 0.2,
        1e-300,
        1e16,
        -0.0,
        5e-324,
        123456789.123456789,
        7,
        True,
        "plain",
        "line\nbreak",
        "ends with '",
        "has ''' triple",
        'quote " and \\ backslash \t tab \x01 control',
        [],
        [[1.0, 2], [], [True, "x"]],
    ],
)
def test_toml_writer_round_trip(value: object) -> None:
    data = {"v": value, "weird key": 1, "table": {"x": value, "sub": {"y": 1}}, "arr": [{"a": 1}]}
    back = tomllib.loads(toml_dumps(data))
    assert back == data
    if isinstance(value, float):
        assert math.copysign(1.0, back["v"]) == math.copysign(1.0, value)


def test_toml_writer_is_tomli_w() -> None:
    import tomli_w

    data = load_scenario("paper-5r").to_dict()
    assert toml_dumps(data) == tomli_w.dumps(data)  # the writer paired with tomllib, not our own
    assert toml_dumps({"a": np.arange(3), "b": np.float64(0.1)}) == tomli_w.dumps(
        {"a": [0, 1, 2], "b": 0.1}
    )


def test_toml_writer_skips_none_and_refuses_unknown_types() -> None:
    assert tomllib.loads(toml_dumps({"a": None, "b": 1})) == {"b": 1}
    with pytest.raises(TypeError, match="cannot write"):
        toml_dumps({"a": object()})


# ---------------------------------------------------------------------------------------------
# error paths
# ---------------------------------------------------------------------------------------------


def _edit(path: Path, old: str, new: str) -> str:
    text = path.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


PAPER = scenario_preset_path("paper-5r")


@pytest.mark.parametrize(
    ("old", "new", "field", "reason"),
    [
        ("t_max = 8.0", "t_maxx = 8.0", "t_maxx", "unknown field"),
        ("q_low = [", "q_lo = [", "init.q_lo", "unknown field"),
        ("radius = 0.12", "radiuss = 0.12", "goal.radiuss", "unknown field"),
        (
            "vertices = [[0.244, 0.875]",
            "vertice = [[0.244, 0.875]",
            "obstacles[1].vertice",
            "unknown field",
        ),
        ("gain_bound = 10.0", "gain_bond = 10.0", "design_spec.gain_bond", "unknown option"),
        (
            'preset = "paper-5r"',
            'preset = "paper-5r"\nlink_lenghts = [1, 1, 1, 1, 1]',
            "arm.link_lenghts",
            "unknown field",
        ),
        ('preset = "paper-5r"', 'preset = "paper-6r"', "arm.preset", "unknown arm preset"),
        (
            'preset = "paper-5r"',
            'preset = "paper-5r"\nlink_lengths = [1, 1, 1, 1]',
            "arm.link_masses",
            "has 5 entries but link_lengths has 4",
        ),
        (
            "link_half_widths = [0.04, 0.035, 0.03, 0.025, 0.02]",
            "link_half_widths = [0.04, 0.035, 0.03, 0.025]",
            "link_half_widths",
            "has 4 entries but the arm has 5 links",
        ),
        (
            "link_half_widths = [0.04, 0.035,",
            "link_half_widths = [-0.04, 0.035,",
            "link_half_widths",
            "must be > 0",
        ),
        (
            "q_low = [-0.89, 0.1, 0.01, -0.08, -0.22]\nq_high = [-0.59, 0.5, 0.51, 0.52, 0.58]",
            "q_low = [-0.89, 0.1, 0.01, -0.08]\nq_high = [-0.59, 0.5, 0.51, 0.52]",
            "init.q_low",
            "has 4 entries but the arm has 5 links",
        ),
        ("q_low = [-0.89,", "q_low = [-0.5,", "init.q_low", "exceeds q_high at joint 1"),
        ("q_low = [-0.89,", "q_low = [nan,", "init.q_low", "must be finite"),
        ("t_max = 8.0", "t_max = nan", "t_max", "must be finite"),
        ("t_max = 8.0", "t_max = true", "t_max", "must be a real number"),
        ("t_max = 8.0", "t_max = 0.01", "t_max", "must exceed control_period"),
        ("control_period = 0.02", "control_period = -0.02", "control_period", "must be > 0"),
        ("action_scale = 4000.0", "action_scale = [4000.0, nan]", "action_scale", "has 2 entries"),
        ("action_scale = 4000.0", "action_scale = nan", "action_scale", "must be finite"),
        ("action_scale = 4000.0", 'action_scale = "big"', "action_scale", "not a numeric"),
        ("radius = 0.12", "", "goal.radius", "missing"),
        (
            "center = [0.804, 0.675]\nradius = 0.17",
            "center = [0.804, 0.675]\nradius = -0.17",
            "obstacles[0].radius",
            "must be > 0",
        ),
        (
            "center = [0.804, 0.675]",
            "center = [0.804, 0.675, 1.0]",
            "obstacles[0].center",
            "must have shape (2,)",
        ),
        ('type = "circle"', 'type = "blob"', "obstacles[0].type", "unknown obstacle type"),
        (
            "vertices = [[0.244, 0.875], [0.321, 1.419], [0.083, 1.453], [0.006, 0.908]]",
            "vertices = [[0.244, 0.875], [0.321, 1.419]]",
            "obstacles[1].vertices",
            "at least 3 vertices",
        ),
        (
            "center = [-0.94, 0.342]",
            "center = [3.0, 0.0]",
            "goal",
            "unreachable: its nearest point is 2.88 m from the base, beyond the arm's reach of 1.5",
        ),
        ("radius = 0.12", "radius = 0.0", "goal.radius", "must be > 0"),
        ('type = "disk"', 'type = "donut"', "goal.type", "unknown goal type"),
        ('method = "sdp"', 'method = "hinf"', "design_spec.method", "must be one of"),
        ("alpha = 0.5", "alpha = -1.0", "design_spec.alpha", "must be > 0"),
        ("gain_bound = 10.0", "gain_bound = 0.1", "design_spec.gain_bound", "must be > alpha"),
        (
            'method = "sdp"\nalpha = 0.5\ngain_bound = 10.0',
            'method = "place"\nalpha = 0.5',
            "design_spec.poles",
            "required for method 'place'",
        ),
        # the Init centre collides with a new obstacle on the first link
        (
            "[[obstacles]]  # circle",
            '[[obstacles]]\ntype = "circle"\ncenter = [0.2, -0.2]\n'
            "radius = 0.1\n\n[[obstacles]]  # circle",
            "init",
            "collides: link 1 meets obstacles[0]",
        ),
        # the goal moved onto the Init centre's end-effector
        (
            "center = [-0.94, 0.342]\nradius = 0.12",
            "center = [1.352, -0.419]\nradius = 0.2",
            "init",
            "is already in the goal",
        ),
    ],
)
def test_file_errors_name_file_field_and_reason(
    tmp_path: Path, old: str, new: str, field: str, reason: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_edit(PAPER, old, new))
    pattern = f"^{re.escape(str(path))}: {re.escape(field)}: .*{re.escape(reason)}"
    with pytest.raises(ValueError, match=pattern) as info:
        load_scenario(path)
    assert isinstance(info.value, ScenarioError)
    assert info.value.source == str(path) and info.value.field == field
    assert str(pickle.loads(pickle.dumps(info.value))) == str(info.value)  # crosses processes


def test_explicit_arm_in_toml(paper: Scenario) -> None:
    data = paper.to_dict()
    assert Scenario.from_dict(data).arm == paper.arm  # explicit arrays
    data["arm"] = {"preset": "paper-5r", "gravity": 9.81}
    assert Scenario.from_dict(data).arm.gravity == 9.81
    del data["arm"]["preset"]
    with pytest.raises(ScenarioError, match=r"^Scenario: arm.link_lengths, arm.link_masses, "):
        Scenario.from_dict(data)


def test_malformed_toml_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nt_max = = 8\n')
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: malformed TOML: .*line 2"):
        load_scenario(path)


def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(
        ValueError,
        match=r"unknown preset 'paper-5' \(did you mean 'paper-5r'\?\); known: paper-5r, planar-2r",
    ):
        load_scenario("paper-5")
    with pytest.raises(FileNotFoundError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(FileNotFoundError):
        load_scenario(str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError, match=r"^<string>: malformed TOML"):
        Scenario.from_toml("= 1")
    with pytest.raises(ValueError, match=r"^<string>: name, arm, init, goal: missing$"):
        Scenario.from_toml("")


def test_python_construction_errors(paper: Scenario) -> None:
    with pytest.raises(ValueError, match=r"^Scenario: init: must be an InitSet"):
        paper.replace(init={"q_low": [0] * 5, "q_high": [0] * 5})
    with pytest.raises(ValueError, match=r"^Scenario: goal: must be a DiskRegion"):
        paper.replace(goal=None)
    with pytest.raises(ValueError, match=r"^Scenario: goal.q_low: has 2 entries"):
        paper.replace(goal=JointBoxGoal([0, 0], [1, 1]))
    with pytest.raises(ValueError, match=r"^Scenario: obstacles\[1\]: must be a Circle"):
        paper.replace(obstacles=(paper.obstacles[0], "wall"))
    with pytest.raises(ValueError, match=r"^Scenario: name: must be a non-empty string"):
        paper.replace(name=" ")
    with pytest.raises(ValueError, match=r"^Scenario: torque_limits: every entry must be > 0"):
        paper.replace(torque_limits=[1, 1, 1, 1, 0])
    with pytest.raises(ValueError, match=r"^Scenario: max_joint_acceleration: must be a 1-D"):
        paper.replace(max_joint_acceleration=np.ones((5, 1)))
    with pytest.raises(ValueError, match=r"^Scenario: design_spec: must be a DesignSpec"):
        paper.replace(design_spec="sdp")
    with pytest.raises(ValueError, match=r"^Scenario: goal: unreachable: its farthest point"):
        # a 2-link arm with links 1.0 and 0.2 cannot bring its tip within 0.8 m of the base
        arm = uniform_arm(2).replace(link_lengths=np.array([1.0, 0.2]))
        two = load_scenario("planar-2r")
        two.replace(arm=arm, goal=DiskRegion([0.1, 0.1], 0.1), obstacles=())


def test_component_errors() -> None:
    with pytest.raises(ValueError, match=r"^InitSet: q_high: has 1 entries but q_low has 2"):
        InitSet([0, 0], [1])
    with pytest.raises(ValueError, match=r"^InitSet: dq_high: dq_low and dq_high"):
        InitSet([0], [1], dq_low=[0])
    with pytest.raises(ValueError, match=r"^InitSet: dq_low: exceeds dq_high"):
        InitSet([0], [1], dq_low=[1], dq_high=[0])
    with pytest.raises(ValueError, match=r"^InitSet: q_low: not a numeric array"):
        InitSet([True], [1])
    with pytest.raises(ValueError, match=r"^InitSet: q_lo: unknown field"):
        InitSet.from_dict({"q_lo": [0], "q_high": [1]})
    with pytest.raises(ValueError, match=r"^JointBoxGoal: q_low: must be < q_high"):
        JointBoxGoal([0, 1], [1, 1])
    with pytest.raises(ValueError, match=r"^DesignSpec: Q: unknown option for method 'sdp'"):
        DesignSpec("sdp", 0.5, {"Q": [1, 1, 1, 1]})
    with pytest.raises(ValueError, match=r"^DesignSpec: alpha: must be > 0 for method 'sdp'"):
        DesignSpec("sdp", 0.0)
    with pytest.raises(ValueError, match=r"^DesignSpec: poles: every pole needs real part"):
        DesignSpec("place", 1.0, {"poles": [-2, -3, -4, -0.5]})
    with pytest.raises(ValueError, match=r"^DesignSpec: poles: must be 4 poles"):
        DesignSpec("place", 0.5, {"poles": [-2, -3]})
    with pytest.raises(ValueError, match=r"^DesignSpec: Q: must be 4 finite diagonal"):
        DesignSpec("lqr", 0.5, {"Q": [1, 2]})
    with pytest.raises(ValueError, match=r"^DesignSpec: R: must be > 0"):
        DesignSpec("lqr", 0.5, {"R": 0})


def test_design_build_error_is_reported(paper: Scenario) -> None:
    spec = DesignSpec("place", 0.5, {"poles": [-2, -3, [-4, 1], [-4, 1]]})  # not conjugate
    bad = paper.replace(design_spec=spec)  # the spec's cheap checks pass; the build fails
    with pytest.raises(ValueError, match=r"^Scenario: design_spec: .*conjugate pairs"):
        _ = bad.design


# ---------------------------------------------------------------------------------------------
# overrides
# ---------------------------------------------------------------------------------------------


def test_override_n_links(paper: Scenario) -> None:
    ten = paper.with_overrides(n_links=10)
    assert ten.n_links == 10 and ten.name == "paper-5r[n_links=10]"
    assert math.isclose(ten.reach, paper.reach)
    assert math.isclose(ten.arm.link_masses.sum(), paper.arm.link_masses.sum())
    assert ten.link_half_widths.shape == (10,) and ten.action_scale.shape == (10,)
    assert ten.link_half_widths.max() <= 0.04 and ten.link_half_widths.min() >= 0.02
    assert ten.goal == paper.goal and ten.obstacles == paper.obstacles
    # the new Init centre traces the old shape: the joints lie on the old polyline
    old_tip = paper.end_effector(paper.init.center)
    assert np.linalg.norm(ten.end_effector(ten.init.center) - old_tip) < 0.02
    # the half-widths keep their sum
    assert ten.init.half_widths.sum() == pytest.approx(paper.init.half_widths.sum(), rel=0.1)
    assert ten.design.n_links == 10
    assert paper.with_overrides(n_links=5) == paper


def test_override_n_links_velocity_box_and_per_link_changes(paper: Scenario) -> None:
    moving = paper.replace(init=InitSet(paper.init.q_low, paper.init.q_high, [-0.5] * 5, [0.5] * 5))
    twenty = moving.with_overrides(n_links=20, action_scale=3000.0, torque_limits=None)
    assert twenty.init.has_velocity
    assert np.allclose(twenty.init.dq_high, 0.5 * 5 / 20)
    assert np.all(twenty.action_scale == 3000.0)


def test_override_obstacles_and_timing(paper: Scenario) -> None:
    free = paper.with_overrides(obstacles=False, t_max=6.0, control_period=0.01)
    assert free.obstacles == () and len(free.world) == 0 and free.name == "paper-5r[no obstacles]"
    assert free.max_steps == 600
    assert not free.in_collision(arc_config(paper.arm.link_lengths, 0.0, 0.0))
    one = paper.with_overrides(obstacles=[{"type": "circle", "center": [0.8, 0.7], "radius": 0.1}])
    assert one.obstacles == (Circle([0.8, 0.7], 0.1),)


def test_invalid_overrides_are_rejected(paper: Scenario) -> None:
    with pytest.raises(ValueError, match=r"^Scenario: t_max: must exceed control_period"):
        paper.with_overrides(control_period=9.0)
    with pytest.raises(ValueError, match=r"^Scenario: n_links: must be a positive integer"):
        paper.with_overrides(n_links=0)
    with pytest.raises(ValueError, match=r"^Scenario: obstacles\[0\].radius: must be > 0"):
        paper.with_overrides(obstacles=[{"type": "circle", "center": [1, 1], "radius": -1}])
    with pytest.raises(ValueError, match=r"^Scenario: init: .* collides"):
        paper.with_overrides(obstacles=[Segment([0.2, -0.5], [0.2, 0.5], 0.01)])
    box = paper.replace(goal=JointBoxGoal(np.full(5, 1.0), np.full(5, 1.1)))
    with pytest.raises(ValueError, match=r"^Scenario: goal: a joint-space goal cannot follow"):
        box.with_overrides(n_links=3)
    goal3 = JointBoxGoal(np.full(3, 1.0), np.full(3, 1.1))
    with pytest.warns(ScenarioWarning, match="init: 2 of its 8 corners tested collide"):
        assert box.with_overrides(n_links=3, goal=goal3).goal == goal3
    with pytest.raises(ValueError, match=r"^Scenario: arm: must be ArmParameters with n_links"):
        paper.with_overrides(n_links=3, arm=uniform_arm(4))


# ---------------------------------------------------------------------------------------------
# legal but unworkable input: ScenarioWarning
# ---------------------------------------------------------------------------------------------


def _warnings_of(build) -> list[str]:
    """Messages of the ScenarioWarnings that ``build()`` emits (every one, not deduplicated)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build()
    return [str(w.message) for w in caught if issubclass(w.category, ScenarioWarning)]


def test_presets_load_without_any_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in SCENARIO_PRESETS:
            load_scenario(name)


def test_scenario_warning_is_public_and_a_user_warning() -> None:
    assert ej_gym.ScenarioWarning is ScenarioWarning and issubclass(ScenarioWarning, UserWarning)
    assert "ScenarioWarning" in ej_gym.__all__


def test_colliding_init_warns_with_the_fraction(paper: Scenario) -> None:
    msgs = _warnings_of(lambda: paper.with_overrides(n_links=2))
    assert len(msgs) == 1
    # the fraction, recomputed independently on the same seeded draws
    two = _quiet(lambda: paper.with_overrides(n_links=2))
    lo, hi = two.init.q_low, two.init.q_high
    rng = np.random.default_rng(0)  # no corners are drawn for N <= 10: the samples come first
    samples = rng.uniform(lo, hi, size=(1000, 2))
    hits = int(two.in_collision(samples).sum())
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    corner_hits = int(two.in_collision(corners).sum())
    assert hits > 0
    expected = (
        f"Scenario: init: {100.0 * hits / 1000:.3g} % of its configurations collide ({hits} of "
        f"1000 uniform samples, seed 0; {corner_hits} of its 4 corners tested)"
    )
    assert msgs[0].startswith(expected), (msgs[0], expected)
    q = np.array(re.search(r"e\.g\. q = (\[[^\]]*\])", msgs[0]).group(1).strip("[]").split(", "))
    assert two.in_collision(q.astype(float))


def _quiet(build):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        return build()


def test_init_whose_corners_only_collide_says_so(paper: Scenario) -> None:
    msgs = _warnings_of(lambda: paper.with_overrides(n_links=3))
    assert msgs == [msgs[0]] and re.match(
        r"^Scenario: init: 2 of its 8 corners tested collide \(none of 1000 uniform samples, "
        r"seed 0, does\); e\.g\. q = \[.*\] \(link \d meets obstacles\[\d\]\)$",
        msgs[0],
    )


def test_zero_volume_init_warns(paper: Scenario) -> None:
    lo, hi = paper.init.q_low, paper.init.q_high.copy()
    hi[[1, 3]] = lo[[1, 3]]
    msgs = _warnings_of(lambda: paper.replace(init=InitSet(lo, hi)))
    assert msgs == [
        "Scenario: init: has zero volume (q_low == q_high at joint(s) [2, 4]): a lower-dimensional "
        "slice, of volume 0 and infinite ball_fraction_bound; certified fractions are fractions "
        "of the slice"
    ]


def test_t_max_off_the_period_grid_warns_with_the_step_count(paper: Scenario) -> None:
    msgs = _warnings_of(lambda: paper.replace(t_max=8.013))
    assert msgs == [
        "Scenario: t_max: 8.013 s is not a multiple of control_period = 0.02 s: episodes are cut "
        "to K = 400 control periods (8 s)"
    ]
    assert _quiet(lambda: paper.replace(t_max=8.013)).max_steps == 400
    for t_max, period in ((0.06, 0.02), (4.0, 0.04), (8.1, 0.1), (1.0, 1e-6)):
        assert (
            _warnings_of(lambda t=t_max, c=period: paper.replace(t_max=t, control_period=c)) == []
        )


def test_goal_inside_an_obstacle_warns(paper: Scenario) -> None:
    cover = Circle(paper.goal.center, paper.goal.radius + 0.005)  # closer than the tip half-width
    msgs = _warnings_of(lambda: paper.replace(obstacles=(*paper.obstacles, cover)))
    assert len(msgs) == 1 and msgs[0].startswith(
        "Scenario: goal: lies inside the obstacles once the tip link's half-width is counted: "
        "every one of the 576 points of it tested within the end-effector's reach is within "
        "link_half_widths[4] = 0.02 m (link 5) of obstacles [5]"
    )
    # a rim of the goal 1 cm wide is still too thin for the tip's 2 cm half-width ...
    thin = Circle(paper.goal.center, paper.goal.radius - 0.01)
    assert len(_warnings_of(lambda: paper.replace(obstacles=(*paper.obstacles, thin)))) == 1
    # ... one of 3 cm is not
    rim = Circle(paper.goal.center, paper.goal.radius - 0.03)
    assert _warnings_of(lambda: paper.replace(obstacles=(*paper.obstacles, rim))) == []


def test_goal_reachable_only_inside_an_obstacle_warns(paper: Scenario) -> None:
    """A goal straddling the reach: its part within 1.5 m is covered, its free part unreachable."""
    goal = DiskRegion([1.52, 0.0], 0.05)
    wall = Circle([1.6, 0.0], 0.14)
    # every goal point within the 1.5 m reach is within 0.14 + 0.02 m (tip half-width) of it
    pts = np.random.default_rng(0).uniform([1.47, -0.05], [1.57, 0.05], size=(100_000, 2))
    pts = pts[goal.contains(pts) & (np.hypot(pts[:, 0], pts[:, 1]) <= 1.5)]
    assert len(pts) > 1000 and np.hypot(pts[:, 0] - 1.6, pts[:, 1]).max() < 0.14 + 0.02
    msgs = _warnings_of(lambda: paper.replace(goal=goal, obstacles=(*paper.obstacles, wall)))
    assert len(msgs) == 1 and msgs[0].startswith("Scenario: goal: lies inside the obstacles")
    free = _quiet(lambda: paper.replace(goal=goal, obstacles=(*paper.obstacles, wall)))
    assert free.goal == goal


def test_joint_box_goal_inside_an_obstacle_warns(paper: Scenario) -> None:
    q = arc_config(paper.arm.link_lengths, *GOAL_ARC)
    blocked = JointBoxGoal(q - 0.01, q + 0.01)
    big = Circle(paper.end_effector(q), 0.3)
    msgs = _warnings_of(lambda: paper.replace(goal=blocked, obstacles=(*paper.obstacles, big)))
    assert msgs == [
        "Scenario: goal: every one of the 1032 configurations of the joint box tested (its "
        "corners and 1000 uniform samples, seed 0) collides"
    ]
    assert _warnings_of(lambda: paper.replace(goal=blocked)) == []


def test_warnings_name_the_file_and_can_be_errors(tmp_path: Path) -> None:
    path = tmp_path / "off-grid.toml"
    path.write_text(_edit(PAPER, "t_max = 8.0", "t_max = 8.005"))
    with pytest.warns(ScenarioWarning, match=f"^{re.escape(str(path))}: t_max: 8.005 s is not"):
        sc = load_scenario(path)
    assert sc.max_steps == 400
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        with pytest.raises(ScenarioWarning, match="t_max"):
            load_scenario(path)


def test_warned_once_per_problem_under_the_default_filter(paper: Scenario) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(3):
            paper.replace(t_max=8.013)
    assert len(caught) == 1 and caught[0].category is ScenarioWarning
    assert caught[0].filename == __file__  # reported at the caller, not inside ej_gym


@pytest.mark.parametrize(
    ("changes", "ratio"),
    [({"control_period": 1e-7}, "8e+07"), ({"t_max": 3e5}, "1.5e+07")],
)
def test_more_than_1e7_control_periods_is_an_error(paper: Scenario, changes, ratio) -> None:
    pattern = (
        rf"^Scenario: t_max, control_period: t_max / control_period = {re.escape(ratio)} "
        r"control periods, more than the 1e\+07 allowed"
    )
    with pytest.raises(ScenarioError, match=pattern) as info:
        paper.replace(**changes)
    assert info.value.field == "t_max, control_period"
    with pytest.raises(ScenarioError, match="t_max, control_period"):
        paper.with_overrides(**changes)
    assert paper.replace(t_max=5.0, control_period=1e-6).max_steps == 5_000_000


def test_too_many_periods_in_a_file_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "fine.toml"
    path.write_text(_edit(PAPER, "control_period = 0.02", "control_period = 1e-8"))
    with pytest.raises(ScenarioError, match=f"^{re.escape(str(path))}: t_max, control_period: "):
        load_scenario(path)


# ---------------------------------------------------------------------------------------------
# defaults and the scenario format for users
# ---------------------------------------------------------------------------------------------

REPO = Path(__file__).resolve().parents[3]
DOCS = REPO / "docs" / "scenarios.md"
EXAMPLE = REPO / "examples" / "custom-3r.toml"

MINIMAL = """
name = "minimal"

[arm]
preset = "planar-3r"

[init]
q_low = [-0.914, 0.09, -0.056]
q_high = [-0.486, 0.71, 0.856]

[goal]
type = "disk"
center = [-0.94, 0.342]
radius = 0.12
"""


def test_a_minimal_file_gets_the_documented_defaults() -> None:
    sc = Scenario.from_toml(MINIMAL)
    assert sc.t_max == 8.0 and sc.control_period == 0.02 and sc.max_steps == 400
    np.testing.assert_array_equal(sc.action_scale, [4000.0] * 3)
    np.testing.assert_array_equal(sc.max_joint_speed, [1.5] * 3)
    np.testing.assert_array_equal(sc.max_joint_acceleration, [3.0] * 3)
    np.testing.assert_allclose(sc.link_half_widths, 0.06 * sc.arm.link_lengths)
    assert sc.torque_limits is None and sc.obstacles == () and sc.description == ""
    assert sc.design_spec == DesignSpec("sdp", 0.5)
    # the default design is the presets' (gain bound 10), so the default action scale fits it
    np.testing.assert_array_equal(sc.design.K, load_scenario("planar-3r").design.K)
    k = np.abs(sc.design.K[0])
    assert k[0] * math.pi + k[1] * 1.5 + k[2] * 3.0 == pytest.approx(3754, abs=1)
    # the preset is the minimal file plus its explicit fields
    preset = load_scenario("planar-3r")
    same = preset.replace(
        name="minimal",
        description="",
        obstacles=(),
        link_half_widths=0.03,
        design_spec=DesignSpec(),
    )
    assert sc == same
    assert Scenario.from_dict(sc.to_dict()) == sc  # the defaults are written out


def test_python_construction_uses_the_same_defaults(paper: Scenario) -> None:
    sc = Scenario(name="py", arm=paper.arm, init=paper.init, goal=paper.goal)
    assert sc.t_max == 8.0 and sc.control_period == 0.02
    np.testing.assert_allclose(sc.link_half_widths, 0.06 * paper.arm.link_lengths)
    with pytest.raises(TypeError, match="'arm', 'init', and 'goal'"):
        Scenario(name="py")  # every missing required argument at once


def test_every_missing_required_field_is_reported_at_once() -> None:
    text = """
    description = "nothing but tables"
    [arm]
    link_lengths = [0.5, 0.5]
    [goal]
    type = "polygon"
    [[obstacles]]
    radius = 0.1
    [[obstacles]]
    type = "segment"
    a = [1.0, 1.0]
    """
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text, source="x.toml")
    arm = ", ".join(
        f"arm.{f}"
        for f in (
            "link_masses", "link_coms", "link_inertias", "motor_masses", "motor_inertias",
            "gear_ratios", "stiffness", "link_damping", "motor_damping",
        )
    )  # fmt: skip
    fields = f"name, init, {arm}, goal.vertices, obstacles[0].type, obstacles[1].b"
    assert str(info.value) == f"x.toml: {fields}: missing"
    assert info.value.field == fields and info.value.reason == "missing"


def test_an_unknown_field_is_reported_with_the_missing_ones_and_the_closest_name() -> None:
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml('[goal]\ntype = "disk"\ncenter = [1, 0]\nraduis = 0.1\n')
    # the typo stands for goal.radius, which is therefore not reported missing as well
    assert info.value.problems == (
        ("name, arm, init", "missing"),
        ("goal.raduis", "unknown field (did you mean 'radius'?); known: center, radius, type"),
    )
    assert str(info.value) == (
        "<string>: 2 problems:\n  name, arm, init: missing\n  goal.raduis: unknown field (did "
        "you mean 'radius'?); known: center, radius, type"
    )


def _toml_blocks(text: str) -> list[str]:
    return re.findall(r"```toml\n(.*?)```", text, flags=re.S)


def test_docs_name_every_field() -> None:
    text = DOCS.read_text()
    names = [f.name for f in dataclasses.fields(Scenario)]
    names += [f.name for f in dataclasses.fields(ArmParameters)]
    names += ["preset", "q_low", "q_high", "dq_low", "dq_high", "method", "alpha"]
    names += [opt for opts in DESIGN_OPTIONS.values() for opt in opts]
    names += ["center", "radius", "vertices", "a", "b", "type"]
    for name in names:
        assert re.search(rf"[`\[]{name}\b", text), name
    for kind in ("disk", "polygon", "joint_box", "circle", "segment", "sdp", "lqr", "place"):
        assert f'"{kind}"' in text, kind
    for default in ("`8.0`", "`0.02`", "`4000`", "`1.5`", "`3.0`", "`0.06`", "`0.5`", "`10.0`"):
        assert default in text, default


def test_docs_minimal_file_loads_without_warnings() -> None:
    minimal = _toml_blocks(DOCS.read_text())[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc = Scenario.from_toml(minimal)
    assert sc.name == "minimal" and sc.n_links == 2 and sc.obstacles == ()


def test_docs_show_the_example_file_verbatim() -> None:
    assert _toml_blocks(DOCS.read_text())[-1] == EXAMPLE.read_text()


EXAMPLE_WAYPOINTS = np.array(
    [[-0.65, 0.45, 0.45], [-0.65, 1.4, 1.4], [0.6, 1.4, 1.4], [1.14, 0.99, 0.81]]
)


@pytest.fixture(scope="module")
def custom() -> Scenario:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # loads without any warning
        return load_scenario(EXAMPLE)


def test_example_file_has_every_field(custom: Scenario) -> None:
    data = tomllib.loads(EXAMPLE.read_text())
    optional_left_out = {"torque_limits", "uncertainty"}  # shown commented out
    top = {f.name for f in dataclasses.fields(Scenario)} - optional_left_out
    assert set(data) == top
    text = EXAMPLE.read_text()
    assert "# torque_limits = " in text and "# [uncertainty]" in text
    assert set(data["arm"]) == {f.name for f in dataclasses.fields(ArmParameters)}
    assert custom.n_links == 3 and len(custom.obstacles) == 3
    assert {type(ob) for ob in custom.obstacles} == {Circle, Polygon, Segment}
    assert np.allclose(
        custom.arm.link_inertias, custom.arm.link_masses * custom.arm.link_lengths**2 / 12
    )
    np.testing.assert_allclose(custom.init.center, EXAMPLE_WAYPOINTS[0], atol=1e-15)


def test_example_demonstration_certifies_and_replays(custom: Scenario) -> None:
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.demonstrators.waypoints import waypoint_demonstration
    from ej_gym.envs import ElasticArmEnv
    from ej_gym.model.reference import segment_durations

    wp = EXAMPLE_WAYPOINTS
    q_goal = wp[-1]
    assert custom.in_goal(q_goal) and not custom.in_collision(q_goal)
    direct = line(wp[0], q_goal)  # the straight line hits the round obstacle (obstacles[0])
    hit = custom.in_collision(direct)
    assert hit.any()
    nearest = custom.world.nearest(custom.joint_positions(direct[hit]), custom.link_half_widths)
    assert set(nearest.obstacle[nearest.clearance <= 0].tolist()) == {0}
    detour = np.concatenate([line(a, b) for a, b in itertools.pairwise(wp)])
    assert custom.link_clearances(detour).min() > 0.2
    duration = segment_durations(wp, custom.max_joint_speed, custom.max_joint_acceleration).sum()
    assert 4.5 < duration < 4.7 < custom.t_max
    x0, v = waypoint_demonstration(custom, wp)
    assert np.abs(v).max() < custom.action_scale.min()
    cert = certify_rollout(custom, x0, v)
    assert cert.valid and cert.delta > 0.1
    env = ElasticArmEnv(EXAMPLE)
    env.reset(options={"x0": x0})
    for vk in v:
        *_, terminated, truncated, info = env.step(vk / custom.action_scale)
        if terminated or truncated:
            break
    assert terminated and info["in_goal"] and not info["collision"]


def test_docs_python_snippets_run(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.chdir(REPO)  # the snippets name examples/custom-3r.toml relative to the repository
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)
    assert len(blocks) == 4  # warnings, a pymunk scene, a registered shape, the example
    with warnings.catch_warnings():
        for block in blocks:
            exec(compile(block, str(DOCS), "exec"), {})
    valid, delta = capsys.readouterr().out.split()
    assert valid == "True" and float(delta) > 0.1


def test_goal_reachable_only_between_the_tested_points_warns(paper: Scenario) -> None:
    """A disk whose nearest point is 0.01 mm inside the reach passes the exact reachability
    check, but none of its tested points (the nearest lies between two boundary points) does."""
    theta = 2.0 * math.pi / 128.0  # halfway between two of the 64 boundary points
    goal = DiskRegion([1.6 * math.cos(theta), 1.6 * math.sin(theta)], 0.10001)
    assert 1.6 - goal.radius < paper.reach
    msgs = _warnings_of(lambda: paper.replace(goal=goal, obstacles=()))
    assert msgs == [
        "Scenario: goal: none of the 576 points of it tested lies in the annulus 0 m <= |p| <= "
        "1.5 m the end-effector can reach"
    ]
