"""Training Stable-Baselines3 agents on ``ej_gym/ElasticArm-v0`` (PPO, SAC, TD3), with an
evaluation that certifies what the agent does.

Two stages, both optional, run by :func:`train` from a :class:`TrainingConfig` (a TOML file,
:func:`load_config`):

1. Imitation (:func:`imitate`), DAgger with a tracking expert. Expert demonstrations from many
   Init starts (the scenario's witness path through fixed waypoints, or an OMPL geometric
   planner) give a reference ``xi_des(t)`` and its signal ``v_des = q_des'''' - K xi_des``
   (DESIGN.md section 8). The expert's action at any state ``xi`` at period ``k`` of its episode
   is ``v_des[k] + G (xi_des[k] - xi)``, with ``G`` chosen so that the error dynamics
   ``e'''' = (K - G) e`` have the poles ``tracking_poles``: it is the open-loop signal on the
   nominal and pulls a drifted state back onto it. The first round rolls the expert out
   (Gaussian action noise ``action_noise``), later rounds roll the current policy out; every
   visited state is labelled with the expert's action (scaled to ``[-1, 1]``), the data set is
   aggregated and the policy's deterministic action (``policy._predict``: the Gaussian mean for
   PPO, the tanh-squashed mean for SAC, the actor for TD3) is regressed onto the labels (mean
   squared error, Adam). Pure behaviour cloning of the open-loop signal fails here: the
   design's ``K`` has a lightly damped pair of poles near ``-0.5 +- 10j`` and a pole near
   ``-0.6``, so a small regression error drifts and rings into an obstacle.
2. Reinforcement learning (``total_timesteps > 0``): ``model.learn`` on SB3's vectorised env
   (:func:`make_train_env`: by default :class:`~planners.sb3_vec_env.SB3VecEnv`, SB3's ``VecEnv``
   interface over the natively batched env; ``vec_env = "dummy"`` for a ``DummyVecEnv`` of
   single envs), with :class:`CertifiedEvalCallback`, checkpoints and a progress bar.

The evaluation (:func:`evaluate_certified`) runs the deterministic policy from Init in exact
mode, counts the episodes that reach the Goal without a collision, certifies every successful
rollout's recorded signal as an open-loop demonstration (the policy continued to ``t_max`` as
:class:`~planners.policy.PolicyDemonstrator` does) and reports the mean radius and the coverage
of Init that the valid balls certify (:class:`~ej_gym.coverage.base.Coverage`: Monte Carlo estimate
and certified lower bound). Logged to CSV always, to TensorBoard when ``tensorboard`` is
importable, and to ``evaluations.json``.

SB3 and torch are imported only here and in :mod:`planners.policy`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.task.scenario import Scenario, load_scenario
from planners.policy import (
    ACTION_WRAPPER_ATTRIBUTE,
    ALGORITHMS,
    ENV_ID,
    action_wrapper_of,
    check_spaces,
    policy_rollouts,
)

_LOG = logging.getLogger(__name__)

__all__ = [
    "CertifiedEvalCallback",
    "Evaluation",
    "ImitationConfig",
    "TrainingConfig",
    "TrainingResult",
    "ValueWarmup",
    "evaluate_certified",
    "evaluation_score",
    "format_delta",
    "imitate",
    "load_config",
    "make_model",
    "make_train_env",
    "plot_training_curve",
    "save_model",
    "smoke_config",
    "tensorboard_available",
    "tracking_gain",
    "train",
]

_VEC_ENVS = ("native", "dummy")
_EXPERTS = ("witness", "RRTConnect", "RRT", "RRTstar", "PRM")


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """Settings of the DAgger imitation stage (see the module docstring).

    Attributes:
        expert: ``"witness"`` (the scenario's witness path, waypoints of
            :data:`ej_gym.demonstrators.waypoints.PRESET_ARCS` after the start: one smooth family of
            motions, the easiest to imitate) or an OMPL geometric planner (``"RRTConnect"``, ...;
            random paths, so different motions from neighbouring starts).
        rounds: data-collection rounds (the first with the expert, the others with the policy).
        starts_per_round: Init starts (expert demonstrations) per round.
        epochs: passes over the aggregated data set after each round.
        batch_size: minibatch size.
        learning_rate: Adam's initial learning rate.
        lr_decay: learning-rate factor after each round.
        tracking_poles: 4 poles (1/s, negative reals) of the expert's error dynamics.
        action_noise: standard deviation of the Gaussian noise added to the expert's normalised
            actions in the first round.
        plan_time: time limit per OMPL plan, s (OMPL experts only).
    """

    expert: str = "witness"
    rounds: int = 4
    starts_per_round: int = 500
    epochs: int = 3
    batch_size: int = 512
    learning_rate: float = 1e-3
    lr_decay: float = 0.6
    tracking_poles: tuple[float, ...] = (-5.0, -6.0, -7.0, -8.0)
    action_noise: float = 0.003
    plan_time: float = 1.0

    def __post_init__(self) -> None:
        if self.expert not in _EXPERTS:
            raise ValueError(f"imitation.expert: must be one of {_EXPERTS}, got {self.expert!r}")
        for name in ("rounds", "starts_per_round", "epochs", "batch_size"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"imitation.{name}: must be a positive integer, got {value!r}")
        poles = tuple(float(p) for p in self.tracking_poles)
        if len(poles) != 4 or not all(math.isfinite(p) and p < 0 for p in poles):
            raise ValueError(f"imitation.tracking_poles: 4 negative reals, got {poles}")
        object.__setattr__(self, "tracking_poles", poles)
        for name in ("learning_rate", "lr_decay", "plan_time"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"imitation.{name}: must be a positive number, got {value!r}")
        if not (math.isfinite(self.action_noise) and self.action_noise >= 0):
            raise ValueError(f"imitation.action_noise: must be >= 0, got {self.action_noise!r}")


@dataclasses.dataclass(frozen=True)
class TrainingConfig:
    """One training run (the fields of the hyperparameter TOML files).

    Attributes:
        algorithm: ``"ppo"``, ``"sac"`` or ``"td3"``.
        scenario: preset name or TOML path of the task.
        seed: seed of the model, the envs, the imitation data and the evaluations.
        total_timesteps: RL environment steps after imitation (0: none).
        n_envs: envs of the vectorised training env.
        vec_env: ``"native"`` (:class:`~planners.sb3_vec_env.SB3VecEnv`, the batched kernel) or
            ``"dummy"`` (SB3's ``DummyVecEnv`` of single envs); same transitions.
        net_arch: hidden layers of the policy (and, for PPO, of ``vf_arch``'s value net).
        vf_arch: PPO's value-net hidden layers (None: ``net_arch``); SAC and TD3 critics use
            ``net_arch``.
        log_std_init: PPO's initial log standard deviation of the action noise.
        algo_kwargs: further keyword arguments of the SB3 algorithm (``learning_rate``,
            ``n_steps``, ``buffer_size``, ...).
        env_kwargs: further ``gym.make`` keywords (``reward_weights``, ``collision_substeps``,
            ...); the evaluation always runs in exact mode.
        eval_freq: RL steps between evaluations (0: only at the end).
        eval_episodes: episodes per evaluation during training.
        final_eval_episodes: episodes of the final evaluation.
        checkpoint_freq: RL steps between checkpoints (0: none).
        imitation: the imitation stage, or None.
        joint_velocity: train in :class:`~ej_gym.wrappers.JointVelocityAction` (the action a
            joint-velocity target, a servo making ``v``) with these keywords
            (``servo_bandwidth``, ``speed_fraction``; ``{}`` for the defaults), or None for the
            env's own action. Recorded in the saved model
            (:data:`~planners.policy.ACTION_WRAPPER_ATTRIBUTE`), so evaluations and
            :class:`~planners.policy.PolicyDemonstrator` apply the policy through the same servo.
        init_model: start from this saved model (same algorithm; e.g. the shipped policy, to
            fine-tune it with RL) instead of a fresh one; ``net_arch`` and ``log_std_init`` are
            then the file's.
        action_noise: SAC and TD3 only: standard deviation of the Gaussian exploration noise
            added to the policy's action in the normalised action space (SB3's
            ``NormalActionNoise``, the same for every env; 0: none). None (the default): 0.1 for
            TD3, whose deterministic actor explores only through it, and none for SAC, which
            explores through its own stochastic policy.
        vf_warmup_steps: PPO only: the updates after the rollouts that end within the first
            ``vf_warmup_steps`` RL steps train the value function alone, the policy's parameters
            frozen (:class:`ValueWarmup`; 0: none). For fine-tuning a model whose value net
            never saw its returns (an imitated policy), so that the first policy updates follow
            advantages of a fitted value rather than of a random one. With it, a small
            ``algo_kwargs.clip_range`` and ``algo_kwargs.target_kl`` (SB3's: an update's epochs
            stop once the approximate KL divergence exceeds ``1.5 target_kl``) keep the policy
            near the one it starts from.
        keep_best: keep the policy of the best evaluation during RL (the highest success rate,
            then the lowest collision rate, then the largest mean delta; the latest on a tie),
            as SB3's ``EvalCallback`` keeps its best model, instead of the last one. The final
            evaluation runs on other episodes (seeds ``seed + 20000`` on, the periodic ones
            ``seed + 10000`` on), so the success it reports is not the selection's own. Needs
            ``eval_freq > 0``.
        reproduce: the command that reproduces this run (documentation only).
    """

    algorithm: str = "ppo"
    scenario: str = "paper-5r"
    seed: int = 0
    total_timesteps: int = 0
    n_envs: int = 4
    vec_env: str = "native"
    net_arch: tuple[int, ...] = (256, 256)
    vf_arch: tuple[int, ...] | None = None
    log_std_init: float = -2.0
    algo_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    eval_freq: int = 10_000
    eval_episodes: int = 50
    final_eval_episodes: int = 200
    checkpoint_freq: int = 0
    imitation: ImitationConfig | None = None
    joint_velocity: dict[str, float] | None = None
    init_model: str | None = None
    vf_warmup_steps: int = 0
    action_noise: float | None = None
    keep_best: bool = False
    reproduce: str = ""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"algorithm: must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}"
            )
        for name in ("seed", "total_timesteps", "eval_freq", "checkpoint_freq", "vf_warmup_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name}: must be a non-negative integer, got {value!r}")
        for name in ("n_envs", "eval_episodes", "final_eval_episodes"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name}: must be a positive integer, got {value!r}")
        for name in ("net_arch", "vf_arch"):
            value = getattr(self, name)
            if value is None and name == "vf_arch":
                continue
            layers = tuple(value)
            if not layers or not all(isinstance(w, int) and w >= 1 for w in layers):
                raise ValueError(f"{name}: must be positive layer widths, got {value!r}")
            object.__setattr__(self, name, layers)
        if self.vf_warmup_steps > 0 and self.algorithm != "ppo":
            raise ValueError(
                f"vf_warmup_steps: PPO only (a value-function warm-up), the algorithm is "
                f"{self.algorithm!r}"
            )
        for key in ("clip_range", "target_kl"):
            value = self.algo_kwargs.get(key)
            if value is None:
                continue
            if self.algorithm != "ppo":
                raise ValueError(
                    f"algo_kwargs.{key}: PPO only, the algorithm is {self.algorithm!r}"
                )
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"algo_kwargs.{key}: must be a positive number, got {value!r}")
        if self.action_noise is not None:
            if self.algorithm == "ppo":
                raise ValueError(
                    "action_noise: SAC and TD3 only (PPO explores through log_std_init)"
                )
            value = self.action_noise
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and value >= 0
            ):
                raise ValueError(f"action_noise: must be a number >= 0, got {value!r}")
        if "action_noise" in self.algo_kwargs:
            raise ValueError(
                "algo_kwargs.action_noise: give the noise's standard deviation as the "
                "action_noise field"
            )
        if not isinstance(self.keep_best, bool):
            raise ValueError(f"keep_best: must be true or false, got {self.keep_best!r}")
        if self.keep_best and (self.eval_freq == 0 or self.total_timesteps == 0):
            raise ValueError(
                "keep_best: needs evaluations during RL (eval_freq > 0 and total_timesteps > 0)"
            )
        if self.vec_env not in _VEC_ENVS:
            raise ValueError(f"vec_env: must be one of {_VEC_ENVS}, got {self.vec_env!r}")
        if not math.isfinite(self.log_std_init):
            raise ValueError(f"log_std_init: must be finite, got {self.log_std_init!r}")
        if self.env_kwargs.get("simulation", "exact") != "exact":
            raise ValueError("env_kwargs.simulation: training and evaluation run in exact mode")
        if "scenario" in self.env_kwargs:
            raise ValueError("env_kwargs.scenario: give the scenario as the scenario field")
        if isinstance(self.imitation, dict):
            object.__setattr__(self, "imitation", ImitationConfig(**_tuples(self.imitation)))
        if self.joint_velocity is not None:
            if not isinstance(self.joint_velocity, dict):
                raise ValueError(
                    f"joint_velocity: must be a table of JointVelocityAction keywords or None, got "
                    f"{self.joint_velocity!r}"
                )
            unknown = set(self.joint_velocity) - {"servo_bandwidth", "speed_fraction"}
            if unknown:
                raise ValueError(
                    f"joint_velocity: unknown key(s) {sorted(unknown)}; known "
                    "['servo_bandwidth', 'speed_fraction']"
                )
            if self.imitation is not None:
                raise ValueError(
                    "joint_velocity: the imitation stage teaches the env's own action; use one "
                    "or the other"
                )

    def replace(self, **changes: Any) -> TrainingConfig:
        """A copy with fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (what ``config.json`` of a run holds)."""
        return dataclasses.asdict(self)


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def load_config(path: str | os.PathLike[str], **overrides: Any) -> TrainingConfig:
    """Read a :class:`TrainingConfig` from a TOML file (top-level fields, tables
    ``[algo_kwargs]``, ``[env_kwargs]`` and ``[imitation]``); ``overrides`` replace fields
    (``None`` values are ignored).

    Raises:
        ValueError: a missing or malformed file, an unknown field (named), a bad value.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"hyperparameter file {str(p)!r}: no such file")
    try:
        raw = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"hyperparameter file {str(p)!r}: not valid TOML: {exc}") from None
    fields = {f.name for f in dataclasses.fields(TrainingConfig)}
    unknown = sorted(set(raw) - fields)
    if unknown:
        raise ValueError(
            f"hyperparameter file {str(p)!r}: unknown field(s) {unknown}; known {sorted(fields)}"
        )
    imitation = raw.pop("imitation", None)
    if imitation is not None:
        known = {f.name for f in dataclasses.fields(ImitationConfig)}
        bad = sorted(set(imitation) - known)
        if bad:
            raise ValueError(
                f"hyperparameter file {str(p)!r}: unknown [imitation] field(s) {bad}; "
                f"known {sorted(known)}"
            )
        imitation = ImitationConfig(**_tuples(imitation))
    config = TrainingConfig(**_tuples(raw), imitation=imitation)
    changes = {k: v for k, v in overrides.items() if v is not None}
    return config.replace(**changes) if changes else config


