"""Certify one rollout: the paper-5r witness demonstration and the ball of initial states it proves.

One demonstration (a rest-to-rest motion through the witness path's waypoints) is simulated
exactly and certified: every initial state within ``psi``-distance ``delta`` of its start reaches
the Goal without collision under the same input signal. The script then checks the claim the way
the tests do: it samples initial states inside the certified set, replays the same signal in the
env (exact mode) and counts how many reach the Goal without a collision::

    python examples/certify_rollout.py
    python examples/certify_rollout.py --samples 200 --out out/certify-witness
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import ej_gym
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.coverage import make_coverage
from ej_gym.demonstrators.waypoints import witness_demonstration
from ej_gym.synthesis import sample_covered_states


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-5r", help="preset name or TOML file")
    parser.add_argument("--samples", type=int, default=50, help="initial states to replay")
    parser.add_argument("--out", default=None, help="also save controller.npz here")
    parser.add_argument("--test", action="store_true", help="a quick run (10 samples)")
    args = parser.parse_args(argv)
    n_samples = 10 if args.test else args.samples

    scenario = ej_gym.load_scenario(args.scenario)
    x0, v = witness_demonstration(scenario)  # initial state (4N,) and v (steps, N), rad/s^4
    cert = certify_rollout(scenario, x0, v, per_link=True)
    print(f"valid: {cert.valid}")
    # links are numbered from 1 in messages (binding_link is a 0-based index)
    link = f", link {cert.binding_link + 1}" if cert.binding == "unsafe" else ""
    print(
        f"delta = {cert.delta:.4f} (goal term {cert.delta_goal:.4f}, obstacles term "
        f"{cert.delta_unsafe:.4f}); binding: {cert.binding}{link}, "
        f"t = {cert.binding_time:.2f} s; arrival at {cert.arrival_time:.2f} s"
    )
    if cert.deltas is not None:
        print("per-link radii:", np.array2string(cert.deltas, precision=4))
    if not cert.valid:
        return 1

    coverage = make_coverage("boxes", scenario)
    coverage.add(cert.ball())
    est = coverage.estimated_fraction(4000)
    # the estimate is Monte Carlo (its 95 % interval beside it); the certified fraction is a
    # proven lower bound of the same volume, so it may exceed an estimate that sampled low
    print(
        f"Init covered: certified (a proven lower bound) {coverage.certified_fraction():.4f}; "
        f"estimated (Monte Carlo, {est.n_samples} samples) {est.fraction:.4f} "
        f"[{est.low:.4f}, {est.high:.4f}] 95 % CI"
    )

    # replay the same signal from states inside the certified set
    controller = CertifiedController(scenario, balls=[cert.ball()])
    states, _, _ = sample_covered_states(controller, n_samples, np.random.default_rng(0))
    env = gym.make("ej_gym/ElasticArm-v0", scenario=scenario)
    ok = 0
    for x in states:
        result = controller.run(env, x)
        ok += bool(result.reached_goal and not result.collided)
    env.close()
    print(f"{ok}/{len(states)} sampled initial states reached the Goal without a collision")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        path = controller.save(Path(args.out) / "controller.npz")
        print(f"wrote {path}")
    return 0 if ok == len(states) else 1


if __name__ == "__main__":
    raise SystemExit(main())
