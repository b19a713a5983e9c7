"""The command line of a comparison: ``scripts/compare_planners.py`` and ``ej-gym compare``."""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from planners.compare.config import ComparisonConfig
from planners.compare.runner import run_comparison

__all__ = [
    "build_parser",
    "config_from_args",
    "main",
]


_TEST_DEFAULTS = {
    "scenario": "planar-2r", "demonstrators": "RRT,RRTConnect", "samples": 2, "seeds": "0",
    "plan_time": 1.0, "kinodynamic_time": 2.0, "synthesis_time": 20.0, "synthesis_demos": 60,
    "executor": "local", "workers": 1,
}  # fmt: skip


_FULL_DEFAULTS = {
    "scenario": "paper-5r", "demonstrators": "RRT,RRTConnect,PRM,KPIECE1,kinodynamic",
    "samples": 30, "seeds": "0", "plan_time": 5.0, "kinodynamic_time": 10.0,
    "synthesis_time": 60.0, "synthesis_demos": 0, "executor": "auto", "workers": None,
}  # fmt: skip


def build_parser(prog: str = "compare_planners.py") -> argparse.ArgumentParser:
    """The command line of ``scripts/compare_planners.py`` and ``ej-gym compare``."""
    from ej_gym.cli.common import add_output_options  # here: importing planners.compare stays light
    from ej_gym.demonstrators import usages

    p = argparse.ArgumentParser(
        prog=prog,
        description="Compare demonstrators on a scenario: per-demonstration metrics over Init "
        "samples and seeds, a synthesis run per demonstrator, and summary.md, CSV files, plots "
        "and an OMPL benchmark database (Planner Arena) in --out. Resumable: rerun with the same "
        "--out to finish an interrupted comparison.",
    )
    add = p.add_argument
    add("--scenario", help="preset or TOML file (default paper-5r; --test: planar-2r)")
    add("--demonstrators", help="comma-separated registered names, case-insensitive: "
        f"{', '.join(usages())} (default {_FULL_DEFAULTS['demonstrators']})")  # fmt: skip
    add("--samples", type=int, help="Init samples per seed (default 30)")
    add("--seed", "--seeds", dest="seeds", metavar="SEED[,SEED...]",
        help="random seed, or comma-separated seeds (default 0)")  # fmt: skip
    add("--plan-time", type=float, help="geometric planner time limit per attempt, s (default 5)")
    add("--kinodynamic-time", type=float, help="the kinodynamic planners' time limit, s "
        "(default 10)")  # fmt: skip
    add("--time-limit", "--synthesis-time", dest="synthesis_time", type=float, metavar="SECONDS",
        help="synthesis time budget per run, s (0: none; default 60)")  # fmt: skip
    add("--synthesis-demos", type=int, help="synthesis demonstration budget (0: none; default 0)")
    add("--synthesis-seeds", type=int, default=1, help="synthesis runs per demonstrator (the "
        "first seeds; 0: no synthesis; default 1)")  # fmt: skip
    add("--executor", choices=["auto", "local", "process", "ray"],
        help="where runs go (auto: process with >= 2 workers, else local)")  # fmt: skip
    add("--workers", type=int, help="processes / CPUs (default: CPU count)")
    add("--single-ball", action="store_true", help="no per-link radii")
    add("--out", help="output folder, also the resume state (default out/compare-<scenario>)")
    add("--test", action="store_true", help="smoke mode: planar-2r, RRT and RRTConnect, "
        "2 samples, synthesis of at most 60 demonstrations or 20 s, in-process (explicit "
        "options win)")  # fmt: skip
    add("--no-progress", action="store_true", help="no progress bars")
    add_output_options(p)
    return p


