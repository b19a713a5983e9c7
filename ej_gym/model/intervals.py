"""Rigorous interval arithmetic on numpy arrays (midpoint-radius form, outward rounding).

An :class:`Interval` holds arrays ``mid`` and ``rad`` (``rad >= 0``) of one shape and stands for
every real array ``x`` with ``|x - mid| <= rad`` elementwise. Every operation returns an interval
that contains the exact result of the operation applied to every pair of members: it computes
the midpoint in floating point and a radius that bounds both the spread of the inputs and the
rounding of the midpoint, itself rounded upward.

The rounding model (IEEE 754 binary64, round to nearest, ``u = 2^-53``, ``eta = 2^-1074`` the
smallest subnormal): an elementary operation returns ``fl(z) = z (1 + d) + e`` with ``|d| <= u``
and ``|e| <= eta / 2``, so ``|fl(z) - z| <= 2 u |fl(z)| + eta``. A sum of ``k`` nonnegative
floats computed in any order is at most ``(1 + 2 k u)`` times its float value plus ``k eta``
(Higham, ``gamma_k``). Radii are sums of at most a few nonnegative terms; :func:`up` multiplies
such a float by ``1 + 2^-48`` (more than ``(1 + u)^k`` for ``k <= 16``) and adds ``16 eta``, an
upper bound of the exact value of the expression it was computed from. ``cos`` and ``sin`` of a
float are trusted to within 2 ulps of the exact value (glibc's are within 1).

Reductions (:meth:`Interval.sum`, :func:`dot`) bound the rounding of the float sum by
``gamma_n`` times the sum of the terms' magnitudes, whatever order numpy sums in: the enclosure
does not depend on the CPU, the BLAS or the thread count (no BLAS routine is used).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Interval", "dot", "solve_enclosure", "up"]

U = 2.0**-53
"""The unit roundoff of binary64."""
ETA = 2.0**-1074
"""The smallest positive subnormal binary64 number."""
_UP = 1.0 + 2.0**-48
_TRIG_ULPS = 4.0 * U  # |fl(cos x) - cos x| <= 2 ulps <= 4 u (|cos| <= 1)
_HYBRID_STEPS = 24


def up(x: Any) -> np.ndarray:
    """An upper bound of the exact value of a nonnegative float expression of at most 16
    rounded operations on nonnegative terms: ``x (1 + 2^-48) + 16 eta``."""
    return np.asarray(x, dtype=np.float64) * _UP + 16.0 * ETA


def _gamma(n: int) -> float:
    """An upper bound of ``gamma_n = n u / (1 - n u)`` (the relative error of an n-term sum)."""
    return 2.0 * n * U


class Interval:
    """An interval array ``[mid - rad, mid + rad]`` (see the module docstring).

    Args:
        mid: the midpoints (any shape).
        rad: the radii (broadcast to ``mid``'s shape), >= 0; default 0 (exact values).

    Raises:
        ValueError: a non-finite midpoint or a negative or non-finite radius.
    """

    __slots__ = ("mid", "rad")
    __array_priority__ = 1000  # numpy defers to our operators

    def __init__(self, mid: Any, rad: Any = 0.0) -> None:
        m = np.asarray(mid, dtype=np.float64)
        r = np.broadcast_to(np.asarray(rad, dtype=np.float64), m.shape)
        if not np.all(np.isfinite(m)):
            raise ValueError("Interval: the midpoints must be finite")
        if not (np.all(np.isfinite(r)) and np.all(r >= 0)):
            raise ValueError("Interval: the radii must be finite and >= 0")
        self.mid = m
        self.rad = np.array(r)

    @classmethod
    def _make(cls, mid: np.ndarray, rad: np.ndarray) -> Interval:
        """An interval from computed arrays, unchecked (operations stay finite or flag it in
        :attr:`finite`)."""
        out = object.__new__(cls)
        out.mid = mid
        out.rad = rad
        return out

    @property
    def finite(self) -> bool:
        """Whether every midpoint and radius is finite (an overflow leaves no bound)."""
        return bool(np.all(np.isfinite(self.mid)) and np.all(np.isfinite(self.rad)))

    @classmethod
    def hull(cls, lo: Any, hi: Any) -> Interval:
        """The smallest float interval holding ``[lo, hi]`` (``lo <= hi``), rounded outward."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if np.any(lo > hi):
            raise ValueError("Interval.hull: lo must be <= hi")
        mid = 0.5 * lo + 0.5 * hi
        rad = up(np.maximum(hi - mid, mid - lo) + 2.0 * U * np.abs(mid))
        return cls(mid, rad)

    @staticmethod
    def exact(x: Any) -> Interval:
        """The floats ``x`` as point intervals."""
        return Interval(x, 0.0)

    # -- views -----------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        """The arrays' shape."""
        return self.mid.shape

    @property
    def lo(self) -> np.ndarray:
        """Lower bounds, rounded down."""
        return np.nextafter(self.mid - self.rad, -np.inf)

    @property
    def hi(self) -> np.ndarray:
        """Upper bounds, rounded up."""
        return np.nextafter(self.mid + self.rad, np.inf)

    @property
    def mag(self) -> np.ndarray:
        """An upper bound of ``|x|`` over the interval, ``|mid| + rad`` rounded up."""
        return up(np.abs(self.mid) + self.rad)

    def __getitem__(self, idx: Any) -> Interval:
        return Interval._make(self.mid[idx], self.rad[idx])

    def __len__(self) -> int:
        return len(self.mid)

    def reshape(self, *shape: Any) -> Interval:
        """The same interval with another shape."""
        return Interval(self.mid.reshape(*shape), self.rad.reshape(*shape))

    def swapaxes(self, a: int, b: int) -> Interval:
        """Axes ``a`` and ``b`` exchanged."""
        return Interval(np.swapaxes(self.mid, a, b), np.swapaxes(self.rad, a, b))

    def broadcast_to(self, shape: tuple[int, ...]) -> Interval:
        """Broadcast to ``shape``."""
        return Interval(np.broadcast_to(self.mid, shape), np.broadcast_to(self.rad, shape))

    def contains(self, x: Any) -> np.ndarray:
        """Whether the floats ``x`` lie in the interval (elementwise)."""
        return np.abs(np.asarray(x, dtype=np.float64) - self.mid) <= self.rad

    def __repr__(self) -> str:
        return f"Interval(shape={self.shape}, max radius={float(np.max(self.rad, initial=0)):.3g})"

    # -- arithmetic -----------------------------------------------------------------------------
    @staticmethod
    def _as(x: Any) -> Interval:
        if isinstance(x, Interval):
            return x
        m = np.asarray(x, dtype=np.float64)
        return Interval._make(m, np.zeros_like(m))

    def __neg__(self) -> Interval:
        return Interval._make(-self.mid, self.rad)

    def __add__(self, other: Any) -> Interval:
        o = Interval._as(other)
        m = self.mid + o.mid
        return Interval._make(m, up(self.rad + o.rad + 2.0 * U * np.abs(m) + ETA))

    __radd__ = __add__

    def __sub__(self, other: Any) -> Interval:
        o = Interval._as(other)
        m = self.mid - o.mid
        return Interval._make(m, up(self.rad + o.rad + 2.0 * U * np.abs(m) + ETA))

    def __rsub__(self, other: Any) -> Interval:
        return Interval._as(other) - self

    def __mul__(self, other: Any) -> Interval:
        o = Interval._as(other)
        m = self.mid * o.mid
        spread = np.abs(self.mid) * o.rad + self.rad * np.abs(o.mid) + self.rad * o.rad
        return Interval._make(m, up(spread + 2.0 * U * np.abs(m) + ETA))

    __rmul__ = __mul__

    def square(self) -> Interval:
        """``x^2`` (the same as ``x * x`` for a point, tighter for a wide interval about 0)."""
        m = self.mid * self.mid
        spread = 2.0 * np.abs(self.mid) * self.rad + self.rad * self.rad
        return Interval._make(m, up(spread + 2.0 * U * m + ETA))

    def reciprocal(self) -> Interval:
        """``1 / x`` for intervals of positive numbers.

        Raises:
            ValueError: an interval that is not strictly positive.
        """
        low = (self.mid - self.rad) * (1.0 - 4.0 * U)
        if not np.all(low > 0):
            raise ValueError("Interval.reciprocal: the interval must be strictly positive")
        m = 1.0 / self.mid
        # |1/x - 1/mid| = |mid - x| / (x mid) <= rad / (low mid)
        return Interval._make(
            m, up(self.rad / (low * self.mid) * (1.0 + 4.0 * U) + 2.0 * U * m + ETA)
        )

    def __truediv__(self, other: Any) -> Interval:
        return self * Interval._as(other).reciprocal()

    def cos(self) -> Interval:
        """``cos x``: ``|cos(m + t) - cos m| <= |sin m| |t| + t^2 / 2``."""
        c = np.cos(self.mid)
        s = np.abs(np.sin(self.mid)) + _TRIG_ULPS
        rad = up(s * self.rad + 0.5 * self.rad * self.rad + _TRIG_ULPS)
        return Interval._make(c, np.minimum(rad, 2.0))

    def sin(self) -> Interval:
        """``sin x``: ``|sin(m + t) - sin m| <= |cos m| |t| + t^2 / 2``."""
        s = np.sin(self.mid)
        c = np.abs(np.cos(self.mid)) + _TRIG_ULPS
        rad = up(c * self.rad + 0.5 * self.rad * self.rad + _TRIG_ULPS)
        return Interval._make(s, np.minimum(rad, 2.0))

    def sum(self, axis: int = -1) -> Interval:
        """The sum over ``axis``, whatever order numpy adds in."""
        n = self.mid.shape[axis]
        m = np.sum(self.mid, axis=axis)
        total = np.sum(self.rad, axis=axis) * (1.0 + _gamma(n))
        err = _gamma(n) * np.sum(np.abs(self.mid), axis=axis) * (1.0 + _gamma(n))
        return Interval._make(m, up(total + err + 2.0 * U * np.abs(m) + (n + 1) * ETA))

    def cumsum(self, axis: int = -1) -> Interval:
        """Running sums over ``axis`` (each bounded as :meth:`sum` bounds its terms)."""
        n = self.mid.shape[axis]
        m = np.cumsum(self.mid, axis=axis)
        g = _gamma(n)
        total = np.cumsum(self.rad, axis=axis) * (1.0 + g)
        err = g * np.cumsum(np.abs(self.mid), axis=axis) * (1.0 + g)
        return Interval._make(m, up(total + err + 2.0 * U * np.abs(m) + (n + 1) * ETA))

    def rev_cumsum(self, axis: int = -1) -> Interval:
        """Running sums from the end of ``axis`` (``S^T x`` for the lower-triangular ones ``S``)."""
        flipped = Interval(np.flip(self.mid, axis), np.flip(self.rad, axis)).cumsum(axis)
        return Interval(np.flip(flipped.mid, axis), np.flip(flipped.rad, axis))

    def diff(self, axis: int = -1) -> Interval:
        """``x_k - x_{k-1}`` with ``x_{-1} = 0`` (``S^-1 x``)."""
        mid = np.moveaxis(self.mid, axis, -1)
        rad = np.moveaxis(self.rad, axis, -1)
        pm = np.concatenate([np.zeros_like(mid[..., :1]), mid[..., :-1]], axis=-1)
        pr = np.concatenate([np.zeros_like(rad[..., :1]), rad[..., :-1]], axis=-1)
        out = Interval(mid, rad) - Interval(pm, pr)
        return Interval(np.moveaxis(out.mid, -1, axis), np.moveaxis(out.rad, -1, axis))

    def union(self, other: Interval) -> Interval:
        """The smallest float interval holding both (elementwise)."""
        return Interval.hull(np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))

    def widen(self, r: Any) -> Interval:
        """The interval with its radius increased by ``r`` (>= 0)."""
        return Interval(self.mid, up(self.rad + np.asarray(r, dtype=np.float64)))


