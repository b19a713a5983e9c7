"""``ej-gym verify CONTROLLER``: loads a saved controller, recomputes every ball's certificate
from its stored start and signal (the file proves itself: a ball whose stored radii or box exceed
the recomputed ones is rejected), reports the certified fraction of Init those balls prove,
simulates states on the corners and faces of the balls' boxes in plant mode under their balls'
signals, then samples covered initial states, simulates them in plant mode under the controller
and prints how many succeeded (exit code 0 iff every ball recertifies and every state succeeds).

The plant is RK4 on the nonlinear arm: each control period is split into 8 sub-samples (where
collisions and the Goal are checked), each integrated with ``--substeps`` RK4 steps, so
``8 * substeps`` RK4 steps per control period. ``--out FILE`` writes the report: JSON for a
``.json`` name, markdown for ``.md`` (give it twice for both); ``--json`` prints the same JSON on
stdout."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ej_gym.cli.common import (
    emit_json,
    json_document,
    nonnegative_int,
    positive_int,
    progress_enabled,
    say,
)

__all__ = ["SAMPLES_PER_PERIOD", "add_parser", "report_markdown", "run"]

SAMPLES_PER_PERIOD = 8
"""Sub-samples per control period in ``verify``'s plant simulation (collision and Goal checks)."""

_REPORT_SUFFIXES = (".json", ".md")


