"""Tests of ej_gym.coverage (certified and estimated coverage of Init) and its plot.

The balls are synthetic (``CertifiedBall`` built directly, not from certificates): these tests are
about the bookkeeping. The certified fraction is checked to be a true lower bound against the
membership test (``CertifiedBall.contains_xi``, the definition of the set), against Monte Carlo and
against an analytically known fraction; the closed-form corner test against the generic one.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import threading
from fractions import Fraction

import numpy as np
import pytest

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.sets import kind_code
from ej_gym.coverage import (
    CONTAINMENT_MARGIN,
    Coverage,
    CoverageEstimate,
    IncrementalEstimate,
    clopper_pearson,
    coverage_add_benchmark,
    make_coverage,
    synthetic_ball,
)
from ej_gym.coverage.box_kernels import meeting_boxes
from ej_gym.task.scenario import InitSet, ScenarioWarning, load_scenario
from tests.ej_gym.coverage.deep_boxes import carved_coverage


def Dyadic(*args, **kwargs):
    return make_coverage("dyadic", *args, **kwargs)


MAX_CELLS = 20_000


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


@pytest.fixture(scope="module")
def planar_velocity(planar):
    init = planar.init
    return planar.replace(init=InitSet(init.q_low, init.q_high, [-0.3, -0.2], [0.3, 0.2]))


def make_ball(scenario, q, delta, deltas=None, *, moving=None):
    """A ball centred at rest at ``q`` (or at ``xi0 = (q, moving)`` when given)."""
    n = scenario.n_links
    q = np.asarray(q, dtype=float)
    if moving is None:
        xi0 = np.concatenate([q, np.zeros(3 * n)])
        x0 = scenario.initial_state(q)
    else:
        xi0 = np.concatenate([q, np.asarray(moving, dtype=float)])
        x0 = scenario.dynamics.state_from_xi(xi0)
    return CertifiedBall.from_radii(
        x0, xi0, delta, deltas, np.zeros((1, n)), scenario.control_period
    )


def random_balls(scenario, k, rng, scale=0.35, per_link=True):
    """``k`` rest balls at uniform points of Init, radii ~ scale x the Init half-widths."""
    gen = np.random.default_rng(rng)
    init = scenario.init
    p00 = float(scenario.design.P[:, 0, 0].max())
    out = []
    for _ in range(k):
        q = gen.uniform(init.q_low, init.q_high)
        delta = np.sqrt(p00) * scale * float(init.half_widths.min()) * gen.uniform(0.5, 1.5)
        deltas = delta * gen.uniform(0.4, 0.9, scenario.n_links) if per_link else None
        out.append(make_ball(scenario, q, delta, deltas))
    return out


def points_in_cells(lo, hi, per_cell, rng):
    gen = np.random.default_rng(rng)
    u = gen.random((lo.shape[0], per_cell, lo.shape[1]))
    pts = lo[:, None, :] + (hi - lo)[:, None, :] * u
    corners = np.where(gen.random((lo.shape[0], 1, lo.shape[1])) < 0.5, lo[:, None], hi[:, None])
    return np.concatenate([pts, corners], axis=1).reshape(-1, lo.shape[1])


# --------------------------------------------------------------------------------------------
# the certified fraction
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["planar", "paper"])
def test_no_balls_and_one_huge_ball(name, request):
    scenario = request.getfixturevalue(name)
    cov = Dyadic(scenario, max_cells=MAX_CELLS)
    assert cov.certified_fraction() == 0.0
    assert cov.n_cells == 1 and cov.balls == ()
    assert cov.estimated_fraction(500).fraction == 0.0
    lo, _ = cov.certified_cells()
    assert lo.shape == (0, scenario.n_links)
    huge = make_ball(scenario, scenario.init.center, 100.0)
    cov.add(huge)
    assert cov.certified_fraction() == 1.0
    assert cov.n_cells == 1
    assert cov.balls == (huge,)
    est = cov.estimated_fraction(500)
    assert est.fraction == 1.0 and est.high == 1.0


@pytest.mark.parametrize("name", ["planar", "paper"])
def test_lower_bound_monotone_membership_and_mc(name, request):
    scenario = request.getfixturevalue(name)
    scale = 0.35 if name == "planar" else 2.0  # 5D: large balls, or nothing gets certified
    balls = random_balls(scenario, 6, rng=1, scale=scale)
    cov = Dyadic(scenario, max_cells=MAX_CELLS)
    previous, prev_cells = 0.0, np.empty((0, cov.dims))
    for k, ball in enumerate(balls):
        cov.add(ball)
        f = cov.certified_fraction()
        assert f >= previous  # monotone
        lo, hi = cov.certified_cells()
        # certified cells stay certified (they are only ever kept, never split or dropped)
        before = {tuple(r) for r in prev_cells}
        assert before <= {tuple(r) for r in np.concatenate([lo, hi], axis=1)}
        prev_cells = np.concatenate([lo, hi], axis=1)
        previous = f
        # every point sampled in every certified cell (and a corner of each) is in some ball
        assert cov.contains(points_in_cells(lo, hi, 4, rng=k)).all()
        assert cov.n_cells <= MAX_CELLS
    assert previous > (0.2 if name == "planar" else 0.005)
    # membership (with its bounding-box shortcut) is the definition: some ball's contains_xi
    pts = np.concatenate([cov.sample(3000, rng=8), points_in_cells(lo, hi, 1, rng=9)])
    xi = cov.to_xi(pts)
    expected = np.any([ball.contains_xi(xi, cov.design) for ball in balls], axis=0)
    assert np.array_equal(cov.contains(pts), expected)
    assert 0 < expected.sum() < expected.size
    est = cov.estimated_fraction(20_000, rng=7)
    assert isinstance(est, CoverageEstimate)
    assert est.low <= est.fraction <= est.high
    assert previous <= est.high
    # the volume of the certified cells, recomputed in floats, matches the exact dyadic sum
    lo, hi = cov.certified_cells()
    active = cov.high > cov.low
    vol = np.prod((hi - lo)[:, active] / (cov.high - cov.low)[active], axis=1).sum()
    assert vol == pytest.approx(previous, rel=1e-12)


def test_known_fraction_circle_in_box(planar):
    """One rest ball inside the 2D box: psi^2 = P11 |q - q0|^2 (identical links), a disk of radius
    r; its fraction pi r^2 / area is known exactly."""
    p = planar.design.P
    assert np.allclose(p[0], p[1])
    r = 0.25
    cov = Dyadic(planar)
    cov.add(make_ball(planar, planar.init.center, r * np.sqrt(p[0, 0, 0])))
    true = np.pi * r**2 / planar.init.volume
    cert = cov.certified_fraction()
    assert 0.98 * true < cert <= true
    est = cov.estimated_fraction(20_000, rng=3)
    assert est.low <= true <= est.high
    assert est.n_samples == 20_000 and est.n_covered == round(est.fraction * 20_000)


def test_per_link_piece(planar):
    """A ball with only a per-link set (delta = 0): a box of half the Init half-widths around the
    centre, a quarter of Init, approached from below."""
    p11 = planar.design.P[:, 0, 0]
    half = planar.init.half_widths
    deltas = np.sqrt(p11) * half / 2
    ball = make_ball(planar, planar.init.center, 0.0, deltas)
    cov = Dyadic(planar)
    cov.add(ball)
    cert = cov.certified_fraction()
    assert 0.24 < cert <= 0.25
    _, _, which = cov.cells()
    assert set(np.unique(cov._piece[: cov.n_cells][which >= 0])) == {kind_code("links")}
    clo, chi = cov.certified_cells()
    centre = planar.init.center
    assert np.all(np.abs(clo - centre) <= half / 2) and np.all(np.abs(chi - centre) <= half / 2)
    assert cov.contains(points_in_cells(clo, chi, 3, rng=0)).all()
    est = cov.estimated_fraction(20_000, rng=5)
    assert est.low <= 0.25 <= est.high
    # the single piece alone (same centre, radius of the inscribed disk) certifies less
    both = Dyadic(planar, balls=[make_ball(planar, centre, float(deltas.min()), deltas)])
    assert both.certified_fraction() >= cert


def test_balls_and_pieces_never_mixed(planar):
    """A cell inside the union of two balls but in neither is not certified: the union of convex
    sets is not convex, so corners split between balls prove nothing."""
    p11 = float(planar.design.P[0, 0, 0])
    c = planar.init.center
    shift = np.array([0.1, 0.0])
    left = make_ball(planar, c - shift, 0.15 * np.sqrt(p11))
    right = make_ball(planar, c + shift, 0.15 * np.sqrt(p11))
    cov = Dyadic(planar, max_depth=0, balls=[left, right])
    half = np.array([0.12, 0.03])
    lo, hi = c - half, c + half
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    grid = np.stack(np.meshgrid(*np.linspace(lo, hi, 21).T), axis=-1).reshape(-1, 2)
    assert cov.contains(corners).all() and cov.contains(grid).all()  # in the union
    for ball in (left, right):
        assert cov.cell_in_ball(lo, hi, ball) == (False, False)
        assert cov.cell_in_ball_reference(lo, hi, ball) == (False, False)
    which, _, meets, _ = cov._classify(lo[None], hi[None], cov._forms, cov._boxp)
    assert which[0] == -1 and meets[0]
    # pieces of one ball: a per-link box long in q0 and a disk; every certified cell lies in
    # ONE piece by the generic corner test
    ball = make_ball(planar, c, 0.1 * np.sqrt(p11), np.sqrt(p11) * np.array([0.2, 0.02]))
    cov = Dyadic(planar, max_depth=12, balls=[ball])
    lo, hi = cov.certified_cells()
    assert lo.shape[0] > 10
    for a, b in zip(lo, hi, strict=True):
        assert any(cov.cell_in_ball_reference(a, b, ball))


# --------------------------------------------------------------------------------------------
# closed form against the generic corner test
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["planar", "paper", "planar_velocity"])
def test_closed_form_matches_corner_test(name, request):
    scenario = request.getfixturevalue(name)
    cov = Dyadic(scenario)
    design = cov.design
    n = scenario.n_links
    gen = np.random.default_rng(11)
    agree = decided = 0
    for t in range(60):
        q0 = gen.uniform(scenario.init.q_low, scenario.init.q_high)
        moving = gen.normal(0, [0.2, 0.5, 2.0], (n, 3)).T.ravel() if t % 2 else None
        centre = cov.to_xi(cov.center)  # sizes from psi at the box centre
        xi0 = np.concatenate([q0, np.zeros(3 * n) if moving is None else moving])
        scale = (float(design.psi(centre, xi0)) + 0.05) * gen.uniform(0.7, 3.0)
        ball = make_ball(scenario, q0, scale, scale * gen.uniform(0.3, 1.0, n), moving=moving)
        a = gen.uniform(cov.low, cov.high)
        b = gen.uniform(cov.low, cov.high)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        fast = cov.cell_in_ball(lo, hi, ball)
        ref = cov.cell_in_ball_reference(lo, hi, ball)
        # the exact corner maxima, from the reference side
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"))
        xi = cov.to_xi(corners.reshape(cov.dims, -1).T)
        r_single = (design.psi(xi, ball.xi0).max() / ball.delta) ** 2
        r_links = ((design.psi_links(xi, ball.xi0) / ball.deltas) ** 2).max()
        for f, r, ratio in zip(fast, ref, (r_single, r_links), strict=True):
            assert not f or r  # the closed form never claims what the corner test refutes
            if abs(ratio - 1.0) > 1e-6:
                assert f == r
                decided += 1
                agree += f
    assert decided >= 100 and 0.2 * decided < agree < 0.8 * decided


def test_reference_refuses_too_many_corners():
    scenario = load_scenario("planar-20r")
    cov = Dyadic(scenario, max_cells=2000)
    ball = make_ball(scenario, scenario.init.center, 0.05)
    with pytest.raises(ValueError, match="corners"):
        cov.cell_in_ball_reference(cov.low, cov.high, ball)
    # the closed form handles 2^20 corners in O(N), and the partition works (capped)
    cov.add(ball)
    assert cov.n_cells <= 2000
    assert cov.certified_fraction() == 0.0
    assert cov.contains(scenario.init.center)


# --------------------------------------------------------------------------------------------
# velocity Init
# --------------------------------------------------------------------------------------------
def test_velocity_init(planar_velocity):
    scenario = planar_velocity
    cov = Dyadic(scenario, max_cells=MAX_CELLS)
    assert cov.velocity and cov.dims == 4
    p = scenario.design.P[0]
    # a ball at rest at the centre reaching beyond the velocity box along dq
    delta = 0.15 * np.sqrt(p[0, 0])
    ball = make_ball(scenario, scenario.init.center, delta, np.full(2, 0.8 * delta))
    cov.add(ball)
    cov.add(make_ball(scenario, scenario.init.q_low + 0.1, delta))
    est = cov.estimated_fraction(20_000, rng=2)
    assert 0.0 < est.low <= est.fraction <= est.high < 1.0
    cert = cov.certified_fraction()
    assert cert <= est.high
    lo, hi = cov.certified_cells()
    assert cov.contains(points_in_cells(lo, hi, 2, rng=1)).all()
    # membership: (q, dq) points, q-only points (at rest) and xi agree
    z = cov.sample(200, rng=4)
    xi = np.concatenate([z, np.zeros((200, 4))], axis=1)
    assert np.array_equal(cov.contains(z), cov.contains(xi))
    expected = np.any([bl.contains_xi(xi, cov.design) for bl in cov.balls], axis=0)
    assert np.array_equal(cov.contains(z), expected) and expected.any()
    moved = xi + np.r_[0, 0, 0, 0, 0.5, -0.5, 2.0, 1.0]  # off the Init slice: no shortcut
    expected = np.any([bl.contains_xi(moved, cov.design) for bl in cov.balls], axis=0)
    assert np.array_equal(cov.contains(moved), expected)
    assert cov.contains(scenario.init.center) and cov.contains(np.r_[scenario.init.center, 0, 0])
    point = cov.next_uncovered(np.random.default_rng(0))
    assert point.shape == (4,)
    assert scenario.init.contains(point[:2], point[2:])
    assert not cov.contains(point)
    x0 = cov.initial_state(point)
    assert np.allclose(scenario.dynamics.xi(x0), cov.to_xi(point), atol=1e-9)
    report = cov.report(2000)
    assert report["init_dims"] == 4 and report["n_balls"] == 2


# --------------------------------------------------------------------------------------------
# next_uncovered, report, validation
# --------------------------------------------------------------------------------------------
def test_next_uncovered(planar):
    cov = Dyadic(planar)
    assert np.array_equal(cov.next_uncovered(0), planar.init.center)  # no balls: the centre
    for ball in random_balls(planar, 4, rng=3):
        cov.add(ball)
    a = cov.next_uncovered(np.random.default_rng(9))
    b = cov.next_uncovered(np.random.default_rng(9))
    assert np.array_equal(a, b)  # deterministic given the rng
    assert a.shape == (2,) and planar.init.contains(a) and not cov.contains(a)
    # far from the balls: at least as far as most uncovered uniform points
    pts = cov.sample(2000, rng=1)
    pts = pts[~cov.contains(pts)]
    centres = np.stack([bl.xi0 for bl in cov.balls])
    dist = cov.design.psi(cov.to_xi(pts)[:, None], centres[None]).min(axis=1)
    mine = cov.design.psi(cov.to_xi(a)[None], centres).min()
    assert mine >= np.quantile(dist, 0.9)
    # the synthesis loop: keep adding balls where it points, coverage grows
    gen = np.random.default_rng(4)
    before = cov.estimated_fraction(4000).fraction
    for _ in range(3):
        q = cov.next_uncovered(gen)
        cov.add(make_ball(planar, q, cov.balls[0].delta))
    assert cov.estimated_fraction(4000).fraction > before
    # fully covered: None
    cov.add(make_ball(planar, planar.init.center, 100.0))
    assert cov.next_uncovered(np.random.default_rng(0)) is None


@pytest.mark.parametrize("method", ["dyadic", "boxes"])
def test_report_names_never_mix(planar, method):
    cov = make_coverage(method, planar, balls=random_balls(planar, 2, rng=0))
    rep = cov.report(n_samples=3000, rng=1)
    counts = {"n_cells"} if method == "dyadic" else {"n_uncovered_boxes", "n_certified_pieces"}
    assert set(rep) >= {
        "certified_fraction",
        "estimated_fraction",
        "estimated_ci",
        "n_balls",
        *counts,
    }
    assert rep["method"] == method
    assert rep["certified_fraction"] == cov.certified_fraction()
    assert rep["estimated_ci"][0] <= rep["estimated_fraction"] <= rep["estimated_ci"][1]
    names = (
        "certified",
        "estimated",
        "n_",
        "init",
        "method",
        "max_",
        "min_",
        "pieces",
        "dust",
        "deep",
    )
    assert all(k.startswith(names) for k in rep)
    est = cov.estimated_fraction(3000, rng=1)
    assert rep["estimated_fraction"] == est.fraction
    assert cov.estimated_fraction(3000) == cov.estimated_fraction(3000)  # rng None: seed 0


def test_limits_and_validation(planar, paper):
    cov = Dyadic(planar, max_depth=4, max_cells=50)
    for ball in random_balls(planar, 3, rng=2):
        cov.add(ball)
    assert cov.n_cells <= 50
    lo, hi, _ = cov.cells()
    levels = np.round(np.log2((planar.init.q_high - planar.init.q_low) / (hi - lo))).sum(axis=1)
    assert levels.max() <= 4
    with pytest.raises(ValueError, match="links"):
        cov.add(make_ball(paper, paper.init.center, 0.1))
    with pytest.raises(TypeError):
        cov.add("ball")
    with pytest.raises(ValueError, match="last axis"):
        cov.contains(np.zeros(3))
    with pytest.raises(ValueError, match="velocity"):
        cov.contains(np.zeros(4))
    copy = cov.copy()
    copy.add(make_ball(planar, planar.init.center, 100.0))
    assert copy.certified_fraction() == 1.0 and cov.certified_fraction() < 1.0
    assert len(cov.balls) == 3


def test_full_partition_reclaims_uncertified_cells(planar):
    """A full partition merges uncertified sibling pairs to refine for a new ball; certified cells
    are never merged, and the cells still partition Init exactly."""
    p11 = np.sqrt(float(planar.design.P[0, 0, 0]))
    first = make_ball(planar, planar.init.center, 0.2 * p11)
    other = make_ball(planar, planar.init.q_low + 0.06, 0.05 * p11)  # disjoint from the first
    kw = {"max_depth": 12, "max_cells_per_ball": 10**6}
    full = Dyadic(planar, **kw, balls=[first]).n_cells
    cov = Dyadic(planar, **kw, max_cells=full, balls=[first])
    before_lo, before_hi = cov.certified_cells()
    f0 = cov.certified_fraction()
    cov.add(other)
    alone = Dyadic(planar, **kw, max_cells=full, balls=[other]).certified_fraction()
    assert alone > 0 and cov.certified_fraction() == f0 + alone
    assert cov.n_cells <= full
    lo, hi = cov.certified_cells()
    kept = {tuple(r) for r in np.concatenate([lo, hi], axis=1)}
    assert {tuple(r) for r in np.concatenate([before_lo, before_hi], axis=1)} <= kept
    depth = cov._depth(slice(0, cov.n_cells))
    assert sum(Fraction(1, 2 ** int(d)) for d in depth) == 1  # still a partition of Init
    cached = cov._boxes(slice(0, cov.n_cells))
    exact = cov._boxes_from_ints(slice(0, cov.n_cells))
    assert np.array_equal(cached[0], exact[0]) and np.array_equal(cached[1], exact[1])
    # the per-add budget: a tenth of max_cells by default
    small = Dyadic(planar, max_cells=500, balls=[first])
    assert small.max_cells_per_ball == 50 and small.n_cells <= 51


def test_fixed_joint_dimension(planar):
    init = planar.init
    with pytest.warns(ScenarioWarning, match=r"init: has zero volume .*joint\(s\) \[2\]"):
        fixed = planar.replace(init=InitSet(init.q_low, np.r_[init.q_high[0], init.q_low[1]]))
    cov = Dyadic(fixed)
    c = fixed.init.center
    p11 = float(planar.design.P[0, 0, 0])
    cov.add(make_ball(fixed, c, 0.1 * np.sqrt(p11)))
    # a segment of length 0.2 of the 0.58 long joint-0 interval (volume in the free dimension)
    assert 0.98 * 0.2 / 0.58 < cov.certified_fraction() <= 0.2 / 0.58
    assert cov.estimated_fraction(5000).high >= cov.certified_fraction()


def test_clopper_pearson():
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-5) and hi == pytest.approx(0.812914, abs=1e-5)
    assert clopper_pearson(0, 20)[0] == 0.0 and clopper_pearson(20, 20)[1] == 1.0
    with pytest.raises(ValueError):
        clopper_pearson(3, 2)
    from scipy.stats import beta  # the textbook form: the beta distribution's quantiles

    for k, n, conf in [
        (1, 7, 0.95),
        (19_000, 20_000, 0.95),
        (9_999, 10_000, 0.99),
        (3, 3_000, 0.9),
    ]:
        a = 1.0 - conf
        assert clopper_pearson(k, n, conf) == (
            beta.ppf(a / 2, k, n - k + 1),
            beta.ppf(1 - a / 2, k + 1, n - k),
        )


def test_benchmark_case(planar):
    setup, ball = coverage_add_benchmark(planar, n_prior=3)
    first, second = setup(), setup()
    first.add(ball)
    assert len(first.balls) == 4 and len(second.balls) == 3
    assert first.certified_fraction() >= second.certified_fraction()
    assert CONTAINMENT_MARGIN > 0


# --------------------------------------------------------------------------------------------
# the plot
# --------------------------------------------------------------------------------------------
def test_plot_coverage(planar, planar_velocity, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ej_gym.plotting.coverage_plot import plot_coverage

    cov = Dyadic(planar, balls=random_balls(planar, 4, rng=5))
    fig = plot_coverage(cov)
    out = tmp_path / "coverage.png"
    fig.savefig(out, dpi=60)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    texts = " ".join(t.get_text() for t in fig.axes[0].texts)
    assert "certified (lower bound)" in texts and "estimated (Monte Carlo)" in texts
    # velocity slice (q0, dq0) in a given Axes: per-link sets as contours
    vcov = Dyadic(planar_velocity, max_cells=2000)
    p11 = float(planar.design.P[0, 0, 0])
    vcov.add(make_ball(planar_velocity, planar.init.center, 0.1 * p11**0.5, np.full(2, 0.03)))
    fig2, ax = plt.subplots()
    assert plot_coverage(vcov, dims=(0, 2), ax=ax, title="velocity") is fig2
    fig2.savefig(tmp_path / "velocity.png", dpi=60)
    plt.close(fig2)
    assert (tmp_path / "velocity.png").stat().st_size > 2000
    with pytest.raises(ValueError):
        plot_coverage(cov, dims=(0, 0))


def test_plotting_package_is_import_light():
    code = "import sys, ej_gym.plotting; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------------------------
# cells driven by the caller (the cell-driven synthesis)
# --------------------------------------------------------------------------------------------
def _is_partition(cov):
    lo, hi, _ = cov.cells()
    vol = sum(Fraction(1, 2 ** int(d)) for d in cov._depth(slice(0, cov.n_cells)))
    assert vol == 1  # the dyadic volumes add up to Init
    # and no two cells overlap (interiors): checked pairwise
    inter = np.all((lo[:, None] < hi[None]) & (lo[None] < hi[:, None]), axis=-1)
    assert np.array_equal(inter, np.eye(lo.shape[0], dtype=bool))


@pytest.mark.parametrize("name", ["planar", "paper", "planar_velocity"])
def test_split_cell_partitions_and_certifies_soundly(name, request):
    sc = request.getfixturevalue(name)
    cov = Dyadic(sc)
    gen = np.random.default_rng(4)
    balls = random_balls(sc, 6, gen, scale=1.0)
    for ball in balls:
        cov.add(ball, refine=False)  # no refinement: the root stays one uncovered cell
    assert cov.n_cells == 1 and cov.certified_fraction() == 0.0
    for _ in range(12):
        rows = cov.uncovered_cells(3)
        depth = [int(cov.cell_levels(r).sum()) for r in rows]
        assert depth == sorted(depth)  # largest first
        for r in rows:
            h = gen.integers(0, 3, cov.dims)
            kids = cov.split_cell(int(r), h)
            assert kids[0] == r
        _is_partition(cov)
    lo, hi, which = cov.cells()
    assert (which >= 0).any()
    volume = Fraction(0)
    for a, b, k in zip(lo, hi, which, strict=True):
        if k >= 0:  # certified: inside ball k by the generic corner test and at sampled points
            assert any(cov.cell_in_ball_reference(a, b, balls[k]))
            pts = points_in_cells(a[None], b[None], 20, gen)
            assert np.all(balls[k].contains_xi(cov.to_xi(pts), cov.design))
            volume += Fraction(
                1,
                2
                ** int(
                    cov.cell_levels(
                        int(np.flatnonzero(np.all(lo == a, axis=1) & np.all(hi == b, axis=1))[0])
                    ).sum()
                ),
            )
        else:  # uncertified cells are not contained in any ball (cells are tested on creation)
            assert not any(any(cov.cell_in_ball(a, b, ball)) for ball in balls)
    assert cov.certified_fraction() <= float(volume) <= cov.certified_fraction() * (1 + 1e-15)
    # a refining add after custom splits keeps the partition exact (reclaim checks siblings)
    full = Dyadic(sc, max_cells=cov.n_cells + 40)
    for ball in balls:
        full.add(ball, refine=False)
    for _ in range(3):
        for r in full.uncovered_cells(4):
            full.split_cell(int(r), np.ones(full.dims, dtype=int))
    full.add(random_balls(sc, 1, 9, scale=0.5)[0])
    _is_partition(full)


def test_split_cell_validation_and_limits(planar):
    cov = Dyadic(planar, max_depth=4, max_cells=20)
    with pytest.raises(ValueError, match="halvings"):
        cov.split_cell(0, [1])
    with pytest.raises(ValueError, match="halvings"):
        cov.split_cell(0, [-1, 0])
    with pytest.raises(ValueError, match="halvings"):
        cov.split_cell(0, [0.5, 0.0])
    with pytest.raises(IndexError, match="no cell"):
        cov.split_cell(3, [1, 1])
    assert cov.split_cell(0, [0, 0]).tolist() == [0]
    tight = Dyadic(planar, max_depth=4, max_cells=10)
    with pytest.raises(ValueError, match="max_cells"):
        tight.split_cell(0, [3, 2])  # 16 children (depth capped at 4), 10 cells at most
    assert tight.n_cells == 1 and tight.cell_levels(0).tolist() == [0, 0]  # nothing half-done
    kids = cov.split_cell(0, [3, 3])  # capped at max_depth = 4 halvings, largest first
    assert kids.size == 16 and sorted(cov.cell_levels(0).tolist()) == [2, 2]
    assert cov.split_cell(1, [1, 1]).tolist() == [1]  # at the depth limit: nothing to split
    big = make_ball(planar, planar.init.center, 100.0)
    cov.add(big, refine=False)
    assert cov.certified_fraction() == 1.0
    with pytest.raises(ValueError, match="certified"):
        cov.split_cell(0, [1, 0])


def test_incremental_estimate_equals_the_full_estimate(planar):
    cov = Dyadic(planar)
    est = IncrementalEstimate(cov, 3000, rng=5)
    assert est.estimate.n_covered == 0
    for ball in random_balls(planar, 6, 1, scale=0.6):
        cov.add(ball, refine=False)
        assert est.update() == cov.estimated_fraction(3000, rng=5)
    assert 0 < est.estimate.fraction < 1
    assert np.array_equal(est.covered, cov.contains(est.points))
    with pytest.raises(ValueError, match="n_samples"):
        IncrementalEstimate(cov, 0)


# --------------------------------------------------------------------------------------------
# the exact disjoint-box coverage (method "boxes", the default)
# --------------------------------------------------------------------------------------------
PRESET_OF = {2: "planar-2r", 5: "paper-5r", 10: "planar-10r"}


@pytest.fixture(scope="module")
def presets():
    return {n: load_scenario(name) for n, name in PRESET_OF.items()}


def with_velocity(scenario, half=0.2):
    init = scenario.init
    n = scenario.n_links
    return scenario.replace(
        init=InitSet(init.q_low, init.q_high, np.full(n, -half), np.full(n, half))
    )


def init_box(cov):
    return np.asarray(cov.low), np.asarray(cov.high)


def boxed_balls(scenario, k, rng, scale=0.5):
    """``k`` synthetic balls at uniform Init points with all three pieces: a certified box (half
    widths ~ scale x Init's), per-link radii and a single radius; with speeds at uniform points
    of the velocity box when Init has one."""
    gen = np.random.default_rng(rng)
    init = scenario.init
    n = scenario.n_links
    p00 = float(scenario.design.P[:, 0, 0].max())
    out = []
    for _ in range(k):
        q = gen.uniform(init.q_low, init.q_high)
        half = init.half_widths * scale * gen.uniform(0.3, 1.0, n)
        delta = np.sqrt(p00) * scale * float(init.half_widths.min()) * gen.uniform(0.5, 1.5)
        deltas = delta * gen.uniform(0.4, 0.9, n)
        if init.has_velocity:
            dq = gen.uniform(init.dq_low, init.dq_high)
            dhalf = (init.dq_high - init.dq_low) / 2 * scale * gen.uniform(0.3, 1.0, n)
            box = np.concatenate([half, dhalf])
            out.append(synthetic_ball(scenario, q, delta, deltas, box=box, dq=dq))
        else:
            out.append(synthetic_ball(scenario, q, delta, deltas, box=half))
    return out


def exact_volume(lo, hi, active):
    """Exact rational sum of the volumes of boxes (K, D) over the active dimensions (floats as
    integers over one power of two per dimension, Python integers throughout)."""
    cols = []
    scale = 1
    for d in np.flatnonzero(active):
        ratios = [x.as_integer_ratio() for x in (*lo[:, d].tolist(), *hi[:, d].tolist())]
        den = max(r[1] for r in ratios)
        ints = [num * (den // q) for num, q in ratios]
        k = lo.shape[0]
        cols.append([b - a for a, b in zip(ints[:k], ints[k:], strict=True)])
        scale *= den
    total = 0
    for widths in zip(*cols, strict=True):
        v = 1
        for w in widths:
            v *= w
        total += v
    return Fraction(total, scale)


def exact_intersection_volume(lo, hi, active):
    """Exact volume of the intersection of boxes (K, D) over the active dimensions (0 if empty)."""
    a, b = lo.max(axis=0), hi.min(axis=0)
    if np.any(b[active] <= a[active]):
        return Fraction(0)
    return exact_volume(a[None], b[None], active)


def exact_credit_bounds(cov):
    """Exact rational sums over the uncovered boxes of (the volume of the union of each box's
    credits, by inclusion-exclusion; the credits' volumes less their pairwise intersections')."""
    active = cov.high > cov.low
    klo, khi, has, _, _ = cov.uncovered_credit_slots()
    union = bonferroni = Fraction(0)
    for lo, hi, h in zip(klo, khi, has, strict=True):
        lo, hi = lo[h], hi[h]
        k = lo.shape[0]
        for size in range(1, k + 1):
            for subset in itertools.combinations(range(k), size):
                v = exact_intersection_volume(lo[list(subset)], hi[list(subset)], active)
                union += v if size % 2 else -v
                if size <= 2:
                    bonferroni += v if size == 1 else -v
    return union, bonferroni


def assert_disjoint(lo, hi, active, pairs=None, rng=0):
    """Interiors pairwise disjoint by exact interval tests: some active dimension separates each
    pair (all pairs, or ``pairs`` sampled ones)."""
    k = lo.shape[0]
    la, ha = lo[:, active], hi[:, active]
    if pairs is None:
        for i in range(k - 1):
            sep = (ha[i] <= la[i + 1 :]) | (ha[i + 1 :] <= la[i])
            assert sep.any(axis=1).all(), f"box {i} overlaps another"
    else:
        gen = np.random.default_rng(rng)
        i = gen.integers(0, k, pairs)
        j = gen.integers(0, k, pairs)
        i, j = i[i != j], j[i != j]
        sep = (ha[i] <= la[j]) | (ha[j] <= la[i])
        assert sep.any(axis=1).all()


def assert_pieces_certified(cov, samples_per_piece=2, rng=0):
    """Every certified piece lies in its ball's certified box: the box itself (interval tests),
    or the per-link / single set (the closed-form corner test, and the generic corner test on all
    2^D corners when D <= 10), and contains_xi holds at sampled points and corners."""
    from ej_gym.certificates.sets import SET_KINDS

    BOX_KINDS = {kind_code(k): {"ball": "single"}.get(k, k) for k in SET_KINDS}

    lo, hi, ball, kind = cov.certified_pieces()
    dyadic = make_coverage("dyadic", cov.scenario, cov.design)
    for a, b, j, k in zip(lo, hi, ball, kind, strict=True):
        bl = cov.balls[j]
        if BOX_KINDS[k] == "box":
            blo, bhi = bl.box_bounds()
            d = min(len(blo), cov.dims)
            assert np.all(a[:d] >= blo[:d]) and np.all(b[:d] <= bhi[:d])
            assert np.all(a[d:] == 0) or len(blo) >= cov.dims
        else:
            single, links = dyadic.cell_in_ball(a, b, bl)
            assert links if BOX_KINDS[k] == "links" else single
            if cov.dims <= 10 and a is lo[0]:
                ref_single, ref_links = dyadic.cell_in_ball_reference(a, b, bl)
                assert ref_links if BOX_KINDS[k] == "links" else ref_single
    if cov.method == "boxes":  # the credits: each inside its uncovered box and a certified set
        ulo, uhi = cov.uncovered_boxes()
        klo, khi, has, kball, kkind = cov.uncovered_credit_slots()
        slots = klo.shape[1]
        ulo, uhi = np.repeat(ulo, slots, axis=0), np.repeat(uhi, slots, axis=0)
        klo, khi = klo.reshape(-1, cov.dims), khi.reshape(-1, cov.dims)
        has, kball, kkind = has.ravel(), kball.ravel(), kkind.ravel()
        active = cov.high > cov.low
        assert np.all(klo[has] >= ulo[has]) and np.all(khi[has] <= uhi[has])
        assert np.all((khi[has] > klo[has])[:, active])
        for a, b, j, k in zip(klo[has], khi[has], kball[has], kkind[has], strict=True):
            bl = cov.balls[j]
            if BOX_KINDS[k] == "box":
                blo, bhi = bl.box_bounds()
                d = min(len(blo), cov.dims)
                assert np.all(a[:d] >= blo[:d]) and np.all(b[:d] <= bhi[:d])
            else:
                single, links = dyadic.cell_in_ball(a, b, bl)
                assert links if BOX_KINDS[k] == "links" else single
        lo, hi = np.concatenate([lo, klo[has]]), np.concatenate([hi, khi[has]])
        ball = np.concatenate([ball, kball[has]])
    pts = points_in_cells(lo, hi, samples_per_piece, rng)
    owner = np.repeat(ball, samples_per_piece + 1)
    xi = cov.to_xi(pts)
    for j in np.unique(owner):
        assert cov.balls[j].contains_xi(xi[owner == j], cov.design).all()


def assert_partition(cov, pairs=None):
    """Uncovered boxes, dust and certified pieces partition Init exactly; the dust's volume is
    bounded above; the fraction is rounded down from the exact one by no more than the stated
    bound."""
    active = cov.high > cov.low
    ulo, uhi = cov.uncovered_boxes()
    plo, phi, _, _ = cov.certified_pieces()
    dlo, dhi = cov.dust_boxes() if hasattr(cov, "dust_boxes") else (ulo[:0], uhi[:0])
    assert cov.report(1).get("dust_complete", True)
    lo, hi = np.concatenate([ulo, dlo, plo]), np.concatenate([uhi, dhi, phi])
    assert np.all(lo >= cov.low) and np.all(hi <= cov.high) and np.all(lo <= hi)
    assert np.all(lo[:, ~active] == cov.low[~active])
    init_vol = exact_volume(cov.low[None], cov.high[None], active)
    assert exact_volume(lo, hi, active) == init_vol  # exact, in rationals
    assert_disjoint(lo, hi, active, pairs)
    # the credits, each inside its uncovered box (checked by assert_pieces_certified), count
    # too: the fraction is at most the exact covered share (the union of each box's credits)
    # and at least the exact bound it rounds (their volumes less their pairwise intersections)
    union, bonferroni = exact_credit_bounds(cov)
    dust = exact_volume(dlo, dhi, active) if dlo.shape[0] else Fraction(0)
    if dlo.shape[0]:
        assert Fraction(cov.dust_volume) >= dust / init_vol
        assert cov.dust_volume - float(dust / init_vol) <= 1e-9 * cov.dust_volume
    uncovered = exact_volume(ulo, uhi, active) + dust
    exact = 1 - (uncovered - union) / init_vol
    bound = 1 - (uncovered - bonferroni) / init_vol
    if hasattr(cov, "deep_counts"):  # a deep-counted box: at most all of it, at least its count
        klo, khi, counts, _ = cov.deep_counts()
        exact += exact_volume(klo, khi, active) / init_vol if len(klo) else 0
        bound += sum((Fraction(c) for c in counts), Fraction(0))
    f = cov.certified_fraction()
    assert Fraction(f) <= exact
    assert float(bound) - f <= 1e-9 * max(float(1 - bound), 1e-300) + 1e-15


def assert_monte_carlo(cov, n=4000, rng=3):
    """The covered fraction of uniform samples is never below the certified fraction (up to a
    binomial tolerance of 4 standard deviations)."""
    f = cov.certified_fraction()
    hit = cov.contains(cov.sample(n, rng)).mean()
    assert hit >= f - 4 * np.sqrt(max(f * (1 - f), 1e-4) / n)


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
@pytest.mark.parametrize("n", [2, 5, 10])
def test_boxes_partition_init_exactly_and_soundly(presets, n, velocity):
    sc = with_velocity(presets[n]) if velocity else presets[n]
    cov = make_coverage(
        "boxes", sc, min_gain=0.0
    )  # every subtraction made: the partition at its finest
    assert cov.method == "boxes" and isinstance(cov, Coverage)
    assert cov.certified_fraction() == 0.0 and cov.n_uncovered == 1
    k = {2: 40, 5: 25, 10: 12}[n]
    for ball in boxed_balls(sc, k, rng=n + 10 * velocity):
        cov.add(ball)
    f = cov.certified_fraction()
    assert 0.0 < f < 1.0
    assert cov.n_uncovered > 1 and cov.n_pieces > 0
    assert_partition(cov, pairs=None if cov.n_cells <= 1500 else 200_000)
    assert_pieces_certified(cov)
    assert_monte_carlo(cov)
    # the three kinds of boxes all certify something somewhere
    _, _, _, kind = cov.certified_pieces()
    assert set(np.unique(kind)) <= {0, 1, 2} and 0 in kind
    # sorted largest first, and the largest is at least as large as the rest
    ulo, uhi = cov.uncovered_boxes()
    act = cov.high > cov.low
    vol = np.prod((uhi - ulo)[:, act], axis=1)
    assert np.all(np.diff(vol) <= vol[:-1] * 1e-12)
    assert cov.uncovered_boxes(3)[0].shape == (min(3, cov.n_uncovered), cov.dims)


def test_boxes_beat_the_dyadic_partition_with_certified_boxes(presets):
    sc = presets[5]
    balls = boxed_balls(sc, 30, rng=4)
    boxes = make_coverage("boxes", sc, balls=balls)
    dyadic = make_coverage("dyadic", sc, balls=balls)
    assert boxes.certified_fraction() > 2 * dyadic.certified_fraction()
    # a ball holding Init whole certifies it exactly: fraction 1.0, nothing uncovered
    centre = sc.init.center
    whole = synthetic_ball(sc, centre, 0.0, None, box=sc.init.half_widths * 1.01)
    full = make_coverage("boxes", sc, balls=[whole])
    assert full.certified_fraction() == 1.0 and full.n_uncovered == 0


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
def test_inscribed_boxes_are_proven_and_maximal(planar, velocity):
    """The per-link and single-ball boxes lie in their sets (generic corner test on psi) and are
    the largest: scaled by 1 + 1e-6 a corner leaves the set."""
    from ej_gym.coverage.boxes import certified_boxes

    sc = with_velocity(planar, 0.3) if velocity else planar
    cov = make_coverage("dyadic", sc)
    gen = np.random.default_rng(1)
    for _ in range(5):
        q = gen.uniform(sc.init.q_low, sc.init.q_high)
        dq = gen.uniform(-0.1, 0.1, 2) if velocity else None
        ball = synthetic_ball(sc, q, 0.05, np.array([0.03, 0.02]), dq=dq)
        boxes = certified_boxes(ball, sc.design, cov.low, cov.high)
        assert sorted(k for k, _, _ in boxes) == [1, 2, 2, 2]  # per-link, single, 2 elongated
        for kind, lo, hi in boxes:
            single, links = cov.cell_in_ball_reference(lo, hi, ball)
            assert links if kind == 1 else single
            c = 0.5 * (lo + hi)
            big_lo, big_hi = c - (c - lo) * (1 + 1e-6), c + (hi - c) * (1 + 1e-6)
            single, links = cov.cell_in_ball_reference(big_lo, big_hi, ball)
            assert not (links if kind == 1 else single)


def test_certified_balls_from_certificates(presets):
    """Real certified balls (the witness demonstrations, per-link radii): the same properties."""
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.demonstrators.waypoints import witness_demonstration

    for n in (2, 5):
        sc = presets[n]
        cov = make_coverage("boxes", sc)
        gen = np.random.default_rng(n)
        starts = [sc.init.center] + [gen.uniform(sc.init.q_low, sc.init.q_high) for _ in range(3)]
        for q in starts:
            x0, v = witness_demonstration(sc, q)
            cert = certify_rollout(sc, x0, v, per_link=True)
            if cert.valid:
                cov.add(cert.ball())
        assert cov.balls and cov.certified_fraction() > 0
        assert_partition(cov)
        assert_pieces_certified(cov)
        assert_monte_carlo(cov)


def test_box_cap_never_over_claims(presets):
    sc = presets[5]
    balls = boxed_balls(sc, 25, rng=2, scale=0.3)
    free = make_coverage("boxes", sc, balls=balls)
    capped = make_coverage("boxes", sc, max_boxes=60, balls=balls)
    assert capped.n_uncovered <= 60 < free.n_uncovered
    assert capped.report()["n_capped_subtractions"] > 0
    assert 0 < capped.certified_fraction() <= free.certified_fraction()
    assert_partition(capped)
    assert_pieces_certified(capped)
    assert_monte_carlo(capped)


def test_split_box_tags_and_ids(planar):
    cov = make_coverage("boxes", planar)
    (root,) = cov.uncovered_ids()
    cov.set_box_tag(root, 2)
    a, b = cov.split_box(root)
    assert not cov.has_box(root) and cov.has_box(a) and cov.has_box(b)
    assert cov.box_tag(a) == cov.box_tag(b) == 2
    (alo, ahi), (blo, bhi) = cov.box(a), cov.box(b)
    d = 0  # normalised sides all 1: the lowest dimension
    assert ahi[d] == blo[d] and alo[d] == planar.init.q_low[d] and bhi[d] == planar.init.q_high[d]
    cov.set_box_tag(a, -1)
    assert list(cov.uncovered_ids(skip_negative_tags=True)) == [b]
    assert cov.report()["n_given_up_boxes"] == 1
    assert cov.certified_fraction() == 0.0
    ball = synthetic_ball(planar, 0.5 * (blo + bhi), 0.0, None, box=0.25 * (bhi - blo))
    cov.add(ball)
    assert not cov.has_box(b) and cov.has_box(a)
    assert all(cov.box_tag(i) == 2 for i in cov.uncovered_ids() if i != a)  # pieces inherit
    assert_partition(cov)
    with pytest.raises(KeyError):
        cov.box(root)
    # a box too narrow to split
    c = planar.init.center
    tiny = make_coverage("boxes", planar.replace(init=InitSet(c, np.nextafter(c, 9.0))))
    assert tiny.split_box(int(tiny.uncovered_ids()[0])) == ()


def test_credits_count_skipped_subtractions_exactly(planar):
    """A skipped subtraction's intersection is credited, exactly; a later cut or split passes
    each piece its part of the credit; the start point avoids the credit (one credit per box)."""
    cov = make_coverage("boxes", planar, min_gain=0.9, max_credits=1)
    low, high = cov.low, cov.high
    w = high - low
    active = high > low
    init_vol = exact_volume(low[None], high[None], active)
    clo, chi = low - 0.1 * w, low + np.array([0.6, 0.7]) * w  # 42 % of Init: skipped
    cov.subtract(clo, chi)
    assert cov.n_uncovered == 1 and cov.report(10)["n_skipped_subtractions"] == 1
    (root,) = cov.uncovered_ids()
    klo, khi, _, _ = cov.box_credit(root)
    assert np.array_equal(klo, low) and np.array_equal(khi, np.minimum(chi, high))
    exact = exact_volume(klo[None], khi[None], active) / init_vol
    f = cov.certified_fraction()
    assert Fraction(f) <= exact and float(exact) - f < 1e-12
    p = cov.start_point(root)
    assert np.all((p >= low) & (p <= high)) and not np.all((p >= klo) & (p <= khi))
    # the start point is the centre of its region: a slab of the box outside the credit
    rlo, rhi = cov.start_region(root)
    assert np.array_equal(0.5 * (rlo + rhi), p)
    assert np.all(rlo >= low) and np.all(rhi <= high) and np.all(rlo < rhi)
    inter = np.maximum(rlo, klo), np.minimum(rhi, khi)
    assert np.any(inter[1] <= inter[0])  # the region and the credit share no volume
    # a larger intersection replaces it, a smaller one does not
    cov.subtract(low + 0.5 * w, high + w)
    assert np.array_equal(cov.box_credit(root)[1], khi)
    # split: the halves' credits partition the credit
    a, b = cov.split_box(root)
    parts = [cov.box_credit(i) for i in (a, b)]
    plo = np.array([c[0] for c in parts if c is not None])
    phi = np.array([c[1] for c in parts if c is not None])
    assert exact_volume(plo, phi, active) / init_vol == exact
    # a cut: every piece keeps its part, what fell inside the cut is a certified piece
    cov.min_gain = 0.0
    cov.subtract(low + np.array([0.2, 0.3]) * w, low + np.array([0.4, 0.5]) * w)
    assert_partition(cov)
    ulo, uhi = cov.uncovered_boxes()
    klo, khi, has, _, _ = cov.uncovered_credits()
    assert has.sum() >= 3 and np.all(klo[has] >= ulo[has]) and np.all(khi[has] <= uhi[has])
    plo, phi, _, _ = cov.certified_pieces()
    covered = exact_volume(np.concatenate([plo, klo[has]]), np.concatenate([phi, khi[has]]), active)
    assert covered / init_vol == exact  # the cut lay inside the credit: nothing gained or lost
    assert Fraction(cov.certified_fraction()) <= exact


def test_several_credits_per_box_count_their_union_soundly(planar):
    """Up to ``max_credits`` credits per box: the fraction counts their volumes less their
    pairwise overlaps (exactly the union for two), never more than the union; a credit that
    adds nothing is not taken; a full box swaps in a credit that raises the bound."""
    cov = make_coverage("boxes", planar, min_gain=0.99, max_credits=3)
    low, high = cov.low, cov.high
    w = high - low
    active = high > low
    init_vol = exact_volume(low[None], high[None], active)

    done = []

    def sub(a, b):
        done.append((low + np.asarray(a) * w, low + np.asarray(b) * w))
        cov.subtract(*done[-1])

    sub([0.0, 0.0], [0.5, 0.6])
    sub([0.3, 0.2], [0.9, 0.8])  # overlaps the first: both credited, their union counted
    (root,) = cov.uncovered_ids()
    assert len(cov.box_credits(root)) == 2
    union, bonferroni = exact_credit_bounds(cov)
    assert union == bonferroni  # two boxes: inclusion-exclusion is exact
    f = Fraction(cov.certified_fraction())
    assert f <= union / init_vol and float(union / init_vol - f) < 1e-12
    assert_partition(cov)
    before = cov.certified_fraction()
    sub([0.1, 0.1], [0.4, 0.5])  # inside the first credit: adds nothing, not taken
    assert len(cov.box_credits(root)) == 2 and cov.certified_fraction() == before
    sub([0.2, 0.1], [0.7, 0.95])  # a third, overlapping both
    assert len(cov.box_credits(root)) == 3
    union, bonferroni = exact_credit_bounds(cov)
    assert bonferroni < union
    f = Fraction(cov.certified_fraction())
    assert f <= union / init_vol and float(bonferroni / init_vol - f) < 1e-12
    assert cov.certified_fraction() >= before
    assert_partition(cov)
    assert_pieces_certified(cov) if cov.balls else None
    p = cov.start_point(root)
    assert not any(np.all((p >= c[0]) & (p <= c[1])) for c in cov.box_credits(root))
    # full: a large credit swaps out the one whose own share is least, the bound rises
    before = cov.certified_fraction()
    sub([0.02, 0.3], [0.97, 0.99])
    assert len(cov.box_credits(root)) == 3 and cov.certified_fraction() > before
    assert_partition(cov)
    # split and cut: every piece keeps its parts of the credits, the claim stays sound
    cov.split_box(root)
    assert_partition(cov)
    cov.min_gain = 0.0
    sub([0.45, 0.45], [0.55, 0.65])
    assert_partition(cov)
    pts = np.random.default_rng(4).uniform(low, high, size=(20000, 2))
    inside = np.zeros(len(pts), dtype=bool)
    for a, b in done:
        inside |= np.all((pts >= a) & (pts <= b), axis=1)
    assert inside.mean() >= cov.certified_fraction() - 4 * np.sqrt(0.25 / len(pts))
    with pytest.raises(ValueError, match="max_credits"):
        make_coverage("boxes", planar, max_credits=0)


def assert_credit_bounds_rigorous(cov):
    """Per uncovered box: each stored credit volume is at most its credit's exact volume
    fraction, and the stored pair bound at least the exact sum of the present credits' pairwise
    intersections (both in rationals)."""
    active = cov.high > cov.low
    init_vol = exact_volume(cov.low[None], cov.high[None], active)
    rows = cov._largest(None, False)
    klo, khi, has, _, _ = cov.uncovered_credit_slots()
    kvol, kover = cov._kvol[:, rows].T, cov._kover[rows]
    for lo, hi, h, vols, over in zip(klo, khi, has, kvol, kover, strict=True):
        for a in np.flatnonzero(h):
            exact = exact_volume(lo[a][None], hi[a][None], active)
            assert Fraction(float(vols[a])) <= exact / init_vol
        pairs = sum(
            (
                exact_intersection_volume(lo[[a, b]], hi[[a, b]], active)
                for a, b in itertools.combinations(np.flatnonzero(h), 2)
            ),
            Fraction(0),
        )
        assert Fraction(float(over)) >= pairs / init_vol


@pytest.mark.parametrize(("n", "cap", "scale"), [(2, 30, 0.35), (5, 60, 0.5)])
def test_full_credit_slots_swap_soundly(presets, n, cap, scale):
    """Under a tight cap most subtractions become credits: boxes fill their credit slots and
    swap credits; every stored credit and pair bound stays rigorous and the partition and the
    fraction stay exact and sound."""
    cov = make_coverage("boxes", presets[n], min_gain=0.0, max_credits=3, max_boxes=cap)
    for ball in boxed_balls(presets[n], 60, rng=31 + n, scale=scale):
        cov.add(ball)
    _, _, has, _, _ = cov.uncovered_credit_slots()
    assert has.all(axis=1).sum() >= 2  # full boxes: the swap path ran
    assert_credit_bounds_rigorous(cov)
    assert_partition(cov)
    assert_monte_carlo(cov)


def test_meeting_boxes_equals_the_array_test():
    """The compiled filter of the boxes that meet a box (positive overlap in the non-fixed
    dimensions, containment in the fixed ones) equals the array expression, edges included."""
    gen = np.random.default_rng(8)
    act = np.array([True, True, False, True])
    grid = np.linspace(0.0, 1.0, 5)  # shared coordinates: touching faces are common
    clo = gen.choice(grid[:3], size=(500, 4))
    chi = clo + gen.choice(grid[1:3], size=(500, 4))
    for _ in range(20):
        lo = gen.choice(grid[:3], size=4)
        hi = lo + gen.choice(grid[1:3], size=4)
        want = np.all(np.where(act, (clo < hi) & (chi > lo), (clo <= lo) & (chi >= hi)), axis=1)
        got = meeting_boxes(clo, chi, 400, lo, hi, act)
        assert np.array_equal(got, np.flatnonzero(want[:400]))


def test_boxes_fixed_dimension_copy_and_validation(planar):
    init = planar.init
    with pytest.warns(ScenarioWarning, match="zero volume"):
        fixed = planar.replace(init=InitSet(init.q_low, np.r_[init.q_high[0], init.q_low[1]]))
    cov = make_coverage("boxes", fixed)
    c = fixed.init.center
    miss = synthetic_ball(fixed, c + np.array([0.0, 0.05]), 0.0, None, box=[0.2, 0.01])
    cov.add(miss)  # misses the fixed value: certifies nothing
    assert cov.certified_fraction() == 0.0
    other = cov.copy()
    hit = synthetic_ball(fixed, c, 0.0, None, box=[0.25 * (init.q_high[0] - init.q_low[0]), 0.01])
    cov.add(hit)
    assert 0.49 < cov.certified_fraction() <= 0.5
    assert other.certified_fraction() == 0.0 and len(other.balls) == 1  # the copy is independent
    assert_partition(cov)
    with pytest.raises(ValueError, match="unknown coverage 'grid'"):
        make_coverage("grid", planar)
    with pytest.raises(ValueError, match="max_boxes"):
        make_coverage("boxes", planar, max_boxes=0)
    with pytest.raises(TypeError, match="max_cells"):
        make_coverage("boxes", planar, max_boxes=10, max_cells=10)  # another method's option
    assert make_coverage("dyadic", planar, max_cells=10).method == "dyadic"
    with pytest.raises(ValueError, match="subtract"):
        cov.subtract([0.0], [1.0])


def test_box_add_scales(presets):
    """Many uncovered boxes: the overlap filter finds exactly the boxes an interval test finds."""
    sc = presets[10]
    cov = make_coverage("boxes", sc, min_gain=0.0)
    gen = np.random.default_rng(0)
    for ball in boxed_balls(sc, 150, rng=gen, scale=0.15):
        cov.add(ball)
    assert cov.n_uncovered > 1500
    ball = boxed_balls(sc, 1, rng=99, scale=0.3)[0]
    ((_, lo, hi),) = [
        b
        for b in __import__("ej_gym.coverage.boxes").coverage.boxes.certified_boxes(
            ball, sc.design, cov.low, cov.high
        )
        if b[0] == 0
    ]
    ulo, uhi = cov.uncovered_boxes()
    brute = int(np.all((ulo < hi) & (uhi > lo), axis=1).sum())
    assert cov.copy().subtract(lo, hi) == brute > 0


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
def test_plot_box_coverage(planar, velocity, tmp_path):
    """The box coverage's pieces and uncovered boxes on the slice, clipped to the axes; the legend
    outside the axes."""
    from matplotlib.collections import PolyCollection

    from ej_gym.plotting.coverage_plot import plot_coverage

    sc = with_velocity(planar) if velocity else planar
    cov = make_coverage("boxes", sc, balls=boxed_balls(sc, 6, rng=1))
    ids = cov.uncovered_ids()
    cov.set_box_tag(int(ids[-1]), -1)
    fig = plot_coverage(cov, dims=(0, 1))
    ax = fig.axes[0]
    fig.savefig(tmp_path / "boxes.png", dpi=60)
    assert (tmp_path / "boxes.png").stat().st_size > 2000
    polys = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert polys
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    for c in polys:
        for path in c.get_paths():
            v = path.vertices
            assert np.all((v[:, 0] >= x0) & (v[:, 0] <= x1) & (v[:, 1] >= y0) & (v[:, 1] <= y1))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "uncovered box" in labels and any(lab.startswith("certified:") for lab in labels)
    fig.canvas.draw()
    legend_box = ax.get_legend().get_window_extent()
    assert legend_box.x0 >= ax.get_window_extent().x1  # outside, to the right
    texts = " ".join(t.get_text() for t in ax.texts)
    assert "uncovered boxes" in texts and "certified (lower bound)" in texts


def test_single_ball_cross_boxes_add_proven_volume(presets):
    """The single ball's elongated inscribed boxes: about twice the equal-budget box's volume at
    5 links, every piece proven inside the ball."""
    sc = presets[5]
    gen = np.random.default_rng(7)
    p00 = float(sc.design.P[:, 0, 0].max())
    balls = [
        synthetic_ball(sc, gen.uniform(sc.init.q_low, sc.init.q_high),
                        np.sqrt(p00) * 0.4 * float(sc.init.half_widths.min()), None)
        for _ in range(6)
    ]  # fmt: skip
    plain = make_coverage("boxes", sc, single_cross=False, balls=balls)
    cross = make_coverage("boxes", sc, balls=balls)
    assert cross.single_cross and not plain.single_cross
    assert cross.certified_fraction() > 1.5 * plain.certified_fraction() > 0
    assert_partition(cross)
    assert_pieces_certified(cross)
    assert_monte_carlo(cross)


def test_dyadic_partition_certifies_cells_in_the_certified_box(planar):
    """The dyadic partition counts the certified box as a third piece: cells inside its bounds."""
    init = planar.init
    half = 0.3 * init.half_widths
    ball = synthetic_ball(planar, init.center, 0.0, None, box=half)
    cov = make_coverage("dyadic", planar, max_depth=16, balls=[ball])
    frac = cov.certified_fraction()
    assert 0.5 * 0.09 < frac <= 0.09  # the box is 0.3 x 0.3 of Init
    lo, hi = cov.certified_cells()
    blo, bhi = ball.box_bounds()
    assert np.all(lo >= blo) and np.all(hi <= bhi)
    assert set(np.unique(cov._piece[: cov.n_cells][cov.cells()[2] >= 0])) == {kind_code("box")}
    assert cov.contains(points_in_cells(lo, hi, 3, rng=0)).all()
    assert make_coverage("boxes", planar, balls=[ball]).certified_fraction() == pytest.approx(
        0.09, rel=1e-9
    )


def test_box_add_equals_its_subtractions_one_by_one(presets):
    """add() tests each of a ball's boxes against candidates from one pass (renumbered through
    the cuts): the same uncovered boxes as subtracting them one by one over all boxes."""
    from ej_gym.coverage.boxes import certified_boxes

    sc = presets[5]
    balls = boxed_balls(sc, 20, rng=8, scale=0.35)
    cov = make_coverage("boxes", sc, balls=balls[:-1])
    ref = cov.copy()
    ball = balls[-1]
    cov.add(ball)
    boxes = certified_boxes(ball, sc.design, ref.low, ref.high)
    vols = [np.prod((hi - lo)[ref.high > ref.low]) for _, lo, hi in boxes]
    for k in np.argsort(-np.asarray(vols), kind="stable"):
        ref.subtract(boxes[k][1], boxes[k][2])
    a, b = cov.uncovered_boxes(), ref.uncovered_boxes()
    order_a = np.lexsort(a[0].T)
    order_b = np.lexsort(b[0].T)
    np.testing.assert_array_equal(a[0][order_a], b[0][order_b])
    np.testing.assert_array_equal(a[1][order_a], b[1][order_b])
    assert cov.certified_fraction() == ref.certified_fraction()


def test_coverage_class_builds_either_method(planar):
    from ej_gym.coverage import BoxCoverage, DyadicCoverage, coverage_names

    assert coverage_names()[:2] == ("boxes", "dyadic")
    assert type(make_coverage("boxes", planar)) is BoxCoverage
    assert type(make_coverage("dyadic", planar)) is DyadicCoverage
    assert isinstance(make_coverage("dyadic", planar), Coverage)
    assert type(make_coverage("boxes", planar).copy()) is BoxCoverage

    class Direct(Coverage):
        pass

    with pytest.raises(TypeError, match="abstract"):
        Direct(planar)
    with pytest.raises(TypeError, match="method"):
        DyadicCoverage(planar, method="boxes")


def test_repr_is_a_short_summary():
    from ej_gym.task.scenario import load_scenario

    cov = make_coverage("boxes", load_scenario("planar-2r"))
    text = repr(cov)
    assert text == "BoxCoverage(scenario='planar-2r', method='boxes', balls=0, certified=0.0000)"
    dyadic = make_coverage("dyadic", load_scenario("planar-2r"))
    assert repr(dyadic).startswith("DyadicCoverage(") and len(repr(dyadic)) < 120


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
def test_min_gain_skips_splintering_cuts_and_stays_exact(presets, velocity):
    """Beyond 6 Init dimensions a subtraction that would cut a box into more boxes for less than
    ``min_gain`` of its volume is skipped: fewer boxes, still an exact partition, still sound."""
    sc = with_velocity(presets[10]) if velocity else presets[10]
    fine = make_coverage("boxes", sc, min_gain=0.0)
    coarse = make_coverage("boxes", sc)
    assert coarse.min_gain == (0.1 if velocity else 0.5)  # 20 or 10 Init dimensions
    assert make_coverage("boxes", presets[5]).min_gain == 0.0
    for ball in boxed_balls(sc, 40, rng=7, scale=0.5):
        fine.add(ball)
        coarse.add(ball)
    rep = coarse.report(100)
    assert rep["n_skipped_subtractions"] > 0 and rep["n_credited_boxes"] > 0
    assert coarse.n_uncovered < fine.n_uncovered
    assert 0.0 < coarse.certified_fraction() < 1.0
    assert_partition(coarse, pairs=None if coarse.n_cells <= 1500 else 200_000)
    assert_pieces_certified(coarse)
    assert_monte_carlo(coarse)
    with pytest.raises(ValueError, match="min_gain"):
        make_coverage("boxes", sc, min_gain=1.5)


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
@pytest.mark.parametrize("n", [5, 10])
def test_dust_is_left_uncovered_and_the_partition_stays_exact(presets, n, velocity):
    """Pieces cut smaller than ``dust`` are dropped from the uncovered boxes and counted
    uncovered for good: uncovered boxes, dust and certified pieces still partition Init exactly,
    the dust's volume is bounded above, and a Monte Carlo finds no less covered than claimed."""
    sc = with_velocity(presets[n]) if velocity else presets[n]
    cov = make_coverage("boxes", sc, min_gain=0.0, dust=1e-4)
    balls = boxed_balls(sc, {5: 25, 10: 12}[n], rng=3 + n + 10 * velocity)
    for ball in balls:
        cov.add(ball)
    rep = cov.report(10)
    assert rep["n_dust_boxes"] > 0 and rep["dust_complete"] and rep["dust"] == 1e-4
    assert 0.0 < cov.dust_volume < 1.0
    dlo, dhi = cov.dust_boxes()
    assert dlo.shape == (rep["n_dust_boxes"], cov.dims)
    act = cov.high > cov.low
    vol = np.prod((dhi - dlo)[:, act] / (cov.high - cov.low)[act], axis=1)
    assert np.all(vol < 1e-4 * (1 + 1e-9))
    assert_partition(cov, pairs=None if cov.n_cells <= 1500 else 200_000)
    assert_pieces_certified(cov)
    assert_monte_carlo(cov)
    # the dust never takes part again: a box holding Init whole leaves exactly the dust
    whole = synthetic_ball(sc, sc.init.center, 0.0, None, box=np.concatenate(
        [sc.init.half_widths, (sc.init.dq_high - sc.init.dq_low) / 2] if velocity
        else [sc.init.half_widths]) * 1.01)  # fmt: skip
    cov.add(whole)
    assert cov.n_uncovered == 0
    assert cov.certified_fraction() <= 1.0 - float(exact_volume(dlo, dhi, act) / exact_volume(
        cov.low[None], cov.high[None], act))  # fmt: skip
    # the default: none up to 12 Init dimensions, beyond that 1e-8 of Init
    assert make_coverage("boxes", presets[10]).dust == 0.0
    assert make_coverage("boxes", with_velocity(presets[10])).dust == 1e-8
    for bad in (1.5, -1e-3, float("nan"), True):
        with pytest.raises(ValueError, match="dust"):
            make_coverage("boxes", sc, dust=bad)


