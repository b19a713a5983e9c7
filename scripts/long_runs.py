"""Long synthesis runs at 10 and 20 links (and the three shipped SB3 policies on paper-5r), as
a table.

Runs ``ej-gym synthesize`` with its defaults (RRT through OMPL, the box-driven strategy,
box and single-ball certificates, 2 process workers, seed 0) for each case, then reads each
run's ``report.json`` and prints one markdown row per run: the demonstrations and seconds of
synthesis at which the certified coverage (a proven lower bound) first reached 25 %, 50 %, 75 %,
90 %, 95 %, 98 % and 99 %, the certified and estimated coverage at the end, and the command's
whole wall time (start-up, files and figures included). A level that only a run's final
recounts (``--recount-share``) reached is given at their end, marked "(final recounts)".

Usage::

    python scripts/long_runs.py --out docs/synthesis/long-runs      # all eight, about 3.5 hours
    python scripts/long_runs.py --only planar-10r --out DIR
    python scripts/long_runs.py --test                               # a seconds-long smoke run

With ``--out`` the table goes to ``DIR/long_runs.md``, and each run's ``summary.md`` and
``coverage.png`` are copied there as ``NAME-summary.md`` and ``NAME-coverage.png``. With
``--runs RUNS`` each run's whole output folder is kept as ``RUNS/NAME`` (its controller and report,
for ``scripts/coverage_replay.py``), else it goes with a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LEVELS = (0.25, 0.5, 0.75, 0.9, 0.95, 0.98, 0.99)

POLICIES = "planners/policies"

# name, ej-gym synthesize arguments, time limit (s)
CASES = (
    ("planar-10r", ["--scenario", "planar-10r"], 300),
    ("planar-20r", ["--scenario", "planar-20r"], 3600),
    ("planar-20r-reuse", ["--scenario", "planar-20r", "--reuse-paths"], 3600),
    ("planar-20r-recount", ["--scenario", "planar-20r", "--recount-share", "0.05"], 3600),
    ("paper-5r-sb3", ["--scenario", "paper-5r", "--demonstrator", "sb3"], 180),
    ("paper-5r-sb3-scratch",
     ["--scenario", "paper-5r", "--demonstrator", f"sb3:{POLICIES}/paper-5r-ppo-scratch.zip"], 180),
    ("paper-5r-sb3-dwell",
     ["--scenario", "paper-5r", "--demonstrator", f"sb3:{POLICIES}/paper-5r-ppo-dwell.zip"], 180),
    ("paper-5r-sb3-td3",
     ["--scenario", "paper-5r", "--demonstrator", f"sb3:{POLICIES}/paper-5r-td3-scratch.zip"], 180),
)  # fmt: skip


def level_cells(records: list[dict], levels=LEVELS, recounts: dict | None = None) -> list[str]:
    """``"demos, seconds"`` at which the certified fraction first reached each level; for a
    level that only the final recounts (``recounts``: the report's ``final_recounts``) reached,
    ``"demos, seconds (final recounts)"`` with the seconds at their end; else ``"not reached"``
    (and ``"-"`` after the first level not reached)."""
    cells = []
    missed = False
    for level in levels:
        hit = next((r for r in records if r["certified_fraction"] >= level), None)
        if hit is None and recounts is not None and recounts["certified_after"] >= level:
            cells.append(f"{len(records)}, {recounts['elapsed']:.1f} s (final recounts)")
        elif hit is None:
            cells.append("-" if missed else "not reached")
            missed = True
        else:
            cells.append(f"{hit['index'] + 1}, {hit['elapsed']:.1f} s")
    return cells


def run_synthesize(
    name: str, args: list[str], limit: float, run_dir: Path, test: bool
) -> tuple[dict, dict, float]:
    """``ej-gym synthesize ARGS --time-limit LIMIT --out RUN_DIR --json`` as a subprocess (4
    demonstrations with ``test``): its JSON summary, its ``report.json`` and the command's wall
    time, s.

    Raises:
        RuntimeError: the command exited with neither 0 nor 3 (its status and the end of its
            error output, labelled ``name``).
    """
    cmd = [
        sys.executable, "-m", "ej_gym.cli", "synthesize", *args, "--time-limit", str(limit),
        "--out", str(run_dir), "--overwrite", "--no-progress", "--json",
    ]  # fmt: skip
    if test:
        cmd += ["--max-demos", "4"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    took = time.perf_counter() - t0
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"{name}: exit status {proc.returncode}\n{proc.stderr[-2000:]}")
    report = json.loads((run_dir / "report.json").read_text())
    return json.loads(proc.stdout), report, took


def run_case(name: str, args: list[str], limit: float, out: Path, test: bool) -> dict:
    """Run one case into ``out / name``; returns its row's fields."""
    run_dir = out / name
    summary, report, took = run_synthesize(name, args, limit, run_dir, test)
    records = report["records"]
    return {
        "name": name,
        "command": "ej-gym synthesize " + " ".join(args) + f" --time-limit {limit:g}",
        "limit": limit,
        "cells": level_cells(records, recounts=report.get("final_recounts")),
        "certified": report["certified_fraction"] if records else 0.0,
        "estimated": summary["estimated"]["fraction"],
        "demos": len(records),
        "total_time": summary.get("total_time", took),
        "run_dir": run_dir,
    }


def table(rows: list[dict]) -> str:
    """The markdown table of the runs."""
    head = ["scenario", *(f"{round(100 * lv)} %" for lv in LEVELS)]
    head += ["at the time limit: certified / estimated", "whole command"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        est = "-" if r["estimated"] is None else f"{r['estimated']:.4f}"
        end = f"{r['certified']:.4f} / {est} ({r['demos']} demonstrations)"
        cells = [f"{r['name']} ({r['limit']:g} s)", *r["cells"], end, f"{r['total_time']:.0f} s"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", action="append", choices=[c[0] for c in CASES], default=None)
    ap.add_argument("--out", type=Path, default=None, help="write the table and the runs' files")
    ap.add_argument("--runs", type=Path, default=None, help="keep each run's folder here")
    ap.add_argument("--test", action="store_true", help="4 demonstrations per case (smoke run)")
    args = ap.parse_args(argv)
    cases = [c for c in CASES if args.only is None or c[0] in args.only]
    with tempfile.TemporaryDirectory(prefix="ej-gym-long-runs-") as tmp:
        where = Path(tmp) if args.runs is None else args.runs
        rows = [run_case(n, a, lim, where, args.test) for n, a, lim in cases]
        text = table(rows)
        print(text, end="")
        for r in rows:
            print(f"{r['name']}: {r['command']}")
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "long_runs.md").write_text(text)
            for r in rows:
                for src, dst in (("summary.md", "summary.md"), ("coverage.png", "coverage.png")):
                    if (r["run_dir"] / src).exists():
                        shutil.copyfile(r["run_dir"] / src, args.out / f"{r['name']}-{dst}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
