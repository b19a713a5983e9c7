"""Covering a float state: the interval enclosure of ``xi(x)`` holds the exact value (50-digit
mpmath, the time derivative of ``q''`` taken numerically along the motion, no hand-derived
derivative), and every env-made state inside a certified box is covered, velocity Inits on long
arms included, while a state just outside is not."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.enclosure import off_slice_tolerance, xi_enclosure
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.envs import ElasticArmEnv
from ej_gym.task.scenario import InitSet, load_scenario
from tests.ej_gym.demos import witness_demo


def _with_velocity(sc, speed=0.1):
    n = sc.n_links
    return sc.replace(init=InitSet(sc.init.q_low, sc.init.q_high, -speed * np.ones(n),
                                   speed * np.ones(n)))  # fmt: skip


def _exact_xi(sc, x) -> list:
    """``xi(x)`` in 50-digit arithmetic: ``q'' = M^-1 (Ke (theta - q) - eta - Fq q')`` from the
    closed form, and ``q'''`` its derivative along ``(q', theta', q'')`` by mpmath's numerical
    differentiation."""
    mpmath.mp.dps = 50
    D, d, G, grav, ke, fq = (np.asarray(c, dtype=np.float64) for c in sc.dynamics.constants[:6])
    n = sc.n_links

    def ddq(q, th, dq):
        phi = [sum(q[: a + 1]) for a in range(n)]
        w1 = [sum(dq[: a + 1]) for a in range(n)]
        mphi = mpmath.matrix(n, n)
        h = [mpmath.mpf(0)] * n
        for a in range(n):
            for b in range(n):
                mphi[a, b] = D[a, b] * mpmath.cos(phi[a] - phi[b]) + (d[a] if a == b else 0)
                h[a] += D[a, b] * mpmath.sin(phi[a] - phi[b]) * w1[b] ** 2
            h[a] += grav * G[a] * mpmath.cos(phi[a])
        s = mpmath.matrix([[1 if j <= i else 0 for j in range(n)] for i in range(n)])
        m = s.T * mphi * s
        eta = s.T * mpmath.matrix(h)
        rhs = mpmath.matrix([ke[i] * (th[i] - q[i]) - eta[i] - fq[i] * dq[i] for i in range(n)])
        return mpmath.lu_solve(m, rhs)

    q, th, dq, dth = ([mpmath.mpf(float(v)) for v in x[k * n : (k + 1) * n]] for k in range(4))
    a = ddq(q, th, dq)

    def along(t):
        return ddq([q[i] + t * dq[i] for i in range(n)], [th[i] + t * dth[i] for i in range(n)],
                   [dq[i] + t * a[i] for i in range(n)])  # fmt: skip

    jerk = [mpmath.diff(lambda t, i=i: along(t)[i], 0) for i in range(n)]
    return [*q, *dq, *a, *jerk]


@pytest.mark.parametrize("name", ["planar-2r", "paper-5r"])
def test_the_enclosure_holds_the_exact_xi(name):
    sc = _with_velocity(load_scenario(name), 0.8)
    rng = np.random.default_rng(1)
    init = sc.init.sample(rng, 4)
    x = sc.initial_state(init.q, init.dq)
    x[:, sc.n_links : 2 * sc.n_links] += rng.normal(scale=1e-3, size=(4, sc.n_links))  # off
    lo, hi = xi_enclosure(sc.dynamics, x)
    for b in range(x.shape[0]):
        exact = _exact_xi(sc, x[b])
        for c, value in enumerate(exact):
            assert mpmath.mpf(float(lo[b, c])) <= value <= mpmath.mpf(float(hi[b, c])), (b, c)
    assert np.max(hi - lo) < 1e-9 * np.max(np.abs(hi))  # and it is tight


@pytest.mark.slow
@pytest.mark.parametrize("name", ["planar-2r", "planar-3r", "paper-5r", "planar-10r", "planar-20r"])
def test_every_env_made_state_inside_a_certified_box_is_covered(name):
    """Env-made states (reset with joint angles and speeds) uniform in the certified box: all are
    covered; with the former 1e-9 off-slice tolerance the long arms' would not be."""
    sc = _with_velocity(load_scenario(name))
    n = sc.n_links
    x0, v = witness_demo(sc)
    cert = certify_rollout(sc, x0, v)
    ctrl = CertifiedController(sc, balls=[cert.ball()])
    lo, hi = cert.ball().box_bounds()
    rng = np.random.default_rng(0)
    pts = rng.uniform(lo, hi, size=(200 if n < 20 else 60, 2 * n))
    env = ElasticArmEnv(sc, simulation="exact")
    states = []
    for p in pts[:8]:
        env.reset(options={"q0": p[:n], "dq0": p[n:]})
        states.append(env.unwrapped.state.copy())
    env.close()
    states = np.concatenate([np.array(states), sc.initial_state(pts[8:, :n], pts[8:, n:])])
    assert np.all(ctrl.covers(states))
    off = np.abs(sc.dynamics.xi(states)[:, 2 * n :])
    tol = off_slice_tolerance(sc)
    assert np.all(off <= tol[1:].repeat(n))
    if n >= 10:
        assert np.any(off > 1e-9)  # the round trip leaves the slice by more than the old constant
    # just outside the box (a relative 1e-6 beyond a face) is not covered
    out = pts[:20].copy()
    out[:, 0] = cert.xi0[0] + cert.box[0] * (1 + 1e-6)
    assert not np.any(ctrl.covers(sc.initial_state(out[:, :n], out[:, n:])))
