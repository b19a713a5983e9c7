"""Training Stable-Baselines3 agents on the ej-gym task (PPO, SAC, TD3), with an evaluation
that certifies what the agent does: :func:`train` runs a :class:`TrainingConfig` (a TOML file,
:func:`load_config`) in two optional stages, imitation (DAgger with a tracking expert,
:func:`~planners.imitation.imitate`) and reinforcement learning (``model.learn`` on the
vectorised env of :func:`make_train_env`, with :class:`CertifiedEvalCallback`, checkpoints and a
progress bar), then evaluates the result (:func:`evaluate_certified`: exact-mode episodes from
Init, every successful rollout's record certified) and saves it (:func:`save_model`: the file
names the env id it was trained on).

This module is the run; its parts are modules of their own: :mod:`planners.training_config`
(the settings), :mod:`planners.imitation` (the imitation stage),
:mod:`planners.training_evaluation` (the certified evaluation) and
:mod:`planners.training_callbacks` (the SB3 callbacks). Their names are also this module's, as
before the split. SB3 and torch are imported only by these modules and :mod:`planners.policy`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.task.scenario import Scenario, load_scenario
from planners import training_evaluation
from planners.imitation import imitate, is_actor_parameter, tracking_gain
from planners.policy import (
    ACTION_WRAPPER_ATTRIBUTE,
    ENV_ID,
    action_wrapper_of,
    check_spaces,
    env_id_of,
    record_env_id,
)
from planners.training_callbacks import (
    CertifiedEvalCallback,
    RecordJointVelocityAction,
    TqdmCallback,
    ValueWarmup,
)
from planners.training_config import ImitationConfig, TrainingConfig, load_config, smoke_config
from planners.training_evaluation import (
    Evaluation,
    evaluate_certified,
    evaluation_score,
    format_delta,
    record_evaluation,
)

_LOG = logging.getLogger(__name__)

# the names of this module before it was split (its modules' names, re-exported: RL Zoo's
# hyperparameter files name planners.training.RecordJointVelocityAction)
__all__ = [
    "CertifiedEvalCallback",
    "Evaluation",
    "ImitationConfig",
    "RecordJointVelocityAction",
    "TrainingConfig",
    "TrainingResult",
    "ValueWarmup",
    "evaluate_certified",
    "evaluation_score",
    "format_delta",
    "imitate",
    "is_actor_parameter",
    "load_config",
    "make_model",
    "make_train_env",
    "plot_training_curve",
    "record_evaluation",
    "save_model",
    "smoke_config",
    "tensorboard_available",
    "tracking_gain",
    "train",
]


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
        env_id_of(model)  # a file naming another env, or contradicting itself, is refused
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
            ev = training_evaluation.evaluate_certified(
                model, sc, config.eval_episodes, seed=config.seed + 10_000, step=env_steps,
                stage="imitation", env_kwargs=config.env_kwargs,
            )  # fmt: skip
            record_evaluation(logger, ev)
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
            callbacks.append(TqdmCallback(config.total_timesteps))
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
    final = training_evaluation.evaluate_certified(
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
    file is about a third of the size and loads to the same policy), naming the env id it was
    trained on (:func:`~planners.policy.record_env_id`: ``model.env_id`` after SB3's own
    ``load``)."""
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
    record_env_id(model)  # the file names the env id the policy acts in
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
