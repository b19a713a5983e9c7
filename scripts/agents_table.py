"""How large the certificates of each demonstrator's demonstrations are: OMPL's RRT against the
shipped SB3 policies (imitation, from scratch, from scratch continued with a goal dwell), from
the same random Init starts, as a markdown table.

For each start (``planners.compare.specs.init_sample(scenario, seed, i)``, uniform in Init, the
same for every demonstrator) each demonstrator demonstrates once (its generator
``default_rng([seed, i, 1])``) and the demonstration is certified as synthesis certifies it
(:func:`ej_gym.certificates.rollout.certify_rollout`, 8 sub-samples per period, the box and the
single ball,
no per-link radii: the ``ej-gym synthesize`` defaults). Per certified demonstration:

- **box share**: the volume share of Init inside the ball's certified Init-slice box
  (:mod:`ej_gym.certificates.box`; bounds as
  :meth:`ej_gym.certificates.ball.CertifiedBall.box_bounds` rounds them, clipped to Init; a
  dimension Init fixes counts 1 when the box holds its value, else the share is 0);
- **ball share**: the certified fraction of a coverage holding that ball alone
  (``make_coverage("boxes", scenario)``, the exact box coverage: the box and the boxes inscribed
  in the single ball, what synthesis credits for it).

The table gives, per demonstrator, the starts, the certified demonstrations, the median box share
with its 10 % and 90 % quantiles over the certified ones, the ratio of the median to the first
demonstrator's (RRT by default), the median ball share, and the median milliseconds of one
``demonstrate`` call and of one certificate (single process, torch one thread, after one
untimed warm-up demonstration from Init's centre).

Usage::

    python scripts/agents_table.py --out docs/agents                 # 50 starts, paper-5r
    python scripts/agents_table.py --starts 100 --demonstrator "RRT=RRT" \\
        --demonstrator "mine=sb3:out/train/model.zip"
    python scripts/agents_table.py --test                             # a seconds-long smoke run

With ``--out DIR`` the table goes to ``DIR/agents_table.md`` and every start's row to
``DIR/agents_table.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ej_gym import demonstrators  # noqa: E402
from ej_gym.certificates.rollout import certify_rollout  # noqa: E402
from ej_gym.coverage import make_coverage  # noqa: E402
from ej_gym.task.scenario import load_scenario  # noqa: E402
from planners.compare.specs import init_sample  # noqa: E402

DEFAULT_DEMONSTRATORS = (
    ("RRT", "RRT"),
    ("SB3 PPO, imitation (paper-5r-ppo.zip)", "sb3:planners/policies/paper-5r-ppo.zip"),
    ("SB3 PPO, from scratch (paper-5r-ppo-scratch.zip)",
     "sb3:planners/policies/paper-5r-ppo-scratch.zip"),
    ("SB3 PPO, from scratch + goal dwell (paper-5r-ppo-dwell.zip)",
     "sb3:planners/policies/paper-5r-ppo-dwell.zip"),
    ("SB3 TD3, from scratch (paper-5r-td3-scratch.zip)",
     "sb3:planners/policies/paper-5r-td3-scratch.zip"),
)  # fmt: skip
SAMPLES_PER_PERIOD = 8  # ej-gym synthesize's


def box_share(ball: Any, low: np.ndarray, high: np.ndarray) -> float:
    """Volume share of the Init box ``[low, high]`` (D,) inside ``ball``'s certified box (0 when
    the ball has none, or it misses a fixed dimension's value)."""
    bounds = ball.box_bounds()
    if bounds is None:
        return 0.0
    blo, bhi = bounds
    d = low.shape[0]
    if blo.shape[0] > d and not bool(np.all((blo[d:] <= 0.0) & (bhi[d:] >= 0.0))):
        return 0.0  # a velocity box whose speed bounds miss the rest slice
    lo, hi = np.zeros(d), np.zeros(d)
    k = min(d, blo.shape[0])
    lo[:k], hi[:k] = blo[:k], bhi[:k]
    share = 1.0
    for d in range(low.shape[0]):
        width = high[d] - low[d]
        if width > 0:
            share *= max(0.0, min(hi[d], high[d]) - max(lo[d], low[d])) / width
        elif not lo[d] <= low[d] <= hi[d]:
            return 0.0
    return float(share)


