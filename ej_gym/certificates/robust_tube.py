"""The robust tube: a proven bound on how far every plant of an uncertainty box and every start
in a candidate box leave a nominal, and on the torque the controller commands in it
(docs/theory.md#robust-tube).

The controller keeps its nominal model: it measures ``x``, computes ``xi_hat = T_hat(x)`` and
applies the linearizing torque of ``w = K xi_hat + v``. On a plant with other parameters the error
``e = xi_hat - xi_nom`` obeys ``e_j' = Acl_j e_j + Delta_j(t)`` per joint, ``Delta`` the model error
(:func:`~ej_gym.model.interval_dynamics.model_error_enclosure`, docs/theory.md#model-error;
``Delta = 0`` for the exact model). :func:`robust_tube` bounds, per control period, the supremum of
``|Phi|`` (R1), the homogeneous part of ``e`` from the start box (R2) and its forced part from
``Delta`` (R3); proves by a first-exit argument that no trajectory leaves the tube (R4),
docs/theory.md#first-exit; and bounds the commanded torque over the tube
(:func:`~ej_gym.model.interval_dynamics.torque_enclosure`) strictly within the limits (R5),
docs/theory.md#torque-limits. Every bound holds in continuous time, for every start of the box and
every plant; ``expm`` is trusted, every sum of nonnegative terms is rounded up and the comparisons
of (R4) and (R5) are strict.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from ej_gym.model.interval_dynamics import (
    IntervalModel,
    WindowBox,
    model_error_enclosure,
    torque_enclosure,
)
from ej_gym.model.intervals import Interval
from ej_gym.model.linear import LinearDesign

__all__ = ["RobustTube", "robust_tube", "scaled_growth", "sup_transition"]

_U = 2.0**-53
_SAMPLES = 32  # points per period of the sup of |Phi| (R1)
_GROW = 1.25  # a candidate that fails grows by this over the computed bound
_ITERATIONS = 12
_E_INFLATE = 1e-6
WINDOWS = 2
"""Windows per control period the model error and the torque are bounded on (the nominal's
range on a window of ``dt / WINDOWS``); fewer when the sub-samples do not divide into them."""


class RobustTube(NamedTuple):
    """What :func:`robust_tube` proves.

    Attributes:
        ok: whether the tube is proven (and the torque within the limits) up to the horizon.
        reason: why not (None when ok).
        bound: (P, N, 4) the proven bound ``W'`` on ``|xi_hat - xi_nom|`` per period, joint and
            row (``q, dq, ddq, dddq``); the last candidate when not ok.
        forced: (P, N) its forced part in the ``q`` row, rad: how far the model error alone moves
            the joint angle (0 for the exact model).
        torque: (P, N) a bound of ``|u|`` over each period's tube, N m (None without limits).
        binding: ``(period, link)`` (0-based) where the torque comes closest to its limit
            (its ratio to the limit largest), or None.
        iterations: candidates tried.
    """

    ok: bool
    reason: str | None
    bound: np.ndarray
    forced: np.ndarray
    torque: np.ndarray | None
    binding: tuple[int, int] | None
    iterations: int


def scaled_growth(acl: np.ndarray, s: float) -> np.ndarray:
    """``E >= |expm(Acl tau) - I|`` elementwise for ``0 <= tau <= s``, per joint (N, 4, 4): the
    smaller of the bound in the original coordinates and the one in the scaled coordinates
    ``D^-1 xi`` with ``D = diag(1, rho, rho^2, rho^3)``, ``rho`` the largest pole modulus
    (both valid; (R1) of docs/theory.md#first-exit), inflated by a relative 1e-6."""
    out = np.empty_like(acl)
    for j, a in enumerate(acl):
        rho = max(1.0, float(np.max(np.abs(np.linalg.eigvals(a)))))
        d = rho ** np.arange(4.0)
        scaled = np.abs(a) * d[None, :] / d[:, None]  # |D^-1 A D|
        e_scaled = (scipy.linalg.expm(scaled * s) - np.eye(4)) * d[:, None] / d[None, :]
        with np.errstate(over="ignore", invalid="ignore"):
            e_plain = scipy.linalg.expm(np.abs(a) * s) - np.eye(4)
        e_plain = np.where(np.isfinite(e_plain), e_plain, np.inf)
        out[j] = np.maximum(np.minimum(e_scaled, e_plain), 0.0) * (1.0 + _E_INFLATE)
    return out


def sup_transition(design: LinearDesign, dt: float) -> np.ndarray:
    """``S_0 >= sup_{0 <= tau <= dt} |Phi_j(tau)|`` elementwise, (N, 4, 4) ((R1))."""
    taus = dt * np.arange(_SAMPLES + 1) / _SAMPLES
    phis = design.discretize(taus)[0]  # (L + 1, N, 4, 4)
    grow = np.eye(4) + scaled_growth(np.asarray(design.closed_loop_matrices), dt / _SAMPLES)
    bound = np.einsum("nab,lnbc->lnac", grow, np.abs(phis))  # (I + E) |Phi(tau_i)|
    return np.max(bound, axis=0) * (1.0 + 8 * _U)


def _sum_up(x: np.ndarray, axis: int) -> np.ndarray:
    """An upper bound of the exact sum of nonnegative ``x`` over ``axis``."""
    n = x.shape[axis]
    return np.sum(x, axis=axis) * (1.0 + 2.0 * (n + 4) * _U) + 2.0**-1070


def _matvec_up(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """An upper bound of ``a @ x`` for nonnegative (..., 4, 4) ``a`` and (..., 4) ``x``."""
    return _sum_up(a * x[..., None, :], -1)


def robust_tube(
    design: LinearDesign,
    nominal: IntervalModel,
    plants: IntervalModel | None,
    xi_sub: np.ndarray,
    v: np.ndarray,
    dt: float,
    samples_per_period: int,
    start_centre: np.ndarray,
    start_radius: np.ndarray,
    horizon: int,
    torque_limits: np.ndarray | None = None,
) -> RobustTube:
    """Prove the tube of docs/theory.md#first-exit up to period ``horizon`` (exclusive).

    Args:
        design: the linear design (``K``, ``Acl``).
        nominal: the controller's model (exact constants).
        plants: the box of plants (None: the exact model, ``Delta = 0``).
        xi_sub: (P S + 1, 4N) the nominal ``xi`` at the sub-samples ``m dt / S``, flat layout.
        v: (P, N) the signal, rad/s^4.
        dt: the control period, s.
        samples_per_period: ``S``, the sub-samples of ``xi_sub`` per period: the model error
            and the torque are bounded on :data:`WINDOWS` windows of each period (when ``S`` is
            a multiple of it, else on ``S``), the nominal's range on a window that many times
            smaller than on the period, and taken as their largest over them.
        start_centre: (N, 4) ``c0``, the start box's centre offset from the nominal's start per
            joint and row (``e(0) - c0`` bounded by ``start_radius``).
        start_radius: (N, 4) ``r0`` >= 0.
        horizon: the number of periods the claim needs (at most P).
        torque_limits: (N,) N m, or None (no torque check).

    Returns:
        A :class:`RobustTube`.
    """
    n = design.n_links
    p = min(int(horizon), v.shape[0])
    acl = np.asarray(design.closed_loop_matrices)
    k_gain = np.asarray(design.K)
    phi = design.discretize(dt * np.arange(p + 1))[0]  # (P + 1, N, 4, 4)
    absphi = np.abs(phi)
    s0 = sup_transition(design, dt)  # (N, 4, 4)
    s_k = np.einsum("nab,knbc->knac", s0, absphi) * (1.0 + 8 * _U)  # (P + 1, N, 4, 4)
    lag = np.empty_like(s_k)
    lag[0] = s0
    lag[1:] = np.maximum(s_k[:-1], s_k[1:])
    # (R2) homogeneous part per period
    c0 = np.asarray(start_centre, dtype=np.float64)
    r0 = np.asarray(start_radius, dtype=np.float64)
    # |fl(Phi c0)| plus the rounding of its 4-term sums, gamma_4 |Phi| |c0|
    pc = np.abs(np.einsum("knab,nb->kna", phi[:p], c0)) + 16 * _U * _matvec_up(
        absphi[:p], np.broadcast_to(np.abs(c0), (p, n, 4))
    )
    pr = _matvec_up(absphi[:p], np.broadcast_to(r0, (p, n, 4)))
    hom = _matvec_up(np.broadcast_to(s0, (p, n, 4, 4)), pc + pr)
    # the nominal's range on each window (R4): y = xi' obeys y' = Acl y inside a period
    given = int(samples_per_period)
    s = WINDOWS if given % WINDOWS == 0 else given  # windows per period: every k-th sub-sample
    xi_sub = xi_sub[:: given // s]
    hw = dt / s
    s0w = sup_transition(design, hw)
    mw = p * s
    blocks = xi_sub[: mw + 1].reshape(mw + 1, 4, n).transpose(0, 2, 1)  # (M + 1, N, 4)
    vw = np.repeat(v[:p], s, axis=0)  # (M, N): each window's v
    y = np.einsum("nab,knb->kna", acl, blocks[:mw])
    y[..., 3] += vw
    y_err = 16 * _U * (_matvec_up(np.abs(acl)[None], np.abs(blocks[:mw])) + np.abs(y))
    y_err[..., 3] += 16 * _U * np.abs(vw)
    spread = hw * _matvec_up(np.broadcast_to(s0w, (mw, n, 4, 4)), np.abs(y) + y_err)
    centre = blocks[:mw]
    torque_lim = None if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)

    def tube_boxes(width: np.ndarray) -> tuple[WindowBox, Interval]:
        """The windows' boxes: the nominal's range widened by its period's tube ``width``."""
        rad = spread + np.repeat(width, s, axis=0)  # (M, N, 4)
        flat_mid = centre.transpose(0, 2, 1).reshape(mw, 4 * n)
        flat_rad = (rad * (1.0 + 4 * _U)).transpose(0, 2, 1).reshape(mw, 4 * n)
        box = WindowBox.from_flat(Interval(flat_mid, flat_rad), n)
        kx = np.einsum("nc,knc->kn", k_gain, centre) + vw
        kr = _sum_up(np.abs(k_gain)[None] * rad, -1) + 4 * _U * _sum_up(
            np.abs(k_gain)[None] * np.abs(centre), -1
        )
        return box, Interval(kx, kr + 2.0 * _U * np.abs(kx))

    def per_period(x: np.ndarray) -> np.ndarray:
        """(M, ...) window values -> (P, ...) their largest over each period's windows."""
        return x.reshape(p, s, *x.shape[1:]).max(axis=1)

    def forced_of(dbar: np.ndarray) -> np.ndarray:
        out = np.zeros((p, n, 4))
        for i in range(p):  # lag i: period m gets B_i Dbar_{m - i}
            out[i:] += _matvec_up(np.broadcast_to(lag[i], (p - i, n, 4, 4)), dbar[: p - i])
        return out * (dt * (1.0 + 2.0 * (p + 8) * _U))

    width = hom * (1.0 + 1e-3) + 1e-300
    forced = np.zeros((p, n, 4))
    bound = hom
    ok, reason, tries = plants is None, None, 0
    if plants is not None:
        for tries in range(1, _ITERATIONS + 1):  # noqa: B007 - reported
            box, w = tube_boxes(width)
            try:
                d2, d3, d4 = model_error_enclosure(nominal, plants, box, w)
            except ValueError as exc:
                reason = f"the model error cannot be bounded on the tube ({exc})"
                break
            dbar = per_period(np.stack([np.zeros((mw, n)), d2.mag, d3.mag, d4.mag], axis=-1))
            if not np.all(np.isfinite(dbar)):
                reason = "the model error bound overflows on the tube"
                break
            forced = forced_of(dbar)
            bound = hom + forced
            if np.all(bound < width):
                ok = True
                break
            width = np.maximum(width, bound * _GROW)
            if not np.all(np.isfinite(width)) or np.max(width[..., 0]) > np.pi:
                reason = "the tube grows beyond pi rad: the model error is not absorbed"
                break
        else:
            reason = f"the tube did not close in {_ITERATIONS} candidates"
    torque = None
    binding = None
    if ok and torque_lim is not None:
        box, w = tube_boxes(bound)
        u = torque_enclosure(nominal, box, w)
        torque = per_period(u.mag)
        ratio = torque / torque_lim[None]
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        binding = (int(k), int(j))
        if not np.all(torque < torque_lim[None]):
            ok = False
            reason = (
                f"the torque limit of link {j + 1} binds at t = {k * dt:.3f} s "
                f"(|u| up to {torque[k, j]:.4g} N m > {torque_lim[j]:.4g} N m)"
            )
    return RobustTube(ok, reason, bound, forced[..., 0], torque, binding, tries)