@pytest.mark.parametrize("velocity", [False, True], ids=["rest", "velocity"])
def test_deep_counts_are_sound_and_deep_counted_boxes_stay_whole(presets, velocity):
    """Once the cap binds, the boxes with the most volume not proven covered are deep-counted
    (:func:`~ej_gym.coverage.box_union.covered_lower_bound` against every certified box): the
    partition stays exact, a Monte Carlo of each deep-counted box finds no less covered than its
    count, the count only grows, such a box is never cut again, and its start region meets no
    certified box."""
    sc = with_velocity(presets[5]) if velocity else presets[5]
    cov = make_coverage("boxes", sc, max_boxes=300, min_gain=0.0, deep_boxes=30, deep_per_add=3)
    plain = make_coverage("boxes", sc, max_boxes=300, min_gain=0.0, deep_boxes=0)
    assert cov.deep_boxes == 30 and plain.deep_boxes == 0
    balls = boxed_balls(sc, 40, rng=21 + velocity)
    counts: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
    for ball in balls:
        cov.add(ball)
        plain.add(ball)
        klo, khi, count, ids = cov.deep_counts()
        for lo, hi, c, i in zip(klo, khi, count, ids, strict=True):
            if int(i) in counts:  # never cut, and its count never falls
                lo0, hi0, c0 = counts[int(i)]
                assert np.array_equal(lo, lo0) and np.array_equal(hi, hi0) and c >= c0
            counts[int(i)] = (lo, hi, float(c))
    rep = cov.report(10)
    assert rep["n_deep_boxes"] == len(counts) > 0 and rep["n_deep_counts"] >= len(counts)
    assert cov.certified_fraction() >= plain.certified_fraction()
    assert_partition(cov)
    assert_pieces_certified(cov)
    assert_monte_carlo(cov)
    act = cov.high > cov.low
    gen = np.random.default_rng(5)
    klo, khi, count, ids = cov.deep_counts()
    for lo, hi, c, i in zip(klo, khi, count, ids, strict=True):
        vol = float(np.prod((hi - lo)[act] / (cov.high - cov.low)[act]))
        assert 0.0 <= c <= vol * (1 + 1e-12)
        pts = lo + (hi - lo) * gen.random((400, cov.dims))
        share = c / vol
        hit = cov.contains(pts).mean()
        assert hit >= share - 4 * np.sqrt(max(share * (1 - share), 1e-3) / 400)
        a, b = cov.start_region(int(i))
        assert np.all(a >= lo) and np.all(b <= hi)
        assert cov.split_box(int(i)) == ()
    # the defaults: none up to 12 Init dimensions, beyond that 65536; bad values refused
    assert make_coverage("boxes", presets[10]).deep_boxes == 0
    assert make_coverage("boxes", with_velocity(presets[10])).deep_boxes == 65536
    bad_values = (
        ("deep_boxes", -1),
        ("deep_nodes", 0),
        ("deep_per_add", 1.5),
        ("deep_new_share", 1.5),
        ("deep_new_share", True),
        ("deep_work_per_add", 0.0),
        ("deep_work_per_add", -1.0),
        ("deep_work_per_add", float("nan")),
        ("deep_work_per_add", True),
        ("deep_threads", 0),
        ("deep_threads", 1.5),
        ("deep_threads", True),
    )
    for name, bad in bad_values:
        with pytest.raises(ValueError, match=name):
            make_coverage("boxes", sc, **{name: bad})