def measure(scenario: Any, demonstrator: Any, seed: int, starts: int) -> list[dict[str, Any]]:
    """One row per start: ``demonstrated``, ``certified``, ``box_share``, ``ball_share``,
    ``demonstrate_ms``, ``certify_ms``, ``delta``, ``failure``."""
    cov0 = make_coverage("boxes", scenario)
    low, high = cov0.low, cov0.high
    # warm-up, not timed: the compiled kernels, a policy's lazy load, the planner's set-up
    warm = demonstrator.demonstrate(scenario.initial_state(scenario.init.center),
                                    np.random.default_rng([seed, 2**31]))  # fmt: skip
    if warm is not None:
        certify_rollout(scenario, warm.x0, warm.v, trajectory=warm.trajectory,
                        samples_per_period=SAMPLES_PER_PERIOD)  # fmt: skip
    rows = []
    for i in range(starts):
        _, x0 = init_sample(scenario, seed, i)
        row: dict[str, Any] = {"start": i, "demonstrated": False, "certified": False,
                               "box_share": None, "ball_share": None, "delta": None,
                               "certify_ms": None, "failure": None}  # fmt: skip
        t0 = time.perf_counter()
        try:
            demo = demonstrator.demonstrate(x0, np.random.default_rng([seed, i, 1]))
        except Exception as exc:  # a crash is a failed start, the table goes on
            demo, row["failure"] = None, f"raised {type(exc).__name__}: {exc}"
        row["demonstrate_ms"] = 1e3 * (time.perf_counter() - t0)
        if demo is None:
            row["failure"] = row["failure"] or str(getattr(demonstrator, "last_failure", None))
            rows.append(row)
            continue
        row["demonstrated"] = True
        t1 = time.perf_counter()
        cert = certify_rollout(
            scenario, demo.x0, demo.v, trajectory=demo.trajectory,
            samples_per_period=SAMPLES_PER_PERIOD, per_link=False,
        )  # fmt: skip
        row["certify_ms"] = 1e3 * (time.perf_counter() - t1)
        if cert.valid:
            ball = cert.ball()
            cov = make_coverage("boxes", scenario)
            cov.add(ball)
            row.update(certified=True, delta=float(cert.delta))
            row["box_share"] = box_share(ball, low, high)
            row["ball_share"] = float(cov.certified_fraction())
        else:
            row["failure"] = "not certified"
        rows.append(row)
    return rows


def summarise(label: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The table's fields of one demonstrator's rows."""
    ok = [r for r in rows if r["certified"]]
    box = np.array([r["box_share"] for r in ok], dtype=float)
    ball = np.array([r["ball_share"] for r in ok], dtype=float)
    cert_ms = [r["certify_ms"] for r in rows if r["certify_ms"] is not None]
    return {
        "demonstrator": label,
        "starts": len(rows),
        "certified": len(ok),
        "box_median": float(np.median(box)) if ok else None,
        "box_p10": float(np.quantile(box, 0.1)) if ok else None,
        "box_p90": float(np.quantile(box, 0.9)) if ok else None,
        "ball_median": float(np.median(ball)) if ok else None,
        "demonstrate_ms": float(np.median([r["demonstrate_ms"] for r in rows])),
        "certify_ms": float(np.median(cert_ms)) if cert_ms else None,
    }


def _g(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def table(summaries: list[dict[str, Any]]) -> str:
    """The markdown table (ratios to the first row's median box share)."""
    ref = summaries[0]["box_median"] if summaries else None
    head = ["demonstrator", "starts", "certified", "median box share of Init", "[10 %, 90 %]",
            f"ratio to {summaries[0]['demonstrator'] if summaries else '-'}",
            "median ball share of Init", "ms per demonstration", "ms per certificate"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for s in summaries:
        ratio = None if ref in (None, 0.0) or s["box_median"] is None else s["box_median"] / ref
        cells = [
            s["demonstrator"], str(s["starts"]), str(s["certified"]), _g(s["box_median"]),
            f"[{_g(s['box_p10'])}, {_g(s['box_p90'])}]", _g(ratio), _g(s["ball_median"]),
            f"{s['demonstrate_ms']:.1f}",
            "-" if s["certify_ms"] is None else f"{s['certify_ms']:.0f}",
        ]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _parse_demonstrator(text: str) -> tuple[str, str]:
    label, sep, spec = text.partition("=")
    if not sep:
        return text, text
    if not label or not spec:
        raise argparse.ArgumentTypeError(f"--demonstrator: LABEL=SPEC or SPEC, got {text!r}")
    return label, spec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper-5r", help="preset name or TOML path")
    ap.add_argument("--starts", type=int, default=50, help="random Init starts (default 50)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the starts (default 0)")
    ap.add_argument("--demonstrator", action="append", type=_parse_demonstrator, default=None,
                    help="LABEL=SPEC or SPEC (an ej-gym synthesize --demonstrator value), "
                    "repeatable; the first is the ratio's reference (default: RRT and the three "
                    "shipped paper-5r policies)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None, help="write agents_table.md and .json here")
    ap.add_argument("--test", action="store_true", help="2 starts (a smoke run)")
    args = ap.parse_args(argv)
    if args.starts < 1:
        ap.error(f"--starts: must be >= 1, got {args.starts}")
    starts = 2 if args.test else args.starts
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    scenario = load_scenario(args.scenario)
    specs = args.demonstrator or list(DEFAULT_DEMONSTRATORS)
    summaries, all_rows = [], {}
    for label, spec in specs:
        demonstrator = demonstrators.make(spec, scenario)
        rows = measure(scenario, demonstrator, args.seed, starts)
        all_rows[label] = {"spec": spec, "rows": rows}
        summaries.append(summarise(label, rows))
        print(f"{label}: {summaries[-1]['certified']}/{starts} certified", file=sys.stderr)
    text = table(summaries)
    command = "python scripts/agents_table.py " + shlex.join(
        argv if argv is not None else sys.argv[1:]
    )
    text += (f"\n{scenario.name}, {starts} random Init starts (seed {args.seed}); medians over the "
             f"certified demonstrations. Made by `{command.strip()}`.\n")  # fmt: skip
    print(text, end="")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "agents_table.md").write_text(text)
        doc = {"scenario": scenario.name, "seed": args.seed, "starts": starts,
               "summaries": summaries, "demonstrators": all_rows}  # fmt: skip
        (args.out / "agents_table.json").write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
