"""Where a synthesis run demonstrates from: the start-point strategies and what each does to
its coverage after a demonstration.

- ``"boxes"``: the uncovered boxes of the exact box coverage with the most uncredited volume
  (:meth:`~ej_gym.coverage.boxes.BoxCoverage.uncovered_ids`), each from a point for its
  :meth:`~ej_gym.coverage.boxes.BoxCoverage.start_region` moved towards Init's centre as far as
  the expected certified box still holds the region (:func:`flush_start`); a box still
  uncovered whole after its demonstration is split in two, a deep-counted one proposed again
  once it is counted again (:func:`after_box`).
- ``"cells"``: the centres of the largest uncertified cells of the dyadic partition
  (:func:`next_cells`); a cell its ball does not contain is split to the ball's size, a failed
  one halved (:func:`refine_cell`).
- ``"balls"``: the uncovered point farthest from every ball centre
  (:meth:`~ej_gym.coverage.base.Coverage.next_uncovered`), with the coverage's own refinement.

:class:`StartPoints` holds a run's strategy state and is what the loop calls.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, NamedTuple, cast

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage

if TYPE_CHECKING:
    from ej_gym.coverage.base import DyadicCoverage
    from ej_gym.coverage.boxes import BoxCoverage

__all__ = [
    "CELL_ORDERS",
    "COVERAGE_METHODS",
    "DEEP_PROGRESS",
    "FLUSH",
    "RECENT_BALLS",
    "STRATEGIES",
    "Proposal",
    "StartPoints",
    "after_box",
    "flush_start",
    "inscribed_halfwidths",
    "next_cells",
    "refine_cell",
]

STRATEGIES: tuple[str, ...] = ("boxes", "cells", "balls")
"""The start-point strategies of :func:`~ej_gym.synthesis.synthesize`; the first is the
default."""

COVERAGE_METHODS: dict[str, str] = {"boxes": "boxes", "cells": "dyadic", "balls": "boxes"}
"""The :class:`~ej_gym.coverage.base.Coverage` method each strategy works on (``"balls"`` works on
either; this is the one it gets by default)."""

FLUSH = 0.85
"""The default share of the recent certified boxes' half-widths that a ``"boxes"`` start point
is moved by (:func:`flush_start`)."""

RECENT_BALLS = 64

DEEP_PROGRESS = 0.01
"""The share of a deep-counted box's unproven volume that a demonstration from it must prove
covered (by the next count) for the box not to count a failed generation (:func:`after_box`)."""
"""How many of the latest balls' boxes :func:`flush_start` takes the median of."""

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


def after_box(
    cov: BoxCoverage,
    box_id: int,
    max_failed: int,
    deep_left: dict[int, float] | None = None,
    succeeded: bool = False,
) -> None:
    """After the demonstration from uncovered box ``box_id`` is added (in index order within the
    round): when that box is still uncovered whole (its demonstration failed, or its ball
    certified none of it), split it in two
    (:meth:`~ej_gym.coverage.boxes.BoxCoverage.split_box`, an exact split) with one more failed
    generation; after ``max_failed`` generations, or when it cannot be split, give it up (tag
    -1: left uncovered, never proposed again; the pieces a later ball cuts from it stay given
    up). A box another ball of the round cut is left to its pieces.

    A deep-counted box (never split) with ``deep_left`` given (box id: its volume not proven
    covered when it was last demonstrated from) is instead proposed again once it is counted
    again (:meth:`~ej_gym.coverage.boxes.BoxCoverage.await_recount`), from that count's largest
    uncovered part; a failed demonstration (``succeeded`` False) or one after which its unproven
    volume fell by less than :data:`DEEP_PROGRESS` of it since the previous one counts a failed
    generation."""
    if not cov.has_box(box_id):
        return
    if deep_left is not None and cov.is_deep_counted(box_id):
        left = cov.unproven_volume(box_id)
        last = deep_left.get(box_id)
        stalled = not succeeded or (last is not None and left > (1.0 - DEEP_PROGRESS) * last)
        generation = max(cov.box_tag(box_id), 0) + int(stalled)
        if generation >= max_failed or left <= 0.0:
            cov.set_box_tag(box_id, -1)
            deep_left.pop(box_id, None)
            return
        cov.set_box_tag(box_id, generation)
        deep_left[box_id] = left
        cov.await_recount(box_id)
        return
    generation = cov.box_tag(box_id) + 1
    if generation >= max_failed:
        cov.set_box_tag(box_id, -1)
        return
    halves = cov.split_box(box_id)
    if not halves:
        cov.set_box_tag(box_id, -1)
        return
    for h in halves:
        cov.set_box_tag(h, generation)