@pytest.mark.parametrize(("share", "new"), [(0.0, 0), (0.25, 2), (0.5, 4), (1.0, 8)])
def test_deep_new_share_splits_the_counts_between_new_boxes_and_recounts(planar, share, new):
    """Of ``k`` deep counts, ``ceil(k x deep_new_share)`` go to boxes not yet deep-counted and the
    rest to recounts of deep-counted boxes that certified boxes met since their last count."""
    cov = carved_coverage(planar, 0, deep=20)
    cov.deep_new_share = share
    ids = cov.deep_counts()[3]
    rows = [cov._row(int(i)) for i in ids]
    cov._udirty[rows] = 10  # as if ten certified boxes had met each since its count
    cov._unew[rows] = 0.5 * cov._uvol[rows]  # over half of it
    n_counts = cov.report(1)["n_deep_counts"]
    cov.deepen(8)
    rep = cov.report(1)
    assert rep["n_deep_counts"] == n_counts + 8
    assert rep["n_deep_boxes"] == 20 + new and rep["deep_new_share"] == share
    assert int((cov._udirty[rows] == 0).sum()) == 8 - new  # the recounted ones
    assert_partition(cov)


def test_deep_work_budget_stops_the_counts_at_the_count_that_spends_it(planar):
    """The counts after a ball share ``deep_work_per_add`` box tests: they are made in the
    unbudgeted order, and the count whose work reaches the budget is the last; deferred adds
    bring their budgets to :meth:`deepen_pending`, which spends them and starts afresh."""
    base = carved_coverage(planar, 0, deep=20)
    base.deep_threads = 1  # the log below is in the order of the calls
    klo, khi, _, ids = base.deep_counts()
    for lo, hi in zip(klo[:6], khi[:6], strict=True):
        base.subtract(lo, 0.5 * (lo + hi))  # certified boxes that the recounts meet
    base._udirty[[base._row(int(i)) for i in ids]] = 10  # recounts are due
    log: dict[str, list] = {}

    def logged(cov, name):
        inner = cov._deep_count

        def count(row, depth=None):
            out = inner(row, depth)
            log.setdefault(name, []).append((int(cov._uid[row]), out[4]))
            return out

        cov._deep_count = count
        return cov

    free = logged(base.copy(), "free")
    free._deepen(8)
    works = [w for _, w in log["free"]]
    assert len(works) == 8 and all(w >= 1.0 for w in works) and max(works) > 1.0
    assert free.report(1)["deep_work"] == base.report(1)["deep_work"] + sum(works)
    # a quarter for new boxes, interleaved, so that any prefix keeps about the share
    new = [int(i) not in set(ids.tolist()) for i, _ in log["free"]]
    assert sum(new) == 2 and sum(new[:4]) == 1
    for budget, made in ((works[0] + works[1], 2), (works[0] + works[1] + 0.5, 3), (0.5, 1)):
        cov = logged(base.copy(), str(budget))
        cov._deepen(8, budget)
        assert log[str(budget)] == log["free"][:made]  # the same counts, in the same order
        assert cov.report(1)["n_deep_counts"] == base.report(1)["n_deep_counts"] + made
    assert_partition(cov)
    # deferred: each add brings deep_per_add counts and deep_work_per_add of budget
    cov = logged(base.copy(), "deferred")
    cov.deep_per_add, cov.deep_work_per_add, cov.defer_deep = 4, 0.5 * works[0], True
    lo0, w = planar.init.q_low, planar.init.q_high - planar.init.q_low
    for _ in range(2):
        cov.add(synthetic_ball(planar, lo0 + 0.5 * w, 0.05, np.full(planar.n_links, 0.03)))
    assert cov.deep_pending == 8 and cov.deep_work_pending == works[0]
    cov.deepen_pending()
    assert cov.deep_pending == 0 and cov.deep_work_pending == 0.0
    spent = [w for _, w in log["deferred"]]
    assert sum(spent[:-1]) < works[0] <= sum(spent)  # the budget, not the count, ended them
    assert cov.report(1)["deep_work_per_add"] == 0.5 * works[0]
    assert (
        make_coverage("boxes", planar, deep_work_per_add=math.inf).report(1)["deep_work_per_add"]
        is None
    )


