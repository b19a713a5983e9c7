"""Upper bounds on what one certificate can grant in a scenario, from the lever-arm inequality
(docs/theory.md#rollout-certificate): the largest CAF radius at a rest configuration and the
fraction of the Init box its ball can cover."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ej_gym.task.scenario import Scenario

__all__ = ["ball_fraction_bound", "lever_norms", "lever_radius_bound"]


def lever_norms(scenario: Scenario) -> np.ndarray:
    """``|| (rho_jk g_j)_{j <= k} ||_2`` per link k, (N,), m.

    ``rho_jk = l_j + ... + l_k`` (:attr:`TaskArrays.lever <ej_gym.task.arrays.TaskArrays.lever>`)
    and ``g_j`` the smaller of the design's certified joint-deviation gain and
    ``sqrt((P_j^-1)_11)``.
    """
    design = scenario.design
    exact = np.sqrt(np.linalg.inv(design.P)[:, 0, 0])
    g = np.minimum(design.joint_deviation_gain, exact)
    rho = scenario.task_arrays.lever  # rho[k, j] = s_{k+1} - s_j for j <= k, else 0
    return np.sqrt(((rho * g[None, :]) ** 2).sum(axis=1))


def lever_radius_bound(scenario: Scenario, q: Any) -> np.ndarray:
    """Largest CAF radius the lever-arm certificate can grant a demonstration from rest at q.

    docs/theory.md#rollout-certificate bounds the displacement of link k by
    ``sum_{j<=k} rho_jk |dq_j|``
    (``rho_jk`` the sum of the link lengths from joint j to the end of link k) with
    ``|dq_j| <= g_j psi_j`` (``g_j = sqrt((P_j^-1)_11)``). Over the ball ``psi <= delta`` (so
    ``sum_j psi_j^2 <= delta^2``) the largest value of that bound is, by Cauchy-Schwarz and
    attained, ``delta ||(rho_jk g_j)_j||_2``; at t = 0 it must stay below link k's
    clearance ``c_k(q)``. Hence no such certificate exceeds

        ``delta_bar(q) = max(0, min_k c_k(q) / ||(rho_jk g_j)_{j<=k}||_2)``,

    whatever the demonstration does later.

    Args:
        scenario: the task.
        q: (..., N) rest configurations, rad.

    Returns:
        Shape ``(...)``, the CAF's units (``+inf`` with no obstacles).
    """
    clearance = scenario.link_clearances(q)
    with np.errstate(invalid="ignore"):
        bound = (clearance / lever_norms(scenario)).min(axis=-1)
    return np.maximum(bound, 0.0)


def ball_fraction_bound(scenario: Scenario, q: Any = None) -> np.ndarray:
    """Upper bound on the fraction of the Init box one demonstration from rest at q certifies.

    A CAF ball of radius delta around the rest state at ``q`` meets the rest slice
    ``xi = (q', 0, 0, 0)`` in the ellipsoid ``sum_i P_i11 (q'_i - q_i)^2 <= delta^2``, of
    volume ``V_N delta^N / prod_i sqrt(P_i11)`` (``V_N`` the unit ball's). With ``delta =``
    :func:`lever_radius_bound` this returns that volume over the box's (an ellipsoid reaching
    outside the box covers less, so the ratio is an upper bound; it can exceed 1).

    Args:
        scenario: the task.
        q: (..., N) rest configurations, rad; default the Init centre.

    Returns:
        Shape ``(...)``, dimensionless.
    """
    init = scenario.init
    q = init.center if q is None else q
    delta = lever_radius_bound(scenario, q)
    n = scenario.n_links
    p11 = scenario.design.P[:, 0, 0]
    log_vn = 0.5 * n * math.log(math.pi) - math.lgamma(0.5 * n + 1)
    with np.errstate(divide="ignore"):
        log_ratio = (
            log_vn
            + n * np.log(delta)
            - 0.5 * float(np.log(p11).sum())
            - float(np.log(init.q_high - init.q_low).sum())
        )
    return np.exp(log_ratio)
