"""Trying to break certificates: sampling and adversarial search over a certified ball.

A certificate claims that every initial state with ``psi(xi0', xi0) <= delta`` reaches the Goal
at the arrival time without collision under the same ``v``. These tools look for a
counterexample by simulation (the exact closed loop, sampled at ``samples_per_period`` per period),
and, searched at radii above ``delta``, give an upper bound on the true radius: how much the
certificate wastes.
"""

from __future__ import annotations

import numpy as np

from ej_gym.certify import Certificate
from ej_gym.linear import LinearDesign
from ej_gym.scenario import Scenario
from ej_gym.simulate import ExactClosedLoop

__all__ = ["adversarial_search", "psi_sphere", "tightness"]


def psi_sphere(
    design: LinearDesign, rng: np.random.Generator, k: int, radius: float, rest: bool = False
) -> np.ndarray:
    """``k`` deviations ``e`` (k, 4N) with ``psi(e) = radius``: random directions in the P metric
    over all four derivatives, or on the rest slice (``dq = ddq = dddq = 0``)."""
    n = design.n_links
    if rest:
        e = np.zeros((k, 4 * n))
        e[:, :n] = rng.normal(size=(k, n)) / np.sqrt(design.P[:, 0, 0])
    else:
        z = rng.normal(size=(k, n, 4))
        blocks = np.stack(
            [np.linalg.solve(np.linalg.cholesky(design.P[i]).T, z[:, i].T).T for i in range(n)],
            axis=1,
        )  # (k, n, 4)
        e = np.transpose(blocks, (0, 2, 1)).reshape(k, 4 * n)
    return e * (radius / design.psi(e, np.zeros(4 * n)))[:, None]


def adversarial_search(
    scenario: Scenario,
    cert: Certificate,
    radius: float,
    rng: np.random.Generator,
    *,
    rounds: int = 12,
    batch: int = 96,
    samples_per_period: int = 8,
) -> tuple[float, np.ndarray]:
    """Search deviations ``e`` with ``psi(e) = radius`` minimising the worst of (link clearance up
    to the arrival time, goal margin at the arrival time), by batched random local search on the
    P-sphere (the deviation evolves exactly as ``e(t) = Phi(t) e``).

    Returns:
        ``(worst value, the deviation attaining it)``; a value <= 0 is a counterexample at that
        radius (m; rad for a joint-box goal).
    """
    if not cert.valid:
        raise ValueError("adversarial_search: the certificate is not valid")
    design = cert.design
    n = scenario.n_links
    loop = ExactClosedLoop(design, cert.dt, samples_per_period)
    nominal = loop.rollout(cert.xi0, cert.v)
    times = cert.dt * np.arange(nominal.shape[0]) / samples_per_period
    upto = times <= cert.arrival_time + 1e-12
    idx = int(np.argmin(np.abs(times - cert.arrival_time)))
    zeros = np.zeros((cert.v.shape[0], 1, n))

    def objective(e: np.ndarray) -> np.ndarray:
        dev = loop.rollout(e, np.broadcast_to(zeros, (cert.v.shape[0], e.shape[0], n)))
        q = (nominal[:, None, :] + dev)[:, :, :n]
        clear = scenario.link_clearances(q[upto]).min(axis=(0, 2))
        return np.minimum(clear, scenario.goal_margin(q[idx]))

    def project(e: np.ndarray) -> np.ndarray:
        return e * (radius / design.psi(e, np.zeros(4 * n)))[:, None]

    pool = np.concatenate(
        [psi_sphere(design, rng, batch, radius), psi_sphere(design, rng, batch, radius, rest=True)]
    )
    values = objective(pool)
    best_e, best_v = pool[np.argmin(values)], float(values.min())
    step = 0.5
    for _ in range(rounds):
        cand = project(best_e + step * psi_sphere(design, rng, batch, radius))
        vals = objective(cand)
        if vals.min() < best_v:
            best_e, best_v = cand[np.argmin(vals)], float(vals.min())
        else:
            step *= 0.6
    return best_v, best_e


def tightness(
    scenario: Scenario,
    cert: Certificate,
    rng: np.random.Generator,
    *,
    growth: float = 1.5,
    max_growths: int = 8,
    bisections: int = 5,
    rounds: int = 8,
) -> float | None:
    """The smallest radius (psi units) at which :func:`adversarial_search` finds a failing
    initial state: an upper bound on the true certifiable radius (None if none was found up to
    ``delta * growth**max_growths``). ``cert.delta / tightness`` near 1 means little waste."""
    lo, radius, hi = cert.delta, cert.delta, None
    for _ in range(max_growths):
        radius *= growth
        if adversarial_search(scenario, cert, radius, rng, rounds=rounds)[0] <= 0:
            hi = radius
            break
        lo = radius
    if hi is None:
        return None
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if adversarial_search(scenario, cert, mid, rng, rounds=rounds)[0] <= 0:
            hi = mid
        else:
            lo = mid
    return hi
