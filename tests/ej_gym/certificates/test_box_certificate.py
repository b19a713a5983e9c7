"""Init-slice box certificates tried against sampled, boundary and adversarial initial states.

Every box proven here is checked by simulation: states in the certified box (all corners, points
on every face, interior points) are rolled out under the same ``v(t)`` in the exact mode at twice
the certificate's sub-sampling and in plant mode (RK4 on the nonlinear arm, fine steps), and
every one must avoid collision up to the box's arrival time and be in the Goal at it (1000 states
per preset by exact mode and DOP853: ``test_box_certificate_reference.py``). An adversarial
search over the box's faces must find no violation, while the same search over three times the
box must (so the check can fail). The pieces of the proof (the transition matrices, the window
bound, the second-order remainder, the compiled tube terms and row scales) are tested against
independent references first.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.box import (
    OFF_SLICE_TOLERANCE,
    _row_scales,
    _tube,
    certify_box,
    transition_at_samples,
    window_growth,
)
from ej_gym.certificates.falsify import (
    box_adversarial_search,
    box_boundary_check,
    box_margins,
    box_tightness,
)
from ej_gym.certificates.rollout import certify_rollout, nominal_trajectory
from ej_gym.model.simulate import PlantClosedLoop
from ej_gym.task.scenario import InitSet, load_scenario
from tests.ej_gym.demos import witness_demo

CHECK_SAMPLES = 16  # sub-samples per period of the checking rollouts (the certificate uses 8)


def _in_box(ball, xi):
    """Whether ``xi`` lies in the ball's Init-slice box set."""
    from ej_gym.certificates.sets import InitSliceBox

    return ball.first(InitSliceBox).contains_xi(xi, ball.xi0, None)