def test_deep_counts_made_by_several_threads_equal_those_made_by_one(planar):
    """The deep counts are made ``deep_threads`` at a time: each reads the coverage and changes
    nothing, and their results are applied in order, so two or three threads give the coverage
    one thread gives (the same counts, bounds, uncovered parts and work), with no budget and
    with one that ends the counts inside a chunk; and the counts do run in the pool."""
    base = carved_coverage(planar, 1, deep=20)
    klo, khi, _, ids = base.deep_counts()
    for lo, hi in zip(klo[:8], khi[:8], strict=True):
        base.subtract(lo, 0.5 * (lo + hi))
    base._udirty[[base._row(int(i)) for i in ids]] = 10
    for budget in (math.inf, 3.0):
        ref = base.copy()
        ref.deep_threads = 1
        ref._deepen(12, budget)
        made = ref.report(1)["n_deep_counts"] - base.report(1)["n_deep_counts"]
        assert made == 12 if budget == math.inf else 1 <= made <= 3  # each count costs >= 1
        for threads in (2, 3):
            cov = base.copy()
            cov.deep_threads = threads
            names: set[str] = set()
            inner = cov._deep_count

            def count(row, depth=None, inner=inner, names=names):
                names.add(threading.current_thread().name)
                return inner(row, depth)

            cov._deep_count = count
            cov._deepen(12, budget)
            assert names and all(n.startswith("coverage-deep-count") for n in names)
            for a, b in zip(cov.deep_counts(), ref.deep_counts(), strict=True):
                np.testing.assert_array_equal(a, b)
            for key in ("n_deep_counts", "n_deep_boxes", "deep_work", "deep_volume"):
                assert cov.report(1)[key] == ref.report(1)[key], key
            assert cov.certified_fraction() == ref.certified_fraction()
            assert cov._deep_leaf.keys() == ref._deep_leaf.keys()
            for key, (lo, hi) in ref._deep_leaf.items():
                np.testing.assert_array_equal(cov._deep_leaf[key][0], lo)
                np.testing.assert_array_equal(cov._deep_leaf[key][1], hi)
            assert cov.report(1)["deep_threads"] == threads
    assert_partition(cov)


