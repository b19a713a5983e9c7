"""The settings of a training run (:mod:`planners.training`): :class:`TrainingConfig` and its
imitation stage's :class:`ImitationConfig`, frozen and checked at construction, read from the
hyperparameter TOML files (:func:`load_config`, ``planners/hyperparams/``), and the smoke run's
shrunk copy (:func:`smoke_config`, ``--test``)."""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import Any

from planners.policy import ALGORITHMS

__all__ = ["ImitationConfig", "TrainingConfig", "load_config", "smoke_config"]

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
