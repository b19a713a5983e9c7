# RL Zoo (rl_zoo3) hyperparameters for PPO from scratch on ej_gym/ElasticArmJointVelocity-v0:
# the task of ej_gym/ElasticArm-v0 (paper-5r, the env's default scenario) acted on through
# ej_gym.wrappers.JointVelocityAction (joint-velocity targets and a velocity servo: exploring
# with the raw input v mostly collides), registered under its own id because its actions mean
# something else. A starting point for RL from scratch, not the configuration of a shipped
# policy (docs/agents.md says what the budgets reached). Run from the repository root:
#
#   python -m rl_zoo3.train --algo ppo --env ej_gym/ElasticArmJointVelocity-v0 \
#       --gym-packages ej_gym --conf-file planners/hyperparams/ppo.yml \
#       --env-kwargs goal_dwell:0.5 --seed 0
#
# The callback records the wrapper and the env id in the saved model (planners.policy:
# ACTION_WRAPPER_ATTRIBUTE, ENV_ID_ATTRIBUTE), so planners.policy.load_policy /
# PolicyDemonstrator and planners.training.evaluate_certified apply the policy through the same
# servo (keep its keywords equal to the env's servo_bandwidth and speed_fraction, the defaults
# here), and SB3's own PPO.load gives model.env_id to gymnasium.make. No VecNormalize: those
# consumers feed the policy the env's own observations.
ej_gym/ElasticArmJointVelocity-v0:
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  callback:
    - planners.training.RecordJointVelocityAction:
        servo_bandwidth: 8.0
        speed_fraction: 1.0
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"
