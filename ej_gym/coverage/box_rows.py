"""The uncovered boxes of a box coverage, one row each: their arrays, the rigorous bounds of their
volume fractions (``docs/theory.md#volume-bounds``) and the bookkeeping of rows (growth,
replacement of cut boxes by their pieces, ranking). :class:`BoxRows` is the part of
:class:`~ej_gym.coverage.boxes.BoxCoverage` the others build on, not a coverage of its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ej_gym.coverage.base import Coverage
from ej_gym.coverage.box_kernels import TINY as _TINY
from ej_gym.coverage.box_kernels import UNIT_ROUNDOFF as _U
from ej_gym.coverage.box_kernels import round_down as _down
from ej_gym.coverage.box_kernels import round_up as _up

__all__ = ["ROW_ARRAYS", "BoxRows"]

ROW_ARRAYS: tuple[str, ...] = ("_ulo", "_uhi", "_uvol", "_uid", "_utag")
ROW_ARRAYS += ("_klo", "_khi", "_kvol", "_kball", "_kkind", "_kover")
ROW_ARRAYS += ("_udeep", "_ufrozen", "_udirty", "_uwait", "_unew", "_umet", "_unodes")
"""The per-row arrays of the uncovered boxes, the row the last axis: bounds (D, cap), one value per
box (cap,), the credits' bounds (S, D, cap) and values (S, cap); grown and moved together."""


