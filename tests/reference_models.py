"""Independent references for the link dynamics of the planar elastic-joint arm (tests only).

Two references, both built from :class:`ej_gym.model.params.ArmParameters` and the physical
conventions
of docs/theory.md#model only (no formula is taken from ``ej_gym``):

1. A rigid-body model in pinocchio (the main reference): a chain of N revolute joints about z,
   joint 0 at the origin, joint k+1 at ``(l_k, 0, 0)`` in link k's frame. Link k is a body of mass
   ``m_k`` with centre of mass ``(c_k, 0, 0)`` and ``Izz = I_k`` about it. Motor i >= 1 is a body of
   mass ``mr_i`` and ``Izz = Jm_i`` appended to link i-1 at its tip ``(l_{i-1}, 0, 0)`` (reduced
   Spong model: the rotor's own spin is not in the link dynamics). Motor 0 is on the fixed base.
   Gravity ``(0, -g, 0)``. M(q) from CRBA, ``C(q, dq) dq + g(q)`` from RNEA with zero acceleration,
   forward dynamics from ABA.

2. A numerical Euler-Lagrange reference (small N): body positions from planar forward kinematics
   (chained 2-D frames), body velocities by complex-step differentiation of those positions
   (exact to rounding), the kinetic energy ``T = sum 0.5 m |v|^2 + 0.5 Izz w^2`` and the potential
   ``V = g sum m y``. ``M = d^2 T / d dq^2`` (exact, T is quadratic in dq); the bias is
   ``d/dt(dT/d dq) - M ddq - dT/dq + dV/dq = (dM/dq . dq) dq - dT/dq + dV/dq``, the q-derivatives
   of T by an 8th-order central difference, those of V by complex step.

Every public function takes numpy arrays and returns plain numpy float arrays; pinocchio objects
stay inside this module (one cached model per parameter set).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ej_gym.model.params import ArmParameters

__all__ = [
    "el_bias_forces",
    "el_gravity",
    "el_mass_matrix",
    "reference_bias_forces",
    "reference_gravity",
    "reference_link_acceleration",
    "reference_mass_matrix",
    "reference_state_derivative",
]


# --------------------------------------------------------------------------------------------
# 1. pinocchio rigid-body reference
# --------------------------------------------------------------------------------------------


def _body_inertia(pin: Any, mass: float, com_x: float, izz: float) -> Any:
    """A pinocchio Inertia: mass at (com_x, 0, 0), rotational inertia about the COM diag(.., izz).

    Ixx and Iyy are set positive (they do not enter planar motion about z).
    """
    ixx = iyy = max(izz, 1e-6)
    return pin.Inertia(float(mass), np.array([float(com_x), 0.0, 0.0]), np.diag([ixx, iyy, izz]))


@functools.lru_cache(maxsize=64)
def _pinocchio_model(params: ArmParameters) -> tuple[Any, Any]:
    import pinocchio as pin

    n = params.n_links
    model = pin.Model()
    model.name = f"planar_elastic_{n}r"
    parent = 0  # the universe
    for k in range(n):
        if k == 0:
            placement = pin.SE3.Identity()
        else:
            placement = pin.SE3(np.eye(3), np.array([params.link_lengths[k - 1], 0.0, 0.0]))
        joint_id = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint_{k}")
        # Link k, inertia about its COM.
        model.appendBodyToJoint(
            joint_id,
            _body_inertia(pin, params.link_masses[k], params.link_coms[k], params.link_inertias[k]),
            pin.SE3.Identity(),
        )
        parent = joint_id
        # Motor k+1 rides at the tip of link k (its stator mass and its rotor inertia turning
        # with link k). It is placed as a point body with Izz = Jm_{k+1} at the tip.
        if k + 1 < n:
            tip = pin.SE3(np.eye(3), np.array([params.link_lengths[k], 0.0, 0.0]))
            model.appendBodyToJoint(
                joint_id,
                _body_inertia(pin, params.motor_masses[k + 1], 0.0, params.motor_inertias[k + 1]),
                tip,
            )
    model.gravity.linear = np.array([0.0, -params.gravity, 0.0])
    assert model.nq == n and model.nv == n
    return model, model.createData()


def _as_state(params: ArmParameters, v: Any, name: str) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (params.n_links,):
        raise ValueError(f"{name}: expected shape ({params.n_links},), got {arr.shape}")
    return arr


def reference_mass_matrix(params: ArmParameters, q: Any) -> np.ndarray:
    """M(q), (N, N), by pinocchio's CRBA (upper triangle symmetrised)."""
    import pinocchio as pin

    model, data = _pinocchio_model(params)
    upper = np.triu(np.array(pin.crba(model, data, _as_state(params, q, "q")), dtype=np.float64))
    return upper + np.triu(upper, 1).T


