"""``scripts/bench_cold_start.py`` runs end to end, and its compile notice is told apart."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_cold_start_smoke():
    res = subprocess.run(
        [sys.executable, "scripts/bench_cold_start.py", "--test", "--runs", "1"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| 1 ") or ln.startswith("| 2 ")]
    assert len(rows) == 2
    # the first run compiles into the fresh cache and says so; the second loads it, silently
    assert "| cold |" in rows[0] and rows[0].rstrip().endswith("| shown |")
    assert "| warm |" in rows[1] and rows[1].rstrip().endswith("| none |")
    assert "ratio" in res.stdout
