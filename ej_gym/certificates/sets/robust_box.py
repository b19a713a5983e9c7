"""The robust Init-slice box: a box of Init states that the signal steers to the Goal without
collision for every plant of an uncertainty box, with the commanded torque within the motors'
limits throughout (docs/theory.md#robust-tube).

The same set as :class:`~ej_gym.certificates.sets.InitSliceBox`, certified under other
assumptions: the box program's rows carry the robust tube's forced part
(:mod:`ej_gym.certificates.robust_tube`), which bounds how far the model error moves every joint
angle, and the tube proves the torque bound. Its :meth:`assumptions` name the uncertainty and
the limits; the claim is for the states whose linear coordinates *under the controller's model*
lie in the box (for an arm in a horizontal plane these are exactly the rest states of every
plant).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from typing_extensions import override

from ej_gym.certificates.sets.base import (
    PROOF_FIELDS,
    ProofRecord,
    check_unknown,
    register_set_kind,
    vector_field,
)
from ej_gym.certificates.sets.init_box import InitSliceBox

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.checker import CheckContext
    from ej_gym.certificates.rollout import Certificate

__all__ = ["RobustInitBox"]


@register_set_kind
class RobustInitBox(InitSliceBox):
    """An Init-slice box certified for a box of plants and within torque limits.

    Args:
        half_widths: (D,) half-widths (rad; rad/s for speed entries), finite and >= 0.
        uncertainty: the relative bounds it holds for (``ModelUncertainty.to_dict()``: field ->
            (N,) list), or None for the exact model.
        torque_limits: (N,) N m the commanded torque provably stays within, or None.
        proof: what the set stores for its check (arrival period, sub-samples, epsilon).
        off_slice: (3,) the tolerance off the Init slice per derivative order, or None (the
            default tolerance).

    Raises:
        ValueError: malformed half-widths, bounds or limits.
    """

    kind: ClassVar[str] = "robust-box"

    def __init__(
        self,
        half_widths: Any,
        uncertainty: Mapping[str, Any] | None = None,
        torque_limits: Any = None,
        proof: ProofRecord | None = None,
        off_slice: Any = None,
    ) -> None:
        super().__init__(half_widths, proof, off_slice)
        unc = None
        if uncertainty is not None:
            if not isinstance(uncertainty, Mapping):
                raise ValueError("RobustInitBox.uncertainty: must be a table of field -> bounds")
            unc = {str(k): vector_field(dict(uncertainty), k, "RobustInitBox.uncertainty").tolist()
                   for k in sorted(uncertainty)}  # fmt: skip
        limits = None
        if torque_limits is not None:
            if isinstance(torque_limits, np.ndarray):
                torque_limits = torque_limits.tolist()
            arr = vector_field({"torque_limits": torque_limits}, "torque_limits", "RobustInitBox")
            if np.any(arr <= 0):
                raise ValueError("RobustInitBox.torque_limits: must be > 0")
            limits = arr.tolist()
        self._uncertainty = unc
        self._limits = limits

    @property
    def uncertainty(self) -> dict[str, list[float]] | None:
        """The relative bounds the box holds for, or None (the exact model)."""
        return None if self._uncertainty is None else dict(self._uncertainty)

    @property
    def torque_limits(self) -> np.ndarray | None:
        """(N,) the torque limits proven, N m, or None."""
        return None if self._limits is None else np.array(self._limits)

    @override
    def check_shape(self, n_links: int, init_dims: int | None = None) -> None:
        super().check_shape(n_links, init_dims)
        for name, values in (self._uncertainty or {}).items():
            if len(values) != n_links:
                raise ValueError(f"RobustInitBox.uncertainty.{name}: must have {n_links} entries")
        if self._limits is not None and len(self._limits) != n_links:
            raise ValueError(f"RobustInitBox.torque_limits: must have {n_links} entries")

    @override
    def describe(self) -> str:
        eps = max((max(v) for v in (self._uncertainty or {}).values()), default=0.0)
        limits = "" if self._limits is None else ", torque-limited"
        return f"{super().describe()}, robust to {eps:g}{limits}"

    @override
    def assumptions(self) -> dict[str, Any]:
        return {
            "model": "exact" if not self._uncertainty else "uncertain",
            "uncertainty": self.uncertainty,
            "torque_limits": None if self._limits is None else list(self._limits),
        }

    @override
    def to_fields(self) -> dict[str, Any]:
        return {
            **super().to_fields(),
            "uncertainty": self.uncertainty,
            "torque_limits": None if self._limits is None else list(self._limits),
        }

    @classmethod
    @override
    def from_fields(cls, data: Mapping[str, Any]) -> RobustInitBox:
        check_unknown(
            data, {"box", "off_slice", "uncertainty", "torque_limits", *PROOF_FIELDS},
            "RobustInitBox",
        )  # fmt: skip
        tol = vector_field(data, "off_slice", "RobustInitBox") if "off_slice" in data else None
        return cls(
            vector_field(data, "box", "RobustInitBox"), data.get("uncertainty"),
            data.get("torque_limits"), ProofRecord.from_fields(data, "RobustInitBox"), tol,
        )  # fmt: skip

    @override
    def check(self, ball: CertifiedBall, context: CheckContext) -> str | None:
        """The model's claim at the stored box, checked independently ((B1)-(B6), as for
        :class:`InitSliceBox`: every plant's claim contains the controller model's), then the
        robust tube and the torque bound recomputed by the prover at the stored assumptions
        (:meth:`proven_by`): the model-error part is as certain as the prover's interval
        arithmetic, which its own tests check against exact references."""
        why = super().check(ball, context)
        if why is not None:
            return why
        return self.proven_by(context.certificate(ball, self))

    @override
    def proven_by(self, certificate: Certificate) -> str | None:
        if certificate.assumptions != self.assumptions():
            return (
                f"the recomputed certificate holds under {certificate.assumptions}, the stored "
                f"set claims {self.assumptions()}"
            )
        return super().proven_by(certificate)
