"""``ej-gym teach``: a pygame window to demonstrate by hand (one slider per joint, or drag the
end-effector), certifying each demonstration as it is made and collecting the balls into a
controller (:mod:`ej_gym.teach`)."""

from __future__ import annotations

import argparse
from typing import Any

from ej_gym.cli.common import emit_json, nonnegative_int, positive_float, positive_int

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym teach`` (:func:`ej_gym.teach.command.run_teach`)."""
    from ej_gym.teach.command import run_teach

    return run_teach(
        args.scenario, out=args.out, controller=args.controller, replay=args.replay,
        random_start=args.random_start, seed=args.seed, fps=args.fps,
        max_frames=args.max_frames, screenshot=args.screenshot,
        summary=(lambda data: emit_json("teach", 0, data)) if args.json else None,
    )  # fmt: skip


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    tea = subparsers.add_parser(
        "teach",
        help="demonstrate by hand in a window, certified as you go (ej_gym.teach)",
        description="Open a window with the arm and one slider per joint (or drag the tip); "
        "record waypoints, certify the rest-to-rest motion through them and collect the "
        "certified balls into a controller. Writes controller.npz and waypoints.json to --out.",
    )
    tea.add_argument("--scenario", default="paper-5r", help="a preset name or a scenario TOML file")
    tea.add_argument(
        "--out", default=None, metavar="DIR",
        help="where the session is saved (default: out/teach-SCENARIO)",
    )  # fmt: skip
    tea.add_argument(
        "--controller", default=None, metavar="FILE",
        help="a controller.npz of the same scenario to extend (default: a new controller)",
    )  # fmt: skip
    tea.add_argument(
        "--replay", default=None, metavar="FILE",
        help="a waypoints.json: load and certify its last demonstration at the start (default: "
        "none); without a display this runs headless",
    )  # fmt: skip
    tea.add_argument("--random-start", action="store_true", help="start at a random Init point")
    tea.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the random starts")
    tea.add_argument("--fps", type=positive_float, default=60.0, help="frame rate cap, 1/s")
    tea.add_argument(
        "--max-frames", type=positive_int, default=None, metavar="N",
        help="quit after this many frames (default: when the window is closed; one frame in a "
        "headless replay)",
    )  # fmt: skip
    tea.add_argument(
        "--screenshot", default=None, metavar="PNG",
        help="save the last frame as a PNG image (default: none)",
    )  # fmt: skip
    tea.set_defaults(func=run)
    return tea
