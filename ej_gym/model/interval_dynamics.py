"""The arm's closed-form dynamics in rigorous interval arithmetic (:mod:`ej_gym.model.intervals`),
over boxes of linear coordinates and of parameters: what a certificate needs to bound the
commanded torque and the model error over a tube (docs/theory.md#robust-tube).

Everything is evaluated on batches of *windows*: intervals of shape (W, N) for the linear
coordinates ``q, dq, ddq, dddq`` (their ranges over a window of time and a tube) and for ``w``,
with parameters given as an :class:`IntervalModel` (exact for the controller's model, a box for
the plant's). The formulas are those of :mod:`ej_gym.model.arm_kernels` (docs/theory.md#model):
with absolute angles ``phi = S q`` and ``Delta_ab = phi_a - phi_b`` (computed as the sum of
``q`` over ``(b, a]``, so that its interval is not the difference of two wider ones),
``M = S^T (D cos Delta + diag d) S``, ``eta = S^T (D sin Delta (phi')^2 + grav G cos phi)``, and
their total time derivatives along the motion, all polynomial in the linear coordinates and in
``cos``, ``sin`` of the angles: no solve is needed for the torque
(:func:`torque_enclosure`); the model error (:func:`model_error_enclosure`) needs two solves with
the interval mass matrix (:func:`~ej_gym.model.intervals.solve_enclosure`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ej_gym.model.intervals import Interval, matvec, solve_enclosure
from ej_gym.model.params import ArmParameters

__all__ = [
    "ArmTerms",
    "IntervalModel",
    "WindowBox",
    "arm_terms",
    "model_error_enclosure",
    "torque_enclosure",
]


@dataclasses.dataclass(frozen=True)
class IntervalModel:
    """The constants of the closed form (:func:`ej_gym.model.dynamics.model_constants`) as
    intervals: ``D`` (N, N), ``d``, ``G``, ``ke``, ``fq``, ``fth``, ``jr`` (N,), ``grav`` (a
    float: gravity is known exactly)."""

    D: Interval
    d: Interval
    G: Interval
    grav: float
    ke: Interval
    fq: Interval
    fth: Interval
    jr: Interval

    @property
    def n_links(self) -> int:
        """Number of links N."""
        return int(self.d.shape[0])

    @classmethod
    def from_parameters(
        cls, params: ArmParameters, relative: dict[str, np.ndarray] | None = None
    ) -> IntervalModel:
        """The constants of ``params``, or of every arm whose parameters lie within the relative
        bounds ``relative`` (field name of :class:`~ej_gym.model.params.ArmParameters` ->
        (N,) relative errors in ``[0, 1)``; fields not named are exact).

        ``D = sum_bodies m L L^T``, ``G = sum_bodies m L`` (lever ``L_a = l_a`` before the body,
        ``c_k`` on its own link), ``d_k = I_k + Jm_{k+1}``, ``jr = Jm r^2``, evaluated in interval
        arithmetic from the parameter intervals (the link lengths and gear ratios exact).
        """
        rel = relative or {}

        def field(name: str) -> Interval:
            value = np.asarray(getattr(params, name), dtype=np.float64)
            eps = np.asarray(rel.get(name, 0.0), dtype=np.float64)
            return Interval(value, np.abs(value) * eps * (1.0 + 2.0**-50))

        n = params.n_links
        lengths = np.asarray(params.link_lengths, dtype=np.float64)
        masses, coms = field("link_masses"), field("link_coms")
        motor_masses = field("motor_masses")
        d_mid = np.zeros((n, n))
        big_d = Interval(d_mid)
        g_vec = Interval(np.zeros(n))
        for k in range(n):  # links
            lever = Interval(np.concatenate([lengths[:k], [0.0], np.zeros(n - k - 1)]))
            onehot = np.zeros(n)
            onehot[k] = 1.0
            lever = lever + coms[k] * Interval(onehot)
            outer = Interval(lever.mid[:, None], lever.rad[:, None]) * Interval(
                lever.mid[None, :], lever.rad[None, :]
            )
            big_d = big_d + masses[k] * outer
            g_vec = g_vec + masses[k] * lever
        for j in range(1, n):  # motors carried by link j - 1 (0-based)
            lever_m = np.zeros(n)
            lever_m[:j] = lengths[:j]
            big_d = big_d + motor_masses[j] * Interval(np.outer(lever_m, lever_m))
            g_vec = g_vec + motor_masses[j] * Interval(lever_m)
        motor_inertias = field("motor_inertias")
        rot = field("link_inertias")
        shifted = Interval(
            np.concatenate([motor_inertias.mid[1:], [0.0]]),
            np.concatenate([motor_inertias.rad[1:], [0.0]]),
        )
        gear2 = np.asarray(params.gear_ratios, dtype=np.float64) ** 2
        return cls(
            D=big_d,
            d=rot + shifted,
            G=g_vec,
            grav=float(params.gravity),
            ke=field("stiffness"),
            fq=field("link_damping"),
            fth=field("motor_damping"),
            jr=motor_inertias * Interval(gear2, gear2 * 2.0**-52),
        )

    def minus(self, other: IntervalModel) -> IntervalModel:
        """The differences of the constants (``self - other``), gravity taken from ``self``."""
        return IntervalModel(
            self.D - other.D, self.d - other.d, self.G - other.G, self.grav,
            self.ke - other.ke, self.fq - other.fq, self.fth - other.fth, self.jr - other.jr,
        )  # fmt: skip


@dataclasses.dataclass(frozen=True)
class WindowBox:
    """The linear coordinates over a batch of windows, each (W, N): ``q``, ``dq``, ``ddq``,
    ``dddq`` (rad, rad/s, rad/s^2, rad/s^3)."""

    q: Interval
    dq: Interval
    ddq: Interval
    dddq: Interval

    @classmethod
    def from_flat(cls, xi: Interval, n: int) -> WindowBox:
        """From intervals (W, 4N) in the flat layout ``[q, dq, ddq, dddq]``."""
        return cls(xi[:, :n], xi[:, n : 2 * n], xi[:, 2 * n : 3 * n], xi[:, 3 * n :])


def _pairwise(x: Interval) -> Interval:
    """``P_ab = sum_{k in (b, a]} x_k`` for ``a >= b`` and ``-P_ba`` below (W, N, N): the
    difference of running sums of ``x`` (W, N), with the radius of exactly the terms summed."""
    n = x.shape[-1]
    cm = np.cumsum(x.mid, axis=-1)
    mid = cm[..., :, None] - cm[..., None, :]
    cr = np.cumsum(x.rad, axis=-1)
    ca = np.cumsum(np.abs(x.mid), axis=-1)
    span_r = np.abs(cr[..., :, None] - cr[..., None, :])
    span_a = np.abs(ca[..., :, None] - ca[..., None, :])
    # each running sum is within gamma_n of its terms' magnitudes, and so is their difference
    g = 4.0 * n * 2.0**-53
    rad = (span_r + g * (ca[..., :, None] + ca[..., None, :]) + span_a * g) * (1.0 + g)
    return Interval(mid, rad * (1.0 + 2.0**-48) + 2.0**-1060)


def _rows(x: Interval) -> Interval:
    """(W, N) -> (W, N, 1)."""
    return Interval._make(x.mid[..., :, None], x.rad[..., :, None])


def _cols(x: Interval) -> Interval:
    """(W, N) -> (W, 1, N)."""
    return Interval._make(x.mid[..., None, :], x.rad[..., None, :])


def _sym_times(mat: Interval, vec: Interval) -> Interval:
    """``S^T mat S vec`` for the (W, N, N) matrix ``mat`` in phi coordinates."""
    return matvec(mat, vec.cumsum(-1)).rev_cumsum(-1)


@dataclasses.dataclass(frozen=True)
class ArmTerms:
    """The closed form's pieces over a batch of windows (phi coordinates where named so):
    ``cos_phi``, ``sin_phi`` (W, N), ``DC = D cos Delta``, ``DS = D sin Delta`` (W, N, N),
    ``w1 = S dq``, ``w2 = S ddq``, ``w3 = S dddq`` (W, N) and the pairwise differences
    ``d1_ab = w1_a - w1_b``, ``d2_ab = w2_a - w2_b`` (W, N, N)."""

    cos_phi: Interval
    sin_phi: Interval
    dc: Interval
    ds: Interval
    w1: Interval
    w2: Interval
    w3: Interval
    d1: Interval
    d2: Interval


def arm_terms(model: IntervalModel, box: WindowBox) -> ArmTerms:
    """The angle functions and the phi-coordinate matrices of ``model`` over the windows."""
    phi = box.q.cumsum(-1)
    delta = _pairwise(box.q)
    dmat = Interval._make(model.D.mid[None], model.D.rad[None])
    return ArmTerms(
        cos_phi=phi.cos(),
        sin_phi=phi.sin(),
        dc=dmat * delta.cos(),
        ds=dmat * delta.sin(),
        w1=box.dq.cumsum(-1),
        w2=box.ddq.cumsum(-1),
        w3=box.dddq.cumsum(-1),
        d1=_pairwise(box.dq),
        d2=_pairwise(box.ddq),
    )


def _mass_times(model: IntervalModel, t: ArmTerms, vec: Interval) -> Interval:
    """``M vec = S^T (DC + diag d) S vec``."""
    sv = vec.cumsum(-1)
    return (matvec(t.dc, sv) + model.d * sv).rev_cumsum(-1)


def _h0(model: IntervalModel, t: ArmTerms) -> Interval:
    """``DS w1^2 + grav G cos phi`` (phi coordinates): ``eta = S^T h0``."""
    out = matvec(t.ds, t.w1.square())
    if model.grav != 0.0:
        out = out + (model.G * model.grav) * t.cos_phi
    return out


def _h1(model: IntervalModel, t: ArmTerms) -> Interval:
    """``Mphi' w2 + d/dt h0`` (phi coordinates; ``arm_kernels._pass1``)."""
    w1b, w2b = _cols(t.w1), _cols(t.w2)
    terms = t.ds * (2.0 * w1b * w2b - t.d1 * w2b) + t.dc * (t.d1 * w1b.square())
    out = terms.sum(-1)
    if model.grav != 0.0:
        out = out - (model.G * model.grav) * t.sin_phi * t.w1
    return out


