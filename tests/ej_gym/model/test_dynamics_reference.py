"""ElasticArm's link dynamics against independent rigid-body references (tests/reference_models.py).

The main reference is pinocchio (CRBA / RNEA / ABA on a chain built from ArmParameters); a second
one, for small N, is a numerical Euler-Lagrange derivation from the body positions. Both are
first checked against each other and against hand-derived 1- and 2-link formulas.
"""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.model.dynamics import ElasticArm
from ej_gym.model.params import ARM_PRESETS, ArmParameters
from tests.reference_models import (
    el_bias_forces,
    el_gravity,
    el_mass_matrix,
    reference_bias_forces,
    reference_gravity,
    reference_link_acceleration,
    reference_mass_matrix,
    reference_state_derivative,
)

RTOL = 1e-10
N_LINKS = [1, 2, 5, 10, 20]
GRAVITIES = [0.0, 9.81]
VARIANTS = ["generic", "edge"]
BATCH = 7


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _rng(*salt: float) -> np.random.Generator:
    return np.random.default_rng([round(1000 * s) for s in salt])


def random_params(rng: np.random.Generator, n: int, gravity: float, variant: str) -> ArmParameters:
    """Random positive arm parameters. ``edge``: COMs beyond the link tip on alternate links, a
    COM exactly at the joint, and every motor massless."""
    lengths = rng.uniform(0.1, 1.0, n)
    masses = rng.uniform(0.2, 3.0, n)
    coms = lengths * rng.uniform(0.05, 0.95, n)
    inertias = masses * lengths**2 * rng.uniform(0.02, 0.3, n)
    motor_masses = rng.uniform(0.1, 1.5, n)
    motor_inertias = rng.uniform(1e-5, 1e-2, n)
    if variant == "edge":
        coms[::2] = lengths[::2] * rng.uniform(1.05, 2.0, coms[::2].shape)
        if n > 1:
            coms[1] = 0.0
        motor_masses[:] = 0.0
    return ArmParameters(
        link_lengths=lengths,
        link_masses=masses,
        link_coms=coms,
        link_inertias=inertias,
        motor_masses=motor_masses,
        motor_inertias=motor_inertias,
        gear_ratios=rng.uniform(10.0, 150.0, n),
        stiffness=rng.uniform(100.0, 5000.0, n),
        link_damping=rng.uniform(0.0, 0.5, n),
        motor_damping=rng.uniform(0.0, 0.5, n),
        gravity=gravity,
    )


