"""Train PPO (Stable-Baselines3) on ``ej_gym/ElasticArm-v0`` and certify what the policy does.

A policy's actions, recorded as a signal ``v(t)``, are certified like any demonstration: the
record from one initial state proves a ball of initial states that the same record steers to the
Goal. Training long enough to reach the Goal takes minutes (``ej-gym train`` and
``docs/agents.md`` have the recipe of the shipped policy); ``--test`` trains for a few hundred
steps only, to show the pieces::

    python examples/train_ppo.py --timesteps 200000 --out out/ppo-planar-2r
    python examples/train_ppo.py --test

Needs the ``rl`` extra (``pip install -e ".[rl]"``); without it the script says so and exits 0.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import ej_gym
from ej_gym.certificates.rollout import certify_rollout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="planar-2r", help="preset name or TOML file")
    parser.add_argument("--timesteps", type=int, default=50_000, help="training env steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="save the model (model.zip) here")
    parser.add_argument("--test", action="store_true", help="train for 256 steps only")
    args = parser.parse_args(argv)
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        print("Stable-Baselines3 is not installed (pip install -e '.[rl]'): nothing to do")
        return 0
    torch.set_num_threads(1)

    scenario = ej_gym.load_scenario(args.scenario)
    env = gym.make("ej_gym/ElasticArm-v0", scenario=scenario)
    n_steps = 128 if args.test else 2048
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=64, seed=args.seed, verbose=0)
    model.learn(total_timesteps=2 * n_steps if args.test else args.timesteps)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        model.save(Path(args.out) / "model.zip")
        print(f"wrote {Path(args.out) / 'model.zip'}")

    # one deterministic episode from the Init centre, its actions recorded as v (rad/s^4)
    obs, info = env.reset(seed=args.seed, options={"q0": scenario.init.center})
    x0 = env.unwrapped.state.copy()
    record, done = [], False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        record.append(info["v"])
        done = terminated or truncated
    env.close()
    print(
        f"episode: {len(record)} steps, reached the Goal: {info['in_goal']}, "
        f"collision: {info['collision']}"
    )
    cert = certify_rollout(scenario, x0, np.array(record))
    if cert.valid:
        print(f"the record certifies a ball of radius delta = {cert.delta:.4f}")
    else:
        print("the record certifies nothing (train longer: it must reach the Goal safely)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
