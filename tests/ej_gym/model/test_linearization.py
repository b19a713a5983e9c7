"""The exact feedback linearization checked against the linear system's own solution.

Mirrors dm_control's lqr/lqr_solver/lqr_test split: ``ej_gym.model.dynamics`` is the model, the
linear chain ``q'''' = w`` is its analytic solution (here computed independently with
``scipy.linalg.expm`` in this file), and the nonlinear closed loop integrated by a tight reference
integrator must follow it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from ej_gym.model.dynamics import ElasticArm
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ArmParameters, arm_preset, uniform_arm
from ej_gym.model.simulate import ExactClosedLoop, PlantClosedLoop, simulate_reference


def random_params(rng: np.random.Generator, n: int, gravity: float) -> ArmParameters:
    lengths = rng.uniform(0.2, 0.5, n)
    masses = rng.uniform(0.5, 2.0, n)
    return ArmParameters(
        link_lengths=lengths,
        link_masses=masses,
        link_coms=lengths * rng.uniform(0.2, 0.8, n),
        link_inertias=masses * lengths**2 * rng.uniform(0.05, 0.15, n),
        motor_masses=rng.uniform(0.1, 1.0, n),
        motor_inertias=rng.uniform(1e-5, 6e-5, n),
        gear_ratios=rng.uniform(50, 120, n),
        stiffness=rng.uniform(500, 3000, n),
        link_damping=rng.uniform(0.0, 0.2, n),
        motor_damping=rng.uniform(0.0, 0.1, n),
        gravity=gravity,
    )


def linear_solution(design: LinearDesign, xi0: np.ndarray, v_seq: np.ndarray, dt: float):
    """Independent ZOH solution of xi' = A xi + B (K xi + v) in the flat layout."""
    n = design.n_links
    A = np.zeros((4 * n, 4 * n))
    A[: 3 * n, n:] = np.eye(3 * n)
    B = np.zeros((4 * n, n))
    B[3 * n :, :] = np.eye(n)
    K = np.zeros((n, 4 * n))
    for i in range(n):
        for k in range(4):
            K[i, k * n + i] = design.K[i, k]
    aug = np.zeros((5 * n, 5 * n))
    aug[: 4 * n, : 4 * n] = A + B @ K
    aug[: 4 * n, 4 * n :] = B
    E = expm(aug * dt)
    phi, gam = E[: 4 * n, : 4 * n], E[: 4 * n, 4 * n :]
    out = [xi0]
    for v in v_seq:
        out.append(phi @ out[-1] + gam @ v)
    return np.array(out)


@pytest.fixture(scope="module")
def design_cache():
    return {}


def get_design(cache, n):
    if n not in cache:
        cache[n] = LinearDesign.place(n, [-2.0, -2.5, -3.0, -3.5])
    return cache[n]


@pytest.mark.parametrize("n", [1, 2, 5, 10, 20])
@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_state_from_xi_inverts_xi(n, gravity):
    rng = np.random.default_rng(100 + n)
    arm = ElasticArm(random_params(rng, n, gravity))
    x = np.concatenate(
        [rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, 2 * n)]
    )
    x[n : 2 * n] = x[:n] + rng.normal(0, 0.05, n)  # realistic spring deflections
    back = arm.state_from_xi(arm.xi(x))
    assert np.max(np.abs(back - x)) <= 1e-10 * max(1.0, np.max(np.abs(x)))
    # and the other way round, batched. This direction recovers ddq from the small spring
    # deflection theta - q = O(M ddq / Ke): the cancellation costs a factor ~ |theta| Ke / |M ddq|
    # of accuracy (about 1e3 here), hence the looser bound.
    xi = rng.normal(0, 1, (6, 4 * n))
    again = arm.xi(arm.state_from_xi(xi))
    assert np.max(np.abs(again - xi)) <= 1e-8 * max(1.0, np.max(np.abs(xi)))