def dot(a: Interval, b: Interval) -> Interval:
    """``sum_j a[..., j] b[..., j]`` (broadcast leading axes), the products and the sum bounded
    as in :class:`Interval`: ``(a * b).sum(-1)``."""
    return (a * b).sum(-1)


def matvec(a: Interval, x: Interval) -> Interval:
    """``A x`` for ``a`` (..., N, M) and ``x`` (..., M): (..., N)."""
    return dot(a, Interval(x.mid[..., None, :], x.rad[..., None, :]))


def solve_enclosure(a: Interval, b: Interval, spd_floor: Any = None) -> Interval:
    """An enclosure of ``{A^-1 y : A in a, y in b}`` for ``a`` (..., N, N), ``b`` (..., N).

    With ``C`` a float approximate inverse of ``mid(a)``, ``y0 = C mid(b)`` and ``z = x - y0``:
    ``A z = y - A y0``, so ``z = C (y - A y0) + (I - C A) z``. With the interval ``R`` holding
    ``I - C A`` and ``r`` holding ``C (y - A y0)``, ``beta = max_i sum_j |R_ij| < 1`` gives
    ``|z|_inf <= |r|_inf / (1 - beta) =: zeta`` (a contraction), and then
    ``z in r + R [-zeta, zeta]``, so ``x in y0 + r + R [-zeta, zeta]``.

    With ``spd_floor`` (..., a lower bound of the smallest eigenvalue of every symmetric matrix
    of ``a``), also ``|x|_inf <= |x|_2 <= |y|_2 / spd_floor``, and from
    ``x = C y + (I - C A) x`` every bound ``|x| <= X`` gives ``|x| <= |C [y]| + |R| X`` (iterated
    from the 2-norm bound, kept where smaller) and ``x in C [y] + R [-X, X]``; the result is the
    intersection of the enclosures that apply (each holds, so their intersection does).

    Raises:
        ValueError: where no enclosure applies (``beta >= 1`` and no floor).
    """
    n = a.mid.shape[-1]
    try:
        c = np.linalg.inv(a.mid)  # any approximation works: the enclosure checks itself
    except np.linalg.LinAlgError:
        if spd_floor is None:
            raise ValueError(
                "solve_enclosure: the interval matrix is too wide or near singular (its midpoint "
                "is singular)"
            ) from None
        c = np.zeros_like(a.mid)
    y0 = np.einsum("...ij,...j->...i", c, b.mid)
    ci = Interval.exact(c)
    a_t = a.swapaxes(-1, -2)  # (A^T)_jk = A_kj
    ca = dot(
        Interval(c[..., :, None, :]), Interval(a_t.mid[..., None, :, :], a_t.rad[..., None, :, :])
    )  # (..., N, N): (C A)_ij = sum_k C_ik A_kj
    eye = np.broadcast_to(np.eye(n), a.mid.shape)
    big_r = Interval.exact(eye) - ca
    row_mag = up(np.sum(big_r.mag, axis=-1) * (1.0 + _gamma(n)))  # (..., N)
    beta = np.max(row_mag, axis=-1)
    lo = np.full(b.shape, -np.inf)
    hi = np.full(b.shape, np.inf)
    contracts = beta < 1.0
    if np.any(contracts):
        resid = b - matvec(a, Interval.exact(y0))
        r = matvec(ci, resid)
        safe = np.where(contracts, 1.0 - beta, 1.0)
        zeta = up(np.max(r.mag, axis=-1) / (safe * (1.0 - 4.0 * U)))
        k = (
            Interval.exact(y0)
            + r
            + Interval._make(np.zeros_like(y0), up(row_mag * zeta[..., None]))
        )
        lo = np.where(contracts[..., None], k.lo, lo)
        hi = np.where(contracts[..., None], k.hi, hi)
    if spd_floor is not None:
        floor = np.asarray(spd_floor, dtype=np.float64) * (1.0 - 4.0 * U)
        if not np.all(floor > 0):
            raise ValueError("solve_enclosure: spd_floor must be > 0")
        norm_y = up(np.sqrt(up(np.sum(b.mag**2, axis=-1) * (1.0 + _gamma(n)))) * (1.0 + 4.0 * U))
        bound = np.broadcast_to(up(norm_y / floor)[..., None], y0.shape).copy()
        # x = C y + (I - C A) x: every valid bound |x| <= X gives another, |C y| + |R| X; the
        # iterates only shrink (each kept where smaller) and each is a bound
        cy = matvec(ci, b)
        cy_mag = cy.mag
        r_mag = big_r.mag
        for _ in range(_HYBRID_STEPS):
            nxt = up(cy_mag + up(np.sum(r_mag * bound[..., None, :], axis=-1) * (1.0 + _gamma(n))))
            if np.all(nxt >= bound):
                break
            bound = np.minimum(bound, nxt)
        lo = np.maximum(lo, np.nextafter(-bound, -np.inf))
        hi = np.minimum(hi, np.nextafter(bound, np.inf))
        spread = up(np.sum(r_mag * bound[..., None, :], axis=-1) * (1.0 + _gamma(n)))
        lo = np.maximum(lo, np.nextafter(cy.lo - spread, -np.inf))
        hi = np.minimum(hi, np.nextafter(cy.hi + spread, np.inf))
    if not np.all(np.isfinite(lo) & np.isfinite(hi)):
        raise ValueError(
            "solve_enclosure: the interval matrix is too wide or near singular "
            f"(contraction {float(np.max(beta)):.3g} >= 1)"
        )
    return Interval.hull(lo, np.maximum(hi, lo))
