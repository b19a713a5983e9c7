"""``ej-gym train``: trains a Stable-Baselines3 agent (:func:`planners.training.train`, imported
when the command runs) and evaluates it from Init, certifying every successful rollout."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace) -> int:
    """``ej-gym train``: :func:`planners.training.train` (imported lazily)."""
    import os
    import tempfile

    import numba

    from ej_gym.cli.common import emit_json, progress_enabled, say

    # one numba thread for the envs (the runtime setting: changing NUMBA_NUM_THREADS after numba
    # has started its threads, as in a process that compiled parallel kernels, is an error)
    numba.set_num_threads(1)
    try:
        import torch

        from planners import training as tr
    except ImportError as exc:
        raise ValueError(
            f"ej-gym train needs Stable-Baselines3 and torch (pip install -e '.[rl]'): {exc}"
        ) from None
    torch.set_num_threads(args.workers)
    overrides = {
        "algorithm": args.algorithm, "scenario": args.scenario, "seed": args.seed,
        "total_timesteps": args.timesteps, "n_envs": args.n_envs, "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes, "final_eval_episodes": args.final_eval_episodes,
        "checkpoint_freq": args.checkpoint_freq, "init_model": args.init_model,
    }  # fmt: skip
    if args.config:
        config = tr.load_config(args.config, **overrides)
    else:
        config = tr.TrainingConfig(**{k: v for k, v in overrides.items() if v is not None})
    if args.imitation == "off":
        config = config.replace(imitation=None)
    elif args.imitation == "on" and config.imitation is None:
        config = config.replace(imitation=tr.ImitationConfig())
    if args.action == "raw":
        config = config.replace(joint_velocity=None)
    elif args.action == "joint-velocity" and config.joint_velocity is None:
        config = config.replace(joint_velocity={})
    if args.vf_warmup is not None:
        config = config.replace(vf_warmup_steps=args.vf_warmup)
    if args.keep_best:
        config = config.replace(keep_best=True)
    tuned = {"clip_range": args.clip_range, "target_kl": args.target_kl}
    tuned = {k: v for k, v in tuned.items() if v is not None}
    if tuned:
        config = config.replace(algo_kwargs={**config.algo_kwargs, **tuned})
    if args.test:
        config = tr.smoke_config(config)
    out = args.out or (tempfile.mkdtemp(prefix="ej-gym-train-") if args.test else None)
    out = out or os.path.join("out", f"train-{config.scenario}-{config.algorithm}")
    stages = (["imitation"] if config.imitation else []) + (
        [f"{config.total_timesteps} RL steps"] if config.total_timesteps else []
    )
    action = "raw v" if config.joint_velocity is None else "joint-velocity targets"
    say(f"ej-gym train: {config.algorithm.upper()} on {config.scenario}, seed {config.seed}, "
        f"{config.n_envs} envs, {args.workers} torch thread(s), actions {action}; stages: "
        f"{', '.join(stages) or 'none'}; out {out}")  # fmt: skip
    tensorboard = {"auto": None, "on": True, "off": False}[args.tensorboard]
    res = tr.train(config, out, progress=progress_enabled(args), tensorboard=tensorboard, log=say)
    f = res.final
    say(f"  final evaluation ({f.n_episodes} episodes from Init, exact mode): success "
        f"{f.success_rate:.3f}, collisions {f.collision_rate:.3f}, certified "
        f"{f.n_certified}, mean delta {tr.format_delta(f.mean_delta)}, Init coverage estimated "
        f"{f.coverage_estimated:.4f} [{f.coverage_low:.4f}, {f.coverage_high:.4f}]")  # fmt: skip
    say(f"  training {res.train_time:.1f} s, total {res.wall_time:.1f} s; model {res.model_path}")
    if args.json:
        emit_json("train", 0, {
            "algorithm": config.algorithm, "scenario": config.scenario, "seed": config.seed,
            "n_envs": config.n_envs, "total_timesteps": config.total_timesteps, "out": str(out),
            "model": str(res.model_path), "train_time": res.train_time,
            "wall_time": res.wall_time, "selected_step": res.selected_step,
            "final": {
                "n_episodes": f.n_episodes, "success_rate": f.success_rate,
                "collision_rate": f.collision_rate, "n_certified": f.n_certified,
                "mean_delta": f.mean_delta, "coverage_estimated": f.coverage_estimated,
                "coverage_low": f.coverage_low, "coverage_high": f.coverage_high,
            },
        })  # fmt: skip
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    from ej_gym.cli.common import (  # loaded by ej-gym itself
        nonnegative_int,
        positive_float,
        positive_int,
    )

    trn = subparsers.add_parser(
        "train",
        help="train an SB3 agent (PPO, SAC, TD3) with a certified evaluation",
        description="Train a Stable-Baselines3 agent on ej_gym/ElasticArm-v0 (optionally "
        "imitating a tracking expert first, planners.training) and evaluate it from Init, "
        "certifying every successful rollout. Writes model.zip, evaluations.json, "
        "training_curve.png, logs/ (CSV; TensorBoard when installed) and checkpoints/.",
    )
    trn.add_argument(
        "--config", default=None, metavar="TOML",
        help="a hyperparameter file, such as those in planners/hyperparams (default: the "
        "defaults of planners.training.TrainingConfig)",
    )  # fmt: skip
    trn.add_argument(
        "--algorithm", default=None, choices=["ppo", "sac", "td3"],
        help="the Stable-Baselines3 algorithm (default: the config's, else ppo)",
    )  # fmt: skip
    trn.add_argument(
        "--scenario", default=None,
        help="a preset name or a scenario TOML file (default: the config's, else paper-5r)",
    )  # fmt: skip
    trn.add_argument(
        "--timesteps", type=nonnegative_int, default=None,
        help="RL steps after imitation (default: the config's, else 0)",
    )  # fmt: skip
    trn.add_argument(
        "--n-envs",
        type=positive_int,
        default=None,
        help="envs of the vectorised training env (a hyperparameter: the rollout batch; not "
        "parallelism, see --workers; default: the config's, else 4)",
    )
    trn.add_argument(
        "--seed", type=nonnegative_int, default=None,
        help="random seed (default: the config's, else 0)",
    )  # fmt: skip
    trn.add_argument(
        "--eval-freq", type=positive_int, default=None,
        help="RL steps between evaluations (default: the config's, else 10000)",
    )  # fmt: skip
    trn.add_argument(
        "--eval-episodes", type=positive_int, default=None,
        help="episodes per evaluation (default: the config's, else 50)",
    )  # fmt: skip
    trn.add_argument(
        "--final-eval-episodes", type=positive_int, default=None,
        help="episodes of the final evaluation (default: the config's, else 200)",
    )  # fmt: skip
    trn.add_argument(
        "--checkpoint-freq", type=nonnegative_int, default=None,
        help="RL steps between checkpoints, 0 for none (default: the config's, else 0)",
    )  # fmt: skip
    trn.add_argument(
        "--init-model", default=None, metavar="ZIP",
        help="start from this saved model, to fine-tune it (default: the config's, else a new "
        "model)",
    )  # fmt: skip
    trn.add_argument(
        "--imitation", default="config", choices=["config", "on", "off"],
        help="imitation stage: as the config says, on (its defaults), off",
    )  # fmt: skip
    trn.add_argument(
        "--action", default="config", choices=["config", "raw", "joint-velocity"],
        help="the policy's action: as the config says, the env's input v (raw), or a "
        "joint-velocity target through ej_gym.wrappers.JointVelocityAction (with --imitation off)",
    )  # fmt: skip
    trn.add_argument(
        "--vf-warmup", type=nonnegative_int, default=None, metavar="STEPS",
        help="PPO: train the value function alone for the updates of the first STEPS RL steps, "
        "the policy frozen (for fine-tuning a model whose value net never saw its returns, "
        "e.g. --init-model planners/policies/paper-5r-ppo.zip; default: the config's "
        "vf_warmup_steps)",
    )  # fmt: skip
    trn.add_argument(
        "--clip-range", type=positive_float, default=None,
        help="PPO's clip range of the probability ratio (SB3's default 0.2; smaller keeps a "
        "fine-tuned policy closer to its start); the config's algo_kwargs.clip_range",
    )  # fmt: skip
    trn.add_argument(
        "--target-kl", type=positive_float, default=None,
        help="PPO: stop an update's epochs once the approximate KL divergence from the rollout's "
        "policy exceeds 1.5 x this (SB3's target_kl; default none); the config's "
        "algo_kwargs.target_kl",
    )  # fmt: skip
    trn.add_argument(
        "--keep-best", action="store_true",
        help="keep the policy of the best evaluation during RL (success, then fewer "
        "collisions, then mean delta) instead of the last one; the final evaluation runs on "
        "other episodes; the config's keep_best",
    )  # fmt: skip
    trn.add_argument(
        "--tensorboard", default="auto", choices=["auto", "on", "off"],
        help="TensorBoard logs: auto writes them when tensorboard is installed",
    )  # fmt: skip
    trn.add_argument(
        "--workers", "--threads", dest="workers", type=positive_int, default=1,
        help="CPU workers: torch threads",
    )  # fmt: skip
    trn.add_argument(
        "--out", default=None, metavar="DIR",
        help="output folder (default: out/train-SCENARIO-ALGORITHM, a temporary one with --test)",
    )  # fmt: skip
    trn.add_argument("--no-progress", action="store_true", help="no progress bars")
    trn.add_argument("--test", action="store_true", help="smoke run in seconds (CI)")
    trn.set_defaults(func=run)
    return trn
