"""The planar elastic-joint arm (Spong's reduced model) and its exact feedback linearization.

Model (paper eqs. 17-18, docs/theory.md#model), state ``x = (q, theta, dq, dtheta)``::

    M(q) q'' + C(q, q') q' + g(q) + Ke (q - theta) + Fq q' = 0
    J theta'' + Ke (theta - q) + Ftheta theta' = u,            J_i = Jm_i r_i^2

Feedback linearization (paper eqs. 23-26, docs/theory.md#feedback-linearization): with
``eta = C q' + g`` and total time derivatives along the motion,

    q''''  = M^-1 ( Ke J^-1 (u - Ke (theta - q) - Ftheta theta') - sigma ),
    sigma  = (M'' + Ke) q'' + (2 M' + Fq) q''' + eta'',

so ``u = kappa(x) + lambda(x) w`` with ``lambda = J Ke^-1 M`` and
``kappa = J Ke^-1 sigma + Ke (theta - q) + Ftheta theta'`` gives ``q'''' = w`` exactly. The linear
coordinates are ``xi = (q, q', q'', q''')``; the map ``x -> xi`` is a global diffeomorphism
(``M`` is positive definite) with the explicit inverse :meth:`ElasticArm.state_from_xi`.

All derivatives are closed-form (differentiated by hand, see :mod:`ej_gym.model.arm_kernels`), exact
to floating-point rounding. Every method takes a single state (1-D) or a batch (leading axis).
"""

from __future__ import annotations

import numpy as np

from ej_gym.model import arm_kernels as _k
from ej_gym.model.params import ArmParameters

__all__ = ["ElasticArm", "joint_positions", "model_constants"]

Model = tuple[
    np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]


def model_constants(params: ArmParameters) -> Model:
    """The constant arrays of the closed-form dynamics, ``(D, d, G, grav, ke, fq, fth, jr)``.

    ``D = sum_bodies m L L^T`` and ``G = sum_bodies m L``, where a body's lever vector ``L`` has
    ``L_a = l_a`` for the links before the body and ``L_k = c_k`` on its own link ``k`` (for motor
    ``j >= 2``, carried at the tip of link ``j - 1``: ``L_a = l_a`` for ``a <= j - 1``).
    ``d_k = I_k + Jm_{k+1}`` (the rotor of motor ``k + 1`` turns with link ``k``).
    """
    n = params.n_links
    lengths = params.link_lengths
    D = np.zeros((n, n))
    G = np.zeros(n)
    for k in range(n):  # links
        lever = np.zeros(n)
        lever[:k] = lengths[:k]
        lever[k] = params.link_coms[k]
        D += params.link_masses[k] * np.outer(lever, lever)
        G += params.link_masses[k] * lever
    for j in range(1, n):  # motors carried by link j - 1 (0-based)
        lever = np.zeros(n)
        lever[:j] = lengths[:j]
        D += params.motor_masses[j] * np.outer(lever, lever)
        G += params.motor_masses[j] * lever
    d = params.link_inertias.copy()
    d[:-1] += params.motor_inertias[1:]
    return (
        np.ascontiguousarray(D),
        d,
        G,
        float(params.gravity),
        np.array(params.stiffness),
        np.array(params.link_damping),
        np.array(params.motor_damping),
        np.array(params.reflected_motor_inertias),
    )


def joint_positions(q: np.ndarray, link_lengths: np.ndarray) -> np.ndarray:
    """Forward kinematics: positions of joints 1..N and the end-effector, base at the origin.

    Args:
        q: joint angles, rad, shape (..., N) (relative angles; link k points along
            ``phi_k = q_1 + ... + q_k`` measured from +x).
        link_lengths: (N,), m.

    Returns:
        (..., N + 1, 2) positions, m: row 0 is the base (0, 0), row N the end-effector.
    """
    q = np.asarray(q, dtype=np.float64)
    phi = np.cumsum(q, axis=-1)
    steps = np.stack([np.cos(phi), np.sin(phi)], axis=-1) * np.asarray(link_lengths)[:, None]
    out = np.zeros((*q.shape[:-1], q.shape[-1] + 1, 2))
    np.cumsum(steps, axis=-2, out=out[..., 1:, :])
    return out