def config_from_args(args: argparse.Namespace) -> tuple[ComparisonConfig, Path]:
    """The :class:`ComparisonConfig` and output folder of parsed arguments."""
    from ej_gym.cli.common import progress_enabled

    defaults = _TEST_DEFAULTS if args.test else _FULL_DEFAULTS

    def get(name: str) -> Any:
        value = getattr(args, name)
        return defaults[name] if value is None else value

    try:
        seeds = tuple(int(s) for s in str(get("seeds")).split(",") if s.strip())
    except ValueError:
        raise ValueError(f"--seed/--seeds: comma-separated integers, got {args.seeds!r}") from None
    workers = get("workers")
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    executor = get("executor")
    if executor == "auto":
        executor = "process" if workers > 1 else "local"
    syn_time = get("synthesis_time")
    syn_demos = get("synthesis_demos")
    for name, value in (("--time-limit", syn_time), ("--synthesis-demos", syn_demos),
                        ("--synthesis-seeds", args.synthesis_seeds)):  # fmt: skip
        if value < 0:
            raise ValueError(f"{name}: must be >= 0, got {value}")
    config = ComparisonConfig(
        scenario=str(get("scenario")),
        demonstrators=tuple(d for d in str(get("demonstrators")).split(",") if d.strip()),
        samples=int(get("samples")), seeds=seeds, plan_time=float(get("plan_time")),
        kinodynamic_time=float(get("kinodynamic_time")),
        synthesis_time=float(syn_time) if syn_time > 0 else None,
        synthesis_demos=int(syn_demos) if syn_demos > 0 else None,
        synthesis_seeds=min(int(args.synthesis_seeds), len(seeds)),
        executor=executor, workers=workers, per_link=not args.single_ball,
        progress=progress_enabled(args),
    )  # fmt: skip
    name = Path(config.scenario).stem
    out = Path(args.out) if args.out else Path("out") / f"compare-{name}"
    return config, out


def main(argv: Sequence[str] | None = None, prog: str = "compare_planners.py") -> int:
    """Run the comparison command line; 0 on success, 2 on bad input (printed). With
    ``--json`` stdout holds one JSON object, the comparison's summary (``docs/cli.md``)."""
    from ej_gym.cli.common import configure_output, emit_json, say

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(prog).parse_args(argv)
    configure_output(args)
    try:
        config, out = config_from_args(args)
        head = prog.split()
        command = shlex.join([*(["python"] if head[0].endswith(".py") else []), *head, *argv])
        result = run_comparison(config, out, command=command)
    except (ValueError, ImportError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    say(f"compare: {result.new_runs} new run(s), {result.skipped_runs} resumed from "
        f"runs.csv{' (a partial trailing line was cut off)' if result.cut_partial else ''}; "
        f"{result.new_synthesis} new synthesis run(s); {result.wall_time:.1f} s")  # fmt: skip
    summary = result.files["summary"].read_text()
    say(summary.split("## Files")[0].rstrip())
    names = sorted(p.name for p in result.files.values())
    say(f"\ncompare: wrote {', '.join(names)} to {out}")
    if args.json:
        emit_json("compare", 0, {
            "scenario": config.scenario, "demonstrators": list(config.demonstrators),
            "samples": config.samples, "seeds": list(config.seeds), "out": str(out),
            "new_runs": result.new_runs, "resumed_runs": result.skipped_runs,
            "new_synthesis": result.new_synthesis, "wall_time": result.wall_time,
            "demonstrations": _per_demonstrator(result),
            "synthesis": [dataclasses.asdict(r) for r in result.synthesis], "files": names,
        })  # fmt: skip
    return 0


def _per_demonstrator(result: Any) -> dict[str, dict[str, Any]]:
    """Per demonstrator label: runs, certified runs, mean delta of the certified ones."""
    table: dict[str, dict[str, Any]] = {}
    for r in result.runs:
        row = table.setdefault(r.demonstrator, {"runs": 0, "certified": 0, "deltas": []})
        row["runs"] += 1
        if r.certified:
            row["certified"] += 1
            row["deltas"].append(r.delta)
    for row in table.values():
        deltas = [d for d in row.pop("deltas") if d is not None]
        row["mean_delta"] = sum(deltas) / len(deltas) if deltas else None
    return table
