"""Training runs: tiny PPO, SAC and TD3 runs with the certified evaluation, save/load, the
hyperparameter files, the DAgger imitation stage and the ``--test`` smoke mode (as CI runs it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the rl extra (SB3, torch) is not installed")

import torch

from ej_gym.task.scenario import load_scenario
from planners.policy import algorithm_of, load_policy
from planners.training import (
    ImitationConfig,
    TrainingConfig,
    evaluate_certified,
    imitate,
    load_config,
    make_model,
    make_train_env,
    tracking_gain,
    train,
)

# one numba thread for the batched kernels, set at run time: changing NUMBA_NUM_THREADS in the
# environment after numba has read it raises at the next compilation once threads are running
numba.set_num_threads(1)
torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
PAPER_TOML = ROOT / "planners" / "hyperparams" / "paper-5r.toml"

TINY = {
    "ppo": {"n_steps": 128, "batch_size": 128, "n_epochs": 2},
    "sac": {"learning_starts": 200, "buffer_size": 2_000, "batch_size": 64, "train_freq": 8},
    "td3": {"learning_starts": 200, "buffer_size": 2_000, "batch_size": 64, "train_freq": 8},
}


@pytest.mark.parametrize("algorithm", ["ppo", "sac", "td3"])
def test_tiny_training_run_saves_logs_and_reloads(algorithm, tmp_path):
    config = TrainingConfig(
        algorithm=algorithm, scenario="planar-2r", seed=1, total_timesteps=1_024, n_envs=2,
        net_arch=(32, 32), algo_kwargs=TINY[algorithm], eval_freq=512, eval_episodes=3,
        final_eval_episodes=3, checkpoint_freq=512,
    )  # fmt: skip
    res = train(config, tmp_path, progress=False, tensorboard=False, log=lambda _: None)
    assert res.total_timesteps >= 1_024
    assert [e.stage for e in res.evaluations] == ["rl", "rl", "final"]
    assert 0.0 <= res.final.success_rate <= 1.0 and res.final.n_episodes == 3
    for name in ("model.zip", "config.json", "evaluations.json", "summary.json",
                 "training_curve.png", "logs/progress.csv"):  # fmt: skip
        assert (tmp_path / name).is_file(), name
    assert len(list((tmp_path / "checkpoints").glob("*.zip"))) == 2
    csv = (tmp_path / "logs" / "progress.csv").read_text()
    assert "eval/success_rate" in csv and "eval/coverage_estimated" in csv
    evs = json.loads((tmp_path / "evaluations.json").read_text())
    assert evs[-1]["stage"] == "final"
    # save/load: the reloaded policy acts exactly as the trained one
    assert algorithm_of(res.model_path) == algorithm
    sc = load_scenario("planar-2r")
    model = load_policy(res.model_path, sc)
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 5 * 2 + 6)).astype(np.float32)
    trained = make_model(config, make_train_env(config))
    trained.set_parameters(str(res.model_path))
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0]
    )
    with pytest.raises(ValueError, match="another scenario"):
        load_policy(res.model_path, load_scenario("paper-5r"))


@pytest.mark.slow
def test_imitation_learns_a_certifiable_paper_5r_policy():
    """Three small DAgger rounds on paper-5r: the untrained policy fails every episode, the
    imitated one reaches the Goal in most, and their recorded signals certify balls (so the
    evaluation's coverage of Init is positive)."""
    sc = load_scenario("paper-5r")
    config = TrainingConfig(scenario="paper-5r", net_arch=(128, 128), n_envs=1)
    model = make_model(config, make_train_env(config))
    before = evaluate_certified(model, sc, 10, seed=5)
    imitation = ImitationConfig(rounds=3, starts_per_round=150, epochs=3, batch_size=256)
    summary = imitate(model, sc, imitation, seed=0, progress=False, log=lambda _: None)
    assert summary["demonstrations"] == 450 and summary["samples"] > 150 * sc.max_steps
    after = evaluate_certified(model, sc, 10, seed=5)
    assert before.success_rate == 0.0
    assert after.success_rate >= 0.8
    assert after.n_certified >= 6 and after.mean_delta > 0 and after.coverage_estimated > 0


def test_tracking_gain_places_the_error_poles():
    K = load_scenario("paper-5r").design.K
    G = tracking_gain(K, (-5.0, -6.0, -7.0, -8.0))
    k_err = K - G  # e'''' = k_err . (e, e', e'', e''')
    for row in k_err:
        companion = np.zeros((4, 4))
        companion[:3, 1:] = np.eye(3)
        companion[3] = row
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(companion).real), [-8, -7, -6, -5])