def test_recount_counts_the_boxes_met_since_their_count_most_promising_first(planar):
    """:meth:`BoxCoverage.recount` recounts the deep-counted boxes that any certified box met
    since their last count (none of the others), the largest share of the box newly met per
    certified box meeting it first; it returns how many it counted, then 0 once none is due.
    Counts never drop, the fraction never falls, and the partition and its claim hold."""
    boxes: list = []
    cov = carved_coverage(planar, 2, deep=20, boxes=boxes)
    klo, khi, counts0, ids = cov.deep_counts()
    met = []
    for j, (lo, hi) in enumerate(zip(klo[:6], khi[:6], strict=True)):
        share = 0.2 + 0.12 * j  # growing shares of the box, each met by one certified box
        boxes.append((lo, lo + share * (hi - lo)))
        cov.subtract(*boxes[-1])
        met.append(int(ids[j]))
    dirty = {int(i) for i, r in zip(ids, [cov._row(int(i)) for i in ids], strict=True)
             if cov._udirty[r] > 0}  # fmt: skip
    assert set(met) <= dirty
    before = cov.certified_fraction()
    order: list[int] = []
    inner = cov._deep_count

    def count(row, depth=None):
        order.append(int(cov._uid[row]))
        return inner(row, depth)

    cov.deep_threads = 1
    cov._deep_count = count
    assert cov.recount(2) == 2
    first = order[:2]
    assert set(first) <= dirty
    rest = cov.recount(100)
    assert rest == len(dirty) - 2 and cov.recount(100) == 0  # all recounted, then none due
    assert set(order) == dirty
    assert cov.certified_fraction() >= before
    _, _, counts, ids_after = cov.deep_counts()
    old = dict(zip(ids.tolist(), counts0.tolist(), strict=True))
    assert all(c >= old[int(i)] for i, c in zip(ids_after, counts, strict=True))
    assert_partition(cov)
    lo0, w = planar.init.q_low, planar.init.q_high - planar.init.q_low
    pts = lo0 + w * np.random.default_rng(4).random((20000, 2))
    hit = np.zeros(len(pts), dtype=bool)
    for lo, hi in boxes:
        hit |= np.all((pts >= lo) & (pts <= hi), axis=1)
    f = cov.certified_fraction()
    assert hit.mean() >= f - 4 * np.sqrt(f * (1 - f) / len(pts))
    # of two boxes that one certified box met each, with the same volume left and the same
    # boxes meeting them, the one met over the larger share of it goes first
    cov = carved_coverage(planar, 2, deep=20)
    ids = cov.deep_counts()[3]
    rows = [cov._row(int(i)) for i in ids]
    a, b = max(rows[:10], key=cov._uvol.__getitem__), rows[10]
    cov._udeep[b] = cov._udeep[a] + cov._uvol[b] - cov._uvol[a]  # the same volume left
    cov._umet[[a, b]] = 5
    cov._udirty[[a, b]] = 1
    cov._unew[a], cov._unew[b] = 0.1 * cov._uvol[a], 0.9 * cov._uvol[b]
    cov._deep_count = count
    order.clear()
    assert cov.recount(1) == 1 and order == [int(cov._uid[b])]
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="recount"):
            cov.recount(bad)


