"""The ``"cells"`` start points (:class:`CellStartPoints`): what the cell strategy proposes to
demonstrate next on a :class:`~ej_gym.coverage.dyadic.DyadicCoverage`, which it splits itself.

Each round takes the centres of the largest uncertified cells (:func:`next_cells`); a ball is
added without refining the partition, and a cell its ball does not contain is split to the
ball's size, a failed one halved (:func:`refine_cell`, sized by :func:`inscribed_halfwidths`).
The children are dyadic cells like every other, so the certified fraction stays the exact dyadic
sum (``docs/theory.md#dyadic-partition``); where a demonstration starts is a policy only.
"""

from __future__ import annotations

import time

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.dyadic import DyadicCoverage
from ej_gym.coverage.proposals import Proposal, StrategySettings

__all__ = ["CELL_ORDERS", "CellStartPoints", "inscribed_halfwidths", "next_cells", "refine_cell"]

CELL_ORDERS: tuple[str, ...] = ("largest", "fitted")
"""The cell orders of the ``"cells"`` strategy of :func:`~ej_gym.synthesis.synthesize`."""


def inscribed_halfwidths(cov: Coverage, ball: CertifiedBall) -> np.ndarray:
    """Half-widths (D,) of a box about the ball's centre that (nearly) fits in it, in Init
    coordinates: the per-link piece's ``deltas_i / sqrt(m H_ii)`` (``m`` the Init components per
    link, ``H`` the leading block of ``P_i``) or the single ball's ``delta / sqrt(D H_ii)``,
    whichever is larger in volume. A sizing heuristic for splitting cells only: containment is
    always decided by the exact corner test."""
    m = 2 if cov.velocity else 1
    p = cov.design.P
    diag = np.concatenate([p[:, c, c] for c in range(m)])  # (D,), link-block layout j * N + i
    single = ball.delta / np.sqrt(cov.dims * diag) if ball.delta > 0 else np.zeros(cov.dims)
    if ball.deltas is None:
        return single
    links = np.tile(np.asarray(ball.deltas, dtype=np.float64), m) / np.sqrt(m * diag)
    if np.sum(np.log(np.maximum(links, 1e-300))) >= np.sum(np.log(np.maximum(single, 1e-300))):
        return links
    return single


def refine_cell(
    cov: DyadicCoverage,
    row: int,
    ball: CertifiedBall | None,
    max_splits: int,
    max_failed: int,
    failed: dict[int, int],
    given_up: set[int],
    fitted: set[int],
) -> None:
    """After the demonstration from cell ``row``'s centre: nothing when the cell is certified;
    else split it, to the size of its ball (``ceil(log2(half-width / inscribed half-width))``
    halvings per dimension, at most ``max_splits`` in all, the largest counts reduced first), or
    halve its longest normalised side when the demonstration failed (given up after
    ``max_failed`` failed generations in a row, or when it cannot be split any more).

    Args:
        cov: the dyadic coverage, ``ball`` already added to it.
        row: the cell demonstrated from.
        ball: its ball, None when the demonstration failed.
        max_splits: most halvings of one split.
        max_failed: failed generations in a row before a region is given up.
        failed: row -> failed generations in a row (updated).
        given_up: the rows given up (updated).
        fitted: the rows split to their parent ball's size (updated).
    """
    fitted.discard(row)
    if cov.cell_ball(row) >= 0:
        failed.pop(row, None)
        return
    lo, hi = cov.cell_bounds(row)
    half = 0.5 * (hi - lo)
    active = half > 0
    generation = failed.pop(row, 0)
    h = np.zeros(cov.dims, dtype=np.int64)
    if ball is None:
        generation += 1
        if generation >= max_failed:
            given_up.add(row)
            return
        norm = np.where(active, half / np.maximum(cov.high - cov.low, 1e-300), -np.inf)
        h[int(np.argmax(norm))] = 1
    else:
        generation = 0
        fit = inscribed_halfwidths(cov, ball)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(active, half / np.maximum(fit, 1e-300), 0.0)
        h = np.where(ratio > 1.0, np.ceil(np.log2(np.maximum(ratio, 1.0))), 0).astype(np.int64)
        h = np.minimum(h, 40)
        fits = h.sum() <= max_splits  # the children are the ball's size: expected to fit
        while h.sum() > max_splits:
            h[int(np.argmax(h))] -= 1
        if h.sum() == 0:  # the box fits by the heuristic but not by the exact test
            h[int(np.argmax(ratio))] = 1
    try:
        rows = cov.split_cell(row, h)
    except ValueError:  # no room left in the partition
        given_up.add(row)
        return
    if rows.size == 1:  # at the depth limit
        given_up.add(row)
        return
    if generation:
        for r in rows:
            if cov.cell_ball(int(r)) < 0:
                failed[int(r)] = generation
    elif ball is not None and fits:
        fitted.update(int(r) for r in rows if cov.cell_ball(int(r)) < 0)