def test_shipped_hyperparameters_load_and_name_the_command():
    config = load_config(PAPER_TOML)
    assert config.scenario == "paper-5r" and config.algorithm == "ppo"
    assert config.imitation is not None and config.imitation.expert == "witness"
    assert "ej-gym train --config planners/hyperparams/paper-5r.toml" in config.reproduce
    assert load_config(PAPER_TOML, seed=3, algorithm=None).seed == 3


def test_scratch_hyperparameters_load_and_name_the_command():
    config = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-scratch.toml")
    assert config.imitation is None and config.joint_velocity == {}
    assert config.algorithm == "ppo" and config.total_timesteps > 0
    assert "ej-gym train --config planners/hyperparams/paper-5r-scratch.toml" in config.reproduce


def test_td3_hyperparameters_and_exploration_noise():
    """The TD3 file loads; TD3 explores with Gaussian noise of 0.1 by default, SAC with none
    unless asked, and the noise is refused for PPO, negative, or given as an algorithm keyword."""
    from stable_baselines3.common.noise import NormalActionNoise

    config = load_config(ROOT / "planners" / "hyperparams" / "paper-5r-td3-scratch.toml")
    assert config.algorithm == "td3" and config.imitation is None and config.action_noise == 0.1
    assert "ej-gym train --config planners/hyperparams/paper-5r-td3-scratch.toml" in (
        config.reproduce
    )
    small = {"scenario": "planar-2r", "n_envs": 1, "net_arch": (8,)}
    td3 = make_model(TrainingConfig(algorithm="td3", **small), make_train_env(
        TrainingConfig(algorithm="td3", **small)))  # fmt: skip
    assert isinstance(td3.action_noise, NormalActionNoise)
    np.testing.assert_array_equal(td3.action_noise._sigma, np.full(2, 0.1))
    sac_config = TrainingConfig(algorithm="sac", **small)
    assert make_model(sac_config, make_train_env(sac_config)).action_noise is None
    noisy = TrainingConfig(algorithm="sac", action_noise=0.3, **small)
    sac = make_model(noisy, make_train_env(noisy))
    np.testing.assert_array_equal(sac.action_noise._sigma, np.full(2, 0.3))
    quiet = TrainingConfig(algorithm="td3", action_noise=0.0, **small)
    assert make_model(quiet, make_train_env(quiet)).action_noise is None
    for kwargs in ({"algorithm": "ppo", "action_noise": 0.1},
                   {"algorithm": "td3", "action_noise": -0.1},
                   {"algorithm": "td3", "action_noise": float("nan")},
                   {"algorithm": "td3", "algo_kwargs": {"action_noise": 0.1}}):  # fmt: skip
        with pytest.raises(ValueError, match="action_noise"):
            TrainingConfig(**kwargs)


