"""Certified sets that are level sets of the CAF, and their geometry on the Init slice.

The single ball ``{psi(xi, xi0) <= delta}`` and the per-link set ``{psi_i(xi, xi0) <= delta_i
for every link i}`` are both made of the per-link quadratic forms ``f_i = e_i^T P_i e_i``
(``e = xi - xi0``): the first bounds their *sum*, the second *each*. :class:`QuadraticSet` is
their common base; :class:`QuadraticForms` stacks the completed-square forms of many balls on the
Init slice, ``f_i(u_i) = (u_i - mu_i)^T H_i (u_i - mu_i) + kappa_i``, for the coverage's
vectorised corner tests (docs/theory.md#corner-test).
:meth:`QuadraticSet.slice_boxes` returns boxes of Init points inscribed in the set, each PROVEN
inside it by the corner test on the box widened outward, with the margin
:data:`CONTAINMENT_MARGIN` (docs/theory.md#inscribed-boxes).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from typing_extensions import override

from ej_gym.certificates.sets.base import CertifiedSet

if TYPE_CHECKING:
    from ej_gym.model.linear import LinearDesign

__all__ = [
    "CONTAINMENT_MARGIN",
    "QuadraticForms",
    "QuadraticSet",
    "completed_square",
    "meets_fixed",
]

CONTAINMENT_MARGIN: float = 1e-9
"""A box is proven inside a quadratic set when ``max f <= (1 - CONTAINMENT_MARGIN) delta^2``
over its corners (the margin covers the rounding of ``f``)."""
_PAD_REL = 1e-15  # outward widening of a box, relative to its coordinates' magnitude
_SHRINK = 4e-9  # relative shrink of the inscribed half-widths' squares (so the proof passes)
_RETRIES = 4


def completed_square(
    xi0: np.ndarray, design: LinearDesign, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mu (N, m), h (N, m, m), kappa (N,))`` of the forms ``f_i`` on the Init slice about
    ``xi0`` (docs/theory.md#corner-test; ``m = 1`` at rest, 2 with a velocity Init)."""
    n = design.n_links
    e0 = np.asarray(xi0, dtype=np.float64).reshape(4, n).T  # (N, 4): link i's (q, dq, ddq, dddq)
    p = design.P
    h = p[:, :m, :m]
    g = p[:, :m, m:]
    r = p[:, m:, m:]
    rest = e0[:, m:]  # the centre's components that Init fixes at 0: e = (u - u0, -rest)
    shift = np.linalg.solve(h, np.einsum("ikl,il->ik", g, rest)[..., None])[..., 0]
    mu = e0[:, :m] + shift
    schur = r - np.einsum("ilk,ilj->ikj", g, np.linalg.solve(h, g))
    kappa = np.maximum(np.einsum("ik,ikl,il->i", rest, schur, rest), 0.0)
    return mu, h, kappa


def block_corner_extrema(
    mu: np.ndarray, h: np.ndarray, kappa: np.ndarray, lo: np.ndarray, hi: np.ndarray, want_min: bool
) -> tuple[np.ndarray, ...]:
    """Max over the link blocks' corners and (optionally) min over the blocks of ``f_i``, for
    boxes with block bounds ``lo``, ``hi`` (C, N, m) against forms ``mu`` (B, N, m), ``h``
    (B, N, m, m), ``kappa`` (B, N): arrays (C, B, N)."""
    m = mu.shape[-1]
    a = lo[:, None] - mu[None]  # (C, B, N, m)
    b = hi[:, None] - mu[None]
    k = kappa[None]
    if m == 1:
        hh = h[None, ..., 0, 0]
        fmax = hh * np.maximum(a[..., 0] ** 2, b[..., 0] ** 2) + k
        if not want_min:
            return (fmax,)
        w = np.maximum(a[..., 0], np.minimum(b[..., 0], 0.0))
        return fmax, hh * w * w + k
    h00 = h[None, ..., 0, 0]
    h01 = h[None, ..., 0, 1]
    h11 = h[None, ..., 1, 1]

    def f(w0: np.ndarray, w1: np.ndarray) -> np.ndarray:
        return h00 * w0 * w0 + 2.0 * h01 * w0 * w1 + h11 * w1 * w1 + k

    a0, a1, b0, b1 = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    fmax = np.maximum(np.maximum(f(a0, a1), f(a0, b1)), np.maximum(f(b0, a1), f(b0, b1)))
    if not want_min:
        return (fmax,)
    # convex: the minimum is kappa (at w = 0) when 0 is in the box, else on an edge
    edge_a0 = f(a0, np.clip(-h01 * a0 / h11, a1, b1))
    edge_b0 = f(b0, np.clip(-h01 * b0 / h11, a1, b1))
    edge_a1 = f(np.clip(-h01 * a1 / h00, a0, b0), a1)
    edge_b1 = f(np.clip(-h01 * b1 / h00, a0, b0), b1)
    fmin = np.minimum(np.minimum(edge_a0, edge_b0), np.minimum(edge_a1, edge_b1))
    inside = (a0 <= 0) & (b0 >= 0) & (a1 <= 0) & (b1 >= 0)
    return fmax, np.where(inside, k, fmin)


