"""A proven lower bound of how much of one box a union of boxes covers: best-first guillotine.

:func:`covered_lower_bound` takes a box ``U`` and a list of boxes ``C_1, ..., C_n`` (all in the
same coordinates) and returns a rigorous lower bound of ``vol(U ∩ (C_1 ∪ ... ∪ C_n))`` as a
fraction of a reference volume (Init's, in :mod:`ej_gym.coverage.boxes`), together with the
largest part of ``U`` it found outside every ``C_j`` (a box, exactly uncovered).

The method, why every counted piece is covered (the claim), how the volumes are bounded below and
which choices are policy: ``docs/api/box_coverage.md#the-guillotine-and-its-proof``.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["covered_lower_bound", "points_in_union"]

_U = 2.0**-53
_TINY = 2.0**-1074


@numba.njit(cache=True, inline="always")
def _vol_low(lo, hi, act, whigh, nact):  # pragma: no cover - compiled
    """A lower bound of the volume of ``[lo, hi]`` over the product of ``whigh`` (module
    docstring)."""
    p = 1.0
    for d in range(lo.size):
        if act[d]:
            w = hi[d] - lo[d]
            if w <= 0.0:
                return 0.0
            r = np.nextafter(np.nextafter(w, -np.inf) / whigh[d], -np.inf)
            if r < 0.0:
                r = 0.0
            p *= r
    shrink = np.nextafter(1.0 - 2.0 * nact * _U, -np.inf)
    v = np.nextafter(np.nextafter(p - nact * _TINY, -np.inf) * shrink, -np.inf)
    return v if v > 0.0 else 0.0


@numba.njit(cache=True, inline="always")
def _vol_policy(lo, hi, act, inv_width):  # pragma: no cover - compiled
    """The policy volume of ``[lo, hi]``: the float product of ``(hi_d - lo_d) / W_d`` (0 for an
    empty box); it only ranks nodes and boxes, and bounds nothing."""
    p = 1.0
    for d in range(lo.size):
        if act[d]:
            w = hi[d] - lo[d]
            if w <= 0.0:
                return 0.0
            p *= w * inv_width[d]
    return p


@numba.njit(cache=True, inline="always")
def _keep(plo, phi, pbox, k, lo, hi, j, pieces):  # pragma: no cover - compiled
    """Record counted piece ``k`` (``lo``, ``hi``, inside box ``j``) when ``pieces``; the count."""
    if not pieces:
        return k
    plo[k] = lo
    phi[k] = hi
    pbox[k] = j
    return k + 1


@numba.njit(cache=True)
def _heap_push(key, val, size, k, v):  # pragma: no cover - compiled
    i = size
    key[i] = k
    val[i] = v
    while i > 0:
        parent = (i - 1) // 2
        if key[parent] >= key[i]:
            break
        key[parent], key[i] = key[i], key[parent]
        val[parent], val[i] = val[i], val[parent]
        i = parent
    return size + 1


@numba.njit(cache=True)
def _heap_pop(key, val, size):  # pragma: no cover - compiled
    top = val[0]
    size -= 1
    key[0] = key[size]
    val[0] = val[size]
    i = 0
    while True:
        a = 2 * i + 1
        b = a + 1
        m = i
        if a < size and key[a] > key[m]:
            m = a
        if b < size and key[b] > key[m]:
            m = b
        if m == i:
            break
        key[m], key[i] = key[i], key[m]
        val[m], val[i] = val[i], val[m]
        i = m
    return top, size


@numba.njit(cache=True, nogil=True)
def covered_lower_bound(
    ulo, uhi, clo, chi, act, width, whigh, max_nodes, min_share, pieces
):  # pragma: no cover - compiled
    """A proven lower bound of ``vol(U ∩ (C_1 ∪ ... ∪ C_n))``
    (``docs/api/box_coverage.md#the-guillotine-and-its-proof``).

    Args:
        ulo, uhi: (D,) the box ``U``.
        clo, chi: (n, D) the boxes ``C_j``; only their non-fixed dimensions (``act``) are
            tested, so each must already contain ``U`` in the fixed ones.
        act: (D,) bool, the dimensions that count for volume (the others are fixed).
        width: (D,) the reference widths (policy volumes).
        whigh: (D,) upper bounds of the reference widths (proven volumes).
        max_nodes: most nodes cut (>= 1).
        min_share: slabs of less than this share of ``vol(U)`` are left uncounted.
        pieces: also return the counted pieces (for tests).

    Returns:
        ``(bound, leaf_lo, leaf_hi, leaf_vol, nodes, piece_lo, piece_hi, piece_box)``: the lower
        bound of the covered volume as a fraction of the reference volume; the largest
        uncovered node found (``leaf_vol`` its policy volume, 0 when none was found: then
        ``leaf_lo``, ``leaf_hi`` are ``U``); the nodes cut; with ``pieces`` the counted pieces
        (K, D) and the box ``j`` (K,) each lies in (else empty arrays).
    """
    dims = ulo.size
    n = clo.shape[0]
    nact = 0
    for d in range(dims):
        if act[d]:
            nact += 1
    cap = 1 + max_nodes * (2 * nact + 1)
    nlo = np.empty((cap, dims))
    nhi = np.empty((cap, dims))
    lstart = np.empty(cap, dtype=np.int64)
    llen = np.empty(cap, dtype=np.int64)
    pool = np.empty(n + max_nodes * n, dtype=np.int64)
    hkey = np.empty(cap)
    hval = np.empty(cap, dtype=np.int64)
    leaf_lo = ulo.copy()
    leaf_hi = uhi.copy()
    leaf_vol = 0.0
    total = 0.0
    terms = 0
    inv_width = np.empty(dims)
    for d in range(dims):
        inv_width[d] = 1.0 / width[d] if act[d] else 1.0
    vol_u = _vol_policy(ulo, uhi, act, inv_width)
    floor = min_share * vol_u
    for j in range(n):
        pool[j] = j
    used = n
    nlo[0] = ulo
    nhi[0] = uhi
    lstart[0] = 0
    llen[0] = n
    nn = 1
    hsize = _heap_push(hkey, hval, 0, vol_u, 0)
    cut = 0
    ilo = np.empty(dims)
    ihi = np.empty(dims)
    pcap = (cap + max_nodes) if pieces else 0
    plo = np.empty((pcap, dims))
    phi = np.empty((pcap, dims))
    pbox = np.empty(pcap, dtype=np.int64)
    np_ = 0
    while hsize > 0 and cut < max_nodes:
        i, hsize = _heap_pop(hkey, hval, hsize)
        lo = nlo[i]
        hi = nhi[i]
        start = used
        best = -1
        best_v = -1.0
        inside = False
        for t in range(lstart[i], lstart[i] + llen[i]):
            j = pool[t]
            hit = True
            for d in range(dims):
                if act[d] and not (clo[j, d] < hi[d] and chi[j, d] > lo[d]):
                    hit = False
                    break
            if not hit:
                continue
            pool[used] = j
            used += 1
            v = 1.0
            contains = True
            for d in range(dims):
                if act[d]:
                    a = max(lo[d], clo[j, d])
                    b = min(hi[d], chi[j, d])
                    v *= (b - a) * inv_width[d]
                    if clo[j, d] > lo[d] or chi[j, d] < hi[d]:
                        contains = False
            if contains:
                best = j
                inside = True
                break
            if v > best_v:
                best_v = v
                best = j
        if best < 0:
            v = _vol_policy(lo, hi, act, inv_width)
            if v > leaf_vol:
                leaf_vol = v
                leaf_lo[:] = lo
                leaf_hi[:] = hi
            used = start
            continue
        cut += 1
        if inside:
            total += _vol_low(lo, hi, act, whigh, nact)
            terms += 1
            np_ = _keep(plo, phi, pbox, np_, lo, hi, best, pieces)
            used = start
            continue
        cur_lo = lo.copy()
        cur_hi = hi.copy()
        for d in range(dims):
            if not act[d]:
                continue
            for side in range(2):
                if side == 0:
                    if not (cur_lo[d] < clo[best, d]):
                        continue
                else:
                    if not (cur_hi[d] > chi[best, d]):
                        continue
                ilo[:] = cur_lo
                ihi[:] = cur_hi
                if side == 0:
                    ihi[d] = clo[best, d]
                    cur_lo[d] = clo[best, d]
                else:
                    ilo[d] = chi[best, d]
                    cur_hi[d] = chi[best, d]
                v = _vol_policy(ilo, ihi, act, inv_width)
                if v < floor or v <= 0.0:
                    continue
                nlo[nn] = ilo
                nhi[nn] = ihi
                lstart[nn] = start
                llen[nn] = used - start
                hsize = _heap_push(hkey, hval, hsize, v, nn)
                nn += 1
        total += _vol_low(cur_lo, cur_hi, act, whigh, nact)
        terms += 1
        np_ = _keep(plo, phi, pbox, np_, cur_lo, cur_hi, best, pieces)
    # the largest nodes still waiting (at most max_nodes): their largest single intersection
    left = max_nodes
    while hsize > 0 and left > 0:
        left -= 1
        i, hsize = _heap_pop(hkey, hval, hsize)
        lo = nlo[i]
        hi = nhi[i]
        best_v = 0.0
        best = -1
        for t in range(lstart[i], lstart[i] + llen[i]):
            j = pool[t]
            v = 1.0
            for d in range(dims):
                if act[d]:
                    w = min(hi[d], chi[j, d]) - max(lo[d], clo[j, d])
                    if w <= 0.0:
                        v = 0.0
                        break
                    v *= w * inv_width[d]
            if v > best_v:
                best_v = v
                best = j
        if best >= 0:
            for d in range(dims):
                ilo[d] = max(lo[d], clo[best, d])
                ihi[d] = min(hi[d], chi[best, d])
            v = _vol_low(ilo, ihi, act, whigh, nact)
            if v > 0.0:
                total += v
                terms += 1
                np_ = _keep(plo, phi, pbox, np_, ilo, ihi, best, pieces)
    bound = 0.0
    if terms > 0:
        shrink = np.nextafter(1.0 - 2.0 * terms * _U, -np.inf)
        bound = np.nextafter(total * shrink, -np.inf)
        if bound < 0.0:
            bound = 0.0
    return bound, leaf_lo, leaf_hi, leaf_vol, cut, plo[:np_], phi[:np_], pbox[:np_]


@numba.njit(cache=True, nogil=True)
def _points_in_union(points, lo, hi):  # pragma: no cover - compiled
    n, dims = points.shape
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for j in range(lo.shape[0]):
            inside = True
            for d in range(dims):
                x = points[i, d]
                if x < lo[j, d] or x > hi[j, d]:
                    inside = False
                    break
            if inside:
                out[i] = True
                break
    return out


def points_in_union(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether each point lies in some closed box ``[lo_j, hi_j]``: a membership test for Monte
    Carlo checks of :func:`covered_lower_bound` and of a box coverage (it proves nothing).

    Args:
        points: (K, D) the points.
        lo, hi: (n, D) the boxes' lows and highs.

    Returns:
        (K,) bool: point ``i`` satisfies ``lo_j <= x_i <= hi_j`` in every dimension for some
        ``j`` (exact float comparisons).

    Raises:
        ValueError: the shapes do not match.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    blo = np.ascontiguousarray(lo, dtype=np.float64)
    bhi = np.ascontiguousarray(hi, dtype=np.float64)
    if pts.ndim != 2 or blo.ndim != 2 or blo.shape != bhi.shape or blo.shape[1] != pts.shape[1]:
        raise ValueError(
            "points_in_union: points must be (K, D) and lo, hi (n, D), got "
            f"{pts.shape}, {blo.shape}, {bhi.shape}"
        )
    return _points_in_union(pts, blo, bhi)
