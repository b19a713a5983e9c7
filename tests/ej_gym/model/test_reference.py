"""ej_gym.model.reference: rest-to-rest references checked by finite differences and their boundary
values, durations at the speed and acceleration limits, and the tracking signal by hand."""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.model.reference import (
    rest_to_rest,
    segment_durations,
    tracking_signal,
    waypoint_reference,
    waypoint_signal,
)


def _derivs(ref: np.ndarray, n: int) -> np.ndarray:
    return ref.reshape(ref.shape[0], 5, n)


def test_rest_to_rest_starts_and_ends_at_rest_and_its_derivatives_are_consistent() -> None:
    q0, q1, T = np.array([0.1, -0.4, 1.0]), np.array([0.9, 0.2, -0.5]), 1.7
    t = np.linspace(-0.2, T + 0.3, 4001)
    d = _derivs(rest_to_rest(q0, q1, T, t), 3)
    before, after = t <= 0.0, t >= T
    np.testing.assert_allclose(d[before, 0], np.broadcast_to(q0, (before.sum(), 3)), atol=1e-15)
    np.testing.assert_allclose(d[after, 0], np.broadcast_to(q1, (after.sum(), 3)), atol=1e-12)
    assert np.all(d[before | after, 1:4] == 0.0)
    # each derivative is the time derivative of the previous one (central differences)
    h = t[1] - t[0]
    inside = (t > 0.01) & (t < T - 0.01)
    for k in range(4):
        fd = (d[2:, k] - d[:-2, k]) / (2 * h)
        np.testing.assert_allclose(fd[inside[1:-1]], d[1:-1, k + 1][inside[1:-1]], atol=2e-4)


def test_rest_to_rest_rejects_a_non_positive_duration() -> None:
    with pytest.raises(ValueError, match="rest_to_rest: duration must be > 0"):
        rest_to_rest(np.zeros(2), np.ones(2), 0.0, np.zeros(3))


def test_segment_durations_meet_the_limits_with_one_binding() -> None:
    wp = np.array([[0.0, 0.0], [1.0, -0.3], [1.0, -0.3], [0.2, 0.5]])
    vmax, amax = np.array([1.5, 2.0]), np.array([3.0, 4.0])
    durations = segment_durations(wp, vmax, amax)
    assert durations.shape == (3,) and durations[1] == 0.0
    for k in (0, 2):
        t = np.linspace(0.0, durations[k], 20001)
        d = _derivs(rest_to_rest(wp[k], wp[k + 1], durations[k], t), 2)
        speed = np.abs(d[:, 1]).max(axis=0) / vmax
        accel = np.abs(d[:, 2]).max(axis=0) / amax
        assert np.all(speed <= 1 + 1e-6) and np.all(accel <= 1 + 1e-6)
        assert max(speed.max(), accel.max()) == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="segment_durations: waypoints must be"):
        segment_durations(wp[:1], vmax, amax)


def test_tracking_signal_by_hand_and_waypoint_signal_at_period_midpoints() -> None:
    rng = np.random.default_rng(0)
    n = 2
    ref = rng.normal(size=(4, 5 * n))
    K = rng.normal(size=(n, 4))
    v = tracking_signal(ref, K, n)
    for m in range(4):
        d = ref[m].reshape(5, n)
        for i in range(n):
            assert v[m, i] == pytest.approx(d[4, i] - sum(K[i, k] * d[k, i] for k in range(4)))
    wp = np.array([[0.0, 0.0], [0.5, -0.5]])
    dur = np.array([0.8])
    dt, steps = 0.05, 20
    sig = waypoint_signal(wp, dur, K, dt, steps)
    mid = (np.arange(steps) + 0.5) * dt
    np.testing.assert_allclose(sig, tracking_signal(waypoint_reference(wp, dur, mid), K, n))