def _rectangle(h: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Half-widths (N, m) of the largest axis-aligned box inscribed in each link's ellipse
    ``w^T H_i w <= s_i`` (docs/theory.md#inscribed-boxes)."""
    if h.shape[-1] == 1:
        return np.sqrt(s / h[:, 0, 0])[:, None]
    h00, h11 = h[:, 0, 0], h[:, 1, 1]
    rho = np.abs(h[:, 0, 1]) / np.sqrt(h00 * h11)
    t = np.sqrt(s / (2.0 + 2.0 * rho))
    return np.stack([t / np.sqrt(h00), t / np.sqrt(h11)], axis=1)


def meets_fixed(lo: np.ndarray, hi: np.ndarray, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the box ``[lo, hi]`` is not empty and contains the value of every fixed Init
    dimension (``low == high``): only then does it meet Init."""
    fixed = low == high
    return bool(np.all(lo <= hi) and np.all(~fixed | ((lo <= low) & (hi >= low))))


class QuadraticSet(CertifiedSet):
    """A level set of the per-link CAF forms: ``combine = "sum"`` bounds ``sum_i f_i`` by
    ``radius^2`` (the single ball), ``combine = "each"`` bounds each ``f_i`` by ``radii_i^2``
    (the per-link set)."""

    combine: ClassVar[str] = ""

    @property
    @abc.abstractmethod
    def radii(self) -> np.ndarray:
        """(1,) for ``"sum"`` or (N,) for ``"each"``: the radii, rad."""

    def _psi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        if self.combine == "sum":
            return design.psi(xi, xi0)[..., None]
        return design.psi_links(xi, xi0)

    @override
    @property
    def is_empty(self) -> bool:
        return not bool(np.all(self.radii > 0))

    @override
    def contains_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        return np.all(self._psi(np.asarray(xi, dtype=np.float64), xi0, design) <= self.radii, -1)

    @override
    def contains_enclosure(
        self, lo: np.ndarray, hi: np.ndarray, xi0: np.ndarray, design: LinearDesign
    ) -> np.ndarray:
        """Every ``e = xi - xi0`` of the box, per link ``e_i^T P_i e_i`` bounded in interval
        arithmetic (:mod:`ej_gym.model.intervals`), against ``delta^2`` rounded down."""
        from ej_gym.model.intervals import Interval

        lo = np.asarray(lo, dtype=np.float64)
        n = design.n_links
        e = Interval.hull(lo, np.asarray(hi, dtype=np.float64)) - Interval.exact(xi0)
        blocks = e.reshape(*lo.shape[:-1], 4, n).swapaxes(-1, -2)  # (..., N, 4)
        outer = Interval(blocks.mid[..., :, None], blocks.rad[..., :, None]) * Interval(
            blocks.mid[..., None, :], blocks.rad[..., None, :]
        )  # (..., N, 4, 4)
        forms = (outer * Interval.exact(design.P)).reshape(*lo.shape[:-1], n, 16).sum(-1)
        r2 = np.nextafter(self.radii * self.radii, -np.inf)  # <= the exact delta^2
        if self.combine == "sum":
            return (forms.sum(-1).hi <= r2[0]) & (self.radii[0] > 0)
        return np.all(forms.hi <= r2, axis=-1) & bool(np.all(self.radii > 0))

    @override
    def margin_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        ratio = self._psi(np.asarray(xi, dtype=np.float64), xi0, design) / np.maximum(
            self.radii, 1e-300
        )
        return 1.0 - np.max(ratio, axis=-1)

    def margin_on_plane(
        self,
        xi0: np.ndarray,
        design: LinearDesign,
        xi_base: np.ndarray,
        i: int,
        j: int,
        xs: np.ndarray,
        ys: np.ndarray,
    ) -> np.ndarray:
        """On a plane of two coordinates only the (at most two) links owning them change: the
        others' terms are computed once (the same margin up to the rounding of the sums)."""
        n = design.n_links
        base = np.asarray(xi_base, dtype=np.float64)
        e0 = (base - xi0).reshape(4, n)  # (order, link)
        f_base = np.einsum("kl,lkm,ml->l", e0, design.P, e0)  # each link's e^T P e at the base
        links = sorted({i % n, j % n})
        grid = np.broadcast_to(e0[:, links].T, (len(ys), len(xs), len(links), 4)).copy()
        for c, vals, shape in ((i, xs, (1, -1)), (j, ys, (-1, 1))):
            grid[..., links.index(c % n), c // n] = (np.asarray(vals) - xi0[c]).reshape(shape)
        f_grid = np.stack(
            [np.sum((grid[..., a, :] @ design.P[link]) * grid[..., a, :], axis=-1)
             for a, link in enumerate(links)],
            axis=-1,
        )  # (H, G, L): each changing link's e^T P e on the grid  # fmt: skip
        rest = np.ones(n, dtype=bool)
        rest[links] = False
        if self.combine == "sum":
            sq = float(f_base[rest].sum()) + f_grid.sum(axis=-1)
            return 1.0 - np.sqrt(np.maximum(sq, 0.0)) / max(float(self.radii[0]), 1e-300)
        dl = np.maximum(self.radii, 1e-300)
        worst = (np.sqrt(np.maximum(f_grid, 0.0)) / dl[links]).max(axis=-1)
        if rest.any():
            worst = np.maximum(
                worst, float(np.max(np.sqrt(np.maximum(f_base[rest], 0.0)) / dl[rest]))
            )
        return 1.0 - worst

    # -- the Init slice --------------------------------------------------------------------------
    @override
    def slice_boxes(
        self,
        xi0: np.ndarray,
        design: LinearDesign,
        low: np.ndarray,
        high: np.ndarray,
        *,
        cross: bool = True,
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        if self.is_empty:
            return []
        n = design.n_links
        low = np.asarray(low, dtype=np.float64)
        high = np.asarray(high, dtype=np.float64)
        d = low.shape[0]
        m = d // n
        fixed = low == high
        mu, h, kappa = completed_square(xi0, design, m)
        block = np.arange(m)[None, :] * n + np.arange(n)[:, None]  # (N, m)
        pad = _PAD_REL * (np.abs(low) + np.abs(high)) + 1e-300
        lim = 1.0 - CONTAINMENT_MARGIN
        r2 = self.radii**2
        out: list[tuple[np.ndarray, np.ndarray]] = []

        def build(s: np.ndarray) -> None:
            if not np.all(s > 0):
                return
            s = s * (1.0 - _SHRINK)
            for _ in range(_RETRIES):
                a = _rectangle(h, s)  # (N, m)
                lo, hi = np.empty(d), np.empty(d)
                lo[block], hi[block] = mu - a, mu + a
                fmax = block_corner_extrema(
                    mu[None], h[None], kappa[None], (lo - pad)[block][None],
                    (hi + pad)[block][None], False,
                )[0][0, 0]  # fmt: skip
                ok = (
                    fmax.sum() <= lim * r2[0] if self.combine == "sum" else np.all(fmax <= lim * r2)
                )
                if ok:
                    if meets_fixed(lo, hi, low, high):
                        out.append((lo, hi))
                    return
                s = s * (1.0 - 1e-6)

        if self.combine == "each":
            build(r2 - kappa)
            return out
        total = float(r2[0] - kappa.sum())
        if total <= 0:
            return out
        need = np.zeros(n)
        free = np.ones(n, dtype=bool)
        if m == 1 and fixed.any():
            # a fixed joint needs only the budget that reaches its value; the rest is shared
            need = np.where(fixed, h[:, 0, 0] * (low - mu[:, 0]) ** 2 * (1 + 1e-6) + 1e-300, 0)
            free = ~fixed
            if total - float(need.sum()) <= 0 or not free.any():
                need, free = np.zeros(n), np.ones(n, dtype=bool)
        left = total - float(need.sum())
        k_free = int(free.sum())
        build(np.where(free, left / k_free, need))
        if cross and k_free >= 2:
            share = min(0.75, 2.0 / k_free)
            for k in np.flatnonzero(free):
                t = np.where(free, (1.0 - share) * left / (k_free - 1), need)
                t[k] = share * left
                build(t)
        return out

    @override
    def slice_hull(
        self, xi0: np.ndarray, design: LinearDesign, dims: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        forms = QuadraticForms(design.n_links, dims // design.n_links)
        forms.append_set(self, xi0, design)
        box = forms.bbox(0)
        if box is None:
            return None
        lo, hi = np.empty(dims), np.empty(dims)
        lo[forms.block], hi[forms.block] = box
        return lo, hi

    @override
    def slice_volume(self, xi0: np.ndarray, design: LinearDesign, dims: int) -> float:
        n = design.n_links
        m = dims // n
        _, h, kappa = completed_square(xi0, design, m)
        det = np.linalg.det(h) if m > 1 else h[:, 0, 0]
        r2 = self.radii**2
        if self.combine == "sum":
            s = float(r2[0] - kappa.sum())
            if s <= 0:
                return 0.0
            unit = math.pi ** (dims / 2) / math.gamma(dims / 2 + 1)
            return float(unit * s ** (dims / 2) / math.sqrt(float(np.prod(det))))
        s = r2 - kappa
        if np.any(s <= 0):
            return 0.0
        per = 2.0 * np.sqrt(s / det) if m == 1 else math.pi * s / np.sqrt(det)
        return float(np.prod(per))


class QuadraticForms:
    """The quadratic sets of many balls in completed-square form, stacked (for the coverage).

    Per ball ``b``: ``mu`` (B, N, m), ``h`` (B, N, m, m), ``kappa`` (B, N), the single piece's
    radius squared ``d2`` (B,) (0: none) and the per-link radii squared ``dl2`` (B, N)
    (``has_links`` (B,) False: none). A ball contributes its first non-empty set of each
    combination (``"sum"``, ``"each"``); its other sets are the coverage's to handle.

    Attributes:
        n, m: links, and Init coordinates per link (1 at rest, 2 with velocities).
        block: (N, m) the Init coordinate of (link i, component j), ``j N + i``.
    """

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.block = np.arange(m)[None, :] * n + np.arange(n)[:, None]
        self.mu = np.empty((0, n, m))
        self.h = np.empty((0, n, m, m))
        self.kappa = np.empty((0, n))
        self.d2 = np.empty(0)
        self.dl2 = np.empty((0, n))
        self.has_links = np.empty(0, dtype=bool)

    def append(self, sets: Sequence[CertifiedSet], xi0: np.ndarray, design: LinearDesign) -> None:
        """Add one ball (its sets and centre) as the last row."""
        mu, h, kappa = completed_square(xi0, design, self.m)
        d2, dl2, has = 0.0, np.zeros(self.n), False
        have_sum = have_each = False
        for s in sets:
            if not isinstance(s, QuadraticSet):
                continue
            if s.combine == "sum" and not have_sum:
                have_sum = True
                d2 = float(s.radii[0]) ** 2 if s.radii[0] > 0 else 0.0
            elif s.combine == "each" and not have_each:
                have_each = True
                if not s.is_empty:
                    dl2, has = np.asarray(s.radii) ** 2, True
        self.mu = np.concatenate([self.mu, mu[None]])
        self.h = np.concatenate([self.h, h[None]])
        self.kappa = np.concatenate([self.kappa, kappa[None]])
        self.d2 = np.append(self.d2, d2)
        self.dl2 = np.concatenate([self.dl2, dl2[None]])
        self.has_links = np.append(self.has_links, has)

    def append_set(self, s: QuadraticSet, xi0: np.ndarray, design: LinearDesign) -> None:
        """Add one quadratic set alone as the last row."""
        self.append([s], xi0, design)

    def bbox(self, j: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounding box (N, m) of ball ``j``'s quadratic pieces on the Init slice (projections of
        the ellipsoids, widened by a relative 1e-6); None when they are empty."""
        hinv = np.linalg.inv(self.h[j])
        diag = np.maximum(np.einsum("ikk->ik", hinv), 0.0)  # (N, m)
        rad = np.full((self.n, self.m), -np.inf)
        if self.d2[j] > 0:
            s = self.d2[j] - self.kappa[j].sum()
            if s >= 0:
                rad = np.maximum(rad, np.sqrt(s * diag))
        if self.has_links[j]:
            s = self.dl2[j] - self.kappa[j]
            if np.all(s >= 0):
                rad = np.maximum(rad, np.sqrt(s[:, None] * diag))
        if not np.all(np.isfinite(rad)):
            return None
        rad = rad * (1.0 + 1e-6) + 1e-12
        return self.mu[j] - rad, self.mu[j] + rad

    def select(self, idx: np.ndarray | slice) -> QuadraticForms:
        """The rows ``idx`` as a new stack."""
        out = QuadraticForms(self.n, self.m)
        for name in ("mu", "h", "kappa", "d2", "dl2", "has_links"):
            setattr(out, name, getattr(self, name)[idx])
        return out

    @property
    def n_balls(self) -> int:
        """Number of balls B in the stack."""
        return int(self.d2.shape[0])

    def extrema(self, lo: np.ndarray, hi: np.ndarray, want_min: bool) -> tuple[np.ndarray, ...]:
        """Max over the block corners and (optionally) min over the block of ``f_i``, for boxes
        with block bounds ``lo``, ``hi`` (C, N, m): arrays (C, B, N)."""
        return block_corner_extrema(self.mu, self.h, self.kappa, lo, hi, want_min)
