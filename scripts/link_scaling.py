"""How synthesis grows with the number of links: demonstrations and time to 90 % and 99 %
certified coverage on the 2, 3, 5, 10, 20 and 30 link presets, with the default settings.

Runs ``ej-gym synthesize --scenario NAME --time-limit LIMIT`` for each preset (every other setting
the command's default: RRT through OMPL, the box-driven strategy, the adaptive count schedule,
one round proposed ahead, a process pool with one worker per CPU, seed 0, target 99 %), reads
each run's ``report.json`` and prints one markdown row per preset: the demonstrations and seconds
of synthesis at which the certified coverage (a proven lower bound) first reached 90 % and 99 %,
the certified coverage and the demonstrations at the end, and why the run stopped. The time
limits are the targets this project sets itself: 15 minutes at 20 links, 30 at 30 links.

Usage::

    python scripts/link_scaling.py --out docs/synthesis/links     # all six presets
    python scripts/link_scaling.py --only planar-10r --only planar-20r --out DIR
    python scripts/link_scaling.py --test                         # a seconds-long smoke run

With ``--out`` the table goes to ``DIR/link_scaling.md``, the runs' measures to
``DIR/link_scaling.json`` and a figure (demonstrations and seconds to each level against the
number of links, log scale) to ``DIR/link_scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the scripts beside this one

from long_runs import run_synthesize

LEVELS = (0.9, 0.99)

# preset, number of links, time limit (s)
CASES = (
    ("planar-2r", 2, 120),
    ("planar-3r", 3, 120),
    ("paper-5r", 5, 120),
    ("planar-10r", 10, 300),
    ("planar-20r", 20, 900),
    ("planar-30r", 30, 1800),
)


def first_reach(records: list[dict], level: float) -> tuple[int, float] | None:
    """``(demonstrations, seconds)`` at the first record whose certified fraction reached
    ``level`` (None when none did)."""
    for r in records:
        if r["certified_fraction"] >= level:
            return r["index"] + 1, float(r["elapsed"])
    return None


def run_case(name: str, links: int, limit: float, out: Path, test: bool) -> dict:
    """One preset's run into ``out / name``; returns its measures.

    Raises:
        RuntimeError: the command failed (its exit status and the end of its error output).
    """
    run_dir = out / name
    _, report, took = run_synthesize(name, ["--scenario", name], limit, run_dir, test)
    records = report["records"]
    return {
        "name": name,
        "links": links,
        "limit": limit,
        "reached": {f"{level:g}": first_reach(records, level) for level in LEVELS},
        "certified": float(report["certified_fraction"]) if records else 0.0,
        "demos": len(records),
        "stop_reason": report["stop_reason"],
        "synthesis_s": float(report["wall_time"]),
        "command_s": took,
    }


def _cell(hit: list | tuple | None) -> str:
    return "not reached" if hit is None else f"{hit[0]}, {hit[1]:.1f} s"


def table(rows: list[dict]) -> str:
    """The markdown table of the runs."""
    head = ["scenario", "N", "time limit"]
    head += [f"{round(100 * lv)} %: demos, s" for lv in LEVELS]
    head += ["certified at the end", "demonstrations", "stopped"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        cells = [r["name"], str(r["links"]), f"{r['limit']:g} s"]
        cells += [_cell(r["reached"][f"{lv:g}"]) for lv in LEVELS]
        cells += [f"{r['certified']:.4f}", str(r["demos"]), r["stop_reason"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    """Demonstrations and seconds to each level against the number of links (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    plotted = False
    for level, marker in zip(LEVELS, "os", strict=True):
        key = f"{level:g}"
        pts = [(r["links"], r["reached"][key]) for r in rows if r["reached"][key] is not None]
        if not pts:
            continue
        plotted = True
        label = f"{round(100 * level)} % certified"
        for ax, j in zip(axes, (0, 1), strict=True):
            ax.plot([p[0] for p in pts], [p[1][j] for p in pts], marker=marker, label=label)
    for ax, what in zip(axes, ("demonstrations", "synthesis wall time, s"), strict=True):
        ax.set_xscale("log")
        if plotted:
            ax.set_yscale("log")
        ax.set_xticks([r["links"] for r in rows], [str(r["links"]) for r in rows])
        ax.minorticks_off()
        ax.set_xlabel("links N")
        ax.set_ylabel(what)
        ax.grid(True, which="major", alpha=0.3)
    missed = [f"{r['name']} ({round(100 * lv)} %)" for r in rows for lv in LEVELS
              if r["reached"][f"{lv:g}"] is None]  # fmt: skip
    if missed:
        fig.text(0.01, 0.01, "not reached within the time limit: " + ", ".join(missed), fontsize=7)
    if plotted:
        axes[0].legend(fontsize=8)
    fig.suptitle("ej-gym synthesize, default settings: growth with the number of links")
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", action="append", choices=[c[0] for c in CASES], default=None)
    ap.add_argument("--out", type=Path, default=None, help="write the table, measures, figure")
    ap.add_argument("--test", action="store_true", help="4 demonstrations per case (smoke run)")
    args = ap.parse_args(argv)
    cases = [c for c in CASES if args.only is None or c[0] in args.only]
    rows = []
    with tempfile.TemporaryDirectory(prefix="ej-gym-link-scaling-") as tmp:
        for name, links, limit in cases:
            row = run_case(name, links, limit, Path(tmp), args.test)
            rows.append(row)
            print(
                f"{name}: {row['stop_reason']} after {row['demos']} demonstrations, certified "
                f"{row['certified']:.4f}", file=sys.stderr, flush=True,
            )  # fmt: skip
    text = table(rows)
    print(text, end="")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "link_scaling.md").write_text(text)
        machine = {"cpus": os.cpu_count(), "machine": platform.machine(),
                   "python": platform.python_version()}  # fmt: skip
        (args.out / "link_scaling.json").write_text(
            json.dumps({"machine": machine, "test": args.test, "runs": rows}, indent=1) + "\n"
        )
        figure(rows, args.out / "link_scaling.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
