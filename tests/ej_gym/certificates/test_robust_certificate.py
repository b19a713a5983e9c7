"""Robust box certificates against simulation: states sampled in the certified box (its corners
and faces included), replayed under the same signal on plants drawn from the uncertainty box
(corners and interior) and checked at sub-samples finer than the certificate's: clear of every
obstacle until the arrival time, in the Goal at it, and the commanded torque within the limits;
the same checks at half the limits and at a much larger error find failures (they have teeth).
Beside the bounds of docs/theory.md#robust-tube."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.certificates.sets import RobustInitBox
from ej_gym.model.simulate import PlantClosedLoop, closed_loop
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.task.scenario import DesignSpec, load_scenario
from tests.ej_gym.demos import witness_demo

FINE = 12  # sub-samples per period of the checks (the certificate uses 8)


def box_starts(cert, n_random, rng):
    """Init points of the box: every corner, the face centres, and uniform interior draws."""
    box = cert.box
    d = box.shape[0]
    c = cert.xi0[:d]
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * d)).reshape(d, -1).T
    faces = np.concatenate([np.eye(d), -np.eye(d)])
    inner = rng.uniform(-1.0, 1.0, (n_random, d))
    return c + 0.9999 * box * np.concatenate([corners, faces, inner])


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper-5r")


@pytest.fixture(scope="module")
def limited(paper):
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v, torque_limits=np.full(5, 25.0))
    assert cert.valid and cert.assumptions["torque_limits"] == [25.0] * 5
    return cert


def _exact_outcomes(scenario, cert, starts, limits):
    """Replay in the exact closed loop at FINE sub-samples up to the arrival time: (collided,
    in the Goal at arrival, peak commanded torque per link), one row per start."""
    n = scenario.n_links
    design = scenario.design
    steps = round(cert.box_arrival_time / scenario.control_period)
    xi0 = np.zeros((starts.shape[0], 4 * n))
    xi0[:, :n] = starts
    xi = closed_loop(design, scenario.control_period, FINE).rollout(xi0, cert.v[:steps])
    flat = xi.reshape(-1, 4 * n)
    per = np.minimum(np.arange(xi.shape[0]) // FINE, steps - 1)
    v = np.broadcast_to(cert.v[per][:, None, :], (xi.shape[0], starts.shape[0], n)).reshape(-1, n)
    w = design.feedback(flat, v)
    u = scenario.dynamics.linearizing_torque(scenario.dynamics.state_from_xi(flat), w)
    peak = np.abs(u).reshape(xi.shape[0], starts.shape[0], n).max(axis=0)
    q = xi[..., :n]
    collided = scenario.in_collision(q.reshape(-1, n)).reshape(q.shape[:2]).any(axis=0)
    arrived = scenario.in_goal(q[-1])
    return collided, arrived, peak


def test_torque_limited_box_holds_in_continuous_time(paper, limited):
    starts = box_starts(limited, 960, np.random.default_rng(0))
    assert starts.shape[0] >= 1000
    collided, arrived, peak = _exact_outcomes(paper, limited, starts, 25.0)
    assert not collided.any() and arrived.all()
    assert np.all(peak < 25.0)
    assert np.all(peak <= limited.torque_bound[None] * (1 + 1e-9))


def test_half_the_limits_is_found_violated(paper, limited):
    """Teeth: the same starts need more than half the limits somewhere."""
    starts = box_starts(limited, 100, np.random.default_rng(1))
    _, _, peak = _exact_outcomes(paper, limited, starts, 25.0)
    assert np.any(peak > 12.5)


def test_a_nominal_beyond_the_limits_is_refused_naming_the_link(paper):
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v, torque_limits=np.full(5, 2.0))
    assert not cert.valid
    assert "torque limit of link 1 binds" in cert.robust_reason


def test_the_nominal_torque_check_names_the_link_and_the_excess(paper):
    """A limit just below the nominal's own peak (replayed at finer sub-samples than the
    certificate's) on link 3 only is refused before any tube is built, naming link 3 and the
    excess; limits above the peak pass the nominal check."""
    from ej_gym.certificates.robust_certificate import nominal_torque_excess
    from ej_gym.synthesis.jobs import invalid_reason

    x0, v = witness_demo(paper)
    plain = certify_rollout(paper, x0, v)
    centre = plain.xi0[None, : paper.n_links]
    _, _, peak = _exact_outcomes(paper, plain, centre, None)
    limits = peak[0] * np.array([2.0, 2.0, 0.95, 2.0, 2.0])
    cert = certify_rollout(paper, x0, v, torque_limits=limits)
    assert not cert.valid and cert.box is None
    reason = cert.robust_reason
    assert "link 3 binds on the nominal itself" in reason and "(by 5" in reason, reason
    assert invalid_reason(paper, cert) == reason  # what a synthesis record shows
    s = plain.samples_per_period
    xi = plain.nominal_xi
    assert nominal_torque_excess(paper, paper.design, xi, v, s, 1.02 * peak[0]) is None


@pytest.fixture(scope="module")
def planar():
    spec = DesignSpec(method="place", alpha=0.5, options={"poles": [-10, -11, -12, -13]})
    return load_scenario("planar-2r").replace(design_spec=spec, action_scale=1e7)


EPS = 1e-4


@pytest.fixture(scope="module")
def robust(planar):
    x0, v = witness_demo(planar)
    cert = certify_rollout(
        planar, x0, v, uncertainty=ModelUncertainty.uniform(EPS, 2), torque_limits=[400.0, 200.0]
    )
    assert cert.valid and cert.assumptions["model"] == "uncertain"
    return cert


def _plant_outcomes(scenario, cert, starts, plants):
    """Each start replayed on its plant, the starts of one plant in one batch: RK4 with one step
    per eighth of a period (the closed loop's dynamics are the chain's, well resolved at that
    step), the torque limits not applied so that the commanded torque is what is checked, the
    clearance checked at every eighth. Returns (collided, arrived, peak) per start."""
    n = scenario.n_links
    steps = round(cert.box_arrival_time / scenario.control_period)
    v8 = np.repeat(cert.v[:steps], 8, axis=0)
    collided = np.zeros(len(starts), dtype=bool)
    arrived = np.zeros(len(starts), dtype=bool)
    peak = np.zeros(len(starts))
    groups: dict[int, list[int]] = {}
    for i, plant in enumerate(plants):
        groups.setdefault(id(plant), []).append(i)
    for idx in groups.values():
        loop = PlantClosedLoop(scenario.dynamics, scenario.design, scenario.control_period / 8, 1,
                               plant=plants[idx[0]])  # fmt: skip
        x = scenario.initial_state(np.asarray(starts)[idx])
        q = np.empty((v8.shape[0], len(idx), n))
        for k in range(v8.shape[0]):
            step = loop.step(x, np.broadcast_to(v8[k], (len(idx), n)))
            assert np.all(step.ok)
            x = step.x
            q[k] = x[:, :n]
            peak[idx] = np.maximum(peak[idx], step.peak_torque)
        collided[idx] = scenario.in_collision(q.reshape(-1, n)).reshape(q.shape[:2]).any(axis=0)
        arrived[idx] = scenario.in_goal(x[:, :n])
    return collided, arrived, peak


@pytest.mark.slow
def test_robust_box_holds_on_perturbed_plants(planar, robust):
    rng = np.random.default_rng(2)
    starts = box_starts(robust, 992, rng)
    unc = ModelUncertainty.uniform(EPS, 2)
    corners = list(unc.corners(planar.arm, limit=32, rng=3))
    pool = corners[:32] + unc.sample(planar.arm, 32, rng=4)
    plants = [pool[int(i)] for i in rng.integers(64, size=starts.shape[0])]  # 64 plants
    collided, arrived, peak = _plant_outcomes(planar, robust, starts, plants)
    assert not collided.any() and arrived.all()
    assert np.all(peak < robust.torque_bound.max() * (1 + 1e-6))


def test_a_far_larger_error_is_found_failing(planar, robust):
    """Teeth: at 100 times the certified error some corner of the box fails (the proven bound
    is conservative: at 30 times none did on this task)."""
    starts = box_starts(robust, 0, np.random.default_rng(5))[:4]
    unc = ModelUncertainty.uniform(100 * EPS, 2)
    plants = list(unc.corners(planar.arm, limit=16, rng=6))
    pairs = [(q, p) for q in starts for p in plants]
    collided, arrived, _ = _plant_outcomes(
        planar, robust, np.array([q for q, _ in pairs]), [p for _, p in pairs]
    )
    assert collided.any() or not arrived.all()


def test_robust_sets_round_trip_and_recertify(planar, robust, tmp_path):
    ball = robust.ball()
    (s,) = ball.sets
    assert isinstance(s, RobustInitBox) and s.assumptions() == robust.assumptions
    ctl = CertifiedController(planar, balls=[ball])
    path = ctl.save(tmp_path / "robust.npz")
    back = CertifiedController.load(path)
    assert back == ctl and back.balls[0].sets[0].assumptions() == robust.assumptions
    assert ctl.recertify() == []
    assert back.check() == []
    assert s.proof.arrival is not None and s.off_slice.shape == (3,)
    # the checker refuses a box twice as wide, and the same box claimed for a larger error
    wide = RobustInitBox(2.0 * s.half_widths, s.uncertainty, s.torque_limits, s.proof, s.off_slice)
    unc = {k: [10.0 * e for e in v] for k, v in (s.uncertainty or {}).items()}
    more = RobustInitBox(s.half_widths, unc, s.torque_limits, s.proof, s.off_slice)
    for bad in (wide, more):
        tampered = CertifiedController(planar, balls=[dataclasses.replace(ball, sets=(bad,))])
        ((k, why),) = tampered.check()
        assert k == 0 and "robust-box" in why


def test_bad_limits_and_uncertainties_are_refused(paper):
    x0, v = witness_demo(paper)
    with pytest.raises(ValueError, match="torque_limits must be > 0"):
        certify_rollout(paper, x0, v, torque_limits=np.zeros(5))
    with pytest.raises(ValueError, match="uncertainty for 2 links, scenario 5"):
        certify_rollout(paper, x0, v, uncertainty=ModelUncertainty.uniform(1e-3, 2))
    with pytest.raises(ValueError, match=r"uncertainty\.link_mases: .*did you mean 'link_masses'"):
        ModelUncertainty({"link_mases": 0.01}, 5)
    with pytest.raises(ValueError, match=r"uncertainty\.stiffness: .*in \[0, 1\)"):
        ModelUncertainty({"stiffness": 1.0}, 5)
    with pytest.raises(ValueError, match=r"uncertainty\.stiffness: .*in \[0, 1\)"):
        ModelUncertainty({"stiffness": float("nan")}, 5)
    with pytest.raises(ValueError, match=r"uncertainty\.link_masses: must be one number or 5"):
        ModelUncertainty({"link_masses": [0.01, 0.02]}, 5)


def test_a_scenario_with_bounds_pickles_for_the_workers(paper):
    import pickle

    sc = paper.replace(uncertainty=ModelUncertainty({"stiffness": [0.01, 0.02, 0, 0, 0]}, 5),
                       torque_limits=20.0)  # fmt: skip
    back = pickle.loads(pickle.dumps(sc))
    assert back == sc and back.uncertainty == sc.uncertainty
    assert back.fingerprint() == sc.fingerprint() != paper.fingerprint()
