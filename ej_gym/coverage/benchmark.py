"""Prepared cases for timing the coverages (``scripts/bench.py``, coverage table) and synthetic
balls for tests of their bookkeeping: the balls here are NOT certified."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.boxes import BoxCoverage
from ej_gym.coverage.registry import make_coverage
from ej_gym.task.scenario import Scenario

__all__ = ["box_add_benchmark", "coverage_add_benchmark", "synthetic_ball"]


def synthetic_ball(
    scenario: Scenario,
    q: np.ndarray,
    delta: float,
    deltas: np.ndarray | None,
    box: np.ndarray | None = None,
    dq: np.ndarray | None = None,
) -> CertifiedBall:
    """A ball with the given radii (and certified box half-widths ``box``) at ``q`` (at rest, or
    with joint speeds ``dq``) and a zero signal: NOT certified (benchmarks and tests of the
    bookkeeping only)."""
    n = scenario.n_links
    if dq is None:
        xi0 = np.concatenate([q, np.zeros(3 * n)])
        x0 = scenario.initial_state(q)
    else:
        xi0 = np.concatenate([q, dq, np.zeros(2 * n)])
        x0 = scenario.dynamics.state_from_xi(xi0)
    return CertifiedBall.from_radii(
        x0, xi0, delta, deltas, np.zeros((1, n)), scenario.control_period, box=box
    )


def coverage_add_benchmark(
    scenario: Scenario,
    *,
    method: str = "boxes",
    n_prior: int = 8,
    seed: int = 0,
    **options: Any,
) -> tuple[Callable[[], Coverage], CertifiedBall]:
    """A prepared case for timing :meth:`Coverage.add`: ``(setup, ball)``; ``setup()`` returns a
    fresh copy of a coverage (``make_coverage(method, scenario, **options)``) already holding
    ``n_prior`` balls, time ``setup().add(ball)`` without the setup. The balls are synthetic
    (uncertified), at rest at uniform points of Init, single radius a third of the smallest Init
    half-width (in psi units), per-link radii 0.6 of it."""
    gen = np.random.default_rng(seed)
    design = scenario.design
    init = scenario.init
    half = init.half_widths
    delta = float(np.sqrt(design.P[:, 0, 0].max()) * max(half.min(), 1e-3) / 3.0)
    n = scenario.n_links

    def make() -> CertifiedBall:
        q = gen.uniform(init.q_low, init.q_high)
        return synthetic_ball(scenario, q, delta, np.full(n, 0.6 * delta))

    base = make_coverage(method, scenario, **options)
    for _ in range(n_prior):
        base.add(make())
    ball = make()
    return base.copy, ball


def box_add_benchmark(
    scenario: Scenario, *, n_boxes: int = 100_000, seed: int = 0
) -> tuple[Callable[[], BoxCoverage], CertifiedBall]:
    """A prepared case for timing :meth:`BoxCoverage.add` with many uncovered boxes:
    ``(setup, ball)``; ``setup()`` returns a fresh copy of a box coverage fragmented into at
    least ``n_boxes`` uncovered boxes where it can (random boxes subtracted, half-widths
    ``0.125`` to ``0.5`` of Init's widths times ``n_boxes^(-1/D)`` per dimension); time
    ``setup().add(ball)`` without the setup. ``ball`` is synthetic (NOT certified): a certified
    box of a tenth of Init's widths per dimension at a uniform point of Init, and per-link and
    single radii."""
    gen = np.random.default_rng(seed)
    base = BoxCoverage(scenario, max_boxes=max(1_000_000, 2 * int(n_boxes)), min_gain=0.0)
    lo, hi = base.low, base.high
    scale = 0.25 * float(n_boxes) ** (-1.0 / max(1, base.dims))
    for _ in range(100 * int(n_boxes)):
        if base.n_uncovered >= n_boxes:
            break
        c = gen.uniform(lo, hi)
        h = (hi - lo) * scale * gen.uniform(0.5, 2.0, lo.size)
        base.subtract(c - h, c + h)
    n = scenario.n_links
    p00 = float(scenario.design.P[:, 0, 0].max())
    delta = float(np.sqrt(p00) * 0.05 * max(float(scenario.init.half_widths.min()), 1e-3))
    q = gen.uniform(scenario.init.q_low, scenario.init.q_high)
    init = scenario.init
    dq = None
    if base.velocity:
        assert init.dq_low is not None and init.dq_high is not None  # a velocity box
        dq = gen.uniform(init.dq_low, init.dq_high)
    ball = synthetic_ball(scenario, q, delta, np.full(n, 0.6 * delta), box=0.05 * (hi - lo), dq=dq)
    return base.copy, ball
