"""Coverage of Init by certified sets: a proven lower bound of the covered fraction and a Monte
Carlo estimate, never mixed, in representations registered by name, and the start-point
strategies that say where a synthesis run demonstrates next.

Imports :mod:`ej_gym.model`, :mod:`ej_gym.task` and :mod:`ej_gym.certificates`. The modules:
:mod:`~ej_gym.coverage.base` (the :class:`Coverage` base), :mod:`~ej_gym.coverage.registry`
(:func:`make_coverage`, :func:`register_coverage`), :mod:`~ej_gym.coverage.boxes`
(:class:`BoxCoverage`, exact disjoint boxes, with its parts :mod:`~ej_gym.coverage.box_rows`,
:mod:`~ej_gym.coverage.box_credits`, :mod:`~ej_gym.coverage.box_dust`,
:mod:`~ej_gym.coverage.box_deep` and kernels :mod:`~ej_gym.coverage.box_kernels`),
:mod:`~ej_gym.coverage.dyadic` (:class:`DyadicCoverage`, the dyadic partition),
:mod:`~ej_gym.coverage.estimate` (the Monte Carlo estimates), :mod:`~ej_gym.coverage.box_union`
(the deep count's proven lower bound), :mod:`~ej_gym.coverage.gap` (where the proof falls short
of the estimate), :mod:`~ej_gym.coverage.benchmark` (synthetic balls and timing cases), and the
start points: :mod:`~ej_gym.coverage.proposals` (the protocol and registry),
:mod:`~ej_gym.coverage.box_proposals`, :mod:`~ej_gym.coverage.cell_proposals`,
:mod:`~ej_gym.coverage.ball_proposals`.
"""

from ej_gym.certificates.sets import CONTAINMENT_MARGIN, QuadraticForms
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.benchmark import box_add_benchmark, coverage_add_benchmark, synthetic_ball
from ej_gym.coverage.boxes import BoxCoverage
from ej_gym.coverage.dyadic import DyadicCoverage
from ej_gym.coverage.estimate import CoverageEstimate, IncrementalEstimate, clopper_pearson
from ej_gym.coverage.proposals import (
    COVERAGE_METHODS,
    STRATEGIES,
    Proposal,
    StartPoints,
    StrategySettings,
    make_start_points,
    register_strategy,
)
from ej_gym.coverage.registry import (
    coverage_class,
    coverage_names,
    make_coverage,
    register_coverage,
)

__all__ = [
    "CONTAINMENT_MARGIN",
    "COVERAGE_METHODS",
    "STRATEGIES",
    "BoxCoverage",
    "Coverage",
    "CoverageEstimate",
    "DyadicCoverage",
    "IncrementalEstimate",
    "Proposal",
    "QuadraticForms",
    "StartPoints",
    "StrategySettings",
    "box_add_benchmark",
    "clopper_pearson",
    "coverage_add_benchmark",
    "coverage_class",
    "coverage_names",
    "make_coverage",
    "make_start_points",
    "register_coverage",
    "register_strategy",
    "synthetic_ball",
]
