"""Scale-out of a synthesis run: throughput with 1 and 2 workers, the process pool and Ray, the
serial fraction, and the speed-up Amdahl's law predicts from it.

Each case runs ``ej_gym.synthesis.synthesize`` with the command line's demonstrator (RRT through
OMPL, or the witness path without OMPL), seed 0, ``target_coverage = 1`` and a fixed number of
demonstrations, so that the 1- and 2-worker runs do the same kind of work; Ray is a local Ray
the executor starts (``ray.init(num_cpus=workers)``). From each run's report:

- *demos/s*: the demonstrations after the first round over the wall time from the first
  round's result to the last one (the start-up and the kernels' warm-up left out).
- *busy*: the workers' busy share, ``B / (n W)``: ``B`` the seconds the jobs took on the workers
  (demonstrate, certify and refine, summed), ``W`` the wall time from the first round's hand-over
  to the last result, ``n`` the workers.
- *serial*: the serial fraction of the run in Amdahl's sense, ``s = (W - B/n) / (W - B/n + B)``:
  ``W - B/n`` is the wall time the workers' jobs do not fill (the parent's work that holds them
  up), ``B`` the parallel work. With ``T(n) = T(1) (s + (1 - s) / n)`` this is ``s`` of one run.
- *ahead*: the rounds proposed ahead of the coverage (``SynthesisReport.schedule``; none early in
  a run, see ``lookahead``).
- *parent*: the share of ``W`` the parent spends outside waiting for the executor (its own work,
  the part done while the workers demonstrate included).
- *2 vs 1*: the demos/s of 2 workers over 1 (same scenario, executor and lookahead), and the
  serial fraction it implies, ``s = 2 / S - 1``; then the predicted speed-ups at 16 and 64
  workers, ``S(k) = 1 / (s + (1 - s) / k)``, from the measured serial fraction of the 2-worker
  run and from the 2-vs-1 fit.

``lookahead`` 1 (the default: rounds proposed ahead of the coverage, the coverage updated while
the workers demonstrate) is measured against 0 (each round waits for the one before: the loop
before it) in the same run of the script. On a machine with as many cores as workers the parent's
work takes CPU from the workers, and the 2-vs-1 fit then counts it as serial even where it runs
beside them.

Usage::

    python scripts/bench_scaleout.py --out docs/synthesis/scaleout   # the table, tens of minutes
    python scripts/bench_scaleout.py --only planar-20r --demos 400 --out DIR
    python scripts/bench_scaleout.py --executors ray --ray-address HEAD:6379   # on a Ray cluster
    python scripts/bench_scaleout.py --test                # planar-2r, the process pool, seconds

The first is the committed table's command (run on a quiet machine: nothing else running, the
numba caches warm); ``docs/benchmarks.md`` says where the table lives. ``--test`` runs planar-2r
with few demonstrations through the same code (``--executors process,ray`` adds Ray), to check
the script, not to measure. With ``--out`` the table goes to ``DIR/scaleout.md`` and every run
to ``DIR/scaleout.json``; ``--merge`` keeps the runs already there that this one does not redo.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# scenario: demonstrations per run
CASES = {"planar-10r": 200, "planar-20r": 300}
TEST_CASES = {"planar-2r": 6}


def measure(report: dict) -> dict:
    """The throughput and serial fraction of one run's report (see the module docstring)."""
    recs = report["records"]
    sched = report.get("schedule") or {}
    workers = int(report["settings"]["workers"])
    first = [r for r in recs if r["round"] == 0]
    t_first = max(r["elapsed"] for r in first) if first else 0.0
    t_last = recs[-1]["elapsed"] if recs else 0.0
    later = len(recs) - len(first)
    dps = later / (t_last - t_first) if later > 0 and t_last > t_first else float("nan")
    start = sched.get("first_round")
    if start is None:
        start = report["wall_time"] - t_last  # a report without it: from the start
    wall = max(t_last - float(start), 1e-9)
    st = report["stage_times"]
    busy = sum(float(st.get(k, 0.0)) for k in ("demonstrate", "certify", "refine"))
    serial_time = max(wall - busy / workers, 0.0)
    serial = serial_time / (serial_time + busy) if serial_time + busy > 0 else float("nan")
    parent = max(0.0, wall - float(st.get("executor", 0.0))) / wall
    return {
        "demos": len(recs),
        "wall": wall,
        "dps": dps,
        "busy": busy / (workers * wall),
        "serial": serial,
        "parent": parent,
        "certified": report["certified_fraction"],
        "warm_up": sched.get("warm_up_seconds"),
        "ahead": sched.get("ahead_rounds"),
    }


def amdahl(serial: float, k: int) -> float:
    """Amdahl's speed-up with ``k`` workers for serial fraction ``serial``."""
    return 1.0 / (serial + (1.0 - serial) / k)