def next_cells(cov: DyadicCoverage, k: int, given_up: set[int], fitted: set[int]) -> list[int]:
    """The next ``k`` cells to demonstrate from: first the cells split to their parent ball's
    size (expected to be certified by their own ball: finishing them turns estimated coverage
    into certified coverage), then the largest uncertified cells; ties by depth, then row."""
    rows = cov.uncovered_cells(None, exclude=given_up)
    if not fitted:
        return [int(r) for r in rows[:k]]
    first = np.fromiter((int(r) in fitted for r in rows), dtype=bool, count=rows.size)
    order = np.argsort(~first, kind="stable")  # stable: largest first within each group
    return [int(r) for r in rows[order[:k]]]


class CellStartPoints:
    """The ``"cells"`` strategy of a run (see the module docstring), a
    :class:`~ej_gym.coverage.proposals.StartPoints`.

    Args:
        cov: the run's :class:`~ej_gym.coverage.dyadic.DyadicCoverage`.
        settings: reads ``cell_order`` (one of :data:`CELL_ORDERS`), ``max_splits`` and
            ``max_failed_splits`` (:func:`refine_cell`).

    Attributes:
        cov, cell_order, max_splits, max_failed_splits: as given.
        given_up: the rows left uncovered after failed splits.
        fitted: the rows split to their parent ball's size.
        failed_generations: row -> failed generations in a row.

    Raises:
        TypeError: ``cov`` is not a :class:`~ej_gym.coverage.dyadic.DyadicCoverage`.
    """

    refine_partition = False  # the strategy splits its cells itself
    exhausted = "cells_exhausted"

    def __init__(self, cov: Coverage, settings: StrategySettings) -> None:
        if not isinstance(cov, DyadicCoverage):
            raise TypeError(f"CellStartPoints: needs a DyadicCoverage, got {type(cov).__name__}")
        self.cov = cov
        self.cell_order = settings.cell_order
        self.max_splits = settings.max_splits
        self.max_failed_splits = settings.max_failed_splits
        self.given_up: set[int] = set()
        self.fitted: set[int] = set()
        self.failed_generations: dict[int, int] = {}

    def propose(self, size: int) -> Proposal:
        """The centres of the next ``size`` cells (:func:`next_cells`; the fitted ones first
        with ``cell_order="fitted"``); ``keys`` are the cell rows."""
        cells = self.cov
        t0 = time.perf_counter()
        fitted = self.fitted if self.cell_order == "fitted" else set()
        keys = next_cells(cells, size, self.given_up, fitted)
        points: list[np.ndarray] = []
        for r in keys:
            lo, hi = cells.cell_bounds(r)
            points.append(0.5 * (lo + hi))
        share = (time.perf_counter() - t0) / max(1, len(keys))
        return Proposal(points, [share] * len(keys), keys)

    def credit(self, proposal: Proposal, j: int) -> None:
        """Nothing before a ball is added."""

    def settle(self, proposal: Proposal, j: int, ball: CertifiedBall | None) -> None:
        """Split or give up the cell (:func:`refine_cell`)."""
        refine_cell(
            self.cov, proposal.keys[j], ball, self.max_splits, self.max_failed_splits,
            self.failed_generations, self.given_up, self.fitted,
        )  # fmt: skip
