"""The compiled kernels of the box coverage (:class:`~ej_gym.coverage.boxes.BoxCoverage`): the
overlap filters of a subtraction and of a deep count, the deep count itself (compiled without the
interpreter lock), and the row-by-row choice of credits with their rigorous pair bounds; and the
rounding steps and constants the volume bounds are built from (``docs/theory.md#volume-bounds``).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ej_gym.coverage.box_union import covered_lower_bound

__all__ = [
    "SMALLEST",
    "TINY",
    "UNIT_ROUNDOFF",
    "count_box",
    "credit_rows",
    "meeting_boxes",
    "overlapping_rows",
    "round_down",
    "round_up",
]

UNIT_ROUNDOFF = 2.0**-53
"""``u``, the unit roundoff of float64 (round to nearest)."""

TINY = 2.0**-1074
"""The smallest positive (subnormal) float64."""

SMALLEST = 2.0**-1022
"""The smallest normal float64."""


def round_up(x: np.ndarray | float) -> Any:
    """One ``nextafter`` step up: at least the exact value of a round-to-nearest result."""
    return np.nextafter(x, np.inf)


def round_down(x: np.ndarray | float) -> Any:
    """One ``nextafter`` step down: at most the exact value of a round-to-nearest result."""
    return np.nextafter(x, -np.inf)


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
def count_box(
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
    return np.nextafter((p + nact * TINY) * grow, np.inf)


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
def credit_rows(
    credits, uvol, rows, ilo, ihi, vol, volume, ball, kind, worth_share
):  # pragma: no cover - compiled
    """:meth:`BoxCoverage._credit` row by row, in place; ``ilo``, ``ihi`` (D, R) the
    intersections and ``vol`` (R,) their proven lower bounds. A row takes a credit only when it
    is worth a slot: its first credit, or more than ``worth_share`` of the box's volume. The
    choice of slot uses float volumes (policy); each touched row's pair bound ``kover`` is then
    recomputed rigorously (as :meth:`BoxCoverage._overlaps`). Returns whether any was taken.

    Args:
        credits: ``(klo, khi, kvol, kball, kkind, kover)``, the credit arrays of
            :class:`~ej_gym.coverage.box_credits.BoxCredits` (S, D, cap), (S, D, cap),
            (S, cap), (S, cap), (S, cap) and (cap,), updated in place.
        uvol: (cap,) upper bounds of the uncovered boxes' volume fractions.
        rows: (R,) the uncovered boxes credited.
        ilo, ihi, vol: their intersections with the certified box and its volume bounds.
        volume: ``(act, wlow, inv_width, nact)``: the non-fixed dimensions (D,), the lower
            bounds of Init's widths (D,), the inverse widths of the policy volumes (D,) and the
            number of non-fixed dimensions.
        ball, kind: the certified box's ball and set kind, recorded with a credit.
        worth_share: the share of a box a further credit must exceed.
    """
    klo, khi, kvol, kball, kkind, kover = credits
    act, wlow, inv_width, nact = volume
    k = kvol.shape[0]
    dims = act.size
    grow = np.nextafter(1.0 + 2.0 * nact * UNIT_ROUNDOFF, np.inf)
    pairs = k * (k - 1) // 2
    pair_grow = np.nextafter(1.0 + 2.0 * pairs * UNIT_ROUNDOFF, np.inf)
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
