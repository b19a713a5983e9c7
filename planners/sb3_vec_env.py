"""``SB3VecEnv``: Stable-Baselines3's ``VecEnv`` interface over the natively batched
``ej_gym/ElasticArm-v0`` (one compiled call steps every arm).

SB3 trains on its own ``VecEnv`` API, which Gymnasium's vector env does not implement (SB3 resets
a finished env within the same ``step`` and reports ``infos`` as one dict per env; Gymnasium's
vector env resets on the next step and reports one array per key). :class:`SB3VecEnv` gives the
batched kernel of :class:`~ej_gym.envs.ElasticArmVectorEnv` that API with SB3's semantics exactly,
so it is a drop-in replacement for ``DummyVecEnv([lambda: gym.make("ej_gym/ElasticArm-v0")] * B)``
(same seeds, same observations, rewards, dones and infos; a test checks it step by step).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
    VecEnvWrapper,
)

from ej_gym.envs import task_kernels as _tk
from ej_gym.envs.elastic_arm import ElasticArmEnv
from ej_gym.envs.elastic_arm_vector import ElasticArmVectorEnv
from ej_gym.envs.shared import StepInfo, make_renderer, requested_state, reset_infos

__all__ = ["SB3JointVelocityAction", "SB3VecEnv"]

_RENDER_MODES = (None, "rgb_array")
# attributes whose per-arm values are the arm's own (the others are shared by every arm)
_PER_ARM = ("state", "xi", "np_random")
_SHARED = ("scenario", "arm", "design", "simulation", "render_mode", "metadata", "spec",
           "action_space", "observation_space", "unwrapped")  # fmt: skip


class SB3VecEnv(VecEnv):
    """``num_envs`` arms of ``ej_gym/ElasticArm-v0`` as one SB3 ``VecEnv``.

    Semantics are those of SB3's ``DummyVecEnv`` of single envs:

    - ``reset()`` resets every arm; the seeds set by :meth:`seed` (``seed + i`` for arm i) and
      the options set by ``set_options`` apply to that reset only. Arm i draws its starts from
      its own generator, as the i-th single env does.
    - ``step(actions)`` steps every arm; an arm whose episode ends (terminated or truncated)
      is reset at once: its returned observation is the first of the new episode, its info has
      ``terminal_observation`` (the last observation of the finished one) and every info has
      ``TimeLimit.truncated`` (truncated and not terminated). The new episode's reset info goes
      to ``reset_infos[i]``.
    - ``rewards`` are float32, ``dones`` bool, ``infos`` one dict per arm with the single env's
      keys and types (``collision``, ``in_goal``, ``min_clearance``, ``peak_torque``,
      ``numerical_failure``, ``v``, the reward terms; ``is_success`` on an episode's last step,
      which SB3's ``EvalCallback`` and RL Zoo read for success rates).
    - ``get_attr``: shared attributes (``scenario``, ``arm``, ``design``, ``simulation``,
      ``render_mode``, ``metadata``, ``spec``, and the single env's ``action_space`` and
      ``observation_space``) and per-arm ones (``state``, ``xi``, ``np_random``).
      ``env_method``: ``reset`` (of the chosen arms, with ``seed`` and ``options``),
      ``render``. ``set_attr``: the arms share one task, so no attribute can be set per arm
      (raises). ``env_is_wrapped``: False (no Gymnasium wrappers).
    - ``render()`` (``render_mode="rgb_array"``) tiles one frame per arm (``get_images``).

    Wrap it in SB3's ``VecMonitor`` for episode statistics (``DummyVecEnv`` users put a
    ``Monitor`` in every env) and ``VecNormalize`` as usual. Gymnasium wrappers of the single env
    (``CertifyRollouts``, ``JointVelocityAction``) do not apply here.

    Args:
        num_envs: B, the number of arms.
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: frame width and height, pixels.
        **make_kwargs: keywords of ``gym.make("ej_gym/ElasticArm-v0", ...)`` (scenario,
            simulation, reward_weights, track_torque, ...; see
            :class:`~ej_gym.envs.ElasticArmEnv`).

    Raises:
        ValueError: a bad ``num_envs``, ``render_mode`` or env keyword (named); a positive
            ``reward_weights.certificate`` (the certificate term needs ``CertifyRollouts``).
    """

    def __init__(
        self,
        num_envs: int,
        *,
        render_mode: str | None = None,
        render_size: int = 600,
        **make_kwargs: Any,
    ) -> None:
        if render_mode not in _RENDER_MODES:
            raise ValueError(f"render_mode: must be one of {_RENDER_MODES}, got {render_mode!r}")
        for key in ("trail_length", "num_envs"):
            if key in make_kwargs:
                raise ValueError(f"{key}: not a keyword of SB3VecEnv")
        self._venv = ElasticArmVectorEnv(num_envs, **make_kwargs)
        self._task = self._venv.task
        if self._task.reward_weights.certificate > 0.0:
            raise ValueError(
                "reward_weights.certificate: SB3VecEnv does not certify episodes; use a "
                "DummyVecEnv of CertifyRollouts-wrapped envs (ej-gym train does so by itself)"
            )
        self.scenario = self._venv.scenario
        self.arm = self._venv.arm
        self.design = self._venv.design
        self.simulation = self._task.simulation
        self.spec = None
        self._render_mode = render_mode
        self.render_size = int(render_size)
        self._renderer: Any = None
        self._rngs: list[np.random.Generator] = [
            seeding.np_random()[0] for _ in range(self._venv.num_envs)
        ]
        self._has_reset = False
        self._actions: np.ndarray | None = None
        super().__init__(
            self._venv.num_envs,
            self._venv.single_observation_space,
            self._venv.single_action_space,
        )
        fps = round(1.0 / float(self.scenario.control_period))
        self.metadata: dict[str, Any] = {**ElasticArmEnv.metadata, "render_fps": fps}

    # -- VecEnv API --------------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        """Reset every arm (seeds and options of :meth:`seed` / ``set_options`` used once)."""
        rows = np.arange(self.num_envs)
        x0 = np.empty((self.num_envs, 4 * self.scenario.n_links))
        for i in rows:
            x0[i] = self._initial_state(int(i), self._seeds[i], self._options[i])
        self._task.reset_rows(rows, x0)
        self._has_reset = True
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._reset_info(rows)
        return self._task.observe()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (num_envs, N) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every arm with the stored actions; finished arms are reset (SB3's convention)."""
        if not self._has_reset:
            raise RuntimeError("SB3VecEnv: call reset() before step()")
        if self._actions is None:
            raise RuntimeError("SB3VecEnv: step_wait() without step_async()")
        a = np.asarray(self._actions, dtype=np.float64)
        self._actions = None
        shape = (self.num_envs, self.scenario.n_links)
        if a.shape != shape:
            raise ValueError(f"actions: must have shape {shape}, got {a.shape}")
        task = self._task
        stats, v, failure = task.step_raw(a, "actions")  # raises on a non-finite action
        rewards = stats[:, _tk.S_REWARD].astype(np.float32)
        terminated = task.flags[:, _tk.F_TERMINATED].copy()
        truncated = task.flags[:, _tk.F_TRUNCATED].copy()
        dones = terminated | truncated
        obs = task.observe()
        infos = StepInfo.rows(
            task, stats, v, failure, ("TimeLimit.truncated", (truncated & ~terminated).tolist())
        )
        if dones.any():
            rows = np.flatnonzero(dones)
            for i in rows:
                infos[i]["terminal_observation"] = obs[i].copy()
            task.reset_rows(rows, task.sample_initial_states([self._rngs[i] for i in rows]))
            obs[rows] = task.obs[rows]
            for i, info in zip(rows, self._reset_info(rows), strict=True):
                self.reset_infos[i] = info
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Nothing to release (no subprocesses)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next :meth:`reset`: ``seed + i`` for arm i (SB3's convention)."""
        return super().seed(seed)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of each chosen arm (see the class docstring for the names)."""
        idx = self._get_indices(indices)
        if attr_name in _PER_ARM:
            return [self._arm_attr(attr_name, i) for i in idx]
        if attr_name in _SHARED:
            if attr_name == "render_mode":
                value: Any = self._render_mode
            elif attr_name == "action_space":
                value = self._venv.single_action_space
            elif attr_name == "observation_space":
                value = self._venv.single_observation_space
            elif attr_name == "unwrapped":
                value = self
            else:
                value = getattr(self, attr_name)
            return [value for _ in idx]
        raise AttributeError(
            f"SB3VecEnv: no attribute {attr_name!r} per arm; known {sorted(_PER_ARM + _SHARED)}"
        )

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the arms share one compiled task (raises ``AttributeError``)."""
        raise AttributeError(
            f"SB3VecEnv: cannot set {attr_name!r} per arm (the arms share one task); "
            "build a new SB3VecEnv with the keyword instead"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """``reset`` (``seed=``, ``options=``; returns ``(obs, info)`` per arm), ``render``
        (one frame per arm) or ``get_wrapper_attr`` of the chosen arms."""
        idx = self._get_indices(indices)
        if method_name == "reset":
            return self._reset_arms(idx, *method_args, **method_kwargs)
        if method_name == "render":
            return [self._render_arm(i) for i in idx]
        if method_name == "get_wrapper_attr":
            return [self.get_attr(method_args[0], [i])[0] for i in idx]
        raise AttributeError(
            f"SB3VecEnv: no method {method_name!r} per arm; known ['get_wrapper_attr', "
            "'render', 'reset']"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """False for every arm: the arms are not Gymnasium envs, nothing wraps them."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per arm (None each without ``render_mode="rgb_array"``)."""
        if self._render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        return [self._render_arm(i) for i in range(self.num_envs)]

    # -- helpers -----------------------------------------------------------------------------

    @property
    def task(self) -> Any:
        """The :class:`~ej_gym.envs.core.ArmTask` of the B arms."""
        return self._task

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int | np.integer):
            idx = [int(indices)]
        else:
            idx = [int(i) for i in indices]
        for i in idx:
            if not 0 <= i < self.num_envs:
                raise IndexError(f"indices: {i} is not an arm of 0..{self.num_envs - 1}")
        return idx

    def _initial_state(self, i: int, seed: int | None, options: dict[str, Any] | None) -> Any:
        """Arm i's start, as ``ElasticArmEnv.reset(seed=seed, options=options)`` draws it (the
        options checked as the single env checks them)."""
        x0 = requested_state(self._task, dict(options or {}))
        if seed is not None:
            self._rngs[i] = seeding.np_random(seed)[0]
        if x0 is not None:
            return x0
        q, dq = self._task.sample_initial(self._rngs[i])
        return self.scenario.initial_state(q, dq)

    def _reset_arms(
        self, idx: Iterable[int], seed: int | None = None, options: dict[str, Any] | None = None
    ) -> list[tuple[np.ndarray, dict[str, Any]]]:
        rows = np.array(list(idx), dtype=np.int64)
        x0 = np.array([self._initial_state(int(i), seed, options) for i in rows])
        self._task.reset_rows(rows, x0.reshape(len(rows), -1))
        infos = self._reset_info(rows)
        for i, info in zip(rows, infos, strict=True):
            self.reset_infos[i] = info
        if len(rows) == self.num_envs:
            self._has_reset = True
        return [(self._task.obs[i].copy(), info) for i, info in zip(rows, infos, strict=True)]

    def _reset_info(self, rows: np.ndarray) -> list[dict[str, Any]]:
        info = reset_infos(self._task, rows)
        return [
            {"collision": c, "in_goal": g, "min_clearance": m}
            for c, g, m in zip(
                info["collision"].tolist(), info["in_goal"].tolist(),
                info["min_clearance"].tolist(), strict=True,
            )
        ]  # fmt: skip

    def _arm_attr(self, name: str, i: int) -> Any:
        if name == "np_random":
            return self._rngs[i]
        if name == "xi":
            return self._task.xi[i].copy()
        if self.simulation == "plant":
            return self._task.x[i].copy()
        return self.arm.state_from_xi(self._task.xi[i])

    def _render_arm(self, i: int) -> np.ndarray | None:
        if self._render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = make_renderer(
                self.scenario, self.render_size, self._render_mode,
                float(self.metadata["render_fps"]),
            )  # fmt: skip
        task = self._task
        t = task.steps[i] * task.dt
        return self._renderer.render(
            task.xi[i, : self.scenario.n_links],
            info_text=[f"arm {i}", f"t = {t:.2f} s", f"goal margin = {task.margin[i]:.3f}"],
        )


class SB3JointVelocityAction(VecEnvWrapper):
    """:class:`~ej_gym.wrappers.JointVelocityAction` for :class:`SB3VecEnv`: the actions (B, N)
    are joint-velocity targets, turned into the arms' actions by the same servo
    (:class:`~ej_gym.wrappers.VelocityServo`) at every arm's period-start state; each arm's
    transitions equal a ``DummyVecEnv`` env's in ``JointVelocityAction``.
    ``infos[i]["joint_velocity_target"]`` holds arm i's target, rad/s.

    Args:
        venv: an :class:`SB3VecEnv` (possibly in SB3 wrappers that keep its actions, such as
            ``VecMonitor``; put ``VecNormalize`` outside this wrapper).
        servo_bandwidth, speed_fraction: as ``JointVelocityAction``'s.

    Raises:
        ValueError: ``venv`` not over an :class:`SB3VecEnv`; bad servo arguments; at ``step``,
            actions of the wrong shape or non-finite.
    """

    def __init__(
        self, venv: VecEnv, *, servo_bandwidth: float = 8.0, speed_fraction: float = 1.0
    ) -> None:
        from ej_gym.wrappers import VelocityServo

        base = venv.unwrapped
        if not isinstance(base, SB3VecEnv):
            raise ValueError(
                f"SB3JointVelocityAction: venv must be over an SB3VecEnv, got {type(base).__name__}"
            )
        super().__init__(venv)
        self._base = base
        self.servo = VelocityServo(base.scenario, base.design, servo_bandwidth, speed_fraction)
        self._targets = np.zeros((self.num_envs, base.scenario.n_links))

    def reset(self) -> np.ndarray:
        """Reset every env (SB3's semantics)."""
        obs = self.venv.reset()
        assert isinstance(obs, np.ndarray)  # SB3VecEnv's observations are one array
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Send the servo's ``v`` for the joint-velocity targets ``actions``."""
        shape = (self.num_envs, self.servo.n_links)
        if np.shape(actions) != shape:
            raise ValueError(f"actions: must have shape {shape}, got {np.shape(actions)}")
        self._targets = self.servo.targets(actions, "actions")
        self.venv.step_async(self.servo.env_actions(self._base.task.xi, self._targets))

    def step_wait(self) -> VecEnvStepReturn:
        """The step's results, each info with its joint-velocity target."""
        obs, rewards, dones, infos = self.venv.step_wait()
        for info, u in zip(infos, self._targets.copy(), strict=True):
            info["joint_velocity_target"] = u
        return obs, rewards, dones, infos
