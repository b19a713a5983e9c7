"""The arm model: parameters, dynamics and their exact feedback linearization, the linear design
of the control autobisimulation function, and simulation of the closed loop.

This layer imports nothing else of ej_gym: :mod:`~ej_gym.model.params` (``ArmParameters`` and
presets), :mod:`~ej_gym.model.dynamics` (``ElasticArm``; compiled kernels in
:mod:`~ej_gym.model.arm_kernels`), :mod:`~ej_gym.model.linear` (``LinearDesign``),
:mod:`~ej_gym.model.simulate` (exact and plant-mode closed loops),
:mod:`~ej_gym.model.reference` (rest-to-rest references) and
:mod:`~ej_gym.model.inverse_kinematics`.
"""

from ej_gym.model.dynamics import ElasticArm, joint_positions
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ARM_PRESETS, ArmParameters, arm_preset, uniform_arm
from ej_gym.model.simulate import (
    ExactClosedLoop,
    PlantClosedLoop,
    closed_loop,
    simulate_reference,
    simulate_reference_batch,
)

__all__ = [
    "ARM_PRESETS",
    "ArmParameters",
    "ElasticArm",
    "ExactClosedLoop",
    "LinearDesign",
    "PlantClosedLoop",
    "arm_preset",
    "closed_loop",
    "joint_positions",
    "simulate_reference",
    "simulate_reference_batch",
    "uniform_arm",
]
