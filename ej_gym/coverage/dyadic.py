"""Coverage of ``Init`` by an adaptive dyadic partition (:class:`DyadicCoverage`, registered as
``"dyadic"``): a cell counts as certified only when the closed-form corner test proves it inside
one convex piece of one ball (the single ball, the per-link set, or a set's proven box), so the
certified fraction is an exact dyadic sum, rounded down. Cells that meet a new ball are refined
breadth first within per-ball and total budgets, or split by the caller (the ``"cells"`` start
points, :mod:`ej_gym.coverage.cell_proposals`). The corner test, its floating-point margins, the
refinement and the reclaiming of a full partition are proven in ``docs/theory.md#corner-test``
and ``docs/theory.md#dyadic-partition``.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.sets import CONTAINMENT_MARGIN, QuadraticForms, QuadraticSet, kind_code
from ej_gym.coverage.base import Coverage
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import Scenario

__all__ = ["BoxPieces", "DyadicCoverage"]

_PAD_REL = 1e-15  # outward widening of a cell, relative to its coordinates' magnitude
_MAX_LEVEL = 40  # most halvings of one dimension (indices stay exact in float64)
_CHUNK = 1 << 20  # elements per vectorised block (cells x balls x links)
_REFERENCE_MAX_DIMS = 16
_CELL_ARRAYS = ("_lvl", "_idx", "_cov", "_piece", "_lo", "_hi")


class BoxPieces:
    """The proven Init-slice boxes of the balls' sets that are not quadratic (the dyadic
    partition tests a cell against them exactly, by intervals), stacked: ``lo``, ``hi`` (K, D),
    the owning ball ``ball`` (K,) and the set's kind code ``kind`` (K,)."""

    def __init__(self, dims: int) -> None:
        self.lo = np.empty((0, dims))
        self.hi = np.empty((0, dims))
        self.ball = np.empty(0, dtype=np.int64)
        self.kind = np.empty(0, dtype=np.int8)

    def append(self, b: int, ball: CertifiedBall, design: LinearDesign, low: np.ndarray,
               high: np.ndarray) -> None:  # fmt: skip
        """Add ball ``b``'s non-quadratic sets' proven boxes."""
        for s in ball.sets:
            if isinstance(s, QuadraticSet):
                continue
            for lo, hi in s.slice_boxes(ball.xi0, design, low, high):
                self.lo = np.concatenate([self.lo, lo[None]])
                self.hi = np.concatenate([self.hi, hi[None]])
                self.ball = np.append(self.ball, b)
                self.kind = np.append(self.kind, np.int8(kind_code(s.kind)))

    def select(self, balls: np.ndarray) -> BoxPieces:
        """The pieces of the balls ``balls`` (indices, increasing), owners renumbered to their
        positions in ``balls``."""
        pos = np.full(int(self.ball.max(initial=-1)) + 1, -1, dtype=np.int64)
        balls = np.asarray(balls, dtype=np.int64)
        keep_ball = balls[balls < pos.shape[0]]
        pos[keep_ball] = np.flatnonzero(balls < pos.shape[0])
        out = BoxPieces(self.lo.shape[1])
        sel = pos[self.ball] >= 0 if self.ball.size else np.zeros(0, dtype=bool)
        out.lo, out.hi = self.lo[sel], self.hi[sel]
        out.ball, out.kind = pos[self.ball[sel]], self.kind[sel]
        return out

    def copy(self) -> BoxPieces:
        """An independent copy."""
        out = BoxPieces(self.lo.shape[1])
        out.lo, out.hi, out.ball, out.kind = (
            self.lo.copy(), self.hi.copy(), self.ball.copy(), self.kind.copy(),
        )  # fmt: skip
        return out


