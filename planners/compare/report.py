"""The report of a comparison: ``summary.md`` (medians and interquartile ranges), the plots
and the benchmark files (:func:`write_report`)."""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.compare.benchmark import write_benchmark
from planners.compare.metrics import THRESHOLDS, RunResult, SynthesisResult, finite_or_none

if TYPE_CHECKING:
    from planners.compare.config import ComparisonConfig


__all__ = [
    "median_iqr",
    "summary_markdown",
    "write_report",
]


def _quartiles(values: Iterable[float | None]) -> tuple[float, float, float] | None:
    vals = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if vals.size == 0:
        return None
    q1, med, q3 = np.percentile(vals, [25.0, 50.0, 75.0])
    return float(med), float(q1), float(q3)


def median_iqr(values: Iterable[float | None], digits: int = 3) -> str:
    """``"median [q1, q3]"`` of the finite values (``"-"`` when there are none)."""
    q = _quartiles(values)
    if q is None:
        return "-"
    med, q1, q3 = q
    return f"{med:.{digits}g} [{q1:.{digits}g}, {q3:.{digits}g}]"


def _fmt(value: float | None, spec: str = ".3g", none: str = "not reached") -> str:
    return none if value is None else format(value, spec)


def _reason_key(text: str) -> str:
    """A failure reason with its numbers replaced by ``#`` (so alike reasons group)."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", text)[:160]


def summary_markdown(
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    command: str | None = None,
) -> str:
    """The ``summary.md`` text: settings, the per-demonstration table (medians and interquartile
    ranges), the synthesis table and the commonest failure reasons per demonstrator."""
    labels = list(dict.fromkeys([*config.demonstrators, *(r.demonstrator for r in runs)]))
    syn_budget = []
    if config.synthesis_demos is not None:
        syn_budget.append(f"{config.synthesis_demos} demonstrations")
    if config.synthesis_time is not None:
        syn_budget.append(f"{config.synthesis_time:g} s")
    lines = [
        f"# Demonstrator comparison on {scenario.name}",
        "",
    ]
    if command:
        lines += ["Command:", "", "```bash", command, "```", ""]
    lines += [
        f"- scenario: {scenario.name} (N = {scenario.n_links}, fingerprint "
        f"{scenario.fingerprint()})",
        f"- runs: {config.samples} Init samples x seeds {list(config.seeds)} per demonstrator "
        f"(the same initial states and generators for every demonstrator); geometric planners "
        f"{config.plan_time:g} s per attempt, kinodynamic {config.kinodynamic_time:g} s",
        f"- synthesis: target {THRESHOLDS[-1]:.0%} certified coverage, budget "
        f"{' or '.join(syn_budget) or 'none (no synthesis runs)'} per run, seeds "
        f"{list(config.seeds[: config.synthesis_seeds]) if config.synthesis else []}",
        f"- executor: {config.executor}, {config.workers} worker(s); certificate: "
        f"{'single ball and per-link' if config.per_link else 'single ball'}; timings are "
        "wall-clock on this machine",
        "",
        "## Demonstrations",
        "",
        "Median [25 %, 75 %] over the runs: planning time (the planner's own) and demonstration "
        "time (the whole demonstrate call: planning, smoothing, timing, the demonstrator's own "
        "checks) over all runs, the other columns over the certified demonstrations. Path "
        "length: joint space (rad) of the nominal; duration: "
        "the nominal's settling time (2 % of its peak joint speed); peak torque: the "
        "linearizing motor torque along the nominal; delta: the single-ball radius; per-link "
        "delta: the smallest per-link radius; box share: the per-link set's share of Init's "
        "volume; Init-slice box share: the share of Init inside the certificate's Init-slice "
        "box (the set synthesis subtracts from Init).",
        "",
        "| demonstrator | runs | certified | planning time (s) | demonstration time (s) "
        "| path length (rad) | duration (s) | peak torque (N m) | delta | per-link delta (min) "
        "| box share of Init | Init-slice box share |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label in labels:
        rs = [r for r in runs if r.demonstrator == label]
        if not rs:
            continue
        okr = [r for r in rs if r.certified]
        lines.append(
            f"| {label} | {len(rs)} | {len(okr)} ({len(okr) / len(rs):.0%}) "
            f"| {median_iqr(r.planning_time for r in rs)} "
            f"| {median_iqr(r.demonstrate_time for r in rs)} "
            f"| {median_iqr(r.path_length for r in okr)} "
            f"| {median_iqr(r.duration for r in okr)} "
            f"| {median_iqr(r.peak_torque for r in okr)} "
            f"| {median_iqr(r.delta for r in okr)} "
            f"| {median_iqr(min(r.deltas) if r.deltas else None for r in okr)} "
            f"| {median_iqr((r.box_fraction for r in okr), digits=2)} "
            f"| {median_iqr((r.init_box_fraction for r in okr), digits=2)} |"
        )
    lines += ["", "## Synthesis", ""]
    if synthesis:
        lines += [
            "Certified coverage is a proven lower bound; estimated is Monte Carlo (95 % "
            "interval), not a bound. Demonstrations / wall time to reach a level: the first "
            "demonstration after which the certified coverage was at least that.",
            "",
            "| demonstrator | seed | demos | certified | wall (s) | certified coverage "
            "| estimated coverage | demos to 90 % | time to 90 % (s) | demos to 99 % "
            "| time to 99 % (s) | stopped |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        order = {label: k for k, label in enumerate(labels)}
        for s in sorted(synthesis, key=lambda s: (order.get(s.demonstrator, len(order)), s.seed)):
            est = (
                "-"
                if s.estimated_fraction is None
                else f"{s.estimated_fraction:.4f} "
                f"[{_fmt(s.estimated_low, '.4f', '-')}, {_fmt(s.estimated_high, '.4f', '-')}]"
            )
            lines.append(
                f"| {s.demonstrator} | {s.seed} | {s.n_demonstrations} | {s.n_successes} "
                f"| {s.wall_time:.1f} | {s.certified_fraction:.4f} | {est} "
                f"| {_fmt(s.demos_to_90, 'd')} | {_fmt(s.time_to_90, '.1f')} "
                f"| {_fmt(s.demos_to_99, 'd')} | {_fmt(s.time_to_99, '.1f')} | {s.stop_reason} |"
            )
    else:
        lines.append("No synthesis runs (no synthesis budget).")
    lines += ["", "## Failures", ""]
    failed = [r for r in runs if not r.certified]
    if failed:
        lines += ["| demonstrator | runs | stage | reason (an example) |"]
        lines += ["| --- | --- | --- | --- |"]
        for label in labels:
            groups: Counter[tuple[str, str]] = Counter()
            example: dict[tuple[str, str], str] = {}
            for r in failed:
                if r.demonstrator == label:
                    key = (r.failure_stage or "?", _reason_key(r.failure or ""))
                    groups[key] += 1
                    example.setdefault(key, r.failure or "")
            for key, count in groups.most_common(5):
                text = example[key].replace("|", "/")[:200]
                lines.append(f"| {label} | {count} | {key[0]} | {text} |")
    else:
        lines.append("None: every run was certified.")
    lines.append("")
    return "\n".join(lines)


def _plots(
    out: Path,
    runs: Sequence[RunResult],
    curves: Sequence[dict[str, str]],
    labels: Sequence[str],
) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files: dict[str, Path] = {}
    colors = {label: f"C{k % 10}" for k, label in enumerate(labels)}
    by_key: dict[tuple[str, int], list[dict[str, str]]] = {}
    for c in curves:
        by_key.setdefault((c["demonstrator"], int(c["seed"])), []).append(c)
    for name, xlabel, xkey in (
        ("coverage_vs_demonstrations", "demonstrations", "index"),
        ("coverage_vs_time", "wall time (s)", "elapsed"),
    ):
        fig, ax = plt.subplots(figsize=(9.5, 4.8))
        top = 0.0
        order = {label: k for k, label in enumerate(labels)}
        for (label, seed), rows in sorted(
            by_key.items(), key=lambda kv: (order.get(kv[0][0], len(order)), kv[0][1])
        ):
            x = np.array([float(r[xkey]) + (1 if xkey == "index" else 0) for r in rows])
            cert = np.array([float(r["certified_fraction"]) for r in rows])
            est = np.array(
                [finite_or_none(r["estimated_fraction"] or None) or np.nan for r in rows]
            )
            color = colors.get(label, "k")
            ax.plot(x, cert, color=color, lw=1.8, label=f"{label} (seed {seed}) certified")
            if np.any(np.isfinite(est)):
                ax.plot(x, est, color=color, lw=1.0, ls="--", alpha=0.8,
                        label=f"{label} (seed {seed}) estimated")  # fmt: skip
            top = max(top, float(np.nanmax(np.concatenate([cert, est]))))
        ymax = min(1.02, max(0.05, 1.15 * top))
        for level in THRESHOLDS:
            if level <= ymax:
                ax.axhline(level, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(0.0, ymax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("coverage of Init (fraction)")
        ax.set_title(
            "Synthesis: certified (solid, lower bound) and estimated (dashed) coverage", fontsize=10
        )
        if by_key:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        else:
            ax.text(0.5, 0.5, "no synthesis runs", ha="center", transform=ax.transAxes)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files[name] = path
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2))
    panels = (
        ("delta (single ball, psi units)", lambda r: r.delta, False),
        ("per-link delta, smallest link", lambda r: min(r.deltas) if r.deltas else None, False),
        ("per-link box share of Init", lambda r: r.box_fraction, True),
        ("Init-slice box share of Init", lambda r: r.init_box_fraction, True),
    )
    rng = np.random.default_rng(0)
    for ax, (title, get, log) in zip(axes, panels, strict=True):
        data, names = [], []
        for label in labels:
            vals = [get(r) for r in runs if r.demonstrator == label and r.certified]
            vals = [v for v in vals if v is not None and v > 0]
            data.append(vals)
            names.append(f"{label}\n(n = {len(vals)})")
        pos = np.arange(1, len(labels) + 1)
        nonempty = [k for k, d in enumerate(data) if d]
        if nonempty:
            ax.boxplot([data[k] for k in nonempty], positions=pos[nonempty], widths=0.5,
                       showfliers=False)  # fmt: skip
        for k, vals in enumerate(data):
            if vals:
                ax.scatter(pos[k] + rng.uniform(-0.15, 0.15, len(vals)), vals, s=10,
                           color=colors[labels[k]], alpha=0.7, zorder=3)  # fmt: skip
        ax.set_xticks(pos, names, fontsize=7)
        ax.set_title(title, fontsize=9)
        if log and any(data):
            ax.set_yscale("log")
    fig.suptitle("Certified demonstrations: radius distributions")
    fig.tight_layout()
    path = out / "delta_distributions.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    files["delta_distributions"] = path
    return files


def write_report(
    out: str | Path,
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    curves: Sequence[dict[str, str]],
    command: str | None = None,
) -> dict[str, Path]:
    """Write ``summary.md``, the plots, the benchmark logs and ``benchmark.db`` from the
    comparison's results; the files by name."""
    out = Path(out)
    labels = list(dict.fromkeys([*config.demonstrators, *(r.demonstrator for r in runs),
                                 *(s.demonstrator for s in synthesis)]))  # fmt: skip
    files = {"comparison": out / "comparison.json", "runs": out / "runs.csv"}
    if synthesis:
        files["synthesis"] = out / "synthesis.csv"
        files["synthesis_curves"] = out / "synthesis_curves.csv"
    bench_files, no_db = write_benchmark(out, scenario, config, runs, synthesis, curves, labels)
    files.update(bench_files)
    text = summary_markdown(scenario, config, runs, synthesis, command)
    text += (
        "\n## Files\n\n`comparison.json` (the settings a resumed comparison must share), "
        "`runs.csv` (every run), `synthesis.csv`, `synthesis_curves.csv`, the plots, "
        "and the OMPL benchmark logs `demonstrations.log`, `synthesis.log` (the log format of "
        "`ompl::tools::Benchmark`, written from these runs) turned by OMPL's "
        "`ompl_benchmark_statistics` into `benchmark.db` (SQLite; Planner Arena reads it).\n"
    )
    if no_db:
        text += f"\n{no_db}\n"
    (out / "summary.md").write_text(text)
    files["summary"] = out / "summary.md"
    files.update(_plots(out, runs, curves, labels))
    return files
