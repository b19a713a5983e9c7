"""Inputs a certificate must refuse or survive: a signal that overflows, strings in it, and a
scenario without obstacles (the per-link radii and a per-link synthesis)."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.registry import make
from ej_gym.synthesis import synthesize
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.demos import witness_demo


def test_an_overflowing_or_non_numeric_signal_is_refused_naming_v():
    sc = load_scenario("planar-2r")
    x0, _ = witness_demo(sc)
    with pytest.raises(ValueError, match=r"certify_rollout: v: the nominal rollout overflows"):
        certify_rollout(sc, x0, np.full((100, 2), 1e300))
    with pytest.raises(ValueError, match=r"certify_rollout: v must be numeric"):
        certify_rollout(sc, x0, [["a", "b"]] * 3)
    with pytest.raises(ValueError, match=r"certify_rollout: v must be a finite"):
        certify_rollout(sc, x0, np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match=r"certify_rollout: x0 must be numeric"):
        certify_rollout(sc, ["x"] * 8, np.zeros((3, 2)))


def test_per_link_radii_and_a_per_link_synthesis_without_obstacles():
    sc = load_scenario("planar-2r").with_overrides(obstacles=False)
    x0, v = witness_demo(sc)
    cert = certify_rollout(sc, x0, v, per_link=True)
    assert cert.valid and cert.binding == "goal" and cert.deltas is not None
    assert np.all(np.isfinite(cert.deltas)) and np.all(cert.deltas > 0)
    # the per-link set is the Goal row's: sum_j R_Nj g_j delta_j e^{-alpha T'} <= margin - eps
    lever = sc.task_arrays.lever[-1] * sc.design.joint_deviation_gain
    margin = sc.goal_margin(cert.nominal_xi[round(cert.arrival_time / cert.dt) * 8, :2])
    used = lever @ cert.deltas * np.exp(-sc.design.alpha * cert.arrival_time)
    assert used <= margin - cert.epsilon and used >= 0.99 * (margin - cert.epsilon)
    ctrl, report = synthesize(sc, make("witness", sc), max_demonstrations=2, per_link=True,
                              seed=0)  # fmt: skip
    assert report.n_demonstrations == report.n_successes == len(ctrl) >= 1
    assert all(b.deltas is not None for b in ctrl.balls)
    assert ctrl.check() == []