def reference_bias_forces(params: ArmParameters, q: Any, dq: Any) -> np.ndarray:
    """C(q, dq) dq + g(q), (N,), by pinocchio's RNEA with zero acceleration."""
    import pinocchio as pin

    model, data = _pinocchio_model(params)
    zero = np.zeros(params.n_links)
    tau = pin.rnea(model, data, _as_state(params, q, "q"), _as_state(params, dq, "dq"), zero)
    return np.array(tau, dtype=np.float64)


def reference_gravity(params: ArmParameters, q: Any) -> np.ndarray:
    """g(q), (N,), by pinocchio's generalized gravity."""
    import pinocchio as pin

    model, data = _pinocchio_model(params)
    return np.array(
        pin.computeGeneralizedGravity(model, data, _as_state(params, q, "q")), dtype=np.float64
    )


def reference_link_acceleration(params: ArmParameters, q: Any, dq: Any, tau: Any) -> np.ndarray:
    """ddq = M(q)^-1 (tau - C(q, dq) dq - g(q)), (N,), by pinocchio's ABA."""
    import pinocchio as pin

    model, data = _pinocchio_model(params)
    ddq = pin.aba(
        model,
        data,
        _as_state(params, q, "q"),
        _as_state(params, dq, "dq"),
        _as_state(params, tau, "tau"),
    )
    return np.array(ddq, dtype=np.float64)


def reference_state_derivative(params: ArmParameters, x: Any, u: Any) -> np.ndarray:
    """dx for x = (q, theta, dq, dtheta), (4N,), of the elastic-joint model (docs/theory.md#model).

    Link:  M q'' + C q' + g + Ke (q - theta) + Fq q' = 0       (q'' by ABA)
    Motor: J theta'' + Ke (theta - q) + Ftheta theta' = u,      J = Jm r^2
    """
    n = params.n_links
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (4 * n,):
        raise ValueError(f"x: expected shape ({4 * n},), got {x.shape}")
    u = _as_state(params, u, "u")
    q, theta, dq, dtheta = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
    spring = params.stiffness * (theta - q)  # torque of the spring on the link
    tau = spring - params.link_damping * dq
    ddq = reference_link_acceleration(params, q, dq, tau)
    j_reflected = params.motor_inertias * params.gear_ratios**2
    ddtheta = (u - spring - params.motor_damping * dtheta) / j_reflected
    return np.concatenate([dq, dtheta, ddq, ddtheta])


# --------------------------------------------------------------------------------------------
# 2. numerical Euler-Lagrange reference (energies in terms of body positions)
# --------------------------------------------------------------------------------------------

_CS_STEP = 1e-30  # complex-step size (no subtractive cancellation, exact to rounding)
# 8th-order central first-difference weights for offsets 1..4 (f(x+kh) - f(x-kh)) / h.
_FD_WEIGHTS = np.array([4.0 / 5.0, -1.0 / 5.0, 4.0 / 105.0, -1.0 / 280.0])
_FD_STEP = 1e-2


def _bodies(params: ArmParameters) -> list[tuple[int, float, float, float]]:
    """Rigid bodies as (carrying link k, mass, x offset in link k's frame, Izz)."""
    n = params.n_links
    out = []
    for k in range(n):
        out.append(
            (k, float(params.link_masses[k]), float(params.link_coms[k]), params.link_inertias[k])
        )
        if k + 1 < n:
            out.append(
                (
                    k,
                    float(params.motor_masses[k + 1]),
                    float(params.link_lengths[k]),
                    float(params.motor_inertias[k + 1]),
                )
            )
    return out


