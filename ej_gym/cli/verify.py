"""``ej-gym verify CONTROLLER``: loads a saved controller, prints the fingerprint of its scenario
and compares it with the task it names (the built-in preset of the same name, or
``--scenario``): a difference is a failure naming what differs. Then it checks every ball's sets
with the independent proof checker (:mod:`ej_gym.certificates.checker`: each set's rows rebuilt
from the ball's stored start and signal and decided with outward rounding), reports the certified
fraction of Init those balls prove, simulates states on the corners and faces of the balls' boxes
in plant mode under their balls' signals, then samples covered initial states, simulates them in
plant mode under the controller and prints how many succeeded; it ends with one paragraph saying
what is proven (exit code 0 iff the scenario matches, every ball is proven and every state
succeeds).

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


def _reference(args: argparse.Namespace, name: str) -> tuple[Any, str | None]:
    """The scenario to compare the file's with, and how it was found (None: none)."""
    from ej_gym.task.scenario import SCENARIO_PRESETS, load_scenario

    if args.scenario is not None:
        return load_scenario(args.scenario), f"--scenario {args.scenario}"
    if name in SCENARIO_PRESETS:
        return load_scenario(name), f"the built-in preset {name!r}"
    return None, None


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym verify``: 0 iff the scenario is the reference task, every ball is proven and
    every sample succeeds; 1 when a check fails; 2 for a controller (or ``--scenario``) that does
    not load."""
    from ej_gym.certificates.checker import CHECKER_VERSION
    from ej_gym.certificates.controller import CertifiedController
    from ej_gym.synthesis import verify_controller
    from ej_gym.task.compare import scenario_differences

    t_start = time.perf_counter()
    outs = _check_out(args.out)
    try:
        ctrl = CertifiedController.load(args.controller)
    except (FileNotFoundError, ValueError) as exc:
        print(f"ej-gym verify: error: cannot load the controller: {exc}", file=sys.stderr)
        return 2
    try:
        reference, source = _reference(args, ctrl.scenario.name)
    except (OSError, ValueError) as exc:
        print(f"ej-gym verify: error: --scenario: {exc}", file=sys.stderr)
        return 2
    say(f"ej-gym verify: {args.controller}: scenario {ctrl.scenario.name} (fingerprint "
        f"{ctrl.scenario_fingerprint}), design {ctrl.design_fingerprint}, "
        f"{len(ctrl)} balls")  # fmt: skip
    report: dict[str, Any] = {
        "controller": str(args.controller), "scenario": ctrl.scenario.name,
        "scenario_fingerprint": ctrl.scenario_fingerprint,
        "design_fingerprint": ctrl.design_fingerprint, "reference": source,
        "scenario_differences": [], "checker_version": CHECKER_VERSION,
        "assumptions": ctrl.assumptions(),
        "n_balls": len(ctrl), "recertified": None, "not_recertified": [],
        "certified_fraction": None, "recertify_time": None,
        "samples_per_period": SAMPLES_PER_PERIOD, "substeps": args.substeps,
        "rk4_steps_per_period": SAMPLES_PER_PERIOD * args.substeps, "seed": args.seed,
        "n_samples": 0, "n_succeeded": 0, "all_succeeded": False, "failures": [],
        "simulation_time": None, "box_states": 0, "box_failures": [], "claim": "",
        "n_plants": 0, "torque_limits": None,
    }  # fmt: skip

    def finish(status: int) -> int:
        report["claim"] = claim_paragraph(report, status)
        say("")
        say(report["claim"])
        report["wall_time"] = time.perf_counter() - t_start
        _write_reports(outs, report, status)
        if args.json:
            emit_json("verify", status, report)
        return status

    if reference is None:
        say("  scenario: not compared with a reference (the name is not a built-in preset; give "
            "--scenario FILE to check the file against the task)")  # fmt: skip
    else:
        diffs = scenario_differences(ctrl.scenario, reference)
        report["scenario_differences"] = [{"part": a, "detail": b} for a, b in diffs]
        if diffs:
            say(f"  scenario: differs from {source} (fingerprint {reference.fingerprint()}):")
            for part, detail in diffs:
                say(f"    {part}: {detail}")
            say("the file's balls are certified for another task than the one it names")
            return finish(1)
        say(f"  scenario: the same task as {source} (fingerprint {reference.fingerprint()})")
    if len(ctrl) == 0:
        say("  the controller has no balls: it certifies nothing (0/0 succeeded)")
        return finish(1)
    if args.recertify:
        from tqdm.auto import tqdm

        from ej_gym.coverage.registry import make_coverage

        t0 = time.perf_counter()
        with tqdm(total=len(ctrl), desc="check", unit="ball", dynamic_ncols=True,
                  disable=not progress_enabled(args)) as bar:  # fmt: skip
            bad = ctrl.check(workers=args.workers, progress=bar.update)
        took = time.perf_counter() - t0
        report["recertify_time"] = took
        report["recertified"] = not bad
        report["not_recertified"] = [{"ball": i, "why": why} for i, why in bad]
        say(f"  checked {len(ctrl)} balls from their stored x0 and v with the proof checker "
            f"(version {CHECKER_VERSION}) in {took:.1f} s ({args.workers} worker"
            f"{'s' if args.workers > 1 else ''}): {len(ctrl) - len(bad)} prove their stored "
            "sets")  # fmt: skip
        for i, why in bad[:10]:
            say(f"  ball {i}: not proven: {why}")
        if bad:
            say(f"{len(bad)} of {len(ctrl)} balls are not proven: the file claims more than it "
                "proves")  # fmt: skip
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
    n_plants = len({id(p) for p in res.plants if p is not None})
    if n_plants:
        say(f"  on {n_plants} plants of the claimed parameter box (corners and interior points)")
    if res.torque_limits is not None:
        shown = ", ".join(f"{u:g}" for u in res.torque_limits)
        say(f"  the commanded torque checked against the limits {shown} N m at every sub-sample")
    say(f"{res.n_succeeded}/{res.n_samples} succeeded")
    failed = [(i, r) for i, r in enumerate(res.reasons) if r is not None]
    for i, reason in failed[:10]:
        say(f"  sample {i}: {reason}")
        plant = res.plants[i] if res.plants else None
        if plant is not None:
            say(f"    plant: {plant_difference(ctrl.scenario.arm, plant)}")
        say(f"    state: {[float(f'{x:.6g}') for x in res.states[i]]}")
    if len(failed) > 10:
        say(f"  ... and {len(failed) - 10} more failures")
    report.update(
        n_samples=res.n_samples, n_succeeded=res.n_succeeded, all_succeeded=res.all_succeeded,
        failures=[{"sample": i, "reason": r, "state": res.states[i].tolist(),
                   "plant": None if not res.plants or res.plants[i] is None
                   else plant_difference(ctrl.scenario.arm, res.plants[i])}
                  for i, r in failed],
        simulation_time=res.wall_time, n_plants=n_plants,
        torque_limits=None if res.torque_limits is None else res.torque_limits.tolist(),
    )  # fmt: skip
    return finish(0 if res.all_succeeded and box_ok else 1)


def assumption_words(claim: dict[str, Any]) -> str:
    """One set kind's model assumption (:meth:`~ej_gym.certificates.sets.CertifiedSet.assumptions`)
    in words: the plants and the torque limits it holds for."""
    unc = claim.get("uncertainty") or {}
    bounded = {k: max(v) for k, v in unc.items() if max(v) > 0}
    if bounded:
        fields = ", ".join(f"{k} {100 * e:.3g} %" for k, e in sorted(bounded.items()))
        plants = f"every plant whose parameters lie within the relative bounds ({fields})"
    else:
        plants = "the arm model exactly (the plant equal to the model)"
    limits = claim.get("torque_limits")
    if limits is None:
        return f"{plants}, no torque limits"
    shown = ", ".join(f"{u:g}" for u in limits)
    return f"{plants}, the commanded torque within the limits ({shown} N m) at every instant"


def plant_difference(model: Any, plant: Any) -> str:
    """A plant's parameters as relative differences from the model's, in words (the fields that
    differ, one number per link)."""
    import numpy as np

    parts = []
    for name in plant.__dataclass_fields__:
        a = np.asarray(getattr(model, name), dtype=np.float64)
        b = np.asarray(getattr(plant, name), dtype=np.float64)
        if a.shape != b.shape or np.array_equal(a, b):
            continue
        rel = (b - a) / np.where(a != 0, np.abs(a), 1.0)
        parts.append(f"{name} {np.array2string(rel, precision=3, separator=', ')}")
    return "; ".join(parts) or "the model"


def claim_paragraph(report: dict[str, Any], status: int) -> str:
    """The closing paragraph of ``verify``: what the file proves, for which task, under which
    assumptions, checked by which checker (from the report dict)."""
    task = f"scenario {report['scenario']!r} (fingerprint {report['scenario_fingerprint']})"
    if report["scenario_differences"]:
        parts = ", ".join(d["part"] for d in report["scenario_differences"])
        return (
            f"Nothing is proven for the task it names: the file's {task} differs from "
            f"{report['reference']} ({parts})."
        )
    if report["recertified"] is None:
        return (
            f"Not checked (--no-recertify): the file claims its balls for {task}, design "
            f"{report['design_fingerprint']}; nothing was proven here."
        )
    if not report["recertified"] or report["certified_fraction"] is None:
        return (
            f"Not proven: {len(report['not_recertified'])} of {report['n_balls']} balls of the "
            f"file for {task} fail the proof checker (version {report['checker_version']})."
        )
    compared = (
        f"the same task as {report['reference']}"
        if report["reference"]
        else "not compared with a reference task"
    )
    models = "; ".join(assumption_words(a) for a in report["assumptions"]) or assumption_words({})
    empirical = (
        f"{report['n_succeeded']}/{report['n_samples']} sampled states and "
        f"{report['box_states'] - len(report['box_failures'])}/{report['box_states']} box "
        "states succeeded in plant mode (an empirical check, not part of the proof)"
    )
    return (
        f"Proven: for {task}, {compared}, every initial state in at least "
        f"{report['certified_fraction']:.6f} of Init (a lower bound, by volume) reaches the Goal "
        f"at the end of a control period before t_max without any link touching an obstacle, "
        f"when its ball's signal is replayed open loop through design "
        f"{report['design_fingerprint']}, for {models}; every set of the {report['n_balls']} "
        f"balls was checked by the proof checker version {report['checker_version']}. {empirical}."
        + ("" if status == 0 else " The run failed a check (exit status 1).")
    )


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
        recertified = f"{len(report['not_recertified'])} are not"
    plant = (
        f"RK4, {report['samples_per_period']} sub-samples x {report['substeps']} steps = "
        f"{report['rk4_steps_per_period']} steps per control period"
    )
    rows = [
        ("controller", f"`{report['controller']}`"),
        ("scenario", f"{report['scenario']} (fingerprint `{report['scenario_fingerprint']}`)"),
        ("compared with", report["reference"] or "no reference"),
        ("design", f"`{report['design_fingerprint']}`"),
        ("balls", str(report["n_balls"])),
        (f"proven (checker {report['checker_version']})", recertified),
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
    if report["scenario_differences"]:
        lines += ["", "## Scenario differences", "", "| part | what |", "| --- | --- |"]
        lines += [f"| {d['part']} | {d['detail']} |" for d in report["scenario_differences"]]
    if report["not_recertified"]:
        lines += ["", "## Balls that are not proven", "", "| ball | why |", "| --- | --- |"]
        lines += [f"| {b['ball']} | {b['why']} |" for b in report["not_recertified"]]
    if report["box_failures"]:
        lines += ["", "## Failed box states", "", "| ball | why |", "| --- | --- |"]
        lines += [f"| {b['ball']} | {b['why']} |" for b in report["box_failures"]]
    if report["failures"]:
        lines += ["", "## Failed samples", "", "| sample | reason |", "| --- | --- |"]
        lines += [f"| {f['sample']} | {f['reason']} |" for f in report["failures"]]
    if report.get("claim"):
        lines += ["", "## What is proven", "", report["claim"]]
    return "\n".join(lines) + "\n"


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    ver = subparsers.add_parser(
        "verify",
        help="check a saved controller's proofs and simulate covered initial states in plant mode",
        description="Load a controller, compare its scenario with the task it names (the "
        "built-in preset of the same name, or --scenario), check every ball's sets with the "
        "independent proof checker from its stored start and signal (unless --no-recertify), "
        "sample initial states inside its balls (in Init), simulate each in plant mode (RK4 on "
        "the nonlinear arm: 8 sub-samples per control period, --substeps RK4 steps each) under "
        "the controller's signal, print how many reached the Goal without a collision, and end "
        "with a paragraph saying what is proven. Exit code 0 iff the scenario matches, every "
        "ball is proven and every sample succeeds, 1 otherwise, 2 for a file that does not load.",
    )
    ver.add_argument("controller", help="a controller.npz written by ej-gym synthesize")
    ver.add_argument(
        "--scenario",
        default=None,
        metavar="PRESET_OR_FILE",
        help="the task the file must be for (a preset name or a scenario .toml); default: the "
        "built-in preset of the file's scenario name, if there is one",
    )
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
        "--no-check",
        dest="recertify",
        action="store_false",
        help="skip the proof check (by default every ball's sets are checked and a set its rows "
        "do not prove fails the check)",
    )
    ver.add_argument("--workers", type=positive_int, default=2, help="processes for the check")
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
