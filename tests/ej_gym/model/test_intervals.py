"""Interval arithmetic against exact references: rational arithmetic (``fractions``) for the
field operations and sums, 60-digit ``mpmath`` for cos and sin, and the enclosure of a linear
solve against exact rational Gaussian elimination; the arm's interval dynamics against the
compiled float kernels (torque) and a Richardson-extrapolated derivative along a perturbed
plant (model error), at sampled states and parameters inside the boxes."""

from __future__ import annotations

from fractions import Fraction

import mpmath
import numpy as np
import pytest

from ej_gym.model.dynamics import ElasticArm
from ej_gym.model.interval_dynamics import (
    IntervalModel,
    WindowBox,
    model_error_enclosure,
    torque_enclosure,
)
from ej_gym.model.intervals import Interval, solve_enclosure
from ej_gym.task.scenario import load_scenario


def _inside(iv: Interval, exact) -> bool:
    """Whether the exact value (Fraction or mpf) lies in the float interval (its rounded-out
    bounds, compared exactly)."""
    return Fraction(float(iv.lo)) <= exact <= Fraction(float(iv.hi))


def _sample(rng, mid, rad):
    """An exact rational point of ``[mid - rad, mid + rad]``."""
    t = Fraction(float(rng.uniform(-1, 1)))
    return Fraction(float(mid)) + t * Fraction(float(rad))


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "square"])
def test_field_operations_contain_every_exact_result(op):
    rng = np.random.default_rng(0)
    for _ in range(300):
        scale = 10.0 ** rng.integers(-8, 8, size=2)
        am, bm = rng.normal(size=2) * scale
        ar, br = np.abs(rng.normal(size=2)) * scale * 10.0 ** rng.integers(-17, -1, size=2)
        if op == "div":
            bm = abs(bm) + 4 * br + 1e-300
        a, b = Interval(am, ar), Interval(bm, br)
        ops = {
            "add": lambda p, q: p + q, "sub": lambda p, q: p - q, "mul": lambda p, q: p * q,
            "div": lambda p, q: p / q, "square": lambda p, q: p.square(),
        }  # fmt: skip
        got = ops[op](a, b)
        for _ in range(5):
            x, y = _sample(rng, am, ar), _sample(rng, bm, br)
            exact = {"add": x + y, "sub": x - y, "mul": x * y, "div": x / y, "square": x * x}[op]
            assert _inside(got, exact), (op, am, ar, bm, br)


def test_sums_contain_the_exact_sum_for_any_order():
    rng = np.random.default_rng(1)
    for _ in range(100):
        mid = rng.normal(size=37) * 10.0 ** rng.integers(-3, 3, size=37)
        rad = np.abs(mid) * 1e-12
        iv = Interval(mid, rad)
        s, c = iv.sum(), iv.cumsum()
        pts = [_sample(rng, m, r) for m, r in zip(mid, rad, strict=True)]
        assert _inside(s, sum(pts))
        for k in (0, 5, 36):
            assert _inside(c[k], sum(pts[: k + 1]))
        r = iv.rev_cumsum()
        assert _inside(r[3], sum(pts[3:]))


def test_cos_and_sin_contain_the_exact_values():
    mpmath.mp.dps = 60
    rng = np.random.default_rng(2)
    for _ in range(300):
        m = float(rng.uniform(-20, 20))
        r = float(abs(rng.normal()) * 10.0 ** rng.integers(-15, 0))
        iv = Interval(m, r)
        for _ in range(3):
            x = _sample(rng, m, r)
            xm = mpmath.mpf(x.numerator) / x.denominator
            for got, exact in ((iv.cos(), mpmath.cos(xm)), (iv.sin(), mpmath.sin(xm))):
                assert mpmath.mpf(float(got.lo)) <= exact <= mpmath.mpf(float(got.hi))


def _exact_solve(a, b):
    n = len(b)
    m = [[Fraction(float(a[i][j])) for j in range(n)] + [Fraction(float(b[i]))] for i in range(n)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[p] = m[p], m[c]
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                m[r] = [x - f * y for x, y in zip(m[r], m[c], strict=True)]
    return [m[i][n] / m[i][i] for i in range(n)]


def test_solve_enclosure_contains_exact_solutions_and_refuses_singular_matrices():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 6))
        base = rng.normal(size=(n, n))
        a_mid = base @ base.T + n * np.eye(n)
        a_rad = np.abs(a_mid) * 1e-6
        b_mid, b_rad = rng.normal(size=n), np.full(n, 1e-6)
        enc = solve_enclosure(Interval(a_mid, a_rad), Interval(b_mid, b_rad))
        for _ in range(3):
            a = [
                [float(_sample(rng, a_mid[i, j], a_rad[i, j])) for j in range(n)] for i in range(n)
            ]
            b = [float(_sample(rng, b_mid[i], b_rad[i])) for i in range(n)]
            x = _exact_solve(a, b)
            assert all(_inside(enc[i], x[i]) for i in range(n))
    with pytest.raises(ValueError, match="too wide or near singular"):
        solve_enclosure(Interval(np.ones((2, 2)), 0.1), Interval(np.ones(2)))


