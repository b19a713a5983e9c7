"""Damped least-squares IK (ej_gym.model.inverse_kinematics), shared by the teach session and the
planners' goal sampling: the Jacobian against finite differences, convergence, joint limits, and
the batch equal to its rows."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.model.dynamics import joint_positions
from ej_gym.model.inverse_kinematics import damped_least_squares_ik, end_effector_jacobian

LENGTHS = np.array([0.5, 0.4, 0.3, 0.2])


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, (5, 4)):
        jac = end_effector_jacobian(q, LENGTHS)
        fd = np.empty((2, 4))
        h = 1e-6
        for j in range(4):
            dq = np.zeros(4)
            dq[j] = h
            fd[:, j] = (
                joint_positions(q + dq, LENGTHS)[-1] - joint_positions(q - dq, LENGTHS)[-1]
            ) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-8)
    batch = rng.uniform(-np.pi, np.pi, (3, 4))
    np.testing.assert_allclose(
        end_effector_jacobian(batch, LENGTHS), [end_effector_jacobian(q, LENGTHS) for q in batch]
    )


def test_reaches_reachable_targets_and_stays_in_the_limits():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q_true = rng.uniform(-2.5, 2.5, 4)
        target = joint_positions(q_true, LENGTHS)[-1]  # reachable
        q0 = q_true + rng.uniform(-0.4, 0.4, 4)  # from nearby (far starts may meet a limit)
        q, err = damped_least_squares_ik(
            q0, LENGTHS, target, damping=0.05, iterations=300, tol=1e-7, limit=np.pi
        )
        assert err == pytest.approx(np.hypot(*(target - joint_positions(q, LENGTHS)[-1])))
        assert err < 1e-5 and np.all(np.abs(q) <= np.pi)
    # out of reach: the arm stretches towards it, no joint beyond the limit
    far = np.array([3.0, 0.0])
    q, err = damped_least_squares_ik(
        np.full(4, 0.3), LENGTHS, far, damping=0.05, iterations=300, limit=0.5
    )
    assert np.all(np.abs(q) <= 0.5) and err == pytest.approx(
        np.hypot(*(far - joint_positions(q, LENGTHS)[-1]))
    )


def test_steps_are_bounded_and_the_batch_equals_its_rows():
    rng = np.random.default_rng(2)
    q0 = rng.uniform(-np.pi, np.pi, (6, 4))
    targets = rng.uniform(-1.0, 1.0, (6, 2))
    for norm, measure in (("max", np.max), ("euclidean", np.linalg.norm)):
        one, _ = damped_least_squares_ik(
            q0, LENGTHS, targets, damping=0.03, iterations=1, max_step=0.1, step_norm=norm
        )
        assert np.all([measure(np.abs(d)) <= 0.1 + 1e-12 for d in one - q0])
        batch, errs = damped_least_squares_ik(
            q0, LENGTHS, targets, damping=0.03, iterations=25, step_norm=norm, tol=1e-6
        )
        for k in range(6):
            row, err = damped_least_squares_ik(
                q0[k], LENGTHS, targets[k], damping=0.03, iterations=25, step_norm=norm, tol=1e-6
            )
            np.testing.assert_allclose(batch[k], row, atol=1e-12)
            assert errs[k] == pytest.approx(err, abs=1e-12)
    with pytest.raises(ValueError, match="step_norm"):
        damped_least_squares_ik(q0, LENGTHS, targets, damping=0.1, step_norm="l1")
    with pytest.raises(ValueError, match="damping"):
        damped_least_squares_ik(q0, LENGTHS, targets, damping=0.0)
