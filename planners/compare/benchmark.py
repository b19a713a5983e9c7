"""The OMPL benchmark log (the format of ``ompl::tools::Benchmark``) of a comparison and the
SQLite database that OMPL's ``ompl_benchmark_statistics`` makes of it (Planner Arena reads it)."""

from __future__ import annotations

import io
import json
import math
import os
import platform
import re
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.compare.metrics import THRESHOLDS, finite_or_none
from planners.compare.specs import parse_demonstrator
from planners.compare.tables import one_line

if TYPE_CHECKING:
    from planners.compare.config import ComparisonConfig
    from planners.compare.metrics import RunResult, SynthesisResult


__all__ = [
    "benchmark_log_text",
    "build_benchmark_database",
    "write_benchmark",
]


def _log_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    f = float(value)
    return repr(f) if math.isfinite(f) else ""


_OUTCOMES = ("certified", "no demonstration", "not certified")


def benchmark_log_text(
    experiment: str,
    planners: Sequence[dict[str, Any]],
    *,
    setup: str,
    time_limit: float,
    total_time: float,
    seed: int = 0,
    enums: dict[str, Sequence[str]] | None = None,
    experiment_properties: dict[str, tuple[str, Any]] | None = None,
    version: str = "unknown",
) -> str:
    """One experiment in the log format of ``ompl::tools::Benchmark::saveResultsToStream``, as
    parsed by ``ompl_benchmark_statistics``.

    Args:
        experiment: the experiment's name (one word: spaces become ``_``).
        planners: per planner ``{"name": str, "settings": {key: value}, "properties":
            [(name, TYPE)], "runs": [[value per property]], "progress": None or
            {"properties": [(name, TYPE)], "runs": [[[value per property] per sample] per
            run]}}``. TYPE is an SQLite type (``REAL``, ``INTEGER``, ``BOOLEAN``, ``ENUM``,
            ``VARCHAR(n)``); names may hold spaces (columns get underscores) but no ``;``.
        setup: free text (no line starting with ``|>>>``).
        time_limit: s per run; ``total_time``: s spent; ``seed``: the random seed line.
        enums: ``{name: labels}`` for ``ENUM`` properties (value ``k`` is ``labels[k]``).
        experiment_properties: ``{name: (TYPE, value)}`` columns of the experiments table.
        version: the OMPL version written on the first line (Planner Arena shows it).

    Raises:
        ValueError: a run with another number of values than properties, or a value or name
            holding the separators.
    """
    out = io.StringIO()
    w = out.write
    w(f"OMPL version {version}\n")
    w(f"Experiment {one_line(experiment).replace(' ', '_')}\n")
    props = experiment_properties or {}
    w(f"{len(props)} experiment properties\n")
    for name, (typ, value) in props.items():
        _check_name(name)
        w(f"{name} {typ} = {one_line(value)}\n")
    w(f"Running on {socket.gethostname().split()[0] or 'localhost'}\n")
    w(f"Starting at {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
    if any(line.startswith("|>>>") for line in setup.splitlines()):
        raise ValueError("benchmark log: setup text must not have a line starting with '|>>>'")
    w("<<<|\n" + setup.rstrip("\n") + "\n|>>>\n")
    w(f"<<<|\n{platform.platform()}; {os.cpu_count()} CPUs; {platform.processor()}\n|>>>\n")
    w(f"{int(seed)} is the random seed\n")
    w(f"{float(time_limit)!r} seconds per run\n")
    w("0 MB per run\n")
    counts = {len(p["runs"]) for p in planners}
    if len(counts) == 1:
        w(f"{counts.pop()} runs per planner\n")
    w(f"{float(total_time)!r} seconds spent to collect the data\n")
    enums = enums or {}
    w(f"{len(enums)} enum types\n")
    for name, labels in enums.items():
        w("|".join([name, *labels]) + "\n")
    w(f"{len(planners)} planners\n")
    for p in planners:
        w(one_line(p["name"]) + "\n")
        settings = p.get("settings", {})
        w(f"{len(settings)} common properties\n")
        for key, value in settings.items():
            w(f"{one_line(key)} = {one_line(value)}\n")
        properties = p["properties"]
        w(f"{len(properties)} properties for each run\n")
        for name, typ in properties:
            _check_name(name)
            w(f"{name} {typ}\n")
        w(f"{len(p['runs'])} runs\n")
        for values in p["runs"]:
            if len(values) != len(properties):
                raise ValueError(
                    f"benchmark log: planner {p['name']}: a run has {len(values)} values for "
                    f"{len(properties)} properties"
                )
            w("".join(f"{_log_value(v)}; " for v in values) + "\n")
        progress = p.get("progress")
        if progress:
            pprops = progress["properties"]
            w(f"{len(pprops)} progress properties for each run\n")
            for name, typ in pprops:
                _check_name(name)
                w(f"{name} {typ}\n")
            w(f"{len(progress['runs'])} runs\n")
            for series in progress["runs"]:
                w("".join("".join(f"{_log_value(v)}," for v in s) + ";" for s in series) + "\n")
        w(".\n")
    return out.getvalue()


def _check_name(name: str) -> None:
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_ ]*", name):
        raise ValueError(f"benchmark log: property name {name!r} must be letters, digits, spaces")