def _check_out(paths: list[str] | None) -> list[Path]:
    out = [Path(p) for p in paths or []]
    for p in out:
        if p.suffix not in _REPORT_SUFFIXES:
            raise ValueError(f"--out: {p}: give a .json or .md file name")
        if p.is_dir():
            raise ValueError(f"--out: {p} is a folder, not a file")
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym verify``: 0 iff every ball recertifies and every sample succeeds; 1 when a
    check fails; 2 for a controller that does not load."""
    from ej_gym.certificates.controller import CertifiedController
    from ej_gym.synthesis import verify_controller

    t_start = time.perf_counter()
    outs = _check_out(args.out)
    try:
        ctrl = CertifiedController.load(args.controller)
    except (FileNotFoundError, ValueError) as exc:
        print(f"ej-gym verify: error: cannot load the controller: {exc}", file=sys.stderr)
        return 2
    say(f"ej-gym verify: {args.controller}: scenario {ctrl.scenario.name}, {len(ctrl)} balls")
    report: dict[str, Any] = {
        "controller": str(args.controller), "scenario": ctrl.scenario.name,
        "n_balls": len(ctrl), "recertified": None, "not_recertified": [],
        "certified_fraction": None, "recertify_time": None,
        "samples_per_period": SAMPLES_PER_PERIOD, "substeps": args.substeps,
        "rk4_steps_per_period": SAMPLES_PER_PERIOD * args.substeps, "seed": args.seed,
        "n_samples": 0, "n_succeeded": 0, "all_succeeded": False, "failures": [],
        "simulation_time": None, "box_states": 0, "box_failures": [],
    }  # fmt: skip

    def finish(status: int) -> int:
        report["wall_time"] = time.perf_counter() - t_start
        _write_reports(outs, report, status)
        if args.json:
            emit_json("verify", status, report)
        return status

    if len(ctrl) == 0:
        say("  the controller has no balls: it certifies nothing (0/0 succeeded)")
        return finish(1)
    if args.recertify:
        from tqdm.auto import tqdm

        from ej_gym.coverage.registry import make_coverage

        t0 = time.perf_counter()
        with tqdm(total=len(ctrl), desc="recertify", unit="ball", dynamic_ncols=True,
                  disable=not progress_enabled(args)) as bar:  # fmt: skip
            bad = ctrl.recertify(workers=args.workers, progress=bar.update)
        took = time.perf_counter() - t0
        report["recertify_time"] = took
        report["recertified"] = not bad
        report["not_recertified"] = [{"ball": i, "why": why} for i, why in bad]
        say(f"  recertified {len(ctrl)} balls from their stored x0 and v in {took:.1f} s "
            f"({args.workers} worker{'s' if args.workers > 1 else ''}): "
            f"{len(ctrl) - len(bad)} prove their stored sets")  # fmt: skip
        for i, why in bad[:10]:
            say(f"  ball {i}: does not recertify: {why}")
        if bad:
            say(f"{len(bad)} of {len(ctrl)} balls do not recertify: the file claims more "
                "than it proves")  # fmt: skip
            return finish(1)
        cov = make_coverage("boxes", ctrl.scenario, ctrl.design, balls=ctrl.balls)
        report["certified_fraction"] = cov.certified_fraction()
        say(f"  certified fraction of Init (recomputed from the balls): "
            f"{report['certified_fraction']:.6f}")  # fmt: skip
    box_ok = True
    if args.box_samples > 0:
        import numpy as np

        from ej_gym.certificates.falsify import box_boundary_check

        box = box_boundary_check(
            ctrl.scenario, ctrl.design, list(ctrl.balls), args.box_samples,
            np.random.default_rng(args.seed), substeps=args.substeps,
        )  # fmt: skip
        report["box_states"] = box.n_states
        report["box_failures"] = [{"ball": i, "why": why} for i, why in box.failures]
        if box.n_states:
            say(f"  box corners and faces (plant mode): {box.n_states - len(box.failures)}/"
                f"{box.n_states} states of {box.n_boxes} boxes succeeded")  # fmt: skip
            for i, why in box.failures[:10]:
                say(f"  ball {i}: {why}")
            box_ok = not box.failures
    res = verify_controller(
        ctrl, args.samples, args.seed, samples_per_period=SAMPLES_PER_PERIOD,
        substeps=args.substeps,
    )  # fmt: skip
    say(f"  plant mode (RK4, {SAMPLES_PER_PERIOD} sub-samples x {args.substeps} steps = "
        f"{SAMPLES_PER_PERIOD * args.substeps} steps per control period), {res.n_samples} "
        f"covered initial states, in {res.wall_time:.1f} s")  # fmt: skip
    say(f"{res.n_succeeded}/{res.n_samples} succeeded")
    failed = [(i, r) for i, r in enumerate(res.reasons) if r is not None]
    for i, reason in failed[:10]:
        say(f"  sample {i}: {reason}")
    if len(failed) > 10:
        say(f"  ... and {len(failed) - 10} more failures")
    report.update(
        n_samples=res.n_samples, n_succeeded=res.n_succeeded, all_succeeded=res.all_succeeded,
        failures=[{"sample": i, "reason": r} for i, r in failed], simulation_time=res.wall_time,
    )  # fmt: skip
    return finish(0 if res.all_succeeded and box_ok else 1)


def _write_reports(outs: list[Path], report: dict[str, Any], status: int) -> None:
    for path in outs:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".json":
            path.write_text(json_document("verify", status, report))
        else:
            path.write_text(report_markdown(report, status))
        say(f"  report written to {path}")


def report_markdown(report: dict[str, Any], status: int) -> str:
    """The markdown form of ``verify``'s report (the dict its ``--json`` prints)."""

    def num(value: Any, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    recert = report["recertified"]
    recertified = "skipped" if recert is None else "all"
    if recert is False:
        recertified = f"{len(report['not_recertified'])} do not"
    plant = (
        f"RK4, {report['samples_per_period']} sub-samples x {report['substeps']} steps = "
        f"{report['rk4_steps_per_period']} steps per control period"
    )
    rows = [
        ("controller", f"`{report['controller']}`"),
        ("scenario", report["scenario"]),
        ("balls", str(report["n_balls"])),
        ("recertified", recertified),
        ("certified fraction of Init (lower bound)", num(report["certified_fraction"], ".6f")),
        ("plant mode", plant),
        (
            "box corners and faces succeeded",
            f"{report['box_states'] - len(report['box_failures'])}/{report['box_states']}",
        ),
        ("succeeded", f"{report['n_succeeded']}/{report['n_samples']} (seed {report['seed']})"),
        ("exit status", str(status)),
        ("wall time", f"{num(report.get('wall_time'), '.1f')} s"),
    ]
    lines = ["# ej-gym verify", "", "| quantity | value |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    if report["not_recertified"]:
        lines += ["", "## Balls that do not recertify", "", "| ball | why |", "| --- | --- |"]
        lines += [f"| {b['ball']} | {b['why']} |" for b in report["not_recertified"]]
    if report["box_failures"]:
        lines += ["", "## Failed box states", "", "| ball | why |", "| --- | --- |"]
        lines += [f"| {b['ball']} | {b['why']} |" for b in report["box_failures"]]
    if report["failures"]:
        lines += ["", "## Failed samples", "", "| sample | reason |", "| --- | --- |"]
        lines += [f"| {f['sample']} | {f['reason']} |" for f in report["failures"]]
    return "\n".join(lines) + "\n"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    ver = subparsers.add_parser(
        "verify",
        help="recertify a saved controller and simulate covered initial states in plant mode",
        description="Load a controller, recompute every ball's certificate from its stored start "
        "and signal (unless --no-recertify), sample initial states inside its balls (in Init), "
        "simulate each in plant mode (RK4 on the nonlinear arm: 8 sub-samples per control "
        "period, --substeps RK4 steps each) under the controller's signal and print how many "
        "reached the Goal without a collision. Exit code 0 iff every ball recertifies and every "
        "sample succeeds, 1 otherwise.",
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
        "--substeps",
        type=positive_int,
        default=2,
        help="RK4 steps per sub-sample; a control period has 8 sub-samples, so 8 x this many "
        "RK4 steps per period",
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
    ver.add_argument(
        "--out",
        action="append",
        default=None,
        metavar="FILE",
        help="write the report to FILE: JSON for a .json name, markdown for .md (give it twice "
        "for both; default: no file)",
    )
    ver.add_argument("--no-progress", action="store_true", help="no progress bar")
    ver.set_defaults(func=run)
    return ver
