"""``ej-gym synthesize``: the main job. Covers a scenario's Init with certified sets
(:func:`ej_gym.synthesis.synthesize`) from a demonstrator's demonstrations (any name of
:mod:`ej_gym.demonstrators.registry`), with a progress bar, and writes the controller
(``controller.npz``), ``report.json``, ``summary.md`` and figures (``nominal_trajectories.png``,
``coverage.png``, ``rollout.gif``); with no arguments, on ``paper-5r`` until its deadline.

Every input is checked before anything runs or is written, and every mistake is reported at
once (:func:`_plan`). The options of the run's settings are generated from the
:class:`~ej_gym.synthesis.SynthesisConfig` metadata (:func:`add_setting_options`).

Long runs never lose work: the controller and report are checkpointed into the output folder as
the run goes (every 10 s, atomically), SIGINT (Ctrl-C) and SIGTERM end the run after its
demonstrations in flight and write the partial result (``stop_reason = "interrupted"``, exit
status 130), and ``--resume DIR`` continues a stopped or interrupted run with its recorded
settings (the target and the budgets may be given anew) to the result one run with that
demonstration budget gives. A folder that holds a run is never resumed or rewritten without
being asked (:mod:`ej_gym.cli.run_folder`); a lock file keeps two runs out of one folder.

Exit status: 0 the target was reached; 3 the run stopped without reaching it; 4 the target is out
of reach (more of Init collides than it leaves); 130 interrupted; 2 a usage error."""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path
from typing import Any

from ej_gym.cli.common import (
    UsageError,
    command_time,
    emit_json,
    finite_number,
    load_scenario_once,
    make_demonstrator,
    picklable,
    positive_float,
    progress_enabled,
    say,
    suggestion,
)
from ej_gym.cli.run_folder import (
    OUTPUTS,
    RunFolder,
    atomic_save,
    atomic_write_text,
    check_new_folder,
    clear_outputs,
    default_folder,
    read_run,
)
from ej_gym.cli.summary import synthesis_summary_markdown
from ej_gym.demonstrators import registry as demonstrators
from ej_gym.synthesis.config import (
    CONFIG_FIELDS,
    Setting,
    SynthesisConfig,
    config_for,
    range_text,
    setting_of,
    with_legacy,
)

__all__ = ["EXIT_NOT_REACHED", "EXIT_UNREACHABLE", "OUTPUTS", "add_parser", "run",
           "write_outputs"]  # fmt: skip

EXIT_NOT_REACHED = 3
"""Exit status of a run that stopped without reaching its target."""
EXIT_UNREACHABLE = 4
"""Exit status of a run whose target is out of reach (more of Init collides than it leaves)."""
_EXIT_INTERRUPTED = 130

_RESUMED_CLI_OPTIONS = (
    "scenario", "demonstrator", "plan_time", "executor", "design", "torque_limits", "uncertainty",
)  # fmt: skip
"""The options of the command itself that ``--resume`` takes from the run it continues."""


def _resumed_options() -> tuple[str, ...]:
    """Every option ``--resume`` takes from the run it continues: the command's own
    (:data:`_RESUMED_CLI_OPTIONS`) and the settings a resumed run must share (their metadata
    says ``replayed``)."""
    fields = tuple(
        name for name in CONFIG_FIELDS
        if setting_of(name).replayed and setting_of(name).option is not None
    )  # fmt: skip
    return _RESUMED_CLI_OPTIONS + fields


def _option_name(parser: Any, dest: str) -> str:
    """The long option of a destination (``--max-demos`` of ``max_demonstrations``)."""
    for action in parser._actions:
        if action.dest == dest and action.option_strings:
            return action.option_strings[-1] if dest != "per_link" else "--per-link"
    return "--" + dest.replace("_", "-")


@dataclasses.dataclass
class _Plan:
    """What a checked command line asks for."""

    scenario: Any
    out: Path
    passed_over: Path | None = None
    resume: tuple[Any, Any] | None = None
    overwrite: bool = False