def tensorboard_available() -> bool:
    """Whether the ``tensorboard`` package imports (SB3's TensorBoard logging needs it)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def _scenario(config: TrainingConfig) -> Scenario:
    return load_scenario(config.scenario)


def make_train_env(config: TrainingConfig, scenario: Scenario | None = None) -> Any:
    """SB3's vectorised training env of ``n_envs`` envs, seeded with ``config.seed`` (env i's
    first reset with ``seed + i``): with ``vec_env = "native"`` (the default) a
    :class:`~planners.sb3_vec_env.SB3VecEnv` (one batched kernel call per step) in a
    ``VecMonitor``; with ``"dummy"`` SB3's ``make_vec_env`` (a ``DummyVecEnv`` of
    ``gym.make(ENV_ID)`` envs, each in a ``Monitor``). Both give the same transitions.

    A positive ``reward_weights.certificate`` in ``env_kwargs`` needs every episode certified:
    the envs are then single envs in :class:`~ej_gym.wrappers.CertifyRollouts` (the dummy path,
    whatever ``vec_env`` says)."""
    import ej_gym  # noqa: F401  (registers the env)
    from ej_gym.envs.core import RewardWeights

    sc = _scenario(config) if scenario is None else scenario
    env_kwargs = {"scenario": sc, **config.env_kwargs}
    weights = env_kwargs.get("reward_weights")
    if isinstance(weights, dict):
        weights = RewardWeights(**weights)
    certify = weights is not None and weights.certificate > 0.0
    jv = config.joint_velocity
    if config.vec_env == "native" and not certify:
        from stable_baselines3.common.vec_env import VecMonitor

        from planners.sb3_vec_env import SB3JointVelocityAction, SB3VecEnv

        base = SB3VecEnv(config.n_envs, **env_kwargs)
        base.seed(config.seed)
        env = VecMonitor(base if jv is None else SB3JointVelocityAction(base, **jv))
        return env
    from stable_baselines3.common.env_util import make_vec_env

    wrapper: dict[str, Any] = {}
    if certify or jv is not None:
        wrapper = {
            "wrapper_class": _wrap_single,
            "wrapper_kwargs": {"joint_velocity": jv, "certify": certify},
        }
    return make_vec_env(
        ENV_ID, n_envs=config.n_envs, seed=config.seed, env_kwargs=env_kwargs, **wrapper
    )


def _wrap_single(env: Any, joint_velocity: dict[str, float] | None, certify: bool) -> Any:
    """A training env in ``JointVelocityAction`` and/or ``CertifyRollouts`` (the certificate is
    of the ``v`` the env applied, in either order)."""
    from ej_gym.wrappers import CertifyRollouts, JointVelocityAction

    if joint_velocity is not None:
        env = JointVelocityAction(env, **joint_velocity)
    if certify:
        env = CertifyRollouts(env, coverage=_Discard())
    return env


class _Discard:
    """A coverage for CertifyRollouts during training: the balls are not kept."""

    def add(self, ball: Any) -> None:
        pass


def make_model(config: TrainingConfig, env: Any, tensorboard_log: str | None = None) -> Any:
    """A fresh SB3 model of ``config.algorithm`` on ``env`` (CPU, seeded)."""
    from stable_baselines3 import PPO, SAC, TD3

    net = list(config.net_arch)
    kwargs = dict(config.algo_kwargs)
    policy_kwargs: dict[str, Any]
    cls: type[PPO] | type[SAC] | type[TD3]
    if config.algorithm == "ppo":
        vf = list(config.vf_arch) if config.vf_arch is not None else net
        policy_kwargs = {"net_arch": {"pi": net, "vf": vf}, "log_std_init": config.log_std_init}
        cls = PPO
    else:
        policy_kwargs = {"net_arch": net}
        cls = SAC if config.algorithm == "sac" else TD3
        kwargs.setdefault("buffer_size", 100_000)  # SB3's 1e6 would hold ~300 MB of transitions
        sigma = config.action_noise
        if sigma is None:
            sigma = 0.1 if config.algorithm == "td3" else 0.0
        if sigma > 0.0:
            from stable_baselines3.common.noise import NormalActionNoise

            shape = env.action_space.shape
            kwargs["action_noise"] = NormalActionNoise(np.zeros(shape), np.full(shape, sigma))
    policy_kwargs.update(kwargs.pop("policy_kwargs", {}))
    return cls(
        "MlpPolicy",
        env,
        policy_kwargs=policy_kwargs,
        seed=config.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=tensorboard_log,
        **kwargs,
    )


# -- evaluation -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The certified evaluation of a policy (see :func:`evaluate_certified`).

    Attributes:
        step: environment steps simulated before this evaluation: the imitation rounds'
            rollouts (every arm of every round, ``starts x max_steps`` per round), then the RL
            steps on top (one axis for both stages).
        stage: ``"imitation"``, ``"rl"`` or ``"final"``.
        n_episodes: episodes from Init.
        success_rate: fraction that reached the Goal without a collision (exact mode).
        collision_rate: fraction that ended in a collision.
        mean_episode_length: mean control periods until the episode ended.
        mean_return: mean episode return.
        n_certified: successful rollouts whose record certified a ball (``delta > 0``).
        mean_delta: mean radius of those balls (psi units; NaN when none).
        coverage_estimated: Monte Carlo fraction of Init inside the union of the balls.
        coverage_low, coverage_high: its 95 % Clopper-Pearson interval.
        coverage_certified: certified (lower-bound) fraction of Init.
        wall_time: seconds the evaluation took.
    """

    step: int
    stage: str
    n_episodes: int
    success_rate: float
    collision_rate: float
    mean_episode_length: float
    mean_return: float
    n_certified: int
    mean_delta: float
    coverage_estimated: float
    coverage_low: float
    coverage_high: float
    coverage_certified: float
    wall_time: float

    def to_dict(self) -> dict[str, Any]:
        """Plain values (NaN as None)."""
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in dataclasses.asdict(self).items()
        }


