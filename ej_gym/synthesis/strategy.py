"""How a synthesis run picks its start-point strategy and its coverage: by the strategy's name in
the registry of :mod:`ej_gym.coverage.proposals` (``"boxes"``, ``"cells"``, ``"balls"`` and any
registered since). What each strategy proposes to demonstrate next lives with its coverage
(:mod:`~ej_gym.coverage.box_proposals`, :mod:`~ej_gym.coverage.cell_proposals`,
:mod:`~ej_gym.coverage.ball_proposals`).
"""

from __future__ import annotations

import numpy as np

from ej_gym.coverage.base import Coverage
from ej_gym.coverage.cell_proposals import CELL_ORDERS, inscribed_halfwidths
from ej_gym.coverage.proposals import (
    COVERAGE_METHODS,
    FLUSH,
    STRATEGIES,
    Proposal,
    StartPoints,
    StrategySettings,
    make_start_points,
    strategy_entry,
)
from ej_gym.coverage.registry import make_coverage
from ej_gym.task.scenario import Scenario

__all__ = [
    "CELL_ORDERS",
    "COVERAGE_METHODS",
    "FLUSH",
    "STRATEGIES",
    "Proposal",
    "StartPoints",
    "coverage_for",
    "inscribed_halfwidths",
    "start_points",
]


def coverage_for(strategy: str, scenario: Scenario, coverage: Coverage | None) -> Coverage:
    """The coverage a run of ``strategy`` on ``scenario`` fills: a new one of the strategy's
    default representation (:data:`COVERAGE_METHODS`), or ``coverage`` checked.

    Raises:
        ValueError: an unknown strategy, or a ``coverage`` that is not an empty
            :class:`~ej_gym.coverage.base.Coverage` of ``scenario`` and its design, of a method
            the strategy works on (the message says which).
    """
    entry = strategy_entry(strategy)
    if coverage is None:
        return make_coverage(entry.coverage, scenario)
    if not isinstance(coverage, Coverage) or coverage.balls:
        raise ValueError("synthesize: coverage must be an empty Coverage")
    if not entry.takes(coverage.method):
        raise ValueError(
            f"synthesize: strategy {strategy!r} needs a Coverage with method="
            f"{entry.coverage!r}, got method={coverage.method!r}"
        )
    if coverage.scenario.fingerprint() != scenario.fingerprint():
        raise ValueError("synthesize: coverage is for another scenario")
    if coverage.design.fingerprint() != scenario.design.fingerprint():
        raise ValueError("synthesize: coverage is for another design than the scenario's")
    return coverage


def start_points(
    strategy: str,
    coverage: Coverage,
    *,
    cell_order: str,
    max_splits: int,
    max_failed_splits: int,
    flush: float,
    seed: int,
) -> StartPoints:
    """The run's start-point strategy on ``coverage``, from its settings (those of
    :class:`~ej_gym.synthesis.SynthesisConfig` of the same names; ``"balls"`` draws its probes
    from ``np.random.default_rng(seed)``).

    Raises:
        ValueError: an unknown strategy, a coverage it does not work on, or ``flush`` outside
            ``[0, 1]``.
    """
    settings = StrategySettings(
        cell_order=cell_order, max_splits=max_splits, max_failed_splits=max_failed_splits,
        flush=flush, rng=np.random.default_rng(seed),
    )  # fmt: skip
    return make_start_points(strategy, coverage, settings)
