"""How tight are the certificates? Certified delta against the smallest radius at which an
adversarial search finds a failing initial state (an upper bound on the true radius).

Run: ``python scripts/tightness.py`` (``--test`` for a seconds-long smoke run). Rollouts: the
witness demonstration of the scenario from the Init centre and from random Init points.
"""

from __future__ import annotations

import argparse

import numpy as np

from ej_gym.certify import certify_rollout
from ej_gym.demonstrations import witness_demonstration
from ej_gym.falsify import tightness
from ej_gym.scenario import load_scenario


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper-5r")
    parser.add_argument("--starts", type=int, default=4, help="random Init start points")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test", action="store_true", help="smoke run")
    args = parser.parse_args(argv)
    sc = load_scenario(args.scenario)
    rng = np.random.default_rng(args.seed)
    starts = [sc.init.center] + [
        rng.uniform(sc.init.q_low, sc.init.q_high) for _ in range(0 if args.test else args.starts)
    ]
    print(f"Certificate tightness on {sc.name} (adversarial search, exact closed loop)")
    header = (
        f"{'start':<7} {'valid':>5} {'delta':>8} {'failure at':>11} {'ratio':>6} {'binding':>8}"
    )
    print(header)
    print("-" * len(header))
    for i, q0 in enumerate(starts):
        x0, v = witness_demonstration(sc, q0)
        cert = certify_rollout(sc, x0, v)
        if not cert.valid:
            print(f"{i:<7} {'no':>5}")
            continue
        kw = {"max_growths": 2, "bisections": 1, "rounds": 2} if args.test else {}
        upper = tightness(sc, cert, np.random.default_rng([args.seed, i]), **kw)
        up = f"{upper:11.4f}" if upper else f"{'none':>11}"
        ratio = f"{cert.delta / upper:6.2f}" if upper else f"{'-':>6}"
        print(f"{i:<7} {'yes':>5} {cert.delta:8.4f} {up} {ratio} {cert.binding:>8}")


if __name__ == "__main__":
    main()
