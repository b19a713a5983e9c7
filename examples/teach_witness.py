"""Script the teach tool: record the witness path by hand-style waypoints, certify, save.

``ej-gym teach`` is a window over :class:`ej_gym.teach.TeachSession`; every button is a method.
This script poses the arm at the witness path's waypoints from the Init centre, certifies the
motion through them and writes ``controller.npz`` and ``waypoints.json`` like the window's ``S``
key. The waypoint file shipped with ej-gym (``ej_gym/teach/examples/paper-5r-witness.json``,
:data:`ej_gym.teach.examples` in the docs) is exactly this script's output for paper-5r::

    python examples/teach_witness.py --out out/teach-witness
    ej-gym verify out/teach-witness/controller.npz
    ej-gym synthesize --demonstrator teach:out/teach-witness/waypoints.json
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

import ej_gym
from ej_gym.demonstrators.waypoints import PRESET_ARCS, arc_config
from ej_gym.teach import TeachSession


def witness_waypoints(scenario: ej_gym.Scenario) -> np.ndarray:
    """The witness path's waypoints after its start (the Init centre), rad."""
    lengths = scenario.arm.link_lengths
    return np.array([arc_config(lengths, *arc) for arc in PRESET_ARCS[1:]])


SHIPPED = Path(__file__).resolve().parents[1] / "ej_gym" / "teach" / "examples"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-5r", help="preset name or TOML file")
    parser.add_argument("--out", default="out/teach-witness", help="output folder")
    parser.add_argument(
        "--ship",
        action="store_true",
        help="also copy waypoints.json to ej_gym/teach/examples/<scenario>-witness.json",
    )
    parser.add_argument("--test", action="store_true", help="accepted for uniformity (fast anyway)")
    args = parser.parse_args(argv)

    scenario = ej_gym.load_scenario(args.scenario)
    session = TeachSession(scenario)  # starts at the Init centre
    for q in witness_waypoints(scenario):
        session.set_pose(q)
        session.add_waypoint()
    result = session.certify()
    cert = result.certificate
    print(f"certified: {result.valid}, delta = {cert.delta:.4f}, binding: {cert.binding}")
    files = session.save(args.out)
    print(f"wrote {files.controller} and {files.waypoints}")
    if args.ship:
        target = SHIPPED / f"{scenario.name}-witness.json"
        shutil.copyfile(files.waypoints, target)
        print(f"shipped {target}")
    return 0 if result.valid else 1


if __name__ == "__main__":
    raise SystemExit(main())
