"""The proof checker: honest sets pass, sets a relative 1e-6 beyond their rows fail, and its own
bounds hold against independent references (40-digit mpmath for expm and the nominal, scipy for
the window growth, exact rationals for the LDL^T positivity test)."""

from __future__ import annotations

import ast
import re
from fractions import Fraction
from pathlib import Path

import mpmath
import numpy as np
import pytest
import scipy.linalg

from ej_gym.certificates import checker
from ej_gym.certificates.checker import CheckContext, check_ball
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.certificates.sets import InitSliceBox, PerLinkBall, ProofRecord, RadiusBall
from ej_gym.model.intervals import Interval
from ej_gym.task.geometry import PolygonRegion
from ej_gym.task.scenario import InitSet, JointBoxGoal, load_scenario
from tests.ej_gym.demos import witness_demo

ROOT = Path(__file__).resolve().parents[3]


def _scaled(s, f: float):
    if isinstance(s, InitSliceBox):
        return InitSliceBox(s.half_widths * f, s.proof, s.off_slice)
    if isinstance(s, PerLinkBall):
        return PerLinkBall(s.deltas * f, s.proof)
    return RadiusBall(s.delta * f, s.proof)


def _verdict(sc, ball, k: int, f: float = 1.0):
    one = ball.with_sets([_scaled(ball.sets[k], f)])
    return one.sets[0].check(one, CheckContext(sc, sc.design))


@pytest.fixture(scope="module")
def planar():
    sc = load_scenario("planar-2r")
    x0, v = witness_demo(sc)
    return sc, certify_rollout(sc, x0, v, per_link=True).ball()


def _variants():
    """Scenarios that exercise every kind of row beyond the preset's own (its obstacles are a
    circle, polygons and a segment): a polygon Goal, a joint-box Goal, no obstacles, a velocity
    Init."""
    base = load_scenario("planar-2r")
    n = base.n_links
    goal = base.goal
    sq = goal.radius * 0.7
    c = np.asarray(goal.center)
    yield (
        "polygon-goal",
        base.replace(goal=PolygonRegion(c + sq * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]))),
    )
    yield "no-obstacles", base.with_overrides(obstacles=False)
    init = InitSet(base.init.q_low, base.init.q_high, -0.05 * np.ones(n), 0.05 * np.ones(n))
    yield "velocity-init", base.replace(init=init)
    # a joint box around the witness nominal's end pose
    x0, v = witness_demo(base)
    end = certify_rollout(base, x0, v, box=False).nominal_xi[-1, :n]
    yield "joint-box-goal", base.replace(goal=JointBoxGoal(end - 0.15, end + 0.15))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["planar-3r", "paper-5r", "planar-10r"])
def test_honest_sets_of_the_presets_pass(name):
    sc = load_scenario(name)
    x0, v = witness_demo(sc)
    ball = certify_rollout(sc, x0, v, per_link=True).ball()
    assert [s.kind for s in ball.sets] == ["box", "links", "ball"]
    assert check_ball(ball, CheckContext(sc, sc.design)) is None


@pytest.mark.slow
def test_honest_sets_pass_on_every_kind_of_row():
    for name, sc in _variants():
        x0, v = witness_demo(sc)
        cert = certify_rollout(sc, x0, v, per_link=True)
        assert cert.valid, name
        ball = cert.ball()
        ctx = CheckContext(sc, sc.design)
        assert check_ball(ball, ctx) is None, name
        for k in range(len(ball.sets)):  # a set 1e-3 beyond its rows is caught on every kind
            if ball.sets[k].kind != "box" or cert.box_binding != "cap":
                assert _verdict(sc, ball, k, 1.0 + 1e-3) is not None, (name, ball.sets[k])


