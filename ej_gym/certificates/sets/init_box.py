"""The Init-slice box: ``{xi : |xi[:D] - xi0[:D]| <= box, |xi[D:]| <= off_slice}``
(docs/theory.md#box-certificate).

``D = len(box)``: N for offsets of the joint angles (a rest Init), 2N for angles and speeds (a
velocity Init); linear coordinates in the flat layout ``[q, dq, ddq, dddq]``; ``off_slice`` the
set's tolerance in the coordinates Init fixes (one per derivative order ``dq, ddq, dddq``).
Certified by :func:`~ej_gym.certificates.box.certify_box` (the exact joint tube, workspace bounds
at the nominal's pose, the box program verified exactly); a claim about the arm model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from typing_extensions import override

from ej_gym.certificates.sets.base import (
    OFF_SLICE_TOLERANCE,
    PROOF_FIELDS,
    CertifiedSet,
    ProofRecord,
    check_unknown,
    register_set_kind,
    vector_field,
)
from ej_gym.certificates.sets.quadratic import meets_fixed

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.checker import CheckContext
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
        proof: what the checker needs (:class:`~ej_gym.certificates.sets.base.ProofRecord`).
        off_slice: (3,) the tolerance in the coordinates Init fixes, per derivative order
            (``|dq|`` at rest, ``|ddq|``, ``|dddq|``; rad/s, rad/s^2, rad/s^3), finite and >= 0;
            default :data:`~ej_gym.certificates.sets.base.OFF_SLICE_TOLERANCE` for each.

    Raises:
        ValueError: half-widths that are not a 1-D list of finite numbers >= 0, or an
            ``off_slice`` that is not 3 such numbers.
    """

    kind: ClassVar[str] = "box"

    def __init__(
        self, half_widths: Any, proof: ProofRecord | None = None, off_slice: Any = None
    ) -> None:
        if isinstance(half_widths, np.ndarray):
            half_widths = half_widths.tolist()
        self._half = vector_field({"box": half_widths}, "box", "InitSliceBox")
        if self._half.shape[0] < 1:
            raise ValueError("InitSliceBox.box: needs at least one half-width")
        self._proof = ProofRecord() if proof is None else proof
        self._stored_tol = off_slice is not None
        if off_slice is None:
            off_slice = [OFF_SLICE_TOLERANCE] * 3
        if isinstance(off_slice, np.ndarray):
            off_slice = off_slice.tolist()
        self._tol = vector_field({"off_slice": off_slice}, "off_slice", "InitSliceBox")
        if self._tol.shape != (3,):
            raise ValueError(
                f"InitSliceBox.off_slice: must be 3 tolerances (dq, ddq, dddq), got "
                f"{self._tol.shape[0]}"
            )

    @property
    @override
    def proof(self) -> ProofRecord:
        return self._proof

    @property
    def off_slice(self) -> np.ndarray:
        """(3,) the tolerance off the slice per derivative order (``dq``, ``ddq``, ``dddq``)."""
        return self._tol

    def off_slice_bounds(self, n_links: int) -> np.ndarray:
        """``|xi[D:]| <=`` these, (4N - D,): the tolerance of each fixed coordinate."""
        order = np.arange(self.dims, 4 * n_links) // n_links  # derivative order, 1..3
        return self._tol[order - 1]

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
        tol = self.off_slice_bounds(xi.shape[-1] // 4)
        return near & np.all(np.abs(xi[..., d:]) <= tol, axis=-1)

    @override
    def contains_enclosure(
        self, lo: np.ndarray, hi: np.ndarray, xi0: np.ndarray, design: LinearDesign
    ) -> np.ndarray:
        """The enclosure within the box's bounds rounded inward (:func:`box_bounds`) and within
        the tolerance off the slice."""
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        d = self.dims
        bb = self.bounds(xi0)
        if bb is None:
            return np.zeros(lo.shape[:-1], dtype=bool)
        tol = self.off_slice_bounds(lo.shape[-1] // 4)
        near = np.all((lo[..., :d] >= bb[0]) & (hi[..., :d] <= bb[1]), axis=-1)
        return near & np.all((hi[..., d:] <= tol) & (lo[..., d:] >= -tol), axis=-1)

    @override
    def margin_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        xi = np.asarray(xi, dtype=np.float64)
        d = self.dims
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.abs(xi[..., :d] - xi0[:d]) / np.maximum(self._half, 1e-300)
        return np.where(
            np.all(np.abs(xi[..., d:]) <= self.off_slice_bounds(xi.shape[-1] // 4), axis=-1),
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
        tol = np.concatenate([np.zeros(d), self.off_slice_bounds(base.shape[0] // 4)])
        for c, vals, shape in ((i, xs, (1, -1)), (j, ys, (-1, 1))):
            vals = np.asarray(vals, dtype=np.float64)
            if c < d:
                fixed[c] = False
                with np.errstate(divide="ignore", invalid="ignore"):
                    worst = np.maximum(worst, (np.abs(vals - xi0[c]) / half[c]).reshape(shape))
            else:
                off[c] = 0.0
                on = on & (np.abs(vals) <= tol[c]).reshape(shape)
        if fixed.any():
            worst = np.maximum(worst, float(np.max(ratio_base[fixed])))
        on = on & bool(np.all(off[d:] <= tol[d:]))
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
        out: dict[str, Any] = {"box": self._half.tolist(), **self._proof.to_fields()}
        if self._stored_tol:
            out["off_slice"] = self._tol.tolist()
        return out

    @override
    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> InitSliceBox:
        check_unknown(data, {"box", "off_slice", *PROOF_FIELDS}, "InitSliceBox")
        tol = vector_field(data, "off_slice", "InitSliceBox") if "off_slice" in data else None
        return cls(
            vector_field(data, "box", "InitSliceBox"),
            ProofRecord.from_fields(data, "InitSliceBox"),
            tol,
        )

    @override
    def check(self, ball: CertifiedBall, context: CheckContext) -> str | None:
        from ej_gym.certificates.checker import check_box

        return check_box(self, ball, context)

    @override
    def proven_by(self, certificate: Certificate) -> str | None:
        if self.is_empty:
            return None
        got = certificate.box
        if got is None or got.shape != self._half.shape or np.any(self._half > got):
            shown = None if got is None else got.tolist()
            return f"stored box {self._half.tolist()} exceeds recomputed {shown}"
        return None
