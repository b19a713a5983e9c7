"""Benchmarks of ej-gym's hot paths, printed as tables (medians of repeated timings).

Run: ``python scripts/bench.py`` (``--quick`` for fewer repeats, ``--test`` for a seconds-long
smoke run used by the test suite). Every comparison is made in the same run, as a ratio: the
dynamics against pinocchio's CRBA + RNEA (about 0.6 + 0.9 us for 5 links on the development
machine).

Goals: one plant-mode RK4 step for N = 5 within 3x of pinocchio's crba + rnea time; batched exact
closed-loop steps at >= 5 million arm-steps per second for N = 5; the single env (N = 5, random
actions) at least 2x MuJoCo's Reacher-v5 in exact mode and 0.5x in plant mode (default sub-steps);
the vector env >= 1 million env-steps/s at B = 1024 with torque tracking, resets included.
CartPole-v1 and Reacher-v5 (needs ``pip install mujoco``) run in the same process. Goal: PPO rollout
collection on ``planners.SB3VecEnv(64)`` >= 0.8 of the zero-cost bound (the same collection on a
``VecEnv`` of the same spaces whose step costs nothing, so only SB3's own per-step work is left),
measured in the same run, next to SB3's ``DummyVecEnv`` of 64 single envs.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from ej_gym.model.dynamics import ElasticArm
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import arm_preset, uniform_arm
from ej_gym.model.simulate import ExactClosedLoop, PlantClosedLoop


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


def env_steps_per_second(env, steps: int, seed: int = 0) -> float:
    """Single-env steps/s with random actions (resets on episode end counted in the time)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    for a in actions[:50]:  # warm-up (compilation)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_steps_per_second(num_envs: int, steps: int, **kwargs) -> float:
    """Env-steps/s of the native vector env (``vector_entry_point``) under uniformly random
    actions; its autoresets (the step after an episode ends) are in the time."""
    import gymnasium as gym

    venv = gym.make_vec(
        "ej_gym/ElasticArm-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, *venv.action_space.shape)).astype(np.float32)
    for a in actions[:5]:
        venv.step(a)
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    rate = steps * num_envs / (time.perf_counter() - t0)
    venv.close()
    return rate


def ppo_rollout_steps_per_second(venv, n_steps: int, repeat: int) -> float:
    """Env-steps/s of PPO's rollout collection (``collect_rollouts``: policy forward pass, env
    step, buffer) on an SB3 ``VecEnv``; best of ``repeat`` rollouts of ``n_steps`` per env."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=64, seed=0, device="cpu")
    _, callback = model._setup_learn(n_steps * venv.num_envs * (repeat + 1), callback=None)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=2)  # warm-up
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_steps)
        best = max(best, n_steps * venv.num_envs / (time.perf_counter() - t0))
    venv.close()
    return best


def zero_cost_vec_env(num_envs: int):
    """An SB3 ``VecEnv`` with the spaces of ``SB3VecEnv(num_envs)`` whose step costs nothing:
    the same observation, zero rewards, no episode ends, the same empty infos every step. PPO's
    rollout collection on it is bounded by SB3's own per-step work (policy, buffer, wrappers
    and callbacks), the bound no env can beat."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    from planners.sb3_vec_env import SB3VecEnv

    probe = SB3VecEnv(1)
    obs_space, act_space = probe.observation_space, probe.action_space

    class ZeroCostVecEnv(VecEnv):
        def __init__(self) -> None:
            super().__init__(num_envs, obs_space, act_space)
            self._obs = np.zeros((num_envs, *obs_space.shape), dtype=np.float32)
            self._rewards = np.zeros(num_envs, dtype=np.float32)
            self._dones = np.zeros(num_envs, dtype=bool)
            self._infos: list[dict] = [{} for _ in range(num_envs)]

        def reset(self):
            return self._obs

        def step_async(self, actions) -> None:
            pass

        def step_wait(self):
            return self._obs, self._rewards, self._dones, self._infos

        def close(self) -> None:
            pass

        def get_attr(self, attr_name, indices=None):
            return [None for _ in range(num_envs)]

        def set_attr(self, attr_name, value, indices=None) -> None:
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None for _ in range(num_envs)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in range(num_envs)]

    return ZeroCostVecEnv()