def evaluate_certified(
    model: Any,
    scenario: Scenario,
    n_episodes: int = 200,
    *,
    seed: int = 10_000,
    step: int = 0,
    stage: str = "final",
    env_kwargs: dict[str, Any] | None = None,
    coverage_samples: int = 20_000,
    certify_samples: int = 8,
) -> Evaluation:
    """Evaluate ``model`` deterministically on ``n_episodes`` exact-mode episodes from Init
    (episode ``i`` reset with ``seed + i``) and certify the successful ones.

    Each successful rollout's record, the policy continued to ``t_max`` as
    :class:`~planners.policy.PolicyDemonstrator` does (:func:`~planners.policy.policy_rollouts`),
    is certified as an open-loop signal (:func:`ej_gym.certificates.rollout.certify_rollout`); the
    valid balls are added to a :class:`~ej_gym.coverage.base.Coverage` of Init.
    """
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.coverage.registry import make_coverage

    t0 = time.perf_counter()
    ro = policy_rollouts(model, scenario, n_episodes=n_episodes, seed=seed, env_kwargs=env_kwargs)
    cov = make_coverage("boxes", scenario)
    deltas = []
    for i in np.flatnonzero(ro.success):
        cert = certify_rollout(
            scenario, ro.x0[i], ro.v[i], trajectory=ro.xi[i], samples_per_period=certify_samples
        )
        if cert.valid:
            deltas.append(cert.delta)
            cov.add(cert.ball())
    est = cov.estimated_fraction(n_samples=coverage_samples, rng=seed)
    return Evaluation(
        step=int(step),
        stage=stage,
        n_episodes=int(n_episodes),
        success_rate=float(np.mean(ro.success)),
        collision_rate=float(np.mean(ro.collided)),
        mean_episode_length=float(np.mean(ro.episode_length)),
        mean_return=float(np.mean(ro.returns)),
        n_certified=len(deltas),
        mean_delta=float(np.mean(deltas)) if deltas else math.nan,
        coverage_estimated=float(est.fraction),
        coverage_low=float(est.low),
        coverage_high=float(est.high),
        coverage_certified=float(cov.certified_fraction()),
        wall_time=time.perf_counter() - t0,
    )


