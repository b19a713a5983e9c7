"""Env input: what a user can pass wrongly is refused naming the field and changes nothing, and a
non-finite state truncates with ``numerical_failure`` in every mode, single and vector."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import Error as GymError

from ej_gym.envs import ElasticArmEnv, ElasticArmVectorEnv
from ej_gym.task.scenario import Scenario, load_scenario, scenario_preset_path

ENV_ID = "ej_gym/ElasticArm-v0"
N = 2  # planar-2r: small and quick


@pytest.fixture(scope="module")
def planar() -> Scenario:
    return load_scenario("planar-2r")


def snapshot(env: Any) -> dict[str, Any]:
    """Everything a rejected call must leave as it was."""
    task = env._task
    out = {
        "xi": task.xi.copy(),
        "x": task.x.copy(),
        "steps": task.steps.copy(),
        "obs": task.obs.copy(),
        "margin": task.margin.copy(),
        "joints": task.joints.copy(),
    }
    if isinstance(env, ElasticArmVectorEnv):
        out["rngs"] = [r.bit_generator.state for r in env._rngs]
        out["needs_reset"] = env._needs_reset.copy()
    else:
        out["rng"] = env.np_random.bit_generator.state
        out["trail"] = [p.copy() for p in env._trail]
    return out


def assert_unchanged(before: dict[str, Any], env: Any) -> None:
    after = snapshot(env)
    assert before.keys() == after.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(after[key], value, err_msg=key)
        elif key == "trail":
            assert len(after[key]) == len(value)
            for a, b in zip(after[key], value, strict=True):
                np.testing.assert_array_equal(a, b)
        else:
            assert after[key] == value, key


# ---------------------------------------------------------------------------------------------
# numerical failure
# ---------------------------------------------------------------------------------------------


def exact_next_state(env: ElasticArmEnv, v: np.ndarray) -> np.ndarray:
    """The state one exact period later, computed independently of the env's kernel."""
    phi, gamma = env.design.discretize(np.array([env.scenario.control_period]))
    n = env.scenario.n_links
    xi = env.xi.reshape(4, n)
    with np.errstate(all="ignore"):
        xn = np.einsum("ikm,mi->ki", phi[0], xi) + gamma[0].T * v[None, :]
        return env.arm.state_from_xi(xn.reshape(-1))


@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_non_finite_state_truncates_and_keeps_the_last_finite_state(planar, simulation):
    env = ElasticArmEnv(planar.replace(action_scale=1e300), simulation=simulation)
    obs0, _ = env.reset(seed=3)
    state0, xi0, steps0 = env.state, env.xi, env._task.steps[0]
    assert np.all(np.isfinite(state0))
    if simulation == "exact":  # the step really leaves the representable range
        assert not np.all(np.isfinite(exact_next_state(env, np.full(N, 1e300))))
    obs, reward, terminated, truncated, info = env.step(np.ones(N, dtype=np.float32))
    assert info["numerical_failure"] is True
    assert truncated and not terminated
    assert not info["collision"] and info["reward_progress"] == 0.0
    assert np.isfinite(reward) and np.all(np.isfinite(obs))
    np.testing.assert_array_equal(env.state, state0)
    np.testing.assert_array_equal(env.xi, xi0)
    np.testing.assert_array_equal(obs[:-1], obs0[:-1])  # all but the time fraction
    assert env._task.steps[0] == steps0 + 1


def test_large_but_finite_exact_step_is_not_a_failure(planar):
    """Above the cheap check's threshold (some |xi| >= 1e6) the state is converted and, finite,
    not flagged."""
    env = ElasticArmEnv(planar.replace(action_scale=1e9), obstacles=False)
    env.reset(seed=0)
    expected = exact_next_state(env, np.full(N, 1e9))
    assert np.all(np.isfinite(expected))
    *_, truncated, info = env.step(np.ones(N))
    assert np.abs(env.xi).max() >= 1e6
    assert info["numerical_failure"] is False and not truncated
    np.testing.assert_allclose(env.state, expected, rtol=1e-9)


