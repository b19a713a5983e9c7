"""``JointVelocityAction``: act on an :class:`~ej_gym.envs.ElasticArmEnv` with joint-velocity
targets, turned into the env's input ``v`` by a stabilising velocity servo."""

from __future__ import annotations

from typing import Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "JOINT_VELOCITY_ENV_ID",
    "JointVelocityAction",
    "JointVelocityActionVector",
    "VelocityServo",
    "make_joint_velocity_env",
    "make_joint_velocity_vector_env",
    "velocity_servo_gains",
]

JOINT_VELOCITY_ENV_ID = "ej_gym/ElasticArmJointVelocity-v0"
"""The Gymnasium id of the task acted on through :class:`JointVelocityAction`
(:func:`make_joint_velocity_env`). Another action space, another env id (Gymnasium's
convention): a policy trained here gives joint-velocity targets, which
``ej_gym/ElasticArm-v0`` would read as the input ``v`` (the spaces match, the meaning does
not)."""


def velocity_servo_gains(
    design: Any, control_period: float, bandwidth: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gains ``(F, g)`` of the velocity servo ``v = F . xi + g u`` (per link) for a design.

    With the env's loop ``q'''' = w = K xi + v`` (per link, ``xi = (q, dq, ddq, dddq)``), the
    input ``v = -K xi + w_s`` with ``w_s = -p^3 (dq - u) - 3 p^2 ddq - 3 p dddq`` would give the
    joint velocity a triple pole at ``-p`` if it were applied continuously. The env holds ``v``
    over each control period, so the loop is the sampled one ``xi_{k+1} = M xi_k + Gamma g u``
    with ``M = Phi + Gamma F`` (:meth:`~ej_gym.model.linear.LinearDesign.discretize`). It does not
    depend on ``q`` (a constant shift of ``q`` shifts ``K xi`` and ``-K xi`` alike), so the
    velocity part ``y = (dq, ddq, dddq)`` has the fixed point ``y* = (I - M_yy)^-1 Gamma_y g u``
    for a constant ``u``; ``g = p^3 / kappa``, with ``kappa`` the first entry of
    ``(I - M_yy)^-1 Gamma_y p^3``, makes ``dq* = u`` exactly (with ``g = p^3`` the hold leaves
    about 1 % of the target unmet on the presets).

    Args:
        design: the :class:`~ej_gym.model.linear.LinearDesign` (its ``K`` (N, 4) and
            ``discretize``).
        control_period: the hold time of ``v``, s.
        bandwidth: ``p``, rad/s, > 0.

    Returns:
        ``F`` (N, 4), rad/s^4 per unit of each ``xi`` entry, and ``g`` (N,), rad/s^3.
    """
    p = float(bandwidth)
    K = np.asarray(design.K, dtype=np.float64)
    servo = np.array([0.0, -(p**3), -3.0 * p**2, -3.0 * p])
    F = -K + servo[None, :]
    phi, gamma = design.discretize(float(control_period))  # (N, 4, 4), (N, 4)
    g = np.empty(K.shape[0])
    for i in range(K.shape[0]):
        closed = phi[i] + np.outer(gamma[i], F[i])
        y = np.linalg.solve(np.eye(3) - closed[1:, 1:], gamma[i, 1:] * p**3)
        g[i] = p**3 / y[0]
    return F, g


class VelocityServo:
    """The servo of :class:`JointVelocityAction` for B arms at once (the single and the vector
    wrapper both use it, so they map actions alike).

    Args:
        scenario: the task (its ``max_joint_speed``, ``action_scale`` and ``control_period``).
        design: the :class:`~ej_gym.model.linear.LinearDesign` of the env.
        servo_bandwidth: the servo's triple pole, rad/s, > 0.
        speed_fraction: the largest target as a fraction of ``max_joint_speed``, in (0, 1].

    Raises:
        ValueError: a bad ``servo_bandwidth`` or ``speed_fraction`` (named).
    """

    def __init__(
        self, scenario: Any, design: Any, servo_bandwidth: float = 8.0, speed_fraction: float = 1.0
    ) -> None:
        if not (isinstance(servo_bandwidth, int | float) and np.isfinite(servo_bandwidth)
                and servo_bandwidth > 0):  # fmt: skip
            raise ValueError(
                f"JointVelocityAction: servo_bandwidth must be a finite number > 0 (rad/s), got "
                f"{servo_bandwidth!r}"
            )
        if not (isinstance(speed_fraction, int | float) and 0 < speed_fraction <= 1):
            raise ValueError(
                f"JointVelocityAction: speed_fraction must be in (0, 1], got {speed_fraction!r}"
            )
        n = scenario.n_links
        self.n_links = n
        self.servo_bandwidth = float(servo_bandwidth)
        self.speed_fraction = float(speed_fraction)
        self.max_speed = self.speed_fraction * np.broadcast_to(
            np.asarray(scenario.max_joint_speed, dtype=np.float64), (n,)
        )
        self.action_scale = np.broadcast_to(
            np.asarray(scenario.action_scale, dtype=np.float64), (n,)
        ).copy()
        self.F, self.g = velocity_servo_gains(design, scenario.control_period, self.servo_bandwidth)

    def targets(self, action: np.ndarray, name: str = "action") -> np.ndarray:
        """Joint-velocity targets ``u`` (B, N), rad/s, of normalised actions (B, N).

        Raises:
            ValueError: ``"<name>: ..."`` for a wrong shape or a non-finite entry.
        """
        a = np.asarray(action, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.n_links:
            raise ValueError(f"{name}: must have shape (B, {self.n_links}), got {np.shape(action)}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name}: must be finite, got {a}")
        return np.clip(a, -1.0, 1.0) * self.max_speed

    def inputs(self, xi: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The servo's ``v`` (B, N), rad/s^4, at states ``xi`` (B, 4N) for targets ``u`` (B, N),
        before the env's clipping to ``action_scale``."""
        blocks = np.asarray(xi, dtype=np.float64).reshape(-1, 4, self.n_links)
        return np.einsum("nk,bkn->bn", self.F, blocks) + self.g * np.asarray(targets)

    def env_actions(self, xi: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The env's normalised actions (B, N): ``clip(v / action_scale, -1, 1)``."""
        return np.clip(self.inputs(xi, targets) / self.action_scale, -1.0, 1.0)


class JointVelocityAction(gym.ActionWrapper[np.ndarray, np.ndarray, np.ndarray],
                          gym.utils.RecordConstructorArgs):  # fmt: skip
    """The action is a joint-velocity target within the scenario's speed limits; a velocity
    servo in the linear coordinates turns it into the env's input ``v`` (rad/s^4).

    Exploring with raw ``v`` on a chain of four integrators mostly collides; a velocity target
    is what the kinodynamic demonstrator (``control="velocity"``) and the DAgger expert steer
    through. Each control period, at the period's start state ``xi`` (read from the env)::

        u = speed_fraction * max_joint_speed * clip(action, -1, 1)        # rad/s, per link
        v = -K xi - p^3 dq - 3 p^2 ddq - 3 p dddq + g u                     # velocity_servo_gains
        env action = clip(v / action_scale, -1, 1)

    and the env holds that ``v`` over the period (``g``, close to ``p^3``, corrects for that
    hold: the sampled loop's joint velocity converges to a constant ``u`` exactly). Designed as a
    triple pole at ``-servo_bandwidth`` in continuous time, the sampled loop's poles are about
    0.90 per 0.02 s period (zero action: the arm comes to rest and stays there). The servo
    saturates at the env's action bounds, so a far target is reached more slowly.

    Certificates are unchanged: the env reports the ``v`` it actually applied (after the
    clipping) in ``info["v"]``, which is what :class:`~ej_gym.wrappers.CertifyRollouts` records
    and certifies, in either wrapper order. ``info["joint_velocity_target"]`` holds ``u``.

    Observation space, rewards and the other ``info`` keys are the env's.

    Args:
        env: an :class:`~ej_gym.envs.ElasticArmEnv`, possibly wrapped.
        servo_bandwidth: the servo's triple pole, rad/s (default 8, as the kinodynamic
            demonstrator's).
        speed_fraction: the largest target as a fraction of the scenario's
            ``max_joint_speed``, in (0, 1].

    Raises:
        ValueError: an env without ``scenario``, ``design`` and ``xi``; a bad
            ``servo_bandwidth`` or ``speed_fraction``; a non-finite action or one of the wrong
            shape (at ``step``, the state unchanged).
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        *,
        servo_bandwidth: float = 8.0,
        speed_fraction: float = 1.0,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, servo_bandwidth=servo_bandwidth, speed_fraction=speed_fraction
        )
        gym.ActionWrapper.__init__(self, env)
        base = env.unwrapped
        scenario = getattr(base, "scenario", None)
        design = getattr(base, "design", None)
        if scenario is None or design is None or not hasattr(base, "xi"):
            raise ValueError(
                "JointVelocityAction: env must be an ElasticArmEnv (needs unwrapped.scenario, "
                f".design and .xi), got {type(base).__name__}"
            )
        servo = VelocityServo(scenario, design, servo_bandwidth, speed_fraction)
        n = scenario.n_links
        self.scenario = scenario
        self.design = design
        self.servo = servo
        self.servo_bandwidth = servo.servo_bandwidth
        self.speed_fraction = servo.speed_fraction
        self.max_speed = servo.max_speed
        self.action_scale = servo.action_scale
        self._F, self._g = servo.F, servo.g
        self._n = n
        self._target = np.zeros(n)
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)

    def target(self, action: np.ndarray) -> np.ndarray:
        """The joint-velocity target ``u`` (N,), rad/s, of a normalised action."""
        if np.shape(action) != (self._n,):
            raise ValueError(f"action: must have shape ({self._n},), got {np.shape(action)}")
        return self.servo.targets(np.asarray(action)[None, :])[0]

    def servo_input(self, xi: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The servo's ``v`` (N,), rad/s^4, at state ``xi`` (4N,) for target ``u`` (N,), before
        the env's clipping to ``action_scale``."""
        return self.servo.inputs(np.asarray(xi)[None, :], np.asarray(target)[None, :])[0]

    def action(self, action: np.ndarray) -> np.ndarray:
        """The env's normalised action for a velocity-target action (see the class docstring)."""
        u = self.target(action)
        self._target = u
        base = cast(Any, self.env.unwrapped)  # has .xi (checked at construction)
        return self.servo.env_actions(base.xi[None, :], u[None, :])[0]

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env with the servo's input; ``info["joint_velocity_target"]`` is ``u``."""
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        info["joint_velocity_target"] = self._target.copy()
        return obs, reward, terminated, truncated, info


class JointVelocityActionVector(gym.vector.VectorActionWrapper):
    """:class:`JointVelocityAction` for the native vector env
    (:class:`~ej_gym.envs.ElasticArmVectorEnv`): actions (B, N) are joint-velocity targets, and
    the same servo (:class:`VelocityServo`), evaluated at every arm's period-start state
    ``task.xi``, turns them into the env's actions. Arm i's transitions equal those of a single
    env in :class:`JointVelocityAction` given arm i's actions. ``info["joint_velocity_target"]``
    (B, N) holds the targets (with its mask ``info["_joint_velocity_target"]``, as the env's
    other keys).

    Args:
        env: an :class:`~ej_gym.envs.ElasticArmVectorEnv`, possibly wrapped.
        servo_bandwidth, speed_fraction: as :class:`JointVelocityAction`'s.

    Raises:
        ValueError: an env without ``scenario``, ``design`` and ``task``; bad servo arguments;
            at ``step``, actions of the wrong shape or non-finite (the state unchanged).
    """

    def __init__(
        self, env: gym.vector.VectorEnv, *, servo_bandwidth: float = 8.0,
        speed_fraction: float = 1.0,
    ) -> None:  # fmt: skip
        super().__init__(env)
        base = env.unwrapped
        scenario = getattr(base, "scenario", None)
        design = getattr(base, "design", None)
        if scenario is None or design is None or not hasattr(base, "task"):
            raise ValueError(
                "JointVelocityActionVector: env must be an ElasticArmVectorEnv (needs "
                f"unwrapped.scenario, .design and .task), got {type(base).__name__}"
            )
        self.servo = VelocityServo(scenario, design, servo_bandwidth, speed_fraction)
        self._targets = np.zeros((base.num_envs, scenario.n_links))

    def actions(self, actions: np.ndarray) -> np.ndarray:
        """The env's actions (B, N) for velocity-target actions (B, N)."""
        shape = (self.num_envs, self.servo.n_links)
        if np.shape(actions) != shape:
            raise ValueError(f"actions: must have shape {shape}, got {np.shape(actions)}")
        u = self.servo.targets(actions, "actions")
        self._targets = u
        base = cast(Any, self.env.unwrapped)  # has .task (checked at construction)
        return self.servo.env_actions(base.task.xi, u)

    def step(self, actions: np.ndarray) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the vector env with the servo's ``v`` for the joint-velocity targets ``actions``."""
        obs, reward, terminated, truncated, info = self.env.step(self.actions(actions))
        info["joint_velocity_target"] = self._targets.copy()
        mask = info.get("_collision")
        info["_joint_velocity_target"] = (
            np.ones(self.num_envs, dtype=np.bool_) if mask is None else mask.copy()
        )
        return obs, reward, terminated, truncated, info


def make_joint_velocity_env(
    *, servo_bandwidth: float = 8.0, speed_fraction: float = 1.0, **env_kwargs: Any
) -> JointVelocityAction:
    """The entry point of :data:`JOINT_VELOCITY_ENV_ID`: an
    :class:`~ej_gym.envs.ElasticArmEnv` (``env_kwargs``, as ``ej_gym/ElasticArm-v0`` takes
    them) in :class:`JointVelocityAction` (``servo_bandwidth``, ``speed_fraction``).

    Raises:
        ValueError: the env's or the wrapper's (named).
    """
    from ej_gym.envs.elastic_arm import ElasticArmEnv

    env = ElasticArmEnv(**env_kwargs)
    return JointVelocityAction(env, servo_bandwidth=servo_bandwidth, speed_fraction=speed_fraction)


def make_joint_velocity_vector_env(
    num_envs: int = 1,
    *,
    servo_bandwidth: float = 8.0,
    speed_fraction: float = 1.0,
    **env_kwargs: Any,
) -> JointVelocityActionVector:
    """The vector entry point of :data:`JOINT_VELOCITY_ENV_ID` (``gym.make_vec(...,
    vectorization_mode="vector_entry_point")``): an :class:`~ej_gym.envs.ElasticArmVectorEnv`
    of ``num_envs`` arms in :class:`JointVelocityActionVector`.

    Raises:
        ValueError: the env's or the wrapper's (named).
    """
    from ej_gym.envs.elastic_arm_vector import ElasticArmVectorEnv

    env = ElasticArmVectorEnv(num_envs, **env_kwargs)
    return JointVelocityActionVector(
        env, servo_bandwidth=servo_bandwidth, speed_fraction=speed_fraction
    )
