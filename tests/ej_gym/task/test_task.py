"""The task core (ej_gym.task.arrays) and the shared closed loop, against independent references:
forward kinematics in numpy, distances from shapely, lever arms from the stretched arm."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point
from shapely.geometry import Polygon as ShPolygon

from ej_gym.model.simulate import ExactClosedLoop, closed_loop
from ej_gym.task.arrays import (
    GOAL_BOX,
    GOAL_DISK,
    GOAL_POLYGON,
    TaskArrays,
    evaluate_batch,
    forward_kinematics,
    lever_matrix,
    lever_weights,
    task_arrays,
)
from ej_gym.task.geometry import Circle, PolygonRegion, Segment
from ej_gym.task.scenario import JointBoxGoal, Scenario


def _shapely_distance(ob, a: np.ndarray, b: np.ndarray) -> float:
    link = LineString([a, b])
    if isinstance(ob, Circle):
        return max(0.0, link.distance(Point(ob.center)) - ob.radius)
    if isinstance(ob, Segment):
        return max(0.0, link.distance(LineString([ob.a, ob.b])) - ob.radius)
    return link.distance(ShPolygon(ob.vertices))


def _evaluate(task: TaskArrays, q: np.ndarray):
    m, n = q.shape
    joints = np.empty((m, n + 1, 2))
    clear = np.empty((m, n))
    coll = np.empty(m, dtype=np.bool_)
    margin = np.empty(m)
    evaluate_batch(
        np.ascontiguousarray(q), task.lengths, task.half_widths, task.table, task.verts,
        task.goal_kind, task.goal_data, task.goal_verts, joints, clear, coll, margin,
    )  # fmt: skip
    return joints, clear, coll, margin


def test_task_arrays_are_built_once_read_only_and_match_the_scenario(paper: Scenario) -> None:
    task = paper.task_arrays
    assert task is paper.task_arrays
    assert isinstance(task, TaskArrays) and task.n_links == paper.n_links
    for name in ("lengths", "half_widths", "table", "verts", "goal_data", "goal_verts", "lever"):
        arr = getattr(task, name)
        assert arr.dtype == np.float64 and arr.flags.c_contiguous, name
        assert not arr.flags.writeable, name
        if arr.size:
            with pytest.raises(ValueError, match="read-only"):
                arr.flat[0] = 0.0
    np.testing.assert_array_equal(task.lengths, paper.arm.link_lengths)
    np.testing.assert_array_equal(task.half_widths, paper.link_half_widths)
    np.testing.assert_array_equal(task.table, paper.world.table)
    assert task.goal_kind == GOAL_DISK
    np.testing.assert_array_equal(task.goal_data, [*paper.goal.center, paper.goal.radius])
    np.testing.assert_array_equal(task.goal_point, paper.goal.center)
    fresh = task_arrays(paper)
    assert fresh is not task
    for a, b in zip(fresh, task, strict=True):
        np.testing.assert_array_equal(a, b)


def test_inflated_adds_to_the_half_widths_only(paper: Scenario) -> None:
    task = paper.task_arrays
    wide = task.inflated(0.01)
    np.testing.assert_array_equal(wide.half_widths, paper.link_half_widths + 0.01)
    assert wide.lengths is task.lengths and wide.table is task.table
    np.testing.assert_array_equal(task.half_widths, paper.link_half_widths)


def test_lever_matrix_is_the_stretched_arm_and_lever_weights_its_last_row() -> None:
    rng = np.random.default_rng(3)
    lengths = rng.uniform(0.1, 1.0, 6)
    R = lever_matrix(lengths)
    # the largest distance from joint j to link k is reached with the arm stretched out (q = 0)
    # at link k's far end: the distance along the straight line
    tips = np.concatenate([[0.0], np.cumsum(lengths)])
    for k in range(6):
        for j in range(6):
            want = tips[k + 1] - tips[j] if j <= k else 0.0
            assert R[k, j] == pytest.approx(want, rel=1e-14, abs=0.0)
    np.testing.assert_allclose(lever_weights(lengths), R[-1], rtol=1e-14)
    # no configuration puts a point of link k farther than R[k, j] from joint j
    for q in rng.uniform(-np.pi, np.pi, (200, 6)):
        joints = np.empty((7, 2))
        forward_kinematics(q, lengths, joints)
        for k in range(6):
            for j in range(k + 1):
                assert np.linalg.norm(joints[k + 1] - joints[j]) <= R[k, j] * (1 + 1e-12)


def test_forward_kinematics_matches_the_scenario(paper: Scenario) -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (50, paper.n_links))
    want = paper.joint_positions(q)
    joints = np.empty((paper.n_links + 1, 2))
    for i in range(q.shape[0]):
        forward_kinematics(q[i], paper.task_arrays.lengths, joints)
        np.testing.assert_allclose(joints, want[i], rtol=0, atol=1e-12)


def test_evaluate_batch_against_shapely_and_the_goal(paper: Scenario) -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (64, paper.n_links))
    joints, clear, coll, margin = _evaluate(paper.task_arrays, q)
    np.testing.assert_allclose(joints, paper.joint_positions(q), atol=1e-12)
    hw = paper.link_half_widths
    for b in range(q.shape[0]):
        for k in range(paper.n_links):
            d = min(_shapely_distance(ob, joints[b, k], joints[b, k + 1]) for ob in paper.obstacles)
            assert clear[b, k] == pytest.approx(d - hw[k], abs=1e-9)
    assert coll.dtype == np.bool_
    np.testing.assert_array_equal(coll, np.any(clear <= 0.0, axis=1))
    assert coll.any() and not coll.all()
    ee = joints[:, -1]
    want = paper.goal.radius - np.linalg.norm(ee - paper.goal.center, axis=1)
    np.testing.assert_allclose(margin, want, atol=1e-12)


def test_polygon_and_joint_box_goals_are_encoded_and_measured(paper: Scenario) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.0, 1.0, (40, paper.n_links))
    square = PolygonRegion([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]])
    poly = paper.replace(goal=square)
    task = poly.task_arrays
    assert task.goal_kind == GOAL_POLYGON
    np.testing.assert_allclose(task.goal_point, [1.0, 1.0])
    _, _, _, margin = _evaluate(task, q)
    # exact signed distance to the square's boundary
    ee = poly.end_effector(q)
    ring = LineString([*square.vertices, square.vertices[0]])
    inside = np.array([ShPolygon(square.vertices).contains(Point(p)) for p in ee])
    dist = np.array([ring.distance(Point(p)) for p in ee])
    np.testing.assert_allclose(margin, np.where(inside, dist, -dist), atol=1e-12)

    low, high = np.full(paper.n_links, -0.2), np.full(paper.n_links, 0.3)
    box = paper.replace(goal=JointBoxGoal(low, high))
    task = box.task_arrays
    assert task.goal_kind == GOAL_BOX
    np.testing.assert_allclose(task.goal_point, box.end_effector(0.5 * (low + high)))
    _, _, _, margin = _evaluate(task, q)
    np.testing.assert_allclose(margin, np.min(np.minimum(q - low, high - q), axis=1), atol=0)


def test_closed_loop_is_shared_and_equals_a_fresh_loop(paper: Scenario) -> None:
    design, dt = paper.design, paper.control_period
    loop = closed_loop(design, dt, 3)
    assert closed_loop(design, dt, 3) is loop
    assert closed_loop(design, dt, 1) is not loop
    fresh = ExactClosedLoop(design, dt, 3)
    rng = np.random.default_rng(4)
    xi0 = rng.normal(size=4 * paper.n_links) * 0.1
    v = rng.normal(size=(5, paper.n_links))
    np.testing.assert_array_equal(loop.rollout(xi0, v), fresh.rollout(xi0, v))
    with pytest.raises(ValueError, match="closed_loop: dt must be a positive finite time"):
        closed_loop(design, 0.0)
    with pytest.raises(ValueError, match="closed_loop: substeps must be a positive integer"):
        closed_loop(design, dt, 0)
