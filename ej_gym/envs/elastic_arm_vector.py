"""Natively batched ``ej_gym/ElasticArm-v0``: B arms advanced by one compiled call per step."""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from ej_gym.envs.arguments import real_array
from ej_gym.envs.core import ArmTask, RewardWeights, all_finite, observation_bounds
from ej_gym.envs.shared import (
    check_render_arguments,
    checked_start_states,
    episode_success,
    make_renderer,
    make_task,
    reset_infos,
)
from ej_gym.model.params import ArmParameters
from ej_gym.task.scenario import Scenario

__all__ = ["ElasticArmVectorEnv"]


class ElasticArmVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~ej_gym.envs.elastic_arm.ElasticArmEnv` in one array.

    ``gym.make_vec("ej_gym/ElasticArm-v0", num_envs=B, vectorization_mode="vector_entry_point")``
    builds it; every keyword of the single env is accepted. Transitions equal B
    single envs': ``reset(seed=s)`` seeds arm i like a single env's ``reset(seed=s + i)``
    (Gymnasium's convention), and both run the same batched kernels.

    Autoreset follows Gymnasium's ``NEXT_STEP`` mode: the step after an arm's episode ends
    resets that arm (its action is ignored, reward 0, not terminated or truncated) and returns its
    first observation. ``info`` holds one array per key with a boolean mask ``info["_key"]``
    (False for the arms that were being reset).

    Failure policy as the single env's: invalid actions or ``reset`` arguments raise
    ``ValueError`` naming the argument and change nothing (start states that overflow
    included); an arm whose state becomes non-finite
    (either mode) stays at its last finite state and is truncated with
    ``info["numerical_failure"]``, then autoreset.

    Rendering (``render_mode="rgb_array"``), as Gymnasium's ``SyncVectorEnv``: :meth:`render`
    returns a tuple of B frames ``(render_size, render_size, 3)`` uint8, arm i's frame as the
    single env i would draw it (its end-effector trail of ``trail_length`` points, its time and
    goal margin), so Gymnasium's vector rendering wrappers tile them.

    ``info["is_success"]`` (with its mask ``info["_is_success"]`` True only for the arms whose
    episode ended at this step) is the single env's: True when the episode ended in the Goal.

    ## Version History
    - v0: initial version.
    - v0, later: the ``goal_dwell`` option, as the single env's.
    - v0, later: ``info["is_success"]`` at an arm's episode end, as the single env's (a new info
      key; the transitions are unchanged).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    # Parameters: the env's public arguments, typed keywords one by one, are the Gymnasium
    # contract (gym.make forwards its kwargs to them; help() and type checkers show each one).
    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | os.PathLike[str] | Scenario = "paper-5r",
        *,
        n_links: int | None = None,
        obstacles: Any = None,
        control_period: float | None = None,
        t_max: float | None = None,
        simulation: str = "exact",
        plant_substeps: int = 12,
        collision_substeps: int = 2,
        plant_params: ArmParameters | None = None,
        torque_limits: Any = None,
        track_torque: bool = True,
        reward_weights: RewardWeights | dict[str, float] | None = None,
        goal_dwell: float = 0.0,
        render_mode: str | None = None,
        render_size: int = 600,
        trail_length: int = 100,
    ) -> None:
        if isinstance(num_envs, bool) or not (
            isinstance(num_envs, int | np.integer) and num_envs >= 1
        ):
            raise ValueError(f"num_envs: must be a positive integer, got {num_envs!r}")
        check_render_arguments(
            render_mode, self.metadata["render_modes"], render_size, trail_length,
            " (the vector env returns one frame per arm)",
        )  # fmt: skip
        self.num_envs = int(num_envs)
        self._task = make_task(self.num_envs, scenario, {
            "n_links": n_links, "obstacles": obstacles, "control_period": control_period,
            "t_max": t_max, "simulation": simulation, "plant_substeps": plant_substeps,
            "collision_substeps": collision_substeps, "plant_params": plant_params,
            "torque_limits": torque_limits, "track_torque": track_torque,
            "reward_weights": reward_weights, "goal_dwell": goal_dwell,
        })  # fmt: skip
        self.scenario = self._task.scenario
        self.arm = self._task.arm
        self.design = self._task.design
        n = self.scenario.n_links
        self.single_action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        low, high = observation_bounds(self.scenario)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.scenario.control_period)}
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self._trails: list[deque] = [deque(maxlen=int(trail_length)) for _ in range(num_envs)]
        self._renderer: Any = None
        self._rngs: list[np.random.Generator] = [seeding.np_random()[0] for _ in range(num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=np.bool_)
        self._has_reset = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every arm; ``seed=s`` seeds arm i with ``s + i`` (or a list of seeds).
        ``options={"x0": (B, 4N) states}`` starts the arms from given states. Invalid arguments
        raise ``ValueError`` before anything changes."""
        x0 = None
        if options is not None:
            if not isinstance(options, Mapping):
                raise ValueError(
                    f"options: must be a dict with key 'x0' or None, got {type(options).__name__} "
                    f"{options!r}"
                )
            unknown = set(options) - {"x0"}
            if unknown:
                raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; known ['x0']")
            if "x0" in options:
                x0 = real_array(options["x0"], "reset options: x0")
                shape = (self.num_envs, 4 * self.scenario.n_links)
                if x0.shape != shape or not np.all(np.isfinite(x0)):
                    raise ValueError(f"reset options: x0 must be finite states of shape {shape}")
                # raises here, before the reset, where a state is unusable
                checked_start_states(self._task, x0, 'reset options: options["x0"]')
        rngs = list(self._rngs)
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer | list | tuple):
                raise ValueError(f"seed: must be an integer or a list of them, got {seed!r}")
            seeds = (
                [int(seed) + i for i in range(self.num_envs)]
                if isinstance(seed, int | np.integer)
                else seed
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds, got {len(seeds)}")
            for i, s in enumerate(seeds):
                if s is not None:
                    rngs[i] = seeding.np_random(s)[0]
        self._rngs = rngs
        self._np_random = self._rngs[0]
        rows = np.arange(self.num_envs)
        self._task.reset_rows(rows, self._sample(rows) if x0 is None else x0)
        self._needs_reset[:] = False
        self._has_reset = True
        self._update_trails(rows)
        info = reset_infos(self._task, rows)
        return self._task.observe(), self._with_masks(info, np.ones(self.num_envs, dtype=np.bool_))

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply one normalised action per arm, (B, N) in [-1, 1], for one control period."""
        if not self._has_reset:
            raise RuntimeError("ElasticArmVectorEnv: call reset() before step()")
        a = real_array(actions, "actions")
        shape = (self.num_envs, self.scenario.n_links)
        if a.shape != shape:
            raise ValueError(f"actions: must have shape {shape}, got {np.shape(actions)}")
        resetting = self._needs_reset
        any_reset = bool(resetting.any())
        if any_reset:
            a = a.copy()
            a[resetting] = 0.0  # (a non-finite action there still raises, as before)
            if not all_finite(np.ascontiguousarray(actions, dtype=np.float64)):
                raise ValueError("actions: must be finite")
        task = self._task
        info = task.step(a, "actions")  # the per-arm arrays, each a fresh copy
        reward = info.pop("reward")
        terminated = info.pop("terminated")
        truncated = info.pop("truncated")
        success = episode_success(task)
        if any_reset:
            rows = np.flatnonzero(resetting)
            task.reset_rows(rows, self._sample(rows))
            reward[rows] = 0.0
            terminated[rows] = False
            truncated[rows] = False
            self._update_trails(rows)
        self._update_trails(np.flatnonzero(~resetting), clear=False)
        self._needs_reset = terminated | truncated
        out = self._with_masks(info, ~resetting)
        out["is_success"] = success
        out["_is_success"] = self._needs_reset.copy()  # only the arms whose episode ended
        return task.observe(), reward, terminated, truncated, out

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One rgb frame per arm (see the class docstring); None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. e.g. "
                'gym.make_vec("ej_gym/ElasticArm-v0", vectorization_mode="vector_entry_point", '
                'render_mode="rgb_array")'
            )
            return None
        if not self._has_reset:
            raise RuntimeError("ElasticArmVectorEnv: call reset() before render()")
        if self._renderer is None:
            self._renderer = make_renderer(self.scenario, self.render_size, "rgb_array")
        task, n = self._task, self.scenario.n_links
        frames = []
        for i in range(self.num_envs):
            text = [f"t = {task.steps[i] * task.dt:.2f} s", f"goal margin = {task.margin[i]:.3f}"]
            trail = np.array(self._trails[i])
            frames.append(self._renderer.render(task.xi[i, :n], trail=trail, info_text=text))
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the renderer, if one was opened."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _update_trails(self, rows: np.ndarray, clear: bool = True) -> None:
        """Append the arms' end-effector positions to their trails (cleared first on a reset)."""
        if self.render_mode is None:
            return
        tips = self._task.joints[:, -1]
        for i in rows:
            if clear:
                self._trails[i].clear()
            self._trails[i].append(tips[i].copy())

    @property
    def task(self) -> ArmTask:
        """The :class:`~ej_gym.envs.core.ArmTask` of the B arms (its arrays are the state)."""
        return self._task

    def _sample(self, rows: np.ndarray) -> np.ndarray:
        """Initial states (len(rows), 4N), arm i drawing from its own generator exactly as a
        single env's reset does; the states are then built in one batched call."""
        return self._task.sample_initial_states([self._rngs[i] for i in rows])

    @staticmethod
    def _with_masks(info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for key, value in info.items():
            out[key] = value
            out[f"_{key}"] = mask.copy()
        return out
