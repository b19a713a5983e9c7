"""A shared test fixture of the box coverage: Init of a 2-D scenario carved by many small
certified boxes, with some uncovered boxes deep-counted (the cap binds at 200 boxes)."""

from __future__ import annotations

import numpy as np

from ej_gym.coverage import make_coverage
from ej_gym.task.scenario import Scenario

__all__ = ["carved_coverage"]


def carved_coverage(scenario: Scenario, seed: int, deep: int = 10, boxes: list | None = None):
    """A :class:`~ej_gym.coverage.boxes.BoxCoverage` of ``scenario`` (2-D Init, at most 200
    uncovered boxes, deep counts only when asked) after 60 random boxes of 6 % of Init's widths
    are subtracted and ``deep`` boxes deep-counted; the subtracted boxes are appended to
    ``boxes`` when given."""
    lo0, hi0 = scenario.init.q_low, scenario.init.q_high
    w = hi0 - lo0
    cov = make_coverage(
        "boxes", scenario, max_boxes=200, min_gain=0.0, deep_boxes=50, deep_per_add=0
    )
    gen = np.random.default_rng(seed)
    for _ in range(60):
        c = lo0 + w * gen.random(2)
        lo, hi = c - 0.03 * w, c + 0.03 * w
        if boxes is not None:
            boxes.append((lo, hi))
        cov.subtract(lo, hi)
    cov.deepen(deep)
    return cov
