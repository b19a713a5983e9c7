"""Comparison of demonstrators on one scenario: per-demonstration metrics, synthesis runs, tables,
plots and a benchmark database that Planner Arena and plain SQL can read.

:func:`run_comparison` does two things for every demonstrator of a :class:`ComparisonConfig`:

1. **Runs.** For every seed and Init sample index it demonstrates from the same initial state
   (:func:`init_sample`: uniform in Init from ``default_rng([seed, sample, 0])``; the
   demonstrator's generator is ``default_rng([seed, sample, 1])``, the same for every
   demonstrator) and measures the demonstration (:func:`measure_demonstration`,
   :class:`RunResult`): success, the failure reason, planning time, joint-space path length,
   trajectory duration, peak motor torque, and the certificate (single-ball ``delta``, per-link
   ``deltas``, the per-link box's share of Init, the single ball's certified share of Init).
   The runs go through an executor (:func:`ej_gym.synthesis.executors.make_executor`: in-process,
   process pool or Ray) in chunks, with a tqdm bar (runs, rate, ETA), each chunk appended to
   ``runs.csv`` as it finishes.
2. **Synthesis.** For the first ``synthesis_seeds`` seeds it runs
   :func:`ej_gym.synthesis.synthesize` with the demonstrator (target 99 % certified coverage,
   budget ``synthesis_time`` s and/or ``synthesis_demos`` demonstrations, the same executor) and
   records the demonstrations and wall time to reach 90 % and 99 % certified coverage (None when
   not reached within the budget) and the coverage after the budget (:class:`SynthesisResult`;
   the coverage curve goes to ``synthesis_curves.csv``).

Resuming. ``--out DIR`` is the state: a rerun with the same folder skips the runs already in
``runs.csv`` (key: demonstrator, seed, sample) and the synthesis runs already in
``synthesis.csv`` (key: demonstrator, seed), and appends the rest. A partial trailing line left
by an interrupt is cut off before anything is appended (every record is one physical line:
strings are written without line breaks). More samples, seeds or demonstrators extend a
comparison; settings that change the measurements (scenario, planning time limits, certificate
kind, synthesis budget) must match the folder's ``comparison.json``, otherwise it is an error.

Outputs (:func:`write_report`, recomputed from the CSV files after every run): ``runs.csv``,
``synthesis.csv``, ``synthesis_curves.csv``, ``summary.md`` (medians and interquartile ranges),
``coverage_vs_demonstrations.png``, ``coverage_vs_time.png``, ``delta_distributions.png``, the
OMPL benchmark logs ``demonstrations.log`` and ``synthesis.log`` and ``benchmark.db``.

The benchmark database. OMPL's ``ompl::tools::Benchmark`` runs OMPL planners on one
``SimpleSetup``; our demonstrators (planning, smoothing, timing, simulation, certification) do not
fit it, so this module writes the *log format* that ``Benchmark::saveResultsToStream`` writes and
that ``ompl_benchmark_statistics`` (``ompl/_benchmark_statistics.py``) parses, and runs that
script to make the SQLite database Planner Arena reads. Two experiments:
``<scenario>-demonstrations`` (one "planner" per demonstrator, one run per demonstration,
properties ``time`` (planning time, s), ``solved`` (certified), ``solution length`` (rad),
``trajectory duration``, ``peak torque``, ``delta``, ``delta link k``, ``per link box fraction``,
``ball certified fraction``, ... as ``runs`` columns) and ``<scenario>-synthesis`` (one run per
synthesis, its coverage curve as ``progress`` rows: time, demonstrations, certified and estimated
coverage).

Timings are wall-clock on whatever machine runs the comparison; with a process pool the
workers share the CPUs, so planning times are those of a loaded machine. Every worker process
makes one untimed warm-up demonstration with each demonstrator first (:data:`WARMUP_SEED`), so
compilation is not in the times; a synthesis run has no warm-up (its times are end to end).

The package, one module per job: :mod:`~planners.compare.specs` (demonstrator names, through
:mod:`ej_gym.demonstrators.registry`, and the Init samples), :mod:`~planners.compare.metrics` (what
is measured), :mod:`~planners.compare.config`, :mod:`~planners.compare.runner` (running and
resuming), :mod:`~planners.compare.tables` (the CSV state), :mod:`~planners.compare.report`
(``summary.md`` and plots), :mod:`~planners.compare.benchmark` (the OMPL log and database) and
:mod:`~planners.compare.cli` (the command line).
"""

from __future__ import annotations

from planners.compare.benchmark import benchmark_log_text, build_benchmark_database
from planners.compare.cli import build_parser, config_from_args, main
from planners.compare.config import ComparisonConfig
from planners.compare.metrics import (
    CURVE_FIELDS,
    RUN_FIELDS,
    SETTLING_FRACTION,
    SYNTHESIS_FIELDS,
    THRESHOLDS,
    RunResult,
    SynthesisResult,
    measure_demonstration,
)
from planners.compare.report import median_iqr, summary_markdown, write_report
from planners.compare.runner import WARMUP_SEED, ComparisonResult, run_comparison
from planners.compare.specs import (
    DemonstratorSpec,
    build_demonstrator,
    init_sample,
    parse_demonstrator,
)
from planners.compare.tables import append_table, load_table

__all__ = [
    "CURVE_FIELDS",
    "RUN_FIELDS",
    "SETTLING_FRACTION",
    "SYNTHESIS_FIELDS",
    "THRESHOLDS",
    "WARMUP_SEED",
    "ComparisonConfig",
    "ComparisonResult",
    "DemonstratorSpec",
    "RunResult",
    "SynthesisResult",
    "append_table",
    "benchmark_log_text",
    "build_benchmark_database",
    "build_demonstrator",
    "build_parser",
    "config_from_args",
    "init_sample",
    "load_table",
    "main",
    "measure_demonstration",
    "median_iqr",
    "parse_demonstrator",
    "run_comparison",
    "summary_markdown",
    "write_report",
]
