"""PolicyDemonstrator: loading and checking policies, the shipped paper-5r policy's certified
demonstration and its soundness (states in the ball under the same recorded v), pickling, and
the ``sb3`` demonstrator of ``ej-gym synthesize``."""

from __future__ import annotations

import pickle
import zipfile

import numba
import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the rl extra (SB3, torch) is not installed")

import torch

from ej_gym.certificates.falsify import psi_sphere
from ej_gym.coverage import make_coverage
from ej_gym.model.simulate import ExactClosedLoop
from ej_gym.task.scenario import load_scenario
from planners.policy import (
    PolicyDemonstrator,
    algorithm_of,
    load_policy,
    policy_rollouts,
    shipped_policy_path,
)

# one numba thread for the batched kernels, set at run time: changing NUMBA_NUM_THREADS in the
# environment after numba has read it raises at the next compilation once threads are running
numba.set_num_threads(1)
torch.set_num_threads(1)
CHECK_SAMPLES = 8


@pytest.fixture(scope="module")
def shipped(paper):
    return PolicyDemonstrator(shipped_policy_path(paper), paper)


@pytest.fixture(scope="module")
def centre_demo(paper, shipped):
    x0 = make_coverage("boxes", paper).initial_state(paper.init.center)
    demo = shipped.demonstrate(x0, np.random.default_rng(0))
    assert demo is not None, shipped.last_failure
    return demo


def test_shipped_policy_loads_and_is_ppo(paper):
    path = shipped_policy_path("paper-5r")
    assert path.is_file() and path.stat().st_size < 2_000_000
    assert algorithm_of(path) == "ppo"
    model = load_policy(path, paper)
    assert model.observation_space.shape == (5 * 5 + 6,)


def test_shipped_policy_demonstrates_from_the_init_centre(paper, centre_demo):
    from ej_gym.certificates.rollout import certify_rollout

    demo = centre_demo
    assert demo.v.shape == (paper.max_steps, paper.n_links)  # the full horizon, no padding
    assert np.max(np.abs(demo.v)) <= np.max(paper.action_scale) * (1 + 1e-12)
    assert demo.stats["episode_success"] and demo.stats["delta"] > 0
    assert demo.stats["planner"] == "sb3-ppo"
    cert = certify_rollout(paper, demo.x0, demo.v, trajectory=demo.trajectory)
    assert cert.valid and cert.delta == pytest.approx(demo.stats["delta"])
    # the env's trajectory is the exact closed loop under the recorded v
    xi = ExactClosedLoop(paper.design, paper.control_period).rollout(demo.trajectory[0], demo.v)
    np.testing.assert_allclose(xi, demo.trajectory, atol=1e-9)


@pytest.mark.parametrize("rest", [False, True], ids=["full-xi", "rest-slice"])
def test_states_in_the_policy_ball_are_valid_under_the_same_v(paper, centre_demo, rest):
    """Soundness sampled as in tests/ej_gym/certificates/test_certify.py: 400 states in the
    certified ball (half on its boundary) under the recorded signal, open loop, in the exact closed
    loop."""
    from ej_gym.certificates.rollout import certify_rollout

    cert = certify_rollout(paper, centre_demo.x0, centre_demo.v)
    design = cert.design
    rng = np.random.default_rng(3 if rest else 4)
    boundary = psi_sphere(design, rng, 200, cert.delta, rest=rest)
    inner = psi_sphere(design, rng, 200, cert.delta, rest=rest) * rng.uniform(0, 1, (200, 1))
    xi0s = cert.xi0 + np.concatenate([boundary, inner])
    assert np.all(design.psi(xi0s, cert.xi0) <= cert.delta * (1 + 1e-12))
    traj = ExactClosedLoop(design, cert.dt, CHECK_SAMPLES).rollout(xi0s, cert.v)
    times = cert.dt * np.arange(traj.shape[0]) / CHECK_SAMPLES
    q = traj[..., : paper.n_links]
    upto = times <= cert.arrival_time + 1e-12
    clear = paper.link_clearances(q[upto]).min(axis=(0, 2))
    margin = paper.goal_margin(q[int(np.argmin(np.abs(times - cert.arrival_time)))])
    assert np.all(clear > 0), f"min clearance {clear.min():.3e}"
    assert np.all(margin >= 0), f"min goal margin {margin.min():.3e}"


