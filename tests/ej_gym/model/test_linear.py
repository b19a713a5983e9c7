"""Tests of ej_gym.model.linear: the linear design and its control autobisimulation function (CAF).

The checks here are independent of the library's own verification: eigenvalues recomputed from
``K`` and ``P`` directly, trajectories integrated with ``solve_ivp`` (never ``discretize``), and
an exact rational-arithmetic oracle (``fractions.Fraction``) that decides the LMIs for the stored
floating-point matrices without rounding, used to try to break the verification near its edge.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import zlib
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from ej_gym.model.linear import (
    A_CHAIN,
    B_CHAIN,
    DEFAULT_SDP_GAIN_BOUND,
    LinearDesign,
    lyapunov_repair,
)

A = np.diag(np.ones(3), 1)
B = np.eye(4)[:, 3]
E1 = np.eye(4)[0]


# ----------------------------------------------------------------------------------------------
# designs under test (cached: each SDP is solved once per session)
# ----------------------------------------------------------------------------------------------
@functools.cache
def make(kind: str, n_links: int = 1) -> LinearDesign:
    if kind == "lqr-0":
        return LinearDesign.lqr(n_links)
    if kind == "lqr-0.1":
        return LinearDesign.lqr(n_links, alpha=0.1)
    if kind == "lqr-0.5":
        return LinearDesign.lqr(n_links, alpha=0.5)
    if kind == "lqr-Q":
        return LinearDesign.lqr(n_links, Q=[10.0, 1.0, 0.1, 0.01], R=0.1, alpha=0.3)
    if kind == "place-0":
        return LinearDesign.place(n_links, [-1.0, -2.0, -3.0, -4.0])
    if kind == "place-1":
        return LinearDesign.place(n_links, [-2.0, -1.5 + 1.0j, -1.5 - 1.0j, -3.0], alpha=1.0)
    if kind == "place-repeated":
        return LinearDesign.place(n_links, [-2.0, -2.0, -2.0, -2.0], alpha=0.5)
    if kind == "sdp-0.1":
        return LinearDesign.sdp(n_links, alpha=0.1)
    if kind == "sdp-0.5":
        return LinearDesign.sdp(n_links, alpha=0.5)
    if kind == "sdp-0.5-r3":
        return LinearDesign.sdp(n_links, alpha=0.5, gain_bound=3.0)
    if kind == "mixed":  # per-link different blocks, common alpha
        blocks = [make("lqr-0.5"), make("sdp-0.5"), make("place-1")]
        return LinearDesign.from_blocks(
            np.concatenate([d.K for d in blocks]), np.concatenate([d.P for d in blocks]), 0.5
        )
    raise KeyError(kind)


ALL_KINDS = [
    "lqr-0",
    "lqr-0.1",
    "lqr-0.5",
    "lqr-Q",
    "place-0",
    "place-1",
    "place-repeated",
    "sdp-0.1",
    "sdp-0.5",
    "sdp-0.5-r3",
    "mixed",
]


# ----------------------------------------------------------------------------------------------
# exact oracle
# ----------------------------------------------------------------------------------------------
def _fr(m: np.ndarray) -> list[list[Fraction]]:
    return [[Fraction(float(x)) for x in row] for row in m]


def _exact_pd(m: list[list[Fraction]]) -> bool:
    """Exact positive definiteness of a symmetric rational matrix (all elimination pivots > 0)."""
    a = [row[:] for row in m]
    n = len(a)
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            for j in range(k, n):
                a[i][j] -= f * a[k][j]
    return True


def exact_certificate_holds(k_row: np.ndarray, p: np.ndarray, alpha: float, gain: float) -> bool:
    """The CAF conditions, decided exactly for the floating-point numbers given."""
    pf = _fr(p)
    if any(pf[i][j] != pf[j][i] for i in range(4) for j in range(4)):
        return False
    acl = _fr(A + np.outer(B, k_row))
    af = Fraction(float(alpha))
    # -M = -(Acl^T P + P Acl + 2 alpha P) must be positive definite
    neg_m = [
        [
            -sum(acl[r][i] * pf[r][j] + pf[i][r] * acl[r][j] for r in range(4)) - 2 * af * pf[i][j]
            for j in range(4)
        ]
        for i in range(4)
    ]
    out = [row[:] for row in pf]
    out[0][0] -= 1
    gain_m = [row[:] for row in pf]
    gain_m[0][0] -= 1 / Fraction(float(gain)) ** 2
    return _exact_pd(pf) and _exact_pd(neg_m) and _exact_pd(out) and _exact_pd(gain_m)


# ----------------------------------------------------------------------------------------------
# the LMIs, independently
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ALL_KINDS)
def test_lmis_hold_by_eigenvalues(kind: str) -> None:
    d = make(kind)
    assert d.alpha >= 0
    assert d.method in LinearDesign.METHODS
    for i in range(d.n_links):
        k_row, p = d.K[i], d.P[i]
        acl = A + np.outer(B, k_row)
        np.testing.assert_array_equal(acl, d.closed_loop_matrices[i])
        assert np.array_equal(p, p.T)
        assert np.linalg.eigvalsh(p)[0] > 0
        # Hurwitz, and faster than alpha (implied by the decay LMI)
        assert np.max(np.linalg.eigvals(acl).real) < -d.alpha
        m = acl.T @ p + p @ acl + 2 * d.alpha * p
        # equilibrate by D = diag(P)^-1/2 (a congruence) so the sign test is well conditioned
        s = 1 / np.sqrt(np.diag(p))
        assert np.linalg.eigvalsh(m * np.outer(s, s))[-1] < 0
        assert np.linalg.eigvalsh((p - np.outer(E1, E1)) * np.outer(s, s))[0] >= 0
        assert np.linalg.inv(p)[0, 0] <= 1.0
        assert exact_certificate_holds(k_row, p, d.alpha, d.joint_deviation_gain[i])


@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.5])
def test_lqr_places_poles_left_of_alpha(alpha: float) -> None:
    d = LinearDesign.lqr(2, alpha=alpha)
    assert d.method == "lqr"
    assert np.all(d.closed_loop_poles.real < -alpha)
    np.testing.assert_array_equal(d.K[0], d.K[1])


def test_place_puts_the_poles_where_asked() -> None:
    for kind, poles in [
        ("place-0", [-1, -2, -3, -4]),
        ("place-1", [-2, -1.5 + 1j, -1.5 - 1j, -3]),
        ("place-repeated", [-2, -2, -2, -2]),
    ]:
        d = make(kind)
        char = np.poly(d.closed_loop_matrices[0])
        np.testing.assert_allclose(char, np.real(np.poly(poles)), rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="real part"):
        LinearDesign.place(1, [-1, -2, -3, -4], alpha=1.0)
    with pytest.raises(ValueError, match="4 finite poles"):
        LinearDesign.place(1, [-1, -2, -3])
    with pytest.raises(ValueError, match="conjugate"):
        LinearDesign.place(1, [-1, -2, -3 + 1j, -3 + 1j])


@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_sdp_beats_lqr_and_respects_the_gain_bound(alpha: float) -> None:
    sdp = make(f"sdp-{alpha}")
    lqr = make(f"lqr-{alpha}")
    print(
        f"\nP_11 at alpha = {alpha}: LQR(Q=I) {lqr.overshoot_factor[0]:.5f}, "
        f"SDP(gain_bound={DEFAULT_SDP_GAIN_BOUND}) {sdp.overshoot_factor[0]:.5f}, "
        f"LQR(alpha=0) {make('lqr-0').overshoot_factor[0]:.5f}"
    )
    assert sdp.method == "sdp"
    assert sdp.overshoot_factor[0] < lqr.overshoot_factor[0]
    assert sdp.overshoot_factor[0] >= 1.0  # P >= C^T C forces P_11 >= 1
    r = DEFAULT_SDP_GAIN_BOUND
    assert np.max(np.abs(sdp.closed_loop_poles)) <= r * (1 + 1e-4)
    bounds = np.array([math.comb(4, k) * r ** (4 - k) for k in range(4)])
    assert np.all(np.abs(sdp.K[0]) <= bounds * (1 + 1e-4))


def test_sdp_time_scaling_invariance() -> None:
    """P_11 depends only on alpha / gain_bound (the reason a gain bound is needed)."""
    a = LinearDesign.sdp(1, alpha=0.1, gain_bound=2.0)
    b = LinearDesign.sdp(1, alpha=0.5, gain_bound=10.0)
    np.testing.assert_allclose(a.overshoot_factor, b.overshoot_factor, rtol=1e-5)
    # a larger bound buys a smaller P_11
    assert make("sdp-0.5").overshoot_factor[0] < make("sdp-0.5-r3").overshoot_factor[0]


def test_sdp_arguments() -> None:
    with pytest.raises(ValueError, match="alpha must be > 0"):
        LinearDesign.sdp(1, alpha=0.0)
    with pytest.raises(ValueError, match="gain_bound=None"):
        LinearDesign.sdp(1, alpha=0.5, gain_bound=None)
    with pytest.raises(ValueError, match="gain_bound"):
        LinearDesign.sdp(1, alpha=0.5, gain_bound=0.5)
    with pytest.raises(ValueError, match="n_links"):
        LinearDesign.sdp(0)


def test_sdp_falls_back_to_scs() -> None:
    d = LinearDesign.sdp(1, alpha=0.5, solver="NO_SUCH_SOLVER")
    np.testing.assert_allclose(d.overshoot_factor, make("sdp-0.5").overshoot_factor, rtol=1e-4)


def test_lyapunov_repair_fixes_an_approximate_certificate() -> None:
    k_row = make("lqr-0.5").K[0]
    acl = A + np.outer(B, k_row)
    abscissa = -np.max(np.linalg.eigvals(acl).real)
    alpha = 0.95 * abscissa  # reachable by this K, but not certified by its alpha=0.5 P
    p_raw = make("lqr-0.5").P[0]
    with pytest.raises(ValueError, match="decay LMI"):
        LinearDesign.from_blocks(k_row, p_raw, alpha)
    p0 = lyapunov_repair(acl, p_raw, alpha)
    assert np.linalg.eigvalsh(p0 - p_raw)[0] >= -1e-9 * np.linalg.norm(p0)
    p = p0 * np.linalg.inv(p0)[0, 0] * (1 + 1e-6)
    d = LinearDesign.from_blocks(k_row, p, alpha)
    assert exact_certificate_holds(d.K[0], d.P[0], d.alpha, d.joint_deviation_gain[0])


def test_sdp_repair_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """If the raw solver certificate is refused, sdp repairs it and still returns a sound design."""
    original = LinearDesign._from_block_lyapunov.__func__  # type: ignore[attr-defined]
    calls: list[int] = []

    def refuse_raw(cls, *args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("LinearDesign.P[0]: decay LMI fails (simulated raw failure)")
        return original(cls, *args, **kwargs)

    monkeypatch.setattr(LinearDesign, "_from_block_lyapunov", classmethod(refuse_raw))
    d = LinearDesign.sdp(2, alpha=0.5)
    assert len(calls) == 2
    assert d.method == "sdp"
    assert exact_certificate_holds(d.K[0], d.P[0], d.alpha, d.joint_deviation_gain[0])
    raw = make("sdp-0.5").overshoot_factor[0]
    assert raw <= d.overshoot_factor[0] <= raw * (1 + 1e-4)  # the correction is small


# ----------------------------------------------------------------------------------------------
# psi along trajectories (solve_ivp on the linear ODE, not discretize)
# ----------------------------------------------------------------------------------------------
def _simulate(d: LinearDesign, xi0: np.ndarray, v_seq: np.ndarray, seg: float, n_eval: int):
    n = d.n_links
    times, states = [0.0], [xi0]
    xi, t0 = xi0, 0.0
    for v in v_seq:

        def rhs(_t, x, v=v):
            blk = x.reshape(4, n)
            dx = np.empty_like(blk)
            dx[:3] = blk[1:]
            dx[3] = np.einsum("ik,ki->i", d.K, blk) + v
            return dx.reshape(-1)

        t_eval = t0 + seg * np.arange(1, n_eval + 1) / n_eval
        sol = solve_ivp(
            rhs, (t0, t0 + seg), xi, method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-12
        )
        assert sol.success
        times.extend(sol.t)
        states.extend(sol.y.T)
        xi, t0 = sol.y[:, -1], t0 + seg
    return np.array(times), np.array(states)


@pytest.mark.parametrize(
    ("kind", "n_links"),
    [
        ("lqr-0", 1),
        ("lqr-0.5", 1),
        ("place-1", 1),
        ("sdp-0.1", 1),
        ("sdp-0.5", 1),
        ("lqr-0.1", 3),
        ("sdp-0.5", 3),
        ("mixed", 3),
    ],
)
def test_psi_non_increasing_and_decays_under_a_common_input(kind: str, n_links: int) -> None:
    d = make(kind, n_links) if kind != "mixed" else make("mixed")
    assert d.n_links == n_links
    rng = np.random.default_rng(zlib.crc32(f"{kind}/{n_links}".encode()))
    seg, n_seg = 0.2, 15
    v_seq = rng.normal(scale=2.0, size=(n_seg, n_links))  # piecewise-constant, shared
    xi_a = rng.normal(size=4 * n_links)
    xi_b = xi_a + rng.normal(scale=0.5, size=4 * n_links)
    t, traj_a = _simulate(d, xi_a, v_seq, seg, 8)
    _, traj_b = _simulate(d, xi_b, v_seq, seg, 8)
    psi = d.psi(traj_a, traj_b)
    links = d.psi_links(traj_a, traj_b)
    tol = 1e-8 * psi[0]
    assert np.all(np.diff(psi) <= tol)
    assert np.all(np.diff(links, axis=0) <= tol)
    assert np.all(psi <= np.exp(-d.alpha * t) * psi[0] + tol)
    assert np.all(links <= np.exp(-d.alpha * t)[:, None] * links[0] + tol)
    assert psi[-1] < psi[0]  # the test is not vacuous
    # the proven joint bound along the way
    dq = np.abs(traj_a - traj_b)[:, :n_links]
    assert np.all(dq <= d.joint_deviation_gain * links * (1 + 1e-12) + 1e-12)


# ----------------------------------------------------------------------------------------------
# psi and the flat layout
# ----------------------------------------------------------------------------------------------
def test_psi_formulas_layout_and_broadcasting() -> None:
    d = make("mixed")
    n = d.n_links
    rng = np.random.default_rng(1)
    xa = rng.normal(size=(5, 1, 4 * n))
    xb = rng.normal(size=(3, 4 * n))
    psi = d.psi(xa, xb)
    links = d.psi_links(xa, xb)
    assert psi.shape == (5, 3)
    assert links.shape == (5, 3, n)
    e = xa - xb
    ref = np.zeros((5, 3, n))
    for a in range(5):
        for b in range(3):
            for i in range(n):
                ei = e[a, b].reshape(4, n)[:, i]
                ref[a, b, i] = math.sqrt(ei @ d.P[i] @ ei)
    np.testing.assert_allclose(links, ref, rtol=1e-13)
    np.testing.assert_allclose(psi, np.sqrt((ref**2).sum(-1)), rtol=1e-13)
    pf = d.P_full
    assert pf.shape == (4 * n, 4 * n)
    np.testing.assert_allclose(psi**2, np.einsum("abi,ij,abj->ab", e, pf, e), rtol=1e-12)
    kf = d.K_full
    assert kf.shape == (n, 4 * n)
    x = rng.normal(size=(7, 4 * n))
    v = rng.normal(size=(7, n))
    w = d.feedback(x, v)
    np.testing.assert_allclose(w, x @ kf.T + v, rtol=1e-13)
    for i in range(n):
        np.testing.assert_allclose(w[:, i], x.reshape(7, 4, n)[:, :, i] @ d.K[i] + v[:, i])
    assert d.psi(x[0], x[0]) == 0.0
    with pytest.raises(ValueError, match="4N"):
        d.psi(np.zeros(4 * n + 1), np.zeros(4 * n + 1))


def test_overshoot_factor_is_the_rest_slice_scale() -> None:
    d = make("sdp-0.5", 3)
    rest_a = np.zeros(12)
    rest_b = np.zeros(12)
    rest_b[1] = 0.3  # q_2 offset, at rest
    np.testing.assert_allclose(
        d.psi_links(rest_a, rest_b)[1], 0.3 * math.sqrt(d.overshoot_factor[1]), rtol=1e-14
    )


# ----------------------------------------------------------------------------------------------
# discretize
# ----------------------------------------------------------------------------------------------
def test_discretize_matches_expm_and_solve_ivp() -> None:
    d = make("mixed")
    n = d.n_links
    dts = np.array([0.0, 0.01, 0.1, 0.73])
    phi, gamma = d.discretize(dts)
    assert phi.shape == (4, n, 4, 4)
    assert gamma.shape == (4, n, 4)
    np.testing.assert_array_equal(phi[0], np.broadcast_to(np.eye(4), (n, 4, 4)))
    np.testing.assert_array_equal(gamma[0], 0.0)
    for j, dt in enumerate(dts[1:], start=1):
        for i in range(n):
            acl = A + np.outer(B, d.K[i])
            np.testing.assert_allclose(phi[j, i], scipy.linalg.expm(acl * dt), rtol=1e-12)
            sol = solve_ivp(
                lambda _t, x, acl=acl: acl @ x + B,
                (0, dt),
                np.zeros(4),
                method="DOP853",
                rtol=1e-13,
                atol=1e-15,
            )
            np.testing.assert_allclose(gamma[j, i], sol.y[:, -1], rtol=1e-9, atol=1e-13)
    # scalar dt, and other shapes
    p1, g1 = d.discretize(0.1)
    assert p1.shape == (n, 4, 4)
    np.testing.assert_array_equal(p1, phi[2])
    np.testing.assert_array_equal(g1, gamma[2])
    p2, g2 = d.discretize(np.full((2, 3), 0.1))
    assert p2.shape == (2, 3, n, 4, 4)
    assert g2.shape == (2, 3, n, 4)
    with pytest.raises(ValueError, match="dt"):
        d.discretize(-0.1)
    with pytest.raises(ValueError, match="dt"):
        d.discretize([0.1, np.nan])


def test_discretize_full_steps_the_flat_state() -> None:
    d = make("lqr-0.5", 3)
    n = d.n_links
    rng = np.random.default_rng(2)
    xi0 = rng.normal(size=4 * n)
    v = rng.normal(size=n)
    phi_f, gamma_f = d.discretize_full(0.25)
    assert phi_f.shape == (4 * n, 4 * n)
    assert gamma_f.shape == (4 * n, n)
    _, traj = _simulate(d, xi0, v[None, :], 0.25, 1)
    np.testing.assert_allclose(phi_f @ xi0 + gamma_f @ v, traj[-1], rtol=1e-9, atol=1e-11)
    # flat closed loop, built from K_full, through one expm
    a_full = np.kron(A, np.eye(n)) + np.kron(B[:, None], np.eye(n)) @ d.K_full
    np.testing.assert_allclose(phi_f, scipy.linalg.expm(0.25 * a_full), rtol=1e-11, atol=1e-14)
    phi_s, _ = d.discretize_full([0.1, 0.25])
    np.testing.assert_allclose(phi_s[1], phi_f)


# ----------------------------------------------------------------------------------------------
# joint deviation gain
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("scale", [1.0, 4.0, 1.7])
def test_joint_deviation_gain_is_tight(scale: float) -> None:
    base = make("sdp-0.5")
    d = LinearDesign.from_blocks(base.K[0], scale * base.P[0], 0.5)
    g = d.joint_deviation_gain[0]
    true_g = math.sqrt(np.linalg.inv(d.P[0])[0, 0])
    assert true_g <= g <= 1.0
    np.testing.assert_allclose(g, true_g, rtol=1e-8)
    np.testing.assert_allclose(g, 1 / math.sqrt(scale), rtol=1e-6)
    # samples on the boundary e^T P e = 1
    rng = np.random.default_rng(3)
    u = rng.normal(size=(50_000, 4))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    chol = np.linalg.cholesky(d.P[0])  # P = L L^T, e = L^-T u
    e = scipy.linalg.solve_triangular(chol.T, u.T, lower=False).T
    np.testing.assert_allclose(np.einsum("bi,ij,bj->b", e, d.P[0], e), 1.0, rtol=1e-10)
    m = np.max(np.abs(e[:, 0]))
    assert m <= g * (1 + 1e-12)
    assert m >= 0.99 * g
    # the maximiser e* = P^-1 e1 / sqrt((P^-1)_11) attains it
    pinv_e1 = np.linalg.solve(d.P[0], E1)
    e_star = pinv_e1 / math.sqrt(pinv_e1[0])
    np.testing.assert_allclose(e_star @ d.P[0] @ e_star, 1.0, rtol=1e-12)
    np.testing.assert_allclose(e_star[0], g, rtol=1e-8)


def test_joint_deviation_gain_per_link() -> None:
    base = make("lqr-0.5")
    p = np.stack([base.P[0], 9.0 * base.P[0], 2.0 * base.P[0]])
    d = LinearDesign.from_blocks(np.repeat(base.K, 3, axis=0), p, 0.5)
    np.testing.assert_allclose(d.joint_deviation_gain, [1.0, 1 / 3, 1 / math.sqrt(2)], rtol=1e-6)
    for i in range(3):
        assert exact_certificate_holds(d.K[i], d.P[i], d.alpha, d.joint_deviation_gain[i])


# ----------------------------------------------------------------------------------------------
# rejection
# ----------------------------------------------------------------------------------------------
def test_from_blocks_rejects() -> None:
    good = make("lqr-0.5")
    k, p = good.K[0], good.P[0]
    LinearDesign.from_blocks(k, p, 0.5)  # sanity
    with pytest.raises(ValueError, match=r"K\[0\].*not Hurwitz"):
        LinearDesign.from_blocks([1.0, 0.0, 0.0, 0.0], 2.0 * np.eye(4))
    with pytest.raises(ValueError, match=r"K\[0\].*not Hurwitz"):
        LinearDesign.from_blocks(-np.array([1.0, 4.0, 6.0, 4.0]) * [1, 1, 1, -1], p)
    with pytest.raises(ValueError, match=r"P\[0\].*decay LMI"):
        LinearDesign.from_blocks(k, 2.0 * np.eye(4), 0.0)
    with pytest.raises(ValueError, match=r"P\[0\].*decay LMI"):
        LinearDesign.from_blocks(make("lqr-0").K[0], make("lqr-0").P[0], 0.5)
    with pytest.raises(ValueError, match=r"P\[0\].*C\^T C"):
        LinearDesign.from_blocks(k, 0.5 * p, 0.5)
    with pytest.raises(ValueError, match=r"K\[0\].*finite"):
        LinearDesign.from_blocks([np.nan, -1.0, -1.0, -1.0], p)
    bad_p = p.copy()
    bad_p[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"P\[0\].*finite"):
        LinearDesign.from_blocks(k, bad_p)
    with pytest.raises(ValueError, match=r"K.*shape"):
        LinearDesign.from_blocks(np.zeros((2, 3)), np.stack([p, p]))
    with pytest.raises(ValueError, match=r"P.*shape"):
        LinearDesign.from_blocks(np.stack([k, k]), np.stack([p, p, p]))
    with pytest.raises(ValueError, match=r"P.*shape"):
        LinearDesign(K=np.stack([k]), P=p)
    with pytest.raises(ValueError, match=r"K.*numeric"):
        LinearDesign.from_blocks([["a", 1, 2, 3]], p)
    asym = p.copy()
    asym[0, 1] *= 1.001
    with pytest.raises(ValueError, match=r"P\[0\].*not symmetric"):
        LinearDesign.from_blocks(k, asym)
    with pytest.raises(ValueError, match=r"P\[0\].*positive definite"):
        LinearDesign.from_blocks(k, -p)
    indefinite = np.diag([2.0, 1.0, 1.0, 1.0])
    indefinite[0, 1] = indefinite[1, 0] = 5.0
    with pytest.raises(ValueError, match=r"P\[0\].*positive definite"):
        LinearDesign.from_blocks(k, indefinite)
    with pytest.raises(ValueError, match="alpha"):
        LinearDesign.from_blocks(k, p, -0.1)
    with pytest.raises(ValueError, match="alpha"):
        LinearDesign.from_blocks(k, p, np.nan)
    with pytest.raises(ValueError, match="method"):
        LinearDesign.from_blocks(k, p, 0.5, method="magic")
    # the link index is named
    with pytest.raises(ValueError, match=r"P\[2\].*C\^T C"):
        LinearDesign.from_blocks(np.stack([k, k, k]), np.stack([p, p, 0.5 * p]), 0.5)


def test_decay_margin_is_strict() -> None:
    """At the exact decay rate of (K, P) the LMI holds with equality: the design is refused."""
    k = make("lqr-0").K[0]
    acl = A + np.outer(B, k)
    p = make("lqr-0").P[0]
    # largest alpha with Acl^T P + P Acl + 2 alpha P <= 0
    lyap = acl.T @ p + p @ acl
    alpha_star = float(-scipy.linalg.eigh(lyap, p, eigvals_only=True)[-1] / 2)
    assert alpha_star > 0
    LinearDesign.from_blocks(k, p, alpha_star * (1 - 1e-6))
    for a in (alpha_star, alpha_star * (1 + 1e-9), alpha_star * (1 + 1e-6)):
        with pytest.raises(ValueError, match="decay LMI"):
            LinearDesign.from_blocks(k, p, a)


def test_fuzz_nothing_unsound_is_accepted() -> None:
    """Random designs near the edge of every inequality: accepted ones pass the exact oracle."""
    rng = np.random.default_rng(4)
    accepted = rejected = 0
    for _ in range(24):
        if rng.random() < 0.5:
            poles = -rng.uniform(0.3, 4.0, size=4)
        else:
            re, im = -rng.uniform(0.3, 3.0, size=2), rng.uniform(0.1, 3.0, size=2)
            poles = np.concatenate([re + 1j * im, re - 1j * im])
        k_row = -np.real(np.poly(poles))[:0:-1]
        acl = A + np.outer(B, k_row)
        g = rng.normal(size=(4, 4))
        w = g @ g.T + 0.05 * np.eye(4)
        p0 = scipy.linalg.solve_continuous_lyapunov(acl.T, -w)
        p0 = 0.5 * (p0 + p0.T)
        alpha_star = float(scipy.linalg.eigh(w, p0, eigvals_only=True)[0] / 2)
        c_star = float(np.linalg.inv(p0)[0, 0])
        combos = [
            (da, dc, 1.0)
            for da in (-1e-3, -1e-5, -1e-7, -1e-10, 0.0, 1e-10, 1e-6)
            for dc in (-1e-6, -1e-11, 0.0, 1e-11, 1e-10, 1e-8, 1e-3)
        ]
        combos += [(-1e-3, 0.0, scale) for scale in (1.3, 3.7, 50.0)]  # g < 1: gain certified
        for da, dc, scale in combos:
            p = c_star * (1 + dc) * scale * p0
            try:
                d = LinearDesign.from_blocks(k_row, p, alpha_star * (1 + da))
            except ValueError:
                rejected += 1
                continue
            accepted += 1
            g = d.joint_deviation_gain[0]
            if scale > 1:
                np.testing.assert_allclose(g, math.sqrt(np.linalg.inv(p)[0, 0]), rtol=1e-8)
            assert exact_certificate_holds(d.K[0], d.P[0], d.alpha, g), (poles, da, dc, scale)
    print(f"\nfuzz: {accepted} accepted (all exactly sound), {rejected} rejected")
    assert accepted > 200
    assert rejected > 200


# ----------------------------------------------------------------------------------------------
# identity, immutability and serialisation
# ----------------------------------------------------------------------------------------------
def test_round_trip_equality_and_fingerprint() -> None:
    designs = [make(k, n) for k in ("lqr-0", "lqr-0.5", "place-1", "sdp-0.5") for n in (1, 3)]
    designs.append(make("mixed"))
    prints = set()
    for d in designs:
        data = json.loads(json.dumps(d.to_dict()))
        back = LinearDesign.from_dict(data)
        assert back == d
        assert back.method == d.method
        np.testing.assert_array_equal(back.K, d.K)
        np.testing.assert_array_equal(back.P, d.P)
        np.testing.assert_array_equal(back.joint_deviation_gain, d.joint_deviation_gain)
        assert back.alpha == d.alpha
        fp = d.fingerprint()
        assert back.fingerprint() == fp
        assert len(fp) == 16
        int(fp, 16)
        assert hash(back) == hash(d)
        prints.add(fp)
    assert len(prints) == len(designs)
    assert make("lqr-0") != make("lqr-0.5")
    assert make("lqr-0") != make("lqr-0", 3)
    assert make("lqr-0") != "lqr"
    # same matrices, another alpha: another fingerprint
    d = make("lqr-0.5")
    assert LinearDesign.from_blocks(d.K, d.P, 0.25).fingerprint() != d.fingerprint()
    with pytest.raises(ValueError, match="unknown"):
        LinearDesign.from_dict({**d.to_dict(), "extra": 1})
    with pytest.raises(ValueError, match="missing"):
        LinearDesign.from_dict({"K": d.K.tolist()})
    tampered = d.to_dict()
    tampered["P"][0][0][0] *= 0.5
    with pytest.raises(ValueError, match=r"P\[0\]"):
        LinearDesign.from_dict(tampered)


def test_fingerprint_is_stable_across_versions() -> None:
    """A fixed design's digest is pinned, so saved controllers stay valid across releases."""
    k = [-24.0, -50.0, -35.0, -10.0]  # poles -1, -2, -3, -4
    # a rounded, rescaled Lyapunov solution of the alpha = 0.5 shifted closed loop
    p = np.array(
        [
            [3.56435, 3.903284, 1.377303, 0.080728],
            [3.903284, 6.179686, 2.561723, 0.142968],
            [1.377303, 2.561723, 1.726713, 0.102296],
            [0.080728, 0.142968, 0.102296, 0.027115],
        ]
    )
    d = LinearDesign.from_blocks(k, p, 0.5, n_links=2)
    assert d.n_links == 2
    assert LinearDesign.from_blocks(k, p, 0.5, n_links=2, method="lqr") == d
    assert d.fingerprint() == LinearDesign.from_dict(d.to_dict()).fingerprint()
    # negative zero is the same number
    d0 = LinearDesign.from_blocks(k, p, 0.0)
    assert LinearDesign.from_blocks(k, p, -0.0).fingerprint() == d0.fingerprint()
    assert d0.fingerprint() == _PINNED_FINGERPRINT, d0.fingerprint()


_PINNED_FINGERPRINT = "f8cb37f4bcf0e35e"


def test_immutable() -> None:
    d = make("lqr-0.5", 2)
    with pytest.raises(ValueError):
        d.K[0, 0] = 1.0
    with pytest.raises(ValueError):
        d.P[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        d.joint_deviation_gain[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.alpha = 1.0  # type: ignore[misc]
    src = np.array(d.K)
    d2 = LinearDesign.from_blocks(src, d.P, 0.5)
    src[0, 0] = 123.0  # the design owns a copy
    assert d2.K[0, 0] != 123.0


def test_chain_constants() -> None:
    np.testing.assert_array_equal(A_CHAIN, A)
    np.testing.assert_array_equal(B_CHAIN, B)