def _h2(model: IntervalModel, t: ArmTerms) -> Interval:
    """``2 Mphi' w3 + Mphi'' w2 + d^2/dt^2 h0`` (phi coordinates; ``arm_kernels._pass2``)."""
    wb1, wb2, wb3 = _cols(t.w1), _cols(t.w2), _cols(t.w3)
    dc, ds, d1, d2 = t.dc, t.ds, t.d1, t.d2
    d1sq = d1.square()
    terms = (
        -2.0 * (ds * d1 * wb3)
        - (dc * d1sq + ds * d2) * wb2
        + (dc * d2 - ds * d1sq) * wb1.square()
        + 4.0 * (dc * d1 * wb1 * wb2)
        + ds * (2.0 * wb2.square() + 2.0 * (wb1 * wb3))
    )
    out = terms.sum(-1)
    if model.grav != 0.0:
        out = out - (model.G * model.grav) * (t.cos_phi * t.w1.square() + t.sin_phi * t.w2)
    return out


def _dh1(
    model: IntervalModel, t: ArmTerms, dw1: Interval, dw2: Interval, dd1: Interval
) -> Interval:
    """The directional derivative of :func:`_h1` in ``(w1, w2)`` along ``(dw1, dw2)`` (angles
    held), ``dd1_ab = dw1_a - dw1_b``."""
    w1b, w2b, dw1b, dw2b = _cols(t.w1), _cols(t.w2), _cols(dw1), _cols(dw2)
    terms = t.ds * (2.0 * (dw1b * w2b) + 2.0 * (w1b * dw2b) - dd1 * w2b - t.d1 * dw2b) + t.dc * (
        dd1 * w1b.square() + 2.0 * (t.d1 * w1b * dw1b)
    )
    out = terms.sum(-1)
    if model.grav != 0.0:
        out = out - (model.G * model.grav) * t.sin_phi * dw1
    return out


