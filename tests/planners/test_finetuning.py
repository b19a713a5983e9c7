"""PPO fine-tuning options: the value-function warm-up leaves the policy's parameters exactly
unchanged, SB3's ``target_kl`` stops an update's epochs, and the hyperparameter keys and
``ej-gym train`` flags reach the run (tiny budgets on planar-2r)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

pytest.importorskip("stable_baselines3", reason="the rl extra (SB3, torch) is not installed")

import torch

from planners.training import (
    TrainingConfig,
    ValueWarmup,
    load_config,
    make_model,
    make_train_env,
    train,
)

numba.set_num_threads(1)
torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 2, "learning_rate": 1e-3}


def _split(model) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(policy parameters, value parameters) of a PPO model, copied."""
    actor, value = {}, {}
    for name, p in model.policy.named_parameters():
        side = value if "value_net" in name else actor
        side[name] = p.detach().clone()
    return actor, value


def _tiny_model(**algo):
    config = TrainingConfig(
        scenario="planar-2r", seed=3, n_envs=2, net_arch=(16, 16), algo_kwargs={**TINY, **algo}
    )
    return make_model(config, make_train_env(config))


def test_value_warmup_freezes_the_policy_and_trains_the_value_net():
    model = _tiny_model()
    actor0, value0 = _split(model)
    assert any(name.endswith("log_std") for name in actor0) and len(value0) >= 4
    warm = ValueWarmup(10_000)  # longer than the run: every update is a warm-up update
    model.learn(384, callback=warm)  # 3 rollouts of 2 x 64 steps
    actor1, value1 = _split(model)
    assert warm.frozen_updates == 3
    for name, p in actor0.items():
        torch.testing.assert_close(actor1[name], p, rtol=0, atol=0, msg=name)
    assert any(not torch.equal(value1[n], p) for n, p in value0.items())
    # trainable again after training
    assert all(p.requires_grad for p in model.policy.parameters())


def test_value_warmup_ends_after_its_steps():
    model = _tiny_model()
    actor0, _ = _split(model)
    warm = ValueWarmup(128)  # the first rollout (128 steps) only
    model.learn(384, callback=warm)
    actor1, _ = _split(model)
    assert warm.frozen_updates == 1
    assert any(not torch.equal(actor1[n], p) for n, p in actor0.items())


def test_target_kl_stops_the_epochs():
    epochs = 20
    free = _tiny_model(n_epochs=epochs)
    free.learn(128)
    assert free._n_updates == epochs
    stopped = _tiny_model(n_epochs=epochs, target_kl=1e-9)
    stopped.learn(128)
    assert 1 <= stopped._n_updates <= 2  # stops in the first epoch or right after


def test_fine_tuning_options_are_validated():
    with pytest.raises(ValueError, match="vf_warmup_steps"):
        TrainingConfig(vf_warmup_steps=-1)
    with pytest.raises(ValueError, match="vf_warmup_steps: PPO only"):
        TrainingConfig(algorithm="sac", vf_warmup_steps=100)
    with pytest.raises(ValueError, match=r"algo_kwargs\.clip_range"):
        TrainingConfig(algo_kwargs={"clip_range": 0.0})
    with pytest.raises(ValueError, match=r"algo_kwargs\.target_kl"):
        TrainingConfig(algo_kwargs={"target_kl": float("nan")})
    with pytest.raises(ValueError, match=r"algo_kwargs\.target_kl: PPO only"):
        TrainingConfig(algorithm="td3", algo_kwargs={"target_kl": 0.01})
    with pytest.raises(ValueError, match="vf_warmup_steps"):
        ValueWarmup(-5)


def test_train_applies_the_warmup_from_the_config(tmp_path):
    """``train`` with ``vf_warmup_steps`` beyond the budget: the saved policy acts exactly as the
    fresh one of the same seed (its parameters never moved), the value net changed."""
    config = TrainingConfig(
        scenario="planar-2r", seed=2, total_timesteps=256, n_envs=2, net_arch=(16, 16),
        algo_kwargs={**TINY, "clip_range": 0.05, "target_kl": 0.5}, vf_warmup_steps=1_000,
        eval_freq=0, final_eval_episodes=1,
    )  # fmt: skip
    torch.manual_seed(config.seed)
    fresh = make_model(config, make_train_env(config))
    actor0, value0 = _split(fresh)
    res = train(config, tmp_path, progress=False, tensorboard=False, log=lambda _: None)
    fresh.set_parameters(str(res.model_path))
    actor1, value1 = _split(fresh)
    for name, p in actor0.items():
        torch.testing.assert_close(actor1[name], p, rtol=0, atol=0, msg=name)
    assert any(not torch.equal(value1[n], p) for n, p in value0.items())
    assert "train/policy_frozen" in (tmp_path / "logs" / "progress.csv").read_text()


def test_finetune_hyperparameters_load(tmp_path):
    config = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-finetune.toml")
    assert config.init_model == "planners/policies/paper-5r-ppo.zip"
    assert config.vf_warmup_steps > 0 and config.total_timesteps == 100_000
    assert config.algo_kwargs["clip_range"] < 0.2 and config.algo_kwargs["target_kl"] > 0
    for name in ("cert", "nocert"):
        twin = load_config(ROOT / "planners" / "hyperparams" / f"paper-5r-scratch-{name}.toml")
        assert twin.init_model == "planners/policies/paper-5r-ppo-scratch.zip"
    cert = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-scratch-cert.toml")
    nocert = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-scratch-nocert.toml")
    assert "planners/policies/paper-5r-ppo-dwell.zip" in nocert.reproduce
    assert cert.env_kwargs["reward_weights"]["certificate"] > 0
    assert nocert.env_kwargs["reward_weights"]["certificate"] == 0
    sac = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-sac-scratch.toml")
    assert sac.algorithm == "sac" and sac.joint_velocity == {} and sac.imitation is None
    # the twins differ in the certificate weight and the reproduce command only
    same = dict(nocert.to_dict(), reproduce=None, env_kwargs=None)
    assert dict(cert.to_dict(), reproduce=None, env_kwargs=None) == same


@pytest.mark.slow
def test_train_command_flags_reach_the_config(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "ej_gym.cli", "train", "--test", "--scenario", "planar-2r",
         "--imitation", "off", "--vf-warmup", "128", "--clip-range", "0.05", "--target-kl",
         "0.01", "--out", str(out), "--no-progress", "--tensorboard", "off"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    config = json.loads((out / "config.json").read_text())
    assert config["vf_warmup_steps"] == 128
    assert config["algo_kwargs"]["clip_range"] == 0.05
    assert config["algo_kwargs"]["target_kl"] == 0.01
    bad = subprocess.run(
        [sys.executable, "-m", "ej_gym.cli", "train", "--clip-range", "0"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert bad.returncode == 2 and "--clip-range" in bad.stderr
