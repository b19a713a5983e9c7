"""The env's compiled kernels against the references they must reproduce bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.envs import task_kernels as tk
from ej_gym.envs.core import ArmTask
from ej_gym.task.geometry import config_link_distances
from ej_gym.task.scenario import load_scenario


@pytest.mark.parametrize("name", ["planar-2r", "paper-5r", "planar-20r"])
def test_link_distance_equals_geometry_bit_for_bit(name):
    """One square root per obstacle, the nearest bound first, gives exactly
    ``config_link_distances``: random configurations, many of them colliding."""
    sc = load_scenario(name)
    world = sc.world
    table = np.ascontiguousarray(world.table, dtype=np.float64)
    verts = np.ascontiguousarray(world.vertices, dtype=np.float64)
    n = sc.n_links
    rng = np.random.default_rng(0)
    ref = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    lower = np.empty(table.shape[0])
    collisions = 0
    centre = 0.5 * (sc.init.q_low + sc.init.q_high)
    for k in range(400):
        # coiled anywhere, or stretched out near Init (where the obstacles are)
        q = rng.uniform(-np.pi, np.pi, n) if k % 2 else centre + rng.normal(0.0, 0.4, n)
        joints = np.ascontiguousarray(sc.joint_positions(q), dtype=np.float64)
        config_link_distances(joints, table, verts, ref, idx)
        got = np.array([
            tk.link_distance(joints[k, 0], joints[k, 1], joints[k + 1, 0], joints[k + 1, 1],
                             table, verts, lower)
            for k in range(n)
        ])  # fmt: skip
        np.testing.assert_array_equal(got, ref)
        collisions += int(np.any(ref <= sc.link_half_widths))
    assert 0 < collisions < 400


def test_exact_kernel_torque_cache_equals_fresh_evaluation():
    """The start-of-period torque from the terms cached at the previous period's end equals the
    torque evaluated afresh (an arm whose cache is invalid, as after a reset)."""
    sc = load_scenario("paper-5r")
    cached, fresh = ArmTask(sc, 4), ArmTask(sc, 4)
    rng = np.random.default_rng(1)
    q = np.array([cached.sample_initial(rng)[0] for _ in range(4)])
    x0 = sc.initial_state(q, None)
    cached.reset_rows(np.arange(4), x0)
    fresh.reset_rows(np.arange(4), x0)
    for k in range(30):
        act = rng.uniform(-1.0, 1.0, (4, 5)) * (1.0 if k % 3 else 0.05)
        fresh._torque_valid[:] = False
        pa = cached.step(act)["peak_torque"]
        pb = fresh.step(act)["peak_torque"]
        np.testing.assert_allclose(pa, pb, rtol=1e-13)
        assert np.all(np.isfinite(pa)) and np.all(pa > 0)
        np.testing.assert_array_equal(cached.xi, fresh.xi)
    assert cached._torque_valid.all()


@pytest.mark.parametrize("simulation", ["exact", "plant"])
def test_parallel_kernel_equals_serial(simulation, monkeypatch):
    """The chunked kernel on numba's threads makes the serial kernel's transitions exactly."""
    import numba

    from ej_gym.envs import core

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread only")
    sc = load_scenario("paper-5r")
    rng = np.random.default_rng(2)
    b = 40
    q = np.array([ArmTask(sc).sample_initial(rng)[0] for _ in range(b)])
    x0 = sc.initial_state(q, None)
    actions = rng.uniform(-1, 1, (20, b, 5))
    results = []
    previous = numba.get_num_threads()
    try:
        for threshold, threads in ((10**9, 1), (1, 2)):
            monkeypatch.setattr(core, "PARALLEL_MIN_ARMS", threshold)
            numba.set_num_threads(threads)
            task = ArmTask(sc, b, simulation=simulation)
            assert (task._kernel(1, 2)[0] == 2) == (threads == 2)
            task.reset_rows(np.arange(b), x0)
            out = [task.step(a) for a in actions]
            results.append((out, task.xi.copy(), task.obs.copy()))
    finally:
        numba.set_num_threads(previous)
    (serial, xi_s, obs_s), (parallel, xi_p, obs_p) = results
    np.testing.assert_array_equal(xi_s, xi_p)
    np.testing.assert_array_equal(obs_s, obs_p)
    for a, c in zip(serial, parallel, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], c[key], err_msg=key)


@pytest.mark.parametrize("name", ["planar-2r", "paper-5r", "planar-20r"])
def test_torque_terms_give_the_linearizing_torque(name):
    """``u = J Ke^-1 (M w + c0) + c1`` from the one-pass terms equals the arm's linearizing
    torque at ``state_from_xi(xi)`` (an independent evaluation through theta and theta'), and
    ``torque_peak`` is its largest magnitude."""
    from ej_gym.model.arm_kernels import unpack_model

    sc = load_scenario(name)
    arm = sc.dynamics
    n = sc.n_links
    constants = unpack_model(arm.model)
    ke, jr = constants[4], constants[7]
    rng = np.random.default_rng(3)
    m = np.empty((1, n, n))
    c0 = np.empty((1, n))
    c1 = np.empty((1, n))
    scratch = np.empty((13, n))
    for _ in range(50):
        xi = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.normal(0.0, 2.0, 3 * n)])
        w = rng.normal(0.0, 50.0, n)
        tk.torque_terms(constants, n, xi, 0, (m, c0, c1), scratch)
        u = jr / ke * (arm.mass_matrix(xi[:n]) @ w + c0[0]) + c1[0]
        ref = arm.linearizing_torque(arm.state_from_xi(xi), w)
        np.testing.assert_allclose(u, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        peak = tk.torque_peak(m, c0, c1, 0, jr, ke, w, n, scratch)
        assert peak == pytest.approx(np.abs(ref).max(), rel=1e-9)


@pytest.mark.parametrize("substeps", [1, 2, 3])
def test_step_min_clearance_and_collision_equal_geometry_at_every_sub_sample(substeps):
    """``min_clearance`` and ``collision`` of a step are the minimum over the period's
    sub-samples of ``config_link_distances`` minus the half-widths (the kernel prunes links inside
    the period; the reference evaluates every link), and the observation's clearances are the
    period end's. Equal to a few ulps, not bit for bit: the batched kernel's rows may run in
    vector lanes or in the scalar remainder depending on how the rows are split among threads,
    and the two contract multiply-adds differently."""
    sc = load_scenario("paper-5r")
    n = sc.n_links
    b = 64
    task = ArmTask(sc, b, collision_substeps=substeps)
    rng = np.random.default_rng(4)
    q = np.array([task.sample_initial(rng)[0] for _ in range(b)])
    task.reset_rows(np.arange(b), sc.initial_state(q, None))
    world = sc.world
    table = np.ascontiguousarray(world.table, dtype=np.float64)
    verts = np.ascontiguousarray(world.vertices, dtype=np.float64)
    taus = sc.control_period * np.arange(1, substeps + 1) / substeps
    phi, gamma = sc.design.discretize(taus)
    dist = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    collisions = 0
    for _ in range(15):
        act = rng.uniform(-1.0, 1.0, (b, n))
        xi0 = task.xi.copy()
        out = task.step(act)
        v = out["v"]
        for i in range(b):
            blocks = xi0[i].reshape(4, n)  # rows q, dq, ddq, dddq
            clears = []
            for s in range(substeps):
                xs = np.empty((4, n))  # the exact step, summed in the kernel's order
                for j in range(n):
                    for k in range(4):
                        acc = gamma[s, j, k] * v[i, j]
                        for m in range(4):
                            acc += phi[s, j, k, m] * blocks[m, j]
                        xs[k, j] = acc
                joints = np.ascontiguousarray(sc.joint_positions(xs[0]), dtype=np.float64)
                config_link_distances(joints, table, verts, dist, idx)
                clears.append(dist - sc.link_half_widths)
            np.testing.assert_array_equal(task.xi[i], xs.reshape(-1))
            np.testing.assert_array_max_ulp(
                out["min_clearance"][i], min(c.min() for c in clears), 8
            )
            if min(abs(c).min() for c in clears) > 1e-12:
                assert out["collision"][i] == any((c <= 0).any() for c in clears)
            np.testing.assert_array_max_ulp(task.clear[i], clears[-1], 8)
            collisions += int(out["collision"][i])
    assert collisions > 0
