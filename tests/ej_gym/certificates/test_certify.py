"""Certificates tried against sampled, boundary and adversarial initial states.

Every certificate produced here is checked by simulation: initial states inside the certified
ball (half on its boundary) are rolled out under the same ``v(t)`` in the exact mode and in plant
mode (RK4 on the nonlinear arm, fine steps, and DOP853 for a few), and every one must reach the
Goal by the arrival time without a collision. An adversarial search then tries to break the
certificate, and the same search widened reports how tight it is (printed, not asserted).
"""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.falsify import adversarial_search, psi_sphere, tightness
from ej_gym.certificates.rollout import certify_rollout, lever_matrix
from ej_gym.model.dynamics import joint_positions
from ej_gym.model.simulate import ExactClosedLoop, PlantClosedLoop, simulate_reference
from ej_gym.task.geometry import Circle
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.demos import witness_demo

CHECK_SAMPLES = 8  # sub-samples per period at which simulated rollouts are checked


@pytest.fixture(scope="module")
def witness(paper):
    x0, v = witness_demo(paper)
    return x0, v, certify_rollout(paper, x0, v, per_link=True)


def check_rollouts(scenario, q_traj, times, arrival):
    """(valid (B,), worst (B,)) for joint trajectories q_traj (M, B, N): valid = in Goal at the
    arrival time and no collision at any sample up to it; worst = min(clearance, goal margin)."""
    upto = times <= arrival + 1e-12
    clear = scenario.link_clearances(q_traj[upto]).min(axis=(0, 2))
    idx = int(np.argmin(np.abs(times - arrival)))
    margin = scenario.goal_margin(q_traj[idx])
    return (clear > 0) & (margin >= 0), np.minimum(clear, margin)


def exact_check(scenario, cert, xi0s):
    traj = ExactClosedLoop(cert.design, cert.dt, CHECK_SAMPLES).rollout(xi0s, cert.v)
    times = cert.dt * np.arange(traj.shape[0]) / CHECK_SAMPLES
    return check_rollouts(scenario, traj[..., : scenario.n_links], times, cert.arrival_time)


def plant_check(scenario, cert, xi0s, substeps=8):
    """Plant mode: RK4 on the nonlinear arm, ``CHECK_SAMPLES * substeps`` steps per period."""
    arm = scenario.dynamics
    loop = PlantClosedLoop(arm, cert.design, cert.dt / CHECK_SAMPLES, substeps=substeps)
    x = arm.state_from_xi(xi0s)
    qs = [x[:, : scenario.n_links]]
    for k in range(cert.v.shape[0]):
        for _ in range(CHECK_SAMPLES):
            res = loop.step(x, np.broadcast_to(cert.v[k], (x.shape[0], scenario.n_links)))
            assert np.all(res.ok)
            x = res.x
            qs.append(x[:, : scenario.n_links])
    times = cert.dt * np.arange(len(qs)) / CHECK_SAMPLES
    return check_rollouts(scenario, np.array(qs), times, cert.arrival_time)


# -- the bounds themselves --------------------------------------------------------------------


def test_lever_matrix_bounds_every_point_displacement():
    """(I3): |p(q + dq) - p(q)| <= sum_j R_jk |dq_j| for every point of link k."""
    rng = np.random.default_rng(0)
    lengths = np.array([0.4, 0.35, 0.3, 0.25, 0.2])
    R = lever_matrix(lengths)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 5)
        dq = rng.normal(0, 0.3, 5)
        a, b = joint_positions(q, lengths), joint_positions(q + dq, lengths)
        for s in np.linspace(0, 1, 5):
            pa = a[:-1] + s * (a[1:] - a[:-1])
            pb = b[:-1] + s * (b[1:] - b[:-1])
            assert np.all(np.linalg.norm(pb - pa, axis=1) <= R @ np.abs(dq) + 1e-12)
    np.testing.assert_allclose(R[4], [1.5, 1.1, 0.75, 0.45, 0.2])
    assert np.all(np.triu(R, 1) == 0)


