"""The credits of the uncovered boxes: a box a subtraction leaves whole keeps its intersection with
the certified box, up to ``max_credits`` per box, counted by the degree-2 Bonferroni bound of
their union (``docs/theory.md#skipped-cuts-and-credits``). :class:`BoxCredits` is a part of
:class:`~ej_gym.coverage.boxes.BoxCoverage`, not a coverage of its own.
"""

from __future__ import annotations

import numpy as np

from ej_gym.coverage.box_kernels import credit_rows
from ej_gym.coverage.box_rows import BoxRows

__all__ = ["CREDIT_WORTH", "BoxCredits"]

CREDIT_WORTH = 0.01
"""A credit joins others in a box only when it holds this share of the box (a policy)."""


class BoxCredits(BoxRows):
    """The credits of the uncovered boxes, a part of :class:`~ej_gym.coverage.boxes.BoxCoverage`
    (see the module docstring)."""

    def _credit(
        self,
        rows: np.ndarray,
        ulo: np.ndarray,
        uhi: np.ndarray,
        clo: np.ndarray,
        chi: np.ndarray,
        ball: int,
        kind: int,
    ) -> None:
        """Credit the uncovered boxes ``rows`` (not cut by the certified box ``[clo, chi]``) with
        their intersection ``K`` with it, where that raises their credited bound: into a free
        slot when ``vol(K)`` exceeds its overlaps with the present credits, else in place of the
        credit whose replacement by ``K`` raises the bound most (a policy: the bound is
        recomputed rigorously either way)."""
        if rows.size == 0:
            return
        ilo = np.maximum(ulo, clo[:, None])  # copied coordinates: the exact intersection
        ihi = np.minimum(uhi, chi[:, None])
        vol = self._volumes_low(ilo, ihi)
        # worth a slot (decided per row in _credit_rows): the box's first credit, or at least a
        # hundredth of the box (a policy, as is every choice there)
        credits = (self._klo, self._khi, self._kvol, self._kball, self._kkind, self._kover)
        volume = (self._active, self._wlow, self._inv_width, self._nact)
        if credit_rows(credits, self._uvol, rows, ilo, ihi, vol, volume, ball, kind, CREDIT_WORTH):
            self._fraction = None

    def _inherited(self, src: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
        """The credits of new boxes ``lo``, ``hi`` (D, P) cut from the rows ``src`` (P,): the
        intersections (S, D, P) of each box with its source's credits."""
        klo = np.maximum(self._klo[:, :, src], lo[None])
        khi = np.minimum(self._khi[:, :, src], hi[None])
        return klo, khi, self._kball[:, src], self._kkind[:, src], self._kvol[:, src] > 0

    def uncovered_credits(
        self, k: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The largest credit of each uncovered box, in the order of :meth:`uncovered_boxes`:
        lows and highs (M, D) of a certified box counted as covered inside it, whether the box
        has a credit (M,) (where not, the bounds mean nothing), and the ball (M,) and which of
        its boxes (M,) (:func:`~ej_gym.certificates.sets.kind_code`) it is part of (-1: subtracted
        without a ball). All of them: :meth:`uncovered_credit_slots`."""
        rows = self._largest(k, False)
        best = np.argmax(self._kvol[:, rows], axis=0)
        return (
            self._klo[best, :, rows].copy(),
            self._khi[best, :, rows].copy(),
            self._kvol[best, rows] > 0.0,
            self._kball[best, rows].copy(),
            self._kkind[best, rows].copy(),
        )

    def uncovered_credit_slots(
        self, k: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every credit of the uncovered boxes, in the order of :meth:`uncovered_boxes`: lows and
        highs (M, S, D) (``S = max_credits`` slots per box), whether each slot holds a credit
        (M, S), its ball and kind (M, S). The credited volume of a box is bounded below by the
        sum of its credits' volumes less the sum of their pairwise intersections' (module
        docstring)."""
        rows = self._largest(k, False)
        return (
            np.transpose(self._klo[:, :, rows], (2, 0, 1)).copy(),
            np.transpose(self._khi[:, :, rows], (2, 0, 1)).copy(),
            (self._kvol[:, rows] > 0.0).T.copy(),
            self._kball[:, rows].T.copy(),
            self._kkind[:, rows].T.copy(),
        )

    def box_credit(self, box_id: int) -> tuple[np.ndarray, np.ndarray, int, int] | None:
        """The largest credit of uncovered box ``box_id``: ``(low, high, ball, kind)`` of a
        certified box inside it that is counted as covered (the intersection of a certified box
        whose subtraction was skipped or capped), or None. All of them: :meth:`box_credits`."""
        credits = self.box_credits(box_id)
        return credits[0] if credits else None

    def box_credits(self, box_id: int) -> list[tuple[np.ndarray, np.ndarray, int, int]]:
        """The credits of uncovered box ``box_id``, largest volume first: ``(low, high, ball,
        kind)`` each."""
        r = self._row(box_id)
        vol = self._kvol[:, r]
        return [
            (
                self._klo[a, :, r].copy(),
                self._khi[a, :, r].copy(),
                int(self._kball[a, r]),
                int(self._kkind[a, r]),
            )
            for a in np.argsort(-vol, kind="stable")
            if vol[a] > 0.0
        ]
