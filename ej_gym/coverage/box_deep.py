"""The deep counts of a box coverage: an uncovered box left whole is counted against every certified
box subtracted so far (:func:`~ej_gym.coverage.box_union.covered_lower_bound`, a proven lower bound
of its covered volume), first counts and recounts chosen by a deterministic policy, made after each
ball or deferred to run beside synthesis' workers, in threads whose results are applied in order
(``docs/theory.md#deep-counts``). :class:`BoxDeepCounts` is a part of
:class:`~ej_gym.coverage.boxes.BoxCoverage`, not a coverage of its own.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ej_gym.coverage.box_kernels import SMALLEST as _SMALLEST
from ej_gym.coverage.box_kernels import TINY as _TINY
from ej_gym.coverage.box_kernels import count_box
from ej_gym.coverage.box_rows import BoxRows

__all__ = ["BoxDeepCounts"]

_DEEP_GROWTH_LEFT = 0.1  # the counts after a ball grow as this over the share of Init not proven
_DEEP_SHARE = 1e-4  # slabs below this share of the counted box are left uncounted
_DEEP_AGAIN = 8  # a deep-counted box is counted again once this many certified boxes met it
_DEEP_FILL = 0.9  # new boxes are deep-counted once the uncovered boxes fill this share of the cap


class BoxDeepCounts(BoxRows):
    """The deep counts, a part of :class:`~ej_gym.coverage.boxes.BoxCoverage` (see the module
    docstring; the options are :class:`~ej_gym.coverage.boxes.BoxCoverage`'s).

    Attributes:
        deep_boxes, deep_nodes, deep_per_add, deep_new_share, deep_work_per_add, deep_growth,
            deep_threads: the options, defaults resolved.
        defer_deep: when True, :meth:`~ej_gym.coverage.boxes.BoxCoverage.add` adds its deep
            counts to ``deep_pending`` and their budget to ``deep_work_pending`` for
            :meth:`deepen_pending`.
    """

    deep_boxes: int
    deep_nodes: int
    deep_per_add: int
    deep_new_share: float
    deep_work_per_add: float
    deep_growth: float
    deep_threads: int
    defer_deep: bool
    deep_pending: int
    deep_work_pending: float
    _n_deep: int
    _n_deep_counts: int
    _deep_work: float
    _deep_leaf: dict[int, tuple[np.ndarray, np.ndarray]]
    _clo: np.ndarray
    _chi: np.ndarray
    _nc: int

    @property
    def n_deep_boxes(self) -> int:
        """How many uncovered boxes are deep-counted."""
        return int(self._n_deep)

    def deep_counts_per_add(self) -> int:
        """The deep counts that :meth:`add` would make after a ball now: ``deep_per_add``
        times ``g = min(deep_growth, max(1, 0.1 / (1 - f)))``, rounded up, with ``f`` the
        certified fraction (``g = deep_growth`` once ``f = 1``). A policy
        (``docs/theory.md#deep-counts``)."""
        return self._deep_round()[0]

    def _deep_round(self) -> tuple[int, float]:
        """The deep counts after a ball and their budget (:meth:`deep_counts_per_add`; the
        budget grows by the same factor)."""
        if self.deep_growth == 1.0 or self.deep_per_add == 0:
            return self.deep_per_add, self.deep_work_per_add
        left = 1.0 - self.certified_fraction()
        g = self.deep_growth
        if left > 0.0:
            g = min(g, max(1.0, _DEEP_GROWTH_LEFT / left))
        return math.ceil(self.deep_per_add * g), self.deep_work_per_add * g

    def _record_certified(self, clo: np.ndarray, chi: np.ndarray) -> None:
        if self._nc == self._clo.shape[0]:
            self._clo = np.concatenate([self._clo, np.zeros_like(self._clo)])
            self._chi = np.concatenate([self._chi, np.zeros_like(self._chi)])
        self._clo[self._nc], self._chi[self._nc] = clo, chi
        self._nc += 1

    def subtracted_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (n, D) of every certified box subtracted so far, in order: each lies
        in one ball's certified set, and the certified pieces, credits and deep counts are all
        inside their union."""
        return self._clo[: self._nc].copy(), self._chi[: self._nc].copy()

    def _deep_count(
        self, row: int, depth: tuple[int, float] | None = None
    ) -> tuple[float, np.ndarray, np.ndarray, float, float, int]:
        """:func:`~ej_gym.coverage.box_union.covered_lower_bound` of uncovered box ``row`` against
        every certified box subtracted so far: ``(bound, leaf_lo, leaf_hi, leaf_vol, work, met)``,
        with ``met`` the certified boxes that meet the box and ``work`` the count's cost in box
        tests: ``met`` times the nodes cut (each at least 1), a deterministic measure that
        tracks its time. ``depth``: the nodes and the least slab share (default ``deep_nodes``
        and ``1e-4``). It reads the coverage and changes nothing, so counts of several boxes
        may run at once."""
        nodes, share = (self.deep_nodes, _DEEP_SHARE) if depth is None else depth
        bound, leaf_lo, leaf_hi, leaf_vol, cut, met = count_box(
            self._clo, self._chi, self._nc, self._ulo[:, row].copy(), self._uhi[:, row].copy(),
            self._active, self._width, self._whigh, nodes, share,
        )  # fmt: skip
        work = float(max(int(met), 1) * max(int(cut), 1))
        return float(bound), leaf_lo, leaf_hi, float(leaf_vol), work, int(met)

    def _deep_counts(
        self, rows: np.ndarray, budget: float, depth: tuple[int, float] | None = None
    ) -> Iterator[tuple[int, tuple[float, np.ndarray, np.ndarray, float, float, int]]]:
        """The deep counts of ``rows`` at ``depth`` in order, ``(row, count)``, up to the one
        whose work brings the sum to ``budget`` (:meth:`_deep_count`). With ``deep_threads``
        above 1 they are made that many at a time, in chunks (the whole list when there is no
        budget); the counts a budget leaves out of a chunk are dropped, so what is returned does
        not depend on the threads."""
        order = [int(r) for r in rows]
        threads = min(self.deep_threads, len(order))
        spent = 0.0
        if threads <= 1:
            for r in order:
                if spent >= budget:
                    return
                count = self._deep_count(r, depth)
                spent += count[4]
                yield r, count
            return
        chunk = len(order) if math.isinf(budget) else 4 * threads
        with ThreadPoolExecutor(threads, thread_name_prefix="coverage-deep-count") as pool:
            for start in range(0, len(order), chunk):
                part = order[start : start + chunk]
                counts = pool.map(self._deep_count, part, [depth] * len(part))
                for r, count in zip(part, counts, strict=True):
                    if spent >= budget:
                        return
                    spent += count[4]
                    yield r, count

    def _deepen(self, k: int, budget: float = math.inf) -> None:
        """Deep-count up to ``k`` uncovered boxes (a policy, ``docs/theory.md#deep-counts``): the
        boxes that await a recount, then ``deep_new_share`` of the rest for new boxes and the others
        for recounts (the two interleaved in proportion), in that order while the work of the counts
        made is below ``budget`` (box tests, :meth:`_deep_count`; the count that reaches it is the
        last). A box deep-counted the first time keeps the larger of its deep count and its credits'
        bound as its bound and drops its credits; a box counted again keeps the larger of its old
        and new counts (the union of the certified boxes only grows, so both hold)."""
        m = self._nu
        if k <= 0 or self.deep_boxes == 0 or m == 0 or self._nact == 0:
            return
        # new boxes only once the cap binds: before, subtractions count everything exactly
        open_ = self._n_deep < self.deep_boxes and m >= _DEEP_FILL * self.max_boxes
        if not open_ and self._n_deep == 0:
            return
        deep = self._ufrozen[:m]
        left = self._unproven(slice(0, m))
        fresh = np.where(~deep & open_, left, -np.inf)
        # first the boxes demonstrated from (awaiting their recount), then a share of the counts
        # for new boxes and the rest for recounts, either taking what the other leaves. The
        # recounts go by the gain expected per work: the volume left times the share of the box
        # that the certified boxes met since its last count cover (their intersections' volumes
        # summed, at most 1), over the certified boxes that meet it now (a count's cost)
        wait = deep & self._uwait[:m]
        first = self._top(np.where(wait, left, 0.0), k) if wait.any() else np.empty(0, np.int64)
        k -= first.size
        again = self._recount_scores(left, deep & ~wait, _DEEP_AGAIN)
        picks = [self._top(fresh, k), self._top(again, k)] if k > 0 else [first[:0], first[:0]]
        n_new = min(picks[0].size, max(k - picks[1].size, math.ceil(k * self.deep_new_share)))
        new, again_rows = picks[0][:n_new], picks[1][: k - n_new]
        # the two kinds interleaved in proportion, so that a budget that ends the counts early
        # keeps the share
        keys = np.concatenate([
            (np.arange(new.size) + 0.5) / max(new.size, 1),
            (np.arange(again_rows.size) + 0.5) / max(again_rows.size, 1),
        ])  # fmt: skip
        mixed = np.concatenate([new, again_rows])[np.argsort(keys, kind="stable")]
        self._count_rows(np.concatenate([first, mixed]), budget)

    def _count_rows(
        self, rows: np.ndarray, budget: float, depth: tuple[int, float] | None = None
    ) -> None:
        """Deep-count the uncovered boxes ``rows`` (distinct) in order while the work of the
        counts made is below ``budget`` (:meth:`_deepen`), at ``depth`` (:meth:`_deep_count`),
        and keep each one's bound."""
        counts = self._deep_counts(rows, budget, depth)
        for r, (bound, leaf_lo, leaf_hi, leaf_vol, work, met) in counts:
            self._n_deep_counts += 1
            self._deep_work += work
            box_id = int(self._uid[r])
            if self._ufrozen[r]:
                self._udeep[r] = max(self._udeep[r], bound)
            else:
                if self._n_deep >= self.deep_boxes:
                    continue
                self._udeep[r] = max(bound, float(self._credit_bounds(np.array([r]))[0]))
                self._ufrozen[r] = True
                self._kvol[:, r] = 0.0
                self._kover[r] = 0.0
                self._kball[:, r] = -1
                self._kkind[:, r] = -1
                self._n_deep += 1
            self._udirty[r] = 0
            self._unew[r] = 0.0
            self._umet[r] = met
            self._unodes[r] = self.deep_nodes if depth is None else depth[0]
            self._uwait[r] = False
            if leaf_vol > 0.0:
                self._deep_leaf[box_id] = (leaf_lo, leaf_hi)
            else:
                self._deep_leaf.pop(box_id, None)
            self._fraction = None

    def _recount_scores(self, left: np.ndarray, eligible: np.ndarray, least: int) -> np.ndarray:
        """The recount order (a policy, ``docs/theory.md#deep-counts``) of the first ``m =
        left.size`` rows: for the ``eligible`` ones that at least ``least`` certified boxes met
        since their last count and with volume ``left`` not proven covered, the gain expected per
        work (positive), else 0."""
        m = left.size
        dirty = self._udirty[:m]
        share = np.minimum(1.0, self._unew[:m] / np.maximum(self._uvol[:m], _TINY))
        gain = left * share / (self._umet[:m] + dirty + 1.0)
        due = eligible & (dirty >= least) & (left > 0.0)
        return np.where(due, np.maximum(gain, _SMALLEST), 0.0)  # the due ones stay positive

    def recount(self, k: int) -> int:
        """Recount up to ``k`` deep-counted boxes that any certified box met since their last
        count, in the recount order of :meth:`deepen` (the gain expected per work), without its
        threshold of certified boxes met, and return how many were counted (0 once none is
        due). Each keeps the larger of its old and new counts. For the end of a run: the boxes
        that certified boxes met since their count often hold covered volume not yet proven.

        Raises:
            ValueError: ``k`` not an integer >= 0.
        """
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"Coverage.recount: k must be an integer >= 0, got {k!r}")
        m = self._nu
        if k == 0 or self._n_deep == 0 or m == 0:
            return 0
        score = self._recount_scores(self._unproven(slice(0, m)), self._ufrozen[:m], 1)
        rows = self._top(score, int(k))
        self._count_rows(rows, math.inf)
        return int(rows.size)

    def count_deeper(self, k: int, nodes: int, min_share: float = 0.0) -> int:
        """Count again, each with up to ``nodes`` nodes and slabs down to ``min_share`` of the
        box, up to ``k`` of the uncovered boxes with the most volume not proven covered: the
        deep-counted ones, and while fewer than ``deep_boxes`` are, the credited ones (which
        then become deep-counted), leaving out those whose last count had at least ``nodes``
        nodes and that no certified box met since. Each keeps the larger of its old and new
        bounds (both hold: the union of the certified boxes only grows), so the certified
        fraction never falls. Returns how many were counted (0 once none is left).

        For the end of a run: a count of :attr:`deep_nodes` nodes with slabs down to ``1e-4``
        of the box proves only part of what the certified boxes cover in a box at 20 links
        (many thin slabs are left uncounted), and a count of ten times the nodes with slabs
        down to ``1e-6`` proves most of the rest, at several times the cost. The order and
        the depth are policy; every count is the proven lower bound of
        :func:`~ej_gym.coverage.box_union.covered_lower_bound`.

        Raises:
            ValueError: ``k`` or ``nodes`` not an integer (``>= 0``, ``>= 1``), or ``min_share``
                not in ``[0, 1)``.
        """
        for name, value, least in (("k", k, 0), ("nodes", nodes, 1)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
                raise ValueError(
                    f"Coverage.count_deeper: {name} must be an integer >= {least}, got {value!r}"
                )
        if not (
            isinstance(min_share, float | int)
            and not isinstance(min_share, bool)
            and 0.0 <= float(min_share) < 1.0
        ):
            raise ValueError(
                f"Coverage.count_deeper: min_share must be in [0, 1), got {min_share!r}"
            )
        m = self._nu
        if k == 0 or m == 0 or self.deep_boxes == 0 or self._nact == 0:
            return 0
        left = self._unproven(slice(0, m))
        deep = self._ufrozen[:m]
        eligible = deep & ((self._unodes[:m] < nodes) | (self._udirty[:m] > 0))
        if self._n_deep < self.deep_boxes:
            eligible |= ~deep & (self._kvol[:, :m] > 0.0).any(axis=0)
        rows = self._top(np.where(eligible, left, 0.0), int(k))
        if self._n_deep + int((~deep[rows]).sum()) > self.deep_boxes:
            free = self.deep_boxes - self._n_deep
            new = np.flatnonzero(~deep[rows])
            rows = np.delete(rows, new[free:])
        self._count_rows(rows, math.inf, (int(nodes), float(min_share)))
        return int(rows.size)

    def deep_counts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The deep-counted uncovered boxes: lows and highs (K, D), the lower bound of each
        one's covered volume fraction of Init (K,), and their ids (K,)."""
        rows = np.flatnonzero(self._ufrozen[: self._nu])
        return (
            self._ulo[:, rows].T.copy(),
            self._uhi[:, rows].T.copy(),
            self._udeep[rows].copy(),
            self._uid[rows].copy(),
        )

    def deepen_pending(self) -> None:
        """Make the deep counts that :meth:`add` deferred (``defer_deep``), within the work
        budget the deferred adds brought (``deep_work_pending``; what it leaves is dropped):
        synthesis runs them in a thread while the workers demonstrate the next round, so that
        they cost no wall time of their own (the coverage is not touched meanwhile)."""
        k, self.deep_pending = self.deep_pending, 0
        budget, self.deep_work_pending = self.deep_work_pending, 0.0
        self._deepen(k, budget)

    def deepen(self, k: int | None = None) -> None:
        """Deep-count up to ``k`` more uncovered boxes now (default ``deep_boxes``), as
        :meth:`add` does with ``deep_per_add`` after each ball (``docs/theory.md#deep-counts``); for
        example once at the end of a synthesis."""
        self._deepen(self.deep_boxes if k is None else int(k))

    def is_deep_counted(self, box_id: int) -> bool:
        """Whether uncovered box ``box_id`` is deep-counted (never cut or split again)."""
        return bool(self._ufrozen[self._row(box_id)])

    def await_recount(self, box_id: int) -> None:
        """Deep-counted box ``box_id`` was demonstrated from: count it again before any other
        count, and leave it out of ``uncovered_ids(skip_negative_tags=True)`` until then (its
        start region is that count's largest uncovered part).

        Raises:
            KeyError: no uncovered box with that id.
            ValueError: the box is not deep-counted.
        """
        r = self._row(box_id)
        if not self._ufrozen[r]:
            raise ValueError(f"Coverage.await_recount: box {box_id} is not deep-counted")
        self._uwait[r] = True

    def awaits_recount(self, box_id: int) -> bool:
        """Whether deep-counted box ``box_id`` waits for the recount :meth:`await_recount`
        asked for."""
        return bool(self._uwait[self._row(box_id)])
