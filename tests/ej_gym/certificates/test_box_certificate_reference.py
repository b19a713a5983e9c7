"""Init-slice boxes checked by two independent integrators from the same 1000 states per scenario.

Every preset and a velocity-Init scenario: 1000 states in the certified box of the witness
demonstration (all corners up to 9 dimensions or 512 random ones beyond, points on every face,
interior points) are rolled out under the certificate's ``v(t)`` in the exact mode (the linear
closed loop, checked at 16 sub-samples per period) and by DOP853 (``solve_ivp``, rtol = atol =
1e-10) on the nonlinear arm in plant mode (the linearizing torque of the controller's model
applied to the arm), checked at 8 sub-samples per period (every box arrival time is one of
them). Every state must be collision-free up to the box's arrival time and in the Goal at it.

DOP853 runs on all 1000 states of every scenario (the arm's right-hand side costs about 2x at
10 links and 8x at 20 what it costs at 5, so the 20-link case takes the longest).
"""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certificates.falsify import box_margins
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.model.simulate import simulate_reference, simulate_reference_batch
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.certificates.test_box_certificate import box_points, velocity_scenario
from tests.ej_gym.demos import witness_demo

STATES = 1000
DOP_SAMPLES = 8  # checking sub-samples per period of the DOP853 rollouts (the certificate's)
CASES = [
    ("planar-2r", 1000),
    ("planar-3r", 1000),
    ("paper-5r", 1000),
    ("paper-5r-velocity", 1000),
    ("planar-10r", 1000),
    ("planar-20r", 1000),
]


def _scenario(name: str):
    return velocity_scenario() if name == "paper-5r-velocity" else load_scenario(name)


def _states(scenario, cert, offsets: np.ndarray) -> np.ndarray:
    """Plant states of the Init-slice points ``box centre + offsets`` (linear coordinates
    ``(q, dq, 0, 0)``)."""
    n = scenario.n_links
    d = cert.box.shape[0]
    xi = np.zeros((offsets.shape[0], 4 * n))
    xi[:, :d] = cert.xi0[:d] + offsets
    return scenario.dynamics.state_from_xi(xi)


def _exact_margins(scenario, cert, offsets: np.ndarray, samples: int) -> np.ndarray:
    """:func:`box_margins` (exact mode) in chunks of 50 states (its rollout is held in memory)."""
    return np.concatenate(
        [
            box_margins(scenario, cert, offsets[i : i + 50], samples_per_period=samples)
            for i in range(0, offsets.shape[0], 50)
        ]
    )


def _reference_margins(scenario, cert, states: np.ndarray, group: int = 64) -> np.ndarray:
    """DOP853 rollouts from ``states``: per state the worst of the link clearances up to the
    box's arrival time and the goal margin at it (m; > 0 passes)."""
    n = scenario.n_links
    steps = int(np.ceil(cert.box_arrival_time / cert.dt - 1e-9))
    end = round(cert.box_arrival_time / cert.dt * DOP_SAMPLES)
    assert abs(end * cert.dt / DOP_SAMPLES - cert.box_arrival_time) < 1e-9
    out = np.empty(states.shape[0])
    for g0 in range(0, states.shape[0], group):
        traj = simulate_reference_batch(
            scenario.dynamics, cert.design, states[g0 : g0 + group], cert.v[:steps], cert.dt,
            samples_per_period=DOP_SAMPLES, rtol=1e-10, atol=1e-10, group=group,
        )  # fmt: skip
        q = traj[: end + 1, :, :n]
        clear = scenario.link_clearances(q).min(axis=(0, 2))
        out[g0 : g0 + group] = np.minimum(clear, scenario.goal_margin(q[end]))
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("name", "count"), CASES, ids=[c[0] for c in CASES])
def test_box_sound_by_exact_mode_and_dop853(name, count):
    sc = _scenario(name)
    x0, v = witness_demo(sc)
    cert = certify_rollout(sc, x0, v)
    assert cert.box is not None
    off = box_points(cert.box, np.random.default_rng(11), STATES)
    assert off.shape[0] == STATES
    # the corners and faces are there: every point has some coordinate on the box's boundary,
    # apart from the interior quarter
    on_face = np.any(np.abs(off) >= cert.box * (1 - 1e-12), axis=1)
    assert on_face.sum() >= 0.75 * STATES
    exact = _exact_margins(sc, cert, off, 16)
    assert np.all(exact > 0), f"exact mode: worst {exact.min()}"
    n = sc.n_links
    if cert.box.shape[0] == 2 * n:
        # the speed half-widths are used: moving starts at the box's speed corners succeed too
        assert np.all(cert.box[n:] > 0)
        assert np.any(np.abs(off[:, n:]) >= cert.box[n:] * (1 - 1e-12))
    pick = np.unique(np.linspace(0, STATES - 1, count).round().astype(int))
    assert pick.size == count
    states = _states(sc, cert, off[pick])
    ref = _reference_margins(sc, cert, states)
    assert np.all(ref > 0), f"DOP853: worst {ref.min()} at state {pick[np.argmin(ref)]}"
    # the two integrators describe the same motion: checked at the same sub-samples, the margins
    # agree to integration accuracy
    same_grid = _exact_margins(sc, cert, off[pick], DOP_SAMPLES)
    np.testing.assert_allclose(ref, same_grid, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_stacked_reference_matches_the_single_state_reference(paper):
    """The stacked DOP853 system (64 states, RMS error control) agrees with DOP853 on each state
    alone at tighter tolerances."""
    x0, v = witness_demo(paper)
    cert = certify_rollout(paper, x0, v)
    n = paper.n_links
    off = box_points(cert.box, np.random.default_rng(12), 64)
    states = paper.rest_state(cert.xi0[:n] + off)
    steps = 60
    batch = simulate_reference_batch(
        paper.dynamics, cert.design, states, cert.v[:steps], cert.dt, samples_per_period=2
    )
    for i in (0, 17, 63):
        single = simulate_reference(
            paper.dynamics, cert.design, states[i], cert.v[:steps], cert.dt,
            samples_per_period=2, rtol=1e-12, atol=1e-12,
        )  # fmt: skip
        np.testing.assert_allclose(batch[:, i], single, rtol=0, atol=1e-7)