def build_benchmark_database(logs: Sequence[Path], database: Path) -> Path:
    """Run OMPL's ``ompl_benchmark_statistics`` on ``logs`` (as ``python -m
    ompl.ompl_benchmark_statistics``, this interpreter) to make the SQLite ``database`` (replaced
    when it exists) with the views Planner Arena uses.

    Raises:
        RuntimeError: the script failed (its output in the message).
    """
    database = Path(database)
    if database.exists():
        database.unlink()
    cmd = [sys.executable, "-m", "ompl.ompl_benchmark_statistics", *map(str, logs), "-d",
           str(database)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0 or not database.exists():
        raise RuntimeError(
            f"ompl_benchmark_statistics failed (exit {res.returncode}): "
            f"{(res.stderr or res.stdout).strip()[-2000:]}"
        )
    return database


def _demonstration_planners(
    config: ComparisonConfig, runs: Sequence[RunResult], n_links: int, labels: Sequence[str]
) -> list[dict[str, Any]]:
    props = [
        ("time", "REAL"), ("solved", "BOOLEAN"), ("outcome", "ENUM"), ("demonstrated", "BOOLEAN"),
        ("solution length", "REAL"), ("planner path length", "REAL"),
        ("demonstration time", "REAL"), ("certification time", "REAL"),
        ("trajectory duration", "REAL"), ("planner duration", "REAL"), ("goal time", "REAL"),
        ("peak torque", "REAL"),
        ("peak action", "REAL"), ("delta", "REAL"), ("delta per link min", "REAL"),
        *[(f"delta link {k + 1}", "REAL") for k in range(n_links)],
        ("per link box fraction", "REAL"), ("ball certified fraction", "REAL"),
        ("init box fraction", "REAL"), ("seed", "INTEGER"), ("sample", "INTEGER"),
    ]  # fmt: skip
    planners = []
    for label in labels:
        rows = []
        for r in runs:
            if r.demonstrator != label:
                continue
            outcome = 0 if r.certified else (2 if r.demonstrated else 1)
            deltas = list(r.deltas) if r.deltas else [None] * n_links
            rows.append([
                r.planning_time, r.certified, outcome, r.demonstrated, r.path_length,
                r.planner_path_length, r.demonstrate_time, r.certify_time, r.duration,
                r.planner_duration, r.goal_time, r.peak_torque, r.peak_action, r.delta,
                min(r.deltas) if r.deltas else None, *deltas, r.box_fraction,
                r.ball_certified_fraction, r.init_box_fraction, r.seed, r.sample,
            ])  # fmt: skip
        spec = parse_demonstrator(label)
        limit = config.kinodynamic_time if spec.kind == "kinodynamic" else config.plan_time
        planners.append({
            "name": label,
            "settings": {"kind": spec.kind, "time_limit": limit},
            "properties": props,
            "runs": rows,
        })  # fmt: skip
    return planners


def _synthesis_planners(
    synthesis: Sequence[SynthesisResult], curves: Sequence[dict[str, str]], labels: Sequence[str]
) -> list[dict[str, Any]]:
    props = [
        ("time", "REAL"), ("solved", "BOOLEAN"), ("demonstrations", "INTEGER"),
        ("successful demonstrations", "INTEGER"), ("certified coverage", "REAL"),
        ("estimated coverage", "REAL"), ("demonstrations to 90", "INTEGER"),
        ("time to 90", "REAL"), ("demonstrations to 99", "INTEGER"), ("time to 99", "REAL"),
        ("seed", "INTEGER"),
    ]  # fmt: skip
    pprops = [("time", "REAL"), ("demonstrations", "INTEGER"), ("certified coverage", "REAL"),
              ("estimated coverage", "REAL")]  # fmt: skip
    planners = []
    for label in labels:
        rows, series = [], []
        for s in synthesis:
            if s.demonstrator != label:
                continue
            rows.append([
                s.wall_time, s.demos_to_99 is not None, s.n_demonstrations, s.n_successes,
                s.certified_fraction, s.estimated_fraction, s.demos_to_90, s.time_to_90,
                s.demos_to_99, s.time_to_99, s.seed,
            ])  # fmt: skip
            samples: dict[str, list[Any]] = {}  # one sample per distinct time (the primary key)
            for c in curves:
                if c["demonstrator"] == label and int(c["seed"]) == s.seed:
                    t = float(c["elapsed"])
                    samples[_log_value(t)] = [
                        t, int(c["index"]) + 1, float(c["certified_fraction"]),
                        finite_or_none(c["estimated_fraction"] or None),
                    ]  # fmt: skip
            series.append(list(samples.values()))
        if rows:
            planners.append({
                "name": label,
                "settings": {"target": THRESHOLDS[-1]},
                "properties": props,
                "runs": rows,
                "progress": {"properties": pprops, "runs": series},
            })  # fmt: skip
    return planners


def write_benchmark(
    out: Path,
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    curves: Sequence[dict[str, str]],
    labels: Sequence[str],
) -> tuple[dict[str, Path], str | None]:
    """The logs and (when OMPL's statistics script runs) ``benchmark.db``; and why no database,
    or None."""
    try:
        from importlib.metadata import version

        ompl_version = version("ompl")
    except Exception:
        ompl_version = "unknown"
    setup = "\n".join([
        f"ej-gym demonstrator comparison (planners.compare), scenario {scenario.name} "
        f"(N = {scenario.n_links}, fingerprint {scenario.fingerprint()})",
        "Written by planners.compare in the ompl::tools::Benchmark log format from ej-gym runs",
        "(planning, smoothing, timing, exact simulation and certification of each demonstration);",
        "not produced by ompl::tools::Benchmark.",
        f"settings: {json.dumps(config.fixed_settings(scenario))}",
    ])  # fmt: skip
    common: dict[str, Any] = {"setup": setup, "enums": {"outcome": _OUTCOMES},
                              "version": ompl_version, "seed": config.seeds[0]}  # fmt: skip
    files: dict[str, Path] = {}
    demo_log = out / "demonstrations.log"
    total = sum(r.demonstrate_time + (r.certify_time or 0.0) for r in runs)
    demo_log.write_text(benchmark_log_text(
        f"{scenario.name}-demonstrations", _demonstration_planners(config, runs,
        scenario.n_links, labels), time_limit=config.plan_time, total_time=total,
        experiment_properties={"scenario": ("VARCHAR(128)", scenario.name),
                               "samples": ("INTEGER", config.samples)},
        **common,
    ))  # fmt: skip
    files["demonstrations_log"] = demo_log
    logs = [demo_log]
    if synthesis:
        syn_log = out / "synthesis.log"
        syn_log.write_text(benchmark_log_text(
            f"{scenario.name}-synthesis", _synthesis_planners(synthesis, curves, labels),
            time_limit=config.synthesis_time or 0.0,
            total_time=sum(s.wall_time for s in synthesis),
            experiment_properties={"scenario": ("VARCHAR(128)", scenario.name)}, **common,
        ))  # fmt: skip
        files["synthesis_log"] = syn_log
        logs.append(syn_log)
    try:
        import ompl  # noqa: F401
    except ImportError as exc:
        return files, f"OMPL does not import ({exc}): no benchmark.db (the logs are written)"
    files["database"] = build_benchmark_database(logs, out / "benchmark.db")
    return files, None
