"""The robust box certificate of one rollout: the Init-slice box proven for every plant of an
uncertainty box and within the motors' torque limits (docs/theory.md#robust-tube).

The proof has two parts, each sound on its own:

1. The robust tube (:func:`~ej_gym.certificates.robust_tube.robust_tube`) for a candidate box
   ``B_c`` of starts: a bound ``F`` on how far the model error alone moves each joint angle on
   each control period, valid for every start in ``B_c`` and every plant of the box, and a
   bound of the commanded torque over the tube, checked against the limits.
2. The box program of :func:`~ej_gym.certificates.box.certify_box` with every row's angle
   deviation raised by ``F`` (on the window of a sub-sample the larger of the periods it meets)
   and the box capped at ``B_c``: every box it proves lies in ``B_c``, so part 1 holds for it,
   and a start in it deviates from the nominal by at most the model's own exact tube plus ``F``:
   the rows then prove the same claim as for the model (clear of every obstacle up to the
   arrival time, in the Goal at it).

``B_c`` starts as the model's own box (the robust box can only be smaller) and is halved while
part 1 fails (the torque in the tube grows with the box, and so does the model error's
enclosure), :data:`HALVINGS` times at most; after a halving the candidate between the last two
is tried once too, and the larger proven box kept.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ej_gym.certificates.box import BoxCertificate, certify_box
from ej_gym.certificates.enclosure import off_slice_tolerance
from ej_gym.certificates.robust_tube import RobustTube, robust_tube
from ej_gym.model.interval_dynamics import IntervalModel
from ej_gym.model.linear import LinearDesign
from ej_gym.model.uncertainty import ModelUncertainty
from ej_gym.task.scenario import Scenario

__all__ = [
    "HALVINGS",
    "NominalRollout",
    "certify_robust_box",
    "nominal_torque_excess",
    "window_inflation",
]

HALVINGS = 4
"""How many times the candidate box is halved before the robust certificate gives up."""


def window_inflation(forced: np.ndarray, samples_per_period: int, m_all: int) -> np.ndarray:
    """(M, N) the forced deviation on the window ``[t_m - h/2, t_m + h/2]`` of each sub-sample
    ``m < m_all``: the largest of the (P, N) per-period bounds ``forced`` over the periods the
    window meets (``h = dt / S``); ``inf`` beyond the tube's horizon."""
    s = int(samples_per_period)
    p = forced.shape[0]
    m = np.arange(m_all)
    first = np.floor((m - 0.5) / s).astype(np.int64)
    last = np.floor((m + 0.5) / s).astype(np.int64)
    first = np.clip(first, 0, None)
    out = np.full((m_all, forced.shape[1]), np.inf)
    ok = last < p
    out[ok] = np.maximum(forced[first[ok]], forced[np.minimum(last[ok], p - 1)])
    return out


class NominalRollout(NamedTuple):
    """The model's exact nominal of a rollout, as
    :func:`~ej_gym.certificates.rollout.certify_rollout` computed it.

    Attributes:
        x0, xi0, v: the start state (4N,), its linear coordinates (4N,) and the signal (T, N).
        xi, times: (M, 4N) the exact nominal at the sub-samples and their times, s.
        clearance, goal_margin: the nominal's exact clearances (M, N), m, and Goal margins (M,).
        admissible: (M,) bool, the admissible arrival sub-samples.
    """

    x0: np.ndarray
    xi0: np.ndarray
    v: np.ndarray
    xi: np.ndarray
    times: np.ndarray
    clearance: np.ndarray
    goal_margin: np.ndarray
    admissible: np.ndarray


