"""Synthesise a certified controller on a scenario: cover Init with certified sets of states.

The loop of ``ej-gym synthesize`` from Python, with its default strategy (``"boxes"``): it
demonstrates from the uncovered box of Init with the most uncredited volume, certifies the
rollout, and subtracts the box of initial states it provably steers from the uncovered boxes
(a box whose demonstration fails is halved), until the certified fraction (a proven lower bound)
reaches the target or the budget ends. The demonstrator is OMPL's RRTConnect when the
``planners`` extra is installed, else the built-in witness path::

    python examples/synthesize.py                          # planar-2r, 99 % certified
    python examples/synthesize.py --scenario examples/custom-3r.toml --time-limit 60
    python examples/synthesize.py --scenario paper-5r --out out/synth-5r
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ej_gym
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.demonstrators.waypoints import PRESET_ARCS, arc_config
from ej_gym.synthesis import SynthesisConfig, synthesize


def witness_waypoints(scenario: ej_gym.Scenario) -> np.ndarray:
    """The witness path's waypoints after its start (the Init centre), rad."""
    lengths = scenario.arm.link_lengths
    return np.array([arc_config(lengths, *arc) for arc in PRESET_ARCS[1:]])


def make_demonstrator(scenario: ej_gym.Scenario, name: str):
    """RRTConnect (``planners``, OMPL) when asked for and installed, else the witness path."""
    if name == "rrtconnect":
        try:
            from planners import OMPLDemonstrator

            return OMPLDemonstrator(scenario, "RRTConnect", time_limit=1.0), "OMPL RRTConnect"
        except ImportError:
            print("OMPL is not installed (pip install -e '.[planners]'): using the witness path")
    return WaypointDemonstrator(scenario, witness_waypoints(scenario)), "the witness path"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="planar-2r", help="preset name or TOML file")
    parser.add_argument("--demonstrator", choices=["rrtconnect", "witness"], default="rrtconnect")
    parser.add_argument("--target", type=float, default=0.99, help="certified coverage to reach")
    parser.add_argument("--time-limit", type=float, default=60.0, help="time budget, s")
    parser.add_argument("--max-demos", type=int, default=None, help="demonstration budget")
    parser.add_argument("--out", default=None, help="save controller.npz here")
    parser.add_argument("--test", action="store_true", help="a tiny budget: 4 demonstrations")
    args = parser.parse_args(argv)

    scenario = ej_gym.load_scenario(args.scenario)
    demonstrator, what = make_demonstrator(scenario, args.demonstrator)
    # the run's settings as one checked value (the same names work as keywords of synthesize;
    # docs/cli.md lists them all)
    config = SynthesisConfig(
        target_coverage=args.target,
        max_demonstrations=4 if args.test else args.max_demos,
        time_limit=args.time_limit,
        seed=0,
        strategy="boxes",  # the default: demonstrate from the largest uncovered boxes
    )
    print(f"synthesising on {scenario.name} ({scenario.n_links} links) with {what}, strategy "
          f"{config.strategy!r}")  # fmt: skip
    controller, report = synthesize(
        scenario,
        demonstrator,
        config=config,
        executor="local",  # "process" runs the demonstrations on every core
    )
    est = report.estimated
    print(
        f"stopped ({report.stop_reason}) after {len(report.records)} demonstrations "
        f"in {report.wall_time:.1f} s: {len(controller)} balls"
    )
    print(f"certified coverage (lower bound): {report.certified_fraction:.4f}")
    interval = f"[{est['low']:.4f}, {est['high']:.4f}]"
    print(f"estimated coverage: {est['fraction']:.4f} {interval} 95 % CI")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        print(f"wrote {controller.save(Path(args.out) / 'controller.npz')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