@pytest.mark.parametrize("n", [2, 5])
def test_xi_matches_open_loop_derivatives(n):
    """q'' from xi equals the vector field; q''' equals the derivative of q'' along the flow
    (central differences with Richardson extrapolation, a check independent of the jets)."""
    rng = np.random.default_rng(7)
    arm = ElasticArm(random_params(rng, n, 9.81))
    x = arm.state_from_xi(rng.normal(0, 1, 4 * n))
    u = rng.normal(0, 5, n)
    dx = arm.state_derivative(x, u)
    xi = arm.xi(x)
    np.testing.assert_allclose(xi[2 * n : 3 * n], dx[2 * n : 3 * n], rtol=0, atol=1e-12)

    def ddq(h):
        return arm.state_derivative(x + h * dx, u)[2 * n : 3 * n]

    def central(h):
        return (ddq(h) - ddq(-h)) / (2 * h)

    h = 1e-3
    richardson = (4 * central(h / 2) - central(h)) / 3
    np.testing.assert_allclose(richardson, xi[3 * n :], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(("n", "tol"), [(2, 1e-8), (5, 1e-8), (20, 1e-5)])
def test_closed_loop_follows_linear_system(design_cache, n, tol):
    """xi(x(t)) of the nonlinear closed loop (tight DOP853) equals the linear solution over 5 s."""
    rng = np.random.default_rng(n)
    params = arm_preset("paper-5r") if n == 5 else uniform_arm(n, gravity=9.81 if n == 2 else 0)
    arm = ElasticArm(params)
    design = get_design(design_cache, n)
    dt = 0.1
    steps = 50
    xi0 = np.zeros(4 * n)
    xi0[:n] = rng.uniform(-1, 1, n)
    xi0[n:] = rng.normal(0, 0.3, 3 * n)
    v_seq = rng.normal(0, 3.0, (steps, n))
    x0 = arm.state_from_xi(xi0)
    xs = simulate_reference(arm, design, x0, v_seq, dt, rtol=1e-13, atol=1e-13)
    expected = linear_solution(design, xi0, v_seq, dt)
    got = arm.xi(xs)
    err = np.max(np.abs(got - expected)) / np.max(np.abs(expected))
    assert err <= tol, f"relative xi error {err:.2e} > {tol:.0e}"


@pytest.mark.parametrize("n", [1, 3, 5])
def test_exact_closed_loop_matches_independent_expm(design_cache, n):
    rng = np.random.default_rng(3)
    design = get_design(design_cache, n)
    xi0 = rng.normal(size=4 * n)
    v_seq = rng.normal(size=(20, n))
    exact = ExactClosedLoop(design, 0.05, substeps=4)
    traj = exact.rollout(xi0, v_seq)
    ref = linear_solution(design, xi0, v_seq, 0.05)
    np.testing.assert_allclose(traj[::4], ref, rtol=1e-12, atol=1e-12)
    # sub-samples: a finer independent solution at the sub-sample times
    fine = linear_solution(design, xi0, np.repeat(v_seq, 4, axis=0), 0.05 / 4)
    np.testing.assert_allclose(traj, fine, rtol=1e-11, atol=1e-11)
    # batched equals single
    batch = exact.rollout(np.stack([xi0, 2 * xi0]), np.stack([v_seq, -v_seq], axis=1))
    np.testing.assert_allclose(batch[:, 0], traj, rtol=1e-13, atol=1e-13)


def test_plant_rk4_converges_at_fourth_order(design_cache):
    """Plant-mode RK4 agrees with the exact mode, the error shrinking ~16x per halved step."""
    n = 5
    rng = np.random.default_rng(11)
    arm = ElasticArm(arm_preset("paper-5r"))
    design = get_design(design_cache, n)
    dt, steps = 0.05, 60
    xi0 = np.concatenate([rng.uniform(-1, 1, n), rng.normal(0, 0.3, 3 * n)])
    v_seq = rng.normal(0, 3.0, (steps, n))
    ref = ExactClosedLoop(design, dt).rollout(xi0, v_seq)
    errors = []
    for sub in (2, 4, 8, 16):
        xs, peaks, ok = PlantClosedLoop(arm, design, dt, substeps=sub).rollout(
            arm.state_from_xi(xi0), v_seq
        )
        assert ok and np.all(peaks > 0)
        errors.append(np.max(np.abs(xs[:, :n] - ref[:, :n])))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 11) and np.all(ratios < 22), (errors, ratios)
    assert errors[-1] < 1e-7


