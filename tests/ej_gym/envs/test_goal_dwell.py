"""The goal_dwell option: an episode ends in the Goal only once the end-effector has settled."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ej_gym.envs import ElasticArmEnv
from ej_gym.task.scenario import load_scenario
from ej_gym.wrappers import CertifyRollouts
from tests.ej_gym.demos import witness_demo


class StubCoverage:
    def add(self, ball):
        pass


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-5r")


def _replay(env, x0, v):
    """Replay ``v`` from ``x0`` until the episode ends: (in_goal flags, success rewards, last
    info, terminated)."""
    env.reset(options={"x0": x0})
    flags, rewards = [], []
    scale = env.unwrapped.scenario.action_scale
    for vk in v:
        _, _, term, trunc, info = env.step((vk / scale).astype(np.float32))
        flags.append(info["in_goal"])
        rewards.append(info["reward_success"])
        if term or trunc:
            return np.array(flags), np.array(rewards), info, term
    return np.array(flags), np.array(rewards), info, False


def test_dwell_ends_the_episode_after_the_settling_periods(sc):
    x0, v = witness_demo(sc)
    # the reference: the same signal with a dwell longer than the rest of the horizon, so that
    # only t_max ends it; its in-goal flags predict where each dwell ends the episode
    ref, _, _, _ = _replay(ElasticArmEnv(sc, goal_dwell=sc.t_max - sc.control_period), x0, v)
    assert ref.sum() > 30  # the witness signal rests inside the Goal
    entry = int(np.argmax(ref))
    for dwell, periods in ((0.0, 1), (0.1, 6), (0.3, 16)):
        flags, success, _, term = _replay(ElasticArmEnv(sc, goal_dwell=dwell), x0, v)
        run = 0
        expected = None
        for k, f in enumerate(ref):
            run = run + 1 if f else 0
            if run >= periods:
                expected = k
                break
        assert expected is not None and expected >= entry + periods - 1
        assert term and len(flags) == expected + 1, (dwell, len(flags), expected)
        np.testing.assert_array_equal(flags, ref[: expected + 1])
        # the success bonus is paid at every period ending in the Goal
        np.testing.assert_array_equal(success, np.where(flags, 10.0, 0.0))
        assert flags[-periods:].all()
    assert ElasticArmEnv(sc, goal_dwell=0.3).unwrapped._task.goal_dwell_periods == 16


def test_dwell_certifies_the_signal_inside_the_goal(sc):
    x0, v = witness_demo(sc)
    deltas = {}
    for dwell in (0.0, 0.5):
        env = CertifyRollouts(ElasticArmEnv(sc, goal_dwell=dwell), coverage=StubCoverage())
        _, _, info, term = _replay(env, x0, v)
        assert term and info["certificate"]["valid"]
        deltas[dwell] = info["certificate"]["delta_goal"]
    # measured: delta_goal 0.024 on entry, 0.081 after 0.5 s of dwell
    assert deltas[0.5] > 1.5 * deltas[0.0]  # settled deeper in the Goal: more goal margin


def test_vector_env_agrees_and_bad_dwell_is_rejected(sc):
    venv = gym.make_vec(
        "ej_gym/ElasticArm-v0", num_envs=2, vectorization_mode="vector_entry_point",
        scenario=sc, goal_dwell=0.1,
    )  # fmt: skip
    x0, v = witness_demo(sc)
    venv.reset(options={"x0": np.stack([x0, x0])})
    single = ElasticArmEnv(sc, goal_dwell=0.1)
    single.reset(options={"x0": x0})
    scale = sc.action_scale
    for vk in v:
        a = (vk / scale).astype(np.float32)
        _, _, vterm, _, _ = venv.step(np.stack([a, a]))
        _, _, term, _, _ = single.step(a)
        assert vterm[0] == vterm[1] == term
        if term:
            break
    assert term
    for bad in (-0.1, float("nan"), sc.t_max, True):
        with pytest.raises(ValueError, match="goal_dwell"):
            ElasticArmEnv(sc, goal_dwell=bad)


def test_certificate_reward_is_paid_at_the_end_by_certify_rollouts(sc):
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.envs.core import CERTIFICATE_DELTA_FLOOR, RewardWeights, certificate_reward

    x0, v = witness_demo(sc)
    returns = {}
    for weight in (0.0, 2.0):
        env = CertifyRollouts(
            ElasticArmEnv(sc, goal_dwell=0.5, reward_weights={"certificate": weight}),
            coverage=StubCoverage(),
        )
        env.reset(options={"x0": x0})
        total, applied = 0.0, []
        for vk in v:
            _, r, term, trunc, info = env.step((vk / sc.action_scale).astype(np.float32))
            total += r
            applied.append(info["v"])
            if not (term or trunc):
                assert "reward_certificate" not in info
            else:
                break
        returns[weight] = total
        cert = certify_rollout(sc, x0, np.array(applied))
        assert cert.valid and cert.delta > CERTIFICATE_DELTA_FLOOR
        if weight > 0:
            expected = weight * np.log(cert.delta / CERTIFICATE_DELTA_FLOOR)
            assert info["reward_certificate"] == pytest.approx(expected, rel=1e-12)
            assert returns[2.0] - returns[0.0] == pytest.approx(expected, rel=1e-9)
        else:
            assert "reward_certificate" not in info
    w = RewardWeights(certificate=1.0)
    assert certificate_reward(w, False, 0.5) == 0.0
    assert certificate_reward(w, True, 0.5 * CERTIFICATE_DELTA_FLOOR) == 0.0
    with pytest.raises(ValueError, match="certificate"):
        RewardWeights(certificate=-1.0)
