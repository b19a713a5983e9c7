"""The imitation stage of a training run (:mod:`planners.training`): DAgger with a tracking
expert (:func:`imitate`).

Expert demonstrations from many Init starts (the scenario's witness path through fixed
waypoints, or an OMPL geometric planner) give a reference ``xi_des(t)`` and its signal
``v_des = q_des'''' - K xi_des``. The expert's action at any state ``xi`` at period ``k`` of its
episode is ``v_des[k] + G (xi_des[k] - xi)``, with ``G`` (:func:`tracking_gain`) chosen so that
the error dynamics ``e'''' = (K - G) e`` have the poles ``tracking_poles``: it is the open-loop
signal on the nominal and pulls a drifted state back onto it. The first round rolls the expert
out (Gaussian action noise ``action_noise``), later rounds roll the current policy out; every
visited state is labelled with the expert's action (scaled to ``[-1, 1]``), the data set is
aggregated and the policy's deterministic action (``policy._predict``: the Gaussian mean for PPO,
the tanh-squashed mean for SAC, the actor for TD3) is regressed onto the labels (mean squared
error, Adam). Pure behaviour cloning of the open-loop signal fails here: the design's ``K`` has a
lightly damped pair of poles, so a small regression error drifts and rings into an obstacle.
"""

from __future__ import annotations

import copy
import logging
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ej_gym.task.scenario import Scenario
from planners.policy import check_spaces
from planners.training_config import ImitationConfig

__all__ = ["imitate", "is_actor_parameter", "tracking_gain"]

_LOG = logging.getLogger(__name__)


def tracking_gain(K: np.ndarray, poles: tuple[float, ...]) -> np.ndarray:
    """``G`` (N, 4) such that ``e'''' = (K - G) e`` has the characteristic polynomial with roots
    ``poles`` on every link (``K`` (N, 4): the design's gains on ``(q, dq, ddq, dddq)``)."""
    c = np.poly(np.asarray(poles, dtype=np.float64)).real  # 1, c3, c2, c1, c0
    k_track = -np.array([c[4], c[3], c[2], c[1]])
    return np.asarray(K, dtype=np.float64) - k_track[None, :]


