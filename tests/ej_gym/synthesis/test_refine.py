"""Robustness-optimised demonstrations: refined boxes are never smaller, every returned certificate
is a fresh one of the returned signal, and the refined box holds under an independent plant-mode
simulation (the witness path demonstrator of the presets: no planner needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ej_gym.synthesis.refine as refine_module
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.cli import main, witness_waypoints
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.model.simulate import PlantClosedLoop
from ej_gym.synthesis import STAGES, synthesize
from ej_gym.synthesis.refine import box_log_volume, refine_demonstration
from ej_gym.task.scenario import InitSet, load_scenario


def _in_box(ball, xi):
    """Whether ``xi`` lies in the ball's Init-slice box set."""
    from ej_gym.certificates.sets import InitSliceBox

    return ball.first(InitSliceBox).contains_xi(xi, ball.xi0, None)


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


@pytest.fixture(scope="module")
def demos(planar):
    """Witness demonstrations of planar-2r from the Init centre and two sampled points."""
    dem = WaypointDemonstrator(planar, witness_waypoints(planar))
    rng = np.random.default_rng(0)
    points = [planar.init.center, *(planar.init.sample(rng).q for _ in range(3))]
    out = []
    for q in points:
        demo = dem.demonstrate(planar.initial_state(q), rng)
        assert demo is not None
        out.append(demo)
    return out


@pytest.fixture(scope="module")
def refined(planar, demos):
    return [refine_demonstration(planar, d.x0, d.v, max_candidates=8) for d in demos]


def same_certificate(a, b):
    assert a.valid == b.valid
    assert a.delta == b.delta
    assert (a.box is None) == (b.box is None)
    if a.box is not None:
        np.testing.assert_array_equal(a.box, b.box)
    assert a.box_arrival_time == b.box_arrival_time
    np.testing.assert_array_equal(a.v, b.v)
    np.testing.assert_array_equal(a.nominal_xi, b.nominal_xi)


def test_refined_boxes_are_never_smaller_and_some_grow(planar, demos, refined):
    for demo, r in zip(demos, refined, strict=True):
        original = certify_rollout(planar, demo.x0, demo.v)
        assert r.original_log_volume == box_log_volume(planar, original)
        assert r.log_volume >= r.original_log_volume
        assert r.gain >= 0.0 and r.gain == pytest.approx(r.log_volume - r.original_log_volume)
        assert r.certificate.valid
        assert r.candidates <= 8
        # a larger log-volume is a larger box, independently recomputed from the half-widths
        half = planar.init.half_widths
        assert np.sum(np.log(r.certificate.box / half)) == pytest.approx(r.log_volume)
    # the witness path keeps little clearance: refining it pays (a property, it can fail)
    assert sum(r.improved for r in refined) >= 2
    assert max(r.gain for r in refined) > 0.3


def test_refined_nominal_starts_at_the_same_state(planar, demos, refined):
    for demo, r in zip(demos, refined, strict=True):
        cert = r.certificate
        np.testing.assert_array_equal(cert.x0, demo.x0)
        np.testing.assert_allclose(cert.nominal_xi[0], planar.dynamics.xi(demo.x0), atol=1e-12)
        assert r.v.shape == demo.v.shape
        if r.improved:
            assert not np.array_equal(r.v, demo.v)
        # the same start state: the refined nominal leaves the start exactly as the original
        orig = certify_rollout(planar, demo.x0, demo.v)
        np.testing.assert_allclose(cert.nominal_xi[0], orig.nominal_xi[0], atol=0.0)


def test_refined_certificate_is_a_fresh_certificate_of_the_refined_signal(planar, demos, refined):
    for demo, r in zip(demos, refined, strict=True):
        same_certificate(r.certificate, certify_rollout(planar, demo.x0, r.v))


