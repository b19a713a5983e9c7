"""The ``summary.md`` that ``ej-gym synthesize`` writes: a markdown table of a synthesis run."""

from __future__ import annotations

import re
from collections import Counter
from typing import Any

__all__ = ["synthesis_summary_markdown"]


def failure_digest(records: Any) -> str | None:
    """The most frequent reason the demonstrations of a run that certified nothing failed,
    grouped by the reason's text before its first colon (the numbers after it vary): ``"<first
    such reason> (k of n)"``, or None when a demonstration succeeded or none ran."""
    records = list(records)
    if not records or any(r.success for r in records):
        return None
    groups = Counter((r.failure or "unknown").split(":")[0] for r in records)
    key, count = groups.most_common(1)[0]
    first = next(
        r.failure or "unknown" for r in records if (r.failure or "unknown").split(":")[0] == key
    )
    return f"{first} ({count} of {len(records)})"


def certificate_claim(scenario: Any, per_link: bool) -> str:
    """What each ball of a run on ``scenario`` proves, in words: the sets, or the robust box with
    the plants and torque limits it holds for."""
    if scenario.uncertainty is None and scenario.torque_limits is None:
        return "box, per-link and single ball" if per_link else "box and single ball"
    claims = []
    if scenario.uncertainty is not None:
        claims.append(f"every plant within {scenario.uncertainty.largest:g} relative error")
    if scenario.torque_limits is not None:
        limits = ", ".join(f"{u:g}" for u in sorted(set(map(float, scenario.torque_limits))))
        claims.append(f"torque within {limits} N m")
    return f"robust box ({'; '.join(claims)})"


def _median(values: list[float]) -> float:
    """The median of a non-empty list."""
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


def _refine_row(report: Any) -> str:
    """The refinement's median gain in box log-volume and its time, or "off"."""
    if not report.settings.get("refine"):
        return "off"
    gains = [r.refine_gain for r in report.records if r.success and r.refine_gain is not None]
    if not gains:
        return "on (none certified)"
    median = _median(gains)
    improved = sum(g > 0 for g in gains)
    spent = float(report.stage_times.get("refine", 0.0))
    return (
        f"{improved} of {len(gains)} improved; median gain {median:.3g} in box log-volume "
        f"(mean {sum(gains) / len(gains):.3g}); {spent:.1f} s refining"
    )


def _reuse_row(report: Any) -> str:
    """How many offered paths were taken, and the median radius of the certified reused and
    planned demonstrations, or "off"."""
    if not report.settings.get("reuse_paths"):
        return "off"
    offered = [r for r in report.records if "reused_path" in r.stats]
    if not offered:
        return "on (no path offered: the demonstrator takes none, or too few demonstrations)"
    taken = [r for r in offered if r.stats["reused_path"]]
    reused = [r.delta for r in taken if r.success and r.delta is not None]
    planned = [
        r.delta
        for r in report.records
        if r.success and r.delta is not None and not r.stats.get("reused_path", False)
    ]
    text = f"{len(taken)} of {len(offered)} offered taken"
    if reused and planned:
        text += (
            f"; median delta {_median(reused):.4g} reused, {_median(planned):.4g} planned "
            f"({len(reused)} and {len(planned)} certified)"
        )
    return text


def _recount_row(report: Any) -> str:
    """The final recounts: how many, how long, and the certified fraction before and after;
    "off" without ``recount_share``, "none" when the run made none."""
    share = report.settings.get("recount_share") or 0.0
    if share <= 0.0:
        return "off"
    done = report.final_recounts
    if done is None and not report.coverage.get("deep_boxes"):
        return "none (no deep counts: the demonstrations took the whole time limit)"
    if done is None:
        return f"none (a share of {share:g} kept; the run stopped before its time limit)"
    ended = "every box due recounted" if done["complete"] else "ended by the time limit or a signal"
    if done.get("target"):
        ended = "the target reached"
    deeper = done.get("deeper_counts")
    first = "" if not deeper else f", the first {deeper} deeper ({done['deeper_seconds']:.1f} s)"
    return (
        f"{done['counts']} in {done['seconds']:.1f} s{first} ({ended}): certified "
        f"{done['certified_before']:.4f} before, {done['certified_after']:.4f} after"
    )