def test_config_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('algorithm = "ppo"\nlearning_rat = 0.1\n')
    with pytest.raises(ValueError, match="learning_rat"):
        load_config(bad)
    bad.write_text("[imitation]\nrouns = 2\n")
    with pytest.raises(ValueError, match="rouns"):
        load_config(bad)
    bad.write_text("algorithm = \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ValueError, match="no such file"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="algorithm"):
        TrainingConfig(algorithm="dqn")
    with pytest.raises(ValueError, match="simulation"):
        TrainingConfig(env_kwargs={"simulation": "plant"})
    with pytest.raises(ValueError, match="tracking_poles"):
        ImitationConfig(tracking_poles=(-1.0, 2.0, -3.0, -4.0))
    with pytest.raises(ValueError, match="expert"):
        ImitationConfig(expert="human")


def test_keep_best_keeps_the_policy_of_the_best_evaluation(tmp_path, monkeypatch):
    """With ``keep_best`` the saved model is the policy as it was at the evaluation with the
    highest success rate (ties: fewer collisions, then the later one), the final evaluation is
    on its own seeds and reports the selected step; without it, the last policy."""
    import dataclasses as dc

    import planners.training_evaluation as training

    real = training.evaluate_certified
    scripted = iter([0.2, 0.8, 0.4, 0.8])  # the 2nd and the 4th tie on success
    collisions = iter([0.1, 0.2, 0.0, 0.3])  # the 2nd has fewer collisions: it is kept
    params: dict[int, dict] = {}
    seeds: list[tuple[str, int]] = []

    def fake(model, scenario, n_episodes=200, *, seed=10_000, step=0, stage="final", **kw):
        ev = real(model, scenario, 2, seed=seed, step=step, stage=stage, **kw)
        seeds.append((stage, seed))
        if stage != "rl":
            return ev
        params[step] = {k: v.clone() for k, v in model.policy.state_dict().items()}
        return dc.replace(ev, success_rate=next(scripted), collision_rate=next(collisions))

    monkeypatch.setattr(training, "evaluate_certified", fake)
    config = TrainingConfig(
        algorithm="td3", scenario="planar-2r", seed=1, total_timesteps=2_048, n_envs=2,
        net_arch=(16, 16), algo_kwargs=TINY["td3"], eval_freq=512, eval_episodes=2,
        final_eval_episodes=2, keep_best=True,
    )  # fmt: skip
    res = train(config, tmp_path, progress=False, tensorboard=False, log=lambda _: None)
    rl = [e for e in res.evaluations if e.stage == "rl"]
    assert [e.success_rate for e in rl] == [0.2, 0.8, 0.4, 0.8]
    assert res.selected_step == rl[1].step == res.final.step
    assert json.loads((tmp_path / "summary.json").read_text())["selected_step"] == rl[1].step
    assert {seed for stage, seed in seeds if stage == "final"} == {20_001}
    assert {seed for stage, seed in seeds if stage == "rl"} == {10_001}
    kept = load_policy(res.model_path).policy.state_dict()
    best, last = params[rl[1].step], params[rl[-1].step]
    assert any(not torch.equal(best[k], last[k]) for k in best)  # the policy moved after it
    for k, v in best.items():
        torch.testing.assert_close(kept[k], v)
    with pytest.raises(ValueError, match="keep_best"):
        TrainingConfig(keep_best=True, eval_freq=0, total_timesteps=10)
    with pytest.raises(ValueError, match="keep_best"):
        TrainingConfig(keep_best="yes", total_timesteps=10)


@pytest.mark.slow
def test_train_agent_script_smoke_mode(tmp_path):
    """``scripts/train_agent.py --test`` (what CI runs): imitation and RL in seconds."""
    out = tmp_path / "smoke"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "train_agent.py"), "--test", "--config",
         str(PAPER_TOML), "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "final evaluation" in proc.stdout
    assert (out / "model.zip").is_file() and (out / "training_curve.png").is_file()
    stages = [e["stage"] for e in json.loads((out / "evaluations.json").read_text())]
    assert stages[0] == "imitation" and stages[-1] == "final" and "rl" in stages


def test_native_and_dummy_training_envs_give_the_same_transitions():
    config = TrainingConfig(scenario="planar-2r", seed=4, n_envs=3, env_kwargs={"t_max": 0.3})
    native = make_train_env(config)
    dummy = make_train_env(config.replace(vec_env="dummy"))
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):
        act = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        oa, ra, da, ia = native.step(act)
        ob, rb, db, ib = dummy.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        for a, b in zip(ia, ib, strict=True):
            if "episode" in b:
                ends += 1
                # Monitor sums float64 rewards and rounds to 6 digits, VecMonitor sums float32
                assert a["episode"]["r"] == pytest.approx(b["episode"]["r"], rel=1e-5, abs=1e-6)
                assert a["episode"]["l"] == b["episode"]["l"]
    assert ends >= 3
    with pytest.raises(ValueError, match="vec_env"):
        TrainingConfig(vec_env="subproc")


