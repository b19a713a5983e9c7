"""Certificates: what one rollout's signal provably does for a set of initial states, and the
controller file that collects them.

Imports :mod:`ej_gym.model` and :mod:`ej_gym.task`: :mod:`~ej_gym.certificates.rollout`
(``certify_rollout``, ``Certificate``, ``CertifiedBall``), :mod:`~ej_gym.certificates.box` (the
Init-slice box certificate), :mod:`~ej_gym.certificates.controller` (``CertifiedController``:
covers, select, replay, save, load, check), :mod:`~ej_gym.certificates.checker` (the independent
proof checker), :mod:`~ej_gym.certificates.enclosure` (proven enclosures of ``xi(x)`` for
covering float states) and :mod:`~ej_gym.certificates.falsify` (trying to break a certificate).
"""

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.box import BoxCertificate, certify_box
from ej_gym.certificates.controller import CertifiedController, ReplayPolicy
from ej_gym.certificates.rollout import Certificate, certify_rollout

__all__ = [
    "BoxCertificate",
    "Certificate",
    "CertifiedBall",
    "CertifiedController",
    "ReplayPolicy",
    "certify_box",
    "certify_rollout",
]
