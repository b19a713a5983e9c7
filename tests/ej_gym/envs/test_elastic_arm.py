"""ElasticArm-v0: the API contract, the checkers, determinism, pickling, vector/single
equivalence, plant vs exact agreement, rendering and every bad-input path."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ej_gym
from ej_gym.envs import ElasticArmEnv, ElasticArmVectorEnv
from ej_gym.model.params import arm_preset
from ej_gym.task.scenario import ScenarioWarning

ENV_ID = "ej_gym/ElasticArm-v0"


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards, infos = [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), infos


@pytest.fixture(scope="module")
def actions():
    return np.random.default_rng(0).uniform(-1, 1, (120, 5)).astype(np.float32)


def test_registered_and_make_forwards_kwargs():
    env = gym.make(ENV_ID, scenario="paper-5r", control_period=0.04, t_max=4.0)
    base = env.unwrapped
    assert isinstance(base, ElasticArmEnv)
    assert base.scenario.control_period == 0.04 and base.scenario.t_max == 4.0
    assert isinstance(base.arm, ej_gym.ElasticArm)
    assert isinstance(base.design, ej_gym.LinearDesign)
    assert base.action_space.shape == (5,) and base.action_space.dtype == np.float32
    assert base.observation_space.shape == (31,)
    no_obst = gym.make(ENV_ID, obstacles=False).unwrapped
    assert len(no_obst.scenario.obstacles) == 0
    with pytest.warns(ScenarioWarning, match="init: 2 of its 8 corners tested collide"):
        three = gym.make(ENV_ID, n_links=3).unwrapped  # paper-5r's box resampled to 3 links
    assert three.scenario.n_links == 3 and three.action_space.shape == (3,)


def test_make_by_module_path_imports_the_package():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; e = gym.make('ej_gym:ej_gym/ElasticArm-v0'); "
        "print(type(e.unwrapped).__name__)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "ElasticArmEnv" in res.stdout


@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_gymnasium_check_env_without_warnings(simulation):
    env = gym.make(ENV_ID, simulation=simulation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


def test_sb3_check_env_without_warnings():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(ElasticArmEnv(), warn=True)


def test_render_check_env_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=200)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_same_seed_same_rollout_and_different_seed_differs(actions):
    a1, r1, _ = rollout(ElasticArmEnv(), 7, actions)
    a2, r2, _ = rollout(ElasticArmEnv(), 7, actions)
    a3, _, _ = rollout(ElasticArmEnv(), 8, actions)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(a1[0], a3[0])


def test_reset_samples_rest_states_inside_init():
    env = ElasticArmEnv()
    init = env.scenario.init
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        q = env.xi[:5]
        assert np.all(q >= init.q_low) and np.all(q <= init.q_high)
        np.testing.assert_array_equal(env.xi[5:], 0.0)  # rest: dq = ddq = dddq = 0
        np.testing.assert_allclose(env.state, env.scenario.rest_state(q), atol=1e-12)
        assert not info["collision"] and not info["in_goal"]
        assert env.observation_space.contains(obs)


def test_observation_layout_matches_the_docstring():
    env = ElasticArmEnv()
    env.reset(seed=3)
    obs, *_ = env.step(np.full(5, 0.3, dtype=np.float32))
    n = 5
    sc = env.scenario
    q = env.xi[:n]
    np.testing.assert_allclose(obs[: 4 * n], env.xi, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(obs[4 * n : 4 * n + 2], sc.end_effector(q), atol=1e-6)
    np.testing.assert_allclose(obs[4 * n + 2 : 4 * n + 4], sc.goal.center, atol=1e-6)
    np.testing.assert_allclose(obs[4 * n + 4], sc.goal_margin(q), atol=1e-6)
    np.testing.assert_allclose(obs[4 * n + 5 : 5 * n + 5], sc.link_clearances(q), atol=1e-6)
    assert obs[5 * n + 5] == pytest.approx(sc.control_period / sc.t_max)


def test_exact_step_follows_the_linear_system_and_reports_v():
    env = ElasticArmEnv()
    env.reset(seed=0)
    xi0 = env.xi
    a = np.array([0.5, -0.25, 0.1, 0.0, 1.0], dtype=np.float32)
    _, _, _, _, info = env.step(a)
    v = a.astype(np.float64) * env.scenario.action_scale
    np.testing.assert_allclose(info["v"], v)
    loop = ej_gym.ExactClosedLoop(env.design, env.scenario.control_period)
    np.testing.assert_allclose(env.xi, loop.step(xi0, v), rtol=1e-12, atol=1e-12)
    # peak torque: the linearizing torque at both ends of the period
    arm = env.arm
    u0 = arm.linearizing_torque(arm.state_from_xi(xi0), env.design.feedback(xi0, v))
    u1 = arm.linearizing_torque(arm.state_from_xi(env.xi), env.design.feedback(env.xi, v))
    assert info["peak_torque"] == pytest.approx(max(np.abs(u0).max(), np.abs(u1).max()))


def test_reward_terms_add_up_and_progress_tracks_the_margin(actions):
    env = ElasticArmEnv()
    env.reset(seed=1)
    margin = env.scenario.goal_margin(env.xi[:5])
    for a in actions[:30]:
        _, r, term, trunc, info = env.step(a)
        new = env.scenario.goal_margin(env.xi[:5])
        parts = (
            info["reward_progress"]
            + info["reward_success"]
            + info["reward_collision"]
            + info["reward_action"]
        )
        assert r == pytest.approx(parts)
        assert info["reward_progress"] == pytest.approx(10.0 * (new - margin), abs=1e-9)
        margin = new
        if term or trunc:
            break


def test_collision_terminates_with_penalty():
    env = ElasticArmEnv()
    env.reset(seed=0)
    for _ in range(400):
        _, _r, term, trunc, info = env.step(np.ones(5, dtype=np.float32))
        if term or trunc:
            break
    assert term and info["collision"] and not trunc
    assert info["reward_collision"] == -10.0
    assert info["min_clearance"] <= 0.0


def test_goal_terminates_with_bonus():
    env = ElasticArmEnv(obstacles=False)
    sc = env.scenario
    # start one control period's drift away from a configuration whose end-effector is in Goal
    from scipy.optimize import minimize

    res = minimize(lambda q: -sc.goal_margin(q), sc.init.center, method="Nelder-Mead")
    q_goal = res.x
    assert sc.in_goal(q_goal)
    env.reset(options={"q0": q_goal})
    # hold still: v = -K0 q keeps the rest state
    k0 = env.design.K[:, 0]
    a = (-k0 * q_goal / sc.action_scale).astype(np.float32)
    _, _r, term, _trunc, info = env.step(a)
    assert term and info["in_goal"] and info["reward_success"] == 10.0


def test_truncated_at_t_max():
    env = ElasticArmEnv(obstacles=False, t_max=0.1)
    env.reset(seed=0)
    q = env.xi[:5]
    hold = (-env.design.K[:, 0] * q / env.scenario.action_scale).astype(np.float32)
    flags = []
    for _ in range(env.scenario.max_steps):
        _, _, term, trunc, _ = env.step(hold)
        flags.append((term, trunc))
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_plant_mode_agrees_with_exact_mode(actions):
    exact = ElasticArmEnv(obstacles=False)
    plant = ElasticArmEnv(obstacles=False, simulation="plant")
    exact.reset(seed=4)
    plant.reset(seed=4)
    worst = 0.0
    for a in actions:
        exact.step(a)
        _, _, _, _, info = plant.step(a)
        assert not info["numerical_failure"]
        worst = max(worst, np.max(np.abs(exact.xi[:5] - plant.xi[:5])))
    assert worst < 1e-6


def test_plant_blow_up_truncates_with_a_flag():
    heavy = arm_preset("paper-5r")
    heavy = heavy.replace(link_masses=heavy.link_masses * 3.0)
    env = ElasticArmEnv(obstacles=False, simulation="plant", plant_params=heavy)
    env.reset(seed=0)
    for _ in range(400):
        obs, _r, term, trunc, info = env.step(np.zeros(5, dtype=np.float32))
        if term or trunc:
            break
    assert trunc and not term and info["numerical_failure"]
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(env.state))
    assert info["reward_progress"] == 0.0


def test_torque_limits_bound_the_plant_torque(actions):
    env = ElasticArmEnv(obstacles=False, simulation="plant", torque_limits=5.0)
    env.reset(seed=0)
    for a in actions[:20]:
        *_, info = env.step(a)
        assert info["peak_torque"] <= 5.0


def test_non_finite_or_misshapen_action_raises_and_leaves_the_state():
    env = ElasticArmEnv()
    env.reset(seed=0)
    env.step(np.full(5, 0.2, dtype=np.float32))
    before = (env.xi, env._task.steps.copy(), env._task.obs.copy())
    for bad, match in [
        (np.array([np.nan, 0, 0, 0, 0], dtype=np.float32), "action: must be finite"),
        (np.array([np.inf, 0, 0, 0, 0]), "action: must be finite"),
        (np.zeros(4), r"action: must have shape \(5,\)"),
    ]:
        with pytest.raises(ValueError, match=match):
            env.step(bad)
        np.testing.assert_array_equal(env.xi, before[0])
        np.testing.assert_array_equal(env._task.steps, before[1])
        np.testing.assert_array_equal(env._task.obs, before[2])


def test_bad_constructor_and_reset_arguments():
    with pytest.raises(ValueError, match="simulation"):
        ElasticArmEnv(simulation="euler")
    with pytest.raises(ValueError, match="render_mode"):
        ElasticArmEnv(render_mode="ascii")
    with pytest.raises(ValueError, match="plant_substeps"):
        ElasticArmEnv(simulation="plant", plant_substeps=5, collision_substeps=2)
    with pytest.raises(ValueError, match="plant_params: has 2 links"):
        ElasticArmEnv(plant_params=arm_preset("planar-2r"))
    with pytest.raises(ValueError, match=r"RewardWeights\.success"):
        ElasticArmEnv(reward_weights={"success": -1.0})
    with pytest.raises(ValueError, match=r"^reward_weights\.sucess: unknown field"):
        ElasticArmEnv(reward_weights={"sucess": 1.0})
    with pytest.raises(ValueError, match="unknown preset"):
        ElasticArmEnv(scenario="no-such-scenario")
    env = ElasticArmEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"q_0": np.zeros(5)})
    with pytest.raises(ValueError, match="q0 must be finite"):
        env.reset(options={"q0": np.full(5, np.nan)})
    with pytest.raises(ValueError, match="x0 must be"):
        env.reset(options={"x0": np.zeros(3)})


def test_pickle_round_trip_continues_identically(actions):
    env = ElasticArmEnv(render_mode="rgb_array", render_size=64)
    env.reset(seed=5)
    for a in actions[:10]:
        env.step(a)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[10:30]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    assert clone.render().shape == (64, 64, 3)


def test_render_rgb_array_is_a_non_blank_frame():
    env = ElasticArmEnv(render_mode="rgb_array", render_size=128)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4
    env.step(np.ones(5, dtype=np.float32))
    assert not np.array_equal(env.render(), frame)
    env.close()


def test_render_human_headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = ElasticArmEnv(render_mode="human", render_size=64)
    env.reset(seed=0)
    env.step(np.zeros(5, dtype=np.float32))
    assert env.render() is None
    env.close()


# -- vector env -------------------------------------------------------------------------------


@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_vector_env_equals_single_envs(simulation, actions):
    b = 4
    venv = gym.make_vec(
        ENV_ID, num_envs=b, vectorization_mode="vector_entry_point", simulation=simulation
    )
    assert isinstance(venv.unwrapped, ElasticArmVectorEnv)
    singles = [ElasticArmEnv(simulation=simulation) for _ in range(b)]
    vobs, _ = venv.reset(seed=10)
    sobs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.array(sobs))
    rng = np.random.default_rng(1)
    done = np.zeros(b, dtype=bool)
    for _t in range(60):
        acts = rng.uniform(-1, 1, (b, 5)).astype(np.float32)
        vobs, vr, vterm, vtrunc, vinfo = venv.step(acts)
        for i, e in enumerate(singles):
            if done[i]:
                continue  # the vector env autoresets this arm (NEXT_STEP); stop comparing it
            o, r, term, trunc, info = e.step(acts[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r and vterm[i] == term and vtrunc[i] == trunc
            assert vinfo["collision"][i] == info["collision"]
            assert vinfo["peak_torque"][i] == pytest.approx(info["peak_torque"], rel=1e-12)
            done[i] = term or trunc
    venv.close()


def test_vector_env_autoresets_next_step():
    venv = ElasticArmVectorEnv(num_envs=3, t_max=0.06)
    venv.reset(seed=0)
    steps = 0
    while True:
        _, _, term, trunc, _ = venv.step(np.zeros((3, 5), dtype=np.float32))
        steps += 1
        if np.all(term | trunc):
            break
    obs, reward, term, trunc, info = venv.step(np.ones((3, 5), dtype=np.float32))
    np.testing.assert_array_equal(reward, 0.0)
    assert not np.any(term | trunc)
    assert not np.any(info["_collision"])
    np.testing.assert_array_equal(venv._task.steps, 0)
    np.testing.assert_array_equal(obs[:, -1], 0.0)


def test_vector_env_bad_inputs():
    venv = ElasticArmVectorEnv(num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 5)))
    venv.reset(seed=0)
    before = venv._task.xi.copy()
    with pytest.raises(ValueError, match="actions: must be finite"):
        venv.step(np.array([[0, 0, 0, 0, 0], [np.nan, 0, 0, 0, 0]]))
    with pytest.raises(ValueError, match="actions: must have shape"):
        venv.step(np.zeros((3, 5)))
    np.testing.assert_array_equal(venv._task.xi, before)
    with pytest.raises(ValueError, match="num_envs"):
        ElasticArmVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="seed: expected 2 seeds"):
        venv.reset(seed=[1, 2, 3])


def test_vector_env_renders_one_frame_per_arm_as_the_single_envs_do():
    """``make_vec(..., vectorization_mode="vector_entry_point", render_mode="rgb_array")``
    renders as Gymnasium's SyncVectorEnv: a tuple of frames, arm i's equal to single env i's."""
    b, size = 3, 96
    venv = gym.make_vec(
        ENV_ID, num_envs=b, vectorization_mode="vector_entry_point", render_mode="rgb_array",
        render_size=size, scenario="planar-2r",
    )  # fmt: skip
    singles = [ElasticArmEnv("planar-2r", render_mode="rgb_array", render_size=size)
               for _ in range(b)]  # fmt: skip
    venv.reset(seed=4)
    for i, e in enumerate(singles):
        e.reset(seed=4 + i)
    acts = np.random.default_rng(0).uniform(-1, 1, (5, b, 2)).astype(np.float32)
    for a in acts:
        venv.step(a)
        for i, e in enumerate(singles):
            e.step(a[i])
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == b
    for i, e in enumerate(singles):
        assert frames[i].shape == (size, size, 3) and frames[i].dtype == np.uint8
        np.testing.assert_array_equal(frames[i], e.render())
    assert not np.array_equal(frames[0], frames[1])
    venv.close()
    with pytest.raises(ValueError, match="render_mode"):
        ElasticArmVectorEnv(2, render_mode="human")
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert ElasticArmVectorEnv(2).render() is None


def test_vector_env_autoreset_draws_the_single_envs_next_start():
    """An arm's autoreset start is the one its single env draws on ``reset()`` (same generator,
    continued), for a rest Init and for one with velocities."""
    from ej_gym.task.scenario import load_scenario

    base = load_scenario("paper-5r")
    init = dataclasses.replace(base.init, dq_low=-0.1 * np.ones(5), dq_high=0.2 * np.ones(5))
    for sc in (base, dataclasses.replace(base, init=init)):
        venv = ElasticArmVectorEnv(num_envs=3, scenario=sc, t_max=0.06)
        singles = [ElasticArmEnv(scenario=sc, t_max=0.06) for _ in range(3)]
        venv.reset(seed=5)
        for i, e in enumerate(singles):
            e.reset(seed=5 + i)
        for _ in range(2):  # two episodes of 3 steps, then the autoreset step
            for _ in range(3):
                venv.step(np.zeros((3, 5), dtype=np.float32))
            obs = venv.step(np.zeros((3, 5), dtype=np.float32))[0]
            expected = np.array([e.reset()[0] for e in singles])
            np.testing.assert_array_equal(obs, expected)
