"""The ``"boxes"`` start points (:class:`BoxStartPoints`): what the box strategy proposes to
demonstrate next on a :class:`~ej_gym.coverage.boxes.BoxCoverage`, and what it does to the
coverage after a demonstration.

Each round takes the uncovered boxes with the most uncredited volume
(:meth:`~ej_gym.coverage.boxes.BoxCoverage.uncovered_ids`), each from a point for its
:meth:`~ej_gym.coverage.boxes.BoxCoverage.start_region` moved towards Init's centre as far as
the expected certified box still holds the region (:func:`flush_start`); a box still uncovered
whole after its demonstration is split in two, a deep-counted one proposed again once it is
counted again (:func:`after_box`). A policy only: no claim depends on where a demonstration
starts (``docs/theory.md#where-to-demonstrate-next``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.boxes import BoxCoverage
from ej_gym.coverage.proposals import FLUSH, Proposal, StrategySettings

__all__ = [
    "DEEP_PROGRESS",
    "FLUSH",
    "RECENT_BALLS",
    "BoxStartPoints",
    "after_box",
    "flush_start",
]

RECENT_BALLS = 64
"""How many of the latest balls' boxes :func:`flush_start` takes the median of."""

DEEP_PROGRESS = 0.01
"""The share of a deep-counted box's unproven volume that a demonstration from it must prove
covered (by the next count) for the box not to count a failed generation (:func:`after_box`)."""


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


class BoxStartPoints:
    """The ``"boxes"`` strategy of a run (see the module docstring), a
    :class:`~ej_gym.coverage.proposals.StartPoints`.

    Args:
        cov: the run's :class:`~ej_gym.coverage.boxes.BoxCoverage`.
        settings: reads ``max_failed_splits`` (failed generations before a box is given up) and
            ``flush`` (move each start point, dimension by dimension, towards Init's centre as
            far as a certified box ``flush`` times as wide as the recent ones still holds the
            proposed region, :func:`flush_start`; 0: the region's centre).

    Attributes:
        cov, flush, max_failed_splits: as given.
        recent: the latest balls' box half-widths over Init's widths (at most
            :data:`RECENT_BALLS`).
        deep_left: deep-counted box id: its volume not proven covered at its last demonstration.

    Raises:
        TypeError: ``cov`` is not a :class:`~ej_gym.coverage.boxes.BoxCoverage`.
    """

    refine_partition = True
    exhausted = "boxes_exhausted"

    def __init__(self, cov: Coverage, settings: StrategySettings) -> None:
        if not isinstance(cov, BoxCoverage):
            raise TypeError(f"BoxStartPoints: needs a BoxCoverage, got {type(cov).__name__}")
        self.cov = cov
        self.flush = float(settings.flush)
        self.max_failed_splits = settings.max_failed_splits
        self.recent: list[np.ndarray] = []
        self.deep_left: dict[int, float] = {}

    def propose(self, size: int) -> Proposal:
        """The ``size`` uncovered boxes with the most uncredited volume that are not given up,
        each from its flushed start point (:func:`flush_start`), or its start region's centre
        while no ball with a box exists; ``keys`` are the box ids."""
        t0 = time.perf_counter()
        keys = [int(i) for i in self.cov.uncovered_ids(size, skip_negative_tags=True)]
        return self._proposal(keys, t0)

    def propose_ahead(self, size: int, in_flight: Sequence[Proposal]) -> Proposal | None:
        """As :meth:`propose`, leaving out the boxes the proposals ``in_flight`` (their
        demonstrations not yet added) were made for; None when fewer than ``size`` boxes are
        left (see :func:`~ej_gym.coverage.proposals.propose_ahead`)."""
        t0 = time.perf_counter()
        busy = {int(k) for p in in_flight for k in p.keys}
        ids = self.cov.uncovered_ids(size + len(busy), skip_negative_tags=True)
        keys = [int(i) for i in ids if int(i) not in busy][:size]
        if len(keys) < size:
            return None
        return self._proposal(keys, t0)

    def _proposal(self, keys: list[int], t0: float) -> Proposal:
        boxes = self.cov
        half = np.median(self.recent, axis=0) if self.recent and self.flush > 0 else None
        points: list[np.ndarray] = []
        for bid in keys:
            lo, hi = boxes.start_region(bid)
            if half is None:
                points.append(0.5 * (lo + hi))
            else:
                w = boxes.high - boxes.low
                points.append(flush_start(lo, hi, boxes.low, boxes.high, half * w, self.flush))
        share = (time.perf_counter() - t0) / max(1, len(keys))
        return Proposal(points, [share] * len(keys), keys)

    def credit(self, proposal: Proposal, j: int) -> None:
        """A success resets its box's generation (a deep-counted box's is :func:`after_box`'s)."""
        boxes = self.cov
        key = proposal.keys[j]
        if boxes.has_box(key) and not boxes.is_deep_counted(key):
            boxes.set_box_tag(key, 0)

    def settle(self, proposal: Proposal, j: int, ball: CertifiedBall | None) -> None:
        """Keep the ball's box size for :func:`flush_start`, then split or give up its box
        (:func:`after_box`)."""
        boxes = self.cov
        if ball is not None and ball.box is not None and ball.box.shape[0] == boxes.dims:
            w = boxes.high - boxes.low
            self.recent.append(np.where(w > 0, ball.box / np.where(w > 0, w, 1.0), 0.0))
            del self.recent[:-RECENT_BALLS]
        after_box(boxes, proposal.keys[j], self.max_failed_splits, self.deep_left, ball is not None)