def rollout_table(num_envs: int, n_steps: int, repeat: int) -> None:
    """PPO rollout collection on ``SB3VecEnv(num_envs)`` against SB3's ``DummyVecEnv`` of
    ``num_envs`` single envs (each in a ``Monitor``, as ``make_vec_env`` builds it) and against
    the zero-cost bound (:func:`zero_cost_vec_env`, in a ``VecMonitor`` as ``SB3VecEnv`` is), in
    the same run."""
    try:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecMonitor

        from planners.sb3_vec_env import SB3VecEnv
    except ImportError as exc:
        print(f"\n(PPO rollout collection skipped: {exc}; pip install -e '.[rl]')")
        return
    rates = {
        f"SB3VecEnv({num_envs})": ppo_rollout_steps_per_second(
            VecMonitor(SB3VecEnv(num_envs)), n_steps, repeat
        ),
        f"DummyVecEnv({num_envs})": ppo_rollout_steps_per_second(
            make_vec_env("ej_gym/ElasticArm-v0", n_envs=num_envs, seed=0), n_steps, repeat
        ),
        "zero-cost bound": ppo_rollout_steps_per_second(
            VecMonitor(zero_cost_vec_env(num_envs)), n_steps, repeat
        ),
    }
    print(f"\nPPO rollout collection, paper-5r, MlpPolicy (64, 64), torch 1 thread, "
          f"{n_steps} steps per env")  # fmt: skip
    header = f"{'training env':<18} {'env-steps/s':>12} {'/ DummyVecEnv':>14} {'/ bound':>8}"
    print(header)
    print("-" * len(header))
    ref = rates[f"DummyVecEnv({num_envs})"]
    bound = rates["zero-cost bound"]
    for name, rate in rates.items():
        print(f"{name:<18} {rate:12.3g} {rate / ref:14.2f} {rate / bound:8.2f}")
    ours = rates[f"SB3VecEnv({num_envs})"]
    print(f"goal: PPO rollout collection on SB3VecEnv({num_envs}) >= 0.8 of the zero-cost bound: "
          f"{ours / bound:.2f} (bound / DummyVecEnv {bound / ref:.2f}x, SB3VecEnv / "
          f"DummyVecEnv {ours / ref:.2f}x)")  # fmt: skip


