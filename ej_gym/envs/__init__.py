"""Gymnasium environments of ej-gym. This module is the one place where envs are registered."""

from gymnasium.envs.registration import register, registry

from ej_gym.envs.core import ArmTask, RewardWeights
from ej_gym.envs.elastic_arm import ElasticArmEnv
from ej_gym.envs.elastic_arm_vector import ElasticArmVectorEnv

__all__ = ["ArmTask", "ElasticArmEnv", "ElasticArmVectorEnv", "RewardWeights"]

if "ej_gym/ElasticArm-v0" not in registry:
    register(
        id="ej_gym/ElasticArm-v0",
        entry_point="ej_gym.envs.elastic_arm:ElasticArmEnv",
        vector_entry_point="ej_gym.envs.elastic_arm_vector:ElasticArmVectorEnv",
    )
# the same task acted on through joint-velocity targets (ej_gym.wrappers.JointVelocityAction):
# another action space, another id
if "ej_gym/ElasticArmJointVelocity-v0" not in registry:
    register(
        id="ej_gym/ElasticArmJointVelocity-v0",
        entry_point="ej_gym.wrappers.joint_velocity_action:make_joint_velocity_env",
        vector_entry_point="ej_gym.wrappers.joint_velocity_action:make_joint_velocity_vector_env",
    )
