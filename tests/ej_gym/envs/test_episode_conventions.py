"""Conventions the RL tools rely on: ``info["is_success"]`` at an episode's end (single env,
vector env, SB3 adapter), the warning on stepping past an episode's end, and start states that
overflow refused at ``reset`` naming the option."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ej_gym.envs import ElasticArmEnv, ElasticArmVectorEnv
from ej_gym.task.scenario import load_scenario


@pytest.fixture(scope="module")
def goal_start():
    """paper-5r without obstacles, a configuration deep in its Goal and the hold action there."""
    from scipy.optimize import minimize

    env = ElasticArmEnv(obstacles=False)
    sc = env.scenario
    q_goal = minimize(lambda q: -sc.goal_margin(q), sc.init.center, method="Nelder-Mead").x
    assert sc.in_goal(q_goal)
    hold = (-env.design.K[:, 0] * q_goal / sc.action_scale).astype(np.float32)
    return q_goal, hold


def _run_to_end(env, action, limit=400):
    infos = []
    for _ in range(limit):
        _, _, term, trunc, info = env.step(action)
        infos.append(info)
        if term or trunc:
            return term, trunc, infos
    raise AssertionError("the episode did not end")


def test_is_success_true_when_the_episode_ends_in_the_goal(goal_start):
    q_goal, hold = goal_start
    env = ElasticArmEnv(obstacles=False)
    env.reset(options={"q0": q_goal})
    term, _, infos = _run_to_end(env, hold)
    assert term and infos[-1]["in_goal"] and infos[-1]["is_success"] is True


def test_is_success_false_on_collision_and_at_t_max_and_absent_before_the_end():
    env = ElasticArmEnv()
    env.reset(seed=0)
    term, trunc, infos = _run_to_end(env, np.ones(5, dtype=np.float32))
    assert term and infos[-1]["collision"] and infos[-1]["is_success"] is False
    assert all("is_success" not in info for info in infos[:-1])
    env = ElasticArmEnv(obstacles=False, t_max=0.1)
    env.reset(seed=0)
    hold = (-env.design.K[:, 0] * env.xi[:5] / env.scenario.action_scale).astype(np.float32)
    term, trunc, infos = _run_to_end(env, hold)
    assert trunc and not term and infos[-1]["is_success"] is False
    assert all("is_success" not in info for info in infos[:-1])


def test_vector_env_is_success_masked_to_the_arms_whose_episode_ended(goal_start):
    q_goal, hold = goal_start
    sc = load_scenario("paper-5r").with_overrides(obstacles=False)
    venv = ElasticArmVectorEnv(2, sc)
    x_goal = sc.initial_state(q_goal)
    x_far = sc.initial_state(sc.init.center)
    venv.reset(options={"x0": np.stack([x_goal, x_far])})
    _, _, term, trunc, info = venv.step(np.stack([hold, np.zeros(5, np.float32)]))
    assert term[0] and not (term[1] or trunc[1])
    assert info["_is_success"].tolist() == [True, False]
    assert bool(info["is_success"][0]) is True
    # the single env agrees on the same start
    env = ElasticArmEnv(sc)
    env.reset(options={"x0": x_goal})
    assert env.step(hold)[4]["is_success"] is True


def test_sb3_adapter_reports_is_success_before_its_autoreset(goal_start):
    pytest.importorskip("stable_baselines3")
    from planners import SB3VecEnv

    q_goal, hold = goal_start
    env = SB3VecEnv(2, obstacles=False)
    env.set_options({"q0": q_goal})
    env.reset()
    _, _, dones, infos = env.step(np.stack([hold, hold]))
    assert dones.all()
    assert [info["is_success"] for info in infos] == [True, True]
    assert all("terminal_observation" in info for info in infos)


def test_stepping_past_the_end_warns_once_and_goes_on():
    env = ElasticArmEnv(obstacles=False, t_max=0.1)
    env.reset(seed=0)
    hold = (-env.design.K[:, 0] * env.xi[:5] / env.scenario.action_scale).astype(np.float32)
    _run_to_end(env, hold)
    steps = int(env._task.steps[0])
    with pytest.warns(UserWarning, match=r"after the episode ended .* call reset\(\)"):
        _, _, _, trunc, _ = env.step(hold)
    assert int(env._task.steps[0]) == steps + 1 and trunc  # it went on, still past t_max
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=1)
        env.step(hold)  # a new episode: no warning


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"q0": [1e308] * 5}, r'options\["q0"\]'),
        ({"q0": [0.1] * 5, "dq0": [1e300] * 5}, r'options\["q0"\] and options\["dq0"\]'),
        ({"x0": [1e300] * 20}, r'options\["x0"\]'),
    ],
)
def test_overflowing_start_state_is_refused_at_reset_and_changes_nothing(options, named):
    env = ElasticArmEnv()
    env.reset(seed=3)
    env.step(np.full(5, 0.2, dtype=np.float32))
    xi, steps = env.xi, int(env._task.steps[0])
    state = env.np_random.bit_generator.state
    with pytest.raises(ValueError, match=rf"^reset options: {named}: .*not finite|overflow"):
        env.reset(seed=9, options=options)
    np.testing.assert_array_equal(env.xi, xi)
    assert int(env._task.steps[0]) == steps
    assert env.np_random.bit_generator.state == state


def test_vector_env_overflowing_x0_is_refused_naming_it():
    venv = ElasticArmVectorEnv(2)
    with pytest.raises(ValueError, match=r'^reset options: options\["x0"\]: .*overflow'):
        venv.reset(options={"x0": np.full((2, 20), 1e300)})


def test_commanded_torque_is_reported_and_can_end_the_episode():
    """With torque limits in exact mode the env reports the commanded torque (the linearizing
    torque of the state and v) and whether a limit is exceeded; the option ends the episode there;
    without limits nothing changes."""
    import gymnasium as gym

    import ej_gym  # noqa: F401

    free = gym.make("ej_gym/ElasticArm-v0").unwrapped
    free.reset(seed=0)
    _, _, _, _, info = free.step(np.full(5, 0.5))
    assert "motor_torque" not in info and "torque_limit_exceeded" not in info
    for end in (False, True):
        env = gym.make(
            "ej_gym/ElasticArm-v0", torque_limits=5.0, terminate_on_torque_limit=end
        ).unwrapped
        env.reset(seed=0)
        _, _, term, _, info = env.step(np.full(5, 0.5))
        xi = env._task.xi[0]
        want = env.arm.linearizing_torque(
            env.arm.state_from_xi(xi), env.design.feedback(xi, info["v"])
        )
        np.testing.assert_allclose(info["motor_torque"], want, rtol=1e-12)
        assert info["torque_limit_exceeded"] == bool(np.any(np.abs(want) > 5.0))
        assert info["torque_limit_exceeded"]  # a half-scale action needs more than 5 N m
        assert term == end and (not end or info["is_success"] is False)
    with pytest.raises(ValueError, match="terminate_on_torque_limit"):
        gym.make("ej_gym/ElasticArm-v0", terminate_on_torque_limit="yes")
