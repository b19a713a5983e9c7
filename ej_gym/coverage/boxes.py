"""Coverage of ``Init`` as an exact disjoint union of boxes (:class:`BoxCoverage`, registered as
``"boxes"``, the default): the part of Init not yet proven covered is kept as disjoint
axis-aligned boxes, and each certified box of a ball (its sets' proven Init-slice boxes,
:func:`certified_boxes`) is subtracted whole by guillotine cuts at its own faces, every cut
coordinate copied, never computed, so the uncovered boxes and the certified pieces partition Init
exactly. The certified fraction is one minus a rigorous upper bound of the uncovered volume, plus
the proven bounds of the credits and deep counts, less the dust (``docs/theory.md#disjoint-boxes``
and the sections after it). The class is composed of parts by job: the uncovered boxes' rows and
volume bounds (:mod:`~ej_gym.coverage.box_rows`), the credits (:mod:`~ej_gym.coverage.box_credits`),
the dust (:mod:`~ej_gym.coverage.box_dust`) and the deep counts and recounts
(:mod:`~ej_gym.coverage.box_deep`), with the compiled kernels in
:mod:`~ej_gym.coverage.box_kernels`; what the ``"boxes"`` strategy proposes to demonstrate next is
in :mod:`~ej_gym.coverage.box_proposals`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.sets import kind_code
from ej_gym.coverage.box_credits import BoxCredits
from ej_gym.coverage.box_deep import BoxDeepCounts
from ej_gym.coverage.box_dust import BoxDust
from ej_gym.coverage.box_kernels import TINY as _TINY
from ej_gym.coverage.box_kernels import UNIT_ROUNDOFF as _U
from ej_gym.coverage.box_kernels import overlapping_rows
from ej_gym.coverage.box_kernels import round_down as _down
from ej_gym.coverage.box_kernels import round_up as _up
from ej_gym.coverage.box_options import BoxCoverageOptions
from ej_gym.coverage.box_rows import ROW_ARRAYS
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import Scenario

__all__ = ["BoxCoverage", "BoxCoverageOptions", "certified_boxes"]

_CROSS_MAX_DIMS = 6  # the single ball's elongated boxes by default up to this many Init dims
# default min_gain by non-fixed Init dimensions: (up to this many, min_gain), the last beyond
_MIN_GAINS = ((_CROSS_MAX_DIMS, 0.0), (12, 0.5), (None, 0.1))
_BOX_MEMORY = 256 * 2**20  # default max_boxes: the uncovered boxes' arrays within this, bytes
# default dust by non-fixed Init dimensions: (up to this many, dust), the last beyond
_DUSTS = ((12, 0.0), (None, 1e-8))
# default deep_boxes by non-fixed Init dimensions: (up to this many, deep_boxes), the last beyond
_DEEP_BOXES = ((12, 0), (None, 65536))
_DEEP_THREADS = 2  # default deep_threads (at most the CPUs): threads that make the deep counts


def certified_boxes(
    ball: CertifiedBall,
    design: LinearDesign,
    low: np.ndarray,
    high: np.ndarray,
    *,
    cross: bool = True,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The certified boxes of ``ball`` on the Init slice, ``[(kind, lo (D,), hi (D,)), ...]``
    (``kind`` the set's :func:`~ej_gym.certificates.sets.kind_code`): each proven inside one of
    the ball's sets, in Init coordinates (``D = len(low)``: N at rest, 2N with velocities). Boxes
    that are empty, or miss a fixed Init dimension's value, are left out.

    Args:
        ball: the certified ball.
        design: the design it was certified under.
        low, high: (D,) the Init box (fixed dimensions where ``low == high``).
        cross: passed to the sets (the single ball's boxes elongated along one link each).
    """
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    return [
        (kind_code(ball.sets[k].kind), lo, hi)
        for k, lo, hi in ball.slice_boxes(design, low, high, cross=cross)
    ]


def _renumber(cand: np.ndarray, moves: tuple[np.ndarray, ...]) -> np.ndarray:
    """Candidate rows after :meth:`BoxCoverage._replace` moved rows: the replaced rows' new
    boxes (``dst``) join, rows moved from the tail keep their candidacy at their new place, and
    rows beyond the new count drop out."""
    rows, dst, src, holes, count = moves
    size = max(int(count), int(rows.max()) + 1, *(int(a.max()) + 1 for a in (cand, src) if a.size))
    mask = np.zeros(size, dtype=bool)
    mask[cand] = True
    moved = mask[src]
    mask[rows] = False
    mask[holes[moved]] = True
    mask[dst] = True
    return np.flatnonzero(mask[:count])