class _Expert:
    """Expert demonstrations from Init starts: the reference ``xi_des`` and signal ``v_des``."""

    def __init__(self, scenario: Scenario, config: ImitationConfig) -> None:
        from ej_gym.model.simulate import closed_loop

        self.scenario = scenario
        self.config = config
        self.loop = closed_loop(scenario.design, scenario.control_period)
        if config.expert == "witness":
            from ej_gym.demonstrators.protocol import WaypointDemonstrator
            from ej_gym.demonstrators.waypoints import witness_waypoints

            self.demonstrator: Any = WaypointDemonstrator(scenario, witness_waypoints(scenario))
        else:
            from planners.ompl_geometric import OMPLDemonstrator

            self.demonstrator = OMPLDemonstrator(
                scenario, planner=config.expert, time_limit=config.plan_time, inflation=0.06
            )

    def demonstrations(
        self, count: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x0 (B, 4N), v_des (B, T, N), xi_des (B, T + 1, 4N))`` from up to ``count`` random
        Init starts (starts the expert fails from are dropped)."""
        sc = self.scenario
        init = sc.init
        x0s, vs, xis = [], [], []
        for _ in range(count):
            q = rng.uniform(init.q_low, init.q_high)
            dq = None
            if init.dq_low is not None and init.dq_high is not None:  # a velocity box
                dq = rng.uniform(init.dq_low, init.dq_high)
            x0 = sc.initial_state(q, dq)
            demo = self.demonstrator.demonstrate(x0, rng)
            if demo is None:
                continue
            x0s.append(x0)
            vs.append(demo.v)
            xis.append(self.loop.rollout(sc.dynamics.xi(x0), demo.v))
        if not x0s:
            raise ValueError(f"imitation: the {self.config.expert} expert failed from every start")
        return np.array(x0s), np.array(vs), np.array(xis)


def _collect(
    policy: Any,
    expert: _Expert,
    gain: np.ndarray,
    rng: np.random.Generator,
    use_policy: bool,
    action_noise: float,
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """One DAgger round: roll the expert (or the policy) out from new starts in B arms at once
    (:class:`~ej_gym.envs.core.ArmTask`, the env's kernel) and label every visited state
    (until a collision) with the expert's normalised action. ``(obs, labels, n_demos,
    env_steps)``, ``env_steps`` the transitions simulated (every arm, every period)."""
    import torch

    from ej_gym.envs.core import ArmTask

    sc = expert.scenario
    n = sc.n_links
    scale = np.broadcast_to(np.asarray(sc.action_scale, dtype=np.float64), (n,))
    x0, v_des, xi_des = expert.demonstrations(expert.config.starts_per_round, rng)
    b, steps = v_des.shape[0], v_des.shape[1]
    task = ArmTask(sc, b, track_torque=False)
    task.reset_rows(np.arange(b), x0)
    obs = np.empty((steps, b, task.obs.shape[1]), dtype=np.float32)
    labels = np.empty((steps, b, n), dtype=np.float32)
    alive = np.ones((steps, b), dtype=bool)
    ok = np.ones(b, dtype=bool)
    for k in range(steps):
        err = xi_des[:, k] - task.xi  # (B, 4N)
        a_exp = v_des[:, k] + np.einsum("jn,bjn->bn", gain.T, err.reshape(b, 4, n))
        a_exp = a_exp / scale
        obs[k] = task.obs
        labels[k] = a_exp
        alive[k] = ok
        if use_policy:
            with torch.no_grad():
                act = policy._predict(torch.as_tensor(task.obs), deterministic=True)
            act = act.numpy().astype(np.float64)
        else:
            act = a_exp + action_noise * rng.standard_normal(a_exp.shape)
        task.step_raw(np.ascontiguousarray(np.clip(act, -1.0, 1.0)))
        ok &= ~task.collision
    return obs[alive], labels[alive], b, b * steps


def imitate(
    model: Any,
    scenario: Scenario,
    config: ImitationConfig,
    *,
    seed: int = 0,
    evaluate: Callable[[int, int], Any] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = _LOG.info,
) -> dict[str, Any]:
    """DAgger imitation of the tracking expert into ``model``'s policy (module docstring).

    Args:
        model: an SB3 model (PPO, SAC or TD3); its policy is trained in place (for TD3 the
            target actor is synchronised afterwards).
        scenario: the task.
        config: the settings.
        seed: seed of the starts, the noise and the minibatch order.
        evaluate: called as ``evaluate(round, env_steps)`` after every round (``env_steps``:
            the environment steps the rounds so far simulated); when it returns
            a score (a tuple, larger is better) the policy of the best-scoring round is kept at
            the end (model selection on the evaluation episodes, like SB3's ``EvalCallback``
            best model; the final evaluation uses other episodes).
        progress: show a tqdm bar over the rounds (only when stderr is a terminal).
        log: where one line per round goes (default: this module's logger, level INFO).

    Returns:
        ``{"samples", "env_steps", "demonstrations", "final_loss", "wall_time", "rounds",
        "selected_round"}`` (1-based).
    """
    import torch
    from tqdm import tqdm

    check_spaces(model, scenario)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(seed))
    expert = _Expert(scenario, config)
    gain = tracking_gain(scenario.design.K, config.tracking_poles)
    policy = model.policy
    policy.set_training_mode(True)
    params = [p for name, p in policy.named_parameters() if is_actor_parameter(model, name)]
    opt = torch.optim.Adam(params, lr=config.learning_rate)
    data_obs: list[Any] = []
    data_act: list[Any] = []
    samples_seen = 0
    env_steps = 0
    demos = 0
    loss_value = math.nan
    best: tuple[tuple[float, ...], int, dict[str, Any]] | None = None
    bar = tqdm(range(config.rounds), desc="imitation", unit="round",
               disable=not (progress and sys.stderr.isatty()))  # fmt: skip
    for r in bar:
        obs, act, b, simulated = _collect(policy, expert, gain, rng, r > 0, config.action_noise)
        demos += b
        env_steps += simulated
        data_obs.append(torch.as_tensor(obs))
        data_act.append(torch.as_tensor(act))
        all_obs = torch.cat(data_obs)
        all_act = torch.cat(data_act)
        m = all_obs.shape[0]
        bs = min(config.batch_size, m)
        total, batches = 0.0, 0
        for _ in range(config.epochs):
            perm = torch.randperm(m, generator=gen)
            for j in range(0, m - bs + 1, bs):
                idx = perm[j : j + bs]
                pred = policy._predict(all_obs[idx], deterministic=True)
                loss = torch.mean((pred - all_act[idx]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach())
                batches += 1
            samples_seen += m
        for group in opt.param_groups:
            group["lr"] *= config.lr_decay
        loss_value = total / max(batches, 1)
        log(f"  imitation round {r + 1}/{config.rounds}: {b} demonstrations, data set {m} "
            f"samples, loss {loss_value:.3g} ({time.perf_counter() - t0:.1f} s)")  # fmt: skip
        policy.set_training_mode(False)
        if evaluate is not None:
            score = evaluate(r, env_steps)
            if score is not None and (best is None or tuple(score) > best[0]):
                best = (tuple(score), r, copy.deepcopy(policy.state_dict()))
        policy.set_training_mode(True)
    bar.close()
    policy.set_training_mode(False)
    selected = config.rounds - 1
    if best is not None:
        selected = best[1]
        policy.load_state_dict(best[2])
        log(f"  imitation: keeping the policy of round {selected + 1} (best evaluation)")
    if hasattr(policy, "actor_target"):
        policy.actor_target.load_state_dict(policy.actor.state_dict())
    return {
        "samples": int(all_obs.shape[0]),
        "env_steps": int(env_steps),
        "demonstrations": demos,
        "final_loss": loss_value,
        "wall_time": time.perf_counter() - t0,
        "rounds": config.rounds,
        "selected_round": selected + 1,
    }


def is_actor_parameter(model: Any, name: str) -> bool:
    """Whether a policy parameter shapes the deterministic action (not the critic/value net)."""
    if name.startswith(("critic", "value_net", "mlp_extractor.value_net")):
        return False
    return not name.startswith("actor_target")