def certify_robust_box(
    scenario: Scenario,
    design: LinearDesign,
    nominal: NominalRollout,
    nominal_box: BoxCertificate | None,
    *,
    uncertainty: ModelUncertainty | None,
    torque_limits: Any,
    samples_per_period: int,
    epsilon: float,
) -> Any:
    """The robust :class:`~ej_gym.certificates.rollout.Certificate` of the rollout (see the module
    docstring); called by :func:`~ej_gym.certificates.rollout.certify_rollout`.

    Args:
        scenario, design: the task and the linear design.
        nominal: the model's exact nominal of the rollout.
        nominal_box: the model's own box certificate (the first candidate), or None.
        uncertainty: the plants, or None (the exact model).
        torque_limits: (N,) N m, or None.
        samples_per_period, epsilon: as for the model's certificate.

    Returns:
        The certificate; ``valid`` when a robust box is proven, ``robust_reason`` why not.
    """
    x0, xi0, v, xi, times, clearance, goal_margin, admissible = nominal
    from ej_gym.certificates.rollout import Certificate

    n = scenario.n_links
    s = int(samples_per_period)
    dt = scenario.control_period
    limits = None
    if torque_limits is not None:
        limits = np.broadcast_to(np.asarray(torque_limits, dtype=np.float64), (n,)).copy()
        if not np.all(np.isfinite(limits)) or np.any(limits <= 0):
            raise ValueError(f"certify_rollout: torque_limits must be > 0 (N m), got {limits}")
    if uncertainty is not None:
        if not isinstance(uncertainty, ModelUncertainty):
            raise ValueError("certify_rollout: uncertainty must be a ModelUncertainty")
        if uncertainty.n_links != n:
            raise ValueError(
                f"certify_rollout: uncertainty for {uncertainty.n_links} links, scenario {n}"
            )
    assumptions = {
        "model": "uncertain" if uncertainty is not None and not uncertainty.is_exact else "exact",
        "uncertainty": None if uncertainty is None else uncertainty.to_dict(),
        "torque_limits": None if limits is None else limits.tolist(),
    }
    plants = None
    if uncertainty is not None and not uncertainty.is_exact:
        plants = IntervalModel.from_parameters(scenario.arm, dict(uncertainty.relative))
    nominal_model = IntervalModel.from_parameters(scenario.arm)
    tol = off_slice_tolerance(scenario)  # (3,): |dq|, |ddq|, |dddq| off the slice

    def result(box: BoxCertificate | None, tube: RobustTube | None, reason: str | None) -> Any:
        if box is None or box.box is None:
            box = BoxCertificate(None, None, None, None, -1, 0)
        proven = box.box is not None
        return Certificate(
            valid=proven, delta=0.0, delta_goal=0.0, delta_unsafe=0.0,
            goal_time=_goal_time(goal_margin, times), arrival_time=None, binding=None,
            binding_time=None, binding_link=-1, deltas=None, design=design,
            design_fingerprint=design.fingerprint(), x0=x0, xi0=xi0, v=v, dt=dt, times=times,
            nominal_xi=xi, clearance=clearance, goal_margin=goal_margin, samples_per_period=s,
            epsilon=float(epsilon), box=box.box, box_arrival_time=box.arrival_time,
            box_binding=box.binding, box_binding_time=box.binding_time,
            box_binding_link=box.binding_link, off_slice=tol if proven else None,
            assumptions=assumptions,
            torque_bound=None if tube is None or tube.torque is None else tube.torque.max(axis=0),
            robust_reason=None if proven else reason,
        )  # fmt: skip

    if nominal_box is None or nominal_box.box is None:
        return result(None, None, "the model itself certifies no box (the nominal fails)")
    if limits is not None:
        over = nominal_torque_excess(scenario, design, xi, v, s, limits)
        if over is not None:
            return result(None, None, over)
    cand = np.flatnonzero(admissible)
    horizon = min(v.shape[0], math.ceil((int(cand[-1]) + 0.5) / s))
    velocity = bool(scenario.init.has_velocity)
    blocks0 = xi[0].reshape(4, n).T  # (N, 4): the start's (q, dq, ddq, dddq)
    centre = -blocks0.copy()
    centre[:, 0] = 0.0
    if velocity:
        centre[:, 1] = 0.0
    candidate = np.asarray(nominal_box.box, dtype=np.float64).copy()

    def attempt(cand_box: np.ndarray) -> tuple[BoxCertificate | None, RobustTube, str | None]:
        radius = np.empty((n, 4))
        radius[:, 1:] = tol
        radius[:, 0] = cand_box[:n]
        if velocity:
            radius[:, 1] = cand_box[n:]
        tube = robust_tube(
            design, nominal_model, plants, xi, v, dt, s, centre, radius, horizon, limits
        )
        if not tube.ok:
            return None, tube, tube.reason
        extra = window_inflation(tube.forced, s, xi.shape[0])
        ok = admissible & np.all(np.isfinite(extra), axis=1)
        box = certify_box(
            scenario, design, xi, v, samples_per_period=s, goal_ok=ok, epsilon=epsilon,
            inflation=np.where(np.isfinite(extra), extra, 0.0), max_box=cand_box, off_slice=tol,
        )  # fmt: skip
        if box.box is not None and np.any(box.box > 0):
            return box, tube, None
        return None, tube, "the box program proves no box with the model error's deviation"

    reason = None
    tube = None
    for halvings in range(HALVINGS + 1):
        box, tube, reason = attempt(candidate)
        if box is not None:
            if halvings:  # between the candidate that failed and this one
                wider, wider_tube, _ = attempt(candidate * math.sqrt(2.0))
                if wider is not None and _log_volume(wider) > _log_volume(box):
                    return result(wider, wider_tube, None)
            return result(box, tube, None)
        candidate = 0.5 * candidate
    return result(None, tube, reason)


