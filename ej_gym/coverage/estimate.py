"""The Monte Carlo estimate of the covered fraction of Init (never a certified bound): its value
type, the exact binomial interval, and an estimate kept up to date as balls are added."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.model.linear import LinearDesign

__all__ = ["CoverageEstimate", "IncrementalEstimate", "SampledCoverage", "clopper_pearson"]


class CoverageEstimate(NamedTuple):
    """A Monte Carlo estimate of the covered fraction of Init (NOT a certified bound).

    Attributes:
        fraction: covered samples / samples.
        low, high: Clopper-Pearson (exact binomial) confidence interval at ``confidence``.
        n_samples: number of uniform samples of Init.
        n_covered: how many of them lie in some ball.
        confidence: the interval's confidence level (0.95 by default).
    """

    fraction: float
    low: float
    high: float
    n_samples: int
    n_covered: int
    confidence: float


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) binomial confidence interval for ``k`` successes in ``n`` trials.

    Raises:
        ValueError: not ``0 <= k <= n`` with ``n > 0``, or ``confidence`` outside ``(0, 1)``.
    """
    from scipy.special import betaincinv  # beta.ppf's own routine, without scipy.stats' import

    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: need 0 <= k <= n, n > 0 (k={k}, n={n})")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"clopper_pearson: confidence must be in (0, 1), got {confidence}")
    a = 1.0 - confidence
    low = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    high = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    return low, high


class SampledCoverage(Protocol):
    """What :class:`IncrementalEstimate` reads of a coverage (every
    :class:`~ej_gym.coverage.base.Coverage` has it)."""

    design: LinearDesign

    @property
    def balls(self) -> tuple[CertifiedBall, ...]:
        """The balls added so far, in order."""
        ...

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        """``n`` uniform points of the Init box, (n, D)."""
        ...

    def to_xi(self, points: Any) -> np.ndarray:
        """Linear coordinates (..., 4N) of Init points."""
        ...


class IncrementalEstimate:
    """:meth:`~ej_gym.coverage.base.Coverage.estimated_fraction` kept up to date as balls are
    added: the same uniform samples (``rng``: a Generator or seed; None: seed 0, as
    ``estimated_fraction``), each marked covered once some ball contains it, and :meth:`update`
    tests only the balls added to the coverage since the last call (the points already covered
    stay covered), so an update costs ``O(new balls x uncovered samples)`` instead of
    ``O(all balls x samples)``. After :meth:`update` the estimate equals
    ``coverage.estimated_fraction(n_samples, rng)``.

    Args:
        coverage: the coverage followed (any :class:`~ej_gym.coverage.base.Coverage`).
        n_samples: uniform samples of Init (>= 1).
        rng: a Generator or seed of the samples (None: seed 0).

    Attributes:
        coverage: the coverage followed.
        points: (n, D) the samples; ``covered``: (n,) which lie in some ball.
        estimate: the :class:`CoverageEstimate` as of the last :meth:`update`.

    Raises:
        ValueError: ``n_samples < 1``.
    """

    def __init__(self, coverage: SampledCoverage, n_samples: int = 10_000, rng: Any = None) -> None:
        n = int(n_samples)
        if n < 1:
            raise ValueError("IncrementalEstimate: n_samples must be >= 1")
        self.coverage = coverage
        self.points = coverage.sample(n, 0 if rng is None else rng)
        self._xi = coverage.to_xi(self.points)
        self.covered = np.zeros(n, dtype=bool)
        self._seen = 0
        self.estimate = self.update()

    def update(self) -> CoverageEstimate:
        """Test the balls added since the last call; returns (and keeps) the estimate."""
        balls = self.coverage.balls
        for ball in balls[self._seen :]:
            rows = np.flatnonzero(~self.covered)
            if rows.size:
                self.covered[rows] = ball.contains_xi(self._xi[rows], self.coverage.design)
        self._seen = len(balls)
        n, k = self.covered.shape[0], int(self.covered.sum())
        low, high = clopper_pearson(k, n)
        self.estimate = CoverageEstimate(k / n, low, high, n, k, 0.95)
        return self.estimate
