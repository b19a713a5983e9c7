"""ej_gym.certificates.falsify: deviations on the P-sphere have the asked radius, and the
adversarial search finds no counterexample inside a certified ball but does find one far outside
it."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certificates.falsify import adversarial_search, psi_sphere, tightness
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.task.scenario import Scenario
from tests.ej_gym.demos import witness_demo


@pytest.mark.parametrize("rest", [False, True])
def test_psi_sphere_has_the_radius_in_the_p_metric(paper: Scenario, rest: bool) -> None:
    design = paper.design
    n = paper.n_links
    e = psi_sphere(design, np.random.default_rng(0), 50, 0.3, rest=rest)
    assert e.shape == (50, 4 * n)
    # psi by hand: sqrt(sum_i e_i^T P_i e_i), e_i = (q_i, dq_i, ddq_i, dddq_i)
    blocks = e.reshape(50, 4, n).transpose(0, 2, 1)
    psi = np.sqrt(np.einsum("bia,iac,bic->b", blocks, design.P, blocks))
    np.testing.assert_allclose(psi, 0.3, rtol=1e-12)
    if rest:
        assert np.all(e[:, n:] == 0.0)
    else:
        assert np.all(np.abs(e[:, n:]).max(axis=0) > 0.0)


@pytest.fixture(scope="module")
def ball(paper: Scenario):
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v, box=False)
    assert cert.valid and cert.delta > 0
    return cert


def test_no_counterexample_inside_the_ball_one_far_outside(paper: Scenario, ball) -> None:
    rng = np.random.default_rng(1)
    inside, e = adversarial_search(paper, ball, ball.delta, rng, rounds=3, batch=32)
    assert inside > 0.0 and e.shape == (4 * paper.n_links,)
    outside, _ = adversarial_search(paper, ball, 200 * ball.delta, rng, rounds=3, batch=32)
    assert outside <= 0.0
    t = tightness(paper, ball, rng, growth=4.0, max_growths=6, bisections=2, rounds=2)
    assert t is None or t >= ball.delta


def test_an_invalid_certificate_is_refused(paper: Scenario, ball) -> None:
    import dataclasses

    bad = dataclasses.replace(ball, delta=0.0, valid=False)
    with pytest.raises(ValueError, match="adversarial_search: the certificate is not valid"):
        adversarial_search(paper, bad, 0.1, np.random.default_rng(0))