def flush_start(
    lo: np.ndarray,
    hi: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    half: np.ndarray,
    share: float,
) -> np.ndarray:
    """A start point for the region ``[lo, hi]`` of Init ``[low, high]`` (D,) whose certified
    box is expected to have half-widths about ``half`` (D,, the same units): in each dimension
    where the region fits in ``2 share half``, the point of ``[hi - share half, lo + share half]``
    (every point whose box of half-widths ``share half`` holds the region's interval) nearest to
    Init's centre, else the region's centre. A region at a face of Init is then demonstrated
    from ``share half`` inside it rather than from the face, so its certified box reaches into
    Init instead of half out of it (a policy, not part of a claim)."""
    centre = 0.5 * (lo + hi)
    reach = share * np.asarray(half, dtype=np.float64)
    a, b = hi - reach, lo + reach
    fits = (a <= b) & (high > low)
    mid = 0.5 * (low + high)
    return np.where(fits, np.clip(mid, a, b), centre)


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


class Proposal(NamedTuple):
    """One round's start points.

    Attributes:
        points: the Init points to demonstrate from, in index order.
        times: s spent proposing each (one more than ``points`` when the last probe found no
            uncovered point).
        keys: ``"boxes"``: the box id of each point; ``"cells"``: its cell row; ``"balls"``:
            empty.
    """

    points: list[np.ndarray]
    times: list[float]
    keys: list[int]


