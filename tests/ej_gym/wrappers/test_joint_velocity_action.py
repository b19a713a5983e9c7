"""JointVelocityAction: the velocity servo, its stability, and certificates of wrapped rollouts."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.envs import ElasticArmEnv
from ej_gym.task.scenario import load_scenario
from ej_gym.wrappers import CertifyRollouts, JointVelocityAction, velocity_servo_gains

ENV_ID = "ej_gym/ElasticArm-v0"
WRAPPER_WARNING = ".*different from the unwrapped version"  # check_env's note on any wrapper


class StubCoverage:
    def add(self, ball):
        pass


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-5r")


def test_servo_closed_loop_is_stable_in_discrete_time(sc):
    """Per link, xi_{k+1} = (Phi + Gamma F) xi_k + Gamma g u: one eigenvalue 1 (q integrates
    dq) and the others (the velocity dynamics) inside the unit circle, for the ZOH period."""
    F, g = velocity_servo_gains(sc.design, sc.control_period, 8.0)
    np.testing.assert_allclose(g, 512.0, rtol=0.05)  # p^3, corrected for the hold
    phi, gamma = sc.design.discretize(sc.control_period)
    for i in range(sc.n_links):
        closed = phi[i] + np.outer(gamma[i], F[i])
        mags = np.sort(np.abs(np.linalg.eigvals(closed)))
        assert mags[-1] == pytest.approx(1.0, abs=1e-9)
        # sampled feedback held over the period moves the poles from exp(-8 dt) = 0.85 to about
        # 0.90: slower, still well inside the unit circle
        assert mags[-2] < 0.92
        # continuous time: the velocity chain has the triple pole -8 (K cancels exactly)
        acl = np.zeros((4, 4))
        acl[:3, 1:] = np.eye(3)
        acl[3] = sc.design.K[i] + F[i]
        np.testing.assert_allclose(acl[3], [0.0, -512.0, -192.0, -24.0])
        # unit DC velocity gain of the sampled loop: simulate a long constant target
        xi = np.zeros(4)
        for _ in range(2000):
            xi = closed @ xi + gamma[i] * g[i] * 0.7
        assert xi[1] == pytest.approx(0.7, rel=1e-9)


def test_constant_target_is_tracked_and_zero_holds_rest():
    env = JointVelocityAction(ElasticArmEnv("planar-2r", obstacles=False, t_max=4.0))
    env.reset(seed=0)
    q_start = env.unwrapped.xi[:2].copy()
    for _ in range(20):
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_allclose(info["v"], -env.unwrapped.design.K[:, 0] * q_start, rtol=1e-14)
    np.testing.assert_allclose(env.unwrapped.xi[:2], q_start, atol=1e-12)  # still at rest
    target = np.array([0.5, -0.3], dtype=np.float32)
    speeds = []
    for _ in range(120):  # 2.4 s: the sampled servo's poles are at 0.90 per 0.02 s period
        _, _, term, trunc, info = env.step(target)
        speeds.append(env.unwrapped.xi[2:4].copy())
        assert not (term or trunc)
    u = target.astype(np.float64) * env.unwrapped.scenario.max_joint_speed
    np.testing.assert_array_equal(info["joint_velocity_target"], u)
    np.testing.assert_allclose(speeds[-1], u, rtol=1e-3)
    # a triple real pole: no overshoot of the target
    assert np.all(np.array(speeds)[:, 0] <= u[0] + 1e-9)
    assert np.all(np.array(speeds)[:, 1] >= u[1] - 1e-9)


@pytest.mark.parametrize("outside", [True, False], ids=["certify-outside", "certify-inside"])
@pytest.mark.parametrize("p", [8.0, 30.0])  # 30: the servo saturates at the action bounds
def test_applied_v_is_the_clipped_servo_input_and_certifies_as_recorded(sc, outside, p):
    """Both wrapper orders: the certificate of the wrapped episode is certify_rollout of the v
    the env applied, and that v is the servo's formula at the recorded states, clipped."""
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (sc.max_steps, sc.n_links)).astype(np.float32) * 0.3
    K = sc.design.K
    _, g = velocity_servo_gains(sc.design, sc.control_period, p)
    base = ElasticArmEnv(sc)
    if outside:
        env = CertifyRollouts(JointVelocityAction(base, servo_bandwidth=p), coverage=StubCoverage())
    else:
        env = JointVelocityAction(CertifyRollouts(base, coverage=StubCoverage()), servo_bandwidth=p)
    env.reset(seed=5)
    x0 = base.state
    vs, clipped = [], 0
    for a in actions:
        xi = base.xi
        q, dq, ddq, dddq = xi.reshape(4, sc.n_links)
        u = np.clip(a.astype(np.float64), -1, 1) * sc.max_joint_speed
        servo = (
            -(K[:, 0] * q + K[:, 1] * dq + K[:, 2] * ddq + K[:, 3] * dddq)
            - p**3 * dq - 3 * p**2 * ddq - 3 * p * dddq + g * u
        )  # fmt: skip
        expected = np.clip(servo, -sc.action_scale, sc.action_scale)
        clipped += int(np.any(np.abs(servo) > sc.action_scale))
        _, _, term, trunc, info = env.step(a)
        np.testing.assert_allclose(info["v"], expected, rtol=1e-12, atol=1e-9)
        vs.append(info["v"])
        if term or trunc:
            break
    assert "certificate" in info
    ref = certify_rollout(sc, x0, np.array(vs)).summary()
    got = info["certificate"]
    assert set(got) == set(ref)
    for key, value in ref.items():
        if isinstance(value, np.ndarray | list | tuple):
            np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(value))
        elif isinstance(value, float) and np.isnan(value):
            assert np.isnan(got[key])
        else:
            assert got[key] == value, key
    assert (clipped > 0) == (p > 10)