def test_witness_certificate_fields(paper, witness):
    x0, v, cert = witness
    assert cert.valid and cert.delta > 0.01
    assert cert.delta <= min(cert.delta_goal, cert.delta_unsafe)
    assert cert.goal_time is not None and cert.goal_time <= cert.arrival_time <= paper.t_max
    assert cert.binding in ("goal", "unsafe")
    assert cert.binding_time <= cert.arrival_time
    assert cert.binding == "goal" or 0 <= cert.binding_link < paper.n_links
    assert cert.design_fingerprint == paper.design.fingerprint()
    ball = cert.ball()
    assert isinstance(ball, CertifiedBall) and ball.delta == cert.delta
    summary = cert.summary()
    for key in ("valid", "delta", "delta_goal", "delta_unsafe", "x0"):
        assert key in summary
    # finer sub-samples tighten (I5), never loosen it by much
    finer = certify_rollout(paper, x0, v, samples_per_period=32)
    assert finer.delta >= cert.delta * 0.999


# -- soundness: sampled and boundary initial states --------------------------------------------


@pytest.mark.parametrize("rest", [False, True], ids=["full-xi", "rest-slice"])
def test_sampled_states_in_the_ball_are_all_valid_exact_mode(paper, witness, rest):
    _, _, cert = witness
    rng = np.random.default_rng(1 if rest else 2)
    design = cert.design
    boundary = psi_sphere(design, rng, 500, cert.delta, rest=rest)
    inner = psi_sphere(design, rng, 500, cert.delta, rest=rest) * rng.uniform(0, 1, (500, 1))
    xi0s = cert.xi0 + np.concatenate([boundary, inner])
    assert np.all(design.psi(xi0s, cert.xi0) <= cert.delta * (1 + 1e-12))
    valid, worst = exact_check(paper, cert, xi0s)
    assert valid.all(), f"{(~valid).sum()} invalid, worst {worst.min():.3e}"


@pytest.mark.slow
def test_sampled_states_in_the_ball_are_all_valid_plant_mode(paper, witness):
    """200 states (half on the boundary) on the nonlinear arm, RK4 at 64 steps per period."""
    _, _, cert = witness
    rng = np.random.default_rng(3)
    boundary = psi_sphere(cert.design, rng, 100, cert.delta)
    inner = psi_sphere(cert.design, rng, 100, cert.delta) * rng.uniform(0, 1, (100, 1))
    valid, worst = plant_check(paper, cert, cert.xi0 + np.concatenate([boundary, inner]))
    assert valid.all(), f"{(~valid).sum()} invalid, worst {worst.min():.3e}"


@pytest.mark.slow
def test_boundary_states_with_the_dop853_reference(paper, witness):
    _, _, cert = witness
    rng = np.random.default_rng(4)
    arm = paper.dynamics
    n = paper.n_links
    for e in psi_sphere(cert.design, rng, 3, cert.delta):
        x0 = arm.state_from_xi(cert.xi0 + e)
        xs = simulate_reference(
            arm, cert.design, x0, cert.v, cert.dt, samples_per_period=4, rtol=1e-10, atol=1e-10
        )
        times = cert.dt * np.arange(xs.shape[0]) / 4
        valid, worst = check_rollouts(paper, xs[:, None, :n], times, cert.arrival_time)
        assert valid.all(), worst