def test_demonstrator_pickles_by_path_and_by_model(paper, shipped, centre_demo):
    clone = pickle.loads(pickle.dumps(shipped))
    assert clone._model is None and clone.path == shipped.path  # loads lazily
    again = clone.demonstrate(centre_demo.x0, np.random.default_rng(1))
    np.testing.assert_array_equal(again.v, centre_demo.v)  # deterministic
    in_memory = PolicyDemonstrator(shipped.model, paper)
    blob = pickle.dumps(in_memory)
    assert len(blob) < 3_000_000
    other = pickle.loads(blob)
    assert other.path is None
    np.testing.assert_array_equal(
        other.demonstrate(centre_demo.x0, np.random.default_rng(2)).v, centre_demo.v
    )


def test_policy_rollouts_match_single_env_episodes(paper, shipped):
    """The lockstep batch gives the episodes a plain env loop gives (same seeds, same ends)."""
    import gymnasium as gym

    ro = policy_rollouts(shipped.model, paper, n_episodes=3, seed=7)
    for i in range(3):
        env = gym.make("ej_gym/ElasticArm-v0", scenario=paper)
        obs, _ = env.reset(seed=7 + i)
        np.testing.assert_allclose(env.unwrapped.state, ro.x0[i])
        for k in range(paper.max_steps):
            action, _ = shipped.model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            # float32 network: a batch of 3 and a batch of 1 round differently (~1e-6 relative)
            np.testing.assert_allclose(info["v"], ro.v[i, k], rtol=1e-5, atol=1e-2)
            if term or trunc:
                break
        assert k + 1 == ro.episode_length[i]
        assert bool(term and info["in_goal"]) == bool(ro.success[i])


def test_untrained_policy_fails_with_a_reason(paper):
    import gymnasium as gym
    from stable_baselines3 import TD3

    env = gym.make("ej_gym/ElasticArm-v0", scenario=paper)
    model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0, buffer_size=10)
    with torch.no_grad():  # a policy that pushes every joint to +1: collides or misses the Goal
        model.policy.actor.mu[-2].bias.fill_(5.0)
    demo = PolicyDemonstrator(model, paper)
    x0 = paper.rest_state(paper.init.center)
    assert demo.demonstrate(x0, np.random.default_rng(0)) is None
    assert "collides" in demo.last_failure or "misses the Goal" in demo.last_failure


def test_errors_name_the_file_and_the_shape(paper, tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        PolicyDemonstrator(tmp_path / "missing.zip", paper)
    bad = tmp_path / "corrupt.zip"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="corrupt"):
        PolicyDemonstrator(bad, paper)
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as zf:
        zf.writestr("data", '{"policy_class": {"__module__": "sb3_contrib.qrdqn.policies"}}')
    with pytest.raises(ValueError, match="supported"):
        algorithm_of(other)
    with pytest.raises(ValueError, match="another scenario"):
        PolicyDemonstrator(shipped_policy_path(paper), load_scenario("planar-2r"))
    with pytest.raises(ValueError, match="no shipped policy"):
        shipped_policy_path("planar-3r")
    with pytest.raises(ValueError, match="x0"):
        PolicyDemonstrator(shipped_policy_path(paper), paper).demonstrate(
            np.zeros(3), np.random.default_rng(0)
        )


def test_cli_sb3_demonstrator(paper):
    from ej_gym.cli import DEMONSTRATORS, make_demonstrator

    assert "sb3[:PATH]" in DEMONSTRATORS
    demo, description = make_demonstrator("sb3", paper)
    assert isinstance(demo, PolicyDemonstrator) and "PPO" in description
    demo, _ = make_demonstrator(f"sb3:{shipped_policy_path(paper)}", paper)
    assert demo.path == str(shipped_policy_path(paper))
    with pytest.raises(ValueError, match="no such file"):
        make_demonstrator("sb3:/nonexistent/policy.zip", paper)


@pytest.mark.slow
def test_synthesis_with_the_policy_demonstrator(paper, shipped):
    """Two rounds of the synthesis loop with policy demonstrations certify balls."""
    from ej_gym.synthesis import synthesize

    ctrl, report = synthesize(
        paper, shipped, max_demonstrations=4, seed=0, executor="local", workers=2,
        progress=False,
    )  # fmt: skip
    assert report.n_successes >= 3 and len(ctrl) == report.n_successes