class StartPoints:
    """A run's start-point strategy: proposes each round's points from the coverage and updates
    the coverage (and its own state) after each demonstration of the round, in index order.

    Args:
        cov: the run's coverage (of the strategy's method, :data:`COVERAGE_METHODS`).
        strategy: one of :data:`STRATEGIES`.
        cell_order: one of :data:`CELL_ORDERS` (``"cells"`` only).
        max_splits: ``"cells"``: most halvings of one split.
        max_failed_splits: ``"boxes"`` and ``"cells"``: failed generations before a region is
            given up.
        rng: ``"balls"``: the run's generator of probes.
        flush: ``"boxes"``: move each start point, dimension by dimension, towards Init's
            centre as far as a certified box ``flush`` times as wide as the recent ones still
            holds the proposed region (:func:`flush_start`); 0: the region's centre.
    """

    def __init__(
        self,
        cov: Coverage,
        strategy: str,
        cell_order: str,
        max_splits: int,
        max_failed_splits: int,
        rng: np.random.Generator,
        flush: float = FLUSH,
    ) -> None:
        if not (isinstance(flush, float | int) and not isinstance(flush, bool) and 0 <= flush <= 1):
            raise ValueError(f"StartPoints: flush must be in [0, 1], got {flush!r}")
        self.flush = float(flush)
        self.recent: list[np.ndarray] = []  # the latest balls' box half-widths over Init's widths
        self.deep_left: dict[int, float] = {}  # deep-counted box: unproven at its last demo
        self.cov = cov
        self.strategy = strategy
        self.cell_order = cell_order
        self.max_splits = max_splits
        self.max_failed_splits = max_failed_splits
        self.rng = rng
        self.given_up: set[int] = set()  # cells: rows left uncovered after failed splits
        self.fitted: set[int] = set()  # cells: rows split to their parent ball's size
        self.failed_generations: dict[int, int] = {}  # cells: row -> failures in a row

    @property
    def refine_partition(self) -> bool:
        """Whether the coverage refines its own partition as balls are added (not for
        ``"cells"``, which splits its cells itself)."""
        return self.strategy != "cells"

    @property
    def exhausted(self) -> str:
        """The stop reason when a round finds no start point."""
        return {"boxes": "boxes_exhausted", "cells": "cells_exhausted"}.get(
            self.strategy, "no_uncovered"
        )

    def propose(self, size: int) -> Proposal:
        """Up to ``size`` start points from the coverage as it is at the round's start."""
        cov = self.cov
        points: list[np.ndarray] = []
        times: list[float] = []
        keys: list[int] = []
        if self.strategy == "boxes":
            boxes = cast("BoxCoverage", cov)
            t0 = time.perf_counter()
            keys = [int(i) for i in boxes.uncovered_ids(size, skip_negative_tags=True)]
            half = np.median(self.recent, axis=0) if self.recent and self.flush > 0 else None
            for bid in keys:
                lo, hi = boxes.start_region(bid)
                if half is None:
                    points.append(0.5 * (lo + hi))
                else:
                    w = boxes.high - boxes.low
                    points.append(flush_start(lo, hi, boxes.low, boxes.high, half * w, self.flush))
            share = (time.perf_counter() - t0) / max(1, len(keys))
            return Proposal(points, [share] * len(keys), keys)
        if self.strategy == "cells":
            cells = cast("DyadicCoverage", cov)
            t0 = time.perf_counter()
            fitted = self.fitted if self.cell_order == "fitted" else set()
            keys = next_cells(cells, size, self.given_up, fitted)
            for r in keys:
                lo, hi = cells.cell_bounds(r)
                points.append(0.5 * (lo + hi))
            share = (time.perf_counter() - t0) / max(1, len(keys))
            return Proposal(points, [share] * len(keys), keys)
        for _ in range(size):
            t0 = time.perf_counter()
            p = cov.next_uncovered(self.rng)
            if p is not None and any(np.array_equal(p, q) for q in points):
                p = cov.sample(1, self.rng)[0]  # e.g. the Init centre again while no ball exists
            times.append(time.perf_counter() - t0)
            if p is None:
                break
            points.append(p)
        return Proposal(points, times, keys)

    def credit(self, proposal: Proposal, j: int) -> None:
        """Before point ``j``'s ball is added to the coverage: ``"boxes"``: a success resets its
        box's generation."""
        if self.strategy == "boxes":
            boxes = cast("BoxCoverage", self.cov)
            key = proposal.keys[j]
            if boxes.has_box(key) and not boxes.is_deep_counted(key):
                boxes.set_box_tag(key, 0)  # a deep-counted box's generation: after_box

    def settle(self, proposal: Proposal, j: int, ball: CertifiedBall | None) -> None:
        """After point ``j``'s demonstration (its ball added, or None when it failed): split or
        give up its box (``"boxes"``, :func:`after_box`) or its cell (``"cells"``,
        :func:`refine_cell`)."""
        if self.strategy == "boxes":
            boxes = cast("BoxCoverage", self.cov)
            if ball is not None and ball.box is not None and ball.box.shape[0] == boxes.dims:
                w = boxes.high - boxes.low
                self.recent.append(np.where(w > 0, ball.box / np.where(w > 0, w, 1.0), 0.0))
                del self.recent[:-RECENT_BALLS]
            after_box(
                boxes, proposal.keys[j], self.max_failed_splits, self.deep_left, ball is not None
            )
        elif self.strategy == "cells":
            refine_cell(
                cast("DyadicCoverage", self.cov), proposal.keys[j], ball, self.max_splits,
                self.max_failed_splits, self.failed_generations, self.given_up, self.fitted,
            )  # fmt: skip