def test_gymnasium_and_sb3_check_env_without_warnings():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for make in (lambda: JointVelocityAction(gym.make(ENV_ID)),
                 lambda: JointVelocityAction(ElasticArmEnv(simulation="plant"))):  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.filterwarnings("ignore", message=WRAPPER_WARNING)
            check_env(make(), skip_render_check=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sb3_check_env(make(), warn=True)


def test_bad_arguments_and_actions(sc):
    with pytest.raises(ValueError, match="ElasticArmEnv"):
        JointVelocityAction(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="servo_bandwidth"):
        JointVelocityAction(ElasticArmEnv(sc), servo_bandwidth=0.0)
    with pytest.raises(ValueError, match="speed_fraction"):
        JointVelocityAction(ElasticArmEnv(sc), speed_fraction=1.5)
    env = JointVelocityAction(ElasticArmEnv(sc))
    env.reset(seed=0)
    before = env.unwrapped.xi
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(sc.n_links, np.nan))
    np.testing.assert_array_equal(env.unwrapped.xi, before)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (sc.n_links,), np.float32)


def test_vector_wrapper_equals_single_wrapped_envs():
    """Arm i of JointVelocityActionVector(ElasticArmVectorEnv) makes the transitions of a single
    env in JointVelocityAction given arm i's actions (until its episode ends)."""
    from ej_gym.envs import ElasticArmVectorEnv
    from ej_gym.wrappers import JointVelocityActionVector

    b = 4
    venv = JointVelocityActionVector(ElasticArmVectorEnv(b), servo_bandwidth=6.0)
    singles = [JointVelocityAction(ElasticArmEnv(), servo_bandwidth=6.0) for _ in range(b)]
    vobs, _ = venv.reset(seed=3)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(e.reset(seed=3 + i)[0], vobs[i])
    rng = np.random.default_rng(0)
    done = np.zeros(b, dtype=bool)
    for _ in range(40):
        acts = rng.uniform(-1, 1, (b, 5)).astype(np.float32)
        vobs, vr, vterm, vtrunc, vinfo = venv.step(acts)
        for i, e in enumerate(singles):
            if done[i]:
                continue
            o, r, term, trunc, info = e.step(acts[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r and vterm[i] == term and vtrunc[i] == trunc
            np.testing.assert_array_equal(vinfo["v"][i], info["v"])
            np.testing.assert_array_equal(
                vinfo["joint_velocity_target"][i], info["joint_velocity_target"]
            )
            done[i] = term or trunc
    assert vinfo["_joint_velocity_target"].shape == (b,)
    before = venv.unwrapped.task.xi.copy()
    with pytest.raises(ValueError, match="actions: must be finite"):
        venv.step(np.full((b, 5), np.nan))
    with pytest.raises(ValueError, match="actions: must have shape"):
        venv.step(np.zeros((b + 1, 5)))
    np.testing.assert_array_equal(venv.unwrapped.task.xi, before)
    with pytest.raises(ValueError, match="ElasticArmVectorEnv"):
        JointVelocityActionVector(gym.make_vec("CartPole-v1", num_envs=2))


def test_the_wrapped_task_has_its_own_env_id(sc):
    """ej_gym/ElasticArmJointVelocity-v0 is ElasticArm-v0 in JointVelocityAction (the same
    transitions for the same actions, the servo's keywords passed through), single and vector."""
    from ej_gym.wrappers.joint_velocity_action import (
        JOINT_VELOCITY_ENV_ID,
        JointVelocityActionVector,
    )

    assert JOINT_VELOCITY_ENV_ID in gym.registry
    made = gym.make(JOINT_VELOCITY_ENV_ID, scenario=sc, servo_bandwidth=6.0)
    by_hand = JointVelocityAction(ElasticArmEnv(scenario=sc), servo_bandwidth=6.0)
    assert made.unwrapped.spec.id == JOINT_VELOCITY_ENV_ID
    a, _ = made.reset(seed=3)
    b, _ = by_hand.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    for _ in range(20):
        action = rng.uniform(-1, 1, sc.n_links).astype(np.float32)
        oa, ra, ta, ua, ia = made.step(action)
        ob, rb, tb, ub, ib = by_hand.step(action)
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, ua) == (rb, tb, ub)
        np.testing.assert_array_equal(ia["v"], ib["v"])
    vec = gym.make_vec(JOINT_VELOCITY_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                       scenario=sc)  # fmt: skip
    assert isinstance(vec, JointVelocityActionVector)
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.zeros((2, sc.n_links)))
    assert info["joint_velocity_target"].shape == (2, sc.n_links)
    vec.close()
    made.close()