def format_delta(delta: float) -> str:
    """A mean radius for printing: ``"n/a"`` when no rollout certified (NaN), else 4 digits."""
    return f"{delta:.4g}" if math.isfinite(delta) else "n/a (none certified)"


def _record(logger: Any, ev: Evaluation) -> None:
    """Write an evaluation to an SB3 logger (``eval/...`` keys) and dump it at its step."""
    if logger is None:
        return
    for key in ("success_rate", "collision_rate", "mean_episode_length", "mean_return",
                "n_certified", "coverage_estimated", "coverage_certified"):  # fmt: skip
        logger.record(f"eval/{key}", getattr(ev, key))
    if math.isfinite(ev.mean_delta):
        logger.record("eval/mean_delta", ev.mean_delta)
    logger.dump(ev.step)


def _callback_base() -> type:
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class RecordJointVelocityAction(_callback_base()):  # type: ignore[misc]
    """SB3 callback that records, at the start of training, that the model acts through
    :class:`~ej_gym.wrappers.JointVelocityAction` with these keywords
    (:data:`~planners.policy.ACTION_WRAPPER_ATTRIBUTE`, saved with the model), so that
    :func:`~planners.policy.policy_rollouts` and the demonstrator apply the same servo. For
    training outside ``ej-gym train``, e.g. RL Zoo's ``callback`` hyperparameter
    (``planners/hyperparams/ppo.yml``); give it the wrapper's keywords.
    """

    def __init__(self, servo_bandwidth: float = 8.0, speed_fraction: float = 1.0) -> None:
        super().__init__()
        self.record = {
            "name": "JointVelocityAction",
            "servo_bandwidth": float(servo_bandwidth),
            "speed_fraction": float(speed_fraction),
        }

    def _on_training_start(self) -> None:
        setattr(self.model, ACTION_WRAPPER_ATTRIBUTE, dict(self.record))

    def _on_step(self) -> bool:
        return True


