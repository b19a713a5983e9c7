"""Exact steering of the linearized arm: the minimum-effort signal ``v`` that joins two states.

Every joint is a chain of four integrators in closed loop, ``xi_i' = Acl_i xi_i + B v_i``, with
``v`` held over each control period (exactly ``xi_{k+1} = Phi xi_k + Gamma v_k``). Given a start,
a goal (flat ``[q, dq, ddq, dddq]`` states, (4N,)) and a duration of ``T >= 4`` periods,
:func:`steer` returns the signal (T, N) whose exact rollout ends at the goal and that minimises
``J = dt sum_ik u_ik^2``, ``u_ik`` the mean snap of joint ``i`` over period ``k`` (rad^2/s^7),
in closed form through the discrete controllability Gramian per joint; :func:`best_steering`
chooses the shortest duration (or the best trade of ``J`` against time) within
:class:`SteeringBounds`, checked at the period boundaries and at sub-samples. Bad input raises
``ValueError`` naming the argument; bounds no duration keeps raise :class:`SteeringInfeasible`;
no result holds a NaN. The mathematics is in ``docs/theory.md#exact-steering``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numba import njit

from ej_gym.model.linear import LinearDesign

__all__ = [
    "MIN_STEPS",
    "LinearSteering",
    "Steering",
    "SteeringBounds",
    "SteeringInfeasible",
    "best_steering",
    "linear_steering",
    "steer",
]

MIN_STEPS = 4
"""The shortest duration, in control periods, that joins any two states (the chain's order)."""

_RCOND_LIMIT = 1e-13
"""Reciprocal condition number of the equilibrated Gramian below which :func:`steer` refuses a
duration (the solve would lose more than three of sixteen digits)."""


_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy"}


@njit(**_JIT)
def _solve_kernel(a, b, steps, tables, refine, out):
    """The minimum-norm solution of duration ``steps`` from ``a`` to ``b`` ((N, 4) blocks) along
    the exact recursion, refined ``refine`` times against the recursion's end.

    ``tables`` is :attr:`LinearSteering._tables`: ``(powers, h, grams, phi, gamma, c, g, dt)``;
    ``out`` is ``(u, v, xi)``, filled in place: ``u`` and ``v`` (T, N) and the boundary states
    ``xi`` (T + 1, N, 4). Returns the smallest ratio ``min L_jj^2 / max L_jj^2`` of the Cholesky
    factors of the equilibrated Gramians (a lower estimate of their reciprocal condition; 0 when
    one is not positive definite)."""
    powers, h, grams, phi, gamma, c, g, dt = tables
    u, v, xi = out
    n = a.shape[0]
    lam = np.zeros((n, 4))
    d = np.empty(4)
    sc = np.empty(4)
    lo = np.zeros((4, 4))
    y = np.empty(4)
    x = np.empty(4)
    worst = 1.0
    for rep in range(refine + 1):
        for i in range(n):
            w = grams[steps, i]
            if rep == 0:
                p = powers[steps, i]
                for r in range(4):
                    acc = b[i, r]
                    for q in range(4):
                        acc -= p[r, q] * a[i, q]
                    d[r] = acc
            else:
                for r in range(4):
                    d[r] = b[i, r] - xi[steps, i, r]
            for r in range(4):
                sc[r] = 1.0 / np.sqrt(w[r, r])
            big, small = 0.0, np.inf
            for j in range(4):
                acc = w[j, j] * sc[j] * sc[j]
                for q in range(j):
                    acc -= lo[j, q] * lo[j, q]
                if not acc > 0.0:
                    return 0.0
                big = max(big, acc)
                small = min(small, acc)
                lo[j, j] = np.sqrt(acc)
                for r in range(j + 1, 4):
                    acc2 = w[r, j] * sc[r] * sc[j]
                    for q in range(j):
                        acc2 -= lo[r, q] * lo[j, q]
                    lo[r, j] = acc2 / lo[j, j]
            worst = min(worst, small / big)
            for r in range(4):  # L y = s d
                acc = sc[r] * d[r]
                for q in range(r):
                    acc -= lo[r, q] * y[q]
                y[r] = acc / lo[r, r]
            for r in range(3, -1, -1):  # L^T z = y, lambda += s z
                acc = y[r]
                for q in range(r + 1, 4):
                    acc -= lo[q, r] * x[q]
                x[r] = acc / lo[r, r]
            for r in range(4):
                lam[i, r] += sc[r] * x[r]
        for i in range(n):
            for r in range(4):
                x[r] = a[i, r]
            for k in range(steps):
                hk = h[steps - 1 - k, i]
                uk = hk[0] * lam[i, 0] + hk[1] * lam[i, 1] + hk[2] * lam[i, 2] + hk[3] * lam[i, 3]
                cx = c[i, 0] * x[0] + c[i, 1] * x[1] + c[i, 2] * x[2] + c[i, 3] * x[3]
                vk = (dt * uk - cx) / g[i]
                u[k, i] = uk
                v[k, i] = vk
                for r in range(4):
                    xi[k, i, r] = x[r]
                pm = phi[i]
                for r in range(4):
                    y[r] = pm[r, 0] * x[0] + pm[r, 1] * x[1] + pm[r, 2] * x[2] + pm[r, 3] * x[3]
                    y[r] += gamma[i, r] * vk
                for r in range(4):
                    x[r] = y[r]
            for r in range(4):
                xi[steps, i, r] = x[r]
    return worst


@njit(**_JIT)
def _sub_kernel(xi, v, sub_phi, sub_gamma, out):
    """``out[1 + k S + s] = Phi(tau_s) xi_k + Gamma(tau_s) v_k`` ((T S + 1, N, 4); ``out[0]`` the
    start)."""
    steps, n = v.shape
    ns = sub_phi.shape[0]
    for i in range(n):
        for r in range(4):
            out[0, i, r] = xi[0, i, r]
    for k in range(steps):
        for s in range(ns):
            row = 1 + k * ns + s
            for i in range(n):
                pm = sub_phi[s, i]
                x = xi[k, i]
                vk = v[k, i]
                for r in range(4):
                    out[row, i, r] = (
                        pm[r, 0] * x[0] + pm[r, 1] * x[1] + pm[r, 2] * x[2] + pm[r, 3] * x[3]
                        + sub_gamma[s, i, r] * vk
                    )  # fmt: skip


@njit(**_JIT)
def _sub_peak_kernel(xi, v, sub_phi, sub_gamma, limits, out):
    """``out[j] = max |d^(j+1) q_i / dt^(j+1)| / limits[j, i]`` (j = 0, 1, 2) over the
    sub-samples of every period (:func:`_sub_kernel`'s rows, not stored)."""
    steps, n = v.shape
    ns = sub_phi.shape[0]
    for j in range(3):
        out[j] = 0.0
    for k in range(steps):
        for s in range(ns):
            for i in range(n):
                pm = sub_phi[s, i]
                x0, x1, x2, x3 = xi[k, i, 0], xi[k, i, 1], xi[k, i, 2], xi[k, i, 3]
                vk = v[k, i]
                for r in range(1, 4):
                    val = pm[r, 0] * x0 + pm[r, 1] * x1 + pm[r, 2] * x2 + pm[r, 3] * x3
                    val = abs(val + sub_gamma[s, i, r] * vk) / limits[r - 1, i]
                    if val > out[r - 1]:
                        out[r - 1] = val


@njit(**_JIT)
def _sub_q_kernel(xi, v, sub_phi, sub_gamma, out):
    """``out[1 + k S + s, i]``: the joint angles of :func:`_sub_kernel`'s rows, (T S + 1, N)."""
    steps, n = v.shape
    ns = sub_phi.shape[0]
    for i in range(n):
        out[0, i] = xi[0, i, 0]
    for k in range(steps):
        for s in range(ns):
            row = 1 + k * ns + s
            for i in range(n):
                pm = sub_phi[s, i]
                out[row, i] = (
                    pm[0, 0] * xi[k, i, 0] + pm[0, 1] * xi[k, i, 1] + pm[0, 2] * xi[k, i, 2]
                    + pm[0, 3] * xi[k, i, 3] + sub_gamma[s, i, 0] * v[k, i]
                )  # fmt: skip


@njit(**_JIT)
def _peak_kernel(samples, limits, out):
    """``out[j] = max |samples[:, i, j + 1]| / limits[j, i]`` for j = 0, 1, 2 (speed,
    acceleration, jerk; a limit of inf is no bound)."""
    n = samples.shape[1]
    for j in range(3):
        out[j] = 0.0
    for m in range(samples.shape[0]):
        for i in range(n):
            for j in range(3):
                r = abs(samples[m, i, j + 1]) / limits[j, i]
                if r > out[j]:
                    out[j] = r


class SteeringInfeasible(ValueError):
    """No duration within the limits joins the two states within the bounds (the message says
    which bound)."""


def _vector(value: Any, n: int, name: str, *, optional: bool = False) -> np.ndarray | None:
    """A positive finite (N,) array (a scalar broadcasts), or None when ``optional``."""
    if value is None:
        if optional:
            return None
        raise ValueError(f"SteeringBounds.{name}: required")
    arr = np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"SteeringBounds.{name}: must be finite and > 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class SteeringBounds:
    """The limits a steered motion keeps (checked at samples, see the module docstring).

    Attributes:
        max_speed: (N,) ``|dq_i|`` bound, rad/s.
        max_acceleration: (N,) ``|ddq_i|`` bound, rad/s^2.
        max_jerk: (N,) ``|dddq_i|`` bound, rad/s^3, or None (unbounded).
        max_input: (N,) ``|v_i|`` bound, rad/s^4 (the action range), or None.
        torque_limits: (N,) bound of the linearizing motor torque ``|u_i|``, N m, or None.
        arm: the arm model (:class:`~ej_gym.model.dynamics.ElasticArm`) the torque is computed
            with; required with ``torque_limits``.

    Raises:
        ValueError: a bound not finite and positive, a bound of another size than the first, or
            torque limits without an arm.
    """

    max_speed: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray | None = None
    max_input: np.ndarray | None = None
    torque_limits: np.ndarray | None = None
    arm: Any = None

    def __post_init__(self) -> None:
        n = int(np.size(self.max_speed))
        if n < 1:
            raise ValueError("SteeringBounds.max_speed: needs one bound per joint")
        for name in ("max_speed", "max_acceleration"):
            object.__setattr__(self, name, _vector(getattr(self, name), n, name))
        for name in ("max_jerk", "max_input", "torque_limits"):
            object.__setattr__(self, name, _vector(getattr(self, name), n, name, optional=True))
        if self.torque_limits is not None and self.arm is None:
            raise ValueError("SteeringBounds.arm: torque limits need the arm model")

    @property
    def n_links(self) -> int:
        """Number of joints N."""
        return int(self.max_speed.shape[0])

    @property
    def limits(self) -> np.ndarray:
        """(3, N) speed, acceleration and jerk bounds (``inf`` for no jerk bound)."""
        jerk = np.full(self.n_links, np.inf) if self.max_jerk is None else self.max_jerk
        return np.ascontiguousarray(np.stack([self.max_speed, self.max_acceleration, jerk]))

    @classmethod
    def from_scenario(
        cls,
        scenario: Any,
        *,
        max_jerk: float | np.ndarray | None = None,
        speed_fraction: float = 1.0,
        action: bool = True,
        torque: bool = True,
    ) -> SteeringBounds:
        """The bounds of a :class:`~ej_gym.task.scenario.Scenario`: its ``max_joint_speed`` and
        ``max_joint_acceleration`` (times ``speed_fraction``), ``max_jerk`` (a scenario has no
        jerk bound of its own), its ``action_scale`` as ``max_input`` (``action``) and its
        ``torque_limits`` with its arm (``torque``, where the scenario has them)."""
        if not (math.isfinite(speed_fraction) and speed_fraction > 0):
            raise ValueError(f"speed_fraction: must be > 0, got {speed_fraction}")
        limits = scenario.torque_limits if torque else None
        return cls(
            max_speed=np.asarray(scenario.max_joint_speed) * speed_fraction,
            max_acceleration=np.asarray(scenario.max_joint_acceleration) * speed_fraction,
            max_jerk=None if max_jerk is None else np.asarray(max_jerk, dtype=np.float64),
            max_input=np.asarray(scenario.action_scale) if action else None,
            torque_limits=limits,
            arm=scenario.dynamics if limits is not None else None,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class Steering:
    """A steered motion.

    Attributes:
        v: (steps, N) the signal, one row per control period, rad/s^4 (read-only).
        steps: its duration in control periods; ``duration = steps * dt``, s.
        cost: ``J`` of the module docstring, summed over the joints, rad^2/s^7.
        joint_costs: (N,) ``J`` per joint.
        end: (4N,) the state the exact recursion ``xi_{k+1} = Phi xi_k + Gamma v_k`` reaches
            (the goal to rounding).
        states: (steps + 1, 4N) the states of that recursion at the period boundaries (the
            first is the start, the last ``end``).
    """

    v: np.ndarray
    steps: int
    duration: float
    cost: float
    joint_costs: np.ndarray
    end: np.ndarray
    states: np.ndarray


class LinearSteering:
    """The tables of exact steering for one design, control period and longest duration.

    Built once (the discretisation, the powers of ``Phi_u``, the Gramians ``W_T`` for every
    ``T <= max_steps``); :func:`linear_steering` keeps the built ones. The methods take states in
    the flat layout (4N,).

    Args:
        design: the linear design (its ``K``).
        dt: control period, s.
        max_steps: the longest duration, periods (>= :data:`MIN_STEPS`).
        substeps: sub-samples per period at which :meth:`sub_samples` returns the motion and
            :meth:`best` checks the bounds (>= 1).

    Raises:
        ValueError: a bad ``dt``, ``max_steps`` or ``substeps``, or a design whose period input
            gain ``Gamma_4`` (the jerk gained per unit ``v`` over one period) is not positive.
    """

    def __init__(self, design: LinearDesign, dt: float, max_steps: int, substeps: int = 8) -> None:
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"LinearSteering: dt must be a positive finite time, got {dt}")
        for name, value, low in (("max_steps", max_steps, MIN_STEPS), ("substeps", substeps, 1)):
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"LinearSteering: {name} must be an integer >= {low}: {value!r}")
        self.design = design
        self.dt = dt
        self.max_steps = int(max_steps)
        self.substeps = int(substeps)
        n = design.n_links
        self.n_links = n
        phi, gamma = design.discretize(dt)  # (N, 4, 4), (N, 4)
        g = gamma[:, 3]
        if not np.all(g > 0):
            raise ValueError("LinearSteering: the design's Gamma_4 must be positive")
        # u_k = (dddq_{k+1} - dddq_k) / dt = (c . xi_k + g v_k) / dt, c = Phi[3] - e4
        c = phi[:, 3, :].copy()
        c[:, 3] -= 1.0
        self._phi, self._gamma = np.ascontiguousarray(phi), np.ascontiguousarray(gamma)
        self._c, self._g = np.ascontiguousarray(c), np.ascontiguousarray(g)
        phi_u = phi - gamma[:, :, None] * c[:, None, :] / g[:, None, None]
        gamma_u = gamma * (dt / g)[:, None]
        m = self.max_steps
        powers = np.empty((m + 1, n, 4, 4))  # Phi_u^k
        powers[0] = np.eye(4)
        for k in range(m):
            powers[k + 1] = phi_u @ powers[k]
        h = np.einsum("knij,nj->kni", powers, gamma_u)  # h_k = Phi_u^k Gamma_u, (m + 1, N, 4)
        grams = np.zeros((m + 1, n, 4, 4))  # W_k = sum_{j<k} h_j h_j^T
        grams[1:] = np.cumsum(h[:-1, :, :, None] * h[:-1, :, None, :], axis=0)
        self._powers = np.ascontiguousarray(powers)
        self._h = np.ascontiguousarray(h)
        self._grams = np.ascontiguousarray(grams)
        taus = dt * np.arange(1, self.substeps + 1) / self.substeps
        sub_phi, sub_gamma = design.discretize(taus)  # (S, N, 4, 4), (S, N, 4)
        self._sub_phi = np.ascontiguousarray(sub_phi)
        self._sub_gamma = np.ascontiguousarray(sub_gamma)
        # the boundary-value kernel's constants in one tuple (its order is _solve_kernel's)
        self._tables = (
            self._powers, self._h, self._grams, self._phi, self._gamma, self._c, self._g, dt,
        )  # fmt: skip

    # -- the boundary-value problem ----------------------------------------------------------
    def _blocks(self, state: Any, name: str) -> np.ndarray:
        """(N, 4) per-joint blocks of a flat (4N,) state (ValueError when malformed)."""
        n = self.n_links
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (4 * n,):
            raise ValueError(f"{name}: must be a (4N,) = ({4 * n},) state, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name}: must be finite")
        return np.ascontiguousarray(x.reshape(4, n).T)

    def _check_steps(self, steps: Any) -> int:
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
            raise ValueError(f"steps: must be an integer number of control periods, got {steps!r}")
        if not MIN_STEPS <= steps <= self.max_steps:
            raise ValueError(
                f"steps: must be in [{MIN_STEPS}, {self.max_steps}] control periods, got {steps} "
                f"(below {MIN_STEPS} no signal joins arbitrary states)"
            )
        return int(steps)

    def _solve(
        self, a: np.ndarray, b: np.ndarray, steps: int, refine: int
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(rcond estimate, u (T, N), v (T, N), xi (T + 1, N, 4))`` of the minimum-norm
        solution (:func:`_solve_kernel`)."""
        n = self.n_links
        u = np.empty((steps, n))
        v = np.empty((steps, n))
        xi = np.empty((steps + 1, n, 4))
        rcond = _solve_kernel(a, b, steps, self._tables, refine, (u, v, xi))
        return float(rcond), u, v, xi

    def steer(self, start: Any, goal: Any, steps: int) -> Steering:
        """The minimum-effort signal from ``start`` to ``goal`` in ``steps`` periods.

        The signal is computed along the exact recursion and refined twice against its end, so
        its end matches ``goal`` to rounding.

        Args:
            start, goal: (4N,) states in linear coordinates, flat layout.
            steps: the duration, control periods, in ``[MIN_STEPS, max_steps]``.

        Returns:
            The :class:`Steering` (signal, cost, end state).

        Raises:
            ValueError: a malformed state or duration, or a duration so short that the Gramian
                is numerically singular.
        """
        steps = self._check_steps(steps)
        a = self._blocks(start, "start")
        b = self._blocks(goal, "goal")
        rcond, u, v, xi = self._solve(a, b, steps, refine=2)
        if not rcond > _RCOND_LIMIT or not np.all(np.isfinite(v)):
            raise ValueError(
                f"steps: {steps} periods is too short to solve in floating point (reciprocal "
                f"condition about {rcond:.1e} of the Gramian); use a longer duration"
            )
        return _steering(v, steps, self.dt, self.dt * np.sum(u * u, axis=0), xi)

    def costs(self, start: Any, goal: Any) -> np.ndarray:
        """``J`` (summed over joints, rad^2/s^7) of every duration ``T = 0 .. max_steps``
        (``inf`` below :data:`MIN_STEPS`), (max_steps + 1,)."""
        a = self._blocks(start, "start")
        b = self._blocks(goal, "goal")
        out = np.full(self.max_steps + 1, np.inf)
        w = self._grams[MIN_STEPS:]
        d = b[None] - np.einsum("knij,nj->kni", self._powers[MIN_STEPS:], a)
        s = 1.0 / np.sqrt(np.einsum("knii->kni", w))
        ws = w * s[..., :, None] * s[..., None, :]
        lam = s * np.linalg.solve(ws, (s * d)[..., None])[..., 0]
        out[MIN_STEPS:] = self.dt * np.einsum("kni,kni->k", d, lam)
        return out

    def sub_samples(self, start: Any, v: np.ndarray) -> np.ndarray:
        """The exact motion from ``start`` under ``v`` (T, N) at ``substeps`` sub-samples of every
        period, (T * substeps + 1, 4N), flat layout (the first row is ``start``)."""
        a = self._blocks(start, "start")
        v = np.ascontiguousarray(v, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != self.n_links or not np.all(np.isfinite(v)):
            raise ValueError(f"v: must be a finite (T, {self.n_links}) array, got {v.shape}")
        xi = np.empty((v.shape[0] + 1, self.n_links, 4))
        xi[0] = a
        for k, vk in enumerate(v):
            xi[k + 1] = np.einsum("nij,nj->ni", self._phi, xi[k]) + self._gamma * vk[:, None]
        return self.flat(self.sub_blocks(xi, v))

    def sub_blocks(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The sub-samples (T S + 1, N, 4) of the boundary states ``xi`` (T + 1, N, 4) under
        ``v`` (T, N)."""
        out = np.empty((v.shape[0] * self.substeps + 1, self.n_links, 4))
        _sub_kernel(xi, v, self._sub_phi, self._sub_gamma, out)
        return out

    @staticmethod
    def flat(blocks: np.ndarray) -> np.ndarray:
        """(..., N, 4) per-joint blocks to the flat layout (..., 4N)."""
        return np.ascontiguousarray(np.swapaxes(blocks, -1, -2)).reshape(*blocks.shape[:-2], -1)

    # -- the duration -------------------------------------------------------------------------
    def sub_angles(self, steering: Steering) -> np.ndarray:
        """The joint angles (T S + 1, N) of a steered motion at the sub-samples of every period
        (the first row is the start's), rad."""
        n, steps = self.n_links, steering.steps
        xi = np.ascontiguousarray(steering.states.reshape(steps + 1, 4, n).swapaxes(1, 2))
        out = np.empty((steps * self.substeps + 1, n))
        _sub_q_kernel(xi, steering.v, self._sub_phi, self._sub_gamma, out)
        return out

    def _violation(
        self, xi: np.ndarray, v: np.ndarray, bounds: SteeringBounds, fine: bool
    ) -> tuple[float, str, int]:
        """``(ratio, what, order)``: the largest ``|value| / bound`` over the bounded quantities
        at the boundary states ``xi`` (T + 1, N, 4) (``fine``: at the sub-samples under ``v``
        too), of ``v`` and of the torque at the boundaries, which one, and how it scales with
        the duration (speed 1, acceleration 2, jerk 3, input 4)."""
        peaks = np.empty(3)
        limits = bounds.limits
        if fine and v.size:
            _sub_peak_kernel(xi, v, self._sub_phi, self._sub_gamma, limits, peaks)
            peaks = np.maximum(peaks, _boundary_peaks(xi, limits))
        else:
            peaks = _boundary_peaks(xi, limits)
        j = int(np.argmax(peaks))
        worst, what, order = float(peaks[j]), _ORDERS[j], j + 1
        if bounds.max_input is not None and v.size:
            r = float(np.max(np.abs(v) / bounds.max_input))
            if r > worst:
                worst, what, order = r, "input |v|", 4
        if bounds.torque_limits is not None and v.size:
            r = self._torque_ratio(xi, v, bounds)
            if r > worst:
                worst, what, order = r, "torque", 2
        return worst, what, order

    def _torque_ratio(self, xi: np.ndarray, v: np.ndarray, bounds: SteeringBounds) -> float:
        """``max |u_i| / torque_limit_i`` at both ends of every period (boundary states)."""
        flat = self.flat(xi)  # (T + 1, 4N)
        worst = 0.0
        for ends in (flat[:-1], flat[1:]):
            w = self.design.feedback(ends, v)
            x = bounds.arm.state_from_xi(ends)
            u = bounds.arm.linearizing_torque(x, w)
            worst = max(worst, float(np.max(np.abs(u) / bounds.torque_limits)))
        return worst

    def _estimate(self, a: np.ndarray, b: np.ndarray, bounds: SteeringBounds) -> int:
        """A first duration: the rest-to-rest minimum-snap peaks (speed ``2.19 D / t``,
        acceleration ``7.52 D / t^2``, jerk ``52.5 D / t^3`` for a displacement ``D``) at the
        bounds, and room to stop from the start's and the goal's speeds."""
        dist = np.abs(b[:, 0] - a[:, 0])
        t = np.maximum(
            2.19 * dist / bounds.max_speed, np.sqrt(7.52 * dist / bounds.max_acceleration)
        )
        if bounds.max_jerk is not None:
            t = np.maximum(t, np.cbrt(52.5 * dist / bounds.max_jerk))
        speeds = np.abs(a[:, 1]) + np.abs(b[:, 1])
        t = np.maximum(t, speeds / bounds.max_acceleration)
        return int(np.clip(math.ceil(float(np.max(t)) / self.dt), MIN_STEPS, self.max_steps))

    def evaluate(
        self, a: np.ndarray, b: np.ndarray, steps: int, bounds: SteeringBounds, fine: bool = True
    ) -> tuple[float, str, int, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
        """The bound ratio of duration ``steps`` between the (N, 4) blocks ``a`` and ``b`` (at
        the period boundaries, and with ``fine`` at the sub-samples too), what binds, its order,
        and the solution ``(u, v, xi)`` (None when the Gramian is numerically singular)."""
        rcond, u, v, xi = self._solve(a, b, steps, refine=0)
        if not rcond > _RCOND_LIMIT or not (np.all(np.isfinite(v)) and np.all(np.isfinite(xi))):
            return math.inf, "conditioning", 1, None
        ratio, what, order = self._violation(xi, v, bounds, fine=False)
        if fine and ratio <= 1.0:
            ratio, what, order = self._violation(xi, v, bounds, fine=True)
        return ratio, what, order, (u, v, xi)

    def best(
        self,
        start: Any,
        goal: Any,
        bounds: SteeringBounds,
        *,
        min_steps: int = MIN_STEPS,
        max_steps: int | None = None,
        time_weight: float | None = None,
    ) -> Steering:
        """The steered motion of the best duration within ``bounds`` (module docstring).

        Args:
            start, goal: (4N,) states in linear coordinates, flat layout.
            bounds: the limits (:class:`SteeringBounds`).
            min_steps, max_steps: the durations considered, periods (default up to the tables').
            time_weight: None: the shortest duration within the bounds; a number ``rho >= 0``
                (rad^2/s^8): the duration minimising ``J + rho T dt`` among those within the
                bounds.

        Returns:
            The :class:`Steering` (not refined against the recursion: its end matches the goal
            to the solve's rounding; :meth:`steer` refines).

        Raises:
            SteeringInfeasible: the start or goal itself breaks a bound, or no duration in the
                range keeps them.
            ValueError: malformed states, bounds of another size, or a bad range or weight.
        """
        a = self._blocks(start, "start")
        b = self._blocks(goal, "goal")
        if bounds.n_links != self.n_links:
            raise ValueError(f"bounds: for {bounds.n_links} joints, the design has {self.n_links}")
        hi = self.max_steps if max_steps is None else int(max_steps)
        lo = max(MIN_STEPS, int(min_steps))
        if not lo <= hi <= self.max_steps:
            raise ValueError(f"min_steps, max_steps: need {MIN_STEPS} <= min <= max <= "
                             f"{self.max_steps}, got {min_steps}, {max_steps}")  # fmt: skip
        if time_weight is not None and not (math.isfinite(time_weight) and time_weight >= 0):
            raise ValueError(f"time_weight: must be a number >= 0 or None, got {time_weight}")
        for name, blk in (("start", a), ("goal", b)):
            ratio, what, _ = self._violation(blk[None], np.zeros((0, 1)), bounds, fine=False)
            if ratio > 1.0:
                raise SteeringInfeasible(
                    f"the {name} state's {what} is {ratio:.3g} times its bound"
                )
        steps, sol = self._shortest(a, b, bounds, lo, hi)
        if time_weight is not None:
            total = self.costs(start, goal) + time_weight * self.dt * np.arange(self.max_steps + 1)
            order = np.argsort(total[steps : hi + 1], kind="stable") + steps
            for cand in order[:8]:
                if int(cand) == steps:
                    break
                ratio, _, _, other = self.evaluate(a, b, int(cand), bounds)
                if ratio <= 1.0 and other is not None:
                    steps, sol = int(cand), other
                    break
        u, v, xi = sol
        return _steering(v, steps, self.dt, self.dt * np.sum(u * u, axis=0), xi)

    def _ratio(
        self, a: np.ndarray, b: np.ndarray, steps: int, bounds: SteeringBounds
    ) -> tuple[float, str, int]:
        """The bound ratio of duration ``steps`` at the period boundaries (:meth:`evaluate`)."""
        ratio, what, order, _ = self.evaluate(a, b, steps, bounds, fine=False)
        return ratio, what, order

    def _shortest(
        self, a: np.ndarray, b: np.ndarray, bounds: SteeringBounds, lo: int, hi: int
    ) -> tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The shortest duration in ``[lo, hi]`` within the bounds at the period boundaries, found
        from the time-scaling law of the worst bound (``ratio ~ T^-order``) alternated with
        bisection, assuming that a duration longer than one within the bounds is within them
        too (a motion slowed down); then lengthened (by 1 %, at least a period, at most eight
        times) until it keeps them at the sub-samples too."""
        steps = min(max(lo, self._estimate(a, b, bounds)), hi)
        ok: int | None = None  # shortest duration known within the bounds
        bad = lo - 1  # longest duration known to break them
        what = ""
        for it in range(64):
            ratio, what, order = self._ratio(a, b, steps, bounds)
            if ratio <= 1.0:
                ok = steps if ok is None else min(ok, steps)
            else:
                bad = max(bad, steps)
            if ok is not None and ok - bad <= 1:
                break
            scale = ratio ** (1.0 / order) if math.isfinite(ratio) else 2.0
            if ok is None:
                if bad >= hi:
                    break
                steps = min(hi, max(bad + 1, math.ceil(steps * min(max(scale, 1.02), 4.0))))
            elif it % 2:
                steps = (bad + ok) // 2
            else:
                guess = math.ceil(steps * scale) if ratio > 1.0 else math.floor(steps * scale)
                steps = min(max(guess, bad + 1), ok - 1)
        if ok is not None:
            steps = ok
            for _ in range(8):
                ratio, what, _, sol = self.evaluate(a, b, steps, bounds, fine=True)
                if ratio <= 1.0 and sol is not None:
                    return steps, sol
                if steps >= hi:
                    break
                steps = min(hi, max(steps + 1, math.ceil(steps * 1.01)))
        raise SteeringInfeasible(
            f"no duration up to {hi} periods ({hi * self.dt:.3g} s) keeps the {what} bound"
        )


_ORDERS = ("speed", "acceleration", "jerk")


def _boundary_peaks(xi: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """(3,) ``max |d^(j+1) q| / bound`` at the states ``xi`` (M, N, 4)."""
    out = np.empty(3)
    _peak_kernel(xi, limits, out)
    return out


def _steering(v: np.ndarray, steps: int, dt: float, joint: np.ndarray, xi: np.ndarray) -> Steering:
    """The read-only :class:`Steering` of a solution (``xi`` the boundary states, (T + 1, N, 4))."""
    v = np.ascontiguousarray(v)
    states = LinearSteering.flat(xi)
    joint = np.asarray(joint, dtype=np.float64)
    for arr in (v, states, joint):
        arr.setflags(write=False)
    return Steering(v, int(steps), steps * dt, float(np.sum(joint)), joint, states[-1], states)


_TABLES: dict[tuple[str, float, int, int], LinearSteering] = {}
_TABLES_KEPT = 16


def linear_steering(
    design: LinearDesign, dt: float, max_steps: int, substeps: int = 8
) -> LinearSteering:
    """The shared :class:`LinearSteering` of ``(design, dt, max_steps, substeps)`` (built on
    first use; the 16 most recently built are kept)."""
    key = (design.fingerprint(), float(dt), int(max_steps), int(substeps))
    table = _TABLES.get(key)
    if table is None:
        table = _TABLES[key] = LinearSteering(design, dt, max_steps, substeps)
        if len(_TABLES) > _TABLES_KEPT:
            _TABLES.pop(next(iter(_TABLES)))
    return table


def steer(design: LinearDesign, dt: float, start: Any, goal: Any, steps: int) -> Steering:
    """The minimum-effort signal ``v`` (steps, N) joining ``start`` to ``goal`` (flat (4N,)
    states in linear coordinates) in ``steps`` control periods of ``dt`` s under ``design``'s
    exact closed loop, with its cost ``J`` (module docstring); :meth:`LinearSteering.steer`.

    Raises:
        ValueError: a malformed state, a duration below :data:`MIN_STEPS` or not an integer.
    """
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer):
        raise ValueError(f"steps: must be an integer number of control periods, got {steps!r}")
    if steps < MIN_STEPS:
        raise ValueError(
            f"steps: must be >= {MIN_STEPS} control periods, got {steps} (below {MIN_STEPS} no "
            "signal joins arbitrary states)"
        )
    return linear_steering(design, dt, int(steps)).steer(start, goal, int(steps))


def best_steering(
    design: LinearDesign,
    dt: float,
    start: Any,
    goal: Any,
    bounds: SteeringBounds,
    max_steps: int,
    *,
    substeps: int = 8,
    time_weight: float | None = None,
) -> Steering:
    """The steered motion of the best duration up to ``max_steps`` periods within ``bounds``
    (:meth:`LinearSteering.best`, checked at ``substeps`` sub-samples per period), refined
    against the exact recursion like :func:`steer`.

    Raises:
        SteeringInfeasible: no duration keeps the bounds (the message says which).
        ValueError: malformed states, bounds or settings.
    """
    table = linear_steering(design, dt, max_steps, substeps)
    found = table.best(start, goal, bounds, time_weight=time_weight)
    return table.steer(start, goal, found.steps)
