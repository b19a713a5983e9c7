"""The :class:`Coverage` base: what every coverage of ``Init`` by certified balls shares (the Init
coordinates, the balls, membership, the Monte Carlo estimate, the farthest uncovered point), and
the hooks a representation implements (:meth:`Coverage.add`, :meth:`Coverage.certified_fraction`,
:meth:`Coverage.copy`, its uncovered regions and its report). The certified fraction is a proven
lower bound; the estimated fraction is a statistical estimate, and the two are never mixed
(``docs/theory.md#coverage``). The representations are registered by name
(:func:`~ej_gym.coverage.registry.make_coverage`): ``"boxes"``
(:class:`~ej_gym.coverage.boxes.BoxCoverage`) and ``"dyadic"``
(:class:`~ej_gym.coverage.dyadic.DyadicCoverage`).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.estimate import CoverageEstimate, clopper_pearson
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import Scenario

__all__ = ["Coverage"]


def _init_box(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    init = scenario.init
    if init.has_velocity:
        return (
            np.concatenate([init.q_low, init.dq_low]),
            np.concatenate([init.q_high, init.dq_high]),
        )
    return init.q_low.copy(), init.q_high.copy()


class Coverage(abc.ABC):
    """Coverage of a scenario's Init by certified balls: the abstract base of the representations
    (build one with :func:`~ej_gym.coverage.registry.make_coverage`).

    Init coordinates. A point of Init is ``z = q`` (N,) for a box of rest configurations, or
    ``z = (q, dq)`` (2N,) with a velocity box; its linear coordinates are ``xi = (z, 0)`` (flat
    layout ``[q, dq, ddq, dddq]``, see :meth:`Scenario.initial_state`). Every claim is about the
    states whose linear coordinates are exactly these. Dimensions with ``low == high`` are fixed;
    volumes are measured in the others.

    A representation subclasses this, calls ``super().__init__(scenario, design)`` first, sets
    :attr:`method` to the name it is registered under, and implements :meth:`add`,
    :meth:`certified_fraction`, :meth:`copy`, ``_uncovered_weighted()`` (the uncovered regions
    ``(lo, hi, weight)`` that :meth:`next_uncovered` probes) and ``_report_extra()`` (its own
    counts for :meth:`report`).

    Args:
        scenario: the task; its Init box defines the coordinates.
        design: the linear design the balls were certified under (default the scenario's).

    Attributes:
        scenario, design: as given.
        method: the name the representation is registered under.
        velocity: whether Init has a velocity box.
        dims: D, the number of Init coordinates (N, or 2N with velocities).
        low, high: (D,) the Init box in those coordinates (read-only).

    Raises:
        ValueError: ``scenario`` is not a Scenario, or ``design`` is for another number of links.
    """

    method: ClassVar[str] = ""

    def __init__(self, scenario: Scenario, design: LinearDesign | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(
                f"Coverage: scenario must be a Scenario, got {type(scenario).__name__}"
            )
        self.scenario = scenario
        self.design = scenario.design if design is None else design
        n = scenario.n_links
        if self.design.n_links != n:
            raise ValueError(f"Coverage: design has {self.design.n_links} links, scenario {n}")
        self.velocity = bool(scenario.init.has_velocity)
        self._m = 2 if self.velocity else 1  # Init components per link
        self.low, self.high = _init_box(scenario)
        for arr in (self.low, self.high):
            arr.setflags(write=False)
        self.dims = int(self.low.shape[0])
        self._width = self.high - self.low
        self._active = self._width > 0
        self._balls: list[CertifiedBall] = []
        # per ball: a box (Init coordinates) holding its set's Init slice (the pieces' exact
        # projections widened, and its certified box), or None when the slice is empty
        self._bboxes: list[tuple[np.ndarray, np.ndarray] | None] = []

    def _check_ball(self, ball: Any) -> None:
        if not isinstance(ball, CertifiedBall):
            raise TypeError(f"Coverage.add: expected a CertifiedBall, got {type(ball).__name__}")
        if ball.n_links != self.scenario.n_links:
            raise ValueError(
                f"Coverage.add: ball has {ball.n_links} links, scenario {self.scenario.n_links}"
            )

    # -- what a representation implements --------------------------------------------------------
    @abc.abstractmethod
    def add(self, ball: CertifiedBall, refine: bool = True) -> None:
        """Add a certified ball to the union.

        Args:
            ball: the certified ball.
            refine: whether the representation may refine itself around the ball (see the
                representation; the cell-driven strategy passes False).

        Raises:
            TypeError, ValueError: not a :class:`CertifiedBall`, or one of another number of links.
        """

    @abc.abstractmethod
    def certified_fraction(self) -> float:
        """The volume fraction of Init proven covered, in ``[0, 1]``: a lower bound."""

    @abc.abstractmethod
    def copy(self) -> Coverage:
        """An independent copy (balls shared: they are immutable)."""

    @abc.abstractmethod
    def _uncovered_weighted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Uncovered regions ``(lo, hi)`` (K, D) and their weights (K,) for
        :meth:`next_uncovered`'s probes."""

    @abc.abstractmethod
    def _report_extra(self) -> dict[str, Any]:
        """The representation's own counts, merged into :meth:`report`."""

    # -- basic views ------------------------------------------------------------------------------
    @property
    def balls(self) -> tuple[CertifiedBall, ...]:
        """The balls added so far, in order."""
        return tuple(self._balls)

    @property
    def bounding_boxes(self) -> tuple[tuple[np.ndarray, np.ndarray] | None, ...]:
        """Per ball, in order, ``(lo, hi)`` (D,) of a box holding the Init slice of its set
        (widened outward), or None when that slice is empty."""
        return tuple(self._bboxes)

    @property
    def center(self) -> np.ndarray:
        """Centre of the Init box, (D,)."""
        return 0.5 * (self.low + self.high)

    def to_xi(self, points: Any) -> np.ndarray:
        """Linear coordinates ``xi`` (..., 4N) of Init points ``q`` (..., N), or ``(q, dq)``
        (..., 2N) with a velocity box; ``xi`` (..., 4N) passes through.

        Raises:
            ValueError: another last axis, or ``(q, dq)`` points without a velocity box.
        """
        z = np.asarray(points, dtype=np.float64)
        n = self.scenario.n_links
        if z.ndim < 1 or z.shape[-1] not in {n, 2 * n, 4 * n}:
            raise ValueError(
                f"Coverage: points must have last axis N = {n} (q), 2N (q, dq) or 4N (xi), "
                f"got shape {z.shape}"
            )
        if z.shape[-1] == 4 * n:
            return z
        if z.shape[-1] == 2 * n and not self.velocity:
            raise ValueError("Coverage: (q, dq) points given but Init has no velocity box")
        pad = np.zeros((*z.shape[:-1], 4 * n - z.shape[-1]))
        return np.concatenate([z, pad], axis=-1)

    def initial_state(self, point: Any) -> np.ndarray:
        """The state ``x`` (4N,) for an Init point (``q`` or ``(q, dq)``), e.g. from
        :meth:`next_uncovered`."""
        z = np.asarray(point, dtype=np.float64)
        n = self.scenario.n_links
        if z.shape == (2 * n,):
            return self.scenario.initial_state(z[:n], z[n:])
        return self.scenario.initial_state(z)

    def contains(self, points: Any) -> np.ndarray:
        """Whether each point lies in some ball (membership by :meth:`CertifiedBall.contains_xi`,
        not the certified cells). ``points``: Init points ``q`` (..., N), ``(q, dq)`` (..., 2N), or
        linear coordinates ``xi`` (..., 4N). Returns a bool array of shape ``(...)``."""
        xi = self.to_xi(points)
        flat = xi.reshape(-1, xi.shape[-1])
        inside = np.zeros(flat.shape[0], dtype=bool)
        # on the Init slice a ball's bounding box (its exact projection, widened) rules points out
        on_slice = np.all(flat[:, self.dims :] == 0.0, axis=1)
        z = flat[:, : self.dims]
        for ball, box in zip(self._balls, self._bboxes, strict=True):
            todo = ~inside
            if box is not None:
                todo &= ~on_slice | np.all((z >= box[0]) & (z <= box[1]), axis=1)
            else:
                todo &= ~on_slice
            rows = np.flatnonzero(todo)
            if rows.size:
                inside[rows] = ball.contains_xi(flat[rows], self.design)
        return inside.reshape(xi.shape[:-1])

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        """``n`` uniform points of the Init box, (n, D)."""
        gen = np.random.default_rng(rng)
        return gen.uniform(self.low, self.high, size=(int(n), self.dims))

    def estimated_fraction(
        self, n_samples: int = 10_000, rng: Any = None, confidence: float = 0.95
    ) -> CoverageEstimate:
        """Monte Carlo estimate of the covered fraction of Init (membership of uniform samples)
        with a Clopper-Pearson interval. NOT a certified bound. ``rng``: a Generator or seed
        (``None``: seed 0, so reports are reproducible).

        Raises:
            ValueError: ``n_samples < 1``.
        """
        n = int(n_samples)
        if n < 1:
            raise ValueError("estimated_fraction: n_samples must be >= 1")
        pts = self.sample(n, 0 if rng is None else rng)
        k = int(self.contains(pts).sum())
        low, high = clopper_pearson(k, n, confidence)
        return CoverageEstimate(k / n, low, high, n, k, float(confidence))

    # -- where to demonstrate next ----------------------------------------------------------------
    def next_uncovered(self, rng: Any = None, n_candidates: int = 256) -> np.ndarray | None:
        """An Init point (``q``, or ``(q, dq)`` with a velocity box) in no ball, for the next
        demonstration; deterministic given ``rng`` (a Generator or seed).

        With no balls: the Init centre. Otherwise ``n_candidates`` probes, half uniform in Init and
        half uniform in the uncovered regions (uncertified cells, or uncovered boxes) chosen in
        proportion to their volume (so the large uncovered regions dominate); covered probes are
        dropped and the one farthest from every ball centre (smallest ``psi`` to a centre is
        largest) is returned. Returns ``None`` when every probe is covered (coverage is then close
        to complete: read :meth:`estimated_fraction`).
        """
        if not self._balls:
            return self.center.copy()
        gen = np.random.default_rng(rng)
        n_uni = max(1, n_candidates // 2)
        probes = [self.sample(n_uni, gen)]
        ulo, uhi, w = self._uncovered_weighted()
        if w.size and w.sum() > 0:
            pick = gen.choice(w.size, size=n_candidates - n_uni, p=w / w.sum())
            lo, hi = ulo[pick], uhi[pick]
            pts = lo + (hi - lo) * gen.random(lo.shape)
            probes.append(np.clip(pts, self.low, self.high))
        cand = np.concatenate(probes)
        cand = cand[~self.contains(cand)]
        if cand.shape[0] == 0:
            return None
        xi = self.to_xi(cand)
        centres = np.stack([ball.xi0 for ball in self._balls])
        dist = self.design.psi(xi[:, None, :], centres[None]).min(axis=1)
        return cand[int(np.argmax(dist))].copy()

    def __repr__(self) -> str:
        """A short summary: method, balls, certified fraction (no Monte Carlo: that costs)."""
        return (
            f"{type(self).__name__}(scenario={self.scenario.name!r}, method={self.method!r}, "
            f"balls={len(self.balls)}, certified={self.certified_fraction():.4f})"
        )

    def report(self, n_samples: int = 10_000, rng: Any = None) -> dict[str, Any]:
        """Plain-Python summary; certified and estimated quantities under separate names, and the
        representation's own counts (``method`` names it)."""
        est = self.estimated_fraction(n_samples, rng)
        return {
            "method": self.method,
            "certified_fraction": self.certified_fraction(),
            "estimated_fraction": est.fraction,
            "estimated_ci": [est.low, est.high],
            "estimated_confidence": est.confidence,
            "estimated_n_samples": est.n_samples,
            "n_balls": len(self._balls),
            "init_dims": self.dims,
            **self._report_extra(),
        }