def test_evaluations_count_env_steps_and_tensorboard_logs(tmp_path):
    pytest.importorskip("tensorboard")
    config = TrainingConfig(
        scenario="planar-2r", seed=0, total_timesteps=128, n_envs=2, net_arch=(16, 16),
        algo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, eval_freq=64,
        eval_episodes=2, final_eval_episodes=2,
        imitation=ImitationConfig(rounds=2, starts_per_round=3, epochs=1, batch_size=64),
    )  # fmt: skip
    lines: list[str] = []
    res = train(config, tmp_path, progress=False, tensorboard=True, log=lines.append)
    sc = load_scenario("planar-2r")
    imit = res.imitation
    assert imit["env_steps"] == imit["demonstrations"] * sc.max_steps  # every arm, every period
    steps = [e.step for e in res.evaluations]
    stages = [e.stage for e in res.evaluations]
    assert stages == ["imitation", "imitation", "rl", "rl", "final"]
    # one axis: the imitation rounds' rollouts, then the RL steps on top of them
    assert steps[1] == imit["env_steps"] and steps[0] == steps[1] // 2
    e0 = imit["env_steps"]
    assert steps[2:] == [e0 + 64, e0 + 128, e0 + res.total_timesteps]
    assert list((tmp_path / "logs").glob("events.out.tfevents.*"))
    assert not any("nan" in line for line in lines), lines


def test_training_curve_has_no_empty_panel(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from planners.training import Evaluation, plot_training_curve

    def ev(step: int, delta: float) -> Evaluation:
        return Evaluation(step, "rl", 4, 0.0, 1.0, 10.0, -5.0, 0, delta, 0.0, 0.0, 0.6, 0.0, 0.1)

    figures = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig: (figures.append(fig), close(fig)))
    for deltas in ([float("nan")] * 2, [float("nan"), 0.2]):
        plot_training_curve([ev(i, d) for i, d in enumerate(deltas)], tmp_path / "c.png")
        assert (tmp_path / "c.png").is_file()
        for ax in figures[-1].axes:
            plotted = [ln for ln in ax.get_lines() if np.isfinite(ln.get_ydata()).any()]
            texts = [t.get_text() for t in ax.texts]
            assert plotted or texts == ["no data yet"], ax.get_ylabel()
    assert len(figures) == 2 and figures[0].axes[1].texts and not figures[1].axes[1].texts


def test_format_delta_never_prints_nan():
    from planners.training import format_delta

    assert format_delta(float("nan")) == "n/a (none certified)"
    assert format_delta(0.012345) == "0.01235"