@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_vector_env_flags_only_the_failed_arm_and_autoresets_it(planar, simulation):
    huge = planar.replace(action_scale=1e300)
    venv = ElasticArmVectorEnv(2, huge, simulation=simulation)
    ref = ElasticArmVectorEnv(2, planar, simulation=simulation)
    venv.reset(seed=11)
    ref.reset(seed=11)
    x_start = venv._task.x.copy() if simulation == "plant" else venv._task.xi.copy()
    actions = np.array([[1.0, 1.0], [0.0, 0.0]])  # arm 1 gets v = 0: no blow-up
    obs, reward, terminated, truncated, info = venv.step(actions)
    obs_ref, *_ = ref.step(actions)
    np.testing.assert_array_equal(info["numerical_failure"], [True, False])
    np.testing.assert_array_equal(truncated, [True, False])
    assert not terminated[0] and np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    kept = venv._task.x[0] if simulation == "plant" else venv._task.xi[0]
    np.testing.assert_array_equal(kept, x_start[0])
    np.testing.assert_array_equal(obs[1], obs_ref[1])  # the healthy arm is untouched
    obs, reward, terminated, truncated, info = venv.step(actions)  # autoreset of arm 0
    assert reward[0] == 0.0 and not truncated[0] and not info["_numerical_failure"][0]
    assert obs[0, -1] == 0.0  # time fraction of a fresh episode


def test_docstring_states_the_failure_policy():
    doc = " ".join(ElasticArmEnv.__doc__.split())
    assert "numerical_failure" in doc and "in either mode: a non-finite state" in doc
    assert "numerical_failure" in " ".join(ElasticArmVectorEnv.__doc__.split())


# ---------------------------------------------------------------------------------------------
# actions
# ---------------------------------------------------------------------------------------------

BAD_ACTIONS = [
    pytest.param(np.array([0.5 + 0.0j, 0.1]), id="complex"),
    pytest.param(np.array([True, False]), id="bool"),
    pytest.param(["0.5", "0.1"], id="strings"),
    pytest.param(np.array(["a", "b"]), id="numpy-strings"),
    pytest.param(np.array([0.5, None], dtype=object), id="object"),
]


@pytest.mark.parametrize("action", BAD_ACTIONS)
@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_single_env_refuses_non_real_actions(planar, simulation, action):
    env = ElasticArmEnv(planar, simulation=simulation)
    env.reset(seed=0)
    env.step(np.full(N, 0.3))
    before = snapshot(env)
    with pytest.raises(ValueError, match=r"^action: must hold real numbers, got "):
        env.step(action)
    assert_unchanged(before, env)


@pytest.mark.parametrize("action", BAD_ACTIONS)
def test_vector_env_refuses_non_real_actions(planar, action):
    venv = ElasticArmVectorEnv(2, planar)
    venv.reset(seed=0)
    before = snapshot(venv)
    with pytest.raises(ValueError, match=r"^actions: must hold real numbers, got "):
        venv.step(np.array([action, action]))
    assert_unchanged(before, venv)


def test_integer_and_float32_actions_still_work(planar):
    env = ElasticArmEnv(planar)
    env.reset(seed=0)
    a = env.step(np.array([1, -1]))[0]
    env.reset(seed=0)
    b = env.step(np.array([1.0, -1.0], dtype=np.float32))[0]
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------
# constructor arguments (both envs)
# ---------------------------------------------------------------------------------------------

