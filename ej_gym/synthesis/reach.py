"""What a synthesis run can reach: the part of Init that collides bounds the certified fraction.

A certified set of initial states holds only states whose rollout never collides, its start
included, so every certified state of Init has a collision-free configuration: the certified
fraction of Init is at most the collision-free fraction of Init (the velocity box, if any, does
not change it: a collision depends on the joint angles alone). :func:`init_collisions` estimates
that fraction from uniform samples of Init and bounds it from above with a one-sided
Clopper-Pearson interval, so a target above the bound is out of reach at the stated confidence.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ej_gym.task.scenario import Scenario

__all__ = ["REACH_CONFIDENCE", "REACH_SAMPLES", "InitCollisions", "init_collisions"]

REACH_SAMPLES = 4096
"""Uniform samples of Init that :func:`init_collisions` tests by default."""

REACH_CONFIDENCE = 0.999
"""The confidence of :attr:`InitCollisions.free_high` by default."""


@dataclasses.dataclass(frozen=True)
class InitCollisions:
    """How much of Init collides, from uniform samples.

    Attributes:
        n_samples: configurations of Init tested (uniform, seeded).
        n_colliding: of which collide.
        confidence: the confidence of :attr:`free_high`, in (0, 1).
        free_high: an upper confidence bound of the collision-free fraction of Init (one-sided
            Clopper-Pearson at ``confidence``), so of the certified fraction any run can reach.
    """

    n_samples: int
    n_colliding: int
    confidence: float
    free_high: float

    @property
    def free_fraction(self) -> float:
        """The estimated collision-free fraction of Init (not a bound)."""
        return 1.0 - self.n_colliding / self.n_samples

    def reachable(self, target: float) -> bool:
        """Whether a certified fraction of ``target`` is not ruled out (``target <=
        free_high``)."""
        return float(target) <= self.free_high

    def describe(self) -> str:
        """One line: the colliding share, and what it bounds when some of Init collides."""
        if self.n_colliding == 0:
            return f"none of {self.n_samples} uniform samples of Init collides"
        return (
            f"about {100.0 * (1.0 - self.free_fraction):.3g} % of Init collides "
            f"({self.n_colliding} of {self.n_samples} uniform samples): at most "
            f"{self.free_high:.4f} of Init can be certified ({100.0 * self.confidence:g} % "
            "confidence)"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (with the estimate ``free_fraction``)."""
        return {
            "n_samples": self.n_samples,
            "n_colliding": self.n_colliding,
            "free_fraction": self.free_fraction,
            "free_high": self.free_high,
            "confidence": self.confidence,
        }


def init_collisions(
    scenario: Scenario,
    n_samples: int = REACH_SAMPLES,
    seed: int = 0,
    confidence: float = REACH_CONFIDENCE,
) -> InitCollisions:
    """Sample Init uniformly (``scenario.init.sample``, seeded with ``seed``) and count the
    configurations that collide (``scenario.in_collision``).

    With ``k`` of ``n`` samples colliding, the collision-free fraction ``f`` is bounded above by
    the one-sided Clopper-Pearson bound ``B(confidence; n - k + 1, k)`` (the Beta quantile; 1
    when ``k = 0``): ``P(f > bound) <= 1 - confidence`` over the samples. Since every certified
    state of Init is collision-free (the module docstring), no run certifies more than ``f``.

    Raises:
        ValueError: ``n_samples`` not an integer >= 1, ``confidence`` not in (0, 1).
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) or n_samples < 1:
        raise ValueError(f"init_collisions: n_samples must be an integer >= 1, got {n_samples!r}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"init_collisions: confidence must be in (0, 1), got {confidence!r}")
    n = int(n_samples)
    if not scenario.obstacles:
        return InitCollisions(n, 0, float(confidence), 1.0)
    q = scenario.init.sample(np.random.default_rng([int(seed), 0x1A17]), n).q
    k = int(np.count_nonzero(scenario.in_collision(q)))
    if k == 0:
        high = 1.0
    else:
        from scipy.stats import beta

        high = float(beta.ppf(float(confidence), n - k + 1, k))
    return InitCollisions(n, k, float(confidence), min(1.0, high))