def test_deep_counts_per_ball_grow_as_the_part_not_proven_covered_shrinks(planar):
    """The counts after a ball are ``deep_per_add`` times ``min(deep_growth, max(1, 0.1 /
    (1 - f)))``, rounded up, for the certified fraction ``f`` once the ball's boxes are
    subtracted: a deferred add brings that many (and its budget grown by the same factor);
    ``deep_growth = 1`` keeps ``deep_per_add``."""
    lo0, w = planar.init.q_low, planar.init.q_high - planar.init.q_low
    ball = synthetic_ball(planar, lo0 + 0.5 * w, 0.05, np.full(planar.n_links, 0.03))
    for growth, factors in ((8.0, (1.0, 2.0, 8.0)), (3.0, (1.0, 2.0, 3.0)), (1.0, (1, 1, 1))):
        cov = make_coverage("boxes", planar, deep_boxes=50, deep_per_add=4,
                            deep_work_per_add=10.0, deep_growth=growth)  # fmt: skip
        cov.defer_deep = True
        pending = 0
        for share, factor in zip((0.0, 0.95, 0.995), factors, strict=True):
            if share > 0.0:  # most of Init certified: 1 - f is about 1 - share
                cov.subtract(lo0, lo0 + w * np.array([share, 1.0]))
            cov.add(ball)
            f = cov.certified_fraction()
            g = min(growth, max(1.0, 0.1 / (1.0 - f)))
            assert g == pytest.approx(factor, rel=0.05)
            assert cov.deep_counts_per_add() == math.ceil(4 * g)
            assert cov.deep_pending == pending + math.ceil(4 * g)
            pending = cov.deep_pending
        assert cov.deep_work_pending == pytest.approx(10.0 * sum(factors), rel=0.05)
        assert cov.report(1)["deep_growth"] == growth
        assert cov.report(1)["deep_counts_per_add"] == cov.deep_counts_per_add()
    for bad in (0.5, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="deep_growth"):
            make_coverage("boxes", planar, deep_growth=bad)