def test_per_link_sets_are_sound(paper, witness):
    _, _, cert = witness
    assert cert.deltas is not None and np.all(cert.deltas > 0)
    rng = np.random.default_rng(5)
    design = cert.design
    n = paper.n_links
    # each link's block on its own budget's boundary, in random P_i directions
    e = np.zeros((600, 4 * n))
    for i in range(n):
        z = rng.normal(size=(600, 4))
        blk = np.linalg.solve(np.linalg.cholesky(design.P[i]).T, z.T).T
        blk *= (cert.deltas[i] * rng.uniform(0.5, 1.0, (600, 1))) / np.sqrt(
            np.einsum("bk,kl,bl->b", blk, design.P[i], blk)
        )[:, None]
        e[:, i::n] = blk
    assert np.all(design.psi_links(cert.xi0 + e, cert.xi0) <= cert.deltas * (1 + 1e-12))
    valid, worst = exact_check(paper, cert, cert.xi0 + e)
    assert valid.all(), worst.min()
    # the per-link box covers a larger rest-slice volume than the single ball here or similar
    ball_vol = np.prod(cert.delta / np.sqrt(design.P[:, 0, 0]))
    box_vol = np.prod(cert.deltas / np.sqrt(design.P[:, 0, 0]))
    print(f"\nrest-slice volume per-link / single-ball (up to constants): {box_vol / ball_vol:.2f}")


# -- adversarial search and tightness ----------------------------------------------------------


def test_adversarial_search_finds_no_violation(paper, witness):
    _, _, cert = witness
    worst, _ = adversarial_search(paper, cert, cert.delta, np.random.default_rng(6))
    assert worst > 0.0, f"violation at psi = delta: {worst}"
    # and the search is not toothless: far outside the ball it does find failures
    assert adversarial_search(paper, cert, 10 * cert.delta, np.random.default_rng(6))[0] <= 0.0


@pytest.mark.slow
def test_tightness_report(paper, witness):
    """Reported, not asserted: the smallest radius at which the search finds a failure is an
    upper bound on the true delta; certified delta over it says how little the bound wastes."""
    _, _, cert = witness
    upper = tightness(paper, cert, np.random.default_rng(7))
    if upper is None:
        print(f"\npaper-5r witness: no failure found above delta = {cert.delta:.4f}")
    else:
        print(
            f"\npaper-5r witness: certified delta {cert.delta:.4f}, failure found at "
            f"{upper:.4f}: ratio {cert.delta / upper:.2f}"
        )
        assert upper >= cert.delta


# -- invalid rollouts and continuous time -----------------------------------------------------


def test_colliding_rollout_is_invalid(paper):
    x0 = paper.rest_state(paper.init.center)
    v = np.tile(paper.action_scale * np.ones(5), (paper.max_steps, 1))
    cert = certify_rollout(paper, x0, v)
    assert not cert.valid and cert.delta == 0.0 and cert.arrival_time is None
    with pytest.raises(ValueError, match="not valid"):
        cert.ball()


def test_rollout_that_never_reaches_the_goal_is_invalid(paper):
    q0 = paper.init.center
    x0 = paper.rest_state(q0)
    hold = np.tile(-paper.design.K[:, 0] * q0, (paper.max_steps, 1))  # stay at rest
    cert = certify_rollout(paper, x0, hold)
    assert not cert.valid and cert.goal_time is None


def test_collision_between_samples_is_caught():
    """A tiny obstacle where the nominal's end-effector passes in the middle of its fastest
    period, invisible at the period boundaries (thin links, one sample per period): only the
    continuous-time bound (I5) can see it, and it must. Without the obstacle the same coarse
    certificate is valid, so the test is not vacuous."""
    thin = load_scenario("paper-5r").replace(link_half_widths=np.full(5, 1e-3))
    n = thin.n_links
    x0, v = witness_demo(thin)
    assert certify_rollout(thin, x0, v, samples_per_period=1).valid
    mid = ExactClosedLoop(thin.design, thin.control_period, 2).rollout(thin.dynamics.xi(x0), v)
    coarse = mid[::2, :n]
    ee = thin.end_effector(coarse)
    k = int(np.argmax(np.linalg.norm(np.diff(ee, axis=0), axis=1)))  # fastest period
    tip = thin.end_effector(mid[2 * k + 1, :n])
    probe = thin.replace(obstacles=(*thin.obstacles, Circle(np.asarray(tip), 1e-4)))
    assert not probe.in_collision(coarse).any()  # not visible at the period boundaries
    assert probe.in_collision(mid[2 * k + 1, :n])
    assert not certify_rollout(probe, x0, v, samples_per_period=1).valid