def test_nothing_of_the_original_certificate_is_reused(planar, demos, monkeypatch):
    """The returned certificate, when refined, is one that certify_rollout produced for the
    returned signal with the caller's options; an original with a doctored box changes where
    the search looks, never what the refined certificate says."""
    demo = demos[0]
    calls = []
    real = refine_module.certify_rollout

    def spy(scenario, x0, v, **kw):
        cert = real(scenario, x0, v, **kw)
        calls.append((np.array(v), kw, cert))
        return cert

    monkeypatch.setattr(refine_module, "certify_rollout", spy)
    original = real(planar, demo.x0, demo.v)
    r = refine_demonstration(planar, demo.x0, demo.v, certificate=original, max_candidates=6)
    assert r.improved
    made = [c for v, kw, c in calls if c is r.certificate]
    assert len(made) == 1
    v, kw, _ = next(x for x in calls if x[2] is r.certificate)
    np.testing.assert_array_equal(v, r.v)
    assert kw["samples_per_period"] == 8
    # a doctored original (its box halved): the refined certificate is still the fresh one
    import dataclasses

    doctored = dataclasses.replace(original, box=0.5 * original.box)
    r2 = refine_demonstration(planar, demo.x0, demo.v, certificate=doctored, max_candidates=6)
    if r2.improved:
        same_certificate(r2.certificate, real(planar, demo.x0, r2.v))
        assert r2.certificate is not doctored


def _plant_outcomes(scenario, states, v, samples_per_period=8, substeps=2):
    """Plant-mode RK4 (the nonlinear arm under the linearizing feedback) of each state under
    ``v``: (reached the Goal before any collision, within t_max) per state."""
    n = scenario.n_links
    dt = scenario.control_period
    loop = PlantClosedLoop(scenario.dynamics, scenario.design, dt / samples_per_period, substeps)
    x = np.array(states)
    m = x.shape[0]
    done = np.zeros(m, dtype=bool)
    ok = np.zeros(m, dtype=bool)

    def check(q, t):
        open_ = ~done
        hit = open_ & scenario.in_collision(q)
        done[hit] = True
        arrive = open_ & ~hit & scenario.in_goal(q) & (t <= scenario.t_max + 1e-12)
        ok[arrive] = True
        done[arrive] = True

    check(x[:, :n], 0.0)
    for k in range(v.shape[0]):
        if done.all():
            break
        vk = np.ascontiguousarray(np.repeat(v[k][None], m, axis=0))
        for sub in range(samples_per_period):
            res = loop.step(x, vk)
            assert np.all(res.ok)
            x = res.x
            check(x[:, :n], dt * (k + (sub + 1) / samples_per_period))
    return ok


@pytest.mark.slow
def test_sampled_states_in_the_refined_box_reach_the_goal_without_collision(planar, refined):
    r = max(refined, key=lambda z: z.gain)
    cert = r.certificate
    box = cert.box
    q0 = cert.xi0[: planar.n_links]
    rng = np.random.default_rng(3)
    signs = rng.choice([-1.0, 1.0], size=(12, planar.n_links))
    unit = np.concatenate([signs, rng.uniform(-1.0, 1.0, size=(12, planar.n_links))])
    qs = q0 + (1.0 - 1e-6) * unit * box  # corners and interior points of the refined box
    assert np.all(_in_box(cert.ball(), planar.dynamics.xi(planar.initial_state(qs[0]))))
    states = np.stack([planar.initial_state(q) for q in qs])
    assert np.all(_plant_outcomes(planar, states, r.v))


def test_refine_rejects_bad_arguments(planar, demos):
    d = demos[0]
    for kw, field in (
        ({"budget": -1.0}, "budget"),
        ({"max_candidates": -1}, "max_candidates"),
        ({"window": 0.0}, "window"),
        ({"screen_samples": 0}, "screen_samples"),
        ({"min_gain": -0.1}, "min_gain"),
    ):
        with pytest.raises(ValueError, match=field):
            refine_demonstration(planar, d.x0, d.v, **kw)
    with pytest.raises(ValueError, match="refine must be a bool"):
        synthesize(planar, WaypointDemonstrator(planar, witness_waypoints(planar)), refine="yes")
    with pytest.raises(ValueError, match="refine_candidates"):
        synthesize(
            planar, WaypointDemonstrator(planar, witness_waypoints(planar)), refine_candidates=0
        )


