"""Comparison of demonstrators on one scenario: per-demonstration metrics, synthesis runs, tables,
plots and a benchmark database that Planner Arena and plain SQL can read.

What :func:`run_comparison` runs and measures for each demonstrator of a :class:`ComparisonConfig`,
how a stopped comparison resumes, its outputs, the OMPL benchmark database, what its timings mean
and the package's modules: ``docs/comparison/README.md#how-a-comparison-runs``.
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
