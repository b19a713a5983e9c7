"""ej-gym: provably correct motion control of elastic-joint robot arms.

The model (:mod:`ej_gym.model.params`, :mod:`ej_gym.model.dynamics`), its exact feedback
linearization and the linear design of the control autobisimulation function
(:mod:`ej_gym.model.linear`), simulation (:mod:`ej_gym.model.simulate`) and the exact workspace
geometry (:mod:`ej_gym.task.geometry`).
"""

from ej_gym.envs import ElasticArmEnv, ElasticArmVectorEnv, RewardWeights
from ej_gym.model.dynamics import ElasticArm, joint_positions
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ARM_PRESETS, ArmParameters, arm_preset, uniform_arm
from ej_gym.model.simulate import ExactClosedLoop, PlantClosedLoop, simulate_reference
from ej_gym.task.scenario import (
    SCENARIO_PRESETS,
    DesignSpec,
    InitSet,
    JointBoxGoal,
    Scenario,
    ScenarioError,
    ScenarioWarning,
    load_scenario,
)

__version__ = "0.1.0"

__all__ = [
    "ARM_PRESETS",
    "SCENARIO_PRESETS",
    "ArmParameters",
    "DesignSpec",
    "ElasticArm",
    "ElasticArmEnv",
    "ElasticArmVectorEnv",
    "ExactClosedLoop",
    "InitSet",
    "JointBoxGoal",
    "LinearDesign",
    "PlantClosedLoop",
    "RewardWeights",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "__version__",
    "arm_preset",
    "joint_positions",
    "load_scenario",
    "simulate_reference",
    "uniform_arm",
]