def test_zero_candidates_returns_the_original(planar, demos):
    d = demos[0]
    cert = certify_rollout(planar, d.x0, d.v)
    r = refine_demonstration(planar, d.x0, d.v, certificate=cert, max_candidates=0)
    assert not r.improved and r.gain == 0.0 and r.candidates == 0
    assert r.certificate is cert
    np.testing.assert_array_equal(r.v, d.v)


@pytest.fixture(scope="module")
def small(planar):
    c = planar.init.center
    return planar.replace(init=InitSet(q_low=c - 0.03, q_high=c + 0.03))


def test_synthesis_with_refine_records_gains(small):
    dem = WaypointDemonstrator(small, witness_waypoints(small))
    ctrl, rep = synthesize(
        small, dem, refine=True, refine_candidates=4, max_demonstrations=3, estimate_samples=200,
        final_estimate_samples=500, seed=0,
    )  # fmt: skip
    assert rep.settings["refine"] == {"max_candidates": 4}
    assert rep.stage_times["refine"] > 0.0
    assert set(rep.stage_times) == {*STAGES, "executor"}
    ok = [r for r in rep.records if r.success]
    assert ok and all(r.refine_gain is not None and r.refine_gain >= 0 for r in ok)
    # every ball is the certificate of its own signal, from scratch
    for ball in ctrl.balls:
        fresh = certify_rollout(small, ball.x0, ball.v)
        np.testing.assert_array_equal(fresh.box, ball.box)
        assert fresh.delta == ball.delta
    data = json.loads(json.dumps(rep.to_dict()))
    assert "refine_gain" in data["records"][0]
    # resuming a refined run replays its gains and continues as one run would
    kw = dict(refine=True, refine_candidates=4, estimate_samples=200, seed=0)
    ctrl4, rep4 = synthesize(small, dem, max_demonstrations=4, **kw)
    ctrl_r, rep_r = synthesize(small, dem, max_demonstrations=4, resume=(ctrl, data), **kw)
    assert [r.refine_gain for r in rep_r.records] == [r.refine_gain for r in rep4.records]
    for a, b in zip(ctrl_r.balls, ctrl4.balls, strict=True):
        np.testing.assert_array_equal(a.v, b.v)
    # a run without refining records none and cannot be resumed with refining
    ctrl0, rep0 = synthesize(small, dem, max_demonstrations=2, estimate_samples=200, seed=0)
    assert rep0.settings["refine"] is None
    assert all(r.refine_gain is None for r in rep0.records)
    with pytest.raises(ValueError, match="'refine'"):
        synthesize(
            small, dem, max_demonstrations=3, estimate_samples=200, seed=0, refine=True,
            resume=(ctrl0, rep0),
        )  # fmt: skip


@pytest.mark.slow
def test_cli_refine_writes_the_gain_row(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        ["synthesize", "--scenario", "planar-2r", "--demonstrator", "witness", "--max-demos",
         "2", "--workers", "1", "--executor", "local", "--out", str(out), "--no-progress",
         "--refine", "--refine-candidates", "3"]
    )  # fmt: skip
    assert code in (0, 3)
    assert "refine on" in capsys.readouterr().out
    summary = (out / "summary.md").read_text()
    assert "| refined demonstrations |" in summary and "median gain" in summary
    assert "| refine |" in summary
    report = json.loads((out / "report.json").read_text())
    assert report["cli_args"]["refine"] is True
    assert report["settings"]["refine"] == {"max_candidates": 3}
