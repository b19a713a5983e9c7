"""The gap account of a box coverage: its parts add up to Init and to the certified fraction,
each part's Monte Carlo shares are consistent with what it proves (a deep count or a credit is
never above the share of its box in the certified boxes), the certified sets hold every point of
the certified boxes, and the total agrees with a plain Monte Carlo estimate of Init."""

from __future__ import annotations

import pytest

from ej_gym.coverage import make_coverage
from ej_gym.coverage.gap import PARTS, coverage_gap, gap_table
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.coverage.test_coverage import boxed_balls


@pytest.fixture(scope="module")
def carved():
    sc = load_scenario("paper-5r")
    cov = make_coverage(
        "boxes", sc, max_boxes=300, min_gain=0.0, deep_boxes=30, deep_per_add=3, dust=1e-4
    )
    for ball in boxed_balls(sc, 40, rng=8):
        cov.add(ball)
    return cov


def test_parts_add_up_and_agree_with_what_they_prove(carved):
    cov = carved
    parts = coverage_gap(cov, n=3000, rng=1)
    assert [q.name for q in parts] == [*PARTS, "Init"]
    *split, total = parts
    assert abs(sum(q.volume for q in split) - 1.0) <= 1e-9
    assert abs(sum(q.proven for q in split) - cov.certified_fraction()) <= 1e-9
    assert total.volume == 1.0 and total.proven == cov.certified_fraction()
    by = {q.name: q for q in split}
    assert by["deep-counted boxes"].volume > 0 and by["credited boxes"].volume > 0
    assert by["dust"].volume == cov.dust_volume > 0 and by["dust"].proven == 0.0
    for q in split[1:]:
        assert q.n_samples == 3000
        assert q.in_boxes <= q.in_sets  # the certified boxes lie in the certified sets
        lo, hi = q.in_sets_ci
        assert lo <= q.in_sets <= hi and q.in_boxes_ci[0] <= q.in_boxes <= q.in_boxes_ci[1]
        # what a part proves is covered by the certified boxes: never above the sampled share
        assert q.proven <= q.volume * q.in_boxes_ci[1] + 1e-12
    # the dust is never counted, though later certified boxes may cover some of it
    assert by["dust"].counting_loss == by["dust"].volume * by["dust"].in_boxes
    # counting and inscription losses account for the difference of estimate and proof
    assert total.counting_loss == pytest.approx(sum(q.counting_loss for q in split), abs=1e-12)
    assert total.inscription_loss == pytest.approx(
        sum(q.inscription_loss for q in split), abs=1e-12
    )
    est = cov.estimated_fraction(20_000, rng=2)
    assert abs(total.in_sets - est.fraction) <= 0.02
    table = gap_table(parts)
    assert table.count("\n") == len(parts) + 1 and "| certified pieces |" in table


def test_gap_refuses_what_it_cannot_measure(carved):
    with pytest.raises(TypeError, match="BoxCoverage"):
        coverage_gap(make_coverage("dyadic", carved.scenario))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="n must be"):
            coverage_gap(carved, n=bad)
