"""The Init-slice box: ``{xi : |xi[:D] - xi0[:D]| <= box, |xi[D:]| <= OFF_SLICE_TOLERANCE}``
(docs/theory.md#box-certificate).

``D = len(box)``: N for offsets of the joint angles (a rest Init), 2N for angles and speeds (a
velocity Init); linear coordinates in the flat layout ``[q, dq, ddq, dddq]``. Certified by
:func:`~ej_gym.certificates.box.certify_box` (the exact joint tube, workspace bounds at the
nominal's pose, the box program verified exactly); a claim about the arm model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from typing_extensions import override

from ej_gym.certificates.sets.base import (
    OFF_SLICE_TOLERANCE,
    CertifiedSet,
    check_unknown,
    register_set_kind,
    vector_field,
)
from ej_gym.certificates.sets.quadratic import meets_fixed

if TYPE_CHECKING:
    from ej_gym.certificates.rollout import Certificate
    from ej_gym.model.linear import LinearDesign

__all__ = ["InitSliceBox", "box_bounds"]


def box_bounds(xi0: np.ndarray, half_widths: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(low, high)`` (D,) of the box about ``xi0[:D]``, rounded inward: each bound one float
    step inside the rounded ``xi0[:D] -+ half_widths``, so the float box lies in the exact one.
    None when the box is empty after rounding."""
    c = np.asarray(xi0, dtype=np.float64)[: half_widths.shape[0]]
    lo = np.nextafter(c - half_widths, np.inf)
    hi = np.nextafter(c + half_widths, -np.inf)
    if np.any(lo > hi):
        return None
    return lo, hi