def spring_torque(model: IntervalModel, t: ArmTerms, box: WindowBox) -> Interval:
    """``Ke (theta - q) = M ddq + eta + Fq dq`` (N m): the spring torque of the states whose
    linear coordinates (under ``model``) lie in the windows."""
    return _mass_times(model, t, box.ddq) + _h0(model, t).rev_cumsum(-1) + model.fq * box.dq


def motor_speed_offset(model: IntervalModel, t: ArmTerms, box: WindowBox) -> Interval:
    """``theta' - dq = Ke^-1 (M dddq + S^T h1 + Fq ddq)`` (rad/s)."""
    inner = _mass_times(model, t, box.dddq) + _h1(model, t).rev_cumsum(-1) + model.fq * box.ddq
    return inner / model.ke


def torque_enclosure(model: IntervalModel, box: WindowBox, w: Interval) -> Interval:
    """The linearizing torque ``u = J Ke^-1 (M w + sigma) + Ke (theta - q) + Ftheta theta'``
    (N m, (W, N)) of the controller ``model`` at every state whose linear coordinates lie in the
    windows, for every ``w`` in ``w`` (W, N), with
    ``sigma = S^T h2 + Fq dddq + Ke ddq``."""
    t = arm_terms(model, box)
    sigma = _h2(model, t).rev_cumsum(-1) + model.fq * box.dddq + model.ke * box.ddq
    theta_dot = box.dq + motor_speed_offset(model, t, box)
    return (
        (model.jr / model.ke) * (_mass_times(model, t, w) + sigma)
        + spring_torque(model, t, box)
        + model.fth * theta_dot
    )


