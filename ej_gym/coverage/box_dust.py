"""The dust of a box coverage: the pieces of a cut too small to keep, left uncovered for good with
a rigorous upper bound of their volume (``docs/theory.md#dust``). :class:`BoxDust` is a part of
:class:`~ej_gym.coverage.boxes.BoxCoverage`, not a coverage of its own.
"""

from __future__ import annotations

import numpy as np

from ej_gym.coverage.box_kernels import UNIT_ROUNDOFF as _U
from ej_gym.coverage.box_kernels import round_up as _up
from ej_gym.coverage.box_rows import BoxRows

__all__ = ["BoxDust"]


class BoxDust(BoxRows):
    """The dust, a part of :class:`~ej_gym.coverage.boxes.BoxCoverage` (see the module docstring).

    Attributes:
        dust: the volume fraction below which a new piece of a cut is dust (0: none).
        max_pieces: the most dust boxes (and certified pieces) recorded.
    """

    dust: float
    max_pieces: int
    _dust_total: float
    _n_dust: int
    _dust_boxes: list[tuple[np.ndarray, np.ndarray]]
    _n_dust_recorded: int
    _dust_complete: bool

    def _add_dust(self, lo: np.ndarray, hi: np.ndarray, v: np.ndarray) -> None:
        """Leave the new boxes ``lo``, ``hi`` (D, k), of volume fraction bounds ``v``
        (:meth:`_volumes`), uncovered for good: the bound of their volume fraction is added to
        :attr:`dust_volume` (the float sum of the ``k`` bounds times ``1 + 2 k u``, rounded up, then
        added to the total and rounded up: ``docs/theory.md#dust``) and their credits are dropped;
        they are recorded for tests and plots up to ``max_pieces``."""
        k = lo.shape[1]
        s = float(_up(float(np.sum(v)) * float(_up(1.0 + 2.0 * k * _U))))
        self._dust_total = float(_up(self._dust_total + s))
        self._n_dust += k
        if self._dust_complete:
            if self._n_dust_recorded + k > self.max_pieces:
                self._dust_complete = False
            else:
                self._dust_boxes.append((lo.T.copy(), hi.T.copy()))
                self._n_dust_recorded += k

    def dust_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (K, D) of the dust: pieces left uncovered for good when they were cut,
        their volume counted in :attr:`dust_volume`. Complete unless ``max_pieces`` was reached
        (``report()["dust_complete"]``)."""
        if not self._dust_boxes:
            z = np.zeros((0, self.dims))
            return z, z.copy()
        if len(self._dust_boxes) > 1:
            lo = np.concatenate([a for a, _ in self._dust_boxes])
            hi = np.concatenate([b for _, b in self._dust_boxes])
            self._dust_boxes = [(lo, hi)]
        lo, hi = self._dust_boxes[0]
        return lo.copy(), hi.copy()

    @property
    def dust_volume(self) -> float:
        """Upper bound of the dust's volume fraction of Init (part of the uncovered volume)."""
        return self._dust_total