class CertifiedEvalCallback(_callback_base()):  # type: ignore[misc]
    """SB3 callback: every ``eval_freq`` environment steps, :func:`evaluate_certified` the
    model and log success rate, mean delta and certified coverage (``eval/*`` keys).

    Args:
        scenario: the task.
        eval_freq: environment steps between evaluations (counted over all envs).
        n_episodes: episodes per evaluation.
        seed: base seed of the evaluation episodes.
        env_kwargs: ``gym.make`` keywords of the evaluation envs.
        on_evaluation: called with every :class:`Evaluation`.
        step_offset: environment steps taken before RL (the imitation stage's), added to the
            evaluations' ``step``.
        keep_best: keep a copy of the policy's parameters at its best evaluation
            (:func:`evaluation_score`).

    Attributes:
        evaluations: the evaluations so far.
        best: ``(evaluation, parameters)`` of the best evaluation so far (``keep_best``), or
            None.
    """

    def __init__(
        self,
        scenario: Scenario,
        eval_freq: int,
        n_episodes: int,
        *,
        seed: int = 10_000,
        env_kwargs: dict[str, Any] | None = None,
        on_evaluation: Callable[[Evaluation], None] | None = None,
        step_offset: int = 0,
        keep_best: bool = False,
    ) -> None:
        super().__init__(verbose=0)
        if int(eval_freq) < 1:
            raise ValueError(f"eval_freq: must be >= 1, got {eval_freq}")
        self.scenario = scenario
        self.eval_freq = int(eval_freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.env_kwargs = dict(env_kwargs or {})
        self.on_evaluation = on_evaluation
        self.evaluations: list[Evaluation] = []
        self.step_offset = int(step_offset)
        self.keep_best = bool(keep_best)
        self.best: tuple[Evaluation, dict[str, Any]] | None = None
        self._next = self.eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            ev = evaluate_certified(
                self.model, self.scenario, self.n_episodes, seed=self.seed,
                step=self.step_offset + self.num_timesteps, stage="rl",
                env_kwargs=self.env_kwargs,
            )  # fmt: skip
            self.evaluations.append(ev)
            _record(self.logger, ev)
            if self.keep_best and (
                self.best is None or evaluation_score(ev) >= evaluation_score(self.best[0])
            ):
                self.best = (ev, copy.deepcopy(self.model.policy.state_dict()))
            if self.on_evaluation is not None:
                self.on_evaluation(ev)
        return True


def evaluation_score(ev: Evaluation) -> tuple[float, float, float]:
    """How :class:`CertifiedEvalCallback` ranks evaluations (larger is better): the success
    rate, then the negated collision rate, then the mean delta (NaN counts as 0)."""
    delta = ev.mean_delta if ev.mean_delta == ev.mean_delta else 0.0
    return (ev.success_rate, -ev.collision_rate, float(delta))


class ValueWarmup(_callback_base()):  # type: ignore[misc]
    """SB3 callback for PPO: the updates that follow the rollouts ending within the first
    ``steps`` RL steps (``num_timesteps <= steps`` when the rollout ends) train the value
    function alone. Before such an update the policy's parameters (everything but the value net:
    the policy net, the action net and the log standard deviation) get ``requires_grad =
    False``, so their gradients stay None and Adam leaves them exactly unchanged; after the
    warm-up, and at the end of training, they are trainable again. The policy's action
    distribution is unchanged during the warm-up, so its rollouts are the starting policy's.

    Args:
        steps: RL steps of the warm-up (>= 0; 0: none).

    Attributes:
        frozen_updates: updates so far that ran with the policy frozen.
    """

    def __init__(self, steps: int) -> None:
        super().__init__(verbose=0)
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"vf_warmup_steps: must be a non-negative integer, got {steps!r}")
        self.steps = int(steps)
        self.frozen_updates = 0

    def _set_trainable(self, trainable: bool) -> None:
        for name, p in self.model.policy.named_parameters():
            if _is_actor_parameter(self.model, name):
                p.requires_grad_(trainable)

    def _on_rollout_end(self) -> None:
        frozen = self.num_timesteps <= self.steps
        self._set_trainable(not frozen)
        self.frozen_updates += int(frozen)
        if self.logger is not None:
            self.logger.record("train/policy_frozen", int(frozen))

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._set_trainable(True)


