"""Replay a saved controller's balls into a box coverage with other settings, as a table.

Loads a controller file (``controller.npz`` of ``ej-gym synthesize``), adds its balls in their
order to a fresh :class:`ej_gym.coverage.boxes.BoxCoverage` of its scenario built with the
settings given, and prints one markdown row per checkpoint: the balls added, the certified
fraction (a proven lower bound), the dust, the deep-counted boxes and counts, the counts' work
(box tests, a deterministic measure of their cost), and the seconds spent in the adds and in
the deep counts (made after each round of ``--round`` balls, as
synthesis does with two workers). The same balls in the same order give the same fractions
whatever the machine, so settings can be compared ball for ball; the times are the machine's.

Usage::

    python scripts/coverage_replay.py out/synthesize-planar-20r/controller.npz
    python scripts/coverage_replay.py CONTROLLER --deep-per-add 8 --deep-new-share 0.5
    python scripts/coverage_replay.py CONTROLLER --deep-work-per-add 2e6 --dust 1e-9
    python scripts/coverage_replay.py CONTROLLER --deep-growth 8
    python scripts/coverage_replay.py CONTROLLER --balls 2000 --every 500
    python scripts/coverage_replay.py CONTROLLER --report REPORT --until 3420 --recount 180
    python scripts/coverage_replay.py CONTROLLER --report REPORT --gap 20000

With ``--report`` (the run's ``report.json``) the balls are grouped into the run's own rounds
(the deep counts after each), and ``--until S`` keeps the rounds that started before ``S``
seconds of the run (those after a round whose last demonstration came before ``S``): the state
a run with ``recount_share`` would have reached when its demonstrations stopped. ``--recount
S`` then makes the final recounts of ``recount_share`` for up to ``S`` seconds, as synthesis
does: deeper counts of the boxes with the most volume not proven covered
(:meth:`ej_gym.coverage.boxes.BoxCoverage.count_deeper`, ``--final-nodes`` nodes, slabs down to
``--final-share``, in chunks of :data:`ej_gym.synthesis.config.FINAL_CHUNK`; ``--final-nodes 0``:
none), then recounts of the boxes met since their count
(:meth:`ej_gym.coverage.boxes.BoxCoverage.recount`, in chunks of
:data:`ej_gym.synthesis.config.RECOUNT_CHUNK`), a row every chunk.
``--gap N`` ends with where the proof falls short of the estimate
(:func:`ej_gym.coverage.gap.coverage_gap`, ``N`` points in each part of Init, seed
``--gap-seed``).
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controller", help="controller file (controller.npz)")
    parser.add_argument("--balls", type=int, default=0, help="balls to add (0: all)")
    parser.add_argument("--every", type=int, default=1000, help="a row every this many balls")
    parser.add_argument("--round", type=int, default=2, help="balls per round (deep counts)")
    parser.add_argument("--deep-per-add", type=int, default=None, help="deep counts per ball")
    parser.add_argument("--deep-new-share", type=float, default=None, help="share for new boxes")
    parser.add_argument("--deep-boxes", type=int, default=None, help="most deep-counted boxes")
    parser.add_argument("--deep-nodes", type=int, default=None, help="nodes per deep count")
    parser.add_argument(
        "--deep-work-per-add", type=float, default=None, help="deep counts' box tests per ball"
    )
    parser.add_argument(
        "--deep-growth", type=float, default=None, help="most growth of the counts per ball"
    )
    parser.add_argument("--dust", type=float, default=None, help="dust threshold (of Init)")
    parser.add_argument(
        "--deep-threads", type=int, default=None, help="threads for the deep counts"
    )
    parser.add_argument("--report", default=None, help="the run's report.json (its rounds)")
    parser.add_argument(
        "--until", type=float, default=None, help="with --report: rounds started before, s"
    )
    parser.add_argument("--recount", type=float, default=0.0, help="final recounts, s")
    parser.add_argument(
        "--final-nodes", type=int, default=None, help="nodes of the final deeper counts (0: none)"
    )
    parser.add_argument(
        "--final-share", type=float, default=None, help="least slab share of the deeper counts"
    )
    parser.add_argument(
        "--gap", type=int, default=0, help="points per part for the gap account (0: none)"
    )
    parser.add_argument("--gap-seed", type=int, default=0, help="seed of the gap account")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    for name in ("balls", "every", "round"):
        if getattr(args, name) < (0 if name == "balls" else 1):
            parser.error(f"--{name} must be {'>= 0' if name == 'balls' else '>= 1'}")
    if args.final_nodes is not None and args.final_nodes < 0:
        parser.error("--final-nodes must be >= 0")
    if args.final_share is not None and not (0.0 <= args.final_share < 1.0):
        parser.error("--final-share must be in [0, 1)")
    if args.gap < 0:
        parser.error("--gap must be >= 0")
    if not (args.recount >= 0.0):
        parser.error("--recount must be >= 0")
    if args.until is not None and args.report is None:
        parser.error("--until needs --report")

    from ej_gym.certificates.controller import CertifiedController
    from ej_gym.coverage import make_coverage

    try:
        ctrl = CertifiedController.load(args.controller)
    except (OSError, ValueError) as exc:
        parser.error(f"controller: {exc}")
    kwargs = {
        key: value
        for key, value in (
            ("deep_per_add", args.deep_per_add),
            ("deep_new_share", args.deep_new_share),
            ("deep_boxes", args.deep_boxes),
            ("deep_nodes", args.deep_nodes),
            ("deep_work_per_add", args.deep_work_per_add),
            ("deep_growth", args.deep_growth),
            ("dust", args.dust),
            ("deep_threads", args.deep_threads),
        )
        if value is not None
    }
    try:
        cov = make_coverage("boxes", ctrl.scenario, **kwargs)
    except ValueError as exc:
        parser.error(str(exc))
    cov.defer_deep = True
    balls = ctrl.balls
    ends: set[int] = set()  # the ball indices after which a round's deep counts are made
    if args.report is not None:
        try:
            records = json.loads(Path(args.report).read_text())["records"]
            rounds: dict[int, list[dict]] = {}
            for rec in records:
                rounds.setdefault(int(rec["round"]), []).append(rec)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            parser.error(f"--report: not a readable synthesis report ({exc})")
        kept: list[int] = []
        started: float | None = None  # the previous round's last demonstration, s
        for _, recs in sorted(rounds.items()):
            if args.until is not None and started is not None and started >= args.until:
                break
            kept += [int(r["ball_index"]) for r in recs if r["success"]]
            if kept:
                ends.add(len(kept) - 1)
            started = max(float(r["elapsed"]) for r in recs)
        if kept != list(range(len(kept))) or len(kept) > len(ctrl.balls):
            parser.error("--report: its records do not match the controller's balls")
        balls = ctrl.balls[: len(kept)]
    if args.balls:
        balls = balls[: args.balls]
    bar = None
    if not args.no_progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(balls), unit="ball", desc=f"replay {ctrl.scenario.name}")
    print(f"{ctrl.scenario.name}: {len(balls)} balls of {args.controller}")
    print(
        f"deep_per_add {cov.deep_per_add}, deep_new_share {cov.deep_new_share}, "
        f"deep_boxes {cov.deep_boxes}, deep_nodes {cov.deep_nodes}, "
        f"deep_work_per_add {cov.deep_work_per_add:g}, deep_growth {cov.deep_growth:g}, "
        f"dust {cov.dust:g}, max_boxes {cov.max_boxes}, deep_threads {cov.deep_threads}"
    )
    print()
    print(
        "| balls | certified | dust | deep-counted boxes | deep counts | deep work "
        "| add s | deep counts s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    t_add = t_deep = 0.0
    for i, ball in enumerate(balls):
        t0 = time.perf_counter()
        cov.add(ball)
        t_add += time.perf_counter() - t0
        last = i + 1 == len(balls)
        if (i in ends if ends else (i + 1) % args.round == 0) or last:
            t0 = time.perf_counter()
            cov.deepen_pending()
            t_deep += time.perf_counter() - t0
        if bar is not None:
            bar.update(1)
        if (i + 1) % args.every == 0 or last:
            rep = cov.report(1)
            row = (
                f"| {i + 1} | {cov.certified_fraction():.4f} | {cov.dust_volume:.4f} | "
                f"{rep['n_deep_boxes']} | {rep['n_deep_counts']} | {rep['deep_work']:.4g} | "
                f"{t_add:.1f} | {t_deep:.1f} |"
            )
            if bar is not None:
                bar.write(row)
            else:
                print(row, flush=True)
    if bar is not None:
        bar.close()
    if args.recount > 0.0:
        from ej_gym.synthesis.config import FINAL_CHUNK, FINAL_NODES, FINAL_SHARE, RECOUNT_CHUNK

        nodes = FINAL_NODES if args.final_nodes is None else args.final_nodes
        share = FINAL_SHARE if args.final_share is None else args.final_share
        print()
        print("| final recounts, s | certified | deeper counts | recounts |")
        print("| --- | --- | --- | --- |")
        t0 = time.perf_counter()
        deeper = made = 0
        k = -1
        print(f"| 0.0 | {cov.certified_fraction():.4f} | 0 | 0 |", flush=True)

        def row() -> None:
            print(
                f"| {time.perf_counter() - t0:.1f} | {cov.certified_fraction():.4f} | {deeper} "
                f"| {made} |",
                flush=True,
            )

        while nodes and time.perf_counter() - t0 < args.recount:
            d = cov.count_deeper(FINAL_CHUNK, nodes, share)
            if d == 0:
                break
            deeper += d
            if deeper % (8 * FINAL_CHUNK) < FINAL_CHUNK:
                row()
        t_deeper = time.perf_counter() - t0
        while time.perf_counter() - t0 < args.recount:
            k = cov.recount(RECOUNT_CHUNK)
            if k == 0:
                break
            made += k
            row()
        row()
        done = "every box due recounted" if k == 0 else "ended by the time"
        print(
            f"\n{deeper} deeper counts ({nodes} nodes, slabs down to {share:g}) in "
            f"{t_deeper:.1f} s, then {made} recounts; {time.perf_counter() - t0:.1f} s in all "
            f"({done})"
        )
    if args.gap:
        from ej_gym.coverage.gap import coverage_gap, gap_table

        t0 = time.perf_counter()
        parts = coverage_gap(cov, n=args.gap, rng=args.gap_seed)
        print()
        print(
            f"Where the proof falls short of the estimate ({args.gap} points per part, seed "
            f"{args.gap_seed}, {time.perf_counter() - t0:.1f} s; shares are Monte Carlo "
            "estimates with 95 % intervals, fractions of Init):"
        )
        print()
        print(gap_table(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