def test_a_box_cut_after_deep_counted_boxes_moved_is_not_deep_counted(planar):
    """Removing whole boxes moves the last rows into the holes; the boxes cut later take the
    rows left behind, and must not inherit a moved deep-counted box's count: the deep-counted
    boxes stay exactly those that were counted, and a Monte Carlo of Init against the
    subtracted boxes finds no less covered than the fraction."""
    lo0, hi0 = planar.init.q_low, planar.init.q_high
    w = hi0 - lo0
    boxes: list = []
    cov = carved_coverage(planar, 0, deep=20, boxes=boxes)
    gen = np.random.default_rng(1)

    def subtract(lo, hi):
        boxes.append((lo, hi))
        cov.subtract(lo, hi)

    counted = set(int(i) for i in cov.deep_counts()[3])
    assert len(counted) == 20
    subtract(lo0 - 1.0, np.array([lo0[0] + 0.5 * w[0], hi0[1] + 1.0]))  # removes whole boxes
    for _ in range(30):
        c = lo0 + w * (0.5 + 0.5 * gen.random(2))
        subtract(c - 0.05 * w, c + 0.05 * w)  # new boxes into the rows left behind
    ids = set(int(i) for i in cov.deep_counts()[3])
    assert ids <= counted and cov.report(5)["n_deep_boxes"] == len(ids)
    assert_partition(cov)
    pts = lo0 + w * gen.random((20000, 2))
    hit = np.zeros(len(pts), dtype=bool)
    for lo, hi in boxes:
        hit |= np.all((pts >= lo) & (pts <= hi), axis=1)
    f = cov.certified_fraction()
    assert hit.mean() >= f - 4 * np.sqrt(f * (1 - f) / len(pts))


def test_a_deep_counted_box_demonstrated_from_waits_for_its_recount_and_is_counted_first(planar):
    """:meth:`await_recount` leaves a deep-counted box out of the proposals until its next count,
    which comes before every other recount; the count then takes the certified boxes subtracted
    since, and its start region is that count's uncovered part. A box that is not deep-counted
    is refused."""
    w = planar.init.q_high - planar.init.q_low
    cov = carved_coverage(planar, 3)
    klo, khi, count, ids = cov.deep_counts()
    k = int(np.argmax([cov.unproven_volume(int(i)) for i in ids]))
    box = int(ids[k])
    assert cov.is_deep_counted(box) and not cov.awaits_recount(box)
    left = cov.unproven_volume(box)
    assert left == pytest.approx(
        float(np.prod((khi[k] - klo[k]) / w)) - count[k], rel=1e-9, abs=1e-15
    )
    plain = next(int(i) for i in cov.uncovered_ids() if not cov.is_deep_counted(int(i)))
    with pytest.raises(ValueError, match="not deep-counted"):
        cov.await_recount(plain)
    with pytest.raises(KeyError):
        cov.await_recount(-5)
    assert box in cov.uncovered_ids(skip_negative_tags=True)
    cov.await_recount(box)
    assert cov.awaits_recount(box)
    assert box not in cov.uncovered_ids(skip_negative_tags=True)
    assert box in cov.uncovered_ids()
    a, b = cov.start_region(box)
    half = b.copy()
    half[0] = 0.5 * (a[0] + b[0])
    cov.subtract(a, half)  # half its uncovered part certified: the recount finds it covered
    n = cov.report(5)["n_deep_counts"]
    cov.deepen(1)  # one count: the waiting box's, whatever the others' claims
    assert cov.report(5)["n_deep_counts"] == n + 1 and not cov.awaits_recount(box)
    assert box in cov.uncovered_ids(skip_negative_tags=True)
    assert cov.unproven_volume(box) < left
    a2, b2 = cov.start_region(box)  # the part left: the other half
    assert a2[0] >= half[0] and np.all(a2 >= a) and np.all(b2 <= b)
    assert_partition(cov)


