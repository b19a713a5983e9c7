"""The best-first guillotine lower bound of a box's covered volume against exact references: its
counted pieces lie in the box and in one of the union's boxes, are pairwise disjoint (exact
interval tests) and their exact rational volume is at least the bound; the bound never exceeds
the exact union volume (coordinate compression in 2 and 3 dimensions) and reaches it with budget
to spare; the uncovered part it reports meets none of the union's boxes."""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest

from ej_gym.coverage.box_union import covered_lower_bound, points_in_union


def exact_volume(lo, hi, act, width):
    """Exact rational volume fraction of each box (K, D) in the active dimensions."""
    out = []
    for a, b in zip(lo, hi, strict=True):
        v = Fraction(1)
        for d in np.flatnonzero(act):
            w = Fraction(b[d]) - Fraction(a[d])
            v *= max(w, Fraction(0)) / Fraction(width[d])
        out.append(v)
    return out


def exact_union_volume(ulo, uhi, clo, chi, act, width):
    """Exact rational volume fraction of ``U ∩ (C_1 ∪ ... ∪ C_n)`` by coordinate compression."""
    dims = np.flatnonzero(act)
    axes = []
    for d in dims:
        cut = {float(ulo[d]), float(uhi[d])}
        cut |= {float(x) for x in np.concatenate([clo[:, d], chi[:, d]]) if ulo[d] < x < uhi[d]}
        axes.append(sorted(cut))
    total = Fraction(0)
    for cell in itertools.product(*(range(len(a) - 1) for a in axes)):
        lo = np.array([axes[k][i] for k, i in enumerate(cell)])
        hi = np.array([axes[k][i + 1] for k, i in enumerate(cell)])
        mid = 0.5 * (lo + hi)
        inside = np.all((clo[:, dims] <= mid) & (mid <= chi[:, dims]), axis=1)
        if inside.any():
            v = Fraction(1)
            for k, d in enumerate(dims):
                v *= (Fraction(hi[k]) - Fraction(lo[k])) / Fraction(width[d])
            total += v
    return total


def random_case(rng, dims, n, fixed=()):
    act = np.ones(dims, dtype=bool)
    act[list(fixed)] = False
    width = np.where(act, 2.0, 1.0)
    ulo = rng.uniform(-1.0, 0.0, dims)
    uhi = ulo + rng.uniform(0.3, 1.0, dims)
    ulo[~act] = uhi[~act] = 0.25
    c = rng.uniform(ulo - 0.3, uhi + 0.3, (n, dims))
    h = rng.uniform(0.05, 0.6, (n, dims))
    clo, chi = c - h, c + h
    clo[:, ~act], chi[:, ~act] = 0.0, 0.5  # every box contains the fixed value
    whigh = np.nextafter(width, np.inf)
    return ulo, uhi, clo, chi, act, width, whigh


def run(case, max_nodes=200, min_share=0.0, pieces=True):
    ulo, uhi, clo, chi, act, width, whigh = case
    return covered_lower_bound(ulo, uhi, clo, chi, act, width, whigh, max_nodes, min_share, pieces)


@pytest.mark.parametrize(
    ("dims", "n", "fixed"), [(2, 6, ()), (3, 8, ()), (3, 6, (1,)), (6, 25, ())]
)
def test_counted_pieces_are_disjoint_inside_the_box_and_a_union_box(dims, n, fixed):
    rng = np.random.default_rng(dims * 100 + n)
    for trial in range(30):
        case = random_case(rng, dims, n, fixed)
        ulo, uhi, clo, chi, act, width, _ = case
        max_nodes = [1, 5, 40, 400][trial % 4]
        bound, leaf_lo, leaf_hi, leaf_vol, cut, plo, phi, pbox = run(case, max_nodes, 1e-3)
        assert 0.0 <= bound and cut <= max_nodes
        # inside U and inside the box each names, in every dimension (fixed ones included)
        assert np.all(plo >= ulo) and np.all(phi <= uhi)
        assert np.all(plo >= clo[pbox]) and np.all(phi <= chi[pbox])
        # interiors pairwise disjoint: some active dimension separates every pair
        for i, j in itertools.combinations(range(len(plo)), 2):
            assert np.any(((phi[i] <= plo[j]) | (phi[j] <= plo[i]))[act]), (trial, i, j)
        exact = sum(exact_volume(plo, phi, act, width), Fraction(0))
        assert Fraction(bound) <= exact
        if dims <= 3:
            assert Fraction(bound) <= exact_union_volume(ulo, uhi, clo, chi, act, width)
        # the uncovered part found meets no box of the union with positive volume
        if leaf_vol > 0.0:
            assert np.all(leaf_lo >= ulo) and np.all(leaf_hi <= uhi)
            meets = np.all(((clo < leaf_hi) & (chi > leaf_lo))[:, act], axis=1)
            assert not meets.any()


