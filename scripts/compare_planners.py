"""Compare demonstrators (OMPL planners, the kinodynamic planner, SB3 policies, the witness path)
on one scenario: per-demonstration metrics, synthesis runs, ``summary.md``, CSV files, plots and
an OMPL benchmark database for Planner Arena (:mod:`planners.compare`; also ``ej-gym compare``).

    python scripts/compare_planners.py --test --out out/compare-test
    python scripts/compare_planners.py --scenario paper-5r --demonstrators rrt,rrtconnect,prm \
        --samples 30 --time-limit 60 --out docs/comparison

Rerunning with the same ``--out`` resumes an interrupted comparison.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planners.compare import main

if __name__ == "__main__":
    raise SystemExit(main(prog="scripts/compare_planners.py"))