class _TqdmCallback(_callback_base()):  # type: ignore[misc]
    """A tqdm progress bar over the RL steps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__(verbose=0)
        self.total = int(total)
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, desc="rl", unit="step", dynamic_ncols=True,
                        disable=not sys.stderr.isatty())  # fmt: skip

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


# -- imitation ------------------------------------------------------------------------------------


def tracking_gain(K: np.ndarray, poles: tuple[float, ...]) -> np.ndarray:
    """``G`` (N, 4) such that ``e'''' = (K - G) e`` has the characteristic polynomial with roots
    ``poles`` on every link (``K`` (N, 4): the design's gains on ``(q, dq, ddq, dddq)``)."""
    c = np.poly(np.asarray(poles, dtype=np.float64)).real  # 1, c3, c2, c1, c0
    k_track = -np.array([c[4], c[3], c[2], c[1]])
    return np.asarray(K, dtype=np.float64) - k_track[None, :]


class _Expert:
    """Expert demonstrations from Init starts: the reference ``xi_des`` and signal ``v_des``."""

    def __init__(self, scenario: Scenario, config: ImitationConfig) -> None:
        from ej_gym.model.simulate import closed_loop

        self.scenario = scenario
        self.config = config
        self.loop = closed_loop(scenario.design, scenario.control_period)
        if config.expert == "witness":
            from ej_gym.demonstrators.protocol import WaypointDemonstrator
            from ej_gym.demonstrators.waypoints import witness_waypoints

            self.demonstrator: Any = WaypointDemonstrator(scenario, witness_waypoints(scenario))
        else:
            from planners.ompl_geometric import OMPLDemonstrator

            self.demonstrator = OMPLDemonstrator(
                scenario, planner=config.expert, time_limit=config.plan_time, inflation=0.06
            )

    def demonstrations(
        self, count: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x0 (B, 4N), v_des (B, T, N), xi_des (B, T + 1, 4N))`` from up to ``count`` random
        Init starts (starts the expert fails from are dropped)."""
        sc = self.scenario
        init = sc.init
        x0s, vs, xis = [], [], []
        for _ in range(count):
            q = rng.uniform(init.q_low, init.q_high)
            dq = None
            if init.dq_low is not None and init.dq_high is not None:  # a velocity box
                dq = rng.uniform(init.dq_low, init.dq_high)
            x0 = sc.initial_state(q, dq)
            demo = self.demonstrator.demonstrate(x0, rng)
            if demo is None:
                continue
            x0s.append(x0)
            vs.append(demo.v)
            xis.append(self.loop.rollout(sc.dynamics.xi(x0), demo.v))
        if not x0s:
            raise ValueError(f"imitation: the {self.config.expert} expert failed from every start")
        return np.array(x0s), np.array(vs), np.array(xis)


def _collect(
    policy: Any,
    expert: _Expert,
    gain: np.ndarray,
    rng: np.random.Generator,
    use_policy: bool,
    action_noise: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """One DAgger round: roll the expert (or the policy) out from new starts in B arms at once
    (:class:`~ej_gym.envs.core.ArmTask`, the env's kernel) and label every visited state
    (until a collision) with the expert's normalised action. ``(obs, labels, n_demos,
    env_steps)``, ``env_steps`` the transitions simulated (every arm, every period)."""
    import torch

    from ej_gym.envs.core import ArmTask

    sc = expert.scenario
    n = sc.n_links
    scale = np.broadcast_to(np.asarray(sc.action_scale, dtype=np.float64), (n,))
    x0, v_des, xi_des = expert.demonstrations(expert.config.starts_per_round, rng)
    b, steps = v_des.shape[0], v_des.shape[1]
    task = ArmTask(sc, b, track_torque=False)
    task.reset_rows(np.arange(b), x0)
    obs = np.empty((steps, b, task.obs.shape[1]), dtype=np.float32)
    labels = np.empty((steps, b, n), dtype=np.float32)
    alive = np.ones((steps, b), dtype=bool)
    ok = np.ones(b, dtype=bool)
    for k in range(steps):
        err = xi_des[:, k] - task.xi  # (B, 4N)
        a_exp = v_des[:, k] + np.einsum("jn,bjn->bn", gain.T, err.reshape(b, 4, n))
        a_exp = a_exp / scale
        obs[k] = task.obs
        labels[k] = a_exp
        alive[k] = ok
        if use_policy:
            with torch.no_grad():
                act = policy._predict(torch.as_tensor(task.obs), deterministic=True)
            act = act.numpy().astype(np.float64)
        else:
            act = a_exp + action_noise * rng.standard_normal(a_exp.shape)
        task.step_raw(np.ascontiguousarray(np.clip(act, -1.0, 1.0)))
        ok &= ~task.collision
    return obs[alive], labels[alive], b, b * steps


def imitate(
    model: Any,
    scenario: Scenario,
    config: ImitationConfig,
    *,
    seed: int = 0,
    evaluate: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = _LOG.info,
) -> dict[str, Any]:
    """DAgger imitation of the tracking expert into ``model``'s policy (module docstring).

    Args:
        model: an SB3 model (PPO, SAC or TD3); its policy is trained in place (for TD3 the
            target actor is synchronised afterwards).
        scenario: the task.
        config: the settings.
        seed: seed of the starts, the noise and the minibatch order.
        evaluate: called as ``evaluate(round, env_steps)`` after every round (``env_steps``:
            the environment steps the rounds so far simulated); when it returns
            a score (a tuple, larger is better) the policy of the best-scoring round is kept at
            the end (model selection on the evaluation episodes, like SB3's ``EvalCallback``
            best model; the final evaluation uses other episodes).
        progress: show a tqdm bar over the rounds (only when stderr is a terminal).
        log: where one line per round goes (default: this module's logger, level INFO).

    Returns:
        ``{"samples", "env_steps", "demonstrations", "final_loss", "wall_time", "rounds",
        "selected_round"}`` (1-based).
    """
    import torch
    from tqdm import tqdm

    check_spaces(model, scenario)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(seed))
    expert = _Expert(scenario, config)
    gain = tracking_gain(scenario.design.K, config.tracking_poles)
    policy = model.policy
    policy.set_training_mode(True)
    params = [p for name, p in policy.named_parameters() if _is_actor_parameter(model, name)]
    opt = torch.optim.Adam(params, lr=config.learning_rate)
    data_obs: list[Any] = []
    data_act: list[Any] = []
    samples_seen = 0
    env_steps = 0
    demos = 0
    loss_value = math.nan
    best: tuple[tuple[float, ...], int, dict[str, Any]] | None = None
    bar = tqdm(range(config.rounds), desc="imitation", unit="round",
               disable=not (progress and sys.stderr.isatty()))  # fmt: skip
    for r in bar:
        obs, act, b, simulated = _collect(policy, expert, gain, rng, r > 0, config.action_noise)
        demos += b
        env_steps += simulated
        data_obs.append(torch.as_tensor(obs))
        data_act.append(torch.as_tensor(act))
        all_obs = torch.cat(data_obs)
        all_act = torch.cat(data_act)
        m = all_obs.shape[0]
        bs = min(config.batch_size, m)
        total, batches = 0.0, 0
        for _ in range(config.epochs):
            perm = torch.randperm(m, generator=gen)
            for j in range(0, m - bs + 1, bs):
                idx = perm[j : j + bs]
                pred = policy._predict(all_obs[idx], deterministic=True)
                loss = torch.mean((pred - all_act[idx]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach())
                batches += 1
            samples_seen += m
        for group in opt.param_groups:
            group["lr"] *= config.lr_decay
        loss_value = total / max(batches, 1)
        log(f"  imitation round {r + 1}/{config.rounds}: {b} demonstrations, data set {m} "
            f"samples, loss {loss_value:.3g} ({time.perf_counter() - t0:.1f} s)")  # fmt: skip
        policy.set_training_mode(False)
        if evaluate is not None:
            score = evaluate(r, env_steps)
            if score is not None and (best is None or tuple(score) > best[0]):
                best = (tuple(score), r, copy.deepcopy(policy.state_dict()))
        policy.set_training_mode(True)
    bar.close()
    policy.set_training_mode(False)
    selected = config.rounds - 1
    if best is not None:
        selected = best[1]
        policy.load_state_dict(best[2])
        log(f"  imitation: keeping the policy of round {selected + 1} (best evaluation)")
    if hasattr(policy, "actor_target"):
        policy.actor_target.load_state_dict(policy.actor.state_dict())
    return {
        "samples": int(all_obs.shape[0]),
        "env_steps": int(env_steps),
        "demonstrations": demos,
        "final_loss": loss_value,
        "wall_time": time.perf_counter() - t0,
        "rounds": config.rounds,
        "selected_round": selected + 1,
    }


def _is_actor_parameter(model: Any, name: str) -> bool:
    """Whether a policy parameter shapes the deterministic action (not the critic/value net)."""
    if name.startswith(("critic", "value_net", "mlp_extractor.value_net")):
        return False
    return not name.startswith("actor_target")


# -- the whole run -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TrainingResult:
    """What :func:`train` produced.

    Attributes:
        model_path: the saved final model (``model.zip``).
        out_dir: the run's folder.
        evaluations: every evaluation, in order (imitation rounds, RL, final).
        final: the final evaluation (``final_eval_episodes`` episodes).
        wall_time: seconds of the whole run (training and evaluations).
        train_time: seconds of training alone (imitation and RL, evaluations excluded).
        imitation: the imitation stage's summary (or None).
        total_timesteps: RL steps taken.
        selected_step: with ``keep_best``, the step of the evaluation whose policy was kept
            (None: the last policy).
    """

    model_path: Path
    out_dir: Path
    evaluations: tuple[Evaluation, ...]
    final: Evaluation
    wall_time: float
    train_time: float
    imitation: dict[str, Any] | None
    total_timesteps: int
    selected_step: int | None = None


def train(
    config: TrainingConfig,
    out_dir: str | os.PathLike[str],
    *,
    progress: bool = True,
    tensorboard: bool | None = None,
    log: Callable[[str], None] = _LOG.info,
) -> TrainingResult:
    """Run ``config`` (imitation, then RL) and write ``out_dir``: ``model.zip``,
    ``config.json``, ``evaluations.json``, ``training_curve.png``, ``logs/`` (CSV, and
    TensorBoard events when enabled), ``checkpoints/`` (when ``checkpoint_freq > 0``).

    Args:
        config: the run.
        out_dir: the output folder (created).
        progress: tqdm progress bars (only when stderr is a terminal).
        tensorboard: log to TensorBoard (None: when ``tensorboard`` is importable; True without
            it raises).
        log: where progress lines go (default: this module's logger, level INFO).

    Raises:
        ValueError: a bad config, or ``tensorboard=True`` without the package.
    """
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tensorboard is None:
        tensorboard = tensorboard_available()
    elif tensorboard and not tensorboard_available():
        raise ValueError("tensorboard: the tensorboard package is not installed")
    torch.manual_seed(config.seed)
    sc = _scenario(config)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1) + "\n")
    env = make_train_env(config, sc)
    if config.init_model is not None:
        from planners.policy import algorithm_class as _algorithm_class
        from planners.policy import algorithm_of

        algo = algorithm_of(config.init_model)
        if algo != config.algorithm:
            raise ValueError(
                f"init_model: {config.init_model!r} is a {algo.upper()} model, the config's "
                f"algorithm is {config.algorithm!r}"
            )
        model = _algorithm_class(algo).load(
            config.init_model, env=env, device="cpu", **config.algo_kwargs
        )
        check_spaces(model, sc)
        trained_in = action_wrapper_of(model)
        if (trained_in is None) != (config.joint_velocity is None):
            raise ValueError(
                f"init_model: trained with action wrapper {trained_in!r}, the config's "
                f"joint_velocity is {config.joint_velocity!r}"
            )
        model.set_random_seed(config.seed)
    else:
        model = make_model(config, env)
    if config.joint_velocity is not None:
        setattr(model, ACTION_WRAPPER_ATTRIBUTE, {"name": "JointVelocityAction",
                                                  **config.joint_velocity})  # fmt: skip
    formats = ["csv"] + (["tensorboard"] if tensorboard else [])
    logger = configure(str(out / "logs"), formats)
    model.set_logger(logger)
    evaluations: list[Evaluation] = []
    eval_time = [0.0]

    def keep(ev: Evaluation) -> None:
        evaluations.append(ev)
        eval_time[0] += ev.wall_time
        log(f"  eval ({ev.stage}, step {ev.step}): success {ev.success_rate:.3f} of "
            f"{ev.n_episodes}, mean delta {format_delta(ev.mean_delta)}, coverage (estimated) "
            f"{ev.coverage_estimated:.4f}")  # fmt: skip
        (out / "evaluations.json").write_text(
            json.dumps([e.to_dict() for e in evaluations], indent=1) + "\n"
        )

    imitation = None
    if config.imitation is not None:

        def evaluate(_round: int, env_steps: int) -> tuple[float, float]:
            ev = evaluate_certified(
                model, sc, config.eval_episodes, seed=config.seed + 10_000, step=env_steps,
                stage="imitation", env_kwargs=config.env_kwargs,
            )  # fmt: skip
            _record(logger, ev)
            keep(ev)
            return (ev.success_rate, ev.coverage_estimated)

        imitation = imitate(
            model, sc, config.imitation, seed=config.seed, evaluate=evaluate, progress=progress,
            log=log,
        )  # fmt: skip
    offset = int(imitation["env_steps"]) if imitation is not None else 0
    selected = None
    if config.total_timesteps > 0:
        callbacks: list[Any] = []
        evaluator = None
        if config.eval_freq > 0:
            evaluator = CertifiedEvalCallback(
                sc,
                config.eval_freq,
                config.eval_episodes,
                seed=config.seed + 10_000,
                env_kwargs=config.env_kwargs,
                on_evaluation=keep,
                step_offset=offset,
                keep_best=config.keep_best,
            )
            callbacks.append(evaluator)
        if config.checkpoint_freq > 0:
            callbacks.append(
                CheckpointCallback(
                    max(config.checkpoint_freq // config.n_envs, 1),
                    str(out / "checkpoints"),
                    name_prefix=f"{sc.name}-{config.algorithm}",
                )
            )
        if config.vf_warmup_steps > 0:
            callbacks.append(ValueWarmup(config.vf_warmup_steps))
        if progress:
            callbacks.append(_TqdmCallback(config.total_timesteps))
        model.learn(config.total_timesteps, callback=CallbackList(callbacks))
        if evaluator is not None and evaluator.best is not None:
            best, params = evaluator.best
            model.policy.load_state_dict(params)
            selected = best.step
            log(f"  keep_best: the policy of step {best.step} (success {best.success_rate:.3f} "
                f"of {best.n_episodes})")  # fmt: skip
    train_time = time.perf_counter() - t_start - eval_time[0]
    model_path = save_model(model, out / "model.zip")
    final_step = selected if selected is not None else offset + int(model.num_timesteps)
    final = evaluate_certified(
        model, sc, config.final_eval_episodes, seed=config.seed + 20_000,
        step=final_step, stage="final", env_kwargs=config.env_kwargs,
    )  # fmt: skip
    keep(final)
    env.close()
    try:
        plot_training_curve(evaluations, out / "training_curve.png", title=f"{sc.name}")
    except ImportError:
        log("  matplotlib missing: training_curve.png not written")
    wall = time.perf_counter() - t_start
    summary = {
        "model": str(model_path),
        "wall_time": wall,
        "train_time": train_time,
        "imitation": imitation,
        "total_timesteps": int(model.num_timesteps),
        "selected_step": selected,
        "final": final.to_dict(),
        "tensorboard": bool(tensorboard),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return TrainingResult(
        model_path, out, tuple(evaluations), final, wall, train_time, imitation,
        int(model.num_timesteps), selected,
    )  # fmt: skip


def save_model(model: Any, path: str | os.PathLike[str]) -> Path:
    """Save ``model`` without its optimiser state (a fresh optimiser replaces it first: the
    file is about a third of the size and loads to the same policy)."""
    policy = model.policy
    for name in ("optimizer",):
        opt = getattr(policy, name, None)
        if opt is not None:
            setattr(policy, name, type(opt)(policy.parameters(), **opt.defaults))
    for sub in ("actor", "critic"):
        part = getattr(policy, sub, None)
        if part is None:
            continue
        opt = getattr(part, "optimizer", None)
        if opt is not None:
            part.optimizer = type(opt)(part.parameters(), **opt.defaults)
    p = Path(path)
    model.save(str(p))
    return p if p.suffix == ".zip" else p.with_suffix(p.suffix + ".zip")


def plot_training_curve(
    evaluations: list[Evaluation] | tuple[Evaluation, ...],
    path: str | os.PathLike[str],
    *,
    title: str = "",
) -> Path:
    """Success rate and collision rate, certified coverage (estimated) and mean delta over the
    evaluations, as a PNG (x axis: environment steps, imitation rollouts then RL). A panel with
    nothing to show (no certified rollout yet, so no mean delta) says "no data yet"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evs = [e for e in evaluations if e.stage != "final"] or list(evaluations)
    x = np.array([e.step for e in evs], dtype=float)
    xlabel = "environment steps (imitation rollouts, then RL)"
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4))
    if evs:
        ax1.plot(x, [e.success_rate for e in evs], "o-", label="success rate")
        ax1.plot(x, [e.collision_rate for e in evs], "^-", label="collision rate")
        ax1.plot(x, [e.coverage_estimated for e in evs], "s-", label="Init coverage (estimated)")
        ax1.legend(loc="best", fontsize=8)
    else:
        _no_data(ax1)
    ax1.set_ylim(-0.02, 1.02)
    ax1.set_xlabel(xlabel)
    ax1.grid(alpha=0.3)
    deltas = np.array([e.mean_delta for e in evs], dtype=float)
    finite = np.isfinite(deltas)
    if finite.any():
        ax2.plot(x[finite], deltas[finite], "o-", color="C2")
    else:
        _no_data(ax2)
    ax2.set_ylabel("mean delta of certified rollouts (psi)")
    ax2.set_xlabel(xlabel)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"{title}: certified evaluation during training".strip(": "))
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p


def _no_data(ax: Any) -> None:
    ax.text(0.5, 0.5, "no data yet", ha="center", va="center", transform=ax.transAxes,
            fontsize=12, color="0.4")  # fmt: skip


def smoke_config(config: TrainingConfig) -> TrainingConfig:
    """``config`` shrunk to a run of seconds (``--test``; CI runs it): a small network, one
    imitation round from 8 starts when imitation is on, 256 RL steps on 2 envs, 4 evaluation
    episodes, a checkpoint."""
    kwargs = dict(config.algo_kwargs)
    if config.algorithm == "ppo":
        kwargs.update(n_steps=64, batch_size=64, n_epochs=1)
    else:
        kwargs.update(learning_starts=64, buffer_size=1_000, batch_size=64)
    imitation = None
    if config.imitation is not None:
        imitation = dataclasses.replace(
            config.imitation, rounds=1, starts_per_round=8, epochs=1, batch_size=256
        )
    return config.replace(
        total_timesteps=256, n_envs=2, net_arch=(32, 32), vf_arch=(32, 32), algo_kwargs=kwargs,
        eval_freq=128, eval_episodes=4, final_eval_episodes=4, checkpoint_freq=128,
        imitation=imitation,
    )  # fmt: skip