def _kinematics(params: ArmParameters, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body positions (n_bodies, 2) and orientations (n_bodies,), for real or complex q.

    Forward kinematics by chaining planar frames: frame k is rotated by q_k relative to frame
    k-1 and its origin sits at (l_{k-1}, 0) in frame k-1.
    """
    n = params.n_links
    dtype = np.result_type(q.dtype, np.float64)
    rot = np.eye(2, dtype=dtype)
    origin = np.zeros(2, dtype=dtype)
    angle = np.zeros((), dtype=dtype)
    frames = []
    for k in range(n):
        if k > 0:
            origin = origin + rot @ np.array([params.link_lengths[k - 1], 0.0])
        c, s = np.cos(q[k]), np.sin(q[k])
        rot = rot @ np.array([[c, -s], [s, c]], dtype=dtype)
        angle = angle + q[k]
        frames.append((origin, rot, angle))
    pos, ang = [], []
    for k, _m, x_off, _izz in _bodies(params):
        origin, rot, angle = frames[k]
        pos.append(origin + rot @ np.array([x_off, 0.0]))
        ang.append(angle)
    return np.array(pos), np.array(ang)


def _body_jacobians(params: ArmParameters, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d(position)/dq (n_bodies, 2, N) and d(angle)/dq (n_bodies, N), by complex step."""
    n = params.n_links
    jp, ja = [], []
    for j in range(n):
        qc = q.astype(np.complex128)
        qc[j] += 1j * _CS_STEP
        p, a = _kinematics(params, qc)
        jp.append(p.imag / _CS_STEP)
        ja.append(a.imag / _CS_STEP)
    return np.stack(jp, axis=-1), np.stack(ja, axis=-1)


def _kinetic_energy(params: ArmParameters, q: np.ndarray, dq: np.ndarray) -> float:
    jp, ja = _body_jacobians(params, q)
    v = jp @ dq  # (n_bodies, 2) body COM velocities
    w = ja @ dq  # (n_bodies,) body angular velocities
    bodies = _bodies(params)
    mass = np.array([b[1] for b in bodies])
    izz = np.array([b[3] for b in bodies])
    return float(0.5 * np.sum(mass * np.sum(v * v, axis=1)) + 0.5 * np.sum(izz * w * w))


def _potential_energy(params: ArmParameters, q: np.ndarray) -> Any:
    pos, _ang = _kinematics(params, q)
    mass = np.array([b[1] for b in _bodies(params)])
    return params.gravity * np.sum(mass * pos[:, 1])


def _central_difference(f: Any, x0: np.ndarray, direction: np.ndarray) -> Any:
    """d/ds f(x0 + s direction) at s = 0, 8th-order central difference."""
    acc = 0.0
    for k, w in enumerate(_FD_WEIGHTS, start=1):
        acc = acc + w * (f(x0 + k * _FD_STEP * direction) - f(x0 - k * _FD_STEP * direction))
    return acc / _FD_STEP


def el_mass_matrix(params: ArmParameters, q: Any) -> np.ndarray:
    """M(q) = d^2 T / d dq^2 by polarisation of the (exactly quadratic) kinetic energy."""
    q = _as_state(params, q, "q")
    n = params.n_links
    eye = np.eye(n)
    t_single = [_kinetic_energy(params, q, eye[i]) for i in range(n)]
    m = np.empty((n, n))
    for i in range(n):
        m[i, i] = 2.0 * t_single[i]
        for j in range(i + 1, n):
            m[i, j] = m[j, i] = (
                _kinetic_energy(params, q, eye[i] + eye[j]) - t_single[i] - t_single[j]
            )
    return m


def el_gravity(params: ArmParameters, q: Any) -> np.ndarray:
    """g(q) = dV/dq by complex step."""
    q = _as_state(params, q, "q")
    out = np.empty(params.n_links)
    for j in range(params.n_links):
        qc = q.astype(np.complex128)
        qc[j] += 1j * _CS_STEP
        out[j] = np.imag(_potential_energy(params, qc)) / _CS_STEP
    return out


def el_bias_forces(params: ArmParameters, q: Any, dq: Any) -> np.ndarray:
    """C(q, dq) dq + g(q) = (dM/dq . dq) dq - dT/dq + dV/dq from the Lagrangian."""
    q = _as_state(params, q, "q")
    dq = _as_state(params, dq, "dq")
    n = params.n_links
    # d/dt of dT/d(dq) at fixed ddq = 0 is (d/ds M(q + s dq)) dq.
    speed = float(np.linalg.norm(dq))
    if speed == 0.0:
        return el_gravity(params, q)
    m_dot = speed * _central_difference(lambda qq: el_mass_matrix(params, qq), q, dq / speed)
    eye = np.eye(n)
    dt_dq = np.array(
        [
            _central_difference(lambda qq: _kinetic_energy(params, qq, dq), q, eye[i])
            for i in range(n)
        ]
    )
    return m_dot @ dq - dt_dq + el_gravity(params, q)
