"""Compare two OMPL planners as demonstrators: success, planning time and the certified radius.

Each planner demonstrates from the same random initial states of Init; every demonstration is
certified from scratch, so the planners are compared by what matters here, the size of the set of
initial states each rollout proves. ``ej-gym compare`` does this at scale (more metrics, synthesis
runs, CSV and plots, an OMPL benchmark database)::

    python examples/compare_planners.py
    python examples/compare_planners.py --scenario paper-5r --planners RRT,BITstar --samples 20

Needs the ``planners`` extra (OMPL, ``pip install -e ".[planners]"``); without it the script says
so and exits 0.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

import ej_gym
from ej_gym.certificates.rollout import certify_rollout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="planar-2r", help="preset name or TOML file")
    parser.add_argument("--planners", default="RRT,RRTConnect", help="two OMPL planner names")
    parser.add_argument("--samples", type=int, default=10, help="initial states per planner")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test", action="store_true", help="3 initial states")
    args = parser.parse_args(argv)
    try:
        from planners import OMPLDemonstrator
    except ImportError:
        print("OMPL is not installed (pip install -e '.[planners]'): nothing to compare")
        return 0

    scenario = ej_gym.load_scenario(args.scenario)
    n = 3 if args.test else args.samples
    starts = scenario.init.sample(np.random.default_rng(args.seed), n)
    print(f"{scenario.name}: {n} initial states of Init")
    print("| planner | certified | planning time (s, median) | delta (median) |")
    print("| --- | --- | --- | --- |")
    for name in args.planners.split(","):
        demonstrator = OMPLDemonstrator(scenario, name, time_limit=1.0)
        times, deltas = [], []
        for i in range(n):
            x0 = scenario.initial_state(starts.q[i], starts.dq[i])
            demo = demonstrator.demonstrate(x0, np.random.default_rng([args.seed, i]))
            if demo is None:
                continue
            times.append(demo.stats.get("planning_time", float("nan")))
            cert = certify_rollout(scenario, demo.x0, demo.v)
            if cert.valid:
                deltas.append(cert.delta)
        t = f"{statistics.median(times):.4f}" if times else "-"
        d = f"{statistics.median(deltas):.4f}" if deltas else "-"
        print(f"| {name} | {len(deltas)}/{n} | {t} | {d} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