class DyadicCoverage(Coverage):
    """Coverage by the adaptive dyadic partition (``make_coverage("dyadic", scenario)``; see the
    module docstring).

    Args:
        scenario: the task; its Init box defines the coordinates (``q``, or ``(q, dq)`` with a
            velocity box).
        design: the linear design the balls were certified under (default the scenario's).
        max_depth: most splits of one cell (default ``10 D``, D the number of non-fixed Init
            dimensions: about ``2^-10`` of the box per dimension; at most ``40 D``).
        max_cells: most cells of the partition (default 100 000).
        max_cells_per_ball: most splits one :meth:`add` makes (default ``max_cells // 10``).
        balls: balls to add at once.

    Attributes:
        scenario, design, max_depth, max_cells, max_cells_per_ball: as given.
        velocity: whether Init has a velocity box.
        dims: D, the number of Init coordinates (N, or 2N with velocities).
        low, high: (D,) the Init box in those coordinates.
    """

    method: ClassVar[str] = "dyadic"

    def __init__(
        self,
        scenario: Scenario,
        design: LinearDesign | None = None,
        *,
        max_depth: int | None = None,
        max_cells: int = 100_000,
        max_cells_per_ball: int | None = None,
        balls: Any = (),
    ) -> None:
        super().__init__(scenario, design)
        n = scenario.n_links
        self._pad = _PAD_REL * (np.abs(self.low) + np.abs(self.high)) + 1e-300
        # link block layout: Init coordinate of (link i, component j) is j * N + i
        self._block = np.arange(self._m)[None, :] * n + np.arange(n)[:, None]  # (N, m)
        d_eff = int(self._active.sum())
        depth = 10 * d_eff if max_depth is None else int(max_depth)
        per_ball = max(1, max_cells // 10) if max_cells_per_ball is None else max_cells_per_ball
        if depth < 0 or max_cells < 1 or per_ball < 0:
            raise ValueError(
                "Coverage: need max_depth >= 0, max_cells >= 1 and max_cells_per_ball >= 0"
            )
        self.max_depth = min(depth, _MAX_LEVEL * d_eff)
        self.max_cells = int(max_cells)
        self.max_cells_per_ball = int(per_ball)
        self._forms = QuadraticForms(scenario.n_links, self._m)
        self._boxp = BoxPieces(self.dims)
        # the split cycle: the (t + 1)-th split of a cell is along _order[t % len(_order)]
        self._order = np.flatnonzero(self._active)
        gen = np.random.default_rng(0x5EED)
        self._hash = gen.integers(1, 2**62, size=self.dims + 1, dtype=np.int64) | 1
        # per ball: its pieces' bounding box (rows 0 .. len(balls)); empty: low +inf, high -inf
        self._bb_lo = np.full((16, self.dims), np.inf)
        self._bb_hi = np.full((16, self.dims), -np.inf)
        cap = 1024
        self._lvl = np.zeros((cap, self.dims), dtype=np.int16)
        self._idx = np.zeros((cap, self.dims), dtype=np.int64)
        self._cov = np.full(cap, -1, dtype=np.int32)  # covering ball, -1 uncovered
        self._piece = np.zeros(cap, dtype=np.int8)  # kind code of the set (sets.kind_code)
        self._lo = np.zeros((cap, self.dims))  # the cells' float bounds (from _lvl, _idx)
        self._hi = np.zeros((cap, self.dims))
        self._lo[0], self._hi[0] = self._boxes_from_ints(np.array([0]))
        self._n = 1
        self._fraction: float | None = 0.0
        for ball in balls:
            self.add(ball)

    # -- basic views ------------------------------------------------------------------------------
    @property
    def n_cells(self) -> int:
        """Number of cells (leaves) of the partition."""
        return self._n

    def copy(self) -> DyadicCoverage:
        """An independent copy (balls shared: they are immutable)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out._forms = self._forms.select(slice(None))
        out._boxp = self._boxp.copy()
        out._balls = list(self._balls)
        out._bboxes = list(self._bboxes)
        out._bb_lo, out._bb_hi = self._bb_lo.copy(), self._bb_hi.copy()
        for name in _CELL_ARRAYS:
            setattr(out, name, getattr(self, name).copy())
        return out

    def _boxes(self, rows: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        return self._lo[rows], self._hi[rows]

    def _boxes_from_ints(self, rows: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        lvl = self._lvl[rows].astype(np.int64)
        idx = self._idx[rows]
        lo = self.low + self._width * np.ldexp(idx.astype(np.float64), -lvl)
        hi = self.low + self._width * np.ldexp((idx + 1).astype(np.float64), -lvl)
        return lo, hi

    def _depth(self, rows: np.ndarray | slice) -> np.ndarray:
        return self._lvl[rows].astype(np.int64).sum(axis=1)

    # -- the tests --------------------------------------------------------------------------------
    def _classify(
        self, lo: np.ndarray, hi: np.ndarray, forms: QuadraticForms, boxes: BoxPieces
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For cells (C, D) against balls ``forms`` (and their box pieces ``boxes``, owners
        numbered like ``forms``): the first ball whose one piece contains the cell (-1: none),
        that piece's kind code, whether some piece meets the cell, and the best containment ratio
        of a quadratic piece (``max psi^2 / delta^2``, < 1 contained)."""
        c = lo.shape[0]
        cov = np.full(c, -1, dtype=np.int32)
        piece = np.zeros(c, dtype=np.int8)
        meets = np.zeros(c, dtype=bool)
        ratio = np.full(c, np.inf)
        nb = forms.n_balls
        if nb == 0 or c == 0:
            return cov, piece, meets, ratio
        step = max(1, _CHUNK // max(1, nb * forms.n * self._m * 4 + boxes.ball.size * self.dims))
        lim = 1.0 - CONTAINMENT_MARGIN
        code_ball, code_links = kind_code("ball"), kind_code("links")
        with np.errstate(divide="ignore", invalid="ignore"):
            single_on = forms.d2 > 0
            d2 = np.where(single_on, forms.d2, np.inf)
            dl2 = np.where(forms.has_links[:, None], forms.dl2, np.inf)
            for s in range(0, c, step):
                lo_c, hi_c = lo[s : s + step], hi[s : s + step]
                blo = lo_c[:, self._block]
                bhi = hi_c[:, self._block]
                fmax_pad = forms.extrema(
                    blo - self._pad[self._block], bhi + self._pad[self._block], False
                )[0]
                _, fmin = forms.extrema(blo, bhi, True)
                r_single = np.where(single_on, fmax_pad.sum(axis=-1) / d2, np.inf)  # (C, B)
                r_links = np.where(forms.has_links, (fmax_pad / dl2).max(axis=-1), np.inf)
                in_single = r_single <= lim
                in_links = r_links <= lim
                rows = np.arange(lo_c.shape[0])
                # the box pieces: a cell lies in one iff its bounds do (exact intervals)
                in_box = np.zeros_like(in_single)
                box_kind = np.zeros(in_single.shape, dtype=np.int8)
                m_box = np.zeros_like(in_single)
                if boxes.ball.size:
                    inside_k = np.all(
                        (lo_c[:, None] >= boxes.lo[None]) & (hi_c[:, None] <= boxes.hi[None]), -1
                    )  # (C, K)
                    meets_k = np.all(
                        (lo_c[:, None] <= boxes.hi[None]) & (hi_c[:, None] >= boxes.lo[None]), -1
                    )
                    # owners are increasing: reduce each ball's run of pieces
                    own = boxes.ball
                    starts = np.flatnonzero(np.r_[True, own[1:] != own[:-1]])
                    who = own[starts]
                    in_box[:, who] = np.logical_or.reduceat(inside_k, starts, axis=1)
                    m_box[:, who] = np.logical_or.reduceat(meets_k, starts, axis=1)
                    coded = np.where(inside_k, boxes.kind[None], np.int8(127))
                    box_kind[:, who] = np.minimum.reduceat(coded, starts, axis=1)
                inside = in_single | in_links | in_box
                any_in = inside.any(axis=1)
                first = np.argmax(inside, axis=1)
                cov[s : s + step] = np.where(any_in, first, -1)
                kind = np.where(in_single[rows, first], code_ball, box_kind[rows, first])
                kind = np.where(~in_single[rows, first] & in_links[rows, first], code_links, kind)
                piece[s : s + step] = np.where(any_in, kind, 0)
                m_single = single_on & (fmin.sum(axis=-1) <= forms.d2)
                m_links = forms.has_links & np.all(fmin <= forms.dl2[None], axis=-1)
                meets[s : s + step] = (m_single | m_links | m_box).any(axis=1)
                ratio[s : s + step] = np.minimum(r_single, r_links).min(axis=1)
        return cov, piece, meets, ratio

    def cell_in_ball(self, low: Any, high: Any, ball: CertifiedBall) -> tuple[bool, bool]:
        """Closed-form corner test (what the partition uses, margin and widening included):
        whether the box ``[low, high]`` (D,) lies in the single ball and in the per-link set."""
        lo = np.asarray(low, dtype=np.float64)[None]
        hi = np.asarray(high, dtype=np.float64)[None]
        forms = QuadraticForms(self.scenario.n_links, self._m)
        forms.append(ball.sets, ball.xi0, self.design)
        blo = lo[:, self._block] - self._pad[self._block]
        bhi = hi[:, self._block] + self._pad[self._block]
        fmax = forms.extrema(blo, bhi, False)[0][0, 0]  # (N,)
        lim = 1.0 - CONTAINMENT_MARGIN
        single = bool(forms.d2[0] > 0 and fmax.sum() <= lim * forms.d2[0])
        links = bool(forms.has_links[0] and np.all(fmax <= lim * forms.dl2[0]))
        return single, links

    def cell_in_ball_reference(self, low: Any, high: Any, ball: CertifiedBall) -> tuple[bool, bool]:
        """Generic corner test, the reference: evaluates :meth:`LinearDesign.psi` and
        :meth:`LinearDesign.psi_links` on all ``2^D`` corners of ``[low, high]`` (D <= 16)."""
        lo = np.asarray(low, dtype=np.float64)
        hi = np.asarray(high, dtype=np.float64)
        if self.dims > _REFERENCE_MAX_DIMS:
            raise ValueError(
                f"cell_in_ball_reference: 2^{self.dims} corners; at most {_REFERENCE_MAX_DIMS} dims"
            )
        corners = np.array(list(itertools.product((0, 1), repeat=self.dims)), dtype=bool)
        pts = np.where(corners, hi, lo)
        xi = self.to_xi(pts)
        single = bool(ball.delta > 0 and np.all(self.design.psi(xi, ball.xi0) <= ball.delta))
        links = False
        if ball.deltas is not None:
            links = bool(np.all(self.design.psi_links(xi, ball.xi0) <= ball.deltas))
        return single, links

    # -- incremental update -----------------------------------------------------------------------
    def _grow(self, need: int) -> None:
        cap = self._cov.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in _CELL_ARRAYS:
            arr = getattr(self, name)
            out = np.zeros((new, *arr.shape[1:]), dtype=arr.dtype)
            if name == "_cov":
                out[:] = -1
            out[:cap] = arr
            setattr(self, name, out)

    def _split_dim(self, rows: np.ndarray) -> np.ndarray:
        """The longest normalised side (fewest halvings, lowest index on ties) among the non-fixed
        dimensions. For cells made by :meth:`add` alone the split order therefore cycles through
        the dimensions and is a function of the depth."""
        lvl = self._lvl[rows][:, self._order].astype(np.int64)
        return self._order[np.argmin(lvl, axis=1)]

    def _splittable(self, rows: np.ndarray) -> np.ndarray:
        return self._depth(rows) < self.max_depth

    def _reclaim(self, need: int, protect: np.ndarray) -> np.ndarray:
        """Merge up to ``need`` pairs of sibling cells that are both uncertified (never a certified
        cell: the certified fraction is unchanged), deepest first, sparing the rows ``protect``.
        Returns ``protect`` renumbered after the compaction."""
        n = self._n
        depth = self._depth(slice(0, n))
        free = (self._cov[:n] < 0) & (depth > 0)
        free[protect] = False
        gone = np.zeros(n, dtype=bool)
        freed = 0
        while freed < need:
            rows = np.flatnonzero(free & ~gone)
            if rows.size < 2:
                break
            d = depth[rows]
            # the split that made each cell if it was made by add() alone (the last of the
            # longest-side cycle: the highest dimension among those halved most); any other
            # pair found below is a pair of dyadic siblings too (same levels, indices differing
            # in the last bit of dimension k), so merging it is always exact
            lv = self._lvl[rows][:, self._order].astype(np.int64)
            top = lv == lv.max(axis=1, keepdims=True)
            k = self._order[lv.shape[1] - 1 - np.argmax(top[:, ::-1], axis=1)]
            at = np.arange(rows.size)
            parent = self._idx[rows].copy()
            bit = parent[at, k] & 1
            parent[at, k] >>= 1
            key = (parent * self._hash[:-1]).sum(axis=1) + d * self._hash[-1]  # wraps: a hash
            order = np.lexsort((bit, key))
            a, b = order[:-1], order[1:]
            pair = (key[a] == key[b]) & (bit[a] == 0) & (bit[b] == 1) & (d[a] == d[b])
            pair &= np.all(parent[a] == parent[b], axis=1)  # hash collisions
            pair &= np.all(self._lvl[rows[a]] == self._lvl[rows[b]], axis=1)  # true siblings
            a, b = a[pair], b[pair]
            if a.size == 0:
                break
            pick = np.argsort(-d[a], kind="stable")[: need - freed]
            a, b = a[pick], b[pick]
            ra, rb, ka = rows[a], rows[b], k[a]
            self._lvl[ra, ka] -= 1
            self._idx[ra, ka] >>= 1
            self._hi[ra, ka] = self._hi[rb, ka]
            depth[ra] -= 1
            gone[rb] = True
            freed += ra.size
        if not gone.any():
            return protect
        keep = np.flatnonzero(~gone)
        for name in _CELL_ARRAYS:
            arr = getattr(self, name)
            arr[: keep.size] = arr[keep]
        self._n = int(keep.size)
        newpos = np.cumsum(~gone) - 1
        return newpos[protect]

    def add(self, ball: CertifiedBall, refine: bool = True) -> None:
        """Add a ball: certify the uncovered cells it contains and refine those it meets.

        Args:
            ball: the certified ball.
            refine: split the cells the ball meets (breadth first,
                ``docs/theory.md#dyadic-partition``);
                False: only certify the existing cells it contains (``O(M_u D)``; what the
                cell-driven synthesis uses, which splits cells itself with :meth:`split_cell`).

        Raises:
            ValueError: a ball for another number of links.
        """
        self._check_ball(ball)
        b = len(self._balls)
        self._balls.append(ball)
        self._forms.append(ball.sets, ball.xi0, self.design)
        self._boxp.append(b, ball, self.design, self.low, self.high)
        self._fraction = None
        # 1. mark: uncovered cells against the new ball only
        rows = np.flatnonzero(self._cov[: self._n] < 0)
        hull = ball.slice_hull(self.design, self.dims)
        self._bboxes.append(hull)
        if hull is None:
            return
        blo, bhi = hull
        self._grow_bboxes(b + 1)
        self._bb_lo[b], self._bb_hi[b] = blo, bhi
        lo, hi = self._boxes(rows)
        near = np.all((lo <= bhi) & (hi >= blo), axis=1)
        rows, lo, hi = rows[near], lo[near], hi[near]
        one = np.array([b])
        cov, piece, meets, ratio = self._classify(
            lo, hi, self._forms.select(slice(b, b + 1)), self._boxp.select(one)
        )
        hit = cov >= 0
        self._cov[rows[hit]] = b
        self._piece[rows[hit]] = piece[hit]
        if not refine:
            return
        keep = ~hit & meets
        front, score = rows[keep], ratio[keep]
        # 2. refine breadth first; children are tested against every ball
        splits_left = self.max_cells_per_ball
        reclaimed = False
        while front.size:
            ok = self._splittable(front)
            front, score = front[ok], score[ok]
            if front.size == 0 or splits_left <= 0:
                break
            depth = self._depth(front)
            level = depth == depth.min()
            want = min(int(level.sum()), splits_left)
            if self.max_cells - self._n < want and not reclaimed:
                # once per add, room for all the splits it may still make (one sort of the cells)
                front = self._reclaim(splits_left - (self.max_cells - self._n), front)
                reclaimed = True
            budget = min(want, self.max_cells - self._n)
            if budget <= 0:
                break
            now, later = front[level], front[~level]
            order = np.argsort(score[level], kind="stable")
            now = now[order[:budget]]
            splits_left -= now.size
            later_score = score[~level]
            k = now.size
            dim = self._split_dim(now)
            self._grow(self._n + k)
            new = np.arange(self._n, self._n + k)
            self._lvl[now, dim] += 1
            self._idx[now, dim] *= 2
            self._lvl[new] = self._lvl[now]
            self._idx[new] = self._idx[now]
            self._idx[new, dim] += 1
            self._cov[new] = -1
            mid = self.low[dim] + self._width[dim] * np.ldexp(
                self._idx[new, dim].astype(np.float64), -self._lvl[new, dim].astype(np.int64)
            )
            self._lo[new] = self._lo[now]
            self._hi[new] = self._hi[now]
            self._hi[now, dim] = mid
            self._lo[new, dim] = mid
            self._n += k
            kids = np.concatenate([now, new])
            lo, hi = self._boxes(kids)
            cov, piece, meets, ratio = self._classify(lo, hi, self._forms, self._boxp)
            self._cov[kids] = cov
            self._piece[kids] = piece
            more = (cov < 0) & meets
            front = np.concatenate([later, kids[more]])
            score = np.concatenate([later_score, ratio[more]])

    def _grow_bboxes(self, need: int) -> None:
        cap = self._bb_lo.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        lo = np.full((new, self.dims), np.inf)
        hi = np.full((new, self.dims), -np.inf)
        lo[:cap], hi[:cap] = self._bb_lo, self._bb_hi
        self._bb_lo, self._bb_hi = lo, hi

    # -- cells, for a caller that drives the partition (cell-driven synthesis) --------------------
    def uncovered_cells(self, k: int | None = None, exclude: Any = ()) -> np.ndarray:
        """Rows of the uncertified cells, largest first (smallest depth, then lowest row), at most
        ``k``, skipping the rows in ``exclude``. Rows are stable under :meth:`split_cell` and
        ``add(ball, refine=False)``; an ``add`` that refines may renumber them."""
        rows = np.flatnonzero(self._cov[: self._n] < 0)
        if len(exclude):
            rows = rows[~np.isin(rows, np.fromiter(exclude, dtype=np.int64))]
        order = np.argsort(self._depth(rows), kind="stable")
        rows = rows[order]
        return rows if k is None else rows[: int(k)]

    def cell_bounds(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (D,) of cell ``row``, in Init coordinates."""
        self._check_row(row)
        return self._lo[row].copy(), self._hi[row].copy()

    def cell_ball(self, row: int) -> int:
        """Index of the ball that certifies cell ``row`` (-1: uncertified)."""
        self._check_row(row)
        return int(self._cov[row])

    def cell_levels(self, row: int) -> np.ndarray:
        """Halvings (D,) of cell ``row`` per dimension: its volume is ``2^-sum`` of Init's."""
        self._check_row(row)
        return self._lvl[row].astype(np.int64)

    def _check_row(self, row: int) -> None:
        if not 0 <= int(row) < self._n:
            raise IndexError(f"Coverage: no cell {row} (the partition has {self._n})")

    def split_cell(self, row: int, halvings: Any) -> np.ndarray:
        """Split the uncertified cell ``row`` into ``2^sum(halvings)`` dyadic children, halving
        dimension ``d`` ``halvings[d]`` times, and test the children against every ball whose
        bounding box meets the cell (so neighbouring balls certify what they contain).

        The children are dyadic cells like every other (exact volumes, the same corner test),
        so the certified fraction stays an exact lower bound. Halvings of fixed dimensions, or
        beyond :data:`max_depth` per cell or 40 per dimension, are dropped.

        Args:
            row: the cell (from :meth:`uncovered_cells`).
            halvings: (D,) non-negative integers.

        Returns:
            The children's rows (the first is ``row`` itself); ``[row]`` when nothing is split.

        Raises:
            ValueError: a certified cell, bad ``halvings``, or no room (``max_cells``).
        """
        self._check_row(row)
        row = int(row)
        if self._cov[row] >= 0:
            raise ValueError(f"Coverage.split_cell: cell {row} is certified")
        h = np.asarray(halvings)
        if h.shape != (self.dims,) or not np.issubdtype(h.dtype, np.integer) or np.any(h < 0):
            raise ValueError(
                f"Coverage.split_cell: halvings must be ({self.dims},) non-negative integers"
            )
        h = np.where(self._active, h.astype(np.int64), 0)
        h = np.minimum(h, _MAX_LEVEL - self._lvl[row].astype(np.int64))
        room = self.max_depth - int(self._depth(np.array([row]))[0])
        while h.sum() > max(room, 0):
            h[int(np.argmax(h))] -= 1
        total = int(h.sum())
        if total == 0:
            return np.array([row])
        k = 1 << total
        if self._n + k - 1 > self.max_cells:
            raise ValueError(
                f"Coverage.split_cell: {k} children do not fit in max_cells = {self.max_cells}"
            )
        self._grow(self._n + k - 1)
        # child j's offset in dimension d: bits of j, dimension by dimension
        offs = np.zeros((k, self.dims), dtype=np.int64)
        j = np.arange(k)
        shift = 0
        for d in np.flatnonzero(h):
            offs[:, d] = (j >> shift) & ((1 << int(h[d])) - 1)
            shift += int(h[d])
        rows = np.concatenate([[row], np.arange(self._n, self._n + k - 1)])
        lvl = self._lvl[row].astype(np.int64) + h
        idx = (self._idx[row] << h) + offs
        self._lvl[rows] = lvl.astype(self._lvl.dtype)
        self._idx[rows] = idx
        self._n += k - 1
        self._lo[rows], self._hi[rows] = self._boxes_from_ints(rows)
        lo, hi = self._boxes(rows)
        nb = len(self._balls)
        near = np.flatnonzero(
            np.all(
                (self._bb_lo[:nb] <= hi.max(axis=0)) & (self._bb_hi[:nb] >= lo.min(axis=0)),
                axis=1,
            )
        )
        self._cov[rows] = -1
        self._piece[rows] = 0
        if near.size:
            cov, piece, _, _ = self._classify(
                lo, hi, self._forms.select(near), self._boxp.select(near)
            )
            self._cov[rows] = np.where(cov >= 0, near[np.maximum(cov, 0)], -1)
            self._piece[rows] = piece
        self._fraction = None
        return rows

    # -- the two fractions ------------------------------------------------------------------------
    def certified_fraction(self) -> float:
        """Volume fraction of Init proven covered: the dyadic cells certified inside one piece of
        one ball. A lower bound (exact sum, rounded down); 1.0 exactly when the root is certified.
        """
        if self._fraction is None:
            covered = self._cov[: self._n] >= 0
            if not covered.any():
                self._fraction = 0.0
            else:
                counts = np.bincount(self._depth(np.flatnonzero(covered)))
                top = counts.shape[0] - 1
                num = sum(int(c) << (top - d) for d, c in enumerate(counts) if c)
                exact = Fraction(num, 1 << top)
                f = num / (1 << top)
                if Fraction(f) > exact:
                    f = math.nextafter(f, 0.0)
                self._fraction = float(f)
        return self._fraction

    def certified_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (K, D) of the certified cells, in Init coordinates."""
        rows = np.flatnonzero(self._cov[: self._n] >= 0)
        return self._boxes(rows)

    def cells(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every cell: lows, highs (M, D) and the covering ball's index (M,) (-1: uncertified)."""
        lo, hi = self._boxes(slice(0, self._n))
        return lo.copy(), hi.copy(), self._cov[: self._n].copy()

    def _uncovered_weighted(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = np.flatnonzero(self._cov[: self._n] < 0)
        lo, hi = self._boxes(rows)
        return lo, hi, np.exp2(-self._depth(rows).astype(np.float64))

    def _report_extra(self) -> dict[str, Any]:
        return {
            "n_cells": self._n,
            "n_certified_cells": int((self._cov[: self._n] >= 0).sum()),
        }