def box_points(box: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """Offsets (count, D) in the box: every corner (or random ones beyond 2^10), points on every
    face, interior points; the corners and faces make up most of them."""
    d = box.shape[0]
    if d <= 9:
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))
    else:
        corners = rng.choice([-1.0, 1.0], size=(512, d))
    faces = rng.uniform(-1.0, 1.0, size=(count, d))
    j = rng.integers(0, d, size=count)
    faces[np.arange(count), j] = rng.choice([-1.0, 1.0], size=count)
    inner = rng.uniform(-1.0, 1.0, size=(count // 4, d))
    u = np.concatenate([corners, faces, inner])[:count]
    return u * box


def velocity_scenario():
    """paper-5r with a velocity box in Init (joint speeds within +-0.05 rad/s)."""
    sc = load_scenario("paper-5r")
    n = sc.n_links
    init = InitSet(sc.init.q_low, sc.init.q_high, -0.05 * np.ones(n), 0.05 * np.ones(n))
    return sc.replace(init=init, name="paper-5r-velocity")


@pytest.fixture(scope="module")
def paper_box(paper):
    x0, v = witness_demo(paper)
    return certify_rollout(paper, x0, v, per_link=True)


# -- the pieces of the proof ----------------------------------------------------------------------


def test_transitions_match_expm(paper):
    """``Phi(m h)`` by repeated products equals ``expm(Acl m h)``."""
    h = paper.control_period / 8
    phi = transition_at_samples(paper.design, h, 2001)
    acl = np.asarray(paper.design.closed_loop_matrices)
    for m in (0, 1, 7, 400, 2000):
        ref = np.stack([scipy.linalg.expm(a * m * h) for a in acl])
        np.testing.assert_allclose(phi[m], ref, rtol=1e-9, atol=1e-12)


def test_window_growth_bounds_transition_change(paper):
    """(B2): ``|expm(Acl tau) - I| <= E`` elementwise for every ``|tau| <= r``."""
    r = paper.control_period / 16
    e = window_growth(paper.design, r)
    acl = np.asarray(paper.design.closed_loop_matrices)
    for tau in np.linspace(-r, r, 41):
        for j, a in enumerate(acl):
            change = np.abs(scipy.linalg.expm(a * tau) - np.eye(4))
            assert np.all(change <= e[j] + 1e-15)
    # and it is not vacuous: the bound is attained to within its inflation at tau = r
    change = np.abs(scipy.linalg.expm(acl[0] * r) - np.eye(4))
    assert np.max(change) > 0.5 * np.max(e[0])


def test_second_order_remainder_of_a_rotation():
    """(B4): ``u(phi + d) - u(phi) - d u_perp(phi) = (cos d - 1) u + (sin d - d) u_perp`` with
    ``-d^2/2 <= cos d - 1 <= 0`` and ``|sin d - d| <= min(|d|/6, 1/2) d^2``."""
    rng = np.random.default_rng(0)
    phi = rng.uniform(-np.pi, np.pi, 2000)
    d = rng.uniform(-4.0, 4.0, 2000)

    def u(a):
        return np.stack([np.cos(a), np.sin(a)], axis=-1)

    def perp(a):
        return np.stack([-np.sin(a), np.cos(a)], axis=-1)

    r = u(phi + d) - u(phi) - d[:, None] * perp(phi)
    along = np.sum(r * u(phi), axis=1)
    across = np.sum(r * perp(phi), axis=1)
    assert np.all(along <= 1e-15) and np.all(along >= -(d**2) / 2 - 1e-15)
    assert np.all(np.abs(across) <= np.minimum(np.abs(d) / 6, 0.5) * d**2 + 1e-15)


def test_tube_terms_match_the_formulas(paper):
    """The compiled tube terms of (B1)-(B3) equal the formulas written out with numpy."""
    x0, v = witness_demo(paper)
    n, s = paper.n_links, 8
    h = paper.control_period / s
    design = paper.design
    xi, _ = nominal_trajectory(design, paper.dynamics.xi(x0), v, paper.control_period, s)
    xi = xi[:900]
    m_all = xi.shape[0]
    for off in (1, 2):
        phi = transition_at_samples(design, h, m_all)
        ehalf = window_growth(design, 0.5 * h)
        blocks = xi.reshape(m_all, 4, n).transpose(0, 2, 1)
        z = -blocks[0].copy()
        z[:, :off] = 0.0
        idx = np.arange(m_all)
        v_r = np.ascontiguousarray(v[np.minimum(idx // s, v.shape[0] - 1)])
        v_l = np.ascontiguousarray(v[np.maximum((idx - 1) // s, 0)])
        w_r, w_l = design.feedback(xi, v_r), design.feedback(xi, v_l)
        tol = OFF_SLICE_TOLERANCE * np.array([0.0, 1.0, 20.0, 300.0])  # per derivative order
        got = _tube(
            phi, ehalf, np.ascontiguousarray(blocks), z, np.asarray(design.K), v_r, v_l, h, off,
            tol,
        )  # fmt: skip
        aphi = np.abs(phi)
        pz = np.einsum("mjab,jb->mja", phi, z)
        e0 = ehalf[None, :, 0, :]
        window = aphi[:, :, 0, :] + np.einsum("xji,mjic->mjc", e0, aphi)
        f_exact = np.abs(pz[:, :, 0]) + np.sum(tol[off:] * aphi[:, :, 0, off:], axis=2)
        fbar = (
            np.abs(pz[:, :, 0])
            + np.sum(e0 * np.abs(pz), axis=2)
            + np.sum(tol[off:] * window[:, :, off:], axis=2)
        )
        yr = np.concatenate([blocks[:, :, 1:], w_r[:, :, None]], axis=2)
        yl = np.concatenate([blocks[:, :, 1:], w_l[:, :, None]], axis=2)
        e1 = ehalf[None, :, 1, :]
        accel = np.abs(blocks[:, :, 2]) + np.maximum(
            np.sum(e1 * np.abs(yr), axis=2), np.sum(e1 * np.abs(yl), axis=2)
        )
        d0 = 0.5 * h * np.abs(blocks[:, :, 1]) + 0.125 * h * h * accel + fbar
        want = (aphi[:, :, 0, 0], aphi[:, :, 0, 1], f_exact, window[:, :, 0], window[:, :, 1], d0)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-300)


def test_row_scales_are_the_largest_feasible_scales():
    """Each row's scale ``t`` (the exact check of the box program) satisfies the row at ``t x``
    and violates it just above, against the row evaluated directly."""
    rng = np.random.default_rng(8)
    k, n = 400, 6
    c, w = rng.uniform(0, 2, (k, n)), rng.uniform(0, 1, (k, n))
    d0, b11, b12 = (
        rng.uniform(0, 0.01, (k, n)),
        rng.uniform(0, 1, (k, n)),
        rng.uniform(0, 1, (k, n)),
    )
    g = rng.uniform(-0.01, 1.0, k)
    h, kk = rng.uniform(0, 0.2, n), rng.uniform(0, 0.2, n)

    def value(t):
        d = d0 + t[:, None] * (b11 * h + b12 * kk)
        return np.sum(c * d, axis=1) + np.sum(w * np.cumsum(d, axis=1) ** 2, axis=1)

    t = _row_scales(g, c, w, d0, b11, b12, h, kk)
    infeasible = value(np.zeros(k)) >= g
    assert np.all(t[infeasible] == 0.0) and np.any(infeasible)
    ok = ~infeasible
    assert np.all(value(t)[ok] <= g[ok] * (1 + 1e-12) + 1e-15)
    assert np.all(value(t * (1 + 1e-9))[ok] > g[ok])


# -- the certificate's fields ---------------------------------------------------------------------


def test_box_fields_and_size(paper, paper_box):
    cert = paper_box
    assert cert.valid and cert.box is not None and cert.box.shape == (paper.n_links,)
    assert np.all(cert.box > 0) and np.all(cert.box <= 2 * paper.init.half_widths)
    assert cert.box_binding in ("goal", "unsafe", "cap")
    assert cert.box_arrival_time is not None and cert.box_arrival_time <= paper.t_max
    assert cert.summary()["box"] == cert.box.tolist()
    ball = cert.ball()
    np.testing.assert_array_equal(ball.box, cert.box)
    lo, hi = ball.box_bounds()
    assert np.all(lo > ball.xi0[:5] - cert.box) and np.all(hi < ball.xi0[:5] + cert.box)
    # the box holds far more than the per-link set's inscribed box (the set it replaces)
    per_link_box = cert.deltas / np.sqrt(cert.design.P[:, 0, 0])
    assert np.prod(cert.box / per_link_box) > 20.0


def test_box_off_by_default_is_absent(paper):
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v, box=False)
    assert cert.box is None and cert.box_binding is None and cert.valid


def test_box_membership_tolerates_rounding_off_the_slice(paper, paper_box):
    ball = paper_box.ball()
    n = paper.n_links
    xi = np.zeros((3, 4 * n))
    xi[:, :n] = ball.xi0[:n]
    xi[1, n] = 0.5 * OFF_SLICE_TOLERANCE
    xi[2, n] = 2.0 * OFF_SLICE_TOLERANCE
    np.testing.assert_array_equal(_in_box(ball, xi), [True, True, False])
    states = paper.rest_state(ball.xi0[:n] + 0.999 * ball.box * np.array([1, -1, 1, -1, 1]))
    assert _in_box(ball, paper.dynamics.xi(states))


def test_no_box_when_the_nominal_collides(paper):
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v)
    xi, _ = nominal_trajectory(paper.design, cert.xi0, v, paper.control_period, 8)
    # claim an arrival only after a sub-sample that the obstacles rule out: move the post there
    from ej_gym.task.geometry import Circle

    tip = paper.joint_positions(xi[400, :5])[-1]
    blocked = paper.replace(obstacles=(*paper.obstacles, Circle(tip, 0.05)))
    ok = np.ones(xi.shape[0], dtype=bool)
    ok[:401] = False
    proof = certify_box(blocked, paper.design, xi, v, samples_per_period=8, goal_ok=ok)
    assert proof.box is None


# -- soundness by simulation -----------------------------------------------------------------------


def _certified(scenario, start=None):
    x0, v = witness_demo(scenario, start)
    cert = certify_rollout(scenario, x0, v)
    assert cert.box is not None, f"{scenario.name}: no box proven for the witness demonstration"
    return cert


@pytest.mark.slow
def test_box_sound_from_random_starts(paper):
    rng = np.random.default_rng(3)
    for _ in range(2):
        cert = _certified(paper, rng.uniform(paper.init.q_low, paper.init.q_high))
        off = box_points(cert.box, rng, 600)
        assert np.all(box_margins(paper, cert, off, samples_per_period=CHECK_SAMPLES) > 0)


@pytest.mark.slow
def test_box_sound_in_plant_mode(paper, paper_box):
    """Plant mode: RK4 on the nonlinear arm under the linearizing torque (8 steps per checking
    sub-sample) from 200 box states (DOP853 from 1000: ``test_box_certificate_reference.py``)."""
    cert = paper_box
    n = paper.n_links
    rng = np.random.default_rng(4)
    off = box_points(cert.box, rng, 200)
    arm = paper.dynamics
    states = paper.rest_state(cert.xi0[:n] + off)
    loop = PlantClosedLoop(arm, cert.design, cert.dt / CHECK_SAMPLES, substeps=8)
    stop = round(cert.box_arrival_time / cert.dt * CHECK_SAMPLES)
    x = states.copy()
    worst = paper.link_clearances(x[:, :n]).min(axis=1)
    k = 0
    at_arrival = None
    for period in range(cert.v.shape[0]):
        vk = np.ascontiguousarray(np.broadcast_to(cert.v[period], (x.shape[0], n)))
        for _ in range(CHECK_SAMPLES):
            res = loop.step(x, vk)
            assert np.all(res.ok)
            x = res.x
            k += 1
            if k <= stop:
                worst = np.minimum(worst, paper.link_clearances(x[:, :n]).min(axis=1))
            if k == stop:
                at_arrival = x.copy()
        if k >= stop:
            break
    assert at_arrival is not None
    assert np.all(worst > 0) and np.all(paper.goal_margin(at_arrival[:, :n]) > 0)


@pytest.mark.slow
def test_box_boundary_check_passes_the_box_and_fails_three_times_it(paper, paper_box):
    """The check ``ej-gym verify`` runs on saved boxes: plant-mode rollouts from corners and
    faces succeed for the certified box and not all do for three times it (it can fail)."""

    ball = paper_box.ball()
    good = box_boundary_check(paper, paper_box.design, [ball], 40, np.random.default_rng(9))
    assert good.n_states == 40 and good.n_boxes == 1 and good.failures == []
    big = CertifiedBall.from_radii(
        ball.x0, ball.xi0, 0.0, None, ball.v, ball.dt, box=3.0 * ball.box
    )
    bad = box_boundary_check(paper, paper_box.design, [big], 40, np.random.default_rng(9))
    assert bad.failures and all(i == 0 for i, _ in bad.failures)
    with pytest.raises(ValueError, match="n_states"):
        box_boundary_check(paper, paper_box.design, [ball], -1, np.random.default_rng(0))


@pytest.mark.slow
def test_adversarial_search_on_the_faces_fails_only_beyond_the_box(paper, paper_box):
    """No violation on the box's faces; the same search on three times the box finds one (so the
    search can fail, and the box is not vacuously small)."""
    rng = np.random.default_rng(5)
    inside, _ = box_adversarial_search(paper, paper_box, 1.0, rng, rounds=6, batch=48)
    outside, _ = box_adversarial_search(paper, paper_box, 3.0, rng, rounds=6, batch=48)
    assert inside > 0.0
    assert outside <= 0.0


@pytest.mark.slow
def test_box_tightness_is_reported(paper, paper_box):
    """The certified half-width against the smallest failing scale along the corners: at most
    1 (soundness along the corners), and well above the old per-link set's."""
    t = box_tightness(paper, paper_box, np.random.default_rng(6), criterion="claim", bisections=6)
    assert t is not None and 0.5 < t <= 1.0


def test_repr_is_a_short_summary(paper_box):
    text = repr(paper_box)
    assert text.startswith("Certificate(valid=True, delta=") and "box=" in text
    assert len(text) < 300
    ball = repr(paper_box.ball())
    assert ball.startswith("CertifiedBall(") and len(ball) < 200