@pytest.fixture(scope="module")
def windows():
    """Random windows of linear coordinates about physical magnitudes of paper-5r, and w."""
    sc = load_scenario("paper-5r")
    n = sc.n_links
    rng = np.random.default_rng(4)
    w_count = 24
    centre = np.concatenate(
        [rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-4, 4, n)]
    )
    mid = centre[None] + rng.normal(0, 0.2, (w_count, 4 * n))
    rad = np.abs(rng.normal(0, 1e-3, (w_count, 4 * n)))
    k = np.asarray(sc.design.K)
    v = rng.uniform(-300, 300, (w_count, n))
    w_mid = np.einsum("ik,wki->wi", k, mid.reshape(w_count, 4, n)) + v
    w_rad = np.einsum("ik,wki->wi", np.abs(k), rad.reshape(w_count, 4, n)) * (1 + 1e-9) + 1e-9
    return sc, mid, rad, v, Interval(w_mid, w_rad)


def test_torque_enclosure_contains_the_compiled_torque(windows):
    sc, mid, rad, v, w = windows
    n = sc.n_links
    arm = sc.dynamics
    box = WindowBox.from_flat(Interval(mid, rad), n)
    u = torque_enclosure(IntervalModel.from_parameters(sc.arm), box, w)
    rng = np.random.default_rng(5)
    k = np.asarray(sc.design.K)
    for _ in range(300):
        j = int(rng.integers(mid.shape[0]))
        s = mid[j] + rad[j] * rng.uniform(-1, 1, 4 * n)
        ww = np.einsum("ik,ki->i", k, s.reshape(4, n)) + v[j]
        got = arm.linearizing_torque(arm.state_from_xi(s), ww)
        assert np.all(u[j].contains(got))
    assert np.max(u.rad) < 1e-2 * np.max(np.abs(u.mid))


FIELDS = (
    "link_masses", "link_inertias", "link_coms", "motor_masses", "motor_inertias", "stiffness",
    "link_damping", "motor_damping",
)  # fmt: skip


def test_model_error_enclosure_contains_the_derivative_along_perturbed_plants(windows):
    """``Delta`` rows 2-4 at sampled states and plants (corners and interior draws of a 1e-3
    box) against ``d/dt xi_hat`` along the plant by a Richardson-extrapolated central difference
    (error ~1e-9 relative), minus ``A xi_hat + B w``; and 0 for the nominal plant."""
    sc, mid, rad, v, w = windows
    n = sc.n_links
    arm = sc.dynamics
    eps = 1e-3
    nominal = IntervalModel.from_parameters(sc.arm)
    plants = IntervalModel.from_parameters(sc.arm, {f: np.full(n, eps) for f in FIELDS})
    box = WindowBox.from_flat(Interval(mid, rad), n)
    enclosure = model_error_enclosure(nominal, plants, box, w)
    exact_model = model_error_enclosure(nominal, nominal, box, w)
    assert all(
        np.all(e.mag < 1e-6 * (1 + f.mag)) for e, f in zip(exact_model, enclosure, strict=True)
    )
    rng = np.random.default_rng(6)
    k = np.asarray(sc.design.K)
    for trial in range(60):
        j = int(rng.integers(mid.shape[0]))
        s = mid[j] + rad[j] * rng.uniform(-1, 1, 4 * n)
        signs = rng.choice([-1.0, 1.0], n) if trial % 2 else rng.uniform(-1, 1, n)
        plant = ElasticArm(
            sc.arm.replace(**{f: getattr(sc.arm, f) * (1 + eps * signs) for f in FIELDS})
        )
        x = arm.state_from_xi(s)
        ww = np.einsum("ik,ki->i", k, s.reshape(4, n)) + v[j]
        f = plant.state_derivative(x, arm.linearizing_torque(x, ww))

        def central(h, x=x, f=f):
            return (arm.xi(x + h * f) - arm.xi(x - h * f)) / (2 * h)

        dxi = (4 * central(5e-6) - central(1e-5)) / 3
        rows = (
            dxi[n : 2 * n] - s[2 * n : 3 * n],
            dxi[2 * n : 3 * n] - s[3 * n :],
            dxi[3 * n :] - ww,
        )
        for got, enc in zip(rows, enclosure, strict=True):
            slack = np.abs(got - enc.mid[j]) - enc.rad[j]
            assert np.all(slack <= 1e-6 * (1 + np.abs(got))), (trial, slack.max())