class ElasticArm:
    """Dynamics of a planar N-link elastic-joint arm, with its exact feedback linearization.

    Args:
        params: the arm's physical parameters.

    Attributes:
        params: the parameters (immutable).
        n_links: N.
        constants: the constant arrays of the closed form (see :func:`model_constants`).
        model: the same packed into one flat array, the form the compiled kernels take.

    Shapes: ``q, dq, w, u`` are (N,) or (B, N); ``x, xi`` are (4N,) or (B, 4N) with layouts
    ``x = (q, theta, dq, dtheta)`` and ``xi = (q, dq, ddq, dddq)``. Units: rad, rad/s, rad/s^2,
    rad/s^3, rad/s^4 (w), N m (u).

    Raises:
        ValueError: on inputs of the wrong shape or with non-finite entries, naming the argument;
            and when the mass matrix is not numerically positive definite (never for valid
            parameters: ``M`` is a Gram matrix of positive masses and inertias).
    """

    def __init__(self, params: ArmParameters) -> None:
        if not isinstance(params, ArmParameters):
            raise TypeError(f"ElasticArm: params must be ArmParameters, got {type(params)!r}")
        self.params = params
        self.n_links = params.n_links
        self.constants = model_constants(params)
        self.model = _k.pack_model(*self.constants)

    def __repr__(self) -> str:
        return f"ElasticArm(n_links={self.n_links})"

    def __getstate__(self) -> dict:
        return {"params": self.params}

    def __setstate__(self, state: dict) -> None:
        type(self).__init__(self, state["params"])

    # -- input handling ---------------------------------------------------------------------

    def _batch(self, name: str, a: np.ndarray, width: int) -> tuple[np.ndarray, bool]:
        arr = np.asarray(a, dtype=np.float64)
        single = arr.ndim == 1
        if single:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != width:
            raise ValueError(
                f"ElasticArm: {name} must have shape ({width},) or (B, {width}), got {np.shape(a)}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"ElasticArm: {name} has non-finite entries")
        # one array type for the kernels (C order, writeable): a read-only view would compile
        # every kernel a second time
        return np.require(arr, requirements=("C", "W")), single

    @staticmethod
    def _check(bad: int, what: str) -> None:
        if bad:
            raise ValueError(
                f"ElasticArm.{what}: mass matrix not positive definite at {bad} state(s)"
            )

    # -- rigid-body terms -------------------------------------------------------------------

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Link inertia matrix ``M(q)``, kg m^2; (N, N) or (B, N, N)."""
        qb, single = self._batch("q", q, self.n_links)
        out = np.empty((qb.shape[0], self.n_links, self.n_links))
        _k.mass_matrix_batch(self.model, qb, out)
        return out[0] if single else out

    def bias_forces(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``eta(q, dq) = C(q, dq) dq + g(q)``, N m; (N,) or (B, N)."""
        qb, single = self._batch("q", q, self.n_links)
        dqb, _ = self._batch("dq", dq, self.n_links)
        if qb.shape != dqb.shape:
            raise ValueError(f"ElasticArm: q and dq shapes differ: {qb.shape} vs {dqb.shape}")
        out = np.empty_like(qb)
        _k.bias_forces_batch(self.model, qb, dqb, out)
        return out[0] if single else out

    def state_derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Open-loop vector field ``dx/dt = f(x) + g(x) u`` (paper eq. 20)."""
        xb, single = self._batch("x", x, 4 * self.n_links)
        ub, _ = self._batch("u", u, self.n_links)
        if ub.shape[0] != xb.shape[0]:
            raise ValueError(f"ElasticArm: x has {xb.shape[0]} rows but u has {ub.shape[0]}")
        out = np.empty_like(xb)
        self._check(_k.state_derivative_batch(self.model, xb, ub, out), "state_derivative")
        return out[0] if single else out

    # -- linearizing coordinates and torque -------------------------------------------------

    def xi(self, x: np.ndarray) -> np.ndarray:
        """Linear coordinates ``xi(x) = (q, q', q'', q''')`` along the unforced link equation."""
        xb, single = self._batch("x", x, 4 * self.n_links)
        out = np.empty_like(xb)
        self._check(_k.xi_batch(self.model, xb, out), "xi")
        return out[0] if single else out

    def state_from_xi(self, xi: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`xi`: ``theta = q + Ke^-1 (M q'' + eta + Fq q')``, and ``theta'`` from
        the differentiated link equation ``theta' = q' + Ke^-1 (M q''' + M' q'' + eta' + Fq q'')``.
        """
        sb, single = self._batch("xi", xi, 4 * self.n_links)
        out = np.empty_like(sb)
        _k.state_from_xi_batch(self.model, sb, out)
        return out[0] if single else out

    def linearizing_torque(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Motor torque ``u = kappa(x) + lambda(x) w`` that makes ``q'''' = w`` exactly, N m."""
        xb, single = self._batch("x", x, 4 * self.n_links)
        wb, _ = self._batch("w", w, self.n_links)
        if wb.shape[0] != xb.shape[0]:
            raise ValueError(f"ElasticArm: x has {xb.shape[0]} rows but w has {wb.shape[0]}")
        out = np.empty_like(wb)
        self._check(_k.linearizing_torque_batch(self.model, xb, wb, out), "linearizing_torque")
        return out[0] if single else out

    def kappa(self, x: np.ndarray) -> np.ndarray:
        """Drift part of the linearizing torque, ``kappa(x) = u(x, w = 0)``, N m."""
        xb = np.asarray(x, dtype=np.float64)
        return self.linearizing_torque(xb, np.zeros((*xb.shape[:-1], self.n_links)))

    def decoupling_matrix(self, x: np.ndarray) -> np.ndarray:
        """``lambda(x) = J Ke^-1 M(q)``, the input gain of the linearizing torque, N m s^4/rad."""
        xb = np.asarray(x, dtype=np.float64)
        n = self.n_links
        scale = (self.constants[7] / self.constants[4])[:, None]
        return scale * self.mass_matrix(xb[..., :n])

    def rest_state(self, q: np.ndarray) -> np.ndarray:
        """The equilibrium at link angles ``q`` with zero velocities: ``theta = q + Ke^-1 g(q)``
        (static balance of the springs against gravity); (4N,) or (B, 4N)."""
        qb, single = self._batch("q", q, self.n_links)
        xi = np.zeros((qb.shape[0], 4 * self.n_links))
        xi[:, : self.n_links] = qb
        x = self.state_from_xi(xi)
        return x[0] if single else x

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Forward kinematics, (..., N + 1, 2), m (see :func:`joint_positions`)."""
        return joint_positions(q, self.params.link_lengths)
