"""A certified ball: one demonstration (its start and signal) and the certified sets of initial
states that its signal provably steers to the Goal without collision.

The sets are :class:`~ej_gym.certificates.sets.CertifiedSet` values, each relative to the
start's linear coordinates ``xi0`` (:mod:`ej_gym.certificates.sets`); the ball covers a state
when one of its sets contains it. Everything a consumer needs from a ball goes through its sets.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.certificates.sets import (
    CertifiedSet,
    InitSliceBox,
    PerLinkBall,
    RadiusBall,
)

if TYPE_CHECKING:
    from ej_gym.model.linear import LinearDesign

__all__ = ["CertifiedBall"]


@dataclasses.dataclass(frozen=True, eq=False)
class CertifiedBall:
    """A demonstration and its certified sets of initial states.

    Attributes:
        x0: (4N,) nominal initial state ``(q, theta, dq, dtheta)``.
        xi0: (4N,) its linear coordinates.
        v: (steps, N) signal, rad/s^4, one row per control period.
        dt: control period, s.
        sets: the certified sets (:class:`~ej_gym.certificates.sets.CertifiedSet`), each
            certified for ``v``; empty ones are kept as given.

    Raises:
        ValueError: non-finite arrays, inconsistent shapes, a non-positive ``dt``, or a set that
            is not a ``CertifiedSet`` or does not fit the arm (naming it).
    """

    x0: np.ndarray
    xi0: np.ndarray
    v: np.ndarray
    dt: float
    sets: tuple[CertifiedSet, ...] = ()

    def __post_init__(self) -> None:
        for name in ("x0", "xi0", "v"):
            try:
                arr = np.array(getattr(self, name), dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"CertifiedBall.{name}: must be a numeric array") from None
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"CertifiedBall.{name}: must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.v.ndim != 2 or self.x0.shape != self.xi0.shape or self.x0.ndim != 1:
            raise ValueError("CertifiedBall: x0, xi0 must be (4N,) and v (steps, N)")
        if self.x0.shape[0] != 4 * self.v.shape[1]:
            raise ValueError("CertifiedBall: v has a different number of links than x0")
        dt = self.dt
        if isinstance(dt, bool) or not isinstance(dt, int | float | np.floating | np.integer):
            raise ValueError(f"CertifiedBall.dt: must be a number, got {type(dt).__name__}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"CertifiedBall.dt: must be > 0, got {dt}")
        object.__setattr__(self, "dt", float(dt))
        sets = tuple(self.sets)
        n = self.n_links
        for k, s in enumerate(sets):
            if not isinstance(s, CertifiedSet):
                raise ValueError(
                    f"CertifiedBall.sets[{k}]: must be a CertifiedSet, got {type(s).__name__}"
                )
            s.check_shape(n)
        object.__setattr__(self, "sets", sets)

    @classmethod
    def from_radii(
        cls,
        x0: Any,
        xi0: Any,
        delta: float,
        deltas: Any,
        v: Any,
        dt: float,
        box: Any = None,
    ) -> CertifiedBall:
        """A ball of the built-in kinds: the Init-slice box (when ``box`` is given), the per-link
        set (when ``deltas`` is given) and the single ball (when ``delta > 0``), in that order."""
        sets: list[CertifiedSet] = []
        if box is not None:
            sets.append(InitSliceBox(box))
        if deltas is not None:
            sets.append(PerLinkBall(deltas))
        if float(delta) != 0.0 or (box is None and deltas is None):
            sets.append(RadiusBall(delta))
        return cls(x0, xi0, v, dt, tuple(sets))

    def with_sets(self, sets: Iterable[CertifiedSet]) -> CertifiedBall:
        """The same demonstration with other sets."""
        return CertifiedBall(self.x0, self.xi0, self.v, self.dt, tuple(sets))

    @property
    def n_links(self) -> int:
        """Number of links N."""
        return int(self.v.shape[1])

    @property
    def is_empty(self) -> bool:
        """True when no set certifies a state other than ``x0``."""
        return all(s.is_empty for s in self.sets)

    def first(self, kind: type[CertifiedSet]) -> CertifiedSet | None:
        """The first set of the given class, or None."""
        return next((s for s in self.sets if isinstance(s, kind)), None)

    # -- the built-in kinds, read-only ------------------------------------------------------------
    @property
    def delta(self) -> float:
        """The single ball's radius (psi units, rad); 0 when there is none."""
        s = self.first(RadiusBall)
        return 0.0 if s is None else s.delta  # type: ignore[attr-defined]

    @property
    def deltas(self) -> np.ndarray | None:
        """(N,) the per-link radii, or None."""
        s = self.first(PerLinkBall)
        return None if s is None else s.deltas  # type: ignore[attr-defined]

    @property
    def box(self) -> np.ndarray | None:
        """(D,) the Init-slice box's half-widths (centred at :attr:`box_center`), or None."""
        s = self.first(InitSliceBox)
        return None if s is None else s.half_widths  # type: ignore[attr-defined]

    @property
    def box_center(self) -> np.ndarray | None:
        """(D,) centre of the Init-slice box in Init coordinates, ``xi0[:D]``; None without one."""
        box = self.box
        return None if box is None else self.xi0[: box.shape[0]].copy()

    def box_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(low, high)`` (D,) of the Init-slice box, rounded inward; None without one, or when
        it is empty after rounding."""
        s = self.first(InitSliceBox)
        return None if s is None else s.bounds(self.xi0)  # type: ignore[attr-defined]

    # -- membership -------------------------------------------------------------------------------
    def contains_xi(self, xi: np.ndarray, design: LinearDesign) -> np.ndarray:
        """Whether states with linear coordinates ``xi`` (..., 4N) lie in some set; bool (...)."""
        xi = np.asarray(xi, dtype=np.float64)
        inside = np.zeros(xi.shape[:-1], dtype=bool)
        for s in self.sets:
            inside = inside | s.contains_xi(xi, self.xi0, design)
        return inside

    def margin_xi(self, xi: np.ndarray, design: LinearDesign) -> np.ndarray:
        """The largest of the sets' relative margins (``> 0`` inside; ``-inf`` without sets)."""
        xi = np.asarray(xi, dtype=np.float64)
        out = np.full(xi.shape[:-1], -np.inf)
        for s in self.sets:
            out = np.maximum(out, s.margin_xi(xi, self.xi0, design))
        return out

    def margin_on_plane(
        self,
        design: LinearDesign,
        xi_base: np.ndarray,
        i: int,
        j: int,
        xs: np.ndarray,
        ys: np.ndarray,
    ) -> np.ndarray:
        """:meth:`margin_xi` on the plane ``xi = xi_base`` with ``xi[i] = xs``, ``xi[j] = ys``:
        (H, G) for ``xs`` (G,), ``ys`` (H,)."""
        out = np.full((len(ys), len(xs)), -np.inf)
        for s in self.sets:
            out = np.maximum(out, s.margin_on_plane(self.xi0, design, xi_base, i, j, xs, ys))
        return out

    # -- the Init slice ---------------------------------------------------------------------------
    def slice_boxes(
        self, design: LinearDesign, low: np.ndarray, high: np.ndarray, *, cross: bool = True
    ) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """Every set's proven boxes of Init points: ``[(set index, lo (D,), hi (D,)), ...]``."""
        out: list[tuple[int, np.ndarray, np.ndarray]] = []
        for k, s in enumerate(self.sets):
            out.extend((k, lo, hi) for lo, hi in s.slice_boxes(self.xi0, design, low, high,
                                                               cross=cross))  # fmt: skip
        return out

    def slice_hull(
        self, design: LinearDesign, dims: int, sets: Iterable[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """A box (D,) holding the Init slice of the sets (all, or the indices ``sets``), or
        None when every slice is empty."""
        lo: np.ndarray | None = None
        hi: np.ndarray | None = None
        picked = range(len(self.sets)) if sets is None else sets
        for k in picked:
            hull = self.sets[k].slice_hull(self.xi0, design, dims)
            if hull is None:
                continue
            lo = hull[0] if lo is None else np.minimum(lo, hull[0])
            hi = hull[1] if hi is None else np.maximum(hi, hull[1])
        return None if lo is None or hi is None else (lo, hi)

    def assumptions(self) -> list[dict[str, Any]]:
        """Each set's model assumptions (:meth:`CertifiedSet.assumptions`), in order."""
        return [s.assumptions() for s in self.sets]

    def __repr__(self) -> str:
        parts = [s.describe() for s in self.sets] or ["no sets"]
        parts.append(f"steps={self.v.shape[0]}, dt={self.dt:g}")
        return f"CertifiedBall({', '.join(parts)})"
