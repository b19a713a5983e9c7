"""Running a comparison (:func:`run_comparison`): the runs through an executor in chunks, the
synthesis runs, the resumable CSV state and the report."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import pickle
import sys
import time
import uuid
from pathlib import Path
from typing import Any

from ej_gym.synthesis.executors import cached_job
from planners.compare.config import ComparisonConfig
from planners.compare.metrics import (
    CURVE_FIELDS,
    RUN_FIELDS,
    SYNTHESIS_FIELDS,
    THRESHOLDS,
    RunResult,
    SynthesisResult,
    finite_or_none,
    measure_demonstration,
    threshold_hits,
)
from planners.compare.report import write_report
from planners.compare.specs import DemonstratorSpec, build_demonstrator, parse_demonstrator
from planners.compare.tables import append_table, load_table, rewrite_table

_LOG = logging.getLogger(__name__)

__all__ = [
    "WARMUP_SEED",
    "ComparisonResult",
    "RunJob",
    "run_comparison",
]


WARMUP_SEED = 2**32 - 1
"""Seed of the untimed warm-up demonstration (sample 0) each worker process makes with each
demonstrator before its first run, so that numba compilation and first-call caches (the
geometric planners' goal pools, ...) stay out of the measured times."""


class RunJob:
    """Picklable job of the executors: ``(label, seed, sample) -> RunResult``. Unpickled once
    per worker process (:func:`ej_gym.synthesis.executors.cached_job`), demonstrators built
    (and warmed up: :data:`WARMUP_SEED`) on first use there."""

    def __init__(self, scenario: Any, settings: dict[str, Any], token: str | None = None) -> None:
        self.scenario = scenario
        self.settings = dict(settings)
        self.token = uuid.uuid4().hex if token is None else token
        self._demonstrators: dict[str, Any] = {}
        self._payload: bytes | None = None

    def __reduce__(self) -> tuple[Any, ...]:
        if self._payload is None:
            self._payload = pickle.dumps((self.scenario, self.settings), pickle.HIGHEST_PROTOCOL)
        return (cached_job, (self.token, self._payload, _run_job_from_state))

    def __call__(self, item: tuple[str, int, int]) -> RunResult:
        """Run one ``(label, seed, sample)`` demonstration and measure it."""
        label, seed, sample = item
        demonstrator = self._demonstrators.get(label)
        if demonstrator is None:
            s = self.settings
            demonstrator = build_demonstrator(
                parse_demonstrator(label), self.scenario, s["plan_time"], s["kinodynamic_time"]
            )
            self._demonstrators[label] = demonstrator
            if s.get("one_thread"):
                _one_thread()
            # compile and fill caches outside the timed runs
            measure_demonstration(
                self.scenario, demonstrator, label, WARMUP_SEED, 0, per_link=s["per_link"]
            )
        return measure_demonstration(
            self.scenario, demonstrator, label, seed, sample, per_link=self.settings["per_link"]
        )


def _run_job_from_state(state: tuple[Any, dict[str, Any]], token: str) -> RunJob:
    scenario, settings = state
    return RunJob(scenario, settings, token)


def _one_thread() -> None:
    """One compute thread in this (worker) process for torch and numba's parallel kernels, where
    they are loaded: each worker runs one demonstration at a time, and more threads per worker
    only oversubscribe the cores the workers share."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    if "numba" in sys.modules:
        with contextlib.suppress(Exception):  # numba without a threading layer
            sys.modules["numba"].set_num_threads(1)


def _synthesis_run(
    scenario: Any,
    spec: DemonstratorSpec,
    config: ComparisonConfig,
    executor: Any,
    seed: int,
) -> tuple[SynthesisResult, list[dict[str, Any]]]:
    """One :func:`~ej_gym.synthesis.synthesize` run and its coverage curve rows."""
    from ej_gym.synthesis import synthesize
    from ej_gym.synthesis.executors import LocalExecutor

    demonstrator = build_demonstrator(spec, scenario, config.plan_time, config.kinodynamic_time)
    ex = executor
    if not isinstance(ex, LocalExecutor):
        try:
            pickle.dumps(demonstrator, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            _LOG.warning(f"  {spec.label}: the demonstrator does not pickle "
                         f"({type(exc).__name__}); its synthesis runs in-process")  # fmt: skip
            ex = LocalExecutor()
    _, report = synthesize(
        scenario, demonstrator, target_coverage=THRESHOLDS[-1],
        max_demonstrations=config.synthesis_demos, time_limit=config.synthesis_time,
        seed=int(seed), executor=ex, per_link=config.per_link, progress=config.progress,
    )  # fmt: skip
    est = report.estimated
    result = SynthesisResult(
        demonstrator=spec.label, seed=int(seed), executor=ex.name, workers=int(ex.workers),
        time_budget=config.synthesis_time, demo_budget=config.synthesis_demos,
        n_demonstrations=report.n_demonstrations, n_successes=report.n_successes,
        wall_time=float(report.wall_time), stop_reason=report.stop_reason,
        certified_fraction=float(report.certified_fraction),
        estimated_fraction=finite_or_none(est.get("fraction")),
        estimated_low=finite_or_none(est.get("low")),
        estimated_high=finite_or_none(est.get("high")), **threshold_hits(report.records),
    )  # fmt: skip
    curve = [
        {"demonstrator": spec.label, "seed": int(seed), "index": int(r.index),
         "elapsed": float(r.elapsed), "success": bool(r.success),
         "certified_fraction": float(r.certified_fraction),
         "estimated_fraction": finite_or_none(r.estimated_fraction)}
        for r in report.records
    ]  # fmt: skip
    return result, curve


@dataclasses.dataclass(frozen=True)
class ComparisonResult:
    """What :func:`run_comparison` did.

    Attributes:
        out: the output folder.
        runs: every run in ``runs.csv`` (old and new), in file order.
        synthesis: every synthesis run in ``synthesis.csv``.
        new_runs, new_synthesis: how many this call added.
        skipped_runs: how many were already there (resumed); ``cut_partial``: whether a partial
            trailing line was cut off a CSV file.
        wall_time: s, this call.
        files: the output files by name.
    """

    out: Path
    runs: tuple[RunResult, ...]
    synthesis: tuple[SynthesisResult, ...]
    new_runs: int
    new_synthesis: int
    skipped_runs: int
    cut_partial: bool
    wall_time: float
    files: dict[str, Path]


def _check_settings(out: Path, settings: dict[str, Any]) -> None:
    path = out / "comparison.json"
    if path.exists():
        old = json.loads(path.read_text())
        for key, value in settings.items():
            if old.get(key) != value:
                raise ValueError(
                    f"{out}: holds a comparison with {key} = {old.get(key)!r}, this one has "
                    f"{value!r}; use another --out (or the same settings to resume)"
                )
    else:
        path.write_text(json.dumps(settings, indent=1) + "\n")


def run_comparison(
    config: ComparisonConfig, out: str | Path, command: str | None = None
) -> ComparisonResult:
    """Run (or resume) the comparison into ``out`` and write its report (see the module
    docstring).

    Args:
        config: what to run.
        out: the output folder (created; its CSV files are the comparison's state).
        command: the command line to record in ``summary.md``.

    Raises:
        ValueError: bad settings, a folder holding another comparison, or CSV files of another
            layout.
    """
    from ej_gym.synthesis.executors import make_executor
    from ej_gym.task.scenario import load_scenario

    t_start = time.perf_counter()
    out = Path(out)
    scenario = load_scenario(config.scenario)
    specs = config.specs
    for spec in specs:  # fail early (e.g. sb3 unsupported), before any file is written
        build_demonstrator(spec, scenario, config.plan_time, config.kinodynamic_time)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, config.fixed_settings(scenario))
    runs_path, syn_path, curve_path = (
        out / "runs.csv", out / "synthesis.csv", out / "synthesis_curves.csv"
    )  # fmt: skip
    rows, cut_runs = load_table(runs_path, RUN_FIELDS)
    done = {(r["demonstrator"], int(r["seed"]), int(r["sample"])) for r in rows}
    items = [
        (spec.label, seed, sample)
        for seed in config.seeds
        for sample in range(config.samples)
        for spec in specs
        if (spec.label, seed, sample) not in done
    ]
    wanted = {(s.label, seed, k) for s in specs for seed in config.seeds
              for k in range(config.samples)}  # fmt: skip
    skipped = len(wanted & done)
    syn_rows, cut_syn = load_table(syn_path, SYNTHESIS_FIELDS)
    curve_rows, cut_curve = load_table(curve_path, CURVE_FIELDS)
    syn_done = {(r["demonstrator"], int(r["seed"])) for r in syn_rows}
    kept = [r for r in curve_rows if (r["demonstrator"], int(r["seed"])) in syn_done]
    if len(kept) != len(curve_rows):  # curves of synthesis runs that never finished
        rewrite_table(curve_path, CURVE_FIELDS, kept)
    syn_items = [
        (spec, seed)
        for seed in config.seeds[: config.synthesis_seeds if config.synthesis else 0]
        for spec in specs
        if (spec.label, seed) not in syn_done
    ]
    _LOG.info(f"compare: scenario {scenario.name} (N = {scenario.n_links}), "
              f"{len(specs)} demonstrator(s): {', '.join(config.demonstrators)}; "
              f"{config.samples} Init samples x {len(config.seeds)} seed(s); {len(items)} runs "
              f"to do, {skipped} already in {runs_path.name}; {len(syn_items)} synthesis run(s) "
              f"to do; executor {config.executor} ({config.workers} worker(s))")  # fmt: skip
    new_runs = new_syn = 0
    if items or syn_items:
        with make_executor(config.executor, config.workers) as ex:
            new_runs = _run_items(scenario, config, ex, items, runs_path)
            for spec, seed in syn_items:
                _LOG.info(f"compare: synthesis with {spec.label}, seed {seed}")
                result, curve = _synthesis_run(scenario, spec, config, ex, seed)
                append_table(curve_path, CURVE_FIELDS, curve)
                append_table(syn_path, SYNTHESIS_FIELDS, [dataclasses.asdict(result)])
                new_syn += 1
    runs = tuple(RunResult.from_row(r) for r in load_table(runs_path, RUN_FIELDS)[0])
    syn = tuple(SynthesisResult.from_row(r) for r in load_table(syn_path, SYNTHESIS_FIELDS)[0])
    curves = load_table(curve_path, CURVE_FIELDS)[0]
    wall = time.perf_counter() - t_start
    files = write_report(out, scenario, config, runs, syn, curves, command=command)
    return ComparisonResult(
        out=out, runs=runs, synthesis=syn, new_runs=new_runs, new_synthesis=new_syn,
        skipped_runs=skipped, cut_partial=cut_runs or cut_syn or cut_curve, wall_time=wall,
        files=files,
    )  # fmt: skip


def _run_items(
    scenario: Any, config: ComparisonConfig, ex: Any, items: list[Any], path: Path
) -> int:
    """Run ``items`` in chunks through ``ex`` (a progress bar of runs), appending each chunk to
    ``path`` as it completes; the number of runs made."""
    if not items:
        return 0
    from ej_gym.synthesis.executors import LocalExecutor

    job = RunJob(
        scenario,
        {"plan_time": config.plan_time, "kinodynamic_time": config.kinodynamic_time,
         "per_link": config.per_link, "one_thread": not isinstance(ex, LocalExecutor)},
    )  # fmt: skip
    chunk = 1 if isinstance(ex, LocalExecutor) else 2 * int(ex.workers)
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(items), desc="compare", unit="run", dynamic_ncols=True,
                   mininterval=1.0, disable=not sys.stderr.isatty())  # fmt: skip
    made = ok = 0
    try:
        for start in range(0, len(items), chunk):
            results = ex.map(job, items[start : start + chunk])
            append_table(path, RUN_FIELDS, [dataclasses.asdict(r) for r in results])
            made += len(results)
            ok += sum(r.certified for r in results)
            if bar is not None:
                bar.update(len(results))
                bar.set_postfix({"certified": f"{ok}/{made}", "last": results[-1].demonstrator})
    finally:
        if bar is not None:
            bar.close()
    return made