class _Record:
    """A synthesis record's fields the coverage-against-time panel reads."""

    def __init__(self, elapsed, certified, estimated=None, ci=None):
        self.elapsed, self.certified_fraction = elapsed, certified
        self.estimated_fraction, self.estimated_ci = estimated, ci


def test_plot_coverage_shows_the_given_estimate_and_the_coverage_against_time(planar):
    """The figure states the report's estimate (not a fresh sample), titles a 2-D Init as Init
    (no "slice through the centre"), and draws the certified and estimated fraction against
    time from the records."""
    from ej_gym.plotting.coverage_plot import plot_coverage

    cov = make_coverage("boxes", planar, balls=boxed_balls(planar, 5, rng=2))
    estimate = {"fraction": 0.4321, "low": 0.42, "high": 0.44, "n_samples": 20000,
                "confidence": 0.95}  # fmt: skip
    records = [_Record(0.5, 0.1, 0.12, (0.1, 0.14)), _Record(1.5, 0.3), _Record(2.5, 0.5, 0.52,
               (0.5, 0.54))]  # fmt: skip
    fig = plot_coverage(cov, estimate=estimate, history=records, target=0.99)
    slice_ax, time_ax = fig.axes
    text = " ".join(t.get_text() for t in slice_ax.texts)
    assert "0.4321" in text and "n = 20000" in text
    assert f"{cov.certified_fraction():.4f}" in text
    assert slice_ax.get_title() == "planar-2r: Init" and "slice" not in slice_ax.get_title()
    lines = {line.get_label(): line for line in time_ax.get_lines()}
    step = lines["certified (lower bound)"]
    np.testing.assert_allclose(step.get_xdata(), [0.0, 0.5, 1.5, 2.5])
    np.testing.assert_allclose(step.get_ydata(), [0.0, 0.1, 0.3, 0.5])
    np.testing.assert_allclose(lines["estimated (Monte Carlo)"].get_ydata(), [0.12, 0.52])
    assert time_ax.get_xlabel() == "time (s)"
    with pytest.raises(ValueError, match="estimate lacks"):
        plot_coverage(cov, estimate={"fraction": 0.5})
    empty = plot_coverage(cov, estimate=estimate, history=[])
    assert "no data yet" in [t.get_text() for t in empty.axes[1].texts]


def test_plot_coverage_draws_one_union_outline_however_many_balls(planar, monkeypatch):
    """The balls' certified sets are drawn as one union (one contour call), so the figure's work
    grows linearly with the balls and hundreds of them stay readable; the union contour lies
    inside the axes."""
    from matplotlib.axes import Axes

    from ej_gym.plotting.coverage_plot import plot_coverage

    calls = []
    original = Axes.contour

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Axes, "contour", counting)
    for k in (3, 300):
        calls.clear()
        cov = make_coverage("boxes", planar, balls=boxed_balls(planar, k, rng=3, scale=0.1))
        fig = plot_coverage(cov, estimate={"fraction": 0.5, "low": 0.4, "high": 0.6,
                                           "n_samples": 10})  # fmt: skip
        assert len(calls) <= 1, k
        ax = fig.axes[0]
        legend = ax.get_legend()
        assert "union of certified sets" in [t.get_text() for t in legend.get_texts()]


def test_overlapping_rows_matches_a_direct_test():
    """The compiled overlap filter returns exactly the rows whose boxes overlap the query with
    positive volume in the given dimensions (shared faces do not count), in row order."""
    from ej_gym.coverage.box_kernels import overlapping_rows

    rng = np.random.default_rng(8)
    d, cap = 6, 500
    ulo = rng.uniform(0, 1, size=(d, cap))
    uhi = ulo + rng.uniform(0, 0.6, size=(d, cap))
    clo, chi = np.full(d, 0.3), np.full(d, 0.7)
    uhi[:, 0] = clo  # touches a face only
    order = np.array([3, 0, 5, 1, 2, 4])
    rows = np.arange(400)  # the boxes beyond 400 are not candidates
    want = np.flatnonzero(np.all((ulo[:, :400] < chi[:, None]) & (uhi[:, :400] > clo[:, None]), 0))
    got = overlapping_rows(ulo, uhi, rows, clo, chi, order)
    np.testing.assert_array_equal(got, want)
    assert 0 < got.size < 400 and 0 not in got
    sub = rng.choice(400, size=100, replace=False)
    sub.sort()
    np.testing.assert_array_equal(
        overlapping_rows(ulo, uhi, sub, clo, chi, order), np.intersect1d(sub, want)
    )
    np.testing.assert_array_equal(
        overlapping_rows(ulo, uhi, rows, clo, chi, order[:0]), rows
    )  # no dimension to test: every candidate


def test_uncovered_accounts_and_subtracted_boxes_add_up_to_the_certified_fraction(presets):
    """The accounts of the uncovered boxes follow :meth:`uncovered_boxes`: their volumes are the
    boxes' exact volumes (rounded up), what each proves lies between 0 and its volume and is its
    deep count where it is deep-counted, and Init less their unproven parts and the dust is the
    certified fraction. Every certified piece and credit lies in the union of the subtracted
    boxes, and every point of that union is in a ball's certified set."""
    from ej_gym.coverage.box_union import points_in_union

    sc = presets[5]
    cov = make_coverage(
        "boxes", sc, max_boxes=300, min_gain=0.0, deep_boxes=30, deep_per_add=3, dust=1e-6
    )
    for ball in boxed_balls(sc, 40, rng=8):
        cov.add(ball)
    vol, proven, deep, credited = cov.uncovered_accounts()
    ulo, uhi = cov.uncovered_boxes()
    assert vol.shape == proven.shape == deep.shape == credited.shape == (cov.n_uncovered,)
    assert deep.any() and credited.any() and not (deep & credited).any()
    active = cov.high > cov.low
    init_vol = exact_volume(cov.low[None], cov.high[None], active)
    for v, a, b in zip(vol[:50], ulo[:50], uhi[:50], strict=True):
        exact = exact_volume(a[None], b[None], active) / init_vol
        assert Fraction(v) >= exact and v - float(exact) <= 1e-12 * v
    assert np.all(proven >= 0.0) and np.all(proven <= vol * (1 + 1e-12))
    assert np.all(proven[~deep & ~credited] == 0.0)
    klo, khi, counts, _ = cov.deep_counts()
    by_box = {(a.tobytes(), b.tobytes()): c for a, b, c in zip(klo, khi, counts, strict=True)}
    for a, b, p in zip(ulo[deep], uhi[deep], proven[deep], strict=True):
        assert p == by_box[(a.tobytes(), b.tobytes())]
    left = float(np.sum(vol - proven)) + cov.dust_volume
    assert abs((1.0 - left) - cov.certified_fraction()) <= 1e-9
    assert cov.uncovered_accounts(7)[0].shape == (7,)
    # the subtracted boxes: one per certified box cut away, holding the pieces and credits
    slo, shi = cov.subtracted_boxes()
    assert slo.shape == shi.shape and slo.shape[1] == cov.dims and len(slo) >= len(cov.balls)
    plo, phi, _, _ = cov.certified_pieces()
    gen = np.random.default_rng(2)
    pts = plo + (phi - plo) * gen.random(plo.shape)
    assert points_in_union(pts, slo, shi).all()
    kl, kh, has, _, _ = cov.uncovered_credit_slots()
    kl, kh = kl[has], kh[has]
    assert points_in_union(kl + (kh - kl) * gen.random(kl.shape), slo, shi).all()
    pts = cov.sample(3000, 4)
    inside = points_in_union(pts, slo, shi)
    assert inside.any() and cov.contains(pts[inside]).all()


def test_count_deeper_proves_more_soundly_largest_unproven_first(presets):
    """:meth:`BoxCoverage.count_deeper` counts the boxes with the most volume not proven covered
    first, with more nodes: on a 10-link coverage whose deep counts were cut short it proves
    strictly more, never less in any box, and a Monte Carlo of each box finds at least its
    count; once every box is counted at that depth none is left until a certified box meets
    one; bad arguments are refused."""
    sc = presets[10]
    cov = make_coverage(
        "boxes", sc, max_boxes=400, min_gain=0.0, deep_boxes=40, deep_per_add=4, deep_nodes=8
    )
    for ball in boxed_balls(sc, 30, rng=13):
        cov.add(ball)
    _, _, counts0, ids0 = cov.deep_counts()
    assert len(ids0) > 0
    before = cov.certified_fraction()
    m = cov.n_uncovered
    left = dict(zip(cov._uid[:m].tolist(), cov._unproven(slice(0, m)).tolist(), strict=True))
    credited = (cov._kvol[:, :m] > 0.0).any(axis=0)
    eligible = set(cov._uid[:m][cov._ufrozen[:m] | credited].tolist())
    order: list[int] = []
    inner = cov._deep_count

    def count(row, depth=None):
        assert depth == (2000, 0.0)
        order.append(int(cov._uid[row]))
        return inner(row, depth)

    cov.deep_threads = 1
    cov._deep_count = count
    assert cov.count_deeper(5, 2000, 0.0) == len(order) == 5
    assert set(order) <= eligible  # the largest volumes not proven covered first
    assert min(left[i] for i in order) >= max(left[i] for i in eligible - set(order))
    cov._deep_count = inner
    while cov.count_deeper(64, 2000, 0.0):
        pass
    assert cov.count_deeper(64, 2000, 0.0) == 0  # every box counted at this depth
    assert cov.count_deeper(64, 4000, 0.0) > 0  # but not at a greater one
    after = cov.certified_fraction()
    assert after > before
    klo, khi, counts, ids = cov.deep_counts()
    old = dict(zip(ids0.tolist(), counts0.tolist(), strict=True))
    assert all(c >= old.get(int(i), 0.0) for i, c in zip(ids, counts, strict=True))
    assert_partition(cov)
    assert_monte_carlo(cov)
    act = cov.high > cov.low
    gen = np.random.default_rng(6)
    for lo, hi, c in zip(klo, khi, counts, strict=True):
        v = float(np.prod((hi - lo)[act] / (cov.high - cov.low)[act]))
        pts = lo + (hi - lo) * gen.random((400, cov.dims))
        share = c / v
        assert cov.contains(pts).mean() >= share - 4 * np.sqrt(max(share * (1 - share), 1e-3) / 400)
    # once all are counted at a depth, a new certified box meeting one makes it due again
    while cov.count_deeper(64, 4000, 0.0):
        pass
    assert cov.count_deeper(64, 4000, 0.0) == 0
    klo, khi, counts, ids = cov.deep_counts()
    vols = np.prod((khi - klo)[:, act] / (cov.high - cov.low)[act], axis=1)
    j = int(np.argmax(vols - counts))
    cov.subtract(klo[j], klo[j] + 0.5 * (khi[j] - klo[j]))
    again: list[int] = []

    def count_again(row, depth=None):
        again.append(int(cov._uid[row]))
        return inner(row, depth)

    cov._deep_count = count_again
    assert cov.count_deeper(64, 4000, 0.0) == len(again) >= 1 and int(ids[j]) in again
    cov._deep_count = inner
    assert make_coverage("boxes", presets[5], deep_boxes=0).count_deeper(10, 100) == 0
    for bad in ((-1, 10, 0.0), (1.5, 10, 0.0), (True, 10, 0.0), (1, 0, 0.0), (1, 10, 1.0),
                (1, 10, -0.1), (1, 10, True)):  # fmt: skip
        with pytest.raises(ValueError, match="count_deeper"):
            cov.count_deeper(*bad)
