"""The checks every demonstrator runs on its nominal before it returns a demonstration.

A demonstration is never assumed valid: :func:`check_nominal` simulates the nominal from
``xi(x0)`` under ``v`` with the exact closed loop (:class:`~ej_gym.model.simulate.ExactClosedLoop`,
sub-samples inside every control period) and checks, in this order, that the signal fits the task
(finite, at most ``max_steps`` periods, ``|v| <= action_scale``), that every sub-sample keeps
positive clearance with the real link half-widths, that the nominal ends in the Goal, and
(``certify``) that its certificate proves a positive radius or a box
(:func:`ej_gym.certificates.rollout.certify_rollout`). A failed check raises
:class:`DemonstrationFailure` with the reason; demonstrators catch it, record it as their
``last_failure`` and return None.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.demonstrators.protocol import Demonstration

if TYPE_CHECKING:
    from ej_gym.model.simulate import ExactClosedLoop
    from ej_gym.task.scenario import Scenario

__all__ = [
    "DEFAULT_CHECK_SUBSTEPS",
    "DemonstrationFailure",
    "check_nominal",
    "check_signal",
]

DEFAULT_CHECK_SUBSTEPS = 8
"""Sub-samples per control period of the collision check (the certificate's default)."""


class DemonstrationFailure(Exception):
    """A demonstration that did not succeed inside a demonstrator (the message is the reason);
    the demonstrators catch it, record it as ``last_failure`` and return None."""


def check_signal(scenario: Scenario, v: np.ndarray, *, check_action: bool = True) -> float:
    """Check that ``v`` is a signal the task accepts and return its peak ``max |v| /
    action_scale``.

    Args:
        scenario: the task.
        v: (steps, N) input per control period, rad/s^4.
        check_action: also require ``|v| <= action_scale`` (the env's action range).

    Raises:
        DemonstrationFailure: not a finite (steps >= 1, N) array, more than ``max_steps`` rows,
            or (``check_action``) a row beyond the action range.
    """
    n = scenario.n_links
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != n or v.shape[0] < 1 or not np.all(np.isfinite(v)):
        raise DemonstrationFailure(f"the signal is not a finite (steps, {n}) array: {v.shape}")
    if v.shape[0] > scenario.max_steps:
        raise DemonstrationFailure(
            f"the signal has {v.shape[0]} periods, more than max_steps = {scenario.max_steps}"
        )
    peak = float(np.max(np.abs(v) / scenario.action_scale))
    if check_action and peak > 1.0:
        raise DemonstrationFailure(f"|v| / action_scale = {peak:.3f} > 1")
    return peak


def check_nominal(
    scenario: Scenario,
    loop: ExactClosedLoop | None,
    x0: np.ndarray,
    v: np.ndarray,
    stats: dict[str, Any] | None = None,
    certify: bool = True,
    certify_samples: int = 8,
    *,
    check_action: bool = True,
) -> Demonstration:
    """Simulate the nominal from ``xi(x0)`` under ``v`` exactly and check it (module docstring).

    Args:
        scenario: the task.
        loop: the exact closed loop with the collision check's sub-samples, or None for
            :func:`~ej_gym.model.simulate.closed_loop` of the scenario's design with
            :data:`DEFAULT_CHECK_SUBSTEPS`.
        x0: (4N,) initial state.
        v: (steps, N) input per control period, rad/s^4.
        stats: the demonstrator's statistics; ``min_clearance`` (m), ``final_goal_margin``,
            ``peak_action`` and (``certify``) ``delta`` are added, and the returned
            demonstration carries a copy.
        certify: also require a valid certificate (``certify_samples`` geometry sub-samples per
            period: the single ball first, the box only when the ball proves nothing).
        certify_samples: the certificate's sub-samples per period.
        check_action: require ``|v| <= action_scale`` (:func:`check_signal`).

    Returns:
        The :class:`~ej_gym.demonstrators.protocol.Demonstration` with its nominal at the control
        periods.

    Raises:
        DemonstrationFailure: the first check that fails, with the reason.
        ValueError: ``x0`` of the wrong shape or not finite.
    """
    from ej_gym.model.simulate import closed_loop

    sc = scenario
    n = sc.n_links
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"check_nominal: x0 must be a finite ({4 * n},) state, got {x0.shape}")
    stats = {} if stats is None else stats
    stats["peak_action"] = check_signal(sc, v, check_action=check_action)
    v = np.asarray(v, dtype=np.float64)
    if loop is None:
        loop = closed_loop(sc.design, sc.control_period, DEFAULT_CHECK_SUBSTEPS)
    xi = loop.rollout(sc.dynamics.xi(x0), v)
    q = xi[:, :n]
    clear = sc.world.link_clearances(sc.joint_positions(q), sc.link_half_widths)
    min_clear = float(np.min(clear))
    margin = float(sc.goal_margin(q[-1]))
    stats.update(min_clearance=min_clear, final_goal_margin=margin)
    if not min_clear > 0.0:
        k = int(np.argmin(np.min(clear, axis=1)))
        raise DemonstrationFailure(
            f"nominal collides at t = {k * sc.control_period / loop.substeps:.3f} s "
            f"(clearance {min_clear:.4g} m)"
        )
    if not margin > 0.0:
        raise DemonstrationFailure(f"nominal ends outside Goal (goal margin {margin:.4g})")
    trajectory = xi[:: loop.substeps]
    if certify:
        from ej_gym.certificates.rollout import certify_rollout

        # the single ball first (it costs a fraction of the box); the box only when the ball
        # proves nothing: the same nominals pass as with the full certificate
        cert = certify_rollout(
            sc, x0, v, trajectory=trajectory, samples_per_period=int(certify_samples), box=False
        )
        if not cert.valid:
            cert = certify_rollout(
                sc, x0, v, trajectory=trajectory, samples_per_period=int(certify_samples)
            )
        stats["delta"] = float(cert.delta)
        if not cert.valid:
            raise DemonstrationFailure(
                f"nominal valid but not certified (delta = 0 with {certify_samples} samples per "
                "period: the bound on the motion between samples exceeds the clearance)"
            )
    out = {k: (float(val) if isinstance(val, np.floating) else val) for k, val in stats.items()}
    return Demonstration(x0, v, trajectory, out)
