"""The ``"balls"`` start points (:class:`BallStartPoints`): the uncovered point farthest from every
ball centre (:meth:`~ej_gym.coverage.base.Coverage.next_uncovered`), on any coverage, with the
coverage's own refinement. A policy only: no claim depends on where a demonstration starts.
"""

from __future__ import annotations

import time

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.proposals import Proposal, StrategySettings

__all__ = ["BallStartPoints"]


class BallStartPoints:
    """The ``"balls"`` strategy of a run, a :class:`~ej_gym.coverage.proposals.StartPoints`.

    Args:
        cov: the run's coverage (any representation).
        settings: reads ``rng``, the run's generator of probes (``np.random.default_rng`` of it:
            a Generator is used as it is, a seed starts one).

    Attributes:
        cov: as given.
        rng: the generator of probes.
    """

    refine_partition = True
    exhausted = "no_uncovered"

    def __init__(self, cov: Coverage, settings: StrategySettings) -> None:
        self.cov = cov
        self.rng = np.random.default_rng(settings.rng)

    def propose(self, size: int) -> Proposal:
        """Up to ``size`` points, each the farthest uncovered probe
        (:meth:`~ej_gym.coverage.base.Coverage.next_uncovered`); a point repeating an earlier one
        of the round (the Init centre while no ball exists) is replaced by a uniform point of
        Init; fewer when a probe finds no uncovered point. ``keys`` is empty."""
        points: list[np.ndarray] = []
        times: list[float] = []
        for _ in range(size):
            t0 = time.perf_counter()
            p = self.cov.next_uncovered(self.rng)
            if p is not None and any(np.array_equal(p, q) for q in points):
                p = self.cov.sample(1, self.rng)[0]  # e.g. the Init centre again while no ball
            times.append(time.perf_counter() - t0)
            if p is None:
                break
            points.append(p)
        return Proposal(points, times, [])

    def credit(self, proposal: Proposal, j: int) -> None:
        """Nothing before a ball is added."""

    def settle(self, proposal: Proposal, j: int, ball: CertifiedBall | None) -> None:
        """Nothing after: the coverage refines itself."""
