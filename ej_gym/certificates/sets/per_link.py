"""The per-link set: ``{x : psi_i(xi(x), xi0) <= delta_i for every link i}``
(docs/theory.md#rollout-certificate, per-link budgets of (I4)).

Certified by :func:`~ej_gym.certificates.rollout.certify_rollout` with ``per_link=True``: the
budgets ``delta_i`` maximise ``sum_i log delta_i`` under the same lever-arm rows as the single
ball without Cauchy-Schwarz; a claim about the arm model.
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
from ej_gym.certificates.sets.quadratic import QuadraticSet

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.checker import CheckContext
    from ej_gym.certificates.rollout import Certificate

__all__ = ["PerLinkBall"]


@register_set_kind
class PerLinkBall(QuadraticSet):
    """The set ``psi_i(xi, xi0) <= deltas_i`` for every link ``i``.

    Args:
        deltas: (N,) per-link radii (psi units, rad), finite and >= 0.
        proof: what the checker needs (:class:`~ej_gym.certificates.sets.base.ProofRecord`).

    Raises:
        ValueError: radii that are not a 1-D list of finite numbers >= 0.
    """

    kind: ClassVar[str] = "links"
    combine: ClassVar[str] = "each"

    def __init__(self, deltas: Any, proof: ProofRecord | None = None) -> None:
        if isinstance(deltas, np.ndarray):
            deltas = deltas.tolist()
        self._deltas = vector_field({"deltas": deltas}, "deltas", "PerLinkBall")
        if self._deltas.shape[0] < 1:
            raise ValueError("PerLinkBall.deltas: needs one radius per link")
        self._proof = ProofRecord() if proof is None else proof

    @property
    @override
    def proof(self) -> ProofRecord:
        return self._proof

    @property
    def deltas(self) -> np.ndarray:
        """(N,) the per-link radii, psi units (rad); read-only."""
        return self._deltas

    @override
    @property
    def radii(self) -> np.ndarray:
        return self._deltas

    @override
    def check_shape(self, n_links: int, init_dims: int | None = None) -> None:
        if self._deltas.shape != (n_links,):
            raise ValueError(
                f"PerLinkBall.deltas: must be (N,) = ({n_links},), got {self._deltas.shape}"
            )

    @override
    def describe(self) -> str:
        return f"deltas={np.array2string(self._deltas, precision=3)}"

    @override
    def to_fields(self) -> dict[str, Any]:
        return {"deltas": self._deltas.tolist(), **self._proof.to_fields()}

    @override
    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> PerLinkBall:
        check_unknown(data, {"deltas", *PROOF_FIELDS}, "PerLinkBall")
        return cls(
            vector_field(data, "deltas", "PerLinkBall"),
            ProofRecord.from_fields(data, "PerLinkBall"),
        )

    @override
    def check(self, ball: CertifiedBall, context: CheckContext) -> str | None:
        from ej_gym.certificates.checker import check_quadratic

        return check_quadratic(self, ball, context)

    @override
    def proven_by(self, certificate: Certificate) -> str | None:
        if not np.any(self._deltas > 0):
            return None
        got = certificate.deltas
        if got is None or got.shape != self._deltas.shape or np.any(self._deltas > got):
            shown = None if got is None else got.tolist()
            return f"stored per-link radii {self._deltas.tolist()} exceed recomputed {shown}"
        return None
