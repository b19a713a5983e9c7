"""Exact steering (ej_gym.model.steering): the signal joins the states under the exact closed-loop
rollout (ExactClosedLoop), it is the minimum of its cost (against an independent constrained
least-squares solve in v), the chosen duration keeps the bounds and is the shortest that does,
and bad input is refused without a NaN."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ej_gym.model.simulate import closed_loop
from ej_gym.model.steering import (
    MIN_STEPS,
    SteeringBounds,
    SteeringInfeasible,
    best_steering,
    linear_steering,
    steer,
)


def _random_state(sc, rng, scale=(2.0, 0.6, 1.0, 3.0)):
    n = sc.n_links
    return np.concatenate([rng.uniform(-s, s, n) for s in scale])


def _end_error(sc, start, goal, v):
    """The exact rollout's end minus the goal, relative to the states' size."""
    end = closed_loop(sc.design, sc.control_period, 1).rollout(start, v)[-1]
    return np.max(np.abs(end - goal)) / max(1.0, np.max(np.abs(goal)), np.max(np.abs(start)))


@pytest.mark.parametrize("steps", [10, 57, 200])
def test_the_signal_joins_the_states_under_the_exact_rollout(paper, steps):
    rng = np.random.default_rng(steps)
    for _ in range(3):
        a, b = _random_state(paper, rng), _random_state(paper, rng)
        s = steer(paper.design, paper.control_period, a, b, steps)
        assert s.v.shape == (steps, paper.n_links) and s.steps == steps
        assert np.all(np.isfinite(s.v)) and s.cost > 0
        assert _end_error(paper, a, b, s.v) < 1e-9
        np.testing.assert_allclose(s.end, b, rtol=0, atol=1e-9 * max(1, np.max(np.abs(b))))
        assert s.duration == pytest.approx(steps * paper.control_period)


def test_sub_samples_are_the_exact_rollout(planar2r):
    sc = planar2r
    table = linear_steering(sc.design, sc.control_period, 120, substeps=8)
    rng = np.random.default_rng(1)
    a, b = _random_state(sc, rng), _random_state(sc, rng)
    s = table.steer(a, b, 80)
    ours = table.sub_samples(a, s.v)
    ref = closed_loop(sc.design, sc.control_period, 8).rollout(a, s.v)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


def _reference_minimum(sc, a, b, steps):
    """min sum_k dt u_k^2, u_k = (dddq_{k+1} - dddq_k) / dt, over v with xi_T = b: built from the
    flat closed-loop matrices column by column and solved as an equality-constrained least
    squares (KKT system), independently of the Gramian."""
    n = sc.n_links
    loop = closed_loop(sc.design, sc.control_period, 1)
    phi, gamma, dt = loop.Phi, loop.Gamma, sc.control_period
    m = steps * n

    def affine(v_flat):
        xi = a.copy()
        us, v = [], v_flat.reshape(steps, n)
        for k in range(steps):
            nxt = phi @ xi + gamma @ v[k]
            us.append((nxt[3 * n :] - xi[3 * n :]) / dt)
            xi = nxt
        return np.concatenate(us), xi

    u0, end0 = affine(np.zeros(m))
    cols = [affine(np.eye(m)[j]) for j in range(m)]
    U = np.stack([c[0] - u0 for c in cols], axis=1)
    E = np.stack([c[1] - end0 for c in cols], axis=1)
    kkt = np.block([[2 * dt * U.T @ U, E.T], [E, np.zeros((4 * n, 4 * n))]])
    rhs = np.concatenate([-2 * dt * U.T @ u0, b - end0])
    sol = np.linalg.solve(kkt, rhs)
    v = sol[:m]
    u = u0 + U @ v
    return v.reshape(steps, n), dt * float(u @ u)


def test_it_is_the_minimum_effort_solution(planar2r):
    sc = planar2r
    rng = np.random.default_rng(7)
    a, b = _random_state(sc, rng), _random_state(sc, rng)
    steps = 24
    s = steer(sc.design, sc.control_period, a, b, steps)
    v_ref, cost_ref = _reference_minimum(sc, a, b, steps)
    np.testing.assert_allclose(s.v, v_ref, rtol=1e-7, atol=1e-7 * np.max(np.abs(v_ref)))
    assert s.cost == pytest.approx(cost_ref, rel=1e-8)
    # and the cost is what the rollout's jerk steps say
    xi = closed_loop(sc.design, sc.control_period, 1).rollout(a, s.v)
    u = np.diff(xi[:, 3 * sc.n_links :], axis=0) / sc.control_period
    assert s.cost == pytest.approx(sc.control_period * np.sum(u * u), rel=1e-9)
    np.testing.assert_allclose(s.joint_costs.sum(), s.cost)
    # the cost table agrees with the solutions of each duration
    table = linear_steering(sc.design, sc.control_period, 60)
    costs = table.costs(a, b)
    assert np.all(np.isinf(costs[:MIN_STEPS]))
    for t in (MIN_STEPS + 6, steps, 60):
        assert costs[t] == pytest.approx(table.steer(a, b, t).cost, rel=1e-8)


def test_rest_to_the_same_rest_is_the_hold(paper):
    q = paper.init.center
    rest = np.concatenate([q, np.zeros(3 * paper.n_links)])
    s = steer(paper.design, paper.control_period, rest, rest, 30)
    hold = -paper.design.K[:, 0] * q
    np.testing.assert_allclose(s.v, np.tile(hold, (30, 1)), rtol=1e-10, atol=1e-9)
    assert s.cost < 1e-18


def _peaks(sc, a, v, substeps=8):
    xi = closed_loop(sc.design, sc.control_period, substeps).rollout(a, v)
    n = sc.n_links
    return [np.max(np.abs(xi[:, (j + 1) * n : (j + 2) * n]), axis=0) for j in range(3)]


def test_best_duration_keeps_the_bounds_and_is_the_shortest(paper):
    sc = paper
    n = sc.n_links
    bounds = SteeringBounds.from_scenario(sc, max_jerk=12.0)
    table = linear_steering(sc.design, sc.control_period, sc.max_steps)
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = np.concatenate([rng.uniform(-2, 2, n), rng.uniform(-0.5, 0.5, n), np.zeros(2 * n)])
        b = np.concatenate([rng.uniform(-2, 2, n), np.zeros(3 * n)])
        s = table.best(a, b, bounds)
        speed, acc, jerk = _peaks(sc, a, s.v)
        assert np.all(speed <= bounds.max_speed * (1 + 1e-9))
        assert np.all(acc <= bounds.max_acceleration * (1 + 1e-9))
        assert np.all(jerk <= bounds.max_jerk * (1 + 1e-9))
        assert np.all(np.abs(s.v) <= sc.action_scale)
        assert _end_error(sc, a, b, s.v) < 1e-9
        shorter = table.steer(a, b, s.steps - 1)
        over = [p / lim for p, lim in zip(_peaks(sc, a, shorter.v), bounds.limits, strict=True)]
        assert max(float(np.max(r)) for r in over) > 1.0  # one period less breaks a bound
        refined = best_steering(sc.design, sc.control_period, a, b, bounds, sc.max_steps)
        assert refined.steps == s.steps and _end_error(sc, a, b, refined.v) < 1e-9
        # a time weight trades duration for effort, within the bounds
        slow = table.best(a, b, bounds, time_weight=0.0)
        assert slow.steps >= s.steps and slow.cost <= s.cost * (1 + 1e-12)
        assert table.best(a, b, bounds, time_weight=1e12).steps == s.steps


def test_torque_limits_lengthen_the_motion(planar2r):
    sc = planar2r
    n = sc.n_links
    a = np.concatenate([sc.init.center, np.zeros(3 * n)])
    b = np.concatenate([sc.init.center + 1.0, np.zeros(3 * n)])
    free = SteeringBounds.from_scenario(sc)
    table = linear_steering(sc.design, sc.control_period, sc.max_steps)
    fast = table.best(a, b, free)
    xi = closed_loop(sc.design, sc.control_period, 1).rollout(a, fast.v)
    x = sc.dynamics.state_from_xi(xi[:-1])
    peak = float(
        np.max(np.abs(sc.dynamics.linearizing_torque(x, sc.design.feedback(xi[:-1], fast.v))))
    )
    limited = dataclasses.replace(sc, torque_limits=np.full(n, 0.8 * peak))
    bounds = SteeringBounds.from_scenario(limited)
    slow = table.best(a, b, bounds)
    assert slow.steps > fast.steps
    xi = closed_loop(sc.design, sc.control_period, 1).rollout(a, slow.v)
    for ends in (xi[:-1], xi[1:]):
        u = sc.dynamics.linearizing_torque(
            sc.dynamics.state_from_xi(ends), sc.design.feedback(ends, slow.v)
        )
        assert np.all(np.abs(u) <= 0.8 * peak * (1 + 1e-9))


def test_bad_input_is_refused_never_nan(planar2r):
    sc = planar2r
    design, dt, n = sc.design, sc.control_period, sc.n_links
    a = np.concatenate([sc.init.center, np.zeros(3 * n)])
    b = np.concatenate([sc.init.center + 0.5, np.zeros(3 * n)])
    for steps in (0, -3, MIN_STEPS - 1, 2.5, True, "10"):
        with pytest.raises(ValueError, match="steps"):
            steer(design, dt, a, b, steps)
    for bad in (np.full(4 * n, np.nan), np.r_[a[:-1], np.inf], a[:3]):
        with pytest.raises(ValueError, match="start"):
            steer(design, dt, bad, b, 20)
    table = linear_steering(design, dt, 400)
    bounds = SteeringBounds.from_scenario(sc)
    fast = a.copy()
    fast[n] = 2.0 * sc.max_joint_speed[0]  # the start itself breaks the speed bound
    with pytest.raises(SteeringInfeasible, match="start state's speed"):
        table.best(fast, b, bounds)
    far = b.copy()
    far[:n] += 30.0  # 30 rad at 1.5 rad/s do not fit in 10 periods
    with pytest.raises(SteeringInfeasible, match="no duration up to 10 periods"):
        table.best(a, far, bounds, max_steps=10)
    with pytest.raises(ValueError, match="max_speed: must be finite and > 0"):
        SteeringBounds(max_speed=[1.0, -1.0], max_acceleration=1.0)
    with pytest.raises(ValueError, match="torque limits need the arm"):
        SteeringBounds(max_speed=1.0, max_acceleration=1.0, torque_limits=2.0)
    with pytest.raises(ValueError, match="for 3 joints"):
        table.best(a, b, SteeringBounds(max_speed=[1.0] * 3, max_acceleration=[1.0] * 3))
    with pytest.raises(ValueError, match="time_weight"):
        table.best(a, b, bounds, time_weight=-1.0)
    # the shortest legal duration either solves exactly or says it cannot, never NaN
    try:
        s = steer(design, dt, a, b, MIN_STEPS)
    except ValueError as exc:
        assert "too short" in str(exc)
    else:
        assert np.all(np.isfinite(s.v)) and np.isfinite(s.cost)
