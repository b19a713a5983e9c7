"""``ej-gym verify CONTROLLER``: loads a saved controller, recomputes every ball's certificate
from its stored start and signal (the file proves itself: a ball whose stored radii or box exceed
the recomputed ones is rejected), reports the certified fraction of Init those balls prove,
simulates states on the corners and faces of the balls' boxes in plant mode under their balls'
signals, then samples covered initial states, simulates them in plant mode under the controller
and prints how many succeeded (exit code 0 iff every ball recertifies and every state
succeeds)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ej_gym.cli.common import nonnegative_int, positive_int

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym verify``: 0 iff every sample succeeded, 2 for a controller that does not
    load."""
    from ej_gym.controller import CertifiedController
    from ej_gym.synthesis import verify_controller

    try:
        ctrl = CertifiedController.load(args.controller)
    except (FileNotFoundError, ValueError) as exc:
        print(f"ej-gym verify: error: cannot load the controller: {exc}", file=sys.stderr)
        return 2
    print(f"ej-gym verify: {args.controller}: scenario {ctrl.scenario.name}, {len(ctrl)} balls")
    if len(ctrl) == 0:
        print("  the controller has no balls: it certifies nothing (0/0 succeeded)")
        return 1
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    if args.recertify:
        import time

        from ej_gym.coverage import Coverage

        t0 = time.perf_counter()
        bad = ctrl.recertify(workers=args.workers)
        took = time.perf_counter() - t0
        print(f"  recertified {len(ctrl)} balls from their stored x0 and v in {took:.1f} s "
              f"({args.workers} worker{'s' if args.workers > 1 else ''}): "
              f"{len(ctrl) - len(bad)} prove their stored sets")  # fmt: skip
        for i, why in bad[:10]:
            print(f"  ball {i}: does not recertify: {why}")
        if bad:
            print(f"{len(bad)} of {len(ctrl)} balls do not recertify: the file claims more "
                  "than it proves")  # fmt: skip
            return 1
        cov = Coverage(ctrl.scenario, ctrl.design, balls=ctrl.balls)
        print(f"  certified fraction of Init (recomputed from the balls): "
              f"{cov.certified_fraction():.6f}")  # fmt: skip
    status = 0
    if args.box_samples > 0:
        import numpy as np

        from ej_gym.falsify import box_boundary_check

        box = box_boundary_check(
            ctrl.scenario, ctrl.design, list(ctrl.balls), args.box_samples,
            np.random.default_rng(args.seed), substeps=args.substeps,
        )  # fmt: skip
        if box.n_states:
            print(f"  box corners and faces (plant mode): {box.n_states - len(box.failures)}/"
                  f"{box.n_states} states of {box.n_boxes} boxes succeeded")  # fmt: skip
            for i, why in box.failures[:10]:
                print(f"  ball {i}: {why}")
            if box.failures:
                status = 1
    res = verify_controller(ctrl, args.samples, args.seed, substeps=args.substeps)
    print(f"  plant mode (RK4, {8 * args.substeps} steps per control period), {res.n_samples} "
          f"covered initial states, in {res.wall_time:.1f} s")  # fmt: skip
    print(f"{res.n_succeeded}/{res.n_samples} succeeded")
    failed = [(i, r) for i, r in enumerate(res.reasons) if r is not None]
    for i, reason in failed[:10]:
        print(f"  sample {i}: {reason}")
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more failures")
    return status if res.all_succeeded else 1


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    ver = subparsers.add_parser(
        "verify",
        help="simulate covered initial states of a saved controller in plant mode",
        description="Load a controller, sample initial states inside its balls (in Init), "
        "simulate each in plant mode (RK4 on the nonlinear arm) under the controller's signal "
        "and print how many reached the Goal without a collision. Exit code 0 iff all did.",
    )
    ver.add_argument("controller", help="a controller.npz written by ej-gym synthesize")
    ver.add_argument("--samples", type=positive_int, default=200, help="initial states to simulate")
    ver.add_argument(
        "--box-samples",
        type=nonnegative_int,
        default=100,
        help="states on the corners and faces of the balls' boxes to simulate as well (0: none)",
    )
    ver.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    ver.add_argument(
        "--substeps", type=positive_int, default=2, help="RK4 steps per sub-sample (8/period)"
    )
    ver.add_argument(
        "--no-recertify",
        dest="recertify",
        action="store_false",
        help="skip recomputing the balls' certificates (by default each is recomputed and a ball "
        "whose stored radii or box exceed its recomputed ones fails the check)",
    )
    ver.add_argument(
        "--workers", type=positive_int, default=2, help="processes for the recertification"
    )
    ver.set_defaults(func=run)
    return ver
