"""The settings of the box coverage (:class:`~ej_gym.coverage.boxes.BoxCoverage`), one frozen
dataclass: each setting with its default and its check, made on construction (``ValueError``
naming the field). A default of None is resolved by the coverage from the number of non-fixed
Init dimensions (or the machine's CPUs), as each field says. ``BoxCoverage`` takes ``options=``
and any field by keyword (a keyword overrides the options).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["BoxCoverageOptions"]


def _number(value: Any) -> bool:
    """A real number and not a boolean."""
    return isinstance(value, float | int) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class BoxCoverageOptions:
    """The settings of :class:`~ej_gym.coverage.boxes.BoxCoverage`.

    Attributes:
        max_boxes: most uncovered boxes (>= 1; default (None): ``10^6``, or as many as fit in
            256 MiB: about ``16 D (S + 1) + 13 S + 28`` bytes per box, ``S = max_credits``).
        max_pieces: most certified pieces (and dust boxes) recorded for tests and plots (>= 0);
            beyond it they are no longer recorded (the fraction is unaffected;
            ``report()["pieces_complete"]`` and ``["dust_complete"]`` say so).
        single_cross: also subtract the single ball's boxes elongated along one link each (more
            of the ball, at the cost of more fragmentation); default (None): when Init has at
            most 6 non-fixed dimensions.
        min_gain: leave an uncovered box whole, with the intersection as its credit, when a
            subtraction would cut it into more boxes for less than this fraction of its volume
            (in ``[0, 1)``; default (None): 0 up to 6 non-fixed Init dimensions, 0.5 up to 12,
            else 0.1). Sound either way (``docs/theory.md#skipped-cuts-and-credits``); it keeps
            the boxes from splintering into slabs in many dimensions, where a cut costs up to
            ``2 D - 1`` new boxes.
        max_credits: most credits per uncovered box (>= 1), counted by the Bonferroni bound of
            their union.
        dust: a new piece of a cut whose volume fraction bound is below this is left uncovered
            for good, counted in the coverage's ``dust_volume`` (``docs/theory.md#dust``; in
            ``[0, 1)``; default (None): 0 up to 12 non-fixed Init dimensions, else ``1e-8``).
        deep_boxes: most deep-counted boxes (``docs/theory.md#deep-counts``; >= 0, 0: none;
            default (None): 0 up to 12 non-fixed Init dimensions, else 65536).
        deep_nodes: nodes cut per deep count (>= 1).
        deep_per_add: deep counts after each ball (>= 0).
        deep_new_share: the share of each round of deep counts, after the boxes that await
            a recount, that goes to boxes not yet deep-counted, the rest to recounts (in
            ``[0, 1]``; either kind takes what the other leaves).
        deep_work_per_add: the work the deep counts after each ball may spend, in box tests
            (> 0; ``math.inf``: no budget).
        deep_growth: the most factor by which the deep counts after a ball (and their budget)
            grow as the share of Init not proven covered shrinks (finite, >= 1; 1: always
            ``deep_per_add``).
        deep_threads: threads that make the deep counts (>= 1; default (None): 2, or 1 on a
            machine with one CPU). The counts and their results are the same for any number.

    Raises:
        ValueError: a setting out of its range (the message names it).
    """

    max_boxes: int | None = None
    max_pieces: int = 200_000
    single_cross: bool | None = None
    min_gain: float | None = None
    max_credits: int = 4
    dust: float | None = None
    deep_boxes: int | None = None
    deep_nodes: int = 300
    deep_per_add: int = 32
    deep_new_share: float = 0.25
    deep_work_per_add: float = math.inf
    deep_growth: float = 1.0
    deep_threads: int | None = None

    def __post_init__(self) -> None:
        min_gain, dust = self.min_gain, self.dust
        if min_gain is not None and not (
            isinstance(min_gain, float | int) and 0.0 <= float(min_gain) < 1.0
        ):
            raise ValueError(f"Coverage: min_gain must be in [0, 1), got {min_gain!r}")
        if dust is not None and not (
            _number(dust) and math.isfinite(dust) and 0.0 <= float(dust) < 1.0
        ):
            raise ValueError(f"Coverage: dust must be in [0, 1), got {dust!r}")
        checks = (
            ("max_boxes", self.max_boxes, 1),
            ("max_pieces", self.max_pieces, 0),
            ("max_credits", self.max_credits, 1),
            ("deep_boxes", self.deep_boxes, 0),
            ("deep_nodes", self.deep_nodes, 1),
            ("deep_per_add", self.deep_per_add, 0),
            ("deep_threads", self.deep_threads, 1),
        )
        for name, value, least in checks:
            if value is None and name in ("max_boxes", "deep_boxes", "deep_threads"):
                continue
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
                raise ValueError(f"Coverage: {name} must be an integer >= {least}, got {value!r}")
        share = self.deep_new_share
        if not (_number(share) and 0.0 <= float(share) <= 1.0):
            raise ValueError(f"Coverage: deep_new_share must be in [0, 1], got {share!r}")
        work = self.deep_work_per_add
        if not (_number(work) and float(work) > 0.0):  # NaN fails too; inf: no budget
            raise ValueError(
                f"Coverage: deep_work_per_add must be > 0 (inf: no budget), got {work!r}"
            )
        growth = self.deep_growth
        if not (_number(growth) and math.isfinite(growth) and float(growth) >= 1.0):
            raise ValueError(f"Coverage: deep_growth must be finite and >= 1, got {growth!r}")