def nominal_torque_excess(
    scenario: Scenario,
    design: LinearDesign,
    xi: np.ndarray,
    v: np.ndarray,
    samples_per_period: int,
    limits: np.ndarray,
) -> str | None:
    """Why the nominal itself breaks a torque limit, or None.

    The torque the controller commands along the nominal, ``u = kappa(x) + lambda(x) w`` with
    ``w = K xi + v_k``, evaluated at every sub-sample of period ``k`` (its start included): a
    sample at or above a limit is a state of the nominal, which every set contains, so no robust
    certificate can exist and the demonstration is refused. No sample above a limit proves
    nothing (the tube's bound is the proof).

    Args:
        scenario, design: the rollout's.
        xi: (M, 4N) the nominal at the sub-samples.
        v: (steps, N) the signal, rad/s^4.
        samples_per_period: sub-samples per control period.
        limits: (N,) N m.

    Returns:
        ``"the nominal commands ... N m at link j (t = ... s), above its limit ... N m (by ... %)"``
        for the sample that exceeds its limit by the largest ratio, or None.
    """
    s = int(samples_per_period)
    steps = v.shape[0]
    m = min(xi.shape[0], steps * s)
    rows = xi[:m]
    period = np.arange(m) // s
    w = design.feedback(rows, v[period])
    arm = scenario.dynamics
    u = np.abs(arm.linearizing_torque(arm.state_from_xi(rows), w))
    ratio = u / limits[None]
    i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[i, j] < 1.0:
        return None
    t = i * scenario.control_period / s
    return (
        f"the torque limit of link {j + 1} binds on the nominal itself: it commands "
        f"{u[i, j]:.4g} N m at t = {t:.3f} s, above the limit {limits[j]:.4g} N m "
        f"(by {100.0 * (ratio[i, j] - 1.0):.3g} %)"
    )


def _log_volume(box: BoxCertificate) -> float:
    """The log-volume of a proven box's positive half-widths."""
    half = np.asarray(box.box, dtype=np.float64)
    return float(np.sum(np.log(half[half > 0])))


def _goal_time(margin: np.ndarray, times: np.ndarray) -> float | None:
    in_goal = margin >= 0.0
    return float(times[np.argmax(in_goal)]) if np.any(in_goal) else None
