"""Coverage of Init by certified sets: a proven lower bound of the covered fraction (exact
disjoint uncovered boxes by default, or a dyadic partition) and a Monte Carlo estimate.

Imports :mod:`ej_gym.model`, :mod:`ej_gym.task` and :mod:`ej_gym.certificates`:
:mod:`~ej_gym.coverage.base` (``Coverage``, the dyadic partition, estimates),
:mod:`~ej_gym.coverage.boxes` (``BoxCoverage``), :mod:`~ej_gym.coverage.box_union` (the deep
count's proven lower bound) and :mod:`~ej_gym.coverage.gap` (where the proof falls short of the
estimate).
"""

from ej_gym.coverage.base import (
    CONTAINMENT_MARGIN,
    Coverage,
    CoverageEstimate,
    IncrementalEstimate,
    QuadraticForms,
    clopper_pearson,
    coverage_add_benchmark,
    synthetic_ball,
)

__all__ = [
    "CONTAINMENT_MARGIN",
    "Coverage",
    "CoverageEstimate",
    "IncrementalEstimate",
    "QuadraticForms",
    "clopper_pearson",
    "coverage_add_benchmark",
    "synthetic_ball",
]