def run_case(
    name: str,
    executor: str,
    workers: int,
    lookahead: int,
    demos: int,
    ray_address: str | None = None,
) -> dict:
    """One synthesis run; its measures (and the settings that made it). Ray: a local Ray of
    ``workers`` CPUs that the executor starts, or the cluster at ``ray_address``."""
    from ej_gym.cli.common import make_demonstrator
    from ej_gym.synthesis import synthesize
    from ej_gym.task.scenario import load_scenario

    sc = load_scenario(name)
    dem, description = make_demonstrator(None, sc, certify=False)
    kwargs = dict(
        workers=workers, seed=0, target_coverage=1.0, max_demonstrations=demos,
        lookahead=lookahead, handle_signals=False,
    )  # fmt: skip
    t0 = time.perf_counter()
    if executor == "ray":
        from ej_gym.synthesis.executors import RayExecutor

        with RayExecutor(workers, address=ray_address) as ex:
            _, report = synthesize(sc, dem, executor=ex, **kwargs)
    else:
        _, report = synthesize(sc, dem, executor=executor, **kwargs)
    row = measure(report.to_dict())
    row.update(scenario=name, executor=executor, workers=workers, lookahead=lookahead,
               demonstrator=description, command_seconds=time.perf_counter() - t0)  # fmt: skip
    return row


_KEY = ("scenario", "executor", "workers", "lookahead")


def merge_rows(old: list[dict], new: list[dict]) -> list[dict]:
    """The runs of ``old`` that ``new`` does not redo (same scenario, executor, workers and
    lookahead), then ``new``, ordered by scenario, executor, lookahead (descending) and workers."""
    redone = {tuple(r[k] for k in _KEY) for r in new}
    rows = [r for r in old if tuple(r[k] for k in _KEY) not in redone] + list(new)
    return sorted(rows, key=lambda r: (r["scenario"], r["executor"], -r["lookahead"], r["workers"]))


def fits(rows: list[dict]) -> None:
    """Add to each 2-worker row its 2-vs-1 ratio and the Amdahl predictions."""
    for r in rows:
        one = next(
            (o for o in rows if o["workers"] == 1 and all(
                o[k] == r[k] for k in ("scenario", "executor", "lookahead")
            )), None,
        )  # fmt: skip
        r["ratio"] = r["dps"] / one["dps"] if one is not None and r["workers"] == 2 else None
        r["serial_fit"] = None if r["ratio"] is None else min(1.0, max(0.0, 2.0 / r["ratio"] - 1.0))
        for k in (16, 64):
            r[f"s{k}"] = amdahl(r["serial"], k) if r["workers"] > 1 else None
            fit = r["serial_fit"]
            r[f"s{k}_fit"] = None if fit is None else amdahl(fit, k)


def table(rows: list[dict]) -> str:
    """The markdown table of the runs."""
    head = [
        "scenario", "executor", "workers", "lookahead", "ahead", "demos", "demos/s", "busy",
        "serial", "parent", "2 vs 1", "serial (2 vs 1)", "16 workers", "64 workers",
    ]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.1f} %"

    def speed(a: float | None, b: float | None) -> str:
        if a is None:
            return "-"
        return f"{a:.1f}x" + ("" if b is None else f" ({b:.1f}x)")

    for r in rows:
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        lines.append("| " + " | ".join([
            r["scenario"], r["executor"], str(r["workers"]), str(r["lookahead"]),
            "-" if r["ahead"] is None else str(r["ahead"]), str(r["demos"]), f"{r['dps']:.2f}",
            pct(r["busy"]), pct(r["serial"]), pct(r["parent"]), ratio, pct(r["serial_fit"]),
            speed(r["s16"], r["s16_fit"]), speed(r["s64"], r["s64_fit"]),
        ]) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", action="append", choices=sorted(CASES), default=None)
    ap.add_argument("--demos", type=int, default=None, help="demonstrations per run")
    ap.add_argument(
        "--executors",
        default=None,
        help="comma-separated: process, ray (default both; --test: process)",
    )
    ap.add_argument(
        "--ray-address",
        default=None,
        help="the Ray cluster to join (ray.init(address=...)); default a local Ray per run",
    )
    ap.add_argument("--lookahead", default="1,0", help="comma-separated lookaheads (default 1,0)")
    ap.add_argument("--out", type=Path, default=None, help="write scaleout.md and scaleout.json")
    ap.add_argument(
        "--merge",
        action="store_true",
        help="with --out: keep the runs already in OUT/scaleout.json that this one does not redo",
    )
    ap.add_argument(
        "--test", action="store_true", help="planar-2r, few demonstrations: checks the script"
    )
    args = ap.parse_args(argv)
    cases = dict(TEST_CASES) if args.test else {
        k: v for k, v in CASES.items() if args.only is None or k in args.only
    }  # fmt: skip
    default = "process" if args.test else "process,ray"
    executors = [e for e in (args.executors or default).split(",") if e]
    unknown = sorted(set(executors) - {"process", "ray"})
    if unknown:
        ap.error(f"--executors: unknown {', '.join(unknown)}; known: process, ray")
    lookaheads = [int(x) for x in args.lookahead.split(",") if x]
    rows = []
    for name, demos in cases.items():
        for executor in executors:
            for lookahead in lookaheads:
                for workers in (1, 2):
                    n = args.demos or demos
                    print(f"{name}: {executor}, {workers} worker(s), lookahead {lookahead}, "
                          f"{n} demonstrations", file=sys.stderr, flush=True)  # fmt: skip
                    rows.append(run_case(name, executor, workers, lookahead, n, args.ray_address))
    if args.merge and args.out is not None and (args.out / "scaleout.json").is_file():
        rows = merge_rows(json.loads((args.out / "scaleout.json").read_text()), rows)
    fits(rows)
    text = table(rows)
    print(text, end="")
    print(f"demonstrator: {rows[0]['demonstrator']}" if rows else "no runs")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "scaleout.md").write_text(text)
        (args.out / "scaleout.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
