"""The checks a scenario passes at load besides its fields': errors for a Goal out of reach, an
Init centre that collides or lies in the Goal, and Init states the dynamics cannot represent;
warnings (:class:`~ej_gym.task.scenario_errors.ScenarioWarning`) for what is legal but cannot
work as meant. Links and joints are numbered from 1 in the messages, as everywhere in the
project; attributes and indices (``link_half_widths[4]``, ``obstacles[0]``) stay 0-based."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ej_gym.task.geometry.registry import WorkspaceGoal
from ej_gym.task.goals import (
    JointBoxGoal,
    box_test_points,
    region_test_points,
    workspace_extent,
)
from ej_gym.task.scenario_errors import ScenarioError

if TYPE_CHECKING:
    from ej_gym.task.scenario import Scenario

__all__ = [
    "check_goal_reachable",
    "check_init_center",
    "check_initial_states",
    "diagnose",
    "reach_annulus",
]


def reach_annulus(scenario: Scenario) -> tuple[float, float]:
    """``(r_min, reach)``: the end-effector reaches exactly the points ``r_min <= |p| <=
    reach`` from the base, m (``r_min = max(0, 2 max(l_i) - sum(l_i))``)."""
    lengths = scenario.arm.link_lengths
    reach = float(lengths.sum())
    return max(0.0, 2.0 * float(lengths.max()) - reach), reach


def check_goal_reachable(scenario: Scenario, src: str) -> None:
    """A workspace Goal must meet the annulus the end-effector can reach.

    Raises:
        ScenarioError: ``goal: unreachable: ...`` with the distances.
    """
    goal = scenario.goal
    if not isinstance(goal, WorkspaceGoal):
        return
    r_min, reach = reach_annulus(scenario)
    nearest, farthest = workspace_extent(goal)
    if nearest >= reach:
        raise ScenarioError(
            src,
            "goal",
            f"unreachable: its nearest point is {nearest:.6g} m from the base, beyond the "
            f"arm's reach of {reach:.6g} m",
        )
    if farthest <= r_min:
        raise ScenarioError(
            src,
            "goal",
            f"unreachable: its farthest point is {farthest:.6g} m from the base, inside the "
            f"{r_min:.6g} m the end-effector cannot come closer than",
        )


def _collision_witness(scenario: Scenario, q: np.ndarray) -> tuple[int, int, float]:
    """``(link k, obstacle index, clearance)`` of the worst link at ``q`` (k 0-based)."""
    clearance = scenario.link_clearances(q)
    k = int(np.argmin(clearance))
    nearest = scenario.world.nearest(scenario.joint_positions(q), scenario.link_half_widths)
    return k, int(nearest.obstacle[k]), float(clearance[k])


def check_init_center(scenario: Scenario, src: str) -> None:
    """The Init centre must be collision-free and outside the Goal.

    Raises:
        ScenarioError: ``init: the centre configuration ... collides: link k meets
            obstacles[i]`` (link numbered from 1), or ``... is already in the goal``.
    """
    center = scenario.init.center
    clearance = scenario.link_clearances(center)
    if np.any(clearance <= 0):
        k, ob, c = _collision_witness(scenario, center)
        raise ScenarioError(
            src,
            "init",
            f"the centre configuration {center.tolist()} collides: link {k + 1} meets "
            f"obstacles[{ob}] (clearance {c:.4g} m)",
        )
    if bool(scenario.in_goal(center)):
        raise ScenarioError(
            src, "init", f"the centre configuration {center.tolist()} is already in the goal"
        )


def check_initial_states(scenario: Scenario, src: str) -> None:
    """Init's states must be finite: the states at the velocity box's extreme points (with the
    joint angles at the box's centre and bounds) are computed and checked.

    Raises:
        ScenarioError: ``init.dq_high`` (or ``dq_low``): the state overflows, with the speed.
    """
    init = scenario.init
    corners = init.velocity_corners()
    if corners.shape[0] == 0:
        return
    qs = np.stack([init.center, init.q_low, init.q_high])
    q = np.repeat(qs, corners.shape[0], axis=0)
    dq = np.tile(corners, (qs.shape[0], 1))
    with np.errstate(all="ignore"):
        states = scenario.initial_state(q, dq)
    bad = ~np.all(np.isfinite(states), axis=-1)
    if np.any(bad):
        row = int(np.argmax(bad))
        assert init.dq_low is not None and init.dq_high is not None
        speed = float(np.abs(dq[row]).max())
        field = "init.dq_high" if np.abs(init.dq_high).max() >= speed else "init.dq_low"
        raise ScenarioError(
            src,
            field,
            f"too large: the initial state at joint speeds up to {speed:.3g} rad/s is not "
            "finite (the dynamics overflow)",
        )


def _init_collision_reason(
    scenario: Scenario, q: np.ndarray, hit_c: np.ndarray, hit_s: np.ndarray
) -> str:
    k, ob, _ = _collision_witness(scenario, q)
    where = f"e.g. q = {np.round(q, 6).tolist()} (link {k + 1} meets obstacles[{ob}])"
    corners = f"{int(hit_c.sum())} of its {hit_c.size} corners tested"
    if hit_s.any():
        return (
            f"{100.0 * hit_s.mean():.3g} % of its configurations collide ({int(hit_s.sum())} "
            f"of {hit_s.size} uniform samples, seed 0; {corners}); {where}"
        )
    return f"{corners} collide (none of {hit_s.size} uniform samples, seed 0, does); {where}"


def _goal_blocked_reason(scenario: Scenario) -> str | None:
    """Why no tested point of the Goal can be reached without a collision, or None."""
    goal = scenario.goal
    if not isinstance(goal, WorkspaceGoal):
        if not scenario.obstacles or not isinstance(goal, JointBoxGoal):
            return None
        corners, samples = box_test_points(goal.q_low, goal.q_high)
        pts = np.concatenate([corners, samples])
        if not scenario.in_collision(pts).all():
            return None
        return (
            f"every one of the {len(pts)} configurations of the joint box tested (its "
            f"corners and {len(samples)} uniform samples, seed 0) collides"
        )
    pts = region_test_points(goal)
    r_min, reach = reach_annulus(scenario)
    r = np.hypot(pts[:, 0], pts[:, 1])
    reachable = pts[(r >= r_min) & (r <= reach)]
    if len(reachable) == 0:
        return (
            f"none of the {len(pts)} points of it tested lies in the annulus "
            f"{r_min:.6g} m <= |p| <= {reach:.6g} m the end-effector can reach"
        )
    if not scenario.obstacles:
        return None
    tip = scenario.n_links - 1
    h = float(scenario.link_half_widths[tip])
    nearest = scenario.world.point_nearest(reachable)
    if np.any(nearest.distance > h):
        return None
    blocking = sorted({int(i) for i in nearest.obstacle})
    return (
        f"lies inside the obstacles once the tip link's half-width is counted: every one of "
        f"the {len(reachable)} points of it tested within the end-effector's reach is "
        f"within link_half_widths[{tip}] = {h:.6g} m (link {tip + 1}) of obstacles {blocking}, "
        "so the last link collides wherever the end-effector is in the goal"
    )


def diagnose(scenario: Scenario) -> list[tuple[str, str]]:
    """``(field, reason)`` of every legal-but-unworkable property (warned at load): ``t_max``
    not a whole number of control periods, an Init of zero volume, Init configurations that
    collide, a Goal the end-effector cannot hold without a collision."""
    out: list[tuple[str, str]] = []
    steps = scenario.max_steps
    period = scenario.control_period
    if not math.isclose(steps * period, scenario.t_max, rel_tol=1e-9):
        out.append(
            (
                "t_max",
                f"{scenario.t_max} s is not a multiple of control_period = {period} "
                f"s: episodes are cut to K = {steps} control periods "
                f"({steps * period:.6g} s)",
            )
        )
    init = scenario.init
    flat = np.flatnonzero(init.q_low == init.q_high)
    if flat.size:
        out.append(
            (
                "init",
                f"has zero volume (q_low == q_high at joint(s) {(flat + 1).tolist()}): a "
                "lower-dimensional slice, of volume 0 and infinite ball_fraction_bound; "
                "certified fractions are fractions of the slice",
            )
        )
    if scenario.obstacles:
        corners, samples = box_test_points(init.q_low, init.q_high)
        hit_c = scenario.in_collision(corners)
        hit_s = scenario.in_collision(samples)
        if hit_c.any() or hit_s.any():
            q = samples[hit_s][0] if hit_s.any() else corners[hit_c][0]
            out.append(("init", _init_collision_reason(scenario, q, hit_c, hit_s)))
    reason = _goal_blocked_reason(scenario)
    if reason:
        out.append(("goal", reason))
    return out