def test_a_set_one_millionth_beyond_its_rows_fails(planar):
    """The ball and the per-link set sit at their rows' limit (the prover's shrink is 1e-8): 1e-6
    more fails. For the box (its Goal row binds) the checker's own limit is found by bisection and
    1e-6 beyond it fails, 1e-7 inside it passes: the outward rounding costs less than 1e-7."""
    sc, ball = planar
    for k in (1, 2):
        assert _verdict(sc, ball, k) is None
        why = _verdict(sc, ball, k, 1.0 + 1e-6)
        assert why is not None and "fails (I5)" in why
    lo, hi = 1.0, 1.001
    assert _verdict(sc, ball, 0, lo) is None and _verdict(sc, ball, 0, hi) is not None
    while hi / lo - 1.0 > 2e-8:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _verdict(sc, ball, 0, mid) is None else (lo, mid)
    assert "(B6)" in _verdict(sc, ball, 0, lo * (1.0 + 1e-6))
    assert _verdict(sc, ball, 0, lo * (1.0 - 1e-7)) is None


def test_edited_signal_arrival_and_start_fail(planar):
    sc, ball = planar
    ctx = CheckContext(sc, sc.design)
    v = np.array(ball.v)
    v *= 1.2  # the whole signal: another nominal
    assert check_ball(ball.__class__(ball.x0, ball.xi0, v, ball.dt, ball.sets), ctx) is not None
    early = [
        type(s)(s.deltas if isinstance(s, PerLinkBall) else s.delta,
                ProofRecord(s.proof.arrival - 40, 8, 1e-9))
        for s in ball.sets[1:]
    ]  # fmt: skip
    for s in early:
        assert "Goal row fails" in s.check(ball.with_sets([s]), CheckContext(sc, sc.design))
    late = RadiusBall(ball.delta, ProofRecord(ball.v.shape[0] + 1, 8, 1e-9))
    assert "not admissible" in late.check(ball.with_sets([late]), ctx)


def test_sets_without_a_stored_arrival_are_checked_at_every_period(planar):
    sc, ball = planar
    bare = ball.with_sets([InitSliceBox(ball.box), RadiusBall(ball.delta)])
    assert check_ball(bare, CheckContext(sc, sc.design)) is None
    big = bare.with_sets([RadiusBall(ball.delta * 1.01)])
    assert "any of" in check_ball(big, CheckContext(sc, sc.design))


def test_expm_is_within_its_trusted_tolerance():
    """scipy's expm against 40-digit mpmath, in each link's P-norm, on the presets' design and an
    LQR design, at every sub-sample step and the period: far inside EXPM_TOLERANCE."""
    mpmath.mp.dps = 40
    from ej_gym.model.linear import LinearDesign

    for design in (load_scenario("planar-2r").design, LinearDesign.lqr(1, alpha=0.5)):
        p = np.asarray(design.P)[0]
        chol = np.linalg.cholesky(p)
        acl = np.asarray(design.closed_loop_matrices)[0]
        for tau in (0.0025, 0.0075, 0.02, 0.05):
            phi, gam = design.discretize(tau)
            aug = np.zeros((5, 5))
            aug[:4, :4], aug[3, 4] = acl, 1.0
            exact = np.array(mpmath.expm(mpmath.matrix((aug * tau).tolist())).tolist(), float)
            err = np.linalg.norm(chol.T @ (phi[0] - exact[:4, :4]) @ np.linalg.inv(chol.T), 2)
            gerr = np.sqrt((d := gam[0] - exact[:4, 4]) @ p @ d) / np.sqrt(gam[0] @ p @ gam[0])
            assert err < checker.EXPM_TOLERANCE / 10 and gerr < checker.EXPM_TOLERANCE / 10


