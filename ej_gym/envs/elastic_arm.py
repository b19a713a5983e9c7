"""``ej_gym/ElasticArm-v0``: a planar elastic-joint arm behind its exact feedback linearization."""

from __future__ import annotations

import os
from collections import deque
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ej_gym.envs import task_kernels as _tk
from ej_gym.envs.arguments import real_array
from ej_gym.envs.core import RewardWeights, observation_bounds
from ej_gym.envs.shared import (
    StepInfo,
    check_render_arguments,
    make_renderer,
    make_task,
    requested_state,
    reset_infos,
    resolve_scenario,
)
from ej_gym.model.params import ArmParameters
from ej_gym.task.scenario import Scenario

if TYPE_CHECKING:
    from ej_gym.envs.rendering import ArmRenderer

__all__ = ["ElasticArmEnv", "resolve_scenario"]


class ElasticArmEnv(gym.Env[np.ndarray, np.ndarray]):
    """A planar N-link elastic-joint arm in a reach-avoid task, controlled through its exact
    feedback linearization: the agent chooses the new input ``v`` of ``w = K xi + v``.

    The arm (``x = (q, theta, dq, dtheta)``, 4N states) is feedback-linearized into N chains of
    four integrators, ``q'''' = w``, and the linear feedback ``w = K xi + v`` of the scenario's
    :class:`~ej_gym.model.linear.LinearDesign` makes the loop stable. The agent's action sets ``v``,
    held constant over each control period. The end-effector must enter the Goal region before
    ``t_max`` without any link touching an obstacle.

    ## Action space
    ``Box(-1, 1, (N,), float32)``: the normalised input; the physical input is
    ``v = action_scale * clip(action, -1, 1)`` in rad/s^4 (``info["v"]``).

    ## Observation space
    ``Box(low, high, (5N + 6,), float32)`` with finite bounds
    (:func:`~ej_gym.envs.core.observation_bounds`; the observation is clipped to them: ``xi`` at
    +-1e6, goal margin and clearances at twice the reach, time fraction at 1):

    - ``[0, 4N)``: the linear coordinates ``xi = (q, dq, ddq, dddq)``, N each (rad, rad/s,
      rad/s^2, rad/s^3);
    - ``[4N, 4N+2)``: end-effector position, m;
    - ``[4N+2, 4N+4)``: goal reference point (disk centre, polygon centroid, or the
      end-effector at a joint-box goal's centre), m;
    - ``4N+4``: goal margin, the signed distance to the goal's boundary, positive inside (m; rad
      for a joint-box goal);
    - ``[4N+5, 5N+5)``: per-link clearance to the nearest obstacle (distance minus half-width),
      capped at twice the reach, m;
    - ``5N+5``: elapsed time over ``t_max``.

    ## Rewards
    ``r = progress * (m_{k+1} - m_k) + success * [in goal] - collision * [collision]
    - action * mean(a^2)`` with ``m`` the goal margin (:class:`~ej_gym.envs.core.RewardWeights`,
    defaults 10, 10, 10, 1e-3). The terms are in ``info`` as ``reward_progress``,
    ``reward_success``, ``reward_collision``, ``reward_action``. A certificate term
    (``reward_weights.certificate``, default 0) is paid at an episode's end by
    :class:`~ej_gym.wrappers.CertifyRollouts`, which certifies the episode.

    ## Starting state
    A rest configuration drawn uniformly from the scenario's Init box (motor angles from the
    static balance; with a velocity box, velocities drawn too and ``xi = (q, dq, 0, 0)``). Options
    of ``reset``: ``{"x0": state}`` or ``{"q0": angles, "dq0": velocities}`` start elsewhere.

    ## Episode end
    Terminated when the end-effector is in the Goal (margin >= 0) or a link collides (clearance
    <= 0 at any of the ``collision_substeps`` sub-samples of the period); truncated at ``t_max``.
    With ``goal_dwell > 0`` the Goal ends the episode only once the end-effector has settled
    there: in the Goal at ``ceil(goal_dwell / control_period) + 1`` consecutive period ends
    (leaving it restarts the count; the success reward is paid at every period ending in the
    Goal). The episode's signal then runs on inside the Goal, so ``CertifyRollouts`` certifies
    it with a larger goal margin.

    Stepping on after ``terminated`` or ``truncated`` without ``reset`` (outside the Gymnasium
    API) warns once per ended episode, as Gymnasium's checker does, and goes on: the arm moves on
    from the episode's last state under the new action and the step's results are reported as
    usual (a collision or the Goal may end it again; the step count keeps growing, so ``t_max``
    stays passed). ``reset`` starts the next episode.

    ## Failure policy
    An action that is not finite, of the wrong shape, or not real numbers (booleans, complex
    numbers and strings are refused), and malformed ``reset`` options, raise ``ValueError``
    naming the argument and leave the env unchanged (state, step count and random generator);
    so do start states that overflow (``reset(options={"q0": [1e308, ...]})``: the absolute
    angles are not finite), naming ``options["q0"]``.
    A numerical blow-up truncates the episode with ``info["numerical_failure"] = True`` in
    either mode: a non-finite state (or, in plant mode, a singular mass matrix; in exact mode the
    linear recursion can overflow under a huge ``action_scale``). The arm then stays at the last
    finite state, which the observation shows; the step has no collision and no progress reward.

    ## Info
    ``collision``, ``in_goal``, ``min_clearance`` (m, over the checked sub-samples),
    ``peak_torque`` (N m; exact mode: at both ends of the period, plant mode: at every RK4
    stage; NaN with ``track_torque=False``), ``v`` (rad/s^4), ``numerical_failure``, reward terms.
    With torque limits in exact mode also ``motor_torque`` ((N,) N m, the commanded torque at
    the period's end) and ``torque_limit_exceeded`` (at either end of the period; see
    ``terminate_on_torque_limit``). On an episode's last step (``terminated`` or ``truncated``)
    also ``is_success``: True when
    the episode ended in the Goal (terminated there without a collision; with ``goal_dwell``,
    settled), False for a collision, ``t_max`` or a numerical failure. SB3's ``Monitor``,
    ``EvalCallback`` and RL Zoo read this key for success rates; ``in_goal`` is kept.

    ## Arguments
    ``gym.make("ej_gym/ElasticArm-v0", scenario="paper-5r", ...)`` forwards every keyword below.

    Args:
        scenario: preset name, TOML path (``str`` or ``pathlib.Path``) or
            :class:`~ej_gym.task.scenario.Scenario`.
        n_links: override the number of links (see ``Scenario.with_overrides``).
        obstacles: override the obstacles (``False``: none).
        control_period: override the control period, s.
        t_max: override the horizon, s.
        simulation: ``"exact"`` (default; exact discretisation, no integration error) or
            ``"plant"`` (RK4 integration of the nonlinear arm under the linearizing torque).
        plant_substeps: RK4 steps per control period in plant mode (default 12: under uniformly
            random full-scale actions plant and exact mode then agree to 4e-7 rad over the
            400-step paper-5r horizon; 8 gives 2e-6, 16 gives 1.3e-7; see scripts/bench.py).
        collision_substeps: collision sub-samples per control period.
        plant_params: parameters of the simulated plant in plant mode (model mismatch).
        torque_limits: motor torque limits, N m, applied in plant mode: one number or N, > 0
            (``inf``: unlimited); default the scenario's.
        track_torque: compute ``info["peak_torque"]`` (``True`` or ``False``).
        terminate_on_torque_limit: with torque limits in exact mode, end the episode
            (``terminated``, ``is_success`` False) when the commanded torque exceeds them at
            either end of a period; it is reported in ``info["torque_limit_exceeded"]`` either
            way (default False).
        reward_weights: a :class:`~ej_gym.envs.core.RewardWeights` or a dict of its fields.
        goal_dwell: seconds the end-effector must stay in the Goal before the episode ends
            there (default 0: on entering it); see "Episode end".
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        render_size: frame width and height, pixels, >= 1.
        trail_length: end-effector positions kept for the rendered trail, >= 0.

    Raises:
        ValueError: an invalid argument, naming it (a scenario's errors are
            :class:`~ej_gym.task.scenario.ScenarioError`).

    Attributes:
        arm: the :class:`~ej_gym.model.dynamics.ElasticArm`.
        design: the :class:`~ej_gym.model.linear.LinearDesign`.
        scenario: the :class:`~ej_gym.task.scenario.Scenario`.
        reward_weights: the :class:`~ej_gym.envs.core.RewardWeights`.
        render_tube: optional certified tube drawn by ``render`` (set by certification code).

    ## Version History
    - v0: initial version.
    - v0, later: the ``goal_dwell`` option (default 0 keeps the original episode end) and the
      ``certificate`` reward weight (default 0, paid through ``CertifyRollouts``).
    - v0, later: ``info["is_success"]`` on an episode's last step, and a warning when stepping
      on after an episode's end without ``reset``. The dynamics, rewards, observations and
      episode ends are unchanged (a new info key and a warning only), so the id stays v0.
    - v0, later: with torque limits in exact mode, ``info["motor_torque"]`` and
      ``info["torque_limit_exceeded"]``, and the ``terminate_on_torque_limit`` option (default
      False keeps the episode ends unchanged).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    # Parameters: the env's public arguments, typed keywords one by one, are the Gymnasium
    # contract (gym.make forwards its kwargs to them; help() and type checkers show each one).
    def __init__(
        self,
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
        terminate_on_torque_limit: bool = False,
        render_mode: str | None = None,
        render_size: int = 600,
        trail_length: int = 100,
    ) -> None:
        check_render_arguments(
            render_mode, self.metadata["render_modes"], render_size, trail_length
        )
        self._task = make_task(1, scenario, {
            "n_links": n_links, "obstacles": obstacles, "control_period": control_period,
            "t_max": t_max, "simulation": simulation, "plant_substeps": plant_substeps,
            "collision_substeps": collision_substeps, "plant_params": plant_params,
            "torque_limits": torque_limits, "track_torque": track_torque,
            "reward_weights": reward_weights, "goal_dwell": goal_dwell,
        })  # fmt: skip
        self.scenario = self._task.scenario
        self.arm = self._task.arm
        self.design = self._task.design
        self.reward_weights = self._task.reward_weights
        self.simulation = simulation
        n = self.scenario.n_links
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        low, high = observation_bounds(self.scenario)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.scenario.control_period)}
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.render_tube = None
        self._trail: deque = deque(maxlen=int(trail_length))
        self._renderer: ArmRenderer | None = None
        self._has_reset = False
        self._episode_over = False  # terminated or truncated, and not reset since
        if not isinstance(terminate_on_torque_limit, bool):
            raise ValueError(
                "terminate_on_torque_limit: must be True or False, got "
                f"{terminate_on_torque_limit!r}"
            )
        self.terminate_on_torque_limit = terminate_on_torque_limit
        limits = np.asarray(self._task.torque_limits, dtype=np.float64)
        self._limits = limits if np.any(np.isfinite(limits)) else None
        self._start_torque = np.zeros(n)

    # -- Gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode from a state drawn from Init, or from ``options`` (``x0``, ``q0``,
        ``dq0``)."""
        x0 = requested_state(self._task, options)  # validated before anything changes
        super().reset(seed=seed)
        if x0 is None:
            q, dq = self._task.sample_initial(self.np_random)
            x0 = self.scenario.initial_state(q, dq)
        self._task.reset_rows(np.array([0]), x0[None, :])
        self._has_reset = True
        self._episode_over = False
        if self._limits is not None and self.simulation == "exact":
            self._start_torque = self._commanded_torque(np.zeros(self.scenario.n_links))
        self._trail.clear()
        self._trail.append(self._task.joints[0, -1].copy())
        if self.render_mode == "human":
            self.render()
        return self._task.obs[0].copy(), self._reset_info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one normalised action (N,) in [-1, 1] for one control period."""
        if not self._has_reset:
            raise RuntimeError("ElasticArmEnv: call reset() before step()")
        a = real_array(action, "action")
        n = self.scenario.n_links
        if a.shape != (n,):
            raise ValueError(f"action: must have shape ({n},), got {np.shape(action)}")
        if self._episode_over:
            gym.logger.warn(
                "ElasticArmEnv: step() called after the episode ended (terminated or truncated) "
                "without reset(); the arm goes on from the episode's last state, which is not a "
                "new episode: call reset() to start one"
            )
            self._episode_over = False  # warned once per ended episode
        stats, v, failure = self._task.step_raw(a[None, :])  # raises on a non-finite action
        task = self._task
        info = StepInfo.row(task, stats, v, failure, 0)
        terminated, truncated = (
            bool(task.flags[0, _tk.F_TERMINATED]),
            bool(task.flags[0, _tk.F_TRUNCATED]),
        )
        if self._limits is not None and self.simulation == "exact" and not failure[0]:
            # the commanded torque at both ends of the period (the certificates bound it in
            # between); exceeding a limit is reported, and with the option it ends the episode
            end = self._commanded_torque(v[0])
            exceeded = bool(
                np.any(np.abs(end) > self._limits)
                or np.any(np.abs(self._start_torque) > self._limits)
            )
            self._start_torque = end
            info["motor_torque"] = end.copy()
            info["torque_limit_exceeded"] = exceeded
            if exceeded and self.terminate_on_torque_limit and not (terminated or truncated):
                terminated = True
                info["is_success"] = False
        if terminated or truncated:
            self._episode_over = True
        if self.render_mode is not None:  # the trail is drawn only by render()
            self._trail.append(task.joints[0, -1].copy())
        if self.render_mode == "human":
            self.render()
        return task.obs[0].copy(), float(stats[0, _tk.S_REWARD]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The frame of the current state (``rgb_array``) or draw it (``human``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'e.g. gym.make("ej_gym/ElasticArm-v0", render_mode="rgb_array")'
            )
            return None
        if self._renderer is None:
            self._renderer = make_renderer(
                self.scenario, self.render_size, self.render_mode, self.metadata["render_fps"]
            )
        t = self._task.steps[0] * self._task.dt
        return self._renderer.render(
            self._task.xi[0, : self.scenario.n_links],
            trail=np.array(self._trail),
            tube=self.render_tube,
            info_text=[f"t = {t:.2f} s", f"goal margin = {self._task.margin[0]:.3f}"],
        )

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers ----------------------------------------------------------------------------

    def _commanded_torque(self, v: np.ndarray) -> np.ndarray:
        """The linearizing torque the controller commands at the current state under ``v``
        (exact mode: the state from the linear coordinates), (N,) N m."""
        xi = self._task.xi[0]
        w = self.design.feedback(xi, np.asarray(v, dtype=np.float64))
        return self.arm.linearizing_torque(self.arm.state_from_xi(xi), w)

    @property
    def state(self) -> np.ndarray:
        """The current state ``x = (q, theta, dq, dtheta)`` (a copy)."""
        if self.simulation == "plant":
            return self._task.x[0].copy()
        return self.arm.state_from_xi(self._task.xi[0])

    @property
    def xi(self) -> np.ndarray:
        """The current linear coordinates ``xi = (q, dq, ddq, dddq)`` (a copy)."""
        return self._task.xi[0].copy()

    def _reset_info(self) -> dict[str, Any]:
        return {k: v[0].item() for k, v in reset_infos(self._task, np.array([0])).items()}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