@register_set_kind
class InitSliceBox(CertifiedSet):
    """The box of Init-slice states about the nominal's start.

    Args:
        half_widths: (D,) half-widths (rad; rad/s for the speed entries when ``D = 2N``),
            finite and >= 0.

    Raises:
        ValueError: half-widths that are not a 1-D list of finite numbers >= 0.
    """

    kind: ClassVar[str] = "box"

    def __init__(self, half_widths: Any) -> None:
        if isinstance(half_widths, np.ndarray):
            half_widths = half_widths.tolist()
        self._half = vector_field({"box": half_widths}, "box", "InitSliceBox")
        if self._half.shape[0] < 1:
            raise ValueError("InitSliceBox.box: needs at least one half-width")

    @property
    def half_widths(self) -> np.ndarray:
        """(D,) the half-widths; read-only."""
        return self._half

    @property
    def dims(self) -> int:
        """D, the Init coordinates the box spans (N or 2N)."""
        return int(self._half.shape[0])

    @override
    @property
    def is_empty(self) -> bool:
        return not bool(np.any(self._half > 0))

    @override
    def check_shape(self, n_links: int, init_dims: int | None = None) -> None:
        if self.dims not in {n_links, 2 * n_links}:
            raise ValueError(
                f"InitSliceBox.box: must be (N,) or (2N,) finite and >= 0 (N={n_links}), "
                f"got {self.dims} entries"
            )
        if init_dims is not None and self.dims != init_dims:
            raise ValueError(f"its box has {self.dims} entries; Init has {init_dims} dimensions")

    @override
    def describe(self) -> str:
        return f"box={np.array2string(self._half, precision=3)}"

    def bounds(self, xi0: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The box in Init coordinates, rounded inward (:func:`box_bounds`)."""
        return box_bounds(xi0, self._half)

    # -- membership ------------------------------------------------------------------------------
    @override
    def contains_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        xi = np.asarray(xi, dtype=np.float64)
        d = self.dims
        near = np.all(np.abs(xi[..., :d] - xi0[:d]) <= self._half, axis=-1)
        return near & np.all(np.abs(xi[..., d:]) <= OFF_SLICE_TOLERANCE, axis=-1)

    @override
    def margin_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        xi = np.asarray(xi, dtype=np.float64)
        d = self.dims
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.abs(xi[..., :d] - xi0[:d]) / np.maximum(self._half, 1e-300)
        return np.where(
            np.all(np.abs(xi[..., d:]) <= OFF_SLICE_TOLERANCE, axis=-1),
            1.0 - np.max(ratio, axis=-1),
            -np.inf,
        )

    @override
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
        base = np.asarray(xi_base, dtype=np.float64)
        d = self.dims
        half = np.maximum(self._half, 1e-300)
        off = np.abs(base).copy()  # the coordinates beyond the box must be ~0 (on its slice)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio_base = np.abs(base[:d] - xi0[:d]) / half
        fixed = np.ones(d, dtype=bool)
        worst = np.zeros((len(ys), len(xs)))
        on = np.ones((len(ys), len(xs)), dtype=bool)
        for c, vals, shape in ((i, xs, (1, -1)), (j, ys, (-1, 1))):
            vals = np.asarray(vals, dtype=np.float64)
            if c < d:
                fixed[c] = False
                with np.errstate(divide="ignore", invalid="ignore"):
                    worst = np.maximum(worst, (np.abs(vals - xi0[c]) / half[c]).reshape(shape))
            else:
                off[c] = 0.0
                on = on & (np.abs(vals) <= OFF_SLICE_TOLERANCE).reshape(shape)
        if fixed.any():
            worst = np.maximum(worst, float(np.max(ratio_base[fixed])))
        on = on & bool(np.all(off[d:] <= OFF_SLICE_TOLERANCE))
        return np.where(on, 1.0 - worst, -np.inf)

    # -- the Init slice --------------------------------------------------------------------------
    def slice_boxes(
        self,
        xi0: np.ndarray,
        design: LinearDesign,
        low: np.ndarray,
        high: np.ndarray,
        *,
        cross: bool = True,
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The box itself as Init points, bounds rounded inward: a box of ``D_b < D`` dimensions
        certifies the points whose coordinates beyond ``D_b`` are 0 (bounds ``[0, 0]`` there);
        one of ``D_b > D`` its slice at zero speeds when ``0`` lies in its bounds beyond ``D``."""
        low = np.asarray(low, dtype=np.float64)
        high = np.asarray(high, dtype=np.float64)
        on = self._on_slice(xi0, low.shape[0])
        if on is None or not meets_fixed(*on, low, high):
            return []
        return [on]

    def _on_slice(self, xi0: np.ndarray, dims: int) -> tuple[np.ndarray, np.ndarray] | None:
        bb = self.bounds(xi0)
        if bb is None:
            return None
        blo, bhi = bb
        db = blo.shape[0]
        if db > dims and not bool(np.all((blo[dims:] <= 0.0) & (bhi[dims:] >= 0.0))):
            return None
        lo, hi = np.zeros(dims), np.zeros(dims)
        k = min(dims, db)
        lo[:k], hi[:k] = blo[:k], bhi[:k]
        return lo, hi

    @override
    def slice_hull(
        self, xi0: np.ndarray, design: LinearDesign, dims: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        d = self.dims
        c = np.asarray(xi0, dtype=np.float64)[:d]
        rad = self._half * (1.0 + 1e-6) + 1e-12 + 1e-15 * np.abs(c)
        lo, hi = np.zeros(dims), np.zeros(dims)
        k = min(d, dims)
        lo[:k], hi[:k] = (c - rad)[:k], (c + rad)[:k]
        return lo, hi

    @override
    def slice_volume(self, xi0: np.ndarray, design: LinearDesign, dims: int) -> float:
        if self.dims < dims:
            return 0.0
        return float(np.prod(2.0 * self._half[:dims]))

    # -- files and proof -------------------------------------------------------------------------
    @override
    def to_fields(self) -> dict[str, Any]:
        return {"box": self._half.tolist()}

    @override
    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> InitSliceBox:
        check_unknown(data, {"box"}, "InitSliceBox")
        return cls(vector_field(data, "box", "InitSliceBox"))

    @override
    def proven_by(self, certificate: Certificate) -> str | None:
        if self.is_empty:
            return None
        got = certificate.box
        if got is None or got.shape != self._half.shape or np.any(self._half > got):
            shown = None if got is None else got.tolist()
            return f"stored box {self._half.tolist()} exceeds recomputed {shown}"
        return None