def test_certificate_input_errors(paper, witness):
    x0, v, _ = witness
    with pytest.raises(ValueError, match="x0 must be"):
        certify_rollout(paper, x0[:-1], v)
    with pytest.raises(ValueError, match="v must be"):
        certify_rollout(paper, x0, np.full_like(v, np.nan))
    with pytest.raises(ValueError, match="design has 2 links"):
        certify_rollout(paper, x0, v, design=load_scenario("planar-2r").design)
    with pytest.raises(ValueError, match="trajectory disagrees"):
        certify_rollout(paper, x0, v, trajectory=np.zeros((v.shape[0] + 1, 20)))
    with pytest.raises(ValueError, match="samples_per_period"):
        certify_rollout(paper, x0, v, samples_per_period=0)
    with pytest.raises(ValueError, match=r"RadiusBall\.delta"):
        CertifiedBall.from_radii(x0, x0, -1.0, None, v, 0.02)


def test_tube_renders_in_the_env(paper, witness):
    from ej_gym.envs import ElasticArmEnv

    _, _, cert = witness
    poses, radii = cert.tube(paper, stride=40)
    assert poses.shape[1:] == (6, 2) and radii.shape == poses.shape[:2]
    assert np.all(radii[:, 0] == 0) and np.all(np.diff(radii[:, -1]) <= 0)  # shrinks (alpha > 0)
    env = ElasticArmEnv(render_mode="rgb_array", render_size=96)
    env.reset(seed=0)
    plain = env.render()
    env.render_tube = (poses, radii * 5)
    assert not np.array_equal(env.render(), plain)


def test_solver_chatter_never_reaches_the_user(paper, witness, monkeypatch):
    """cvxpy's "Solution may be inaccurate" warning from the per-link radii's solve is silenced
    (the solver's point is verified and shrunk to exact feasibility afterwards), and the radii
    are still found."""
    import warnings

    import cvxpy as cp

    solve = cp.Problem.solve
    calls = []

    def chatty(self, *args, **kwargs):
        calls.append(1)
        warnings.warn(
            "Solution may be inaccurate. Try another solver, adjusting the solver settings, or "
            "solve with verbose=True for more information.",
            UserWarning,
            stacklevel=2,
        )
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", chatty)
    x0, v, _ = witness
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cert = certify_rollout(paper, x0, v, per_link=True)
    assert calls and cert.valid and cert.deltas is not None and np.all(cert.deltas > 0)


def test_box_only_certificate_has_no_ball_to_draw_or_search(paper, witness):
    """A certificate valid by its box alone (``delta = 0``, as ``certify_rollout`` builds it when
    only the box is proven) has no ball arrival time: what needs one says so by name."""
    import dataclasses

    from ej_gym.plotting.animation import rollout_frames
    from ej_gym.plotting.rollout_figures import certificate_figure

    _, _, cert = witness
    assert cert.valid and cert.box is not None and cert.arrival_time is not None
    box_only = dataclasses.replace(
        cert, delta=0.0, arrival_time=None, binding=None, binding_time=None, binding_link=-1,
        deltas=None,
    )  # fmt: skip
    assert box_only.valid
    with pytest.raises(ValueError, match=r"Certificate\.tube: arrival_time is None"):
        box_only.tube(paper)
    with pytest.raises(ValueError, match="adversarial_search: arrival_time is None"):
        adversarial_search(paper, box_only, 1e-3, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rollout_frames: arrival_time is None"):
        rollout_frames(paper, box_only, n_frames=2, size=32)
    with pytest.raises(ValueError, match="certificate_figure: binding_time and arrival_time"):
        certificate_figure(paper, box_only)