def test_joint_velocity_training_is_applied_through_the_servo(tmp_path):
    """A policy trained in JointVelocityAction records it in the saved model; its rollouts (the
    demonstrator's and the evaluation's) map its actions through the same servo, so they equal a
    single env in JointVelocityAction driven by the policy; the native and the dummy training
    envs make the same transitions."""
    import gymnasium as gym

    from ej_gym.wrappers import JointVelocityAction
    from planners.policy import ACTION_WRAPPER_ATTRIBUTE, action_wrapper_of, policy_rollouts

    jv = {"servo_bandwidth": 6.0, "speed_fraction": 0.5}
    config = TrainingConfig(
        scenario="planar-2r", seed=2, total_timesteps=128, n_envs=2, net_arch=(16, 16),
        algo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, eval_freq=0,
        final_eval_episodes=2, joint_velocity=jv, env_kwargs={"t_max": 0.5},
    )  # fmt: skip
    native = make_train_env(config)
    dummy = make_train_env(config.replace(vec_env="dummy"))
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        oa, ra, da, ia = native.step(act)
        ob, rb, db, ib = dummy.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(
            ia[0]["joint_velocity_target"], ib[0]["joint_velocity_target"]
        )
    res = train(config, tmp_path, progress=False, tensorboard=False, log=lambda _: None)
    sc = load_scenario("planar-2r")
    model = load_policy(res.model_path, sc)
    assert action_wrapper_of(model) == {"name": "JointVelocityAction", **jv}
    ro = policy_rollouts(model, sc, n_episodes=2, seed=7)
    envs = [
        JointVelocityAction(gym.make("ej_gym/ElasticArm-v0", scenario=sc).unwrapped, **jv)
        for _ in range(2)
    ]
    obs = np.array([env.reset(seed=7 + i)[0] for i, env in enumerate(envs)])
    for k in range(sc.max_steps):  # in lockstep, one batched policy call, as the rollouts
        actions = model.predict(obs, deterministic=True)[0]
        for i, env in enumerate(envs):
            obs[i], _, _, _, info = env.step(actions[i])
            np.testing.assert_array_equal(ro.v[i, k], info["v"])
    setattr(model, ACTION_WRAPPER_ATTRIBUTE, {"name": "Other"})
    with pytest.raises(ValueError, match=ACTION_WRAPPER_ATTRIBUTE):
        action_wrapper_of(model)
    with pytest.raises(ValueError, match="joint_velocity"):
        TrainingConfig(joint_velocity={"bandwidth": 1.0})


def test_rl_zoo_hyperparameter_file_builds_ppo_on_the_wrapped_env(tmp_path):
    """planners/hyperparams/ppo.yml parses; it trains on the joint-velocity env id, whose servo
    its callback names; its keywords (as RL Zoo passes them) construct a PPO on that env, which
    learns a few steps and records the wrapper and the env id: SB3's own loader then gives the
    id to gymnasium.make."""
    import gymnasium as gym
    import yaml
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import ej_gym  # noqa: F401  (registers the envs)
    from ej_gym.wrappers import JointVelocityAction
    from planners.policy import JOINT_VELOCITY_ENV_ID, action_wrapper_of, env_id_of
    from planners.training import RecordJointVelocityAction

    hp = yaml.safe_load((ROOT / "planners" / "hyperparams" / "ppo.yml").read_text())
    assert list(hp) == [JOINT_VELOCITY_ENV_ID]
    h = dict(hp[JOINT_VELOCITY_ENV_ID])
    assert "env_wrapper" not in h  # the env id applies the wrapper
    ((callback_name, callback_kwargs),) = h.pop("callback")[0].items()
    assert callback_name == "planners.training.RecordJointVelocityAction"
    assert callback_kwargs == {"servo_bandwidth": 8.0, "speed_fraction": 1.0}  # the env's
    assert h.pop("n_envs") >= 1 and h.pop("n_timesteps") > 0
    policy = h.pop("policy")
    h["policy_kwargs"] = eval(h["policy_kwargs"], {"dict": dict})  # as the Zoo reads it
    h.update(n_steps=32, batch_size=32, n_epochs=1)  # a few steps, not the file's budget
    env = make_vec_env(JOINT_VELOCITY_ENV_ID, n_envs=2, seed=0)
    assert isinstance(env.envs[0].unwrapped, gym.Env)
    wrapped = env.envs[0]
    while not isinstance(wrapped, JointVelocityAction):
        wrapped = wrapped.env
    assert wrapped.servo_bandwidth == callback_kwargs["servo_bandwidth"]
    model = PPO(policy, env, seed=0, device="cpu", **h)
    model.learn(64, callback=RecordJointVelocityAction(**callback_kwargs))
    assert action_wrapper_of(model) == {"name": "JointVelocityAction", **callback_kwargs}
    model.save(tmp_path / "zoo.zip")  # as the Zoo saves it
    loaded = PPO.load(tmp_path / "zoo.zip", device="cpu")
    assert loaded.env_id == JOINT_VELOCITY_ENV_ID and env_id_of(loaded) == JOINT_VELOCITY_ENV_ID
