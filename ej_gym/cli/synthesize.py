"""``ej-gym synthesize``: the main job. Covers a scenario's Init with certified balls
(:func:`ej_gym.synthesis.synthesize`) from a demonstrator's demonstrations (any name of
:mod:`ej_gym.demonstrators.registry`), with a progress bar, and writes the controller
(``controller.npz``), ``report.json``, ``summary.md`` and figures (``nominal_trajectories.png``,
``coverage.png``, ``rollout.gif``). With no arguments it runs on the default scenario (``paper-5r``)
for a bounded time.

Long runs never lose work: the controller and report are checkpointed into the output folder as
the run goes (every 10 s, atomically: written to a temporary file in the same folder, then
renamed), SIGINT (Ctrl-C) and SIGTERM end the run after its current round and write the partial
result (``stop_reason = "interrupted"``, exit status 130), and ``--resume DIR`` continues a
stopped or interrupted run with its recorded settings (the budgets may be given anew) to the
result one run with that demonstration budget gives. A non-empty output folder is refused unless
it holds a run with the same settings (then it is resumed) or ``--overwrite`` is given; a lock
file keeps two runs out of one folder.

Exit status: 0 the target was reached; 3 the run stopped without reaching it; 130 interrupted;
2 a usage error."""

from __future__ import annotations

import argparse
import inspect
import os
import time
from pathlib import Path
from typing import Any

from ej_gym.cli.common import (
    check_output_dir,
    emit_json,
    fraction,
    make_demonstrator,
    nonnegative_float,
    nonnegative_int,
    picklable,
    positive_float,
    positive_int,
    progress_enabled,
    say,
    share,
    unit_interval,
)
from ej_gym.cli.summary import synthesis_summary_markdown
from ej_gym.demonstrators import registry as demonstrators

__all__ = ["OUTPUTS", "add_parser", "run", "write_outputs"]


OUTPUTS = (
    "controller.npz", "report.json", "summary.md", "nominal_trajectories.png", "coverage.png",
    "rollout.gif",
)  # fmt: skip
"""The files a run writes into its output folder."""
_RESUMED_OPTIONS = (
    "scenario", "demonstrator", "plan_time", "workers", "executor", "seed", "per_link",
    "estimate_every", "strategy", "cell_order", "design", "refine",
    "refine_candidates", "flush", "reuse_paths",
)  # fmt: skip
_EXIT_NOT_REACHED = 3
_EXIT_INTERRUPTED = 130


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _atomic_save(ctrl: Any, path: Path, compress: bool = True) -> Path:
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    ctrl.save(tmp, compress=compress)
    os.replace(tmp, path)
    return path


class _Lock:
    """``out/.lock`` holding this process's id, created exclusively; a lock whose process is gone
    is taken over."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ValueError(
                        f"--out: {out} is in use by another ej-gym synthesize (process {pid}); "
                        f"wait for it or remove {self.path} if it is gone"
                    ) from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return
        raise ValueError(f"--out: could not lock {out}")  # pragma: no cover

    def release(self) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _prepare_output(args: argparse.Namespace, out: Path) -> tuple[Any, Any] | None:
    """Check the output folder; the ``(controller, report dict)`` to resume, or None."""
    import json

    from ej_gym.certificates.controller import CertifiedController

    check_output_dir(out)
    present = [p.name for p in out.iterdir() if p.name != ".lock"] if out.exists() else []
    if not present:
        if args.resume:
            raise ValueError(f"--resume: {out} holds no run to resume")
        return None
    if args.overwrite:
        for name in OUTPUTS:
            (out / name).unlink(missing_ok=True)
        return None
    report_path, ctrl_path = out / "report.json", out / "controller.npz"
    if not (report_path.is_file() and ctrl_path.is_file()):
        raise ValueError(
            f"--out: {out} is not empty and holds no resumable run (report.json and "
            "controller.npz); give another folder or --overwrite"
        )
    try:
        data = json.loads(report_path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--resume: {report_path}: not a readable report ({exc})") from None
    stored = data.get("cli_args", {})
    if args.resume:
        for key in _RESUMED_OPTIONS:
            if key in stored:
                setattr(args, key, stored[key])
        if "flush" not in stored and stored.get("strategy", "boxes") == "boxes":
            args.flush = 0.0  # recorded before the option existed: start points at centres
        if "reuse_paths" not in stored:
            args.reuse_paths = False  # recorded before the option existed: never reused
    else:
        for key in _RESUMED_OPTIONS:
            if key in stored and stored[key] != getattr(args, key):
                raise ValueError(
                    f"--out: {out} holds a run with other settings ({key.replace('_', '-')}: "
                    f"{stored[key]!r} there, {getattr(args, key)!r} here); give another folder, "
                    "--resume it, or --overwrite"
                )
    return CertifiedController.load(ctrl_path), data


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym synthesize``; the exit status (see the module docstring)."""
    out = Path(args.resume or args.out or "")
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise ValueError("--resume DIR writes into DIR: give --out only with the same folder")
    if not args.resume and not args.out:
        from ej_gym.task.scenario import load_scenario

        out = Path("out") / f"synthesize-{load_scenario(args.scenario).name}"
    resume = _prepare_output(args, out)
    out.mkdir(parents=True, exist_ok=True)
    lock = _Lock(out)
    try:
        return _run(args, out, resume)
    finally:
        lock.release()