def test_plant_batch_equals_single(design_cache):
    n = 3
    rng = np.random.default_rng(5)
    arm = ElasticArm(uniform_arm(n, gravity=9.81))
    design = get_design(design_cache, n)
    loop = PlantClosedLoop(arm, design, 0.05, substeps=5, torque_limits=40.0)
    x = arm.state_from_xi(rng.normal(0, 1, (4, 4 * n)))
    v = rng.normal(0, 5, (4, n))
    batch = loop.step(x, v)
    for b in range(4):
        single = loop.step(x[b], v[b])
        np.testing.assert_array_equal(single.x, batch.x[b])
        assert single.peak_torque == batch.peak_torque[b]
        assert batch.peak_torque[b] <= 40.0


def test_mismatched_plant_and_torque_limits_change_the_motion(design_cache):
    """A plant 2 % heavier than the model, or saturated torques, leaves the linear chain; the
    reference integrator and RK4 still agree on the mismatched motion. (Larger mass errors
    destabilise the loop: the ``Ke q''`` term of sigma amplifies the error of the estimated
    ``q''`` by ``Ke / M``, see the ``PlantClosedLoop`` docstring.)"""
    n = 2
    arm = ElasticArm(uniform_arm(n))
    heavy = uniform_arm(n, total_link_mass=6.0 * 1.02)
    design = get_design(design_cache, n)
    x0 = arm.rest_state(np.array([0.3, -0.2]))
    v_seq = np.full((20, n), 4.0)
    nominal, _, _ = PlantClosedLoop(arm, design, 0.05, substeps=20).rollout(x0, v_seq)
    mism, _, _ = PlantClosedLoop(arm, design, 0.05, substeps=100, plant=heavy).rollout(x0, v_seq)
    ref = simulate_reference(arm, design, x0, v_seq, 0.05, plant=heavy, rtol=1e-11, atol=1e-11)
    assert np.max(np.abs(mism - nominal)) > 1e-3
    np.testing.assert_allclose(mism, ref, atol=1e-7)
    limited, peaks, _ = PlantClosedLoop(arm, design, 0.05, substeps=20, torque_limits=0.3).rollout(
        x0, v_seq
    )
    assert np.all(peaks <= 0.3)
    assert np.max(np.abs(limited - nominal)) > 1e-3


def test_bad_inputs_raise_naming_the_argument():
    arm = ElasticArm(uniform_arm(2))
    with pytest.raises(ValueError, match="q must have shape"):
        arm.mass_matrix(np.zeros(3))
    with pytest.raises(ValueError, match="x has non-finite"):
        arm.xi(np.array([np.nan, 0, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="w must have shape"):
        arm.linearizing_torque(np.zeros(8), np.zeros(3))
    with pytest.raises(TypeError, match="ArmParameters"):
        ElasticArm({"link_lengths": [1.0]})  # type: ignore[arg-type]


def test_simulator_bad_periods_and_limits_raise(design_cache):
    design = get_design(design_cache, 2)
    arm = ElasticArm(uniform_arm(2))
    with pytest.raises(ValueError, match="ExactClosedLoop: dt must be a positive"):
        ExactClosedLoop(design, -0.1)
    with pytest.raises(ValueError, match="PlantClosedLoop: substeps must be a positive integer"):
        PlantClosedLoop(arm, design, 0.1, substeps=0)
    with pytest.raises(ValueError, match="torque_limits must be > 0"):
        PlantClosedLoop(arm, design, 0.1, torque_limits=-1.0)
    with pytest.raises(ValueError, match="design has 2 links, arm has 3"):
        PlantClosedLoop(ElasticArm(uniform_arm(3)), design, 0.1)
