"""The single CAF ball: ``{x : psi(xi(x), xi0) <= delta}`` (docs/theory.md#rollout-certificate).

Certified by :func:`~ej_gym.certificates.rollout.certify_rollout` from the CAF decay, the joint
deviation gains and the lever-arm bound (inequalities (I1)-(I6) of that module); a claim about the
arm model.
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
    float_field,
    register_set_kind,
)
from ej_gym.certificates.sets.quadratic import QuadraticSet

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.checker import CheckContext
    from ej_gym.certificates.rollout import Certificate

__all__ = ["RadiusBall"]


@register_set_kind
class RadiusBall(QuadraticSet):
    """The ball ``psi(xi, xi0) <= delta`` of the design's CAF.

    Args:
        delta: the radius (psi units, rad), finite and >= 0.
        proof: what the checker needs (:class:`~ej_gym.certificates.sets.base.ProofRecord`).

    Raises:
        ValueError: a radius that is negative, not finite or not a number.
    """

    kind: ClassVar[str] = "ball"
    combine: ClassVar[str] = "sum"

    def __init__(self, delta: float, proof: ProofRecord | None = None) -> None:
        self._delta = float_field({"delta": delta}, "delta", "RadiusBall")
        self._radii = np.array([self._delta])
        self._radii.setflags(write=False)
        self._proof = ProofRecord() if proof is None else proof

    @property
    @override
    def proof(self) -> ProofRecord:
        return self._proof

    @property
    def delta(self) -> float:
        """The radius, psi units (rad)."""
        return self._delta

    @override
    @property
    def radii(self) -> np.ndarray:
        return self._radii

    @override
    def check_shape(self, n_links: int, init_dims: int | None = None) -> None:
        return None

    @override
    def describe(self) -> str:
        return f"delta={self._delta:.4g}"

    @override
    def to_fields(self) -> dict[str, Any]:
        return {"delta": self._delta, **self._proof.to_fields()}

    @override
    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> RadiusBall:
        check_unknown(data, {"delta", *PROOF_FIELDS}, "RadiusBall")
        return cls(
            float_field(data, "delta", "RadiusBall"), ProofRecord.from_fields(data, "RadiusBall")
        )

    @override
    def check(self, ball: CertifiedBall, context: CheckContext) -> str | None:
        from ej_gym.certificates.checker import check_quadratic

        return check_quadratic(self, ball, context)

    @override
    def proven_by(self, certificate: Certificate) -> str | None:
        if self._delta > certificate.delta:
            return f"stored delta {self._delta!r} > recomputed {certificate.delta!r}"
        return None