def _run(args: argparse.Namespace, out: Path, resume: tuple[Any, Any] | None) -> int:
    import json

    from ej_gym.coverage.registry import make_coverage
    from ej_gym.synthesis import COVERAGE_METHODS, synthesize
    from ej_gym.task.scenario import load_scenario

    t_start = time.perf_counter()
    sc = load_scenario(args.scenario)
    if args.design != "scenario":
        from ej_gym.task.scenario import DesignSpec

        alpha = sc.design_spec.alpha if sc.design_spec.alpha > 0 else 0.5
        sc = sc.replace(design_spec=DesignSpec(method=args.design, alpha=alpha))
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    say(f"ej-gym synthesize: scenario {sc.name} (N = {sc.n_links}), target certified coverage "
        f"{args.target}")  # fmt: skip
    # synthesis certifies every demonstration in full: a demonstrator's own check is repeated work
    demonstrator, description = make_demonstrator(
        args.demonstrator, sc, args.plan_time, certify=False
    )
    say(f"  demonstrator: {description}")
    executor = args.executor
    if executor == "auto":
        executor = "process" if workers > 1 and picklable(demonstrator) else "local"
    time_limit = args.time_limit if args.time_limit and args.time_limit > 0 else None
    max_demos = args.max_demos if args.max_demos and args.max_demos > 0 else None
    budget = []
    if max_demos is not None:
        budget.append(f"{max_demos} demonstrations")
    if time_limit is not None:
        budget.append(f"{time_limit:g} s")
    pieces = "box, per-link and single ball" if args.per_link else "box and single ball"
    say(f"  executor: {executor}, {workers} worker(s) per round; seed {args.seed}; budget: "
        f"{' or '.join(budget) or 'none'}; certificate: {pieces}; strategy "
        f"{args.strategy}; refine {'on' if args.refine else 'off'}; reuse paths "
        f"{'on' if args.reuse_paths else 'off'}; design "
        f"{sc.design.method} (alpha {sc.design.alpha:g}, P_11 "
        f"{float(sc.design.P[0, 0, 0]):.3f})")  # fmt: skip
    cli_args = {
        k: v for k, v in vars(args).items() if k not in ("func", "quiet", "verbose", "json")
    }
    if resume is not None:
        say(f"  resuming the run in {out} ({len(resume[1].get('records', []))} demonstrations "
            "recorded)")  # fmt: skip
        if resume[0].scenario.fingerprint() != sc.fingerprint():
            raise ValueError(f"--resume: {out} holds a run of another scenario")

    def checkpoint(ctrl: Any, report: Any) -> None:
        # uncompressed: several times faster to write; write_outputs saves the result compressed
        rep = report.to_dict()
        rep["cli_args"] = cli_args
        _atomic_save(ctrl, out / "controller.npz", compress=False)
        _atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")

    cov = make_coverage(COVERAGE_METHODS[args.strategy], sc)
    ctrl, report = synthesize(
        sc, demonstrator, target_coverage=args.target, max_demonstrations=max_demos,
        time_limit=time_limit, seed=args.seed, executor=executor, workers=workers,
        per_link=args.per_link, estimate_every=args.estimate_every, coverage=cov,
        progress=progress_enabled(args), strategy=args.strategy, cell_order=args.cell_order,
        checkpoint=checkpoint, resume=resume, refine=args.refine,
        refine_candidates=args.refine_candidates, flush=args.flush,
        reuse_paths=args.reuse_paths, recount_share=args.recount_share,
    )  # fmt: skip
    checkpoint(ctrl, report)  # the result is safe before the figures are drawn
    rep = report.to_dict()
    rep["cli_args"] = cli_args
    est = report.estimated
    reached = "reached" if report.target_reached else "NOT reached"
    say(f"  stopped: {report.stop_message} after {report.n_demonstrations} demonstrations "
        f"({report.n_successes} certified, {report.n_failures} failed) in "
        f"{report.wall_time:.1f} s")  # fmt: skip
    say(f"  certified coverage (lower bound): {report.certified_fraction:.4f}; target "
        f"{args.target} {reached}")  # fmt: skip
    say(f"  estimated coverage (Monte Carlo, {est['n_samples']} samples): {est['fraction']:.4f} "
        f"[{est['low']:.4f}, {est['high']:.4f}] 95 % CI")  # fmt: skip
    files = write_outputs(out, sc, ctrl, report, cov, description)
    rep["files"] = {k: str(v) for k, v in files.items()}
    rep["demonstrator_description"] = description
    rep["total_time"] = time.perf_counter() - t_start
    _atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")
    say(f"  wrote {', '.join(sorted(p.name for p in files.values()))} and report.json to {out}")
    say(f"  check it: ej-gym verify {out / 'controller.npz'}")
    say(f"  total wall time {rep['total_time']:.1f} s (start-up, synthesis, files and figures)")
    status = 0 if report.target_reached else _EXIT_NOT_REACHED
    if report.stop_reason == "interrupted":
        say(f"  interrupted: continue with ej-gym synthesize --resume {out}")
        status = _EXIT_INTERRUPTED
    if args.json:
        emit_json("synthesize", status, {
            "scenario": sc.name, "demonstrator": description, "out": str(out),
            "target": args.target, "target_reached": report.target_reached,
            "stop_reason": report.stop_reason, "stop_message": report.stop_message,
            "n_demonstrations": report.n_demonstrations, "n_successes": report.n_successes,
            "n_failures": report.n_failures, "n_balls": len(ctrl),
            "certified_fraction": report.certified_fraction,
            "estimated": {k: est[k] for k in ("fraction", "low", "high", "n_samples")},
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

    files = {"controller": _atomic_save(ctrl, out / "controller.npz")}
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
    if len(ctrl):
        best = max(range(len(ctrl)), key=lambda j: ctrl.balls[j].delta)
        ball = ctrl.balls[best]
        cert = certify_rollout(sc, ball.x0, ball.v)
        files["rollout"] = rollout_gif(sc, cert, out / "rollout.gif", n_frames=60)
    else:
        say("  no certified ball: rollout.gif not written")
    return files


def _on_off(parser: Any, name: str, on_help: str, off_help: str) -> None:
    """``--NAME`` and ``--no-NAME`` (dashes for underscores) setting ``name``, the default that
    of :func:`~ej_gym.synthesis.synthesize`, said in the first one's help."""
    from ej_gym.synthesis import synthesize

    default = inspect.signature(synthesize).parameters[name].default
    flag = name.replace("_", "-")
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        f"--{flag}", dest=name, action="store_true", default=default,
        help=f"{on_help} (default: {'on' if default else 'off'})",
    )  # fmt: skip
    group.add_argument(f"--no-{flag}", dest=name, action="store_false", help=off_help)


def _valued(parser: Any, name: str, kind: Any, text: str) -> None:
    """``--NAME`` (dashes for underscores) of type ``kind`` setting ``name``, the default that of
    :func:`~ej_gym.synthesis.synthesize`, said at the end of its help ``text``."""
    from ej_gym.synthesis import synthesize

    parser.add_argument(
        f"--{name.replace('_', '-')}", type=kind,
        default=inspect.signature(synthesize).parameters[name].default,
        help=f"{text} (default: %(default)s)",
    )  # fmt: skip


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    from ej_gym.synthesis import STRATEGIES, synthesize

    default_strategy = inspect.signature(synthesize).parameters["strategy"].default
    syn = subparsers.add_parser(
        "synthesize",
        help="cover Init with certified balls from demonstrations (the main job)",
        description="Synthesise a certified controller: repeatedly demonstrate from the centre of "
        "the largest uncovered box of Init, certify the rollout and subtract its ball's certified "
        "boxes from the uncovered ones (see --strategy), until the certified coverage reaches the "
        "target or the budget ends. Writes controller.npz, report.json, summary.md, "
        "nominal_trajectories.png, coverage.png and rollout.gif.",
    )
    syn.add_argument("--scenario", default="paper-5r", help="preset or TOML file")
    syn.add_argument(
        "--demonstrator",
        default=None,
        metavar="{" + ",".join(demonstrators.usages()) + "}",
        help="who demonstrates (None: RRT when planners/OMPL import, else witness)",
    )
    syn.add_argument("--plan-time", type=positive_float, default=None, help="planner time limit, s")
    syn.add_argument("--target", type=fraction, default=0.99, help="certified coverage to reach")
    syn.add_argument(
        "--max-demos", type=nonnegative_int, default=None, help="demonstration budget (0: none)"
    )
    syn.add_argument(
        "--time-limit",
        type=nonnegative_float,
        default=120.0,
        help="time budget, s (0: none), checked between rounds",
    )
    syn.add_argument("--out", default=None, help="output folder (None: out/synthesize-<name>)")
    syn.add_argument(
        "--workers", type=positive_int, default=None, help="start points per round (None: CPUs)"
    )
    syn.add_argument(
        "--executor",
        default="auto",
        choices=["auto", "local", "process", "ray"],
        help="where the demonstrations run (auto: process with >= 2 workers, else local)",
    )
    syn.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    cert = syn.add_mutually_exclusive_group()
    cert.add_argument(
        "--per-link", dest="per_link", action="store_true", default=False,
        help="certify per-link radii too (the box certificate usually holds far more)",
    )  # fmt: skip
    cert.add_argument(
        "--single-ball",
        dest="per_link",
        action="store_false",
        help="no per-link radii: the single ball and the box (the default)",
    )
    syn.add_argument(
        "--estimate-every", type=positive_int, default=1, help="Monte Carlo estimate every k demos"
    )
    syn.add_argument(
        "--strategy",
        default=default_strategy,
        choices=list(STRATEGIES),
        help="start points (default: %(default)s): boxes: in the uncovered boxes of the exact box "
        "coverage with the most uncredited volume; cells: centres of the largest uncertified "
        "dyadic cells, split to each ball's size; balls: the uncovered point farthest from every "
        "ball",
    )
    syn.add_argument(
        "--cell-order",
        default="largest",
        choices=["largest", "fitted"],
        help="cells strategy: largest uncertified cells first (fewest demonstrations "
        "to the target) or cells split to their ball's size first (certified progress early)",
    )
    _on_off(
        syn, "refine",
        "refine every certified demonstration for a larger certified box (local deformations of "
        "its signal, each certified from scratch)",
        "take demonstrations as they are",
    )  # fmt: skip
    _on_off(
        syn, "reuse_paths",
        "try an earlier demonstration's path (of the latest certified planned ones, the one with "
        "the largest radius) from every other new start before planning; OMPL geometric planners "
        "only",
        "plan every demonstration",
    )  # fmt: skip
    _valued(
        syn, "flush", unit_interval,
        "boxes strategy: move each start point from its region's centre towards Init's centre "
        "while a box of this share of the recent certified half-widths still holds the region "
        "(0: the region's centre)",
    )  # fmt: skip
    _valued(
        syn, "recount_share", share,
        "with --time-limit: the share of it kept at the end for counting again, deeper, the "
        "boxes with the most volume not proven covered, then recounting the deep-counted boxes "
        "that certified boxes met since their last count (boxes strategy, beyond 12 Init "
        "dimensions; 0: none), below 1",
    )  # fmt: skip
    _valued(
        syn, "refine_candidates", positive_int,
        "with --refine: most deformed signals certified per demonstration",
    )  # fmt: skip
    syn.add_argument(
        "--design",
        default="scenario",
        choices=["scenario", "sdp", "lqr"],
        help="the linear design: the scenario's, or SDP / LQR with its alpha",
    )
    syn.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the stopped or interrupted run in DIR with its recorded settings (the "
        "budgets and target may be given anew)",
    )
    syn.add_argument(
        "--overwrite", action="store_true", help="replace the results in a non-empty --out"
    )
    syn.add_argument("--no-progress", action="store_true", help="no progress bar")
    syn.set_defaults(func=run)
    return syn
