"""Where the certified coverage falls short of the estimate: a Monte Carlo account by part of Init.

A :class:`~ej_gym.coverage.boxes.BoxCoverage` splits Init into the certified pieces, the uncovered
boxes and the dust. The certified fraction counts the pieces whole, and inside an uncovered box
what its deep count or its credits prove. The estimate counts every point in a ball's certified
set. Between the two lie three losses, which :func:`coverage_gap` measures part by part:

- *counting*: points of an uncovered box that lie in the union of the certified boxes
  subtracted so far (:meth:`~ej_gym.coverage.boxes.BoxCoverage.subtracted_boxes`) but that its
  count or credits do not prove; a perfect count of the box against those boxes would add them;
- *inscription*: points in a ball's certified set (:meth:`~ej_gym.coverage.base.Coverage.contains`)
  but in none of the boxes inscribed in the sets; only a count against the sets themselves
  would add them;
- the rest: points in no ball's set, which only more demonstrations cover.

The parts are the certified pieces, the deep-counted boxes, the boxes with a credit, the boxes
with neither and the dust. Each is sampled on its own (``n`` points, boxes drawn in proportion
to their volume, uniform inside), so that a small part is measured as well as a large one. The
fractions are Monte Carlo estimates with Clopper-Pearson intervals: they prove nothing and are
never part of a claim; the volumes and the proven fractions are the coverage's own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ej_gym.coverage.box_union import points_in_union
from ej_gym.coverage.estimate import clopper_pearson

__all__ = ["GapPart", "coverage_gap", "gap_table"]

PARTS = ("certified pieces", "deep-counted boxes", "credited boxes", "other boxes", "dust")


@dataclass(frozen=True)
class GapPart:
    """One part of Init and what covers it.

    Attributes:
        name: the part (one of :data:`PARTS`, or ``"Init"`` for the total).
        n_boxes: its boxes (pieces, uncovered boxes or dust boxes; 0 for the total).
        volume: its volume fraction of Init.
        proven: the fraction of Init proven covered in it (its share of the certified fraction).
        n_samples: points sampled in it (0 when nothing was sampled).
        in_boxes: the share of its points in the union of the certified boxes (1 for the pieces,
            which lie in it by construction).
        in_boxes_ci: a 95 % Clopper-Pearson interval of ``in_boxes``.
        in_sets: the share of its points in some ball's certified set.
        in_sets_ci: a 95 % Clopper-Pearson interval of ``in_sets``.
    """

    name: str
    n_boxes: int
    volume: float
    proven: float
    n_samples: int
    in_boxes: float
    in_boxes_ci: tuple[float, float]
    in_sets: float
    in_sets_ci: tuple[float, float]

    @property
    def counting_loss(self) -> float:
        """Fraction of Init in the union of the certified boxes and not proven: ``volume x
        in_boxes - proven`` (an estimate)."""
        return self.volume * self.in_boxes - self.proven

    @property
    def inscription_loss(self) -> float:
        """Fraction of Init in a certified set and in none of the certified boxes: ``volume x
        (in_sets - in_boxes)`` (an estimate)."""
        return self.volume * (self.in_sets - self.in_boxes)


def _sample_boxes(lo: np.ndarray, hi: np.ndarray, vol: np.ndarray, n: int, gen) -> np.ndarray:
    """``n`` points, each in a box drawn with probability proportional to ``vol``, uniform in it."""
    p = vol / vol.sum()
    rows = gen.choice(len(vol), size=n, p=p)
    return lo[rows] + (hi[rows] - lo[rows]) * gen.random((n, lo.shape[1]))


def coverage_gap(cov: Any, n: int = 20_000, rng: Any = None) -> tuple[GapPart, ...]:
    """Split Init into the parts of :data:`PARTS` and measure, in each, the share of points in
    the certified boxes and in the certified sets (module docstring).

    Args:
        cov: a :class:`~ej_gym.coverage.boxes.BoxCoverage`.
        n: points sampled in each part that has volume (the pieces are not sampled: all of
            their points are in the certified boxes and sets).
        rng: seed or generator of the samples.

    Returns:
        One :class:`GapPart` per part of :data:`PARTS`, then the total over Init (its shares
        the parts' shares weighted by their volumes, without an interval).

    Raises:
        TypeError: ``cov`` is not a box coverage.
        ValueError: ``n < 1``.
    """
    if not hasattr(cov, "uncovered_accounts"):
        raise TypeError(f"coverage_gap: needs a BoxCoverage, got {type(cov).__name__}")
    if not (isinstance(n, int | np.integer) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"coverage_gap: n must be an integer >= 1, got {n!r}")
    n = int(n)
    gen = np.random.default_rng(rng)
    vol, proven, deep, credited = cov.uncovered_accounts()
    ulo, uhi = cov.uncovered_boxes()
    dlo, dhi = cov.dust_boxes()
    slo, shi = cov.subtracted_boxes()
    active = cov.high > cov.low
    width = (cov.high - cov.low)[active]
    dvol = np.prod((dhi - dlo)[:, active] / width, axis=1) if len(dlo) else np.zeros(0)
    certified = cov.certified_fraction()
    pieces_volume = max(0.0, 1.0 - float(vol.sum()) - cov.dust_volume)
    n_pieces = int(cov.report(1).get("n_certified_pieces", 0))
    full = (1.0, 1.0)
    parts = [GapPart(PARTS[0], n_pieces, pieces_volume, pieces_volume, 0, 1.0, full, 1.0, full)]
    groups = (
        (PARTS[1], ulo[deep], uhi[deep], vol[deep], proven[deep]),
        (PARTS[2], ulo[credited], uhi[credited], vol[credited], proven[credited]),
        (PARTS[3], ulo[~deep & ~credited], uhi[~deep & ~credited], vol[~deep & ~credited], None),
        (PARTS[4], dlo, dhi, dvol, None),
    )
    for name, lo, hi, v, p in groups:
        total = float(v.sum())
        got = 0.0 if p is None else float(p.sum())
        if total <= 0.0:
            parts.append(GapPart(name, len(v), 0.0, 0.0, 0, 0.0, (0.0, 1.0), 0.0, (0.0, 1.0)))
            continue
        pts = _sample_boxes(lo, hi, v, n, gen)
        in_boxes = points_in_union(pts, slo, shi)
        in_sets = cov.contains(pts)
        kb, ks = int(in_boxes.sum()), int(in_sets.sum())
        parts.append(
            GapPart(
                name, len(v), total, got, n, kb / n, clopper_pearson(kb, n), ks / n,
                clopper_pearson(ks, n),
            )
        )  # fmt: skip
    # the dust's volume is the coverage's upper bound; the pieces' the rest of Init
    parts[4] = replace(parts[4], volume=cov.dust_volume)
    weigh = sum(q.volume for q in parts) or 1.0
    parts.append(
        GapPart(
            "Init", 0, 1.0, certified, sum(q.n_samples for q in parts),
            sum(q.volume * q.in_boxes for q in parts) / weigh, (float("nan"), float("nan")),
            sum(q.volume * q.in_sets for q in parts) / weigh, (float("nan"), float("nan")),
        )
    )  # fmt: skip
    return tuple(parts)


def gap_table(parts: tuple[GapPart, ...]) -> str:
    """A markdown table of :func:`coverage_gap`'s parts: volume, proven, the shares in the
    certified boxes and sets (with their 95 % intervals) and the two losses, as fractions of
    Init."""

    def ci(c: tuple[float, float]) -> str:
        return "" if np.isnan(c[0]) else f" [{c[0]:.4f}, {c[1]:.4f}]"

    rows = [
        "| part | boxes | volume | proven | in the certified boxes | in the certified sets "
        "| counting loss | inscription loss |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for q in parts:
        sampled = q.n_samples > 0 or q.name == "Init"
        boxes = f"{q.in_boxes:.4f}{ci(q.in_boxes_ci)}" if sampled else "1 (all)"
        sets = f"{q.in_sets:.4f}{ci(q.in_sets_ci)}" if sampled else "1 (all)"
        if q.name != PARTS[0] and not sampled:
            boxes = sets = "-"
        rows.append(
            f"| {q.name} | {q.n_boxes if q.name != 'Init' else ''} | {q.volume:.4f} | "
            f"{q.proven:.4f} | {boxes} | {sets} | {q.counting_loss:.4f} | "
            f"{q.inscription_loss:.4f} |"
        )
    return "\n".join(rows)
