"""Benchmarks of ej-gym's hot paths, printed as tables (medians of repeated timings).

Run: ``python scripts/bench.py`` (``--quick`` for fewer repeats, ``--test`` for a seconds-long
smoke run used by the test suite). Every comparison is made in the same run, as a ratio: the
dynamics against pinocchio's CRBA + RNEA (DESIGN.md section 10 anchors: 0.6 + 0.9 us for 5 links).

Goals (issue 2): one plant-mode RK4 step for N = 5 within 3x of pinocchio's crba + rnea time;
batched exact closed-loop steps at >= 5 million arm-steps per second for N = 5.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from ej_gym.dynamics import ElasticArm
from ej_gym.linear import LinearDesign
from ej_gym.params import arm_preset, uniform_arm
from ej_gym.simulate import ExactClosedLoop, PlantClosedLoop


def median_time(fn: Callable[[], object], repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls, in seconds."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


def arm_for(n: int) -> ElasticArm:
    return ElasticArm(arm_preset("paper-5r") if n == 5 else uniform_arm(n))


def pinocchio_time(n: int, repeat: int, number: int) -> float | None:
    """Seconds per crba + rnea call pair through pinocchio's Python bindings (None if absent)."""
    try:
        import pinocchio
    except ImportError:
        return None
    params = arm_for(n).params
    model = pinocchio.Model()
    parent = 0
    for k in range(n):
        placement = pinocchio.SE3(
            np.eye(3), np.array([params.link_lengths[k - 1] if k else 0, 0, 0])
        )
        jid = model.addJoint(parent, pinocchio.JointModelRZ(), placement, f"j{k}")
        inertia = pinocchio.Inertia(
            params.link_masses[k],
            np.array([params.link_coms[k], 0, 0]),
            np.diag([1e-3, 1e-3, params.link_inertias[k]]),
        )
        model.appendBodyToJoint(jid, inertia, pinocchio.SE3.Identity())
        parent = jid
    data = model.createData()
    rng = np.random.default_rng(0)
    q, v = rng.normal(size=n), rng.normal(size=n)
    a = np.zeros(n)

    def both():
        pinocchio.crba(model, data, q)
        pinocchio.rnea(model, data, q, v, a)

    return median_time(both, repeat, number)


def dynamics_table(ns: list[int], batch: int, repeat: int, number: int) -> list[tuple]:
    rows = []
    for n in ns:
        arm = arm_for(n)
        design = LinearDesign.lqr(n, alpha=0.5)
        rng = np.random.default_rng(n)
        xi = rng.normal(0, 0.5, 4 * n)
        x = arm.state_from_xi(xi)
        xb = arm.state_from_xi(rng.normal(0, 0.5, (batch, 4 * n)))
        q, dq, w = x[:n], x[2 * n : 3 * n], rng.normal(size=n)
        qb, dqb, wb = (
            xb[:, :n],
            np.ascontiguousarray(xb[:, 2 * n : 3 * n]),
            rng.normal(size=(batch, n)),
        )
        qb = np.ascontiguousarray(qb)
        exact = ExactClosedLoop(design, 0.02)
        plant = PlantClosedLoop(arm, design, 0.02, substeps=1)
        xib = arm.xi(xb)
        pin = pinocchio_time(n, repeat, number)
        cases = [
            ("mass_matrix", lambda: arm.mass_matrix(q), lambda: arm.mass_matrix(qb)),
            ("bias_forces", lambda: arm.bias_forces(q, dq), lambda: arm.bias_forces(qb, dqb)),
            (
                "linearizing_torque",
                lambda: arm.linearizing_torque(x, w),
                lambda: arm.linearizing_torque(xb, wb),
            ),
            ("exact step", lambda: exact.step(xi, w), lambda: exact.step(xib, wb)),
            ("plant RK4 step", lambda: plant.step(x, w), lambda: plant.step(xb, wb)),
        ]
        for name, single, batched in cases:
            t1 = median_time(single, repeat, number)
            tb = median_time(batched, repeat, max(1, number // 100)) / batch
            ratio = t1 / pin if pin else float("nan")
            rows.append((name, n, t1 * 1e6, tb * 1e6, 1.0 / tb, pin * 1e6 if pin else None, ratio))
    return rows


def print_dynamics(rows: list[tuple], batch: int) -> None:
    print(f"\nDynamics and simulation (single call, and batched B = {batch}, per arm)")
    header = (
        f"{'quantity':<20} {'N':>3} {'single us':>10} {'batch us/arm':>13} "
        f"{'arm-steps/s':>12} {'pin crba+rnea us':>17} {'single/pin':>11}"
    )
    print(header)
    print("-" * len(header))
    for name, n, t1, tb, rate, pin, ratio in rows:
        pin_s = f"{pin:17.2f}" if pin is not None else f"{'n/a':>17}"
        print(f"{name:<20} {n:>3} {t1:10.2f} {tb:13.4f} {rate:12.3g} {pin_s} {ratio:11.2f}")
    for name, n, _t1, tb, rate, pin, ratio in rows:
        if n == 5 and name == "plant RK4 step":
            print(
                f"\ngoal: plant RK4 step N=5 within 3x pinocchio crba+rnea: single call "
                f"{ratio:.2f}x, batched per arm {tb / pin if pin else float('nan'):.2f}x"
            )
        if n == 5 and name == "exact step":
            print(f"goal: batched exact steps N=5 >= 5e6 arm-steps/s: {rate:.3g}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--test", action="store_true", help="smoke run (seconds), for CI")
    args = parser.parse_args(argv)
    if args.test:
        ns, batch, repeat, number = [2], 64, 2, 20
    elif args.quick:
        ns, batch, repeat, number = [2, 5, 10, 20], 1024, 5, 200
    else:
        ns, batch, repeat, number = [2, 5, 10, 20], 1024, 15, 1000
    print_dynamics(dynamics_table(ns, batch, repeat, number), batch)


if __name__ == "__main__":
    main()