def model_error_enclosure(
    nominal: IntervalModel, plant: IntervalModel, box: WindowBox, w: Interval
) -> tuple[Interval, Interval, Interval]:
    """Rows 2-4 of the model error ``Delta`` (each (W, N)): the time derivative of the
    controller's linear coordinates ``xi_hat = T_hat(x)`` along a plant with constants in
    ``plant``, minus the nominal closed loop ``A xi_hat + B w``, over every state whose
    ``xi_hat`` lies in the windows and every ``w`` (docs/theory.md#robust-tube).

    With ``a(x)`` and ``b(x)`` the controller's ``ddq`` and ``dddq`` maps:
    ``Delta_2 = ddq_p - a = M_p^-1 r2``,
    ``r2 = (Ke_p / Ke - 1) tau + (M - M_p) ddq + (eta - eta_p) + (Fq - Fq_p) dq`` (``tau`` the
    spring torque, hats dropped for the controller);
    ``Delta_3 = (da/ddq) Delta_2 = -M^-1 (S^T DS (2 w1 S Delta_2) + Fq Delta_2)``;
    ``Delta_4 = (db/ddq) Delta_2 + (db/dtheta') (ddtheta_p - ddtheta)
    = M^-1 (Ke (ddtheta_p - ddtheta - Delta_2) - Fq Delta_3 - S^T dh1(S Delta_2, S Delta_3))``,
    ``ddtheta = Ke^-1 (M w + sigma)`` (the model's motor acceleration under the controller's
    torque) and ``ddtheta_p - ddtheta = (J / J_p - 1) ddtheta + J_p^-1 ((Ke - Ke_p) (theta - q)
    + (Ftheta - Ftheta_p) theta')``. Every difference of constants is an interval of its own
    (:meth:`IntervalModel.minus`), so the enclosure shrinks to 0 with the parameter box.

    Raises:
        ValueError: where an interval mass matrix is too wide to invert
            (:func:`~ej_gym.model.intervals.solve_enclosure`).
    """
    t = arm_terms(nominal, box)
    diff = nominal.minus(plant)
    tau = spring_torque(nominal, t, box)
    rho = plant.ke / nominal.ke - 1.0
    dmat = Interval._make(diff.D.mid[None], diff.D.rad[None])
    delta = _pairwise(box.q)
    dc_diff = dmat * delta.cos()
    ds_diff = dmat * delta.sin()
    sv = box.ddq.cumsum(-1)
    m_diff_ddq = (matvec(dc_diff, sv) + diff.d * sv).rev_cumsum(-1)
    h0_diff = matvec(ds_diff, t.w1.square())
    if nominal.grav != 0.0:
        h0_diff = h0_diff + (diff.G * nominal.grav) * t.cos_phi
    r2 = rho * tau + m_diff_ddq + h0_diff.rev_cumsum(-1) + diff.fq * box.dq
    tp = arm_terms(plant, box)
    delta2 = _solve_mass(plant, tp, r2)
    y2 = delta2.cumsum(-1)
    z3 = matvec(t.ds, 2.0 * (t.w1 * y2)).rev_cumsum(-1) + nominal.fq * delta2
    delta3 = -_solve_mass(nominal, t, z3)
    sigma = _h2(nominal, t).rev_cumsum(-1) + nominal.fq * box.dddq + nominal.ke * box.ddq
    ddtheta = (_mass_times(nominal, t, w) + sigma) / nominal.ke
    theta_dot = box.dq + motor_speed_offset(nominal, t, box)
    gap = (nominal.jr / plant.jr - 1.0) * ddtheta + (
        diff.ke * (tau / nominal.ke) + diff.fth * theta_dot
    ) / plant.jr
    y3 = delta3.cumsum(-1)
    dh = _dh1(nominal, t, y2, y3, _pairwise(delta2)).rev_cumsum(-1)
    z4 = nominal.ke * (gap - delta2) - nominal.fq * delta3 - dh
    delta4 = _solve_mass(nominal, t, z4)
    return delta2, delta3, delta4


