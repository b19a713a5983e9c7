"""Robust certificates: how much model error and which torque limits they tolerate, per preset and
design, and the certified coverage a synthesis reaches under them.

Three tables (and a figure), written to ``--out``:

- **tolerance**: per preset and design, the largest relative error on every mass, inertia,
  centre of mass, stiffness, damping and motor inertia at once for which the robust certificate
  of the preset's witness demonstration (from Init's centre) proves a box, with and without
  torque limits of 1.5 times the peak commanded torque of that nominal (bisection on a log scale
  between 1e-10 and 5e-2; ``0`` when even 1e-10 fails);
- **by field**: the same for the robust design, one field of
  :data:`~ej_gym.model.uncertainty.UNCERTAIN_FIELDS` at a time (the others exact), without limits;
- **coverage**: the certified coverage of a synthesis with the default demonstrator after
  ``--max-demos`` demonstrations (a budget that does not depend on the machine's speed), against
  the relative error on every field (:data:`ERRORS`), with and without those limits, for the
  scenario's design and the robust design (:meth:`~ej_gym.model.linear.LinearDesign.robust`). A
  row's errors after the first that certified nothing are not run (the table says so).

``python scripts/robust_table.py --out docs/synthesis/robust`` (long: about an hour on 2 cores);
``--test``: a seconds-long smoke run; ``--render DIR``: the tables and the figure again from the
``robust.json`` a run wrote there (with ``--note``: a sentence on how the run was made, e.g. the
load the machine was under).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ej_gym.certificates.rollout import certify_rollout  # noqa: E402
from ej_gym.demonstrators.registry import make  # noqa: E402
from ej_gym.demonstrators.waypoints import witness_demonstration  # noqa: E402
from ej_gym.model.uncertainty import UNCERTAIN_FIELDS, ModelUncertainty  # noqa: E402
from ej_gym.synthesis import synthesize  # noqa: E402
from ej_gym.task.design_spec import DesignSpec  # noqa: E402
from ej_gym.task.scenario import Scenario, load_scenario  # noqa: E402

ERRORS = (0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 5e-3, 1e-2, 2e-2, 5e-2)
"""The relative errors of the coverage table (0 to 5 %; the errors after one that certifies
nothing are not run)."""
ROBUST_GAIN = {"paper-5r": 20.0, "planar-2r": 10.0, "planar-10r": 10.0}
"""The robust design's pole radius per preset, rad/s."""
ACTION_SCALE = 1e7
"""rad/s^4: the robust design's gains need a larger action scale than the presets'."""


def designs(name: str) -> dict[str, Scenario]:
    """The preset with its own design and with the robust one."""
    base = load_scenario(name)
    spec = DesignSpec(method="robust", alpha=0.5, options={"gain_bound": ROBUST_GAIN[name]})
    return {
        base.design_spec.method: base,
        "robust": base.replace(design_spec=spec, action_scale=ACTION_SCALE),
    }


def peak_torque(sc: Scenario) -> float:
    """The peak commanded torque of the witness nominal, N m (every link)."""
    x0, v = witness_demonstration(sc)
    cert = certify_rollout(sc, x0, v, torque_limits=np.full(sc.n_links, 1e12))
    return float(np.max(cert.torque_bound)) if cert.torque_bound is not None else math.nan


def tolerance(
    sc: Scenario, limits: np.ndarray | None, steps: int, fields: tuple[str, ...] = UNCERTAIN_FIELDS
) -> float:
    """The largest relative error on ``fields`` (bisection in log scale) at which the witness
    certifies."""
    x0, v = witness_demonstration(sc)

    def ok(eps: float) -> bool:
        unc = ModelUncertainty.uniform(eps, sc.n_links, fields)
        return certify_rollout(sc, x0, v, uncertainty=unc, torque_limits=limits).valid

    lo, hi = -10.0, math.log10(5e-2)
    if not ok(10.0**lo):
        return 0.0
    if ok(10.0**hi):
        return 10.0**hi
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(10.0**mid) else (lo, mid)
    return 10.0**lo


