"""First run against warm runs of the README's main job, printed side by side as a table.

Run: ``python scripts/bench_cold_start.py`` (``--runs K`` warm runs after the first, default 2;
``--test`` for a seconds-long smoke run that times a one-kernel command instead of the main job).
Each run is a fresh process, as a user starts it. The first runs on an empty numba cache: a fresh
``NUMBA_CACHE_DIR`` (numba then reads and writes only there, so the package's ``__pycache__``
caches play no part) shared by the later, warm runs. A run's output folder is fresh too.

The table gives each run's wall time (the whole process: imports, synthesis, files and figures),
the synthesis' own wall time from its ``report.json``, whether the run said
``compiling kernels, first run only``, and the ratio of the first run to the warm median.
Targets (a quiet 2-core machine): first run <= 10 s and <= 2.5x the warm run, warm run <= 4 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ej_gym.model.compile_cache import COMPILE_NOTICE

ROOT = Path(__file__).resolve().parents[1]

MAIN_JOB = ("-m", "ej_gym.cli", "synthesize")
"""The README's main job (the default scenario, paper-5r, and the default settings)."""

_TEST_KERNEL = (
    "import numpy as np; from ej_gym.model import compile_cache; "
    "compile_cache.announce_compiles('stdout'); from ej_gym.envs.core import all_finite; "
    "print(all_finite(np.zeros(3)))"
)
"""The ``--test`` command: one small kernel of the package, compiled or loaded."""


def run_once(command: list[str], cache: Path, out: Path | None) -> dict[str, object]:
    """One run of ``command`` (``--out`` appended when ``out`` is given) with ``NUMBA_CACHE_DIR``
    set to ``cache``: wall time (s), the synthesis wall time from ``report.json`` (None without),
    whether the compile notice was printed, and the exit status."""
    args = [sys.executable, *command]
    if out is not None:
        args += ["--out", str(out)]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    res = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if res.returncode not in (0, 3):
        raise RuntimeError(f"{' '.join(args)} exited {res.returncode}:\n{res.stderr[-2000:]}")
    synthesis = None
    if out is not None and (out / "report.json").is_file():
        synthesis = float(json.loads((out / "report.json").read_text())["wall_time"])
    return {
        "wall": wall,
        "synthesis": synthesis,
        "notice": COMPILE_NOTICE in res.stdout + res.stderr,
        "status": res.returncode,
    }


def table(runs: list[dict[str, object]]) -> str:
    """The markdown table of the runs (the first one cold) and the cold / warm ratio."""
    lines = [
        "| run | cache | wall time, s | synthesis, s | compile notice |",
        "| --- | --- | ---: | ---: | --- |",
    ]
    for i, r in enumerate(runs):
        syn = "-" if r["synthesis"] is None else f"{r['synthesis']:.2f}"
        lines.append(
            f"| {i + 1} | {'cold' if i == 0 else 'warm'} | {r['wall']:.2f} | {syn} | "
            f"{'shown' if r['notice'] else 'none'} |"
        )
    warm = statistics.median(float(r["wall"]) for r in runs[1:]) if len(runs) > 1 else None
    cold = float(runs[0]["wall"])  # type: ignore[arg-type]
    if warm:
        lines.append("")
        lines.append(
            f"first run {cold:.2f} s, warm median {warm:.2f} s: ratio {cold / warm:.2f}x "
            "(targets: first <= 10 s and <= 2.5x warm, warm <= 4 s)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2, help="warm runs after the first")
    parser.add_argument(
        "--test", action="store_true", help="smoke run: time a one-kernel command, not the job"
    )
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    with tempfile.TemporaryDirectory(prefix="bench-cold-start-") as tmp:
        cache = Path(tmp) / "numba-cache"
        cache.mkdir()
        if args.test:
            command, outs = ["-c", _TEST_KERNEL], [None] * (args.runs + 1)
        else:
            command = list(MAIN_JOB)
            outs = [Path(tmp) / f"out-{i}" for i in range(args.runs + 1)]
        runs = [run_once(command, cache, out) for out in outs]
    print(f"command: python {' '.join(MAIN_JOB) if not args.test else '-c <one kernel>'}")
    print(table(runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