def _solve_mass(model: IntervalModel, t: ArmTerms, rhs: Interval) -> Interval:
    """``M^-1 rhs = S^-1 Mphi^-1 S^-T rhs`` with ``Mphi = DC + diag d`` (W, N, N), far better
    conditioned than ``M``: ``S^-T y`` is the backward difference ``y_k - y_{k+1}``, ``S^-1 z``
    the forward difference ``z_k - z_{k-1}``. ``D cos Delta = sum_bodies m (L_a u_a . L_b u_b)``
    (``u`` the links' unit vectors) is a Gram matrix, so ``Mphi >= min(d) I`` for every
    configuration and every plant of the box: the floor of the solve's 2-norm bound."""
    n = model.n_links
    eye = np.eye(n)
    mphi = t.dc + Interval._make(model.d.mid[None, :, None] * eye, model.d.rad[None, :, None] * eye)
    flipped = Interval._make(np.flip(rhs.mid, -1), np.flip(rhs.rad, -1)).diff(-1)
    back = Interval._make(np.flip(flipped.mid, -1), np.flip(flipped.rad, -1))
    # Mphi = D cos Delta + diag d with D cos Delta a Gram matrix (PSD for every configuration),
    # so every Mphi of the family is >= min(d) I
    floor = float(np.min(model.d.lo))
    return solve_enclosure(mphi, back, spd_floor=np.full(rhs.shape[:-1], floor)).diff(-1)