class BoxRows(Coverage):
    """The uncovered boxes' rows, a part of :class:`~ej_gym.coverage.boxes.BoxCoverage` (which
    sets every attribute declared here; see the module docstring).

    The boxes are stored by dimension, ``_ulo``, ``_uhi`` (D, cap), rows ``0 .. _nu - 1`` in use;
    ``_uvol`` holds an upper bound of each one's volume fraction of Init, ``_uid`` a stable id and
    ``_utag`` the caller's tag. Each box holds up to ``max_credits`` credits (``_klo``, ``_khi``
    (S, D, cap), lower bounds ``_kvol`` (S, cap), 0 for an empty slot, and ``_kover`` (cap,) an
    upper bound of their pairwise intersections), and a deep count (``_udeep``, with its recount
    bookkeeping).
    """

    max_boxes: int
    max_credits: int
    _nact: int
    _wlow: np.ndarray
    _whigh: np.ndarray
    _inv_width: np.ndarray
    _nu: int
    _next_id: int
    _fraction: float | None
    _ulo: np.ndarray
    _uhi: np.ndarray
    _uvol: np.ndarray
    _uid: np.ndarray
    _utag: np.ndarray
    _klo: np.ndarray
    _khi: np.ndarray
    _kvol: np.ndarray
    _kball: np.ndarray
    _kkind: np.ndarray
    _kover: np.ndarray
    _udeep: np.ndarray
    _ufrozen: np.ndarray
    _udirty: np.ndarray
    _uwait: np.ndarray
    _unew: np.ndarray
    _umet: np.ndarray
    _unodes: np.ndarray

    def _volumes(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Upper bounds (k,) of the volume fractions of boxes ``lo``, ``hi`` (D, k)
        (``docs/theory.md#volume-bounds``)."""
        act = self._active
        if self._nact == 0:
            return np.ones(lo.shape[1])
        w = _up(hi[act] - lo[act])
        r = _up(w / self._wlow[act][:, None])
        p = np.prod(r, axis=0)
        grow = _up(1.0 + 2.0 * self._nact * _U)
        return _up((p + self._nact * _TINY) * grow)

    def _volumes_low(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Lower bounds (k,) of the volume fractions of boxes ``lo``, ``hi`` (D, k), 0 for an
        empty one (``hi <= lo`` in a non-fixed dimension; ``docs/theory.md#volume-bounds``)."""
        act = self._active
        if self._nact == 0:
            return np.zeros(lo.shape[1])  # a point Init is subtracted whole, never credited
        w = hi[act] - lo[act]
        empty = np.any(w <= 0.0, axis=0)
        r = _down(np.maximum(_down(w), 0.0) / self._whigh[act][:, None])
        p = np.prod(np.maximum(r, 0.0), axis=0)
        shrink = _down(1.0 - 2.0 * self._nact * _U)
        v = _down(_down(p - self._nact * _TINY) * shrink)
        return np.where(empty, 0.0, np.maximum(v, 0.0))

    def _policy_volumes(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Plain float volume fractions (P,) of the boxes ``lo``, ``hi`` (D, P), 0 for an empty
        one: a policy number (it ranks boxes), never part of a claim."""
        w = np.maximum(hi - lo, 0.0) * self._inv_width[:, None]
        return np.prod(np.where(self._active[:, None], w, 1.0), axis=0)

    def _volumes_or_zero(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """:meth:`_volumes`, and exactly 0 for an empty box (``hi <= lo`` in a non-fixed
        dimension: zero volume in real arithmetic, as the bounds are exact floats)."""
        act = self._active
        empty = np.any(hi[act] <= lo[act], axis=0)
        return np.where(empty, 0.0, self._volumes(lo, hi))

    def _overlaps(self, klo: np.ndarray, khi: np.ndarray, has: np.ndarray) -> np.ndarray:
        """Upper bounds (P,) of the sums over the pairs of present credits (``has`` (S, P)) of
        their intersections' volume fractions (``klo``, ``khi`` (S, D, P)): each intersection
        bounded by :meth:`_volumes_or_zero`, their float sum ``s`` of ``n`` terms (any order)
        by ``s (1 + 2 n u)``, rounded up (``docs/theory.md#volume-bounds``)."""
        k, p = klo.shape[0], klo.shape[2]
        total = np.zeros(p)
        pairs = k * (k - 1) // 2
        if pairs == 0 or p == 0:
            return total
        for a in range(k):
            for b in range(a + 1, k):
                both = has[a] & has[b]
                if not both.any():
                    continue
                w = self._volumes_or_zero(np.maximum(klo[a], klo[b]), np.minimum(khi[a], khi[b]))
                total = total + np.where(both, w, 0.0)
        return np.asarray(_up(total * float(_up(1.0 + 2.0 * pairs * _U))))

    def _credit_bounds(self, rows: np.ndarray) -> np.ndarray:
        """Lower bounds (R,) of the volume fractions the credits of ``rows`` prove covered: per
        box the float sum ``c`` of its ``S`` stored credits times ``1 - 2 S u``, rounded down,
        less its stored pair bound, rounded down, and at least 0
        (``docs/theory.md#skipped-cuts-and-credits``)."""
        c = self._kvol[:, rows].sum(axis=0)
        c = _down(c * float(_down(1.0 - 2.0 * self.max_credits * _U)))
        return np.maximum(_down(c - self._kover[rows]), 0.0)

    def _grow(self, need: int) -> None:
        cap = self._uvol.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ROW_ARRAYS:
            arr = getattr(self, name)
            out = np.zeros((*arr.shape[:-1], new), dtype=arr.dtype)
            out[..., :cap] = arr
            setattr(self, name, out)

    def _replace(
        self,
        rows: np.ndarray,
        new_lo: np.ndarray,
        new_hi: np.ndarray,
        new_tag: np.ndarray,
        credit: tuple[np.ndarray, ...] | None = None,
        vol: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[Any, ...]]:
        """Replace the uncovered boxes ``rows`` by the new boxes (D, P) with their tags and
        credits (``(lo, hi, ball, kind, has)``: lo, hi (S, D, P) inside each new box, ``ball``,
        ``kind``, ``has`` (S, P), ``has`` False for an empty slot; None: none) and, when already
        computed, their volume bounds ``vol`` (P,) (:meth:`_volumes`); returns their ids and the
        row moves
        ``(rows, dst, src, holes, new_count)``: the new boxes went to ``dst``, the box at
        ``src[i]`` moved to ``holes[i]``, the rows from ``new_count`` on are gone."""
        rows = np.sort(rows)  # the p lowest rows stay below the new count
        p, k = new_lo.shape[1], rows.size
        ids = np.arange(self._next_id, self._next_id + p, dtype=np.int64)
        self._next_id += p
        if vol is None:
            vol = self._volumes(new_lo, new_hi)
        slots = self.max_credits
        if credit is None:
            klo = khi = np.broadcast_to(new_lo, (slots, *new_lo.shape))
            kball = np.full((slots, p), -1, dtype=np.int32)
            kkind = np.full((slots, p), -1, dtype=np.int8)
            kvol, kover = np.zeros((slots, p)), np.zeros(p)
        else:
            klo, khi, kball, kkind, has = credit
            kvol = np.zeros((slots, p))
            for a in range(slots):
                if has[a].any():
                    kvol[a] = np.where(has[a], self._volumes_low(klo[a], khi[a]), 0.0)
            kover = self._overlaps(klo, khi, kvol > 0.0)
        holes = src = np.empty(0, dtype=np.int64)
        if p > k:
            self._grow(self._nu + p - k)
            dst = np.concatenate([rows, np.arange(self._nu, self._nu + p - k)])
            self._nu += p - k
        else:
            dst = rows[:p]
            gone = rows[p:]
            if gone.size:
                new_n = self._nu - gone.size
                holes = gone[gone < new_n]
                tail = np.arange(new_n, self._nu)
                moving = np.ones(tail.size, dtype=bool)
                moving[gone[gone >= new_n] - new_n] = False
                src = tail[moving]
                for name in ROW_ARRAYS:
                    arr = getattr(self, name)
                    arr[..., holes] = arr[..., src]
                self._nu = new_n
        self._ulo[:, dst], self._uhi[:, dst] = new_lo, new_hi
        self._uvol[dst], self._uid[dst], self._utag[dst] = vol, ids, new_tag
        self._klo[:, :, dst], self._khi[:, :, dst] = klo, khi
        self._kvol[:, dst], self._kball[:, dst], self._kkind[:, dst] = kvol, kball, kkind
        self._kover[dst] = kover
        # a new box is not deep-counted: rows past the count may still hold a moved box's values
        self._udeep[dst], self._ufrozen[dst], self._udirty[dst] = 0.0, False, 0
        self._uwait[dst], self._unew[dst], self._umet[dst] = False, 0.0, 0
        self._unodes[dst] = 0
        return ids, (rows, dst, src, holes, self._nu)

    def _unproven(self, rows: slice) -> np.ndarray:
        """The volume fractions of the uncovered boxes ``rows`` not proven covered: volume less
        credits (a deep-counted box has none) less deep count (0 for the others): a policy
        number, never part of a claim."""
        credited = self._kvol[:, rows].sum(axis=0) - self._kover[rows]
        return self._uvol[rows] - credited - self._udeep[rows]

    def _largest(self, k: int | None, skip_negative: bool) -> np.ndarray:
        m = self._nu
        vol = self._unproven(slice(0, m))
        if skip_negative:  # given up, or waiting for a recount: last, then dropped
            vol = np.where((self._utag[:m] >= 0) & ~self._uwait[:m], vol, -np.inf)
        rows = np.arange(m)
        if k is not None and int(k) < m:
            k = max(int(k), 0)
            if k == 0:
                return rows[:0]
            kth = np.partition(vol, m - k)[m - k]  # the k-th largest volume
            rows = np.flatnonzero(vol >= kth)
        order = np.lexsort((self._uid[rows], -vol[rows]))
        rows = rows[order]
        if skip_negative:
            rows = rows[vol[rows] > -np.inf]
        return rows if k is None else rows[: int(k)]

    @staticmethod
    def _top(score: np.ndarray, k: int) -> np.ndarray:
        """The rows of the ``k`` largest positive scores, largest first."""
        rows = np.argpartition(-score, k - 1)[:k] if k < score.size else np.arange(score.size)
        rows = rows[np.argsort(-score[rows], kind="stable")]
        return rows[score[rows] > 0.0]

    def _row(self, box_id: int) -> int:
        hit = np.flatnonzero(self._uid[: self._nu] == int(box_id))
        if hit.size == 0:
            raise KeyError(f"Coverage: no uncovered box with id {box_id}")
        return int(hit[0])