def coverage_row(
    sc: Scenario, limits, errors, max_demos: int, demonstrator: str, executor: str,
    time_limit: float,
):  # fmt: skip
    """Certified fractions and demonstrations per error (None: not run), each synthesis stopped
    after ``max_demos`` demonstrations or ``time_limit`` seconds."""
    out = []
    stop = False
    for eps in errors:
        if stop:
            out.append(None)
            continue
        unc = None if eps == 0 else ModelUncertainty.uniform(eps, sc.n_links)
        run_sc = sc.replace(uncertainty=unc, torque_limits=limits)
        t0 = time.perf_counter()
        _, report = synthesize(
            run_sc, make(demonstrator, run_sc), target_coverage=0.99,
            max_demonstrations=max_demos, time_limit=time_limit, executor=executor, workers=2,
            seed=0,
            handle_signals=False, progress=False,
        )  # fmt: skip
        frac = float(report.certified_fraction)
        out.append({"certified": frac, "demonstrations": len(report.records),
                    "balls": int(report.n_successes),
                    "seconds": time.perf_counter() - t0})  # fmt: skip
        stop = frac == 0.0
        limited = "on" if limits is not None else "off"
        print(f"  {sc.name} {sc.design_spec.method}, limits {limited}, error {eps:g}: "
              f"certified {frac:.3f} ({report.n_successes} balls, "
              f"{time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/robust"))
    ap.add_argument("--max-demos", type=int, default=40, help="demonstrations per synthesis")
    ap.add_argument("--time-limit", type=float, default=60.0, help="s per synthesis")
    ap.add_argument("--test", action="store_true", help="a seconds-long smoke run")
    ap.add_argument("--note", default=None, help="a sentence on how the run was made")
    ap.add_argument("--render", type=Path, default=None, help="re-render DIR/robust.json")
    args = ap.parse_args(argv)
    if args.render is not None:
        data = json.loads((args.render / "robust.json").read_text())
        meta, rows = data["meta"], data["rows"]
        if args.note is not None:
            meta["note"] = args.note
            (args.render / "robust.json").write_text(json.dumps(data, indent=1))
        (args.render / "README.md").write_text(markdown(rows, meta))
        figure(rows, meta["errors"], args.render / "robust_coverage.png")
        return 0
    presets = ["planar-2r"] if args.test else ["paper-5r", "planar-2r", "planar-10r"]
    steps = 1 if args.test else 8
    executor = "local" if args.test else "process"
    errors = (0.0, 1e-4) if args.test else ERRORS
    max_demos = 2 if args.test else args.max_demos
    demonstrator = "witness" if args.test else "rrt"
    t_start = time.perf_counter()
    rows: list[dict] = []
    for name in presets:
        for design, sc in list(designs(name).items())[: 1 if args.test else None]:
            peak = peak_torque(sc)
            limits = np.full(sc.n_links, 1.5 * peak)
            row = {"preset": name, "design": design, "peak_torque": peak,
                   "limits": float(limits[0]),
                   "tolerance": tolerance(sc, None, steps),
                   "tolerance_limited": tolerance(sc, limits, steps)}  # fmt: skip
            if design == "robust" and not args.test:
                row["by_field"] = {
                    f: tolerance(sc, None, steps - 2, (f,)) for f in UNCERTAIN_FIELDS
                }
            cov = (errors, max_demos, demonstrator, executor, args.time_limit)
            row["coverage"] = coverage_row(sc, None, *cov)
            row["coverage_limited"] = coverage_row(sc, limits, *cov)
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if not k.startswith("coverage")}))
    args.out.mkdir(parents=True, exist_ok=True)
    machine = f"{platform.processor() or platform.machine()}, {platform.system()}"
    meta = {"command": "python scripts/robust_table.py " + " ".join(argv or sys.argv[1:]),
            "machine": machine, "max_demos": max_demos, "errors": list(errors),
            "time_limit": args.time_limit, "note": args.note,
            "wall_time": time.perf_counter() - t_start}  # fmt: skip
    (args.out / "robust.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    (args.out / "README.md").write_text(markdown(rows, meta))
    figure(rows, errors, args.out / "robust_coverage.png")
    print(markdown(rows, meta))
    return 0


def _pct(x: float) -> str:
    return "0" if x == 0 else f"{100 * x:.2g} %"


def markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        "# Robust certificates: tolerated model error and torque limits",
        "",
        "Regenerate with the command at the end; the proofs are in "
        "[the robust tube](../../theory.md#robust-tube), the usage in "
        "[robust certificates](../../certificates.md#robust-certificates).",
        "",
        "![certified coverage against the relative error](robust_coverage.png)",
        "",
        "The largest relative error on every parameter at once for which the robust certificate "
        "of the witness demonstration proves a box (bisection on a log scale), without and with "
        "torque limits of 1.5 times the peak commanded torque of that nominal:",
        "",
        "| preset | design | peak torque (N m) | tolerated error | with the limits |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {r['design']} | {r['peak_torque']:.3g} | "
            f"{r['tolerance']:.2g} | {r['tolerance_limited']:.2g} |"
        )
    by_field = [r for r in rows if "by_field" in r]
    if by_field:
        fields = list(by_field[0]["by_field"])
        lines += [
            "",
            "The same for the robust design, one field at a time (the others exact), without "
            "torque limits:",
            "",
            "| preset | " + " | ".join(f"`{f}`" for f in fields) + " |",
            "| --- | " + " | ".join("---" for _ in fields) + " |",
        ]
        for r in by_field:
            cells = [f"{r['by_field'][f]:.2g}" for f in fields]
            lines.append(f"| {r['preset']} | " + " | ".join(cells) + " |")
    errs = meta["errors"]
    lines += [
        "",
        f"Certified coverage after {meta['max_demos']} demonstrations or "
        f"{meta.get('time_limit', 0):.0f} s, whichever comes first (the default demonstrator, "
        "2 process workers, seed 0; the number of certified balls in brackets) "
        'against the relative error on every field; "-": not run, a smaller error certified '
        "nothing:",
        "",
        "| preset | design | limits | " + " | ".join(_pct(e) for e in errs) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in errs) + " |",
    ]
    for r in rows:
        for key, label in (("coverage", "none"), ("coverage_limited", f"{r['limits']:.3g} N m")):
            if key not in r:
                continue
            cells = ["-" if c is None else f"{c['certified']:.3f} ({c['balls']})" for c in r[key]]
            lines.append(f"| {r['preset']} | {r['design']} | {label} | " + " | ".join(cells) + " |")
    lines += ["", f"Command: `{meta['command']}`; machine: {meta['machine']}; "
              f"{meta['wall_time']:.0f} s in all."]  # fmt: skip
    if meta.get("note"):
        lines += ["", meta["note"]]
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], errors, path: Path) -> None:
    """Certified coverage against the relative error, one panel per preset: a colour per design,
    solid without and dashed with the torque limits; the error axis logarithmic, 0 a decade below
    the smallest error."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    designs_ = list(dict.fromkeys(r["design"] for r in rows))
    colours = {d: f"C{i}" for i, d in enumerate(designs_)}
    xs = [e if e > 0 else 0.1 * min(x for x in errors if x > 0) for e in errors]
    fig, axes = plt.subplots(
        1, len(presets), figsize=(3.6 * len(presets), 3.6), sharey=True, squeeze=False
    )
    for ax, name in zip(axes[0], presets, strict=True):
        for r in (r for r in rows if r["preset"] == name):
            for key, style in (("coverage", "-"), ("coverage_limited", "--")):
                if key not in r:
                    continue
                ys = [np.nan if c is None else c["certified"] for c in r[key]]
                limited = f", limits {r['limits']:.3g} N m" if "limited" in key else ""
                ax.plot(xs, ys, style, marker="o" if style == "-" else "s", markersize=4,
                        color=colours[r["design"]], label=f"{r['design']}{limited}")  # fmt: skip
        ax.set_xscale("log")
        shown = [0, *range(1, len(xs), 2)]
        ax.set_xticks([xs[i] for i in shown], [_pct(errors[i]) for i in shown], rotation=45)
        ax.minorticks_off()
        ax.set_title(name)
        ax.set_xlabel("relative error on every parameter")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[0][0].set_ylabel("certified coverage")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