def random_angles(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.uniform(-np.pi, np.pi, shape)


def random_velocities(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.normal(0.0, 2.0, shape)


def random_state(rng: np.random.Generator, n: int, *batch: int) -> np.ndarray:
    """x = (q, theta, dq, dtheta)."""
    return np.concatenate(
        [
            random_angles(rng, *batch, n),
            random_angles(rng, *batch, n),
            random_velocities(rng, *batch, n),
            random_velocities(rng, *batch, n),
        ],
        axis=-1,
    )


def assert_close(ours: np.ndarray, ref: np.ndarray, what: str, rtol: float = RTOL) -> None:
    ours = np.asarray(ours)
    assert ours.shape == ref.shape, f"{what}: shape {ours.shape}, reference {ref.shape}"
    err = float(np.linalg.norm(ours - ref))
    scale = max(1.0, float(np.linalg.norm(ref)))
    assert err <= rtol * scale, f"{what}: |ours - ref| = {err:.3e}, |ref| = {scale:.3e}"


@pytest.fixture(scope="module")
def arm_class():
    return ElasticArm


# --------------------------------------------------------------------------------------------
# the references themselves
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("gravity", GRAVITIES)
def test_reference_single_link_closed_form(gravity):
    rng = _rng(1, gravity)
    p = random_params(rng, 1, gravity, "generic")
    m, c, inertia = p.link_masses[0], p.link_coms[0], p.link_inertias[0]
    for q in random_angles(rng, 5):
        qv, dq = np.array([q]), random_velocities(rng, 1)
        assert_close(reference_mass_matrix(p, qv), np.array([[inertia + m * c**2]]), "M", 1e-14)
        # No Coriolis term for one link; g = dV/dq with V = m g c sin q.
        g = np.array([m * gravity * c * np.cos(q)])
        assert_close(reference_bias_forces(p, qv, dq), g, "b", 1e-14)
        assert_close(reference_gravity(p, qv), g, "g", 1e-14)
    # The base motor does not move with any link.
    p2 = p.replace(motor_masses=[7.0], motor_inertias=[3.0])
    assert_close(reference_mass_matrix(p2, [0.3]), reference_mass_matrix(p, [0.3]), "M", 1e-15)


@pytest.mark.parametrize("gravity", GRAVITIES)
def test_reference_two_link_textbook(gravity):
    """The textbook two-link arm with the motor of joint 2 at the tip of link 1."""
    rng = _rng(2, gravity)
    p = random_params(rng, 2, gravity, "generic")
    (l1, _l2), (m1, m2), (c1, c2) = p.link_lengths, p.link_masses, p.link_coms
    (i1, i2), mr2, jm2 = p.link_inertias, p.motor_masses[1], p.motor_inertias[1]
    for _ in range(5):
        q, dq = random_angles(rng, 2), random_velocities(rng, 2)
        cos2, sin2 = np.cos(q[1]), np.sin(q[1])
        m11 = i1 + m1 * c1**2 + jm2 + mr2 * l1**2 + i2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cos2)
        m12 = i2 + m2 * (c2**2 + l1 * c2 * cos2)
        m22 = i2 + m2 * c2**2
        assert_close(reference_mass_matrix(p, q), np.array([[m11, m12], [m12, m22]]), "M", 1e-13)
        h = m2 * l1 * c2 * sin2
        coriolis = np.array([-h * (2 * dq[0] * dq[1] + dq[1] ** 2), h * dq[0] ** 2])
        g2 = m2 * c2 * gravity * np.cos(q[0] + q[1])
        g = np.array([(m1 * c1 + (m2 + mr2) * l1) * gravity * np.cos(q[0]) + g2, g2])
        assert_close(reference_gravity(p, q), g, "g", 1e-13)
        assert_close(reference_bias_forces(p, q, dq), coriolis + g, "b", 1e-13)


@pytest.mark.parametrize("gravity", GRAVITIES)
@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("variant", VARIANTS)
def test_reference_pinocchio_matches_euler_lagrange(n, gravity, variant):
    rng = _rng(3, n, gravity, VARIANTS.index(variant))
    p = random_params(rng, n, gravity, variant)
    for _ in range(2):
        q, dq = random_angles(rng, n), random_velocities(rng, n)
        assert_close(el_mass_matrix(p, q), reference_mass_matrix(p, q), "M", 1e-13)
        assert_close(el_gravity(p, q), reference_gravity(p, q), "g", 1e-13)
        # The q-derivatives of T are 8th-order finite differences: ~1e-13 in practice.
        assert_close(el_bias_forces(p, q, dq), reference_bias_forces(p, q, dq), "b", 1e-10)


@pytest.mark.parametrize("n", [2, 5, 20])
def test_reference_aba_consistent_with_crba_rnea(n):
    rng = _rng(4, n)
    p = random_params(rng, n, 9.81, "generic")
    q, dq, tau = random_angles(rng, n), random_velocities(rng, n), rng.normal(0, 10, n)
    ddq = reference_link_acceleration(p, q, dq, tau)
    m, b = reference_mass_matrix(p, q), reference_bias_forces(p, q, dq)
    assert_close(m, m.T, "M symmetric", 0.0)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    assert_close(m @ ddq + b, tau, "M ddq + b", 1e-11)


# --------------------------------------------------------------------------------------------
# ElasticArm against the references
# --------------------------------------------------------------------------------------------

CASES = [(n, g, v) for n in N_LINKS for g in GRAVITIES for v in VARIANTS]
CASE_IDS = [f"N{n}-g{g:g}-{v}" for n, g, v in CASES]


@pytest.mark.parametrize(("n", "gravity", "variant"), CASES, ids=CASE_IDS)
def test_mass_matrix_and_bias_forces_single(arm_class, n, gravity, variant):
    rng = _rng(5, n, gravity, VARIANTS.index(variant))
    p = random_params(rng, n, gravity, variant)
    arm = arm_class(p)
    for _ in range(3):
        q, dq = random_angles(rng, n), random_velocities(rng, n)
        m_ref = reference_mass_matrix(p, q)
        assert_close(arm.mass_matrix(q), m_ref, f"mass_matrix N={n} g={gravity} {variant}")
        assert_close(
            arm.bias_forces(q, dq),
            reference_bias_forces(p, q, dq),
            f"bias_forces N={n} g={gravity} {variant}",
        )
        assert_close(
            arm.bias_forces(q, np.zeros(n)),
            reference_gravity(p, q),
            f"bias_forces(dq=0) = g(q), N={n} g={gravity} {variant}",
        )


@pytest.mark.parametrize(("n", "gravity", "variant"), CASES, ids=CASE_IDS)
def test_mass_matrix_and_bias_forces_batch(arm_class, n, gravity, variant):
    rng = _rng(6, n, gravity, VARIANTS.index(variant))
    p = random_params(rng, n, gravity, variant)
    arm = arm_class(p)
    q, dq = random_angles(rng, BATCH, n), random_velocities(rng, BATCH, n)
    m_batch = np.asarray(arm.mass_matrix(q))
    b_batch = np.asarray(arm.bias_forces(q, dq))
    assert m_batch.shape == (BATCH, n, n)
    assert b_batch.shape == (BATCH, n)
    for row in range(BATCH):
        tag = f"N={n} g={gravity} {variant} row {row}"
        assert_close(m_batch[row], reference_mass_matrix(p, q[row]), f"mass_matrix batch {tag}")
        assert_close(
            b_batch[row], reference_bias_forces(p, q[row], dq[row]), f"bias_forces batch {tag}"
        )


def _check_state_derivative(p: ArmParameters, x: np.ndarray, u: np.ndarray, dx, tag: str) -> None:
    n = p.n_links
    q, theta, dq, dtheta = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
    dx = np.asarray(dx)
    assert dx.shape == (4 * n,), f"{tag}: shape {dx.shape}"
    np.testing.assert_array_equal(dx[:n], dq, err_msg=f"{tag}: dq/dt")
    np.testing.assert_array_equal(dx[n : 2 * n], dtheta, err_msg=f"{tag}: dtheta/dt")
    # Link: M ddq + C dq + g = tau with tau = Ke (theta - q) - Fq dq.
    tau = p.stiffness * (theta - q) - p.link_damping * dq
    ddq_ref = reference_link_acceleration(p, q, dq, tau)
    m_ref = reference_mass_matrix(p, q)
    b_ref = reference_bias_forces(p, q, dq)
    ddq = dx[2 * n : 3 * n]
    # Backward error (independent of the conditioning of M) ...
    residual = float(np.linalg.norm(m_ref @ ddq + b_ref - tau))
    scale = max(1.0, float(np.linalg.norm(tau) + np.linalg.norm(b_ref)))
    assert residual <= RTOL * scale, f"{tag}: |M ddq + b - tau| = {residual:.3e}, scale {scale:.3e}"
    # ... and forward error against ABA, loosened by cond(M) beyond 1e-10 when M is ill-conditioned.
    rtol = max(RTOL, np.finfo(float).eps * float(np.linalg.cond(m_ref)))
    assert_close(ddq, ddq_ref, f"{tag}: link acceleration vs aba", rtol)
    # Motor: J ddtheta = u - Ke (theta - q) - Ftheta dtheta, J = Jm r^2.
    j_reflected = p.motor_inertias * p.gear_ratios**2
    ddtheta_ref = (u - p.stiffness * (theta - q) - p.motor_damping * dtheta) / j_reflected
    assert_close(dx[3 * n :], ddtheta_ref, f"{tag}: motor acceleration", RTOL)
    assert_close(dx, reference_state_derivative(p, x, u), f"{tag}: dx", rtol)


@pytest.mark.parametrize(("n", "gravity", "variant"), CASES, ids=CASE_IDS)
def test_state_derivative(arm_class, n, gravity, variant):
    rng = _rng(7, n, gravity, VARIANTS.index(variant))
    p = random_params(rng, n, gravity, variant)
    arm = arm_class(p)
    for i in range(2):
        x, u = random_state(rng, n), rng.normal(0.0, 20.0, n)
        _check_state_derivative(p, x, u, arm.state_derivative(x, u), f"N={n} g={gravity} #{i}")
    xb, ub = random_state(rng, n, BATCH), rng.normal(0.0, 20.0, (BATCH, n))
    dxb = np.asarray(arm.state_derivative(xb, ub))
    assert dxb.shape == (BATCH, 4 * n)
    for row in range(BATCH):
        _check_state_derivative(
            p, xb[row], ub[row], dxb[row], f"batch N={n} g={gravity} {variant} row {row}"
        )


PRESETS = [(name, g) for name in sorted(ARM_PRESETS) for g in (None, 9.81)]


@pytest.mark.parametrize(
    ("name", "gravity"), PRESETS, ids=[f"{n}-g{'preset' if g is None else g}" for n, g in PRESETS]
)
def test_presets(arm_class, name, gravity):
    p = ARM_PRESETS[name]()
    if gravity is not None:
        p = p.replace(gravity=gravity)
    n = p.n_links
    arm = arm_class(p)
    rng = _rng(8, n, p.gravity, sorted(ARM_PRESETS).index(name))
    for i in range(2):
        x, u = random_state(rng, n), rng.normal(0.0, 20.0, n)
        q, dq = x[:n], x[2 * n : 3 * n]
        assert_close(arm.mass_matrix(q), reference_mass_matrix(p, q), f"{name} mass_matrix")
        assert_close(arm.bias_forces(q, dq), reference_bias_forces(p, q, dq), f"{name} bias")
        _check_state_derivative(p, x, u, arm.state_derivative(x, u), f"{name} #{i}")
    q, dq = random_angles(rng, BATCH, n), random_velocities(rng, BATCH, n)
    m_batch, b_batch = np.asarray(arm.mass_matrix(q)), np.asarray(arm.bias_forces(q, dq))
    for row in range(BATCH):
        assert_close(m_batch[row], reference_mass_matrix(p, q[row]), f"{name} batch M row {row}")
        assert_close(
            b_batch[row], reference_bias_forces(p, q[row], dq[row]), f"{name} batch b row {row}"
        )
