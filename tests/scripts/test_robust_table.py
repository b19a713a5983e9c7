"""``scripts/robust_table.py`` runs end to end in its smoke mode and writes its tables."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_robust_table_smoke(tmp_path):
    res = subprocess.run(
        [sys.executable, "scripts/robust_table.py", "--test", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "robust.json").read_text())
    (row,) = data["rows"]
    assert row["preset"] == "planar-2r" and row["peak_torque"] > 0
    assert 0.0 <= row["tolerance_limited"] <= row["tolerance"] <= 5e-2
    assert len(row["coverage"]) == 2 and row["coverage"][0] is not None
    assert "| planar-2r | sdp |" in (tmp_path / "README.md").read_text()
