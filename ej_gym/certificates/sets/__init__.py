"""Certified sets: the kinds of sets of initial states a ball's signal provably steers.

:class:`~ej_gym.certificates.sets.base.CertifiedSet` is the protocol; the built-in kinds are
:class:`RadiusBall` (``"ball"``: the single CAF ball), :class:`PerLinkBall` (``"links"``: per-link
CAF budgets), :class:`InitSliceBox` (``"box"``: the Init-slice box) and :class:`RobustInitBox`
(``"robust-box"``: the box for every plant of an uncertainty box, within torque limits). A new
kind is one module with a subclass registered by :func:`register_set_kind`.
"""

from ej_gym.certificates.sets.base import (
    OFF_SLICE_TOLERANCE,
    SET_KINDS,
    CertifiedSet,
    ProofRecord,
    kind_code,
    register_set_kind,
    set_from_fields,
    set_kind,
)
from ej_gym.certificates.sets.init_box import InitSliceBox
from ej_gym.certificates.sets.per_link import PerLinkBall
from ej_gym.certificates.sets.quadratic import CONTAINMENT_MARGIN, QuadraticForms, QuadraticSet
from ej_gym.certificates.sets.radius_ball import RadiusBall
from ej_gym.certificates.sets.robust_box import RobustInitBox

__all__ = [
    "CONTAINMENT_MARGIN",
    "OFF_SLICE_TOLERANCE",
    "SET_KINDS",
    "CertifiedSet",
    "InitSliceBox",
    "PerLinkBall",
    "ProofRecord",
    "QuadraticForms",
    "QuadraticSet",
    "RadiusBall",
    "RobustInitBox",
    "kind_code",
    "register_set_kind",
    "set_from_fields",
    "set_kind",
]
