"""ej_gym.model.simulate: the exact closed loop against the matrix exponential of the flat system,
its sub-samples and rollouts against repeated steps, the plant loop against the exact one,
errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from ej_gym.model.linear import A_CHAIN
from ej_gym.model.simulate import ExactClosedLoop, PlantClosedLoop, block_to_flat, closed_loop
from ej_gym.task.scenario import Scenario


def _flat_system(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``xi' = Acl xi + B v`` in the flat layout, built entry by entry."""
    n = scenario.n_links
    K = scenario.design.K
    acl = np.zeros((4 * n, 4 * n))
    b = np.zeros((4 * n, n))
    for i in range(n):
        for r in range(4):
            for c in range(4):
                acl[r * n + i, c * n + i] = A_CHAIN[r, c] + (K[i, c] if r == 3 else 0.0)
        b[3 * n + i, i] = 1.0
    return acl, b


def test_exact_step_is_the_zero_order_hold_of_the_flat_system(planar2r: Scenario) -> None:
    dt = planar2r.control_period
    n = planar2r.n_links
    acl, b = _flat_system(planar2r)
    aug = np.zeros((5 * n, 5 * n))
    aug[: 4 * n, : 4 * n] = acl
    aug[: 4 * n, 4 * n :] = b
    e = scipy.linalg.expm(dt * aug)
    loop = ExactClosedLoop(planar2r.design, dt, 4)
    np.testing.assert_allclose(loop.Phi, e[: 4 * n, : 4 * n], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(loop.Gamma, e[: 4 * n, 4 * n :], rtol=1e-10, atol=1e-14)
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(3, 4 * n))
    v = rng.normal(size=(3, n))
    np.testing.assert_allclose(loop.step(xi, v), xi @ loop.Phi.T + v @ loop.Gamma.T, atol=1e-12)
    # the last sub-sample is the period's end; rollout samples are repeated sub-steps
    sub = loop.step_substeps(xi, v)
    assert sub.shape == (3, 4, 4 * n)
    np.testing.assert_allclose(sub[:, -1], loop.step(xi, v), atol=1e-12)
    vs = rng.normal(size=(5, n))
    traj = loop.rollout(xi[0], vs)
    assert traj.shape == (5 * 4 + 1, 4 * n)
    x = xi[0]
    for k in range(5):
        np.testing.assert_allclose(traj[4 * k + 1 : 4 * k + 5], loop.step_substeps(x, vs[k]))
        x = loop.step(x, vs[k])
    np.testing.assert_allclose(traj[-1], x, atol=1e-12)


def test_block_to_flat_places_each_link_block() -> None:
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(3, 4, 4))
    gamma = rng.normal(size=(3, 4))
    full, gfull = block_to_flat(phi, gamma)
    for i in range(3):
        for k in range(4):
            assert gfull[k * 3 + i, i] == gamma[i, k]
            for m in range(4):
                assert full[k * 3 + i, m * 3 + i] == phi[i, k, m]
    assert np.count_nonzero(full) == 3 * 16 and np.count_nonzero(gfull) == 3 * 4


def test_plant_loop_follows_the_exact_loop_through_the_linearization(planar2r: Scenario) -> None:
    dt = planar2r.control_period
    arm = planar2r.dynamics
    x0 = planar2r.rest_state(planar2r.init.center)
    rng = np.random.default_rng(2)
    v = 0.2 * rng.normal(size=(10, planar2r.n_links))
    xs, _, ok = PlantClosedLoop(arm, planar2r.design, dt, 40).rollout(x0, v)
    assert ok
    want = closed_loop(planar2r.design, dt).rollout(arm.xi(x0), v)
    np.testing.assert_allclose(arm.xi(xs), want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("cls", [ExactClosedLoop, closed_loop])
def test_period_and_substeps_are_checked(cls, planar2r: Scenario) -> None:
    name = "ExactClosedLoop" if cls is ExactClosedLoop else "closed_loop"
    with pytest.raises(ValueError, match=f"{name}: dt must be a positive finite time"):
        cls(planar2r.design, float("nan"))
    with pytest.raises(ValueError, match=f"{name}: substeps must be a positive integer"):
        cls(planar2r.design, 0.01, 1.5)