def synthesis_summary_markdown(sc: Any, report: Any, description: str) -> str:
    """The markdown summary of a synthesis run: settings, outcome, time per stage and the
    failures grouped by stage and reason.

    Args:
        sc: the scenario.
        report: the :class:`ej_gym.synthesis.SynthesisReport`.
        description: the demonstrator's one-line description.
    """
    s = report.settings
    est = report.estimated
    deltas = report.deltas
    n = max(1, report.n_demonstrations)
    failures = ", ".join(f"{k}: {v}" for k, v in report.failures_by_stage.items()) or "none"
    budget = []
    if s["max_demonstrations"] is not None:
        budget.append(f"{s['max_demonstrations']} demonstrations")
    if s["time_limit"] is not None:
        budget.append(f"{s['time_limit']:g} s")
    digest = failure_digest(report.records)
    rows = [
        ("scenario", f"{sc.name} (N = {sc.n_links}, fingerprint {s['scenario_fingerprint']})"),
        ("demonstrator", description),
        ("executor", f"{s['executor']}, {s['workers']} per round, seed {s['seed']}"),
        ("certificate", certificate_claim(sc, s["per_link"])),
        ("budget", " or ".join(budget) or "none"),
        ("stopped because", report.stop_message),
        ("demonstrations", str(report.n_demonstrations)),
        ("successes (balls)", str(report.n_successes)),
        ("failures", f"{report.n_failures} ({failures})"),
        *([("most frequent failure", digest)] if digest is not None else []),
        ("certified coverage (lower bound)", f"{report.certified_fraction:.4f}"),
        (
            "estimated coverage (Monte Carlo, 95 % CI)",
            f"{est['fraction']:.4f} [{est['low']:.4f}, {est['high']:.4f}], "
            f"{est['n_samples']} samples",
        ),
        (
            "target (certified)",
            f"{s['target_coverage']}: {'reached' if report.target_reached else 'not reached'}",
        ),
        ("wall time", f"{report.wall_time:.1f} s"),
        ("largest delta", f"{max(deltas):.5g}" if deltas else "-"),
        ("refined demonstrations", _refine_row(report)),
        ("reused paths", _reuse_row(report)),
        ("final recounts", _recount_row(report)),
        ("smallest delta", f"{min(deltas):.5g}" if deltas else "-"),
    ]
    lines = [f"# ej-gym synthesize: {sc.name}", "", "| quantity | value |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    lines += ["", "## Time per stage", "", "| stage | total (s) | per demonstration (ms) |"]
    lines += ["| --- | --- | --- |"]
    for stage, total in report.stage_times.items():
        lines.append(f"| {stage} | {total:.3f} | {1e3 * total / n:.2f} |")
    lines += [
        "",
        "`demonstrate` and `certify` are summed over the workers; `executor` is the wall time the",
        "main process waited for the rounds.",
    ]
    # failures grouped by stage and reason with the numbers masked; one example each
    reasons: Counter = Counter()
    example: dict = {}
    for r in report.records:
        if not r.success:
            key = (r.failure_stage, re.sub(r"\d+(\.\d+)?(e-?\d+)?", "#", str(r.failure)))
            reasons[key] += 1
            example.setdefault(key, str(r.failure))
    if reasons:
        lines += ["", "## Failures", "", "| count | stage | reason (an example) |"]
        lines += ["| --- | --- | --- |"]
        for key, count in reasons.most_common(10):
            text = example[key].replace("|", "/").replace("\n", " ")
            lines.append(f"| {count} | {key[0]} | {text[:200]} |")
    lines += [
        "",
        "The certified coverage is a proven lower bound (pieces of Init each proven inside a",
        "certified set of one ball);",
        "the estimated coverage is a Monte Carlo estimate, not a bound.",
        "",
    ]
    return "\n".join(lines)