@pytest.mark.parametrize(
    "name", ["paper-5r-ppo-scratch.zip", "paper-5r-ppo-dwell.zip", "paper-5r-td3-scratch.zip"]
)
def test_scratch_policy_reaches_the_goal_through_its_servo(paper, name):
    """The PPO policies trained from scratch in JointVelocityAction (and the certificate-aware
    continuation) record their wrapper, and applied through the servo (policy_rollouts) they
    reach the Goal without a collision from Init starts in exact mode; their demonstrations
    certify."""
    from pathlib import Path

    from planners.policy import action_wrapper_of

    path = Path(shipped_policy_path(paper)).with_name(name)
    assert path.is_file() and path.stat().st_size < 2_000_000
    model = load_policy(path, paper)
    assert action_wrapper_of(model)["name"] == "JointVelocityAction"
    ro = policy_rollouts(model, paper, n_episodes=6, seed=500)
    assert ro.success.all() and not ro.collided.any()
    demo = PolicyDemonstrator(path, paper).demonstrate(ro.x0[0], np.random.default_rng(0))
    assert demo is not None and demo.stats["episode_success"] and demo.stats["delta"] > 0
    # the servo's v, as the rollouts apply it (one episode: torch rounds a batch of one alike)
    np.testing.assert_array_equal(demo.v, policy_rollouts(model, paper, ro.x0[:1]).v[0])


@pytest.mark.parametrize(
    ("name", "env_id"),
    [
        ("paper-5r-ppo.zip", "ej_gym/ElasticArm-v0"),
        ("paper-5r-ppo-scratch.zip", "ej_gym/ElasticArmJointVelocity-v0"),
        ("paper-5r-ppo-dwell.zip", "ej_gym/ElasticArmJointVelocity-v0"),
        ("paper-5r-td3-scratch.zip", "ej_gym/ElasticArmJointVelocity-v0"),
    ],
)
def test_every_shipped_policy_names_its_env_id(name, env_id):
    """SB3's own loader gives the env id the policy was trained on (read from the file's data
    without unpickling anything, too), consistent with its action wrapper record."""
    import json

    from planners.policy import POLICY_DIR, action_wrapper_of, algorithm_class, env_id_of

    path = POLICY_DIR / name
    with zipfile.ZipFile(path) as zf:
        assert json.loads(zf.read("data"))["env_id"] == env_id
    model = algorithm_class(algorithm_of(path)).load(str(path), device="cpu")
    assert model.env_id == env_id == env_id_of(model)
    assert (action_wrapper_of(model) is None) == (env_id == "ej_gym/ElasticArm-v0")


def test_the_standard_loaders_get_the_joint_velocity_policy_right(paper):
    """A policy trained through JointVelocityAction, loaded with SB3's own TD3.load and run in
    gymnasium.make(model.env_id): it reaches the Goal (in ej_gym/ElasticArm-v0 its targets would
    be read as the input v)."""
    import gymnasium as gym
    from stable_baselines3 import TD3

    import ej_gym  # noqa: F401  (registers the envs)
    from planners.policy import POLICY_DIR

    model = TD3.load(str(POLICY_DIR / "paper-5r-td3-scratch.zip"), device="cpu")
    env = gym.make(model.env_id, scenario=paper)
    reached = 0
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
        reached += bool(terminated and info["in_goal"] and not info["collision"])
    env.close()
    assert reached == 2


def test_a_policy_file_that_contradicts_itself_is_refused(paper, tmp_path):
    """A file naming the raw env while recording the joint-velocity wrapper (or an env that is
    not ours) is refused by our loader instead of acting with the wrong meaning."""
    import json

    from planners.policy import POLICY_DIR

    for env_id, match in (("ej_gym/ElasticArm-v0", "inconsistent"), ("CartPole-v1", "ej-gym")):
        src = POLICY_DIR / "paper-5r-ppo-scratch.zip"
        bad = tmp_path / f"bad-{env_id.replace('/', '-')}.zip"
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
            for info in zin.infolist():
                raw = zin.read(info.filename)
                if info.filename == "data":
                    data = json.loads(raw)
                    data["env_id"] = env_id
                    raw = json.dumps(data).encode()
                zout.writestr(info, raw, compress_type=info.compress_type)
        with pytest.raises(ValueError, match=match):
            load_policy(bad, paper)
