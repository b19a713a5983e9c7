"""Train a Stable-Baselines3 agent (PPO, SAC, TD3) on ``ej_gym/ElasticArm-v0`` with a certified
evaluation: a thin wrapper of ``ej-gym train`` (:mod:`planners.training`).

    python scripts/train_agent.py --config planners/hyperparams/paper-5r.toml --out out/train
    python scripts/train_agent.py --algorithm sac --scenario planar-2r --timesteps 20000
    python scripts/train_agent.py --test    # smoke run in seconds (CI)
"""

from __future__ import annotations

import sys

from ej_gym.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["train", *sys.argv[1:]]))