BAD_KWARGS = [
    ({"track_torque": "no"}, r"^track_torque: must be True or False, got 'no'"),
    ({"track_torque": 1}, r"^track_torque: must be True or False"),
    ({"torque_limits": [5.0, 5.0, 5.0]}, r"^torque_limits: must be one number or 2 \(one per"),
    ({"torque_limits": np.ones((2, 2))}, r"^torque_limits: must be one number or 2"),
    ({"torque_limits": ["5", "5"]}, r"^torque_limits: must hold real numbers"),
    ({"torque_limits": [5.0, -1.0]}, r"^torque_limits: every entry must be > 0"),
    ({"torque_limits": [5.0, np.nan]}, r"^torque_limits: every entry must be > 0"),
    ({"reward_weights": [10.0, 10.0, 10.0, 1e-3]}, r"^reward_weights: must be a RewardWeights"),
    ({"reward_weights": {"sucess": 1.0}}, r"^reward_weights\.sucess: unknown field; known: "),
    ({"reward_weights": {"progress": True}}, r"^reward_weights\.progress: must be a real"),
    ({"reward_weights": {"progress": "1"}}, r"^reward_weights\.progress: must be a real"),
    ({"plant_substeps": True}, r"^plant_substeps: must be a positive integer"),
    ({"collision_substeps": False}, r"^collision_substeps: must be a positive integer"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD_KWARGS)
@pytest.mark.parametrize("cls", [ElasticArmEnv, ElasticArmVectorEnv])
def test_bad_task_arguments_name_the_field(planar, cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(scenario=planar, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"trail_length": -1}, r"^trail_length: must be an integer >= 0, got -1"),
        ({"trail_length": 2.5}, r"^trail_length: must be an integer >= 0"),
        ({"render_size": 0}, r"^render_size: must be an integer >= 1"),
        ({"render_size": True}, r"^render_size: must be an integer >= 1"),
    ],
)
def test_bad_render_arguments_name_the_field(planar, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ElasticArmEnv(planar, **kwargs)


def test_valid_task_arguments_are_kept(planar):
    env = ElasticArmEnv(
        planar,
        simulation="plant",
        torque_limits=7.5,
        track_torque=np.bool_(False),
        reward_weights={"progress": 2, "action": 0.0},
        trail_length=0,
    )
    np.testing.assert_array_equal(env._task.torque_limits, [7.5, 7.5])
    assert env._task.reward_weights.progress == 2.0 and env._task.reward_weights.success == 10.0
    env.reset(seed=0)
    assert np.isnan(env.step(np.zeros(N))[4]["peak_torque"])
    venv = ElasticArmVectorEnv(2, planar, torque_limits=[1.0, np.inf])
    np.testing.assert_array_equal(venv._task.torque_limits, [1.0, np.inf])


def test_num_envs_must_not_be_a_bool(planar):
    with pytest.raises(ValueError, match=r"^num_envs: must be a positive integer, got True"):
        ElasticArmVectorEnv(True, planar)


# ---------------------------------------------------------------------------------------------
# reset
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ("q0", r"^options: must be a dict with keys among \['dq0', 'q0', 'x0'\] or None, got str"),
        ([("q0", [0.0, 0.0])], r"^options: must be a dict"),
        ({"q0": [0.1j, 0.0]}, r"^reset options: q0: must hold real numbers"),
        ({"q0": [0.1, 0.2], "dq0": ["1", "2"]}, r"^reset options: dq0: must hold real numbers"),
        ({"x0": [True] * 4 * N}, r"^reset options: x0: must hold real numbers"),
        ({"x0": np.zeros(3)}, r"^reset options: x0 must be a finite \(8,\) state"),
        ({"q_0": [0.0, 0.0]}, r"^reset options: unknown key"),
    ],
)
def test_single_env_bad_reset_options_change_nothing(planar, options, match):
    env = ElasticArmEnv(planar)
    env.reset(seed=1)
    for _ in range(3):
        env.step(np.full(N, 0.2))
    before = snapshot(env)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=99, options=options)  # the seed is not applied either
    assert_unchanged(before, env)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"options": "x0"}, ValueError, r"^options: must be a dict with key 'x0' or None, got str"),
        ({"options": {"x0": np.zeros((2, 3))}}, ValueError, r"^reset options: x0 must be finite"),
        ({"options": {"x0": np.full((2, 8), 1j)}}, ValueError, r"^reset options: x0: must hold"),
        ({"options": {"q0": 0}}, ValueError, r"^reset options: unknown key"),
        ({"seed": [1, 2, 3]}, ValueError, r"^seed: expected 2 seeds, got 3"),
        ({"seed": 1.5}, ValueError, r"^seed: must be an integer or a list"),
        ({"seed": [5, -1]}, GymError, r"Seed must be greater or equal to zero"),
        ({"seed": 4, "options": {"x0": np.full((2, 8), np.nan)}}, ValueError, r"x0 must be"),
    ],
)
def test_vector_env_bad_reset_arguments_change_nothing(planar, kwargs, error, match):
    venv = ElasticArmVectorEnv(2, planar)
    venv.reset(seed=1)
    venv.step(np.full((2, N), 0.2))
    before = snapshot(venv)
    with pytest.raises(error, match=match):
        venv.reset(**kwargs)
    assert_unchanged(before, venv)


def test_vector_env_list_seed_and_numpy_integer_seed(planar):
    a = ElasticArmVectorEnv(2, planar)
    b = ElasticArmVectorEnv(2, planar)
    np.testing.assert_array_equal(a.reset(seed=np.int64(7))[0], b.reset(seed=[7, 8])[0])


# ---------------------------------------------------------------------------------------------
# scenario as a path
# ---------------------------------------------------------------------------------------------


def test_scenario_may_be_a_path(tmp_path: Path, planar):
    path = scenario_preset_path("planar-2r")
    assert isinstance(path, Path)
    env = ElasticArmEnv(scenario=path)
    assert env.scenario == planar
    venv = ElasticArmVectorEnv(2, scenario=path, t_max=4.0)
    assert venv.scenario == planar.replace(t_max=4.0)
    made = gym.make(ENV_ID, scenario=path).unwrapped
    assert made.scenario == planar
    copy = tmp_path / "mine.toml"
    planar.replace(name="mine").save(copy)
    assert ElasticArmEnv(scenario=copy).scenario.name == "mine"
    with pytest.raises(FileNotFoundError, match="no such scenario file"):
        ElasticArmEnv(scenario=tmp_path / "missing.toml")
    with pytest.raises(ValueError, match=r"^scenario: must be a preset name, a TOML path"):
        ElasticArmEnv(scenario=3)
