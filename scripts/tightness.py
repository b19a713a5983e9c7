"""How tight are the certificates? Each certified set against the smallest failing scale found by
simulation: the single ball against an adversarial search (psi units), and the Init-slice boxes
(the box certificate, and the box of the per-link radii it replaces) along their corner
directions with exact rollouts.

Run: ``python scripts/tightness.py`` (``--test`` for a seconds-long smoke run; ``--out DIR``
writes ``tightness.md`` and ``tightness.json``). Rollouts: demonstrations of the scenario (the
witness path, or a planner with ``--demonstrator``) from the Init centre and from uniform Init
points. Box tightness is ``1 / lambda``, ``lambda`` the smallest scale of the box along a corner
direction whose start fails: ``claim`` counts a collision before the box's arrival time or a miss
of the Goal at it (what the certificate states), ``task`` a collision before first reaching the
Goal or no Goal by ``t_max`` (what the task needs). 1 means as large as what holds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
from pathlib import Path

import numpy as np

from ej_gym.certificates.falsify import box_tightness, tightness
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.waypoints import witness_demonstration
from ej_gym.task.scenario import InitSet, Scenario, load_scenario


def velocity_variant(name: str, speed: float = 0.05) -> Scenario:
    """A preset with a velocity box of +-``speed`` rad/s per joint in Init."""
    sc = load_scenario(name)
    n = sc.n_links
    init = InitSet(sc.init.q_low, sc.init.q_high, -speed * np.ones(n), speed * np.ones(n))
    return sc.replace(init=init, name=f"{name}+velocity")


def scenario_by_label(label: str) -> Scenario:
    if label.endswith("+velocity"):
        return velocity_variant(label.removesuffix("+velocity"))
    return load_scenario(label)


def demonstrations(sc: Scenario, count: int, seed: int, demonstrator: str):
    """``count`` valid ``(x0, v)`` from the Init centre and uniform Init points."""
    rng = np.random.default_rng(seed)
    make = None
    if demonstrator != "witness":
        from ej_gym.demonstrators.registry import make as make_demonstrator

        make = make_demonstrator(demonstrator, sc)
    found, tries = [], 0
    while len(found) < count and tries < 4 * count:
        q = sc.init.center if tries == 0 else rng.uniform(sc.init.q_low, sc.init.q_high)
        tries += 1
        x0 = sc.initial_state(q)
        if make is None:
            x0, v = witness_demonstration(sc, q)
        else:
            demo = make.demonstrate(x0, np.random.default_rng([seed, tries]))
            if demo is None:
                continue
            x0, v = demo.x0, demo.v
        found.append((x0, v))
    return found


def per_link_box_certificate(cert):
    """The certificate with its box replaced by the per-link set's box on the slice
    (``deltas_i / sqrt(P_i11)``, rest Init only) at the per-link arrival time."""
    if cert.deltas is None or cert.arrival_time is None:
        return None
    box = cert.deltas / np.sqrt(cert.design.P[:, 0, 0])
    return dataclasses.replace(cert, box=box, box_arrival_time=cert.arrival_time)


def median_range(values: list[float]) -> str:
    if not values:
        return "-"
    v = np.asarray(values)
    return f"{np.median(v):.2f} ({v.min():.2f} to {v.max():.2f})"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--scenario",
        action="append",
        help="scenario (repeatable; a '+velocity' suffix adds a +-0.05 rad/s velocity box); "
        "default paper-5r, planar-10r and paper-5r+velocity",
    )
    parser.add_argument("--balls", type=int, default=8, help="demonstrations per scenario")
    parser.add_argument("--demonstrator", default="witness", help="witness or a registry name")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--psi", action="store_true", help="also the single ball (slow)")
    parser.add_argument("--out", type=Path, help="write tightness.md and tightness.json here")
    parser.add_argument("--test", action="store_true", help="smoke run (seconds)")
    args = parser.parse_args(argv)
    labels = args.scenario or ["paper-5r", "planar-10r", "paper-5r+velocity"]
    if args.test:
        labels, args.balls = labels[:1] if args.scenario else ["planar-2r"], 1
    kw = {"bisections": 2, "corners": 4} if args.test else {"bisections": 8, "corners": 32}
    rows, raw = [], []
    for label in labels:
        sc = scenario_by_label(label)
        found = demonstrations(sc, args.balls, args.seed, args.demonstrator)
        box_claim, box_task, old_claim, old_task, ball_ratio, volume = [], [], [], [], [], []
        for i, (x0, v) in enumerate(found):
            cert = certify_rollout(sc, x0, v, per_link=not sc.init.has_velocity)
            if cert.box is None:
                continue
            rng = np.random.default_rng([args.seed, i])
            entry = {"scenario": label, "index": i, "box": cert.box.tolist()}
            entry["box_claim"] = box_tightness(sc, cert, rng, criterion="claim", **kw)
            entry["box_task"] = box_tightness(sc, cert, rng, criterion="task", **kw)
            old = per_link_box_certificate(cert) if not sc.init.has_velocity else None
            if old is not None:
                entry["per_link_claim"] = box_tightness(sc, old, rng, criterion="claim", **kw)
                entry["per_link_task"] = box_tightness(sc, old, rng, criterion="task", **kw)
                entry["volume_ratio"] = float(np.prod(cert.box / old.box))
            if args.psi and cert.delta > 0:
                upper = tightness(sc, cert, rng)
                entry["ball"] = None if upper is None else cert.delta / upper
            for key, store in (
                ("box_claim", box_claim), ("box_task", box_task), ("per_link_claim", old_claim),
                ("per_link_task", old_task), ("ball", ball_ratio), ("volume_ratio", volume),
            ):  # fmt: skip
                if entry.get(key) is not None:
                    store.append(entry[key])
            raw.append(entry)
        rows.append(
            {
                "scenario": label,
                "balls": len(box_claim),
                "box_claim": median_range(box_claim),
                "box_task": median_range(box_task),
                "per_link_claim": median_range(old_claim),
                "per_link_task": median_range(old_task),
                "volume": "-" if not volume else f"{np.median(volume):.0f}x",
                "ball": median_range(ball_ratio),
            }
        )
    header = (
        "| scenario | balls | box: claim | box: task | per-link box: claim | per-link box: task "
        "| box volume / per-link box volume (median) |"
    )
    lines = [header, "| --- " * 7 + "|"]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['balls']} | {r['box_claim']} | {r['box_task']} | "
            f"{r['per_link_claim']} | {r['per_link_task']} | {r['volume']} |"
        )
    if args.psi:
        lines.append("")
        lines.append("Single ball (delta / smallest failing psi radius, adversarial search):")
        lines.extend(f"- {r['scenario']}: {r['ball']}" for r in rows)
    table = "\n".join(lines)
    print(f"Certificate tightness (median, range over balls; exact rollouts; {args.demonstrator})")
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        machine = f"{platform.machine()}, {platform.python_implementation()} "
        machine += f"{platform.python_version()}"
        cmd = "python scripts/tightness.py " + " ".join(sys.argv[1:] if argv is None else argv)
        (args.out / "tightness.md").write_text(
            "# Certificate tightness\n\n"
            f"Made by `{cmd.strip()}` on {machine}, 2 cores (no timings in this table).\n\n"
            f"{__doc__.split(chr(10) + chr(10), 1)[1].strip()}\n\n{table}\n"
        )
        (args.out / "tightness.json").write_text(json.dumps(raw, indent=1) + "\n")


if __name__ == "__main__":
    main()
