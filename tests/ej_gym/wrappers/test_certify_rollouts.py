"""CertifyRollouts: certificates of recorded episodes, coverage and the controller it builds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.envs import ElasticArmEnv
from ej_gym.task.scenario import load_scenario
from ej_gym.wrappers import CertifyRollouts
from tests.ej_gym.demos import witness_demo

SUMMARY_KEYS = {"valid", "delta", "delta_goal", "delta_unsafe", "x0"}


class StubCoverage:
    """Records the balls it is given (the wrapper only needs ``add``)."""

    def __init__(self, scenario=None, design=None):
        self.scenario = scenario
        self.design = design
        self.balls = []

    def add(self, ball):
        assert isinstance(ball, CertifiedBall)
        self.balls.append(ball)


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-5r")


@pytest.fixture(scope="module")
def demo(sc):
    return witness_demo(sc)


def _replay(env, x0, v):
    """Reset at x0, apply v / action_scale until the episode ends; the infos of every step."""
    scale = env.unwrapped.scenario.action_scale
    env.reset(options={"x0": x0})
    infos = []
    for k in range(v.shape[0]):
        _, _, terminated, truncated, info = env.step(v[k] / scale)
        infos.append(info)
        if terminated or truncated:
            break
    return infos


def test_wrapper_certifies_the_replayed_demo(sc, demo):
    x0, v = demo
    cov = StubCoverage(sc, sc.design)
    env = CertifyRollouts(ElasticArmEnv(sc), coverage=cov)
    assert env.observation_space == env.env.observation_space
    assert env.action_space == env.env.action_space
    assert env.coverage is cov and isinstance(env.controller, CertifiedController)
    infos = _replay(env, x0, v)
    assert all("certificate" not in i for i in infos[:-1])
    last = infos[-1]
    assert last["in_goal"] and not last["collision"]
    summary = last["certificate"]
    assert SUMMARY_KEYS <= set(summary)
    assert summary["valid"] and summary["delta"] > 0
    # equals certify_rollout on the recorded (x0, v) directly
    v_rec = np.array([i["v"] for i in infos])
    assert np.allclose(v_rec, v[: len(infos)], rtol=0, atol=1e-9)
    x0_rec = np.array(summary["x0"])
    assert np.allclose(x0_rec, x0, rtol=0, atol=1e-12)
    direct = certify_rollout(sc, x0_rec, v_rec)
    assert direct.summary() == summary
    assert env.last_certificate is not None and np.array_equal(env.last_certificate.v, v_rec)
    # bookkeeping and the ball
    assert env.certificates == 1 and env.valid_count == 1 and len(env.certificate_queue) == 1
    assert env.certificate_queue[0] is summary
    assert len(cov.balls) == 1 and len(env.controller) == 1
    ball = cov.balls[0]
    assert ball is env.controller.balls[0]
    assert ball.delta == summary["delta"] and np.array_equal(ball.v, v_rec)
    # coverage grows with a second episode (another start inside Init)
    start = sc.init.center + 0.3 * sc.init.half_widths
    x1, v1 = witness_demo(sc, start)
    infos = _replay(env, x1, v1)
    assert infos[-1]["certificate"]["valid"]
    assert len(cov.balls) == 2 and len(env.controller) == 2 and env.certificates == 2
    assert env.controller.covers(x1) and env.controller.select(x1) == 1


def test_recorded_ball_replays_bit_exactly(sc, demo):
    """A ball recorded from the env replays to the same applied v, bit for bit, and the replay
    from states inside it reaches the goal."""
    x0, v = demo
    env = CertifyRollouts(ElasticArmEnv(sc), coverage=StubCoverage())
    _replay(env, x0, v)
    ctl = env.controller
    ball = ctl.balls[0]
    pol = ctl.policy(ball.x0)
    env.reset(options={"x0": ball.x0})
    for k in range(pol.steps):
        _, _, term, trunc, info = env.step(pol.action(k))
        assert np.array_equal(info["v"], ball.v[k])
        if term or trunc:
            break
    assert k == pol.steps - 1 and info["in_goal"] and info["certificate"]["valid"]
    # a replay through the wrapper is itself certified again (same x0, same v)
    assert info["certificate"] == env.certificate_queue[0]
    rng = np.random.default_rng(7)
    n = sc.n_links
    p11 = sc.design.P[:, 0, 0]
    base = ElasticArmEnv(sc)
    for _ in range(10):
        z = rng.standard_normal(n)
        z /= np.linalg.norm(z)
        q = ball.x0[:n] + 0.999 * ball.delta * rng.uniform() ** (1 / n) * z / np.sqrt(p11)
        res = ctl.run(base, sc.rest_state(q))
        assert res.reached_goal and not res.collided


def test_random_actions_collide_and_give_no_ball(sc):
    cov = StubCoverage()
    env = CertifyRollouts(ElasticArmEnv(sc), coverage=cov)
    env.action_space.seed(0)
    env.reset(seed=0)
    info = {}
    for _ in range(sc.max_steps):
        _, _, term, trunc, info = env.step(np.sign(env.action_space.sample()))
        if term or trunc:
            break
    assert info["collision"]
    cert = info["certificate"]
    assert cert["valid"] is False and cert["delta"] == 0.0
    assert env.certificates == 1 and env.valid_count == 0
    assert cov.balls == [] and len(env.controller) == 0


def test_per_link_and_samples_per_period(sc, demo):
    x0, v = demo
    env = CertifyRollouts(
        ElasticArmEnv(sc), coverage=StubCoverage(), per_link=True, samples_per_period=4
    )
    infos = _replay(env, x0, v)
    summary = infos[-1]["certificate"]
    assert summary["valid"] and len(summary["deltas"]) == sc.n_links
    assert env.last_certificate.samples_per_period == 4
    assert env.controller.balls[0].deltas is not None


def test_truncated_episode_is_certified(sc, demo):
    """Truncation (t_max) ends an episode too: a zero signal from rest never reaches the goal."""
    x0, _ = demo
    env = CertifyRollouts(ElasticArmEnv(sc), coverage=StubCoverage(), buffer_length=2)
    for _ in range(3):
        env.reset(options={"x0": x0})
        steps = 0
        while True:
            _, _, term, trunc, info = env.step(np.zeros(sc.n_links))
            steps += 1
            if term or trunc:
                break
        assert trunc and not term and steps == sc.max_steps
        assert info["certificate"]["valid"] is False
    assert env.certificates == 3 and len(env.certificate_queue) == 2  # buffer_length


def test_plant_mode_still_certifies(sc, demo):
    x0, v = demo
    env = CertifyRollouts(ElasticArmEnv(sc, simulation="plant"), coverage=StubCoverage())
    infos = _replay(env, x0, v)
    assert infos[-1]["certificate"]["valid"]
    assert np.allclose(infos[-1]["certificate"]["x0"], x0)


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_gym_make_and_check_env(sc):
    env = CertifyRollouts(gym.make("ej_gym/ElasticArm-v0", scenario=sc), coverage=StubCoverage())
    check_env(env, skip_render_check=True)
    assert env.spec is not None
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)


def test_rejects_bad_arguments(sc):
    with pytest.raises(ValueError, match="ElasticArmEnv"):
        CertifyRollouts(gym.make("CartPole-v1"), coverage=StubCoverage())
    with pytest.raises(ValueError, match="samples_per_period"):
        CertifyRollouts(ElasticArmEnv(sc), coverage=StubCoverage(), samples_per_period=0)
    with pytest.raises(ValueError, match="another scenario"):
        CertifyRollouts(ElasticArmEnv(sc), coverage=StubCoverage(load_scenario("planar-2r")))
    with pytest.raises(ValueError, match="add"):
        CertifyRollouts(ElasticArmEnv(sc), coverage=object())


def test_default_coverage_grows(sc, demo):
    from ej_gym.coverage.base import Coverage

    x0, v = demo
    env = CertifyRollouts(ElasticArmEnv(sc))
    cov = env.coverage
    assert isinstance(cov, Coverage)
    assert cov.scenario is sc and cov.design == sc.design
    n = sc.n_links
    start = sc.init.center + 0.5 * sc.init.half_widths * np.array([1, -1, 1, -1, 1])
    x1, v1 = witness_demo(sc, start)
    assert cov.certified_fraction() == 0.0 and not cov.contains(x0[:n])
    assert cov.report(100)["n_balls"] == 0
    est0 = cov.estimated_fraction(20_000, rng=0)
    assert est0.n_covered == 0
    infos = _replay(env, x0, v)
    assert infos[-1]["certificate"]["valid"]
    assert cov.report(100)["n_balls"] == 1
    assert cov.certified_fraction() > 0.0
    assert cov.contains(x0[:n]) and not cov.contains(x1[:n])
    infos = _replay(env, x1, v1)
    assert infos[-1]["certificate"]["valid"]
    assert cov.report(100)["n_balls"] == 2 and cov.contains(x1[:n])
    # the second (larger) ball is hit by uniform samples of Init: the estimate grows
    assert cov.estimated_fraction(20_000, rng=0).n_covered > est0.n_covered
    # membership agrees with the wrapper's controller
    pts = cov.sample(500, rng=1)
    states = sc.rest_state(pts)
    assert np.array_equal(cov.contains(pts), env.controller.covers(states))


def test_given_coverage_is_used(sc, demo):
    from ej_gym.coverage import make_coverage

    x0, v = demo
    cov = make_coverage("boxes", sc)
    env = CertifyRollouts(ElasticArmEnv(sc), coverage=cov)
    _replay(env, x0, v)
    assert env.coverage is cov and cov.contains(x0[: sc.n_links])