class BoxCoverage(BoxCredits, BoxDust, BoxDeepCounts):
    """Coverage kept as exact disjoint boxes (``make_coverage("boxes", scenario)``; see the module
    docstring for its parts, ``docs/theory.md#disjoint-boxes`` for the proofs).

    Args:
        scenario: the task; its Init box defines the coordinates.
        design: the linear design the balls were certified under (default the scenario's).
        balls: balls to add at once.
        options: the settings (:class:`~ej_gym.coverage.box_options.BoxCoverageOptions`, which
            documents each and its default; default its defaults).
        **settings: any field of the options by name, overriding ``options`` (``min_gain=0.0``,
            ``deep_boxes=50``, ...).

    Attributes:
        scenario, design, velocity, dims, low, high: as :class:`~ej_gym.coverage.base.Coverage`.
        options: the settings it was made with (defaults of None unresolved).
        max_boxes: as given (defaults resolved), as are ``max_pieces``, ``single_cross``,
            ``min_gain``, ``max_credits``, ``dust``, ``deep_boxes``, ``deep_nodes``,
            ``deep_per_add``, ``deep_new_share``, ``deep_work_per_add``, ``deep_growth`` and
            ``deep_threads``.
        defer_deep: when True, :meth:`add` adds its deep counts
            (:meth:`deep_counts_per_add`) to ``deep_pending`` and its budget to
            ``deep_work_pending`` instead of making them, for
            :meth:`deepen_pending` (default False).

    Raises:
        TypeError: a setting that is no field of the options.
        ValueError: an option out of its range (the message names it), or a bad scenario or
            design (:class:`~ej_gym.coverage.base.Coverage`).
    """

    method: ClassVar[str] = "boxes"

    def __init__(
        self,
        scenario: Scenario,
        design: LinearDesign | None = None,
        *,
        balls: Any = (),
        options: BoxCoverageOptions | None = None,
        **settings: Any,
    ) -> None:
        o = BoxCoverageOptions() if options is None else options
        if not isinstance(o, BoxCoverageOptions):
            raise TypeError(f"Coverage: options must be a BoxCoverageOptions, got {type(o)!r}")
        if settings:
            o = dataclasses.replace(o, **settings)  # TypeError naming an unknown setting
        super().__init__(scenario, design)
        self.options = o
        n_active = int(self._active.sum())
        single_cross, min_gain, dust, deep_boxes, deep_threads, max_boxes = (
            o.single_cross, o.min_gain, o.dust, o.deep_boxes, o.deep_threads, o.max_boxes,
        )  # fmt: skip
        if single_cross is None:
            single_cross = n_active <= _CROSS_MAX_DIMS
        self.single_cross = bool(single_cross)
        if min_gain is None:
            min_gain = next(g for dims, g in _MIN_GAINS if dims is None or n_active <= dims)
        self.min_gain = float(min_gain)
        if dust is None:
            dust = next(g for dims, g in _DUSTS if dims is None or n_active <= dims)
        self.dust = float(dust)
        self._dust_total = 0.0  # upper bound of the dust's volume fraction
        self._n_dust = 0
        self._dust_boxes: list[tuple[np.ndarray, np.ndarray]] = []  # (lo (k, D), hi (k, D))
        self._n_dust_recorded = 0
        self._dust_complete = True
        self._n_skipped = 0
        if deep_boxes is None:
            deep_boxes = next(g for dims, g in _DEEP_BOXES if dims is None or n_active <= dims)
        if deep_threads is None:
            deep_threads = min(_DEEP_THREADS, os.cpu_count() or 1)
        if max_boxes is None:
            per_box = 16 * self.dims * (int(o.max_credits) + 1) + 13 * int(o.max_credits) + 28
            max_boxes = min(1_000_000, _BOX_MEMORY // per_box)
        self.max_boxes = int(max_boxes)
        self.max_pieces = int(o.max_pieces)
        self.max_credits = int(o.max_credits)
        self.deep_boxes = int(deep_boxes)
        self.deep_nodes = int(o.deep_nodes)
        self.deep_per_add = int(o.deep_per_add)
        self.deep_threads = int(deep_threads)
        self.deep_new_share = float(o.deep_new_share)
        self.deep_work_per_add = float(o.deep_work_per_add)
        self.deep_growth = float(o.deep_growth)
        self._nact = int(self._active.sum())
        # lower bounds of Init's widths (distinct floats differ by at least 2^-1074)
        self._wlow = np.where(self._active, np.maximum(_down(self._width), _TINY), 1.0)
        self._whigh = np.where(self._active, _up(self._width), 1.0)  # and upper bounds
        self._inv_width = 1.0 / np.where(self._active, self._width, 1.0)  # policy volumes
        cap = 1024
        self._ulo = np.zeros((self.dims, cap))  # uncovered boxes by dimension (D, cap)
        self._uhi = np.zeros((self.dims, cap))
        self._uvol = np.zeros(cap)  # upper bound of each one's volume fraction
        self._uid = np.zeros(cap, dtype=np.int64)  # stable ids
        self._utag = np.zeros(cap, dtype=np.int32)  # the caller's tag, inherited by pieces
        # each uncovered box's credits: up to S certified boxes inside it (skipped subtractions'
        # intersections), each with a lower bound of its volume fraction (0: an empty slot),
        # and an upper bound of the sum of their pairwise intersections' volume fractions
        k = self.max_credits
        self._klo = np.zeros((k, self.dims, cap))
        self._khi = np.zeros((k, self.dims, cap))
        self._kvol = np.zeros((k, cap))
        self._kball = np.full((k, cap), -1, dtype=np.int32)
        self._kkind = np.full((k, cap), -1, dtype=np.int8)
        self._kover = np.zeros(cap)
        # deep counts: a lower bound of each deep-counted box's covered volume fraction (0: not
        # deep-counted; such a box is never cut or credited again), and whether a certified box
        # met it since its last count
        self._udeep = np.zeros(cap)
        self._ufrozen = np.zeros(cap, dtype=bool)
        self._udirty = np.zeros(cap, dtype=np.int32)
        self._uwait = np.zeros(cap, dtype=bool)  # deep-counted, demonstrated from: count it next
        # a deep-counted box's recount policy: the policy volume fractions of its intersections
        # with the certified boxes that met it since its last count (summed), and the number of
        # certified boxes that met it at that count
        self._unew = np.zeros(cap)
        self._umet = np.zeros(cap, dtype=np.int64)
        self._unodes = np.zeros(cap, dtype=np.int64)  # the nodes of a box's last deep count
        self._n_deep = 0  # deep-counted boxes
        self._n_deep_counts = 0
        self._deep_work = 0.0  # the work of every deep count made (box tests, see _deep_count)
        self.defer_deep = False
        self.deep_pending = 0
        self.deep_work_pending = 0.0
        self._deep_leaf = {}  # box id: the uncovered part its last deep count found
        # every certified box subtracted, by row (grown like the uncovered boxes)
        self._clo = np.zeros((64, self.dims))
        self._chi = np.zeros((64, self.dims))
        self._nc = 0
        self._ulo[:, 0], self._uhi[:, 0] = self.low, self.high
        self._uvol[0] = self._volumes(self.low[:, None], self.high[:, None])[0]
        self._nu = 1
        self._next_id = 1
        self._pieces: list[tuple[np.ndarray, ...]] = []  # (lo (k, D), hi (k, D), ball, kind)
        self._n_pieces = 0
        self._pieces_complete = True
        self._n_capped = 0
        self._fraction = None
        self._best = 0.0  # the largest certified fraction computed so far
        for ball in balls:
            self.add(ball)

    def certified_fraction(self) -> float:
        """Volume fraction of Init proven covered: ``1 -`` an upper bound of the uncovered boxes'
        volume fraction plus a lower bound of their credits', rounded down
        (``docs/theory.md#volume-bounds``), or the largest such bound computed before, whichever is
        larger (the union of the certified sets only grows, so each earlier bound still holds; this
        keeps the fraction from decreasing by a rounding step when a box is split or a credit
        replaced); exactly 1.0 when nothing is left uncovered, 0.0 before any subtraction."""
        if self._fraction is None:
            m = self._nu
            if m == 0 and self._dust_total == 0.0:
                self._fraction = 1.0
            else:
                s = float(np.sum(self._uvol[:m]))
                unc = float(_up(s * float(_up(1.0 + 2.0 * m * _U))))
                n_cred = self.max_credits * m
                c = float(np.sum(self._kvol[:, :m]))
                cred = max(0.0, float(_down(c * float(_down(1.0 - 2.0 * n_cred * _U)))))
                o = float(np.sum(self._kover[:m]))
                over = float(_up(o * float(_up(1.0 + 2.0 * m * _U)))) if o > 0.0 else 0.0
                dust = self._dust_total
                e = float(np.sum(self._udeep[:m]))
                deep = max(0.0, float(_down(e * float(_down(1.0 - 2.0 * m * _U)))))
                f = ((1.0 - unc) - dust) + (cred - over) + deep
                exact = (
                    1
                    - Fraction(unc)
                    - Fraction(dust)
                    + Fraction(cred)
                    - Fraction(over)
                    + Fraction(deep)
                )
                while Fraction(f) > exact:
                    f = math.nextafter(f, -math.inf)
                # the covered set only grows: an earlier bound stays a bound (a split, a cut or
                # a new credit changes the rounding, and the fraction must never decrease)
                self._fraction = max(0.0, f, self._best)
            self._best = self._fraction
        return self._fraction

    def add(self, ball: CertifiedBall, refine: bool = True) -> None:
        """Add a ball: subtract each of its certified boxes (:func:`certified_boxes`, the largest
        first) from the uncovered boxes. ``refine`` is accepted for compatibility with the dyadic
        partition and has no effect (the subtraction is exact).

        Raises:
            TypeError, ValueError: not a :class:`CertifiedBall`, or one of another number of links.
        """
        self._check_ball(ball)
        b = len(self._balls)
        self._balls.append(ball)
        self._bboxes.append(ball.slice_hull(self.design, self.dims))
        self._fraction = None
        boxes = certified_boxes(ball, self.design, self.low, self.high, cross=self.single_cross)
        if not boxes:
            return
        vols = [float(self._volumes(lo[:, None], hi[:, None])[0]) for _, lo, hi in boxes]
        # one pass over all the uncovered boxes for the hull of the ball's boxes; each box is
        # then tested against those candidates only (kept up to date through the cuts)
        hull_lo = np.min([lo for _, lo, _ in boxes], axis=0)
        hull_hi = np.max([hi for _, _, hi in boxes], axis=0)
        act = self._active
        cand: np.ndarray | None = (
            np.empty(0, dtype=np.int64)
            if self._nu == 0 or np.any(hull_hi[act] <= hull_lo[act])
            else self._overlapping(hull_lo, hull_hi, self._order_for(hull_lo, hull_hi))
        )
        for k in np.argsort(-np.asarray(vols), kind="stable"):
            kind, lo, hi = boxes[int(k)]
            if cand is not None and 4 * cand.size > self._nu:
                cand = None  # most boxes are candidates: plain passes are cheaper
            _, cand = self._subtract(lo, hi, b, kind, cand)
        if self.deep_boxes == 0:
            return
        k, budget = self._deep_round()
        if self.defer_deep:
            self.deep_pending += k
            self.deep_work_pending += budget
        else:
            self._deepen(k, budget)

    def _order_for(self, clo: np.ndarray, chi: np.ndarray) -> np.ndarray:
        """The non-fixed dimensions, the narrowest of ``[clo, chi]`` relative to Init first."""
        act = self._active
        rel = (chi - clo)[act] / self._width[act]
        return np.flatnonzero(act)[np.argsort(rel, kind="stable")]

    def _overlapping(
        self,
        clo: np.ndarray,
        chi: np.ndarray,
        order: np.ndarray,
        rows: np.ndarray | None = None,
    ) -> np.ndarray:
        """Rows of the uncovered boxes (or of the candidate ``rows``) that ``[clo, chi]``
        overlaps with positive volume."""
        m = self._nu
        fixed = ~self._active
        if np.any(fixed & ((clo > self.low) | (chi < self.low))):
            return np.empty(0, dtype=np.int64)
        if rows is None:
            if order.size == 0:
                return np.arange(m)
            d = int(order[0])  # one vectorised pass over all boxes, then the compiled test
            rows = np.flatnonzero((self._ulo[d, :m] < chi[d]) & (self._uhi[d, :m] > clo[d]))
            order = order[1:]
        return overlapping_rows(
            self._ulo, self._uhi, np.asarray(rows, dtype=np.int64), clo, chi,
            np.asarray(order, dtype=np.int64),
        )  # fmt: skip

    def subtract(self, low: Any, high: Any, *, ball: int = -1, kind: int = -1) -> int:
        """Subtract the box ``[low, high]`` (D,), certified covered, from the uncovered boxes
        (what :meth:`add` does per certified box; also usable directly by a caller that proved a
        box covered). The pieces cut away are recorded with ``ball`` and ``kind``.

        Args:
            low, high: (D,) the certified box, in Init coordinates.
            ball: index of the ball it belongs to (-1: none), recorded with the pieces.
            kind: which of the ball's boxes (:func:`~ej_gym.certificates.sets.kind_code`),
                recorded with the pieces.

        Returns:
            The number of uncovered boxes it was subtracted from.

        Raises:
            ValueError: bounds that are not finite (D,) arrays.
        """
        clo = np.asarray(low, dtype=np.float64)
        chi = np.asarray(high, dtype=np.float64)
        if clo.shape != (self.dims,) or chi.shape != (self.dims,):
            raise ValueError(f"Coverage.subtract: low and high must be ({self.dims},)")
        if not (np.all(np.isfinite(clo)) and np.all(np.isfinite(chi))):
            raise ValueError("Coverage.subtract: low and high must be finite")
        return self._subtract(clo, chi, int(ball), int(kind), None)[0]

    def _subtract(
        self, clo: np.ndarray, chi: np.ndarray, ball: int, kind: int, cand: np.ndarray | None
    ) -> tuple[int, np.ndarray | None]:
        """:meth:`subtract`, testing only the candidate rows ``cand`` when given (a superset of
        the boxes ``[clo, chi]`` overlaps); returns the count and the candidates renumbered."""
        act = self._active
        if self._nu == 0 or np.any(chi[act] <= clo[act]):
            return 0, cand  # zero volume
        if cand is not None and cand.size == 0:
            return 0, cand
        self._record_certified(clo, chi)
        order = self._order_for(clo, chi)
        rows = self._overlapping(clo, chi, order, cand)
        if rows.size == 0:
            return 0, cand
        if self._n_deep:
            deep = self._ufrozen[rows]
            if deep.any():  # counted again later, with this box among the certified ones
                met = rows[deep]
                self._udirty[met] += 1
                self._unew[met] += self._policy_volumes(
                    np.maximum(self._ulo[:, met], clo[:, None]),
                    np.minimum(self._uhi[:, met], chi[:, None]),
                )
                rows = rows[~deep]
                if rows.size == 0:
                    return 0, cand
        ulo, uhi = self._ulo[:, rows], self._uhi[:, rows]
        below = ulo[order] < clo[order, None]  # (D', K): a piece below C in that dimension
        above = uhi[order] > chi[order, None]
        growth = below.sum(axis=0) + above.sum(axis=0) - 1
        if self.min_gain > 0.0:
            keep = (growth <= 0) | (self._gains(ulo, uhi, clo, chi) >= self.min_gain)
            if not keep.all():
                self._n_skipped += int((~keep).sum())
                self._credit(rows[~keep], ulo[:, ~keep], uhi[:, ~keep], clo, chi, ball, kind)
                rows, ulo, uhi, growth = rows[keep], ulo[:, keep], uhi[:, keep], growth[keep]
                if rows.size == 0:
                    return 0, cand
        room = self.max_boxes - self._nu
        if int(growth.sum()) > room:
            taken = self._capped(rows, ulo, uhi, growth, clo, chi, room)
            left = np.ones(rows.size, dtype=bool)
            left[taken] = False
            self._credit(rows[left], ulo[:, left], uhi[:, left], clo, chi, ball, kind)
            rows, ulo, uhi = rows[taken], ulo[:, taken], uhi[:, taken]
            if rows.size == 0:
                return 0, cand
        self._fraction = None
        k = rows.size
        cur_lo, cur_hi = ulo.copy(), uhi.copy()
        plo: list[np.ndarray] = []
        phi: list[np.ndarray] = []
        parent: list[np.ndarray] = []  # the row (index into rows) each piece was cut from
        for d in order:
            lo_d, hi_d = clo[d], chi[d]
            cut = cur_lo[d] < lo_d
            if cut.any():
                a, b = cur_lo[:, cut].copy(), cur_hi[:, cut].copy()
                b[d] = lo_d
                plo.append(a)
                phi.append(b)
                parent.append(np.flatnonzero(cut))
                cur_lo[d, cut] = lo_d
            cut = cur_hi[d] > hi_d
            if cut.any():
                a, b = cur_lo[:, cut].copy(), cur_hi[:, cut].copy()
                a[d] = hi_d
                plo.append(a)
                phi.append(b)
                parent.append(np.flatnonzero(cut))
                cur_hi[d, cut] = hi_d
        self._record_pieces(cur_lo, cur_hi, ball, kind)
        if plo:
            new_lo, new_hi = np.concatenate(plo, axis=1), np.concatenate(phi, axis=1)
            src = rows[np.concatenate(parent)]
            new_vol = self._volumes(new_lo, new_hi)
            if self.dust > 0.0:
                small = new_vol < self.dust
                if small.any():
                    self._add_dust(new_lo[:, small], new_hi[:, small], new_vol[small])
                    big = ~small
                    new_lo, new_hi, src = new_lo[:, big], new_hi[:, big], src[big]
                    new_vol = new_vol[big]
        else:
            new_lo = new_hi = np.zeros((self.dims, 0))
            src = np.zeros(0, dtype=np.int64)
            new_vol = np.zeros(0)
        moves = self._replace(
            rows, new_lo, new_hi, self._utag[src], self._inherited(src, new_lo, new_hi), new_vol
        )[1]
        if cand is not None:
            cand = _renumber(cand, moves)
        return k, cand

    def _gains(
        self, ulo: np.ndarray, uhi: np.ndarray, clo: np.ndarray, chi: np.ndarray
    ) -> np.ndarray:
        """Each box's share of its volume inside ``[clo, chi]`` (a policy number: never part of a
        claim)."""
        act = self._active
        ilo = np.maximum(ulo[act], clo[act, None])
        ihi = np.minimum(uhi[act], chi[act, None])
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.prod((ihi - ilo) / (uhi[act] - ulo[act]), axis=0)
        return np.nan_to_num(share, nan=1.0)

    def _capped(
        self,
        rows: np.ndarray,
        ulo: np.ndarray,
        uhi: np.ndarray,
        growth: np.ndarray,
        clo: np.ndarray,
        chi: np.ndarray,
        room: int,
    ) -> np.ndarray:
        """The overlapped boxes to subtract from under the cap (indices into ``rows``, sorted):
        those that do not grow the count, then the largest intersections while the growth fits in
        ``room``."""
        free = growth <= 0
        room = room - int(growth[free].sum())  # the contained boxes make room
        ilo = np.maximum(ulo, clo[:, None])
        ihi = np.minimum(uhi, chi[:, None])
        act = self._active
        inter = np.prod(
            np.where(act[:, None], ihi - ilo, 1.0) / np.where(act, self._width, 1.0)[:, None],
            axis=0,
        )
        cand = np.flatnonzero(~free)
        cand = cand[np.argsort(-inter[cand], kind="stable")]
        fits = np.cumsum(growth[cand]) <= room
        take = np.concatenate(
            [np.flatnonzero(free), cand[: int(np.argmin(fits)) if not fits.all() else cand.size]]
        )
        take.sort()
        self._n_capped += rows.size - take.size
        return take

    def _record_pieces(self, lo: np.ndarray, hi: np.ndarray, ball: int, kind: int) -> None:
        k = lo.shape[1]
        if not self._pieces_complete or k == 0:
            return
        if self._n_pieces + k > self.max_pieces:
            self._pieces_complete = False
            return
        self._pieces.append(
            (lo.T.copy(), hi.T.copy(), np.full(k, ball, dtype=np.int32), np.full(k, kind, np.int8))
        )
        self._n_pieces += k

    @property
    def n_uncovered(self) -> int:
        """Number of uncovered boxes."""
        return self._nu

    @property
    def n_pieces(self) -> int:
        """Number of certified pieces recorded."""
        return self._n_pieces

    @property
    def n_cells(self) -> int:
        """Uncovered boxes plus certified pieces (the analogue of the dyadic partition's cells)."""
        return self._nu + self._n_pieces

    def uncovered_boxes(self, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (M, D) of the uncovered boxes, largest uncredited volume first (ties:
        oldest first), at most ``k``."""
        rows = self._largest(k, False)
        return self._ulo[:, rows].T.copy(), self._uhi[:, rows].T.copy()

    def uncovered_ids(
        self, k: int | None = None, *, skip_negative_tags: bool = False
    ) -> np.ndarray:
        """Ids of the uncovered boxes, largest uncredited volume first (ties: oldest first), at
        most ``k``;
        ``skip_negative_tags``: leave out the boxes whose tag is < 0 and the deep-counted boxes
        that wait for a recount (:meth:`await_recount`). An id stays valid until its
        box is cut (by :meth:`subtract` or :meth:`split_box`); its pieces get new ids."""
        return self._uid[self._largest(k, skip_negative_tags)].copy()

    def uncovered_tags(self, k: int | None = None) -> np.ndarray:
        """Tags of the uncovered boxes, in the order of :meth:`uncovered_boxes`."""
        return self._utag[self._largest(k, False)].copy()

    def uncovered_accounts(
        self, k: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """How the uncovered boxes are counted, in the order of :meth:`uncovered_boxes`: each
        one's volume fraction of Init (M,) (an upper bound), the fraction proven covered inside
        it (M,) (its deep count, or its credits' plain float bound, at least 0: a policy
        number, the certified fraction bounds the sum rigorously), whether it is deep-counted
        (M,) and whether it holds a credit (M,)."""
        rows = self._largest(k, False)
        credited: np.ndarray = np.any(self._kvol[:, rows] > 0.0, axis=0)
        credits = np.maximum(self._kvol[:, rows].sum(axis=0) - self._kover[rows], 0.0)
        proven: np.ndarray = credits + self._udeep[rows]
        return self._uvol[rows].copy(), proven, self._ufrozen[rows].copy(), credited

    def unproven_volume(self, box_id: int) -> float:
        """The volume fraction of uncovered box ``box_id`` not proven covered: its volume less
        its credits or its deep count (a policy number, as in :meth:`uncovered_ids`)."""
        r = self._row(box_id)
        return float(self._unproven(slice(r, r + 1))[0])

    def has_box(self, box_id: int) -> bool:
        """Whether ``box_id`` is (still) an uncovered box."""
        return bool(np.any(self._uid[: self._nu] == int(box_id)))

    def box(self, box_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (D,) of the uncovered box ``box_id``."""
        r = self._row(box_id)
        return self._ulo[:, r].copy(), self._uhi[:, r].copy()

    def start_point(self, box_id: int) -> np.ndarray:
        """Where to demonstrate from for uncovered box ``box_id``: the centre of
        :meth:`start_region` (a policy, not part of a claim)."""
        lo, hi = self.start_region(box_id)
        return 0.5 * (lo + hi)

    def start_region(self, box_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The part of uncovered box ``box_id`` to demonstrate for, ``(low, high)`` (D,): the box
        when no credit contains its centre, else the first of these slabs whose centre no credit
        contains: for each credit (largest first), the slabs of the box outside it (the box cut
        at one face of the credit: below its low or above its high in one dimension), widest
        first; the box when every candidate is credited (a policy, not part of a claim)."""
        r = self._row(box_id)
        lo, hi = self._ulo[:, r].copy(), self._uhi[:, r].copy()
        if self._ufrozen[r]:
            leaf = self._deep_leaf.get(box_id)
            return (leaf[0].copy(), leaf[1].copy()) if leaf is not None else (lo, hi)
        centre = 0.5 * (lo + hi)
        present = np.flatnonzero(self._kvol[:, r] > 0.0)
        if present.size == 0:
            return lo, hi
        present = present[np.argsort(-self._kvol[present, r], kind="stable")]
        klo, khi = self._klo[present, :, r], self._khi[present, :, r]  # (C, D)
        act = self._active

        def credited(x: np.ndarray) -> bool:
            return bool(np.any(np.all(~act | ((klo <= x) & (x <= khi)), axis=1)))

        if not credited(centre):
            return lo, hi
        width = np.where(act, hi - lo, 1.0)
        for c in range(present.size):
            below = np.where(act, (klo[c] - lo) / width, -1.0)
            above = np.where(act, (hi - khi[c]) / width, -1.0)
            sides = np.concatenate([below, above])
            for j in np.argsort(-sides, kind="stable")[:4]:
                if sides[j] <= 0.0:
                    break
                d = int(j) % self.dims
                a, b = lo.copy(), hi.copy()
                if j < self.dims:
                    b[d] = klo[c, d]
                else:
                    a[d] = khi[c, d]
                if not credited(0.5 * (a + b)):
                    return a, b
        return lo, hi

    def box_tag(self, box_id: int) -> int:
        """The integer tag of uncovered box ``box_id`` (0 unless set; pieces inherit it)."""
        return int(self._utag[self._row(box_id)])

    def set_box_tag(self, box_id: int, tag: int) -> None:
        """Set the tag of uncovered box ``box_id`` (e.g. failed demonstrations from it)."""
        self._utag[self._row(box_id)] = int(tag)

    def split_box(self, box_id: int) -> tuple[int, ...]:
        """Split uncovered box ``box_id`` in two at the midpoint of its longest normalised side
        (one float ``mid`` strictly inside, shared by both halves: an exact split). The halves
        inherit its tag. Returns their ids, or ``()`` when no side can be split (too narrow) or
        the uncovered boxes are at ``max_boxes``."""
        r = self._row(box_id)
        if self._nu >= self.max_boxes or self._ufrozen[r]:
            return ()
        lo, hi = self._ulo[:, r].copy(), self._uhi[:, r].copy()
        norm = np.where(self._active, (hi - lo) / np.where(self._active, self._width, 1.0), -1.0)
        for d in np.argsort(-norm, kind="stable"):
            if not self._active[d]:
                break
            mid = lo[d] + 0.5 * (hi[d] - lo[d])
            if lo[d] < mid < hi[d]:
                a_hi, b_lo = hi.copy(), lo.copy()
                a_hi[d], b_lo[d] = mid, mid
                self._fraction = None
                tag = self._utag[r]
                new_lo, new_hi = np.stack([lo, b_lo], axis=1), np.stack([a_hi, hi], axis=1)
                ids, _ = self._replace(
                    np.array([r]),
                    new_lo,
                    new_hi,
                    np.array([tag, tag], dtype=np.int32),
                    self._inherited(np.array([r, r]), new_lo, new_hi),
                )
                return tuple(int(i) for i in ids)
        return ()

    def certified_pieces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The certified pieces: lows, highs (K, D), the ball (K,) and which of its boxes (K,)
        (:func:`~ej_gym.certificates.sets.kind_code`) each was cut from. Complete unless
        ``max_pieces`` was reached."""
        if not self._pieces:
            z = np.zeros((0, self.dims))
            return z, z.copy(), np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int8)
        if len(self._pieces) > 1:
            self._pieces = [tuple(np.concatenate(a) for a in zip(*self._pieces, strict=True))]
        lo, hi, ball, kind = self._pieces[0]
        return lo.copy(), hi.copy(), ball.copy(), kind.copy()

    def certified_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (K, D) of the certified pieces (the dyadic partition's name)."""
        lo, hi, _, _ = self.certified_pieces()
        return lo, hi

    def cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every box of the partition of Init: lows, highs (M, D) and the ball (M,) of each
        certified piece (-1: uncovered), the uncovered boxes first."""
        ulo, uhi = self.uncovered_boxes()
        dlo, dhi = self.dust_boxes()
        ulo, uhi = np.concatenate([ulo, dlo]), np.concatenate([uhi, dhi])
        plo, phi, ball, _ = self.certified_pieces()
        which = np.concatenate([np.full(ulo.shape[0], -1, dtype=np.int32), ball])
        return np.concatenate([ulo, plo]), np.concatenate([uhi, phi]), which

    def copy(self) -> BoxCoverage:
        """An independent copy (balls shared: they are immutable)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out._balls = list(self._balls)
        out._bboxes = list(self._bboxes)
        for name in ROW_ARRAYS:
            setattr(out, name, getattr(self, name).copy())
        out._pieces = list(self._pieces)
        out._dust_boxes = list(self._dust_boxes)
        out._deep_leaf = dict(self._deep_leaf)
        out._clo, out._chi = self._clo.copy(), self._chi.copy()
        return out

    def _uncovered_weighted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self._nu
        return self._ulo[:, :m].T, self._uhi[:, :m].T, self._uvol[:m].copy()

    def _report_extra(self) -> dict[str, Any]:
        return {
            "n_uncovered_boxes": self._nu,
            "n_certified_pieces": self._n_pieces,
            "pieces_complete": self._pieces_complete,
            "n_capped_subtractions": self._n_capped,
            "n_skipped_subtractions": self._n_skipped,
            "min_gain": self.min_gain,
            "max_boxes": self.max_boxes,
            "n_given_up_boxes": int((self._utag[: self._nu] < 0).sum()),
            "n_credited_boxes": int((self._kvol[:, : self._nu] > 0).any(axis=0).sum()),
            "n_credits": int((self._kvol[:, : self._nu] > 0).sum()),
            "max_credits": self.max_credits,
            "dust": self.dust,
            "n_dust_boxes": self._n_dust,
            "dust_volume": self._dust_total,
            "dust_complete": self._dust_complete,
            "deep_boxes": self.deep_boxes,
            "n_deep_boxes": self._n_deep,
            "n_deep_counts": self._n_deep_counts,
            "deep_per_add": self.deep_per_add,
            "deep_growth": self.deep_growth,
            "deep_threads": self.deep_threads,
            "deep_counts_per_add": self.deep_counts_per_add() if self.deep_boxes else 0,
            "deep_new_share": self.deep_new_share,
            "deep_work_per_add": (
                None if math.isinf(self.deep_work_per_add) else self.deep_work_per_add
            ),
            "deep_work": self._deep_work,
            "deep_volume": float(np.sum(self._udeep[: self._nu])),
        }
