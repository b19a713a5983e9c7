"""Simulation of the closed loop ``w = K xi + v`` with ``v`` held over each control period.

Two modes (docs/theory.md#simulation):

- **exact**: in the linear coordinates the closed loop is ``xi' = (A + B K) xi + B v``. Its
  zero-order-hold discretisation ``xi_{k+1} = Phi xi_k + Gamma v_k`` (``Phi = expm(Acl dt)``,
  ``Gamma = int_0^dt expm(Acl s) ds B``) is the true nonlinear trajectory mapped through ``xi(x)``:
  no integration error, only rounding. Sub-samples inside a period use ``Phi(tau), Gamma(tau)``.
- **plant**: integrate the nonlinear ``x`` dynamics under the linearizing torque computed from the
  *controller's* model, optionally applied to a *plant* with other parameters and through torque
  limits (``|u_i| <= u_max_i``), with fixed-step RK4 sub-steps; and a tight ``solve_ivp``
  reference (:func:`simulate_reference`) to check both.

Shapes: single states (4N,) or batches (B, 4N); signals ``v`` (N,) or (B, N) per period, or
(T, N) / (T, B, N) sequences for rollouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ej_gym.model import arm_kernels as _k
from ej_gym.model.dynamics import ElasticArm
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ArmParameters

__all__ = [
    "ExactClosedLoop",
    "PlantClosedLoop",
    "PlantStep",
    "block_to_flat",
    "closed_loop",
    "simulate_reference",
    "simulate_reference_batch",
]


def block_to_flat(Phi: np.ndarray, Gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-link blocks to matrices acting on the flat ``xi = (q, dq, ddq, dddq)`` layout.

    Args:
        Phi: (..., N, 4, 4) per-link state matrices.
        Gamma: (..., N, 4) per-link input vectors.

    Returns:
        ``(Phi_full (..., 4N, 4N), Gamma_full (..., 4N, N))`` with
        ``Phi_full[k N + i, l N + i] = Phi[i, k, l]`` and ``Gamma_full[k N + i, i] = Gamma[i, k]``.
    """
    Phi = np.asarray(Phi)
    Gamma = np.asarray(Gamma)
    n = Phi.shape[-3]
    lead = Phi.shape[:-3]
    full = np.zeros((*lead, 4, n, 4, n))
    gfull = np.zeros((*lead, 4, n, n))
    for i in range(n):
        full[..., :, i, :, i] = Phi[..., i, :, :]
        gfull[..., :, i, i] = Gamma[..., i, :]
    return full.reshape(*lead, 4 * n, 4 * n), gfull.reshape(*lead, 4 * n, n)


def _check_period(owner: str, dt: float, substeps: int) -> tuple[float, int]:
    """Validated (dt, substeps): a positive finite period and a positive integer count."""
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"{owner}: dt must be a positive finite time, got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"{owner}: substeps must be a positive integer, got {substeps}")
    return dt, int(substeps)


