"""``ej-gym demo``: simulates the default arm (``paper-5r``) tracking a rest-to-rest reference
through the exact feedback linearization, in the exact mode, the RK4 plant mode and a tight
reference integrator, and prints the tracking error, the linearization error (how far the
nonlinear plant's ``xi(x(t))`` is from the linear chain's solution) and timings; then certifies a
scenario's witness demonstration."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ej_gym.cli.common import (
    UsageError,
    design_by_name,
    emit_json,
    load_scenario_once,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    say,
    suggestion,
)

__all__ = ["add_parser", "run"]


def run(args: argparse.Namespace) -> int:
    """Run ``ej-gym demo``; 0 iff the plant rollout stayed within its limits."""
    from ej_gym.model.dynamics import ElasticArm
    from ej_gym.model.params import ARM_PRESETS, arm_preset
    from ej_gym.model.reference import rest_to_rest, tracking_signal
    from ej_gym.model.simulate import PlantClosedLoop, closed_loop, simulate_reference

    scenario, problems = None, []
    if args.scenario:
        try:
            scenario = load_scenario_once(args.scenario)
        except ValueError as exc:
            problems.append(str(exc))
    if args.arm is not None and args.arm not in ARM_PRESETS:
        problems.append(
            f"--arm: unknown preset {args.arm!r}{suggestion(args.arm, ARM_PRESETS)}; known: "
            f"{', '.join(sorted(ARM_PRESETS))}"
        )
    if round(args.horizon / args.dt) < 1:
        problems.append(
            f"--horizon: {args.horizon:g} s is shorter than one control period (--dt "
            f"{args.dt:g} s): nothing to simulate"
        )
    if problems:  # every mistake at once, before anything is printed
        raise UsageError(problems)
    if args.arm is not None:
        params = arm_preset(args.arm)
        arm_name = args.arm
    elif scenario is not None:
        params, arm_name = scenario.arm, f"scenario {scenario.name}'s arm"
    else:
        params, arm_name = arm_preset("paper-5r"), "paper-5r"
    arm = ElasticArm(params)
    n = arm.n_links
    if args.design == "scenario" and scenario is not None and scenario.n_links == n:
        design = scenario.design
        design_name = f"scenario {scenario.name}'s ({scenario.design_spec.method})"
    else:
        name = "sdp" if args.design == "scenario" else args.design
        design = design_by_name(name, n, args.alpha)
        design_name = f"{name}, alpha {args.alpha}"
    say(f"ej-gym demo: arm {arm_name} ({n} links), design {design_name}, alpha {design.alpha}")
    rng = np.random.default_rng(args.seed)
    q0 = rng.uniform(-0.5, 0.5, n)
    q1 = q0 + rng.uniform(-1.0, 1.0, n)
    dt = args.dt
    steps = round(args.horizon / dt)
    t_mid = (np.arange(steps) + 0.5) * dt
    v_seq = tracking_signal(rest_to_rest(q0, q1, args.duration, t_mid), design.K, n)
    t_grid = np.arange(steps + 1) * dt
    q_des = rest_to_rest(q0, q1, args.duration, t_grid)[:, :n]
    x0 = arm.rest_state(q0)
    xi0 = arm.xi(x0)

    def timed(fn, repeat=1):
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
        return out, best

    exact = closed_loop(design, dt)
    plant = PlantClosedLoop(arm, design, dt, substeps=args.substeps)
    exact.rollout(xi0, v_seq[:2])  # warm up (numba compiles on first call)
    plant.rollout(x0, v_seq[:2])
    xi_exact, t_exact = timed(lambda: exact.rollout(xi0, v_seq), 5)
    (x_plant, peaks, ok), t_plant = timed(lambda: plant.rollout(x0, v_seq), 3)
    x_ref, t_ref = timed(lambda: simulate_reference(arm, design, x0, v_seq, dt))

    scale = np.max(np.abs(xi_exact), axis=0)
    scale[scale == 0] = 1.0

    def lin_err(xs):
        return np.max(np.abs(arm.xi(xs) - xi_exact) / scale)

    say(f"  reference: rest-to-rest in {args.duration} s, horizon {args.horizon} s, dt = {dt} s")
    say(f"  P_11 (overshoot factor) per link: {np.round(design.overshoot_factor, 3)}")
    say("")
    track = np.max(np.abs(xi_exact[:, :n] - q_des))
    say(f"  tracking error max |q - q_des|          : {track:.3e} rad")
    say(f"  peak motor torque                       : {np.max(peaks):.2f} N m")
    say("  linearization error max |xi(x) - xi_lin| / max|xi_lin| (per coordinate):")
    say(f"    RK4 plant mode ({args.substeps} sub-steps/period)   : {lin_err(x_plant):.3e}")
    say(f"    reference DOP853 (rtol 1e-12)         : {lin_err(x_ref):.3e}")
    joint = np.max(np.abs(x_plant[:, :n] - xi_exact[:, :n]))
    say(f"  joint error RK4 vs exact                : {joint:.3e} rad")
    say("")
    say("  timings (per control period):")
    say(f"    exact mode        : {t_exact / steps * 1e6:9.2f} us")
    say(f"    RK4 plant mode    : {t_plant / steps * 1e6:9.2f} us")
    say(f"    reference DOP853  : {t_ref / steps * 1e6:9.2f} us")
    witness = _certify_witness(args) if args.scenario else None
    status = 0 if ok else 1
    if args.json:
        emit_json("demo", status, {
            "arm": arm_name, "n_links": n, "design": design_name, "alpha": design.alpha,
            "plant_within_limits": bool(ok), "tracking_error": track,
            "peak_motor_torque": float(np.max(peaks)),
            "linearization_error": {"plant": lin_err(x_plant), "reference": lin_err(x_ref)},
            "joint_error": joint,
            "timings_us": {"exact": t_exact / steps * 1e6, "plant": t_plant / steps * 1e6,
                           "reference": t_ref / steps * 1e6},
            "witness": witness,
        })  # fmt: skip
    return status


def _certify_witness(args: argparse.Namespace) -> dict[str, Any]:
    """Certify the witness demonstration of a scenario and report it (and optionally a figure);
    the ``witness`` part of the ``--json`` summary."""
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.coverage.registry import make_coverage
    from ej_gym.demonstrators.waypoints import witness_demonstration

    sc = load_scenario_once(args.scenario)
    x0, v = witness_demonstration(sc)
    t0 = time.perf_counter()
    cert = certify_rollout(sc, x0, v, per_link=True)
    elapsed = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "scenario": sc.name, "valid": bool(cert.valid), "delta": float(cert.delta),
        "binding": cert.binding if cert.valid else None, "certify_time": elapsed,
        "certified_fraction": None, "estimated": None, "figure": None,
    }  # fmt: skip
    say("")
    say(f"  certificate of the witness demonstration on scenario {sc.name}:")
    say(
        f"    valid {cert.valid}, delta = {cert.delta:.4f} (goal term {cert.delta_goal:.4f}, "
        f"obstacle term {cert.delta_unsafe:.4f}), certified in {elapsed * 1e3:.1f} ms"
    )
    if cert.valid:
        link = f", link {cert.binding_link + 1}" if cert.binding == "unsafe" else ""
        say(f"    enters Goal at {cert.goal_time:.2f} s, arrival time {cert.arrival_time:.2f} s,"
            f" binding: {cert.binding} at {cert.binding_time:.2f} s{link}")  # fmt: skip
        cov = make_coverage("boxes", sc)
        cov.add(cert.ball())
        est = cov.estimated_fraction(n_samples=20000)
        summary["certified_fraction"] = cov.certified_fraction()
        summary["estimated"] = {"fraction": est.fraction, "low": est.low, "high": est.high,
                                "n_samples": est.n_samples}  # fmt: skip
        say(f"    Init covered by this one ball: certified (lower bound) "
            f"{cov.certified_fraction():.4f}; estimated (Monte Carlo) {est.fraction:.4f} "
            f"[{est.low:.4f}, {est.high:.4f}] 95 % CI")  # fmt: skip
    if args.out:
        import matplotlib

        matplotlib.use("Agg")
        from pathlib import Path

        from ej_gym.plotting.rollout_figures import certificate_figure

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        certificate_figure(sc, cert).savefig(out / "certificate.png", dpi=100)
        say(f"    figure written to {out / 'certificate.png'}")
        summary["figure"] = str(out / "certificate.png")
    return summary


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the command to ``ej-gym``'s subparsers."""
    demo = subparsers.add_parser("demo", help="simulate the default arm tracking a reference")
    demo.add_argument(
        "--arm", default=None,
        help="an arm preset (default: the scenario's arm, or paper-5r without a scenario)",
    )  # fmt: skip
    demo.add_argument(
        "--design",
        default="scenario",
        choices=["scenario", "lqr", "sdp", "place"],
        help="linear design: the scenario's, or one built for the arm with --alpha",
    )
    demo.add_argument("--alpha", type=nonnegative_float, default=0.5, help="CAF decay rate, 1/s")
    demo.add_argument("--dt", type=positive_float, default=0.02, help="control period, s")
    demo.add_argument("--duration", type=positive_float, default=3.0, help="reference move time, s")
    demo.add_argument("--horizon", type=positive_float, default=5.0, help="simulated time, s")
    demo.add_argument("--substeps", type=positive_int, default=4, help="RK4 sub-steps per period")
    demo.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    demo.add_argument(
        "--scenario",
        default="paper-5r",
        help="also certify this scenario's witness demonstration ('' to skip)",
    )
    demo.add_argument(
        "--out", default=None, metavar="DIR",
        help="write the witness certificate's figure, certificate.png, into DIR (default: none)",
    )  # fmt: skip
    demo.set_defaults(func=run)
    return demo
