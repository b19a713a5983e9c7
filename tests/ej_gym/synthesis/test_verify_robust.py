"""``verify_controller`` on a robust controller checks what the file claims: each covered state
on a plant of the claimed parameter box (corners and interior points) with the commanded torque
against the claimed limits; a claim larger than the proof is found failing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.certificates.sets import RobustInitBox
from ej_gym.model.simulate import PlantClosedLoop
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.synthesis.verify import plants_for, verify_controller
from ej_gym.task.scenario import DesignSpec, load_scenario
from tests.ej_gym.demos import witness_demo

EPS = 1e-4


@pytest.fixture(scope="module")
def robust():
    spec = DesignSpec(method="place", alpha=0.5, options={"poles": [-10, -11, -12, -13]})
    sc = load_scenario("planar-2r").replace(design_spec=spec, action_scale=1e7)
    x0, v = witness_demo(sc)
    cert = certify_rollout(
        sc, x0, v, uncertainty=ModelUncertainty.uniform(EPS, 2), torque_limits=[400.0, 200.0]
    )
    assert cert.valid
    return sc, cert.ball()


def _claiming(sc, ball, **change):
    """The controller of ``ball`` with its robust set's claim changed (the proof is not)."""
    (s,) = ball.sets
    fields = {"uncertainty": s.uncertainty, "torque_limits": s.torque_limits, **change}
    forged = RobustInitBox(
        s.half_widths, fields["uncertainty"], fields["torque_limits"], s.proof, s.off_slice
    )
    return CertifiedController(sc, balls=[dataclasses.replace(ball, sets=(forged,))])


def test_the_controller_states_its_claim_and_the_plants_cover_the_box(robust):
    sc, ball = robust
    ctl = CertifiedController(sc, balls=[ball])
    assert ctl.uncertainty is not None and ctl.uncertainty.largest == EPS
    np.testing.assert_array_equal(ctl.torque_limits, [400.0, 200.0])
    assert CertifiedController(sc).uncertainty is None  # no balls: no claim
    plants = plants_for(ctl, 20, rng=0, distinct=6)
    distinct = {id(p): p for p in plants}.values()
    assert len(distinct) == 6
    lo, hi = ctl.uncertainty.bounds(sc.arm)
    at_corner = 0
    for p in distinct:
        for name in lo:
            value = np.asarray(getattr(p, name))
            assert np.all(value >= lo[name]) and np.all(value <= hi[name]), name
        at_corner += all(
            np.all((np.asarray(getattr(p, k)) == lo[k]) | (np.asarray(getattr(p, k)) == hi[k]))
            for k in lo
        )
    assert at_corner == 3  # half corners, half interior draws


def test_a_robust_controller_passes_on_its_plants(robust):
    sc, ball = robust
    res = verify_controller(CertifiedController(sc, balls=[ball]), 24, seed=1, plants=4)
    assert res.all_succeeded, res.reasons
    assert all(p is not None for p in res.plants) and len({id(p) for p in res.plants}) == 4
    np.testing.assert_array_equal(res.torque_limits, [400.0, 200.0])


def test_a_claim_beyond_the_proof_is_found_failing(robust):
    sc, ball = robust
    (s,) = ball.sets
    # ten percent error on every parameter: the plants leave the tube
    wide = {k: [1000.0 * e for e in v] for k, v in s.uncertainty.items()}
    res = verify_controller(_claiming(sc, ball, uncertainty=wide), 24, seed=1, plants=4)
    assert not res.all_succeeded
    assert any("plant" in r for r in res.reasons if r is not None)
    # half the nominal's own peak torque: the torque check fails on the model's plants too
    loop = PlantClosedLoop(sc.dynamics, sc.design, sc.control_period / 8, 2)
    _, peaks, ok = loop.rollout(sc.initial_state(ball.xi0[:2]), np.repeat(ball.v, 8, axis=0))
    assert ok
    half = np.full(2, 0.5 * np.nanmax(peaks))
    res = verify_controller(_claiming(sc, ball, torque_limits=half), 8, seed=1, plants=2)
    assert res.n_succeeded == 0
    assert all("commanded torque beyond a limit" in r for r in res.reasons if r is not None)