def _check_resume(args: argparse.Namespace, problems: list[str]) -> Any:
    """Take the recorded options of the run ``--resume`` names into ``args`` (a problem for
    each option given explicitly with another value); the stored run, or None."""
    if args.out and Path(args.out) != Path(args.resume):
        problems.append("--out: --resume DIR writes into DIR: give --out only with the same folder")
    if args.overwrite:
        problems.append(
            "--overwrite: not with --resume (--resume continues the run in its folder, "
            "--overwrite replaces one)"
        )
    try:
        stored = read_run(Path(args.resume))
    except ValueError as exc:
        problems.append(str(exc))
        return None
    recorded = with_legacy(dict(stored.cli_args))  # what runs recorded before a setting had
    for dest in _resumed_options():
        if dest not in recorded:
            continue
        value = recorded[dest]
        if dest in args.given and getattr(args, dest) != value:
            option = _option_name(args.parser, dest)
            problems.append(
                f"{option}: {getattr(args, dest)!r} given, but --resume continues the run in "
                f"{args.resume} with its recorded settings ({dest.replace('_', '-')} "
                f"{value!r}); drop {option}, or start another run with --out"
            )
        setattr(args, dest, value)
    return stored


def _check_demonstrator(spec: str | None, problems: list[str]) -> None:
    if spec is None:
        return
    try:
        demonstrators.parse(spec)
    except ValueError as exc:
        text = str(exc).removeprefix("demonstrator: ")
        head = str(spec).strip().partition(":")[0]
        if text.startswith("unknown"):
            hint = suggestion(head, demonstrators.names())
            text = f"unknown demonstrator {str(spec).strip()!r}{hint}; choose from " + ", ".join(
                demonstrators.usages()
            )
        problems.append(f"--demonstrator: {text}")


def quick_checks(args: argparse.Namespace) -> list[str]:
    """The checks of the names alone (the scenario, the demonstrator), for reporting beside
    mistakes of other options (:func:`ej_gym.cli.common.parse_command_line`)."""
    problems: list[str] = []
    if args.scenario is not None and not args.resume:
        try:
            load_scenario_once(args.scenario)
        except ValueError as exc:
            problems.append(str(exc))
    _check_demonstrator(args.demonstrator, problems)
    return problems


def _plan(args: argparse.Namespace) -> _Plan:
    """Check every input of the command line before anything runs or is written.

    Raises:
        UsageError: every mistake found, each naming its option.
    """
    problems: list[str] = []
    cause: BaseException | None = None
    stored = _check_resume(args, problems) if args.resume else None
    sc = None
    try:
        sc = load_scenario_once(args.scenario)
    except ValueError as exc:
        recorded = " (recorded in the run being resumed)" if stored is not None else ""
        problems.append(f"{exc}{recorded}")
        cause = exc.__cause__ or exc
    _check_demonstrator(args.demonstrator, problems)
    if args.ray_address is not None and args.executor not in ("auto", "ray"):
        problems.append(
            f"--ray-address: the Ray cluster of --executor ray, not --executor {args.executor}"
        )
    if not args.max_demonstrations and not args.time_limit:
        problems.append(
            "--max-demos, --time-limit: both 0 (no limit): the run would be unbounded; give one"
        )
    out: Path | None = None
    passed_over = None
    if stored is not None:
        out = stored.folder
    elif args.out:
        out = Path(args.out)
        problems += check_new_folder(out, args.overwrite)
    elif sc is not None:
        if args.overwrite:
            out = Path("out") / f"synthesize-{sc.name}"
        else:
            out, passed_over = default_folder(sc.name)
    resume = None
    if stored is not None and not problems:
        from ej_gym.certificates.controller import CertifiedController

        try:
            resume = (CertifiedController.load(stored.folder / "controller.npz"), stored.report)
        except (OSError, ValueError) as exc:
            problems.append(f"--resume: {stored.folder / 'controller.npz'}: {exc}")
    if problems:
        raise UsageError(problems) from cause  # --debug shows what failed first
    assert sc is not None and out is not None
    if args.design != "scenario":
        import warnings

        from ej_gym.task.scenario import DesignSpec, ScenarioWarning

        alpha = sc.design_spec.alpha if sc.design_spec.alpha > 0 else 0.5
        with warnings.catch_warnings():  # the scenario's warnings were shown when it loaded
            warnings.simplefilter("ignore", ScenarioWarning)
            sc = sc.replace(design_spec=DesignSpec(method=args.design, alpha=alpha))
    if args.torque_limits is not None or args.uncertainty is not None:
        import warnings

        from ej_gym.model.uncertainty import ModelUncertainty
        from ej_gym.task.scenario import ScenarioWarning

        changes: dict[str, Any] = {}
        if args.torque_limits is not None:
            limits = args.torque_limits
            changes["torque_limits"] = limits[0] if len(limits) == 1 else limits
        if args.uncertainty is not None:
            unc = args.uncertainty
            changes["uncertainty"] = (
                ModelUncertainty(unc, sc.n_links)
                if isinstance(unc, dict)
                else ModelUncertainty.uniform(unc, sc.n_links)
            )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ScenarioWarning)
            try:
                sc = sc.replace(**changes)
            except ValueError as exc:
                option = "--torque-limits" if "torque" in str(exc) else "--uncertainty"
                raise UsageError([f"{option}: {exc}"]) from None
    if resume is not None and resume[0].scenario.fingerprint() != sc.fingerprint():
        raise UsageError([f"--resume: {out} holds a run of another scenario than {args.scenario}"])
    return _Plan(sc, out, passed_over, resume, overwrite=bool(args.overwrite and not args.resume))