def test_the_checked_nominal_encloses_the_exact_one(planar):
    """The float nominal with its running P-norm bound holds the nominal computed in 40-digit
    arithmetic from the exact matrix exponentials (60 periods)."""
    sc, ball = planar
    mpmath.mp.dps = 40
    design, n, s = sc.design, sc.n_links, 8
    nom = checker._Nominal(CheckContext(sc, design), ball.with_sets([]), s, 60)
    acl = np.asarray(design.closed_loop_matrices)[0]
    aug = np.zeros((5, 5))
    aug[:4, :4], aug[3, 4] = acl, 1.0
    step = mpmath.expm(mpmath.matrix((aug * (sc.control_period / s)).tolist()))
    state = [mpmath.matrix([*[mpmath.mpf(float(x)) for x in ball.xi0.reshape(4, n)[:, j]], 1])
             for j in range(n)]  # fmt: skip
    for m in range(60 * s):
        for j in range(n):
            state[j][4] = mpmath.mpf(float(ball.v[m // s, j]))
            state[j] = step * state[j]
        for j in range(n):
            for c in range(4):
                lo = Fraction(float(nom.blocks[m + 1, j, c] - nom.rad[m + 1, j, c] * 1.000001))
                hi = Fraction(float(nom.blocks[m + 1, j, c] + nom.rad[m + 1, j, c] * 1.000001))
                exact = Fraction(str(state[j][c]))
                assert lo <= exact <= hi, (m, j, c)
    assert float(np.max(nom.rad[-1, :, 0])) < 1e-11  # and the bound is tight enough to be useful


def test_window_growth_and_ldl_against_references(planar):
    sc, _ = planar
    r = 0.5 * sc.control_period / 8
    e = checker._window_growth(sc.design, r)
    mpmath.mp.dps = 40
    for j, a in enumerate(np.abs(sc.design.closed_loop_matrices)):
        ref = mpmath.expm(mpmath.matrix((a * r).tolist())) - mpmath.eye(4)  # exact to 1e-38
        for i in range(4):
            for c in range(4):
                exact = Fraction(str(ref[i, c]))
                assert exact <= Fraction(float(e[j, i, c])) <= exact * (1 + Fraction(1, 10**9))
    assert np.all(e <= scipy.linalg.expm(np.abs(sc.design.closed_loop_matrices[0]) * r) * 2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(4, 4))
        m = a @ a.T - rng.uniform(0, 3) * np.eye(4)
        # the exact answer: every leading principal minor positive (Sylvester), in rationals
        frac = [[Fraction(float(x)) for x in row] for row in m]
        minors = []
        for k in range(1, 5):
            sub = [r[:k] for r in frac[:k]]
            minors.append(_det(sub))
        if all(x > 0 for x in minors) or any(x < 0 for x in minors):
            assert checker._ldl_positive(Interval.exact(m)) == all(x > 0 for x in minors)
    gains = checker._gains(sc.design)
    inv = np.linalg.inv(sc.design.P)
    assert np.all(gains**2 >= np.einsum("jcc->jc", inv)) and np.all(
        gains**2 <= np.einsum("jcc->jc", inv) * 1.1
    )


def _det(m):
    if len(m) == 1:
        return m[0][0]
    return sum((-1) ** j * m[0][j] * _det([r[:j] + r[j + 1 :] for r in m[1:]])
               for j in range(len(m)))  # fmt: skip


def test_the_checker_stays_small_and_plain():
    """No optimiser, no compiled code, no parallelism in the checker; its line count is the one
    the docs state."""
    path = ROOT / "ej_gym" / "certificates" / "checker.py"
    tree = ast.parse(path.read_text())
    imported = {
        (n.module or "") if isinstance(n, ast.ImportFrom) else a.name
        for n in ast.walk(tree)
        if isinstance(n, ast.Import | ast.ImportFrom)
        for a in n.names
    }
    banned = ("numba", "cvxpy", "clarabel", "concurrent", "multiprocessing", "threading", "ray",
              "ej_gym.certificates.box", "scipy.optimize")  # fmt: skip
    assert not [m for m in imported if m.startswith(banned)], imported
    lines = len(path.read_text().splitlines())
    theory = (ROOT / "docs" / "theory.md").read_text()
    stated = re.search(r"`ej_gym\.certificates\.checker` is small \(under (\d+)\s+lines\)", theory)
    assert stated is not None and lines < int(stated.group(1))


def test_the_verdict_does_not_hang_on_the_last_bits(planar):
    """What another machine changes, the last bits of ``xi(x0)`` and the optimiser's optimum
    (1.2e-4 relative was seen), moves no honest verdict: the rows are checked, not the optimum."""
    sc, ball = planar
    nudged = np.nextafter(np.nextafter(ball.xi0, np.inf), np.inf)
    moved = ball.__class__(ball.x0, nudged, ball.v, ball.dt, ball.sets)
    assert check_ball(moved, CheckContext(sc, sc.design)) is None
    smaller = ball.with_sets([_scaled(s, 1.0 - 1.2e-4) for s in ball.sets])
    assert check_ball(smaller, CheckContext(sc, sc.design)) is None
