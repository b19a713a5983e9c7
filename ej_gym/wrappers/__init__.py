"""Gymnasium wrappers of ej-gym."""

from ej_gym.wrappers.certify_rollouts import CertifyRollouts
from ej_gym.wrappers.joint_velocity_action import (
    JointVelocityAction,
    JointVelocityActionVector,
    VelocityServo,
    velocity_servo_gains,
)

__all__ = [
    "CertifyRollouts",
    "JointVelocityAction",
    "JointVelocityActionVector",
    "VelocityServo",
    "velocity_servo_gains",
]