def _torque_limits(text: str) -> list[float]:
    """``--torque-limits``: positive numbers separated by commas."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a number or numbers separated by commas"
        ) from None
    if not values or any(not (v > 0 and v < float("inf")) for v in values):
        raise argparse.ArgumentTypeError(f"every limit must be a finite number > 0, got {text!r}")
    return values


def _relative_error(text: str) -> float | dict[str, float]:
    """``--uncertainty``: one number in ``[0, 1)`` (every field), or ``field=number`` pairs
    separated by commas (those fields only, the others exact)."""
    from ej_gym.model.uncertainty import UNCERTAIN_FIELDS

    def number(item: str, where: str) -> float:
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{where}{item!r} is not a number") from None
        if not 0.0 <= value < 1.0:
            raise argparse.ArgumentTypeError(f"{where}must be in [0, 1), got {item!r}")
        return value

    if "=" not in text:
        return number(text, "")
    out: dict[str, float] = {}
    for pair in text.split(","):
        name, sep, item = (part.strip() for part in pair.partition("="))
        if not sep or name not in UNCERTAIN_FIELDS:
            raise argparse.ArgumentTypeError(
                f"{pair!r}: expected FIELD=EPS with FIELD one of {', '.join(UNCERTAIN_FIELDS)}"
            )
        if name in out:
            raise argparse.ArgumentTypeError(f"{name} given twice")
        out[name] = number(item, f"{name}: ")
    return out


def config_from_args(args: argparse.Namespace, workers: int) -> SynthesisConfig:
    """The :class:`SynthesisConfig` of the command line: every field its option sets (0 for
    None where the option takes it), the progress bar by :func:`progress_enabled`, ``workers``
    as resolved."""
    values: dict[str, Any] = {}
    for name in CONFIG_FIELDS:
        s = setting_of(name)
        if s.option is None:
            continue
        value = getattr(args, name)
        values[name] = None if s.zero_is_none and value == 0 else value
    values["workers"] = workers
    values["progress"] = progress_enabled(args)
    return config_for("ej-gym synthesize", **values)


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym synthesize``; the exit status (see the module docstring).

    Raises:
        UsageError: every mistake of the command line (checked before anything runs).
    """
    plan = _plan(args)
    out = plan.out
    if plan.passed_over is not None:
        say(f"ej-gym synthesize: {plan.passed_over} holds an earlier run: writing to {out} "
            f"(--resume {plan.passed_over} continues that one)")  # fmt: skip
    if plan.overwrite:
        clear_outputs(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunFolder(out)
    try:
        return _run(args, plan)
    finally:
        lock.release()


def _run(args: argparse.Namespace, plan: _Plan) -> int:
    import json

    from ej_gym.cli.summary import certificate_claim, failure_digest
    from ej_gym.coverage.registry import make_coverage
    from ej_gym.synthesis import COVERAGE_METHODS, synthesize

    sc, out, resume = plan.scenario, plan.out, plan.resume
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    config = config_from_args(args, workers)
    say(f"ej-gym synthesize: scenario {sc.name} (N = {sc.n_links}), target certified coverage "
        f"{config.target_coverage:g}")  # fmt: skip
    # synthesis certifies every demonstration in full: a demonstrator's own check is repeated work
    demonstrator, description = make_demonstrator(
        args.demonstrator, sc, args.plan_time, certify=False
    )
    say(f"  demonstrator: {description}")
    executor = args.executor
    if executor == "auto" and config.ray_address is not None:
        executor = "ray"
    elif executor == "auto":
        executor = "process" if workers > 1 and picklable(demonstrator) else "local"
    budget = []
    if config.max_demonstrations is not None:
        budget.append(f"{config.max_demonstrations} demonstrations")
    if config.time_limit is not None:
        budget.append(f"a deadline at {config.time_limit:g} s")
    pieces = certificate_claim(sc, config.per_link)
    say(f"  executor: {executor}, {workers} worker(s) per round; seed {config.seed}; budget: "
        f"{' or '.join(budget) or 'none'}; certificate: {pieces}; strategy "
        f"{config.strategy}; refine {'on' if config.refine else 'off'}; reuse paths "
        f"{'on' if config.reuse_paths else 'off'}; design "
        f"{sc.design.method} (alpha {sc.design.alpha:g}, P_11 "
        f"{float(sc.design.P[0, 0, 0]):.3f})")  # fmt: skip
    cli_args = {
        k: v for k, v in vars(args).items()
        if k not in ("func", "quiet", "verbose", "json", "given", "parser", "checks", "started")
    }  # fmt: skip
    if resume is not None:
        say(f"  resuming the run in {out} ({len(resume[1].get('records', []))} demonstrations "
            "recorded)")  # fmt: skip

    def checkpoint(ctrl: Any, report: Any) -> None:
        # uncompressed: several times faster to write; write_outputs saves the result compressed
        rep = report.to_dict()
        rep["cli_args"] = cli_args
        atomic_save(ctrl, out / "controller.npz", compress=False)
        atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")

    cov = make_coverage(COVERAGE_METHODS[config.strategy], sc)
    ctrl, report = synthesize(
        sc, demonstrator, config=config, executor=executor, coverage=cov,
        checkpoint=checkpoint, resume=resume,
    )  # fmt: skip
    checkpoint(ctrl, report)  # the result is safe before the figures are drawn
    rep = report.to_dict()
    rep["cli_args"] = cli_args
    est = report.estimated
    reached = "reached" if report.target_reached else "NOT reached"
    say(f"  stopped: {report.stop_message} after {report.n_demonstrations} demonstrations "
        f"({report.n_successes} certified, {report.n_failures} failed) in "
        f"{report.wall_time:.1f} s")  # fmt: skip
    digest = failure_digest(report.records)
    if digest is not None:
        say(f"  nothing certified; most often: {digest}")
    say(f"  certified coverage (lower bound): {report.certified_fraction:.4f}; target "
        f"{config.target_coverage:g} {reached}")  # fmt: skip
    say(f"  estimated coverage (Monte Carlo, {est['n_samples']} samples): {est['fraction']:.4f} "
        f"[{est['low']:.4f}, {est['high']:.4f}] 95 % CI")  # fmt: skip
    files = write_outputs(out, sc, ctrl, report, cov, description)
    rep["files"] = {k: str(v) for k, v in files.items()}
    rep["demonstrator_description"] = description
    rep["total_time"] = command_time(args)
    atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")
    say(f"  wrote {', '.join(sorted(p.name for p in files.values()))} and report.json to {out}")
    say(f"  check it: ej-gym verify {out / 'controller.npz'}")
    say(f"  total wall time {rep['total_time']:.1f} s (start-up, synthesis, files and figures)")
    status = 0 if report.target_reached else EXIT_NOT_REACHED
    if report.stop_reason == "target_unreachable":
        status = EXIT_UNREACHABLE
    if report.stop_reason == "interrupted":
        say(f"  interrupted: continue with ej-gym synthesize --resume {out}")
        status = _EXIT_INTERRUPTED
    if args.json:
        emit_json("synthesize", status, {
            "scenario": sc.name, "demonstrator": description, "out": str(out),
            "target": config.target_coverage, "target_reached": report.target_reached,
            "stop_reason": report.stop_reason, "stop_message": report.stop_message,
            "n_demonstrations": report.n_demonstrations, "n_successes": report.n_successes,
            "n_failures": report.n_failures, "n_balls": len(ctrl),
            "certified_fraction": report.certified_fraction,
            "estimated": {k: est[k] for k in ("fraction", "low", "high", "n_samples")},
            "init_collisions": report.init_collisions,
            "wall_time": report.wall_time, "total_time": rep["total_time"],
            "files": [*sorted(p.name for p in files.values()), "report.json"],
        })  # fmt: skip
    return status


def write_outputs(
    out: Path, sc: Any, ctrl: Any, report: Any, cov: Any, description: str
) -> dict[str, Path]:
    """Controller, summary and figures (the report is written by the caller)."""
    import matplotlib

    matplotlib.use("Agg")
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.plotting.animation import plot_nominal_paths, rollout_gif
    from ej_gym.plotting.coverage_plot import plot_coverage

    files = {"controller": atomic_save(ctrl, out / "controller.npz")}
    (out / "summary.md").write_text(synthesis_summary_markdown(sc, report, description))
    files["summary"] = out / "summary.md"
    arrivals = [r.arrival_time for r in report.records if r.success]
    fig = plot_nominal_paths(sc, ctrl.balls, arrival_times=arrivals)
    fig.savefig(out / "nominal_trajectories.png", dpi=100)
    files["nominal_trajectories"] = out / "nominal_trajectories.png"
    fig = plot_coverage(cov, estimate=report.estimated, history=report.records,
                        target=report.settings["target_coverage"])  # fmt: skip
    fig.savefig(out / "coverage.png", dpi=100)
    files["coverage"] = out / "coverage.png"
    # the GIF draws a ball's tube: the largest single-ball radius (box-only balls have none)
    best = max(range(len(ctrl)), key=lambda j: ctrl.balls[j].delta, default=None)
    cert = None
    if best is not None and ctrl.balls[best].delta > 0.0:
        ball = ctrl.balls[best]
        cert = certify_rollout(sc, ball.x0, ball.v)
    if cert is not None and cert.arrival_time is not None:
        files["rollout"] = rollout_gif(sc, cert, out / "rollout.gif", n_frames=60)
    elif len(ctrl):
        say("  no ball with a single-ball radius (box certificates only): rollout.gif not written")
    else:
        say("  no certified ball: rollout.gif not written")
    return files


def _number_type(s: Setting) -> Any:
    """The option type of a number setting: the value, checked against the setting's range
    (``argparse.ArgumentTypeError`` naming the range)."""
    kind = int if s.kind == "int" else float

    def convert(text: str) -> Any:
        value = finite_number(text, kind)
        bad_low = s.low is not None and (value < s.low or (s.open_low and value == s.low))
        bad_high = s.high is not None and (value > s.high or (s.open_high and value == s.high))
        if bad_low or bad_high:
            shown = range_text(s).split(" ", 2)[-1] if s.high is not None else None
            if shown is None:
                shown = f"{'>' if s.open_low else '>='} {s.low:g}"
            raise argparse.ArgumentTypeError(f"must be {shown}, got {text}")
        return value

    convert.__name__ = kind.__name__
    return convert


def _text(text: str) -> str:
    """The option type of a text setting: a non-empty string (surrounding blanks dropped)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must be a non-empty string")
    return text.strip()


def _help(s: Setting, default: Any) -> str:
    """The option's help: what it does, its unit and its default, in words."""
    if default is None:
        shown = s.cli_none or s.none or "none"
    elif isinstance(default, bool):
        shown = "on" if default else "off"
    else:
        shown = f"{default:g}" if isinstance(default, float) else str(default)
    parts = [f"in {s.unit}"] if s.unit else []
    parts.append(f"default: {shown}")
    if s.zero_is_none:
        parts.append(f"0: {s.cli_none or s.none or 'none'}")
    return f"{s.help} ({'; '.join(parts)})"


def add_setting_options(parser: argparse.ArgumentParser) -> None:
    """Add an option for every :class:`~ej_gym.synthesis.SynthesisConfig` field whose metadata
    names one (:attr:`~ej_gym.synthesis.config.Setting.option`), with its type, range, default
    and help from the metadata; its destination is the field's name."""
    group = parser.add_argument_group("settings (SynthesisConfig; the table in docs/cli.md)")
    for f in dataclasses.fields(SynthesisConfig):
        s = setting_of(f.name)
        if s.option is None:
            continue
        default = s.cli_default if s.has_cli_default else f.default
        if s.kind in ("bool", "flag"):
            pair = group.add_mutually_exclusive_group()
            pair.add_argument(
                s.option, dest=f.name, action="store_true", default=default,
                help=_help(s, default),
            )  # fmt: skip
            if s.off_option:
                pair.add_argument(
                    s.off_option, dest=f.name, action="store_false", default=default,
                    help=f"the opposite of {s.option}",
                )  # fmt: skip
        elif s.kind == "choice":
            group.add_argument(
                s.option, dest=f.name, default=default, choices=list(s.choices),
                help=_help(s, default),
            )  # fmt: skip
        elif s.kind == "text":
            group.add_argument(
                s.option, dest=f.name, type=_text, default=default, metavar="TEXT",
                help=_help(s, default),
            )  # fmt: skip
        else:
            group.add_argument(
                s.option, dest=f.name, type=_number_type(s), default=default,
                metavar=s.unit.upper() if s.unit else "N" if s.kind == "int" else "X",
                help=_help(s, default),
            )  # fmt: skip


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    syn = subparsers.add_parser(
        "synthesize",
        help="cover Init with certified sets from demonstrations (the main job)",
        description="Synthesise a certified controller: repeatedly demonstrate from the largest "
        "uncovered box of Init, certify the rollout and subtract its certified box from the "
        "uncovered ones (see --strategy), until the certified coverage reaches the target or "
        "the budget ends: the demonstration budget, or the deadline (--time-limit), after which "
        "no demonstration starts, those in flight finish, and the run writes what it did. "
        "Writes controller.npz, report.json, summary.md, nominal_trajectories.png, "
        "coverage.png and rollout.gif into --out; a folder that holds a run is never rewritten "
        "without --overwrite, and only --resume continues one. Exit status: 0 the target was "
        "reached, 3 not reached, 4 out of reach (more of Init collides than it leaves), 130 "
        "interrupted, 2 a usage error.",
    )
    syn.add_argument("--scenario", default="paper-5r", help="a preset name or a scenario TOML file")
    syn.add_argument(
        "--demonstrator",
        default=None,
        metavar="{" + ",".join(demonstrators.usages()) + "}",
        help="who demonstrates (default: RRT when the planners package and OMPL import, else "
        "the witness path)",
    )
    syn.add_argument(
        "--plan-time", type=positive_float, default=None, metavar="S",
        help="planning time limit of each demonstration, in s, for planners that take one "
        "(default: the planner's own)",
    )  # fmt: skip
    syn.add_argument(
        "--out", default=None, metavar="DIR",
        help="output folder (default: out/synthesize-SCENARIO, or the first free "
        "out/synthesize-SCENARIO-2, -3, ... when it holds a run); a folder given here that "
        "holds a run is refused (see --resume, --overwrite)",
    )  # fmt: skip
    syn.add_argument(
        "--executor",
        default="auto",
        choices=["auto", "local", "process", "ray"],
        help="where the demonstrations run: in this process (local), a process pool or Ray; "
        "auto: a process pool with 2 or more workers, else local",
    )
    syn.add_argument(
        "--design",
        default="scenario",
        choices=["scenario", "sdp", "lqr", "robust"],
        help="the linear design: the scenario's, or SDP, LQR or the robust design (real poles at "
        "the gain bound, LinearDesign.robust) with its decay rate; the robust design's gains "
        "often need a larger action_scale than a preset's (set it in a scenario file)",
    )
    syn.add_argument(
        "--torque-limits",
        default=None,
        type=_torque_limits,
        metavar="N_M",
        help="motor torque limits in N m, one number or one per link separated by commas "
        "(default: the scenario's): every certificate then also proves the commanded torque "
        "stays within them",
    )
    syn.add_argument(
        "--uncertainty",
        default=None,
        type=_relative_error,
        metavar="EPS",
        help="a relative error bound in [0, 1) on every mass, inertia, centre of mass, "
        "stiffness, damping and motor inertia, or FIELD=EPS pairs separated by commas for some "
        "of them (default: the scenario's): every certificate then holds for every plant "
        "within it",
    )
    syn.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the stopped or interrupted run in DIR with its recorded settings (the "
        "target, the budgets and the final estimate may be given anew; another value of a "
        "recorded setting is refused; default: a new run)",
    )
    syn.add_argument(
        "--overwrite", action="store_true",
        help="replace the results in --out (or the default folder) instead of refusing a "
        "folder that holds a run",
    )  # fmt: skip
    syn.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_setting_options(syn)
    syn.set_defaults(func=run, parser=syn, checks=quick_checks)
    return syn