@pytest.mark.parametrize(("dims", "fixed"), [(2, ()), (3, ()), (3, (0,))])
def test_bound_reaches_the_exact_union_volume_with_budget_to_spare(dims, fixed):
    rng = np.random.default_rng(7 + dims)
    for _ in range(20):
        case = random_case(rng, dims, 5, fixed)
        ulo, uhi, clo, chi, act, width, _ = case
        exact = exact_union_volume(ulo, uhi, clo, chi, act, width)
        bound = run(case, max_nodes=5000, pieces=False)[0]
        assert Fraction(bound) <= exact
        assert float(exact) - bound <= 1e-12 * max(float(exact), 1e-300) + 1e-300


def test_edge_cases():
    rng = np.random.default_rng(3)
    ulo, uhi, clo, chi, act, width, whigh = random_case(rng, 3, 4)
    # no boxes: nothing covered, the box itself uncovered
    bound, leaf_lo, leaf_hi, leaf_vol, cut, plo, _, _ = covered_lower_bound(
        ulo, uhi, clo[:0], chi[:0], act, width, whigh, 10, 0.0, True
    )
    assert bound == 0.0 and cut == 0 and len(plo) == 0
    assert np.array_equal(leaf_lo, ulo) and np.array_equal(leaf_hi, uhi) and leaf_vol > 0.0
    # a box holding U: all of it, in one piece, and nothing uncovered
    big_lo, big_hi = (ulo - 1.0)[None], (uhi + 1.0)[None]
    bound, _, _, leaf_vol, cut, plo, _, _ = covered_lower_bound(
        ulo, uhi, big_lo, big_hi, act, width, whigh, 10, 0.0, True
    )
    vol = exact_volume(ulo[None], uhi[None], act, width)[0]
    assert Fraction(bound) <= vol and float(vol) - bound <= 1e-14 * float(vol)
    assert leaf_vol == 0.0 and cut == 1 and np.array_equal(plo[0], ulo)
    # without pieces asked for, none are returned and the bound is the same
    again = covered_lower_bound(ulo, uhi, clo, chi, act, width, whigh, 50, 0.0, False)
    with_pieces = covered_lower_bound(ulo, uhi, clo, chi, act, width, whigh, 50, 0.0, True)
    assert again[0] == with_pieces[0] and len(again[5]) == 0


def test_points_in_union_equals_a_broadcast_test():
    """Membership in a union of closed boxes equals the direct (K, n, D) comparison, faces and
    corners included; no boxes hold nothing; mismatched shapes are refused."""
    rng = np.random.default_rng(11)
    for dims, n in ((1, 3), (3, 7), (6, 40)):
        c = rng.uniform(-1.0, 1.0, (n, dims))
        h = rng.uniform(0.05, 0.5, (n, dims))
        lo, hi = c - h, c + h
        pts = rng.uniform(-1.5, 1.5, (500, dims))
        pts[:n] = lo  # corners: on the boundary, so inside
        pts[n : 2 * n] = np.nextafter(hi, np.inf)  # just outside their own box
        ref = np.any(np.all((lo[None] <= pts[:, None]) & (pts[:, None] <= hi[None]), axis=2), 1)
        got = points_in_union(pts, lo, hi)
        assert got.dtype == bool and np.array_equal(got, ref)
        assert got[:n].all() and 0 < ref.sum() < len(pts)
        assert not points_in_union(pts, lo[:0], hi[:0]).any()
    with pytest.raises(ValueError, match="points_in_union"):
        points_in_union(np.zeros((4, 2)), np.zeros((3, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="points_in_union"):
        points_in_union(np.zeros(4), np.zeros((3, 1)), np.ones((3, 1)))