def env_table(steps: int, vec_steps: int, batches: list[int]) -> None:
    import gymnasium as gym

    import ej_gym  # noqa: F401  (registers the env)

    rates: dict[str, float | None] = {}
    rates["CartPole-v1"] = env_steps_per_second(gym.make("CartPole-v1"), steps)
    try:
        rates["Reacher-v5"] = env_steps_per_second(gym.make("Reacher-v5"), steps)
    except Exception as exc:  # MuJoCo missing: report, do not fail the benchmark
        print(f"(Reacher-v5 unavailable: {type(exc).__name__}: {exc}; pip install mujoco)")
        rates["Reacher-v5"] = None
    rates["ElasticArm-v0 exact"] = env_steps_per_second(gym.make("ej_gym/ElasticArm-v0"), steps)
    rates["ElasticArm-v0 plant"] = env_steps_per_second(
        gym.make("ej_gym/ElasticArm-v0", simulation="plant"), steps
    )
    reacher = rates["Reacher-v5"]
    print("\nSingle environment, paper-5r (N = 5), random actions")
    header = f"{'env':<24} {'steps/s':>10} {'/ Reacher-v5':>13} {'/ CartPole-v1':>14}"
    print(header)
    print("-" * len(header))
    for name, rate in rates.items():
        if rate is None:
            print(f"{name:<24} {'n/a':>10}")
            continue
        r_reacher = f"{rate / reacher:13.2f}" if reacher else f"{'n/a':>13}"
        print(f"{name:<24} {rate:10.3g} {r_reacher} {rate / rates['CartPole-v1']:14.3f}")
    import numba

    threads = numba.get_num_threads()
    print(f"\nVector environment (vector_entry_point), paper-5r, random actions, resets "
          f"included, {threads} numba thread(s)")  # fmt: skip
    header = f"{'B':>6} {'track_torque':>13} {'env-steps/s':>12} {'/ single exact':>15}"
    print(header)
    print("-" * len(header))
    vec: dict[tuple[int, bool], float] = {}
    for b in batches:
        for track in (True, False):
            rate = vector_steps_per_second(b, max(5, vec_steps // b), track_torque=track)
            vec[b, track] = rate
            ratio = rate / rates["ElasticArm-v0 exact"]
            print(f"{b:>6} {track!s:>13} {rate:12.3g} {ratio:15.1f}")
    big = max(batches)
    print(f"goal: vector env >= 1e6 env-steps/s at B = {big} with torque tracking: "
          f"{vec[big, True]:.3g}")  # fmt: skip
    if reacher:
        print(
            f"\ngoal: single env exact >= 2x Reacher-v5: "
            f"{rates['ElasticArm-v0 exact'] / reacher:.2f}x; "
            f"plant >= 0.5x: {rates['ElasticArm-v0 plant'] / reacher:.2f}x"
        )


def certification_table(presets: list[str], repeat: int) -> None:
    """Milliseconds to certify one full-horizon rollout (the witness demonstration): the single
    ball alone, with per-link radii, and with the Init-slice box (the default), and to add its
    ball to a box coverage of Init."""
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.coverage import make_coverage
    from ej_gym.demonstrators.waypoints import witness_demonstration
    from ej_gym.task.scenario import load_scenario

    print("\nCertification of one rollout (witness demonstration, full horizon)")
    header = (
        f"{'scenario':<12} {'N':>3} {'steps':>6} {'ball ms':>8} {'per-link ms':>12} "
        f"{'box ms':>8} {'coverage add ms':>16} {'delta':>8}"
    )
    print(header)
    print("-" * len(header))
    for name in presets:
        sc = load_scenario(name)
        x0, v = witness_demonstration(sc)
        cert = certify_rollout(sc, x0, v)
        t_ball = median_time(
            lambda sc=sc, x0=x0, v=v: certify_rollout(sc, x0, v, box=False), repeat, 1
        )
        t_link = median_time(
            lambda sc=sc, x0=x0, v=v: certify_rollout(sc, x0, v, box=False, per_link=True),
            repeat,
            1,
        )
        t_box = median_time(lambda sc=sc, x0=x0, v=v: certify_rollout(sc, x0, v), repeat, 1)
        t_cov = float("nan")
        if cert.valid:
            ball = cert.ball()

            def add(sc=sc, ball=ball):
                cov = make_coverage("boxes", sc)
                cov.add(ball)
                return cov.certified_fraction()

            t_cov = median_time(add, repeat, 1)
        print(
            f"{name:<12} {sc.n_links:>3} {v.shape[0]:>6} {t_ball * 1e3:8.2f} {t_link * 1e3:12.2f} "
            f"{t_box * 1e3:8.2f} {t_cov * 1e3:16.2f} {cert.delta:8.4f}"
        )
    print("goal: certifying a 5-link rollout with its box under 10 ms")


def coverage_table(cases: list[tuple[str, int]], repeat: int) -> None:
    """Milliseconds to add one ball to a coverage of Init: the exact box coverage (the default)
    holding many uncovered boxes, against the dyadic partition's add (8 balls already in, the
    anchor of the same run)."""
    from ej_gym.coverage import box_add_benchmark, coverage_add_benchmark
    from ej_gym.task.scenario import load_scenario

    print("\nCoverage: one add (synthetic balls)")
    header = (
        f"{'scenario':<12} {'N':>3} {'uncovered boxes':>16} {'boxes add ms':>13} "
        f"{'dyadic add ms':>14} {'ratio':>7}"
    )
    print(header)
    print("-" * len(header))
    for name, n_boxes in cases:
        sc = load_scenario(name)
        setup, ball = box_add_benchmark(sc, n_boxes=n_boxes)
        copies = [setup() for _ in range(repeat + 1)]
        m = copies[0].n_uncovered
        t_box = median_time(lambda: copies.pop().add(ball), repeat, 1)
        dsetup, dball = coverage_add_benchmark(sc, method="dyadic")
        dcopies = [dsetup() for _ in range(repeat + 1)]
        t_dy = median_time(lambda: dcopies.pop().add(dball), repeat, 1)
        print(
            f"{name:<12} {sc.n_links:>3} {m:>16} {t_box * 1e3:13.2f} {t_dy * 1e3:14.2f} "
            f"{t_box / t_dy:7.2f}"
        )
    print("goal: one box coverage add at 10 links with 10^5 uncovered boxes in a few ms")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--test", action="store_true", help="smoke run (seconds), for CI")
    parser.add_argument(
        "--only", choices=["all", "env"], default="all",
        help="env: only the environment tables (single, vector, PPO rollout collection)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.test:
        ns, batch, repeat, number = [2], 64, 2, 20
        env_steps, vec_steps, batches = 200, 2000, [64]
        rollout = (8, 16, 1)
    elif args.quick:
        ns, batch, repeat, number = [2, 5, 10, 20], 1024, 5, 200
        env_steps, vec_steps, batches = 5000, 300_000, [64, 256, 1024]
        rollout = (64, 64, 2)
    else:
        ns, batch, repeat, number = [2, 5, 10, 20], 1024, 15, 1000
        env_steps, vec_steps, batches = 20000, 1_000_000, [64, 256, 1024]
        rollout = (64, 128, 3)
    if args.only != "env":
        print_dynamics(dynamics_table(ns, batch, repeat, number), batch)
    env_table(env_steps, vec_steps, batches)
    rollout_table(*rollout)
    if args.only == "env":
        return
    certification_table(
        ["planar-2r"] if args.test else ["paper-5r", "planar-10r", "planar-20r"], repeat
    )
    coverage_table([("planar-2r", 500)] if args.test else [("planar-10r", 100_000)], repeat)


if __name__ == "__main__":
    main()
