"""Gymnasium wrappers of ej-gym."""

from ej_gym.wrappers.certify_rollouts import CertifyRollouts

__all__ = ["CertifyRollouts"]
