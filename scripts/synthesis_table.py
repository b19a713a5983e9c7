"""How fast synthesis covers Init, side by side: planners, certificates, designs, arm sizes.

For each configuration this runs :func:`ej_gym.synthesis.synthesize` (the ``--strategy`` given,
repeatable; default the library's default, the box-driven strategy; the process-pool executor
with ``--workers`` workers) until the certified coverage reaches
``--target`` or ``--budget`` seconds pass, and prints one markdown table row: demonstrations,
wall time to 90 % and to 99 % certified coverage (``-`` when not reached), the final certified
(a lower bound) and estimated (Monte Carlo, not a bound) coverage, and why it stopped.

Two tables:

- paper-5r: RRT and RRTConnect demonstrations x per-link and single-ball certificates x the SDP
  and LQR designs (alpha 0.5 for both; LQR with Q = I, R = 1);
- scaling: RRTConnect, the box and single-ball certificates (the library's default), SDP on the
  2, 3, 5, 10 and 20 link presets.

Usage::

    python scripts/synthesis_table.py                 # both tables, 60 s budget per run
    python scripts/synthesis_table.py --only paper    # the paper-5r table only
    python scripts/synthesis_table.py --test          # a seconds-long smoke run (CI)
    python scripts/synthesis_table.py --only paper --strategy boxes --strategy cells
    python scripts/synthesis_table.py --reuse-paths     # demonstrations offered earlier paths

``--out DIR`` also writes ``synthesis_table.md``, ``synthesis_runs.json`` and a figure of the
certified coverage against wall time (``synthesis_coverage.png``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ej_gym.synthesis import STRATEGIES, synthesize  # noqa: E402
from ej_gym.task.scenario import DesignSpec, load_scenario  # noqa: E402

DESIGNS = {
    "SDP": None,  # the scenario's own (sdp, alpha 0.5, gain bound 10 rad/s)
    "LQR": DesignSpec(method="lqr", alpha=0.5),
}


def _time_to(records, level: float) -> float | None:
    for r in records:
        if r.certified_fraction >= level:
            return r.elapsed
    return None


def _demos_to(records, level: float) -> int | None:
    for r in records:
        if r.certified_fraction >= level:
            return r.index + 1
    return None


def run_one(
    scenario_name, planner, per_link, design, budget, target, workers, seed=0, strategy=None,
    reuse_paths=False,
):  # fmt: skip
    """One synthesis run; a plain-dict row."""
    from planners.ompl_geometric import OMPLDemonstrator

    sc = load_scenario(scenario_name)
    spec = DESIGNS[design]
    if spec is not None:
        sc = sc.replace(design_spec=spec)
    # synthesis certifies every demonstration in full itself, as ej-gym synthesize does
    demonstrator = OMPLDemonstrator(sc, planner=planner, certify=False)
    executor = "process" if workers > 1 else "local"
    t0 = time.perf_counter()
    _, report = synthesize(
        sc, demonstrator, target_coverage=target, max_demonstrations=None, time_limit=budget,
        seed=seed, executor=executor, workers=workers, per_link=per_link,
        final_estimate_samples=20_000, strategy=strategy or STRATEGIES[0],
        reuse_paths=reuse_paths,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    recs = report.records
    return {
        "scenario": sc.name,
        "n_links": sc.n_links,
        "planner": planner,
        "certificate": "per-link" if per_link else "single ball",
        "design": design,
        "strategy": report.settings["strategy"],
        "reuse_paths": report.settings["reuse_paths"],
        "P11": float(sc.design.P[0, 0, 0]),
        "demonstrations": report.n_demonstrations,
        "certified_balls": report.n_successes,
        "failures": report.n_failures,
        "t90": _time_to(recs, 0.9),
        "t99": _time_to(recs, 0.99),
        "n90": _demos_to(recs, 0.9),
        "n99": _demos_to(recs, 0.99),
        "certified": report.certified_fraction,
        "estimated": report.estimated["fraction"],
        "stop": report.stop_reason,
        "wall": wall,
        "stage_times": report.stage_times,
        "curve": [(r.elapsed, r.certified_fraction) for r in recs],
    }


def _fmt_t(t, n):
    return "-" if t is None else f"{t:.1f} s ({n})"


HEADER = (
    "| scenario | N | planner | certificate | design | strategy | demos (certified) | 90 % at | "
    "99 % at | certified | estimated | stopped |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def row_markdown(r) -> str:
    return (
        f"| {r['scenario']} | {r['n_links']} | {r['planner']} | {r['certificate']} | "
        f"{r['design']} | {r['strategy']} | {r['demonstrations']} ({r['certified_balls']}) | "
        f"{_fmt_t(r['t90'], r['n90'])} | {_fmt_t(r['t99'], r['n99'])} | "
        f"{r['certified']:.4f} | {r['estimated']:.4f} | {r['stop']} |"
    )


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.8))
    colours = plt.cm.tab20(np.linspace(0, 1, 20))
    for k, r in enumerate(rows):
        if not r["curve"]:
            continue
        t, f = np.array(r["curve"]).T
        label = f"{r['scenario']} {r['planner']} {r['certificate']} {r['design']} {r['strategy']}"
        style = "-" if r["design"] == "SDP" else "--"
        ax.step(t, 100 * f, where="post", label=label, color=colours[k % 20], ls=style)
    ax.axhline(99, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("wall time, s")
    ax.set_ylabel("certified coverage of Init, % (lower bound)")
    ax.set_ylim(0, 101)
    ax.legend(fontsize=6, loc="lower right")
    ax.set_title("Synthesis: certified coverage against wall time")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--budget", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument("--target", type=float, default=0.99)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--only", choices=["paper", "scaling"], default=None)
    ap.add_argument("--out", default=None, help="folder for the table, runs and figure")
    ap.add_argument("--test", action="store_true", help="a seconds-long smoke run")
    ap.add_argument(
        "--strategy", action="append", choices=list(STRATEGIES), default=None,
        help=f"start-point strategy, repeatable (default {STRATEGIES[0]})",
    )  # fmt: skip
    ap.add_argument(
        "--reuse-paths", action="store_true",
        help="offer the demonstrations earlier paths (synthesize(reuse_paths=True))",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.test:
        configs = [
            ("planar-2r", "RRTConnect", True, "SDP"),
            ("planar-2r", "RRT", False, "LQR"),
        ]
        args.budget, args.workers = min(args.budget, 3.0), 1
    else:
        configs = []
        if args.only in (None, "paper"):
            for design in ("SDP", "LQR"):
                for per_link in (True, False):
                    for planner in ("RRT", "RRTConnect"):
                        configs.append(("paper-5r", planner, per_link, design))
        if args.only in (None, "scaling"):
            for name in ("planar-2r", "planar-3r", "paper-5r", "planar-10r", "planar-20r"):
                configs.append((name, "RRTConnect", False, "SDP"))
    print(
        f"synthesis table: budget {args.budget:g} s per run, target {args.target}, "
        f"{args.workers} worker(s), {os.cpu_count()} CPUs, "
        f"reuse paths {'on' if args.reuse_paths else 'off'}"
    )
    print(HEADER)
    rows = []
    for name, planner, per_link, design in configs:
        for strategy in args.strategy or [STRATEGIES[0]]:
            r = run_one(
                name, planner, per_link, design, args.budget, args.target, args.workers,
                strategy=strategy, reuse_paths=args.reuse_paths,
            )  # fmt: skip
            rows.append(r)
            print(row_markdown(r), flush=True)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "synthesis_table.md").write_text(
            "\n".join([HEADER, *(row_markdown(r) for r in rows)]) + "\n"
        )
        (out / "synthesis_runs.json").write_text(json.dumps(rows, indent=1) + "\n")
        plot(rows, out / "synthesis_coverage.png")
        print(f"wrote {out}/synthesis_table.md, synthesis_runs.json, synthesis_coverage.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
