"""Replay a saved certified controller in the env, with rendering, and write the frames as PNG.

A :class:`~ej_gym.certificates.controller.CertifiedController` covers an initial state with one of
its balls and replays that ball's certified signal open loop. This script loads one
(``controller.npz`` as ``ej-gym synthesize`` or ``ej-gym teach`` writes it; without ``--controller``
it certifies the witness demonstration first), replays it from a covered initial state in
``ej_gym/ElasticArm-v0`` with ``render_mode="rgb_array"``, and writes the last frame and a strip
of frames through the episode::

    ej-gym synthesize --out out/synthesize-paper-5r
    python examples/replay_controller.py --controller out/synthesize-paper-5r/controller.npz
    python examples/replay_controller.py --out out/replay     # the witness ball, paper-5r

Needs the ``render`` extra (pygame, matplotlib).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import ej_gym
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.waypoints import witness_demonstration
from ej_gym.synthesis import sample_covered_states


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default=None, help="a saved controller.npz")
    parser.add_argument("--scenario", default="paper-5r", help="without --controller")
    parser.add_argument("--seed", type=int, default=0, help="picks the covered initial state")
    parser.add_argument("--frames", type=int, default=6, help="frames in the strip")
    parser.add_argument("--size", type=int, default=480, help="frame size, pixels")
    parser.add_argument("--out", default="out/replay", help="output folder")
    parser.add_argument("--test", action="store_true", help="small frames (fast)")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if args.controller:
        controller = CertifiedController.load(args.controller)
    else:
        scenario = ej_gym.load_scenario(args.scenario)
        x0, v = witness_demonstration(scenario)
        controller = CertifiedController(scenario, balls=[certify_rollout(scenario, x0, v).ball()])
    scenario = controller.scenario
    states, _, balls = sample_covered_states(controller, 1, np.random.default_rng(args.seed))
    x0 = states[0]
    print(f"{scenario.name}: {len(controller)} balls; replaying ball {int(balls[0])}")

    size = 160 if args.test else args.size
    env = gym.make(
        "ej_gym/ElasticArm-v0", scenario=scenario, render_mode="rgb_array", render_size=size
    )
    policy = controller.policy(x0)
    env.reset(options={"x0": x0})
    frames = [env.render()]
    step, done, info = 0, False, {}
    while not done:
        _, _, terminated, truncated, info = env.step(policy.action(step))
        frames.append(env.render())
        step += 1
        done = terminated or truncated
    env.close()
    print(f"{step} steps, reached the Goal: {info['in_goal']}, collision: {info['collision']}")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plt.imsave(out / "last_frame.png", frames[-1])
    picks = np.linspace(0, len(frames) - 1, max(args.frames, 2)).round().astype(int)
    plt.imsave(out / "frames.png", np.concatenate([frames[i] for i in picks], axis=1))
    print(f"wrote {out / 'last_frame.png'} and {out / 'frames.png'}")
    return 0 if info["in_goal"] and not info["collision"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