class ExactClosedLoop:
    """Exact discretisation of the closed loop in ``xi`` coordinates (the fast path).

    Args:
        design: the linear design (``K``, and its exact ``discretize``).
        dt: control period, s (``v`` is held constant over it).
        substeps: number of equally spaced sub-samples per period returned by
            :meth:`step_substeps` and :meth:`rollout` (the last one is the period's end).
    """

    def __init__(self, design: LinearDesign, dt: float, substeps: int = 1) -> None:
        dt, substeps = _check_period("ExactClosedLoop", dt, substeps)
        self.design = design
        self.dt = dt
        self.substeps = int(substeps)
        self.n_links = design.n_links
        taus = dt * np.arange(1, self.substeps + 1) / self.substeps
        phis, gammas = design.discretize(taus)
        sub_phi, sub_gamma = block_to_flat(phis, gammas)
        self.sub_times = taus
        # transposed for row-vector batches: xi_next = xi @ PhiT + v @ GammaT
        self._sub_phiT = np.ascontiguousarray(np.swapaxes(sub_phi, -1, -2))
        self._sub_gammaT = np.ascontiguousarray(np.swapaxes(sub_gamma, -1, -2))
        self._phiT = self._sub_phiT[-1]
        self._gammaT = self._sub_gammaT[-1]

    @property
    def Phi(self) -> np.ndarray:
        """(4N, 4N) state transition over one period (flat layout)."""
        return self._phiT.T

    @property
    def Gamma(self) -> np.ndarray:
        """(4N, N) input matrix over one period (flat layout)."""
        return self._gammaT.T

    def step(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``xi`` after one period under constant ``v``; (4N,) or (B, 4N)."""
        return xi @ self._phiT + v @ self._gammaT

    def step_substeps(self, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The sub-samples inside one period (last = period end); (S, 4N) or (B, S, 4N)."""
        xi = np.asarray(xi)
        v = np.asarray(v)
        # (..., 1, 1, 4N) @ (S, 4N, 4N) -> (..., S, 1, 4N)
        out = xi[..., None, None, :] @ self._sub_phiT + v[..., None, None, :] @ self._sub_gammaT
        return out[..., 0, :]

    def rollout(self, xi0: np.ndarray, v_seq: np.ndarray) -> np.ndarray:
        """Trajectory from ``xi0`` under ``v_seq`` (T, N) or (T, B, N).

        Returns:
            (T * S + 1, 4N) or (T * S + 1, B, 4N): ``xi`` at ``t = j dt / S``, ``j = 0..T S``.
        """
        v_seq = np.asarray(v_seq, dtype=np.float64)
        xi = np.asarray(xi0, dtype=np.float64)
        steps = v_seq.shape[0]
        lead = xi.shape[:-1]
        if v_seq.ndim == 2 and lead:
            v_seq = v_seq.reshape(steps, *(1,) * len(lead), v_seq.shape[-1])
        v_seq = np.broadcast_to(v_seq, (steps, *lead, v_seq.shape[-1]))
        # period boundaries by the recursion, then the sub-samples in batched products over
        # chunks of periods (bounded memory)
        starts = np.empty((steps, *xi.shape))
        for k in range(steps):
            starts[k] = xi
            xi = xi @ self._phiT + v_seq[k] @ self._gammaT
        out = np.empty((steps * self.substeps + 1, *xi.shape))
        out[0] = np.asarray(xi0, dtype=np.float64)
        per_period = self.substeps * xi.size
        chunk = max(1, 2_000_000 // per_period)
        for a in range(0, steps, chunk):
            b = min(steps, a + chunk)
            sub = (
                starts[a:b, ..., None, None, :] @ self._sub_phiT
                + v_seq[a:b, ..., None, None, :] @ self._sub_gammaT
            )  # (c, ..., S, 1, 4N)
            sub = np.moveaxis(sub[..., 0, :], -2, 1)  # (c, S, ..., 4N)
            out[1 + a * self.substeps : 1 + b * self.substeps] = sub.reshape(-1, *xi.shape)
        return out


_LOOPS: dict[tuple[str, float, int], ExactClosedLoop] = {}
_LOOPS_KEPT = 64


def closed_loop(design: LinearDesign, dt: float, substeps: int = 1) -> ExactClosedLoop:
    """The shared :class:`ExactClosedLoop` of ``(design, dt, substeps)``.

    Built on first use and kept (the 64 most recently built), so every consumer of one design and
    control period reuses one discretisation. Designs are told apart by
    :meth:`~ej_gym.model.linear.LinearDesign.fingerprint`. The loop is immutable; do not modify its
    arrays.

    Args:
        design: the linear design.
        dt: control period, s.
        substeps: sub-samples per period (see :class:`ExactClosedLoop`).

    Raises:
        ValueError: ``dt`` not a positive finite time or ``substeps`` not a positive integer.
    """
    dt, substeps = _check_period("closed_loop", dt, substeps)
    key = (design.fingerprint(), dt, substeps)
    loop = _LOOPS.get(key)
    if loop is None:
        loop = _LOOPS[key] = ExactClosedLoop(design, dt, substeps)
        if len(_LOOPS) > _LOOPS_KEPT:
            _LOOPS.pop(next(iter(_LOOPS)))
    return loop


@dataclass(frozen=True)
class PlantStep:
    """Result of one plant-mode control period.

    Attributes:
        x: (4N,) or (B, 4N) states at the period's end.
        peak_torque: scalar or (B,), the largest ``|u_i|`` applied at any RK4 stage, N m.
        ok: bool or (B,), False where the integration blew up (non-finite state) or the mass
            matrix became singular.
    """

    x: np.ndarray
    peak_torque: np.ndarray
    ok: bool | np.ndarray


class PlantClosedLoop:
    """Fixed-step RK4 integration of the nonlinear arm under the linearizing feedback.

    The torque is ``u = clip(kappa_c(x) + lambda_c(x) (K xi_c(x) + v), -u_max, u_max)`` with the
    controller's model (subscript c), applied to the plant's model. With the plant equal to the
    controller and no torque limits, ``xi(x(t))`` follows :class:`ExactClosedLoop` up to RK4's
    O(h^4) error.

    Model mismatch: the linearizing torque contains ``J Ke^-1 sigma`` with ``sigma ~ Ke ddq``, so
    an error in the controller's estimate of ``ddq`` (e.g. from a link-mass error ``eps``) enters
    the fourth derivative multiplied by about ``Ke / M``. For stiff joints this destabilises the
    loop at small mismatches: for ``uniform_arm(1)`` (Ke = 2000 N m/rad, M = 4.5 kg m^2) with
    poles -2 ... -3.5 a 10 % heavier link already gives an unstable equilibrium (by the closed-loop
    Jacobian's eigenvalues) while 1-2 % is stable. Blow-ups are reported through ``ok`` and the
    rollout's flag, never silently.

    Args:
        arm: the controller's model.
        design: the linear design (``K``).
        dt: control period, s.
        substeps: RK4 steps per control period (step ``h = dt / substeps``).
        plant: parameters (or arm) of the simulated plant; default the controller's.
        torque_limits: (N,) or scalar ``u_max`` in N m; default unlimited.
    """

    def __init__(
        self,
        arm: ElasticArm,
        design: LinearDesign,
        dt: float,
        substeps: int = 10,
        plant: ArmParameters | ElasticArm | None = None,
        torque_limits: float | np.ndarray | None = None,
    ) -> None:
        dt, substeps = _check_period("PlantClosedLoop", dt, substeps)
        if design.n_links != arm.n_links:
            raise ValueError(
                f"PlantClosedLoop: design has {design.n_links} links, arm has {arm.n_links}"
            )
        if isinstance(plant, ArmParameters):
            plant = ElasticArm(plant)
        if plant is not None and plant.n_links != arm.n_links:
            raise ValueError(f"PlantClosedLoop: plant has {plant.n_links} links, arm {arm.n_links}")
        n = arm.n_links
        if torque_limits is None:
            umax = np.full(n, np.inf)
        else:
            umax = np.broadcast_to(np.asarray(torque_limits, dtype=np.float64), (n,)).copy()
            if np.any(np.isnan(umax)) or np.any(umax <= 0):
                raise ValueError(f"PlantClosedLoop: torque_limits must be > 0, got {umax}")
        self.arm = arm
        self.design = design
        self.dt = dt
        self.substeps = int(substeps)
        self.plant = plant if plant is not None else arm
        self.torque_limits = umax
        self._same = plant is None or plant.params == arm.params
        self._K = np.ascontiguousarray(design.K, dtype=np.float64)

    def step(self, x: np.ndarray, v: np.ndarray) -> PlantStep:
        """Advance one control period under constant ``v``; (4N,) or (B, 4N)."""
        x = np.asarray(x, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        single = x.ndim == 1
        xb = np.ascontiguousarray(x.reshape(1, -1) if single else x)
        if v.shape != (xb.shape[0], self.arm.n_links):
            v = np.broadcast_to(v, (xb.shape[0], self.arm.n_links))
        vb = np.ascontiguousarray(v)
        out = np.empty_like(xb)
        peak = np.zeros(xb.shape[0])
        _k.rk4_closed_loop_batch(
            self.arm.model, self.plant.model, self._same, self._K, vb, self.torque_limits,
            xb, self.dt / self.substeps, self.substeps, out, peak,
        )  # fmt: skip
        if single:
            return PlantStep(out[0], peak[0], bool(np.isfinite(out).all()))
        return PlantStep(out, peak, np.isfinite(out).all(axis=1))

    def rollout(self, x0: np.ndarray, v_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """States at period boundaries, (T + 1, 4N), the peak torque per period (T,), and whether
        the whole rollout stayed finite (it stops early, filling NaN, when it did not)."""
        v_seq = np.asarray(v_seq, dtype=np.float64)
        xs = np.full((v_seq.shape[0] + 1, 4 * self.arm.n_links), np.nan)
        peaks = np.full(v_seq.shape[0], np.nan)
        xs[0] = x0
        for k in range(v_seq.shape[0]):
            res = self.step(xs[k], v_seq[k])
            if not res.ok:
                return xs, peaks, False
            xs[k + 1] = res.x
            peaks[k] = res.peak_torque
        return xs, peaks, True


def simulate_reference_batch(
    arm: ElasticArm,
    design: LinearDesign,
    x0: np.ndarray,
    v_seq: np.ndarray,
    dt: float,
    *,
    samples_per_period: int = 1,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    group: int = 64,
) -> np.ndarray:
    """:func:`simulate_reference` for many start states at once: groups of ``group`` states are
    stacked into one system and integrated by one ``solve_ivp`` (DOP853) call per control period.

    The closed loop is the controller's model under its linearizing torque with the plant's own
    forward dynamics (the mass matrix solve of the arm model, not the accelerations the
    linearization computes). The step size control of ``solve_ivp`` uses the RMS norm over the
    stacked system, so the error of one state is controlled to ``sqrt(group)`` times the
    tolerances at worst.

    Args:
        arm: the arm model (also the plant).
        design: the linear design.
        x0: (B, 4N) start states.
        v_seq: (T, N) input per period, rad/s^4 (the same for every state).
        dt: control period, s.
        samples_per_period: states returned per period.
        rtol, atol: ``solve_ivp`` tolerances.
        group: states per stacked system.

    Returns:
        (T * samples_per_period + 1, B, 4N) states at ``t = j dt / samples_per_period``.
    """
    from scipy.integrate import solve_ivp  # scipy.integrate only where it runs

    loop = PlantClosedLoop(arm, design, dt, 1)
    n = arm.n_links
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    v_seq = np.asarray(v_seq, dtype=np.float64)
    if x0.shape[1] != 4 * n:
        raise ValueError(f"simulate_reference_batch: x0 must be (B, {4 * n}), got {x0.shape}")
    if int(group) < 1:
        raise ValueError("simulate_reference_batch: group must be >= 1")
    m = int(samples_per_period)
    out = np.empty((v_seq.shape[0] * m + 1, x0.shape[0], 4 * n))
    out[0] = x0
    t_eval = dt * np.arange(1, m + 1) / m
    for g0 in range(0, x0.shape[0], int(group)):
        x = x0[g0 : g0 + int(group)].reshape(-1)
        b = x.shape[0] // (4 * n)
        dx = np.empty((b, 4 * n))
        for k in range(v_seq.shape[0]):
            vk = np.ascontiguousarray(np.broadcast_to(v_seq[k], (b, n)))

            def rhs(_t, y, vk=vk, dx=dx, b=b):
                _k.closed_loop_rhs_batch(
                    loop.arm.model, loop.plant.model, loop._same, loop._K, vk, loop.torque_limits,
                    np.ascontiguousarray(y.reshape(b, 4 * n)), dx,
                )  # fmt: skip
                return dx.reshape(-1).copy()

            sol = solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
            if not sol.success:
                raise RuntimeError(
                    f"simulate_reference_batch: solve_ivp failed in period {k}: {sol.message}"
                )
            out[1 + k * m : 1 + (k + 1) * m, g0 : g0 + b] = sol.y.T.reshape(m, b, 4 * n)
            x = sol.y[:, -1]
    return out


def simulate_reference(
    arm: ElasticArm,
    design: LinearDesign,
    x0: np.ndarray,
    v_seq: np.ndarray,
    dt: float,
    *,
    plant: ArmParameters | ElasticArm | None = None,
    torque_limits: float | np.ndarray | None = None,
    samples_per_period: int = 1,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> np.ndarray:
    """Tight reference integration of the plant-mode closed loop with ``solve_ivp`` (DOP853).

    Each control period is integrated separately (the input is discontinuous at period
    boundaries), restarting the integrator there.

    Returns:
        (T * samples_per_period + 1, 4N) states at ``t = j dt / samples_per_period``.
    """
    from scipy.integrate import solve_ivp  # scipy.integrate only where it runs

    loop = PlantClosedLoop(arm, design, dt, 1, plant=plant, torque_limits=torque_limits)
    n = arm.n_links
    v_seq = np.asarray(v_seq, dtype=np.float64)
    m = int(samples_per_period)
    out = np.empty((v_seq.shape[0] * m + 1, 4 * n))
    out[0] = x = np.asarray(x0, dtype=np.float64)
    dx = np.empty(4 * n)
    for k in range(v_seq.shape[0]):
        vk = np.ascontiguousarray(v_seq[k])

        def rhs(_t, y, vk=vk):
            _k.closed_loop_rhs_single(
                loop.arm.model, loop.plant.model, loop._same, loop._K, vk, loop.torque_limits,
                np.ascontiguousarray(y), dx,
            )  # fmt: skip
            return dx.copy()

        t_eval = dt * np.arange(1, m + 1) / m
        sol = solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
        if not sol.success:
            raise RuntimeError(f"simulate_reference: solve_ivp failed in period {k}: {sol.message}")
        out[1 + k * m : 1 + (k + 1) * m] = sol.y.T
        x = sol.y[:, -1]
    return out
