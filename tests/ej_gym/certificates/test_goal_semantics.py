"""One meaning of "reached the Goal": at the end of a control period, where the env checks it.

Every certified nominal of a small synthesis, and every corner of its boxes, replayed in
``ElasticArm-v0`` (exact and plant mode) and in the vector env, ends its episode in the Goal, with
no collision, by its set's arrival step; and the exact closed loop is in the Goal at that step.
At the Goal's edge: a nominal that passes through the Goal between two period ends (in it at a
sub-sample, outside at every period end) is not called arrived, and neither the env nor the
plant-mode verification calls it a success."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.falsify import plant_outcomes
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.certificates.sets import InitSliceBox
from ej_gym.demonstrators.registry import make
from ej_gym.envs import ElasticArmEnv
from ej_gym.model.simulate import closed_loop
from ej_gym.synthesis import synthesize
from ej_gym.task.geometry import DiskRegion
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.demos import witness_demo


@pytest.fixture(scope="module")
def run():
    sc = load_scenario("planar-2r")
    ctrl, _ = synthesize(sc, make("witness", sc), max_demonstrations=3, seed=4)
    assert len(ctrl) >= 2
    return sc, ctrl


def _arrivals(ball) -> list[int]:
    return [s.proof.arrival for s in ball.sets if not s.is_empty]


def _replay(env, policy, x0) -> tuple[int, bool, bool]:
    """(steps, in the Goal at the end, collided) of one episode from ``x0``."""
    _, info = env.reset(options={"x0": x0})
    step, collided = 0, False
    while True:
        _, _, term, trunc, info = env.step(policy.action(step))
        step += 1
        collided |= bool(info["collision"])
        if term or trunc:
            return step, bool(info["in_goal"]), collided


def _corners(ball):
    d = ball.box.shape[0]
    signs = ((np.arange(2**d)[:, None] >> np.arange(d)[None, :]) & 1) * 2.0 - 1.0
    return ball.xi0[:d] + signs * ball.box * (1.0 - 1e-9)


@pytest.mark.slow
def test_certified_nominals_and_box_corners_reach_the_goal_in_every_env(run):
    sc, ctrl = run
    n = sc.n_links
    starts, policies, deadlines = [], [], []
    for j, ball in enumerate(ctrl.balls):
        policy = ctrl.policy_for_ball(j)
        # the exact closed loop at every set's arrival step is in the Goal
        loop = closed_loop(sc.design, sc.control_period, 1)
        ends = loop.rollout(ball.xi0, ball.v)  # (steps + 1, 4N) at the period ends
        for k in _arrivals(ball):
            assert sc.goal_margin(ends[k, :n]) > 0, (j, k)
        starts.append(ball.x0)
        policies.append(policy)
        deadlines.append(min(_arrivals(ball)))
        box_k = ball.first(InitSliceBox).proof.arrival
        for corner in _corners(ball):
            starts.append(sc.initial_state(corner))
            policies.append(policy)
            deadlines.append(box_k)
    assert np.all(ctrl.covers(np.array(starts)))
    for simulation in ("exact", "plant"):
        env = ElasticArmEnv(sc, simulation=simulation)
        for x0, policy, deadline in zip(starts, policies, deadlines, strict=True):
            steps, in_goal, collided = _replay(env, policy, x0)
            assert in_goal and not collided and steps <= deadline, (simulation, steps, deadline)
        env.close()
    # the vector env, every start at once (each arm's actions from its own ball)
    venv = gym.make_vec("ej_gym/ElasticArm-v0", num_envs=len(starts), scenario=sc,
                        vectorization_mode="vector_entry_point")  # fmt: skip
    venv.reset(options={"x0": np.array(starts)})
    done = np.zeros(len(starts), dtype=bool)
    ended_in_goal = np.zeros(len(starts), dtype=bool)
    when = np.zeros(len(starts), dtype=int)
    for step in range(max(deadlines) + 1):
        actions = np.array([p.action(step) for p in policies])
        _, _, term, trunc, info = venv.step(actions)
        new = (term | trunc) & ~done
        ended_in_goal[new] = info["in_goal"][new] & ~info["collision"][new]
        when[new] = step + 1
        done |= term | trunc
        if done.all():
            break
    venv.close()
    assert done.all() and ended_in_goal.all() and np.all(when <= np.array(deadlines))


def test_a_nominal_in_the_goal_only_between_period_ends_has_not_arrived():
    base = load_scenario("planar-2r")
    x0, v = witness_demo(base)
    cert = certify_rollout(base, x0, v, box=False)
    s = cert.samples_per_period
    tips = base.end_effector(cert.nominal_xi[:, : base.n_links])  # (M, 2)
    ends = tips[s::s]
    # the sub-sample in the middle of a period where the tip moves fastest: far from every
    # period end's tip
    speed = np.linalg.norm(tips[s // 2 + s :: s] - tips[s // 2 :: s][:-1], axis=1)
    k = int(np.argmax(speed[: base.max_steps - 1]))
    m = k * s + s // 2
    gap = float(np.min(np.linalg.norm(ends - tips[m], axis=1)))
    assert gap > 1e-3
    edge = base.replace(goal=DiskRegion(tips[m], 0.5 * gap), name="edge")
    edge_cert = certify_rollout(edge, x0, v, per_link=True)
    # the sub-sample lies well inside the Goal, every period end outside it: not arrived
    assert edge.goal_margin(cert.nominal_xi[m, : base.n_links]) > 0.4 * gap
    assert np.all(edge.goal_margin(cert.nominal_xi[s::s, : base.n_links]) < 0)
    assert not edge_cert.valid and edge_cert.goal_time is None and edge_cert.box is None
    # the env and the plant-mode verification agree: never in the Goal
    env = ElasticArmEnv(edge, simulation="exact")
    policy = CertifiedController(base, balls=[cert.ball()]).policy_for_ball(0)
    _, in_goal, _ = _replay(env, policy, x0)
    assert not in_goal
    env.close()
    messages = {key: (lambda b, t, key=key: key) for key in
                ("collision", "signal", "nonfinite", "t_max")}  # fmt: skip
    ok, reasons = plant_outcomes(edge, edge.design, x0[None], [v], messages)
    assert not ok[0] and reasons[0] in ("signal", "t_max")
