"""Coverage of ``Init`` as an exact disjoint union of boxes: every certified box subtracted whole.

:class:`BoxCoverage` is what ``Coverage(scenario)`` builds by default (``method="boxes"``). The
part of Init not yet proven covered is kept as disjoint axis-aligned boxes (the *uncovered
boxes*); adding a ball subtracts each of its certified boxes from them, and what is cut away is
kept as *certified pieces*, each inside one certified box of one ball. Nothing of a certified box
is lost (the dyadic partition of :mod:`ej_gym.coverage.base` counts a cell only when it fits in one
ball's piece, losing up to ``2^D`` of its volume, and a cell straddling two balls not at all).

Init coordinates are those of :mod:`ej_gym.coverage.base`: ``z = q`` (N,) at rest, ``z = (q, dq)``
(2N,) with a velocity box, linear coordinates ``xi = (z, 0)``. Dimensions with ``low == high``
are *fixed*: every box has exactly that value there, volumes are measured in the others.

The certified boxes of a ball (:func:`certified_boxes`), each a separate subtraction, the largest
first, are its sets' proven Init-slice boxes
(:meth:`~ej_gym.certificates.sets.CertifiedSet.slice_boxes`): for the built-in kinds the
Init-slice box itself, the largest box inscribed in the per-link set, and boxes inscribed in the
single ball (with ``single_cross``, on by default up to 6 non-fixed Init dimensions, also one
elongated along each link: more of the ball, at the cost of more fragmentation), each proven
inside its set by the corner test (:mod:`ej_gym.certificates.sets.quadratic`).

Subtraction. Adding a certified box ``C`` finds the uncovered boxes ``U`` it overlaps with
positive volume (strictly overlapping intervals in every non-fixed dimension, ``C`` containing
the fixed value in every fixed one). The test is vectorised and filtered dimension by dimension,
the narrowest dimension of ``C`` (relative to Init) first: each pass keeps only the candidates
left, so the cost is one pass over the uncovered boxes plus passes over ever fewer of them (the
uncovered boxes are stored by dimension, (D, M), so each pass reads one contiguous row).
Each overlapped ``U`` is replaced by ``U minus C`` cut by guillotine at ``C``'s own faces, dimension
after dimension in the same order: the slab of the current remainder below ``C.lo_d`` (when
``U.lo_d < C.lo_d``) and the one above ``C.hi_d``, then the remainder is clamped to
``[C.lo_d, C.hi_d]``: at most 2 pieces per dimension, at most ``2 D`` in all, and the final
remainder ``U ∩ C`` is the certified piece. Exactness: every cut coordinate is *copied* from
``C``'s bounds (or ``U``'s), never computed, so the two sides of each cut share the identical
float: the pieces are closed boxes whose interiors are pairwise disjoint and whose union is ``U``,
exactly, in real arithmetic. (A computed coordinate, ``C.lo - eps`` or a midpoint rounded twice,
could leave a gap or an overlap of rounding size.) The same holds for :meth:`BoxCoverage.split_box`,
which halves a box at one float ``mid`` strictly inside it, used by both halves. By induction the
uncovered boxes and the certified pieces partition Init exactly at all times, and every certified
piece lies in the certified box it was cut from.

The certified fraction is ``1 - sum(uncovered volumes) / vol(Init)``, rounded down by the
following rigorous bound (``u = 2^-53`` the unit roundoff, ``D'`` the non-fixed dimensions,
``M`` the uncovered boxes). Per box and dimension the normalised width is bounded above by
``r_d = up(up(hi_d - lo_d) / down(W_d))`` (``W_d = high_d - low_d`` of Init; ``up``/``down`` one
``nextafter`` step from the round-to-nearest result, which brackets the exact value). The
float product ``p`` of the ``D'`` factors (``D' - 1`` multiplications, each with relative error
``<= u`` and, under gradual underflow, absolute error ``<= 2^-1075``; all factors ``<= 1 + 4u``)
satisfies ``exact <= (p + D' 2^-1074)(1 + 2 D' u)`` (as ``(1 - u)^-k <= 1 + 2ku`` for
``ku <= 1/2``); the stored box volume ``v`` is that, computed and rounded up. The sum ``s`` of the
``M`` nonnegative ``v`` (any order: each term takes part in at most ``M - 1`` additions) satisfies
``exact <= s / (1 - gamma_{M-1}) <= s (1 + 2 M u)`` (Higham, ``gamma_k = ku / (1 - ku)``,
``Mu <= 1/4``); the uncovered bound is that, rounded up, and the fraction is ``1`` minus it,
checked against the exact rational difference and stepped down when the float exceeds it. So the
reported fraction never exceeds the exact volume fraction of the certified pieces, which never
exceeds the covered fraction. The loss is below ``1e-9`` relative to the uncovered volume for
``M <= 10^6``.

Skipped subtractions and credits. At most ``max_boxes`` uncovered boxes (default ``10^6``, or
fewer where their arrays would take more than 256 MiB: about ``1.5 x 10^5`` at 20 dimensions).
When subtracting ``C`` from all the boxes it overlaps would exceed it, the boxes that ``C``
contains whole or cuts into one piece (no growth) are always subtracted, and of the others those
with the largest intersection volume, as many as fit; the rest stay whole (counted in
``report()["n_capped_subtractions"]``). In many dimensions a certified box that overlaps an
uncovered box only partly cuts it into up to ``2 D`` slabs; with ``min_gain > 0`` (the default:
0 up to 6 non-fixed dimensions, 0.5 up to 12, 0.1 beyond) a subtraction that would make more
boxes for less than
``min_gain`` of the box's volume is skipped too (``report()["n_skipped_subtractions"]``), so the
uncovered boxes stay few and large. A box ``U`` left whole keeps a *credit*: the intersection
``K = U ∩ C``, whose coordinates are copied from ``U`` and ``C`` (so ``K`` lies exactly inside
both). Each uncovered box holds up to ``max_credits`` credits (default 4) ``K_1, ..., K_S``, and
is counted covered by at least the degree-2 Bonferroni bound of their union,

    ``vol(K_1 ∪ ... ∪ K_S) >= sum_s vol(K_s) - sum_{s < t} vol(K_s ∩ K_t)``

(inclusion-exclusion truncated after the pairs: a point in exactly ``j >= 1`` of the ``K_s``
counts ``j - j (j - 1) / 2 <= 1`` on the right and 1 on the left; for ``S = 2`` it is the union
exactly). It holds for any set of boxes, so which credits a box keeps is a policy: a new ``K``
takes a free slot when its volume exceeds its overlaps with the present credits, or, in a full
box, replaces the credit whose own share (its volume less its overlaps with the others) is
smallest when that raises the bound. Every ``K_s`` lies in a certified set and in ``U``; the
uncovered boxes are pairwise disjoint and disjoint from the certified pieces, so the bounds of
different boxes add, and the pieces together with the credited volume are proven covered. When
``U`` is later cut (by a subtraction or :meth:`BoxCoverage.split_box`), each new box ``P``
inherits ``K_s ∩ P`` of every credit (copied coordinates again; an empty one frees its slot);
what the credits had inside the subtracted box is then part of a certified piece, so nothing is
counted twice. The uncovered boxes are ranked by their volume less their credited bound, and a
demonstration from ``U`` starts outside its credits (:meth:`BoxCoverage.start_point`).

The credited volume is bounded below by the mirror of the argument above: per box and
dimension ``r_d = down(down(hi_d - lo_d) / up(W_d))`` is at most the exact normalised width; the
float product ``p`` of the ``D'`` factors satisfies ``exact >= (p - D' 2^-1074)(1 + u)^-D' >=
(p - D' 2^-1074)(1 - 2 D' u)`` (each of the ``D' - 1`` products is ``x (1 + e) + n``,
``|e| <= u``, ``|n| <= 2^-1075``, and every factor is at most 1); the stored credit is that,
computed and rounded down, and 0 for an empty intersection (an empty slot). The float sum ``c``
of the ``S M`` stored credits satisfies ``exact >= c / (1 + gamma_{S M - 1}) >= c (1 - 2 S M u)``,
rounded down. Each pairwise intersection ``K_s ∩ K_t`` (copied coordinates: exact) is bounded
above like an uncovered box, and exactly 0 when empty (``hi_d <= lo_d`` in some non-fixed
dimension); per box the float sum of its ``S (S - 1) / 2`` pair bounds is multiplied by
``1 + 2 S (S - 1) u / 2`` and rounded up, and the sum ``o`` of those over the ``M`` boxes by
``1 + 2 M u``, rounded up. The fraction is ``1 - unc + cred - over``, checked against the exact
rational value and stepped down until it does not exceed it. Memory is about
``(16 D (S + 1) + 13 S + 28)`` bytes per uncovered box (its bounds and its credits') and
``(16 D + 5)`` per recorded piece.

Dust. In many dimensions most pieces of a cut are thin slabs of negligible volume that fill the
cap, so that the large boxes can no longer be cut. With ``dust > 0`` (default: 0 up to 12
non-fixed Init dimensions, ``10^-8`` of Init's volume beyond) a new piece whose volume bound is
below ``dust`` is left uncovered for good: it is not stored among the uncovered boxes, its credits
are dropped, and its volume bound is added to the dust total (the float sum ``s`` of the ``k``
bounds of one cut as ``s (1 + 2 k u)``, rounded up, then added to the total and rounded up:
each step is at least the exact value). The fraction is then
``1 - unc - dust + cred - over``, checked against the exact rational value and stepped down as
above. The dust boxes, the uncovered boxes and the certified pieces partition Init exactly (the
pieces of each cut are, and dust boxes are never cut again), and the dust is recorded for tests
and plots up to ``max_pieces`` boxes (:meth:`BoxCoverage.dust_boxes`,
``report()["dust_complete"]``). The certified pieces are kept for tests and plots up to
``max_pieces`` (default ``2 x 10^5``); beyond it they are no longer recorded (the uncovered boxes,
the credits and the fraction are unaffected; ``report()["pieces_complete"]`` says so).

Deep counts. Once the cap binds, the boxes left whole hold most of the volume not yet proven
covered, though the union of the many certified boxes that meet each one covers far more of it
than its few credits prove (at 20 links about 0.89 of their volume against 0.75 credited). With
``deep_boxes > 0`` (default: 0 up to 12 non-fixed Init dimensions, 65536 beyond), after each ball,
once the uncovered boxes fill 0.9 of the cap, up to ``deep_per_add`` (default 32) boxes are
*deep-counted*: :func:`~ej_gym.coverage.box_union.covered_lower_bound` of the box against every
certified box subtracted so far (best-first guillotine within the box, at most ``deep_nodes`` nodes
cut, default 300: a rigorous lower bound of its covered volume fraction, proven in that module). The
boxes counted (a policy) are first the deep-counted boxes demonstrated from
(:meth:`BoxCoverage.await_recount`), then, either taking what the other leaves, a share
``deep_new_share`` (default 0.25) for the boxes not yet deep-counted with the most volume not
yet proven covered (while fewer than ``deep_boxes`` are deep-counted), and the rest for the
deep-counted boxes that at least 8 certified boxes met since their last count, by the gain
expected per work: that volume times the share of the box that those certified boxes cover
(the plain float volumes of their intersections with it summed, at most 1), over the number
of certified boxes that meet it (those at its last count plus those since, each count's cost
growing with them). With ``deep_work_per_add`` (default ``inf``: none) the
counts after a ball also share a budget of that many box tests (a count costs the certified
boxes that meet its box times the nodes it cuts, each at least 1, a deterministic measure that
tracks its time): they are made in that order, the new boxes and the recounts interleaved in
proportion, until the budget is spent (the count that spends it is the last). Early in a run a
count meets few certified boxes and all ``deep_per_add`` fit; later fewer do. With
``deep_growth > 1`` the counts after a ball grow as the part of Init not proven covered shrinks:
``deep_per_add`` times ``g = min(deep_growth, max(1, 0.1 / (1 - f)))``, rounded up (a budget
grows by the same ``g``), with ``f`` the certified fraction once the ball's boxes are subtracted
(``deep_growth`` 8: 32 counts per ball up to ``f = 0.9``, 64 at 0.95, 256 from 0.9875). Near the
end a demonstration adds little that is new while the recounts prove volume that is covered
already but not yet proven; ``f`` depends on the balls added alone, so the counts stay
deterministic. The default is 1 (no growth): at 20 links, growth 8 proved more at the same balls
but, in a synthesis run on one machine, no more per second than the fixed counts, whose
demonstrations it slows. A box deep-counted the first time takes the larger of its count and
its credits' bound (the float sum ``c`` of its credits times ``1 - 2 S u``, rounded down, less
its stored pair bound, rounded down) and drops its credits; counted again, it keeps the larger
of the old and the new count (the union of the certified boxes only grows, so each holds). A
deep-counted box is never cut, credited or split again: it stays one uncovered box of the
partition, and the certified boxes that meet it are only taken into its next count. Its start
region is the largest part of it the count found outside every certified box; once demonstrated
from, it waits for its recount (left out of the proposals) and then offers the new count's
largest uncovered part. The fraction is
``1 - unc - dust + cred - over + deep``, with ``deep`` the float sum ``e`` of the ``M`` boxes'
counts (0 for the others) times ``1 - 2 M u``, rounded down, checked against the exact rational
value and stepped down as above. With ``defer_deep`` (which synthesis sets) :meth:`add` only
adds its counts to ``deep_pending``, and :meth:`deepen_pending` makes them: synthesis runs it
in a thread while the workers demonstrate the next round, so the counts cost little wall time;
the work and its order are the same whatever the timing. A count (the filter of the certified
boxes that meet the box, then the count) is compiled without the interpreter lock and reads the
coverage without changing it, so ``deep_threads`` counts (default 2) run at once, and their
results are applied in order: any number of threads gives the same coverage.

Cost. One :meth:`BoxCoverage.add` makes one ``O(M)`` filtering pass, for the hull of the
ball's boxes; each box is then tested against those candidates only (renumbered through the
cuts: the pieces of a cut box join them, a box moved to fill a hole keeps its candidacy), plus
``O(K D)`` for the ``K`` overlapped boxes and their ``<= 2 D K`` pieces. At 10 links with
``10^5`` uncovered boxes a few milliseconds on the 2-core development machine
(``scripts/bench.py``, coverage table).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from fractions import Fraction
from typing import Any

import numba
import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.sets import kind_code
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.box_union import covered_lower_bound
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import Scenario

__all__ = [
    "BoxCoverage",
    "box_add_benchmark",
    "certified_boxes",
    "meeting_boxes",
    "overlapping_rows",
]


_U = 2.0**-53
_TINY = 2.0**-1074
_SMALLEST = 2.0**-1022  # the smallest normal float
_CROSS_MAX_DIMS = 6  # the single ball's elongated boxes by default up to this many Init dims
# default min_gain by non-fixed Init dimensions: (up to this many, min_gain), the last beyond
_MIN_GAINS = ((_CROSS_MAX_DIMS, 0.0), (12, 0.5), (None, 0.1))
_BOX_MEMORY = 256 * 2**20  # default max_boxes: the uncovered boxes' arrays within this, bytes
_MAX_CREDITS = 4  # default credits per uncovered box
# default dust by non-fixed Init dimensions: (up to this many, dust), the last beyond
_DUSTS = ((12, 0.0), (None, 1e-8))
# default deep_boxes by non-fixed Init dimensions: (up to this many, deep_boxes), the last beyond
_DEEP_BOXES = ((12, 0), (None, 65536))
_DEEP_NODES = 300  # default deep_nodes: nodes cut per deep count
_DEEP_PER_ADD = 32  # default deep_per_add: deep counts after each ball
_DEEP_WORK_PER_ADD = math.inf  # default deep_work_per_add: no budget
_DEEP_GROWTH = 1.0  # default deep_growth: the counts after a ball do not grow
_DEEP_GROWTH_LEFT = 0.1  # they grow as this over the share of Init not proven covered
_DEEP_SHARE = 1e-4  # slabs below this share of the counted box are left uncounted
_DEEP_AGAIN = 8  # a deep-counted box is counted again once this many certified boxes met it
_DEEP_NEW_SHARE = 0.25  # the share of the deep counts (after the waiting boxes) for new boxes
_DEEP_FILL = 0.9  # new boxes are deep-counted once the uncovered boxes fill this share of the cap
_DEEP_THREADS = 2  # default deep_threads (at most the CPUs): threads that make the deep counts
_CREDIT_WORTH = 0.01  # a credit joins others only when it holds this share of its box
# the per-row arrays of the uncovered boxes, the row the last axis: bounds (D, cap), one value
# per box (cap,), the credits' bounds (S, D, cap) and values (S, cap)
_ROWS: tuple[str, ...] = ("_ulo", "_uhi", "_uvol", "_uid", "_utag")
_ROWS += ("_klo", "_khi", "_kvol", "_kball", "_kkind", "_kover", "_udeep", "_ufrozen", "_udirty")
_ROWS += ("_uwait", "_unew", "_umet", "_unodes")


def _up(x: np.ndarray | float) -> Any:
    return np.nextafter(x, np.inf)


def _down(x: np.ndarray | float) -> Any:
    return np.nextafter(x, -np.inf)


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


@numba.njit(cache=True)
def overlapping_rows(
    ulo: np.ndarray,
    uhi: np.ndarray,
    rows: np.ndarray,
    clo: np.ndarray,
    chi: np.ndarray,
    order: np.ndarray,
) -> np.ndarray:
    """The entries of ``rows`` whose box ``[ulo[:, r], uhi[:, r]]`` (bounds by dimension,
    (D, cap)) overlaps ``[clo, chi]`` with positive volume in the dimensions ``order``:
    ``ulo[d, r] < chi[d]`` and ``uhi[d, r] > clo[d]`` for each, tested in that order up to the
    first that fails."""
    out = np.empty(rows.size, dtype=np.int64)
    k = 0
    for idx in range(rows.size):
        r = rows[idx]
        hit = True
        for d in order:
            if not (ulo[d, r] < chi[d] and uhi[d, r] > clo[d]):
                hit = False
                break
        if hit:
            out[k] = r
            k += 1
    return out[:k]


@numba.njit(cache=True, nogil=True)
def meeting_boxes(
    clo: np.ndarray, chi: np.ndarray, n: int, lo: np.ndarray, hi: np.ndarray, act: np.ndarray
) -> np.ndarray:
    """The rows among the first ``n`` of the boxes ``clo``, ``chi`` (by row, (cap, D)) that
    meet ``[lo, hi]`` for a count of it: overlap with positive volume in each non-fixed
    dimension (``clo < hi`` and ``chi > lo``) and contain it in each fixed one (``clo <= lo``
    and ``chi >= hi``), tested dimension by dimension up to the first that fails."""
    out = np.empty(n, dtype=np.int64)
    k = 0
    dims = lo.size
    for r in range(n):
        hit = True
        for d in range(dims):
            if act[d]:
                if not (clo[r, d] < hi[d] and chi[r, d] > lo[d]):
                    hit = False
                    break
            elif not (clo[r, d] <= lo[d] and chi[r, d] >= hi[d]):
                hit = False
                break
        if hit:
            out[k] = r
            k += 1
    return out[:k]


@numba.njit(cache=True, nogil=True)
def _count_box(
    clo, chi, n, lo, hi, act, width, whigh, max_nodes, min_share
):  # pragma: no cover - compiled
    """:func:`~ej_gym.coverage.box_union.covered_lower_bound` of ``[lo, hi]`` against the boxes
    among the first ``n`` of ``clo``, ``chi`` that meet it (:func:`meeting_boxes`), all without the
    interpreter lock: ``(bound, leaf_lo, leaf_hi, leaf_vol, nodes cut, boxes that met it)``."""
    meets = meeting_boxes(clo, chi, n, lo, hi, act)
    k = meets.size
    mlo = np.empty((k, lo.size))
    mhi = np.empty((k, lo.size))
    for t in range(k):
        mlo[t] = clo[meets[t]]
        mhi[t] = chi[meets[t]]
    bound, leaf_lo, leaf_hi, leaf_vol, cut, _, _, _ = covered_lower_bound(
        lo.copy(), hi.copy(), mlo, mhi, act, width, whigh, max_nodes, min_share, False
    )
    return bound, leaf_lo, leaf_hi, leaf_vol, cut, k


@numba.njit(cache=True, inline="always")
def _vol_up_pair(alo, ahi, blo, bhi, act, wlow, nact, grow):  # pragma: no cover - compiled
    """:meth:`BoxCoverage._volumes_or_zero` of the intersection of boxes ``[alo, ahi]`` and
    ``[blo, bhi]`` (D,)."""
    p = 1.0
    for d in range(act.size):
        if act[d]:
            w = min(ahi[d], bhi[d]) - max(alo[d], blo[d])
            if w <= 0.0:
                return 0.0
            p *= np.nextafter(np.nextafter(w, np.inf) / wlow[d], np.inf)
    return np.nextafter((p + nact * _TINY) * grow, np.inf)


@numba.njit(cache=True, inline="always")
def _vol_pair_policy(alo, ahi, blo, bhi, act, inv_width):  # pragma: no cover - compiled
    """The float volume fraction of the intersection of ``[alo, ahi]`` and ``[blo, bhi]`` (D,),
    0 when empty: a policy number, never part of a claim."""
    p = 1.0
    for d in range(act.size):
        if act[d]:
            w = min(ahi[d], bhi[d]) - max(alo[d], blo[d])
            if w <= 0.0:
                return 0.0
            p *= w * inv_width[d]
    return p


@numba.njit(cache=True)
def _credit_rows(
    klo,
    khi,
    kvol,
    kball,
    kkind,
    kover,
    uvol,
    rows,
    ilo,
    ihi,
    vol,
    act,
    wlow,
    inv_width,
    nact,
    ball,
    kind,
    worth_share,
):  # pragma: no cover - compiled
    """:meth:`BoxCoverage._credit` row by row, in place; ``ilo``, ``ihi`` (D, R) the
    intersections and ``vol`` (R,) their proven lower bounds. A row takes a credit only when it
    is worth a slot: its first credit, or more than ``worth_share`` of the box's volume. The
    choice of slot uses float volumes (policy); each touched row's pair bound ``kover`` is then
    recomputed rigorously (as :meth:`BoxCoverage._overlaps`). Returns whether any was taken."""
    k = kvol.shape[0]
    dims = act.size
    grow = np.nextafter(1.0 + 2.0 * nact * _U, np.inf)
    pairs = k * (k - 1) // 2
    pair_grow = np.nextafter(1.0 + 2.0 * pairs * _U, np.inf)
    w = np.empty(k)
    own = np.empty(k)
    alo = np.empty(dims)
    ahi = np.empty(dims)
    blo = np.empty(dims)
    bhi = np.empty(dims)
    taken = False
    for i in range(rows.size):
        r = rows[i]
        v = vol[i]
        if not v > 0.0:
            continue
        first = True
        free = -1
        for a in range(k):
            if kvol[a, r] > 0.0:
                first = False
            elif free < 0:
                free = a
        if not (first or v > worth_share * uvol[r]):
            continue
        for d in range(dims):
            blo[d] = ilo[d, i]
            bhi[d] = ihi[d, i]
        wsum = 0.0
        for a in range(k):
            w[a] = 0.0
            if kvol[a, r] > 0.0:
                for d in range(dims):
                    alo[d] = klo[a, d, r]
                    ahi[d] = khi[a, d, r]
                w[a] = _vol_pair_policy(alo, ahi, blo, bhi, act, inv_width)
        for a in range(k):
            wsum += w[a]
        if free >= 0:
            gain = v - wsum
            slot = free
        else:
            for a in range(k):
                own[a] = kvol[a, r]
            for a in range(k):
                for b in range(a + 1, k):
                    for d in range(dims):
                        alo[d] = klo[a, d, r]
                        ahi[d] = khi[a, d, r]
                        blo[d] = klo[b, d, r]
                        bhi[d] = khi[b, d, r]
                    x = _vol_pair_policy(alo, ahi, blo, bhi, act, inv_width)
                    own[a] -= x
                    own[b] -= x
            slot = 0
            gain = -np.inf
            for a in range(k):
                sw = v - (wsum - w[a]) - own[a]
                if sw > gain:
                    gain = sw
                    slot = a
        if not gain > 0.0:
            continue
        for d in range(dims):
            klo[slot, d, r] = ilo[d, i]
            khi[slot, d, r] = ihi[d, i]
        kvol[slot, r] = v
        kball[slot, r] = ball
        kkind[slot, r] = kind
        total = 0.0
        for a in range(k):
            for b in range(a + 1, k):
                if kvol[a, r] > 0.0 and kvol[b, r] > 0.0:
                    for d in range(dims):
                        alo[d] = klo[a, d, r]
                        ahi[d] = khi[a, d, r]
                        blo[d] = klo[b, d, r]
                        bhi[d] = khi[b, d, r]
                    total += _vol_up_pair(alo, ahi, blo, bhi, act, wlow, nact, grow)
        kover[r] = np.nextafter(total * pair_grow, np.inf)
        taken = True
    return taken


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


class BoxCoverage(Coverage):
    """Coverage kept as exact disjoint boxes (``Coverage(scenario)``, ``method="boxes"``; see the
    module docstring).

    Args:
        scenario: the task; its Init box defines the coordinates.
        design: the linear design the balls were certified under (default the scenario's).
        max_boxes: most uncovered boxes (>= 1; default ``10^6``, or as many as fit in 256 MiB:
            see the module docstring).
        max_pieces: most certified pieces recorded (default ``2 x 10^5``; >= 0).
        single_cross: also subtract the single ball's elongated inscribed boxes (see the module
            docstring); default (None): when Init has at most 6 non-fixed dimensions.
        min_gain: leave an uncovered box whole, with the intersection as its credit, when a
            subtraction would cut it into more boxes for less than this fraction of its volume
            (default (None): 0 up to 6 non-fixed Init dimensions, 0.5 up to 12, else 0.1). Sound
            either way
            (see the module docstring); it keeps the boxes from splintering into slabs in many
            dimensions, where a cut costs up to ``2 D - 1`` new boxes.
        max_credits: most credits per uncovered box (default 4; >= 1), counted by the
            Bonferroni bound of their union (module docstring).
        dust: a new piece of a cut whose volume fraction bound is below this is left uncovered
            for good, counted in :attr:`dust_volume` (module docstring; in ``[0, 1)``, default
            (None): 0 up to 12 non-fixed Init dimensions, else ``1e-8``).
        deep_boxes: most deep-counted boxes (module docstring; >= 0, 0: none; default (None):
            0 up to 12 non-fixed Init dimensions, else 65536).
        deep_nodes: nodes cut per deep count (>= 1; default 300).
        deep_per_add: deep counts after each ball (>= 0; default 32).
        deep_new_share: the share of each round of deep counts, after the boxes that await
            a recount, that goes to boxes not yet deep-counted, the rest to recounts (in
            ``[0, 1]``, default 0.25; either kind takes what the other leaves).
        deep_work_per_add: the work the deep counts after each ball may spend, in box tests
            (module docstring; > 0; default ``math.inf``: no budget).
        deep_growth: the most factor by which the deep counts after a ball (and their budget)
            grow as the share of Init not proven covered shrinks (module docstring; finite,
            >= 1; default 1: always ``deep_per_add``).
        deep_threads: threads that make the deep counts (>= 1; default (None): 2, or 1 on a
            machine with one CPU). The counts and their results are the same for any number.
        balls: balls to add at once.

    Attributes:
        scenario, design, velocity, dims, low, high: as :class:`~ej_gym.coverage.base.Coverage`.
        max_boxes: as given (defaults resolved), as are ``max_pieces``, ``single_cross``,
            ``min_gain``, ``max_credits``, ``dust``, ``deep_boxes``, ``deep_nodes``,
            ``deep_per_add``, ``deep_new_share``, ``deep_work_per_add``, ``deep_growth`` and
            ``deep_threads``.
        defer_deep: when True, :meth:`add` adds its deep counts
            (:meth:`deep_counts_per_add`) to ``deep_pending`` and its budget to
            ``deep_work_pending`` instead of making them, for
            :meth:`deepen_pending` (default False).
    """

    method = "boxes"

    def __init__(
        self,
        scenario: Scenario,
        design: LinearDesign | None = None,
        *,
        method: str | None = None,
        max_boxes: int | None = None,
        max_pieces: int = 200_000,
        single_cross: bool | None = None,
        min_gain: float | None = None,
        max_credits: int = _MAX_CREDITS,
        dust: float | None = None,
        deep_boxes: int | None = None,
        deep_nodes: int = _DEEP_NODES,
        deep_per_add: int = _DEEP_PER_ADD,
        deep_new_share: float = _DEEP_NEW_SHARE,
        deep_work_per_add: float = _DEEP_WORK_PER_ADD,
        deep_growth: float = _DEEP_GROWTH,
        deep_threads: int | None = None,
        balls: Any = (),
    ) -> None:
        self._init_common(scenario, design, method)
        if single_cross is None:
            single_cross = int(self._active.sum()) <= _CROSS_MAX_DIMS
        self.single_cross = bool(single_cross)
        n_active = int(self._active.sum())
        if min_gain is None:
            min_gain = next(g for dims, g in _MIN_GAINS if dims is None or n_active <= dims)
        if not (isinstance(min_gain, float | int) and 0.0 <= float(min_gain) < 1.0):
            raise ValueError(f"Coverage: min_gain must be in [0, 1), got {min_gain!r}")
        self.min_gain = float(min_gain)
        if dust is None:
            dust = next(g for dims, g in _DUSTS if dims is None or n_active <= dims)
        if not (
            isinstance(dust, float | int)
            and not isinstance(dust, bool)
            and math.isfinite(dust)
            and 0.0 <= float(dust) < 1.0
        ):
            raise ValueError(f"Coverage: dust must be in [0, 1), got {dust!r}")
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
        checks: tuple[tuple[str, Any, int], ...] = (
            ("max_pieces", max_pieces, 0),
            ("max_credits", max_credits, 1),
            ("deep_boxes", deep_boxes, 0),
            ("deep_nodes", deep_nodes, 1),
            ("deep_per_add", deep_per_add, 0),
            ("deep_threads", deep_threads, 1),
        )
        if max_boxes is not None:
            checks = (("max_boxes", max_boxes, 1), *checks)
        for name, value, least in checks:
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
                raise ValueError(f"Coverage: {name} must be an integer >= {least}, got {value!r}")
        if max_boxes is None:
            per_box = 16 * self.dims * (int(max_credits) + 1) + 13 * int(max_credits) + 28
            max_boxes = min(1_000_000, _BOX_MEMORY // per_box)
        self.max_boxes = int(max_boxes)
        self.max_pieces = int(max_pieces)
        self.max_credits = int(max_credits)
        self.deep_boxes = int(deep_boxes)
        self.deep_nodes = int(deep_nodes)
        self.deep_per_add = int(deep_per_add)
        self.deep_threads = int(deep_threads)
        if not (
            isinstance(deep_new_share, float | int)
            and not isinstance(deep_new_share, bool)
            and 0.0 <= float(deep_new_share) <= 1.0
        ):
            raise ValueError(f"Coverage: deep_new_share must be in [0, 1], got {deep_new_share!r}")
        self.deep_new_share = float(deep_new_share)
        if not (
            isinstance(deep_work_per_add, float | int)
            and not isinstance(deep_work_per_add, bool)
            and float(deep_work_per_add) > 0.0  # NaN fails too; inf: no budget
        ):
            raise ValueError(
                "Coverage: deep_work_per_add must be > 0 (inf: no budget), "
                f"got {deep_work_per_add!r}"
            )
        self.deep_work_per_add = float(deep_work_per_add)
        if not (
            isinstance(deep_growth, float | int)
            and not isinstance(deep_growth, bool)
            and math.isfinite(deep_growth)
            and float(deep_growth) >= 1.0
        ):
            raise ValueError(f"Coverage: deep_growth must be finite and >= 1, got {deep_growth!r}")
        self.deep_growth = float(deep_growth)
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
        self._deep_leaf: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id: uncovered part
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
        self._fraction: float | None = None
        self._best = 0.0  # the largest certified fraction computed so far
        for ball in balls:
            self.add(ball)

    # -- volumes -----------------------------------------------------------------------------------
    def _volumes(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Upper bounds (k,) of the volume fractions of boxes ``lo``, ``hi`` (D, k): see the
        module docstring."""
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
        empty one (``hi <= lo`` in a non-fixed dimension): see the module docstring."""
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
        by ``s (1 + 2 n u)``, rounded up (module docstring)."""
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

    def certified_fraction(self) -> float:
        """Volume fraction of Init proven covered: ``1 -`` an upper bound of the uncovered boxes'
        volume fraction plus a lower bound of their credits', rounded down (module docstring), or
        the largest such bound computed before, whichever is larger (the union of the certified
        sets only grows, so each earlier bound still holds; this keeps the fraction from
        decreasing by a rounding step when a box is split or a credit replaced);
        exactly 1.0 when nothing is left uncovered, 0.0 before any subtraction."""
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

    # -- adding a ball -----------------------------------------------------------------------------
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

    def deep_counts_per_add(self) -> int:
        """The deep counts that :meth:`add` would make after a ball now: ``deep_per_add``
        times ``g = min(deep_growth, max(1, 0.1 / (1 - f)))``, rounded up, with ``f`` the
        certified fraction (``g = deep_growth`` once ``f = 1``). A policy (module docstring)."""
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
            kind: which of the ball's boxes (:func:`~ej_gym.certificates.sets.kind_code`), recorded
            with the pieces.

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

    def _add_dust(self, lo: np.ndarray, hi: np.ndarray, v: np.ndarray) -> None:
        """Leave the new boxes ``lo``, ``hi`` (D, k), of volume fraction bounds ``v``
        (:meth:`_volumes`), uncovered for good: the bound of their volume
        fraction is added to :attr:`dust_volume` (the float sum of the ``k`` bounds times
        ``1 + 2 k u``, rounded up, then added to the total and rounded up: module docstring) and
        their credits are dropped; they are recorded for tests and plots up to ``max_pieces``."""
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

    def _record_certified(self, clo: np.ndarray, chi: np.ndarray) -> None:
        if self._nc == self._clo.shape[0]:
            self._clo = np.concatenate([self._clo, np.zeros_like(self._clo)])
            self._chi = np.concatenate([self._chi, np.zeros_like(self._chi)])
        self._clo[self._nc], self._chi[self._nc] = clo, chi
        self._nc += 1

    def _credit_bounds(self, rows: np.ndarray) -> np.ndarray:
        """Lower bounds (R,) of the volume fractions the credits of ``rows`` prove covered: per
        box the float sum ``c`` of its ``S`` stored credits times ``1 - 2 S u``, rounded down,
        less its stored pair bound, rounded down, and at least 0 (module docstring)."""
        c = self._kvol[:, rows].sum(axis=0)
        c = _down(c * float(_down(1.0 - 2.0 * self.max_credits * _U)))
        return np.maximum(_down(c - self._kover[rows]), 0.0)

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
        bound, leaf_lo, leaf_hi, leaf_vol, cut, met = _count_box(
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
        """Deep-count up to ``k`` uncovered boxes (a policy, module docstring): the boxes that
        await a recount, then ``deep_new_share`` of the rest for new boxes and the others for
        recounts (the two interleaved in proportion), in that order while the work of the counts
        made is below ``budget`` (box tests, :meth:`_deep_count`; the count that reaches it is
        the last). A box deep-counted the first time keeps the larger of its deep count and its
        credits' bound as its bound and drops its credits; a box counted again keeps the larger
        of its old and new counts (the union of the certified boxes only grows, so both hold)."""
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
        """The recount order (a policy, module docstring) of the first ``m = left.size`` rows:
        for the ``eligible`` ones that at least ``least`` certified boxes met since their last
        count and with volume ``left`` not proven covered, the gain expected per work (positive),
        else 0."""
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

    @staticmethod
    def _top(score: np.ndarray, k: int) -> np.ndarray:
        """The rows of the ``k`` largest positive scores, largest first."""
        rows = np.argpartition(-score, k - 1)[:k] if k < score.size else np.arange(score.size)
        rows = rows[np.argsort(-score[rows], kind="stable")]
        return rows[score[rows] > 0.0]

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

    def subtracted_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (n, D) of every certified box subtracted so far, in order: each lies
        in one ball's certified set, and the certified pieces, credits and deep counts are all
        inside their union."""
        return self._clo[: self._nc].copy(), self._chi[: self._nc].copy()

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
        :meth:`add` does with ``deep_per_add`` after each ball (see the module docstring); for
        example once at the end of a synthesis."""
        self._deepen(self.deep_boxes if k is None else int(k))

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
        if _credit_rows(
            self._klo, self._khi, self._kvol, self._kball, self._kkind, self._kover, self._uvol,
            rows, ilo, ihi, vol, self._active, self._wlow, self._inv_width, self._nact, ball, kind,
            _CREDIT_WORTH,
        ):  # fmt: skip
            self._fraction = None

    def _inherited(self, src: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
        """The credits of new boxes ``lo``, ``hi`` (D, P) cut from the rows ``src`` (P,): the
        intersections (S, D, P) of each box with its source's credits."""
        klo = np.maximum(self._klo[:, :, src], lo[None])
        khi = np.minimum(self._khi[:, :, src], hi[None])
        return klo, khi, self._kball[:, src], self._kkind[:, src], self._kvol[:, src] > 0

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

    def _grow(self, need: int) -> None:
        cap = self._uvol.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in _ROWS:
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
                for name in _ROWS:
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

    # -- the boxes, for tests, plots and a caller that drives synthesis ----------------------------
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

    def uncovered_boxes(self, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lows and highs (M, D) of the uncovered boxes, largest uncredited volume first (ties:
        oldest first), at most ``k``."""
        rows = self._largest(k, False)
        return self._ulo[:, rows].T.copy(), self._uhi[:, rows].T.copy()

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

    def _row(self, box_id: int) -> int:
        hit = np.flatnonzero(self._uid[: self._nu] == int(box_id))
        if hit.size == 0:
            raise KeyError(f"Coverage: no uncovered box with id {box_id}")
        return int(hit[0])

    def is_deep_counted(self, box_id: int) -> bool:
        """Whether uncovered box ``box_id`` is deep-counted (never cut or split again)."""
        return bool(self._ufrozen[self._row(box_id)])

    def unproven_volume(self, box_id: int) -> float:
        """The volume fraction of uncovered box ``box_id`` not proven covered: its volume less
        its credits or its deep count (a policy number, as in :meth:`uncovered_ids`)."""
        r = self._row(box_id)
        return float(self._unproven(slice(r, r + 1))[0])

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

    def has_box(self, box_id: int) -> bool:
        """Whether ``box_id`` is (still) an uncovered box."""
        return bool(np.any(self._uid[: self._nu] == int(box_id)))

    def box(self, box_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (D,) of the uncovered box ``box_id``."""
        r = self._row(box_id)
        return self._ulo[:, r].copy(), self._uhi[:, r].copy()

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
        for name in _ROWS:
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


def box_add_benchmark(
    scenario: Scenario, *, n_boxes: int = 100_000, seed: int = 0
) -> tuple[Any, CertifiedBall]:
    """A prepared case for timing :meth:`BoxCoverage.add` with many uncovered boxes:
    ``(setup, ball)``; ``setup()`` returns a fresh copy of a box coverage fragmented into at
    least ``n_boxes`` uncovered boxes where it can (random boxes subtracted, half-widths
    ``0.125`` to ``0.5`` of Init's widths times ``n_boxes^(-1/D)`` per dimension); time
    ``setup().add(ball)`` without the setup. ``ball`` is synthetic (NOT certified): a certified
    box of a tenth of Init's widths per dimension at a uniform point of Init, and per-link and
    single radii."""
    from ej_gym.coverage.base import synthetic_ball

    gen = np.random.default_rng(seed)
    base = BoxCoverage(scenario, max_boxes=max(1_000_000, 2 * int(n_boxes)), min_gain=0.0)
    lo, hi = base.low, base.high
    scale = 0.25 * float(n_boxes) ** (-1.0 / max(1, base.dims))
    for _ in range(100 * int(n_boxes)):
        if base.n_uncovered >= n_boxes:
            break
        c = gen.uniform(lo, hi)
        h = (hi - lo) * scale * gen.uniform(0.5, 2.0, lo.size)
        base.subtract(c - h, c + h)
    n = scenario.n_links
    p00 = float(scenario.design.P[:, 0, 0].max())
    delta = float(np.sqrt(p00) * 0.05 * max(float(scenario.init.half_widths.min()), 1e-3))
    q = gen.uniform(scenario.init.q_low, scenario.init.q_high)
    init = scenario.init
    dq = None
    if base.velocity:
        assert init.dq_low is not None and init.dq_high is not None  # a velocity box
        dq = gen.uniform(init.dq_low, init.dq_high)
    ball = synthetic_ball(scenario, q, delta, np.full(n, 0.6 * delta), box=0.05 * (hi - lo), dq=dq)
    return base.copy, ball
