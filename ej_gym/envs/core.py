"""The batched reach-avoid task behind both environments: state, transition, observation, reward.

:class:`ArmTask` holds B arms of one scenario and advances them together with one compiled call
per control period (:mod:`ej_gym.envs.task_kernels`, :mod:`ej_gym.model.arm_kernels`). The single
env is the B = 1 case, the vector env the general one, so their transitions agree by construction.
No Gymnasium import here.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numba
import numpy as np

from ej_gym.envs import task_kernels as _tk
from ej_gym.model.params import ArmParameters
from ej_gym.task.scenario import Scenario

__all__ = [
    "CERTIFICATE_DELTA_FLOOR",
    "SIMULATION_MODES",
    "ArmTask",
    "RewardWeights",
    "certificate_reward",
    "observation_bounds",
    "observation_size",
]

SIMULATION_MODES = ("exact", "plant")

CERTIFICATE_DELTA_FLOOR = 1e-4
"""psi units: certificates with a smaller radius earn no certificate reward."""

PARALLEL_MIN_ARMS = 256
"""From this many arms on the batched step runs on numba's threads (``NUMBA_NUM_THREADS``).
Below it one thread: a step of 64 arms takes about 0.2 ms, and the threads' start and join
cost more than they save as soon as another process competes for the cores (measured on 2
cores: 64 arms on 2 OpenMP threads 10x slower than on one under load)."""

# the statistics columns behind ArmTask.flags, in the order of the F_* columns
_FLAG_COLUMNS = np.array([_tk.S_TERMINATED, _tk.S_TRUNCATED, _tk.S_COLLISION, _tk.S_IN_GOAL])


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward ``r = progress * (m_{k+1} - m_k) + success * [in goal]
    - collision * [collision] - action * |a|^2 / N``, with ``m`` the goal margin (m for a
    workspace goal, rad for a joint box) and ``a`` the normalised action in [-1, 1]^N, plus at
    an episode's end ``certificate * max(0, ln(delta / CERTIFICATE_DELTA_FLOOR))``.

    Attributes:
        progress: reward per unit of goal-margin gained (per m or per rad).
        success: bonus on every step that ends in the goal.
        collision: penalty on the step that collides.
        action: weight of the mean squared normalised action.
        certificate: weight of the certificate term, paid on an episode's last step for the
            radius ``delta`` (psi units) of the certificate of the episode's signal (0 for an
            invalid one). The env itself does not certify: the term is paid by
            :class:`~ej_gym.wrappers.CertifyRollouts`, which computes that certificate
            (``info["reward_certificate"]``); the bare env and the vector env leave it out.
    """

    progress: float = 10.0
    success: float = 10.0
    collision: float = 10.0
    action: float = 1e-3
    certificate: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(
                    f"RewardWeights.{f.name}: must be a finite number >= 0, got {value!r}"
                )


def certificate_reward(weights: RewardWeights, valid: bool, delta: float) -> float:
    """The certificate term of :class:`RewardWeights`: ``certificate * max(0, ln(delta /
    CERTIFICATE_DELTA_FLOOR))`` for a valid certificate of radius ``delta``, else 0."""
    if weights.certificate == 0.0 or not valid or not delta > CERTIFICATE_DELTA_FLOOR:
        return 0.0
    return float(weights.certificate * np.log(delta / CERTIFICATE_DELTA_FLOOR))


@numba.njit(cache=True)
def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the 1-D or 2-D float64 array ``a`` is finite (one compiled pass,
    without the temporaries of ``np.isfinite(a).all()``)."""
    for v in a.flat:
        if not np.isfinite(v):
            return False
    return True


def observation_size(n_links: int) -> int:
    """Length of the observation vector for N links: ``5 N + 6``."""
    return 5 * n_links + 6


def observation_bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) of the observation (layout in the env docstring), float32."""
    n = scenario.n_links
    reach = scenario.reach
    cap = 2.0 * reach
    high = np.empty(observation_size(n))
    high[: 4 * n] = _tk.XI_BOUND
    high[4 * n : 4 * n + 4] = 1.01 * reach + cap  # end-effector and goal reference point, m
    high[4 * n + 4] = cap
    high[4 * n + 5 : 5 * n + 5] = cap
    high[5 * n + 5] = 1.0
    low = -high
    low[4 * n + 5 : 5 * n + 5] = -np.max(scenario.link_half_widths) * 1.01
    low[5 * n + 5] = 0.0
    return low.astype(np.float32), high.astype(np.float32)


class ArmTask:
    """B arms of one scenario stepping together.

    Args:
        scenario: the task.
        num_arms: B.
        simulation: ``"exact"`` (exact discretisation in xi, the default) or ``"plant"`` (RK4
            integration of the nonlinear arm under the linearizing torque).
        plant_substeps: RK4 steps per control period in plant mode.
        collision_substeps: number of equally spaced sub-samples per period (the period end
            included) at which collision and clearance are checked.
        plant_params: parameters of the simulated plant in plant mode (model mismatch); default
            the scenario's arm.
        torque_limits: motor torque limits, N m, applied in plant mode; default the scenario's.
        track_torque: compute ``peak_torque`` (in exact mode from the linearizing torque at both
            ends of the period; in plant mode at every RK4 stage). When False it is NaN.
        reward_weights: see :class:`RewardWeights`.
        goal_dwell: seconds the end-effector must stay in the Goal before the episode terminates
            there (0, the default: on entering it). The episode terminates at the end of the
            period when the end-effector has been in the Goal at ``ceil(goal_dwell / dt) + 1``
            consecutive period ends; leaving the Goal restarts the count.
    """

    def __init__(
        self,
        scenario: Scenario,
        num_arms: int = 1,
        *,
        simulation: str = "exact",
        plant_substeps: int = 12,
        collision_substeps: int = 2,
        plant_params: ArmParameters | None = None,
        torque_limits: Any = None,
        track_torque: bool = True,
        reward_weights: RewardWeights | None = None,
        goal_dwell: float = 0.0,
    ) -> None:
        if simulation not in SIMULATION_MODES:
            raise ValueError(f"simulation: must be one of {SIMULATION_MODES}, got {simulation!r}")
        counts = {
            "plant_substeps": plant_substeps,
            "collision_substeps": collision_substeps,
            "num_arms": num_arms,
        }
        for name, value in counts.items():
            if not (isinstance(value, int | np.integer) and value >= 1):
                raise ValueError(f"{name}: must be a positive integer, got {value!r}")
        if simulation == "plant" and plant_substeps % collision_substeps:
            raise ValueError(
                f"plant_substeps ({plant_substeps}) must be a multiple of collision_substeps "
                f"({collision_substeps})"
            )
        if plant_params is not None and not isinstance(plant_params, ArmParameters):
            raise ValueError(
                f"plant_params: must be ArmParameters, got {type(plant_params).__name__}"
            )
        if plant_params is not None and plant_params.n_links != scenario.n_links:
            raise ValueError(
                f"plant_params: has {plant_params.n_links} links, the scenario {scenario.n_links}"
            )
        if not (
            isinstance(goal_dwell, int | float | np.integer | np.floating)
            and not isinstance(goal_dwell, bool)
            and np.isfinite(goal_dwell)
            and 0 <= goal_dwell < scenario.t_max
        ):
            raise ValueError(
                f"goal_dwell: must be a number of seconds in [0, t_max = {scenario.t_max}), got "
                f"{goal_dwell!r}"
            )
        self.scenario = scenario
        self.num_arms = int(num_arms)
        self.goal_dwell = float(goal_dwell)
        self.simulation = simulation
        self.plant_substeps = int(plant_substeps)
        self.collision_substeps = int(collision_substeps)
        self.track_torque = bool(track_torque)
        self.reward_weights = reward_weights if reward_weights is not None else RewardWeights()
        self.arm = scenario.dynamics
        self.design = scenario.design
        n = self.n_links = scenario.n_links
        dt = self.dt = scenario.control_period
        self.max_steps = scenario.max_steps
        self.action_scale = np.broadcast_to(
            np.asarray(scenario.action_scale, dtype=np.float64), (n,)
        ).copy()
        limits = scenario.torque_limits if torque_limits is None else torque_limits
        umax = (
            np.full(n, np.inf)
            if limits is None
            else np.broadcast_to(np.asarray(limits, float), (n,)).copy()
        )
        if np.any(np.isnan(umax)) or np.any(umax <= 0):
            raise ValueError(f"torque_limits: must be > 0, got {umax}")
        self.torque_limits = umax
        self.plant_arm = self.arm if plant_params is None else type(self.arm)(plant_params)
        self._same_plant = plant_params is None or plant_params == self.arm.params
        self._K = np.ascontiguousarray(self.design.K, dtype=np.float64)
        s = self.collision_substeps
        taus = dt * np.arange(1, s + 1) / s
        phi, gamma = self.design.discretize(taus)
        self._sub_phi = np.ascontiguousarray(phi)
        self._sub_gamma = np.ascontiguousarray(gamma)
        self._check = np.ones(s, dtype=np.bool_)
        self.task = task = scenario.task_arrays
        self._lengths, self._hw, self._table, self._verts = task[:4]
        self._gkind, self._gdata, self._gverts = task.goal_kind, task.goal_data, task.goal_verts
        self.goal_point = task.goal_point
        self.clearance_cap = 2.0 * scenario.reach
        b = self.num_arms
        self.xi = np.zeros((b, 4 * n))
        self.x = np.zeros((b, 4 * n))
        self.steps = np.zeros(b, dtype=np.int64)
        self.joints = np.zeros((b, n + 1, 2))
        self.clear = np.zeros((b, n))
        self.margin = np.zeros(b)
        self.collision = np.zeros(b, dtype=np.bool_)
        self.obs = np.zeros((b, observation_size(n)), dtype=np.float32)
        self._stats = np.zeros((b, _tk.N_STATS))
        self.flags = np.zeros((b, _tk.N_FLAGS), dtype=np.bool_)
        """Boolean results of the last step, (B, N_FLAGS), columns ``task_kernels.F_*``
        (terminated, truncated, collision, in goal); reused by the next step."""
        self._v = np.zeros((b, n))
        # the exact kernel's cache of the torque terms at the current state (see the kernel)
        self._torque_m = np.zeros((b, n, n))
        self._torque_c0 = np.zeros((b, n))
        self._torque_c1 = np.zeros((b, n))
        self._torque_valid = np.zeros(b, dtype=np.bool_)
        self._no_failure = np.zeros(b, dtype=np.bool_)
        self._xi_start = np.zeros((b, 4 * n))
        self._failure = np.zeros(b, dtype=np.bool_)
        w = self.reward_weights
        self._weights = np.array([w.progress, w.success, w.collision, w.action], dtype=np.float64)
        # consecutive period ends in the Goal that end an episode there (1 without dwell)
        self.goal_dwell_periods = 1 + int(np.ceil(self.goal_dwell / dt - 1e-9))
        self._limits = np.array(
            [self.max_steps, dt / scenario.t_max, self.clearance_cap, self.goal_dwell_periods],
            dtype=np.float64,
        )
        self._goal_steps = np.zeros(b, dtype=np.int64)
        self._exact_constants = _tk.pack_exact_constants((
            self.action_scale, self._sub_phi, self._sub_gamma, self._lengths, self._hw,
            self._table, self._verts, self._gkind, self._gdata, self._gverts, self.arm.model,
            self._K, self.track_torque, self._weights, self._limits, self.goal_point,
        ))  # fmt: skip
        # the kernels' argument tuples (the arrays are updated in place, never rebound)
        self._exact_state = (
            self.xi, self.joints, self.clear, self.margin, self.steps, self.obs, self._stats,
            self._v, self._goal_steps, self.collision, self._xi_start,
        )  # fmt: skip
        self._torque_cache = (
            self._torque_m, self._torque_c0, self._torque_c1, self._torque_valid,
        )  # fmt: skip
        self._plant_constants = (
            self.action_scale, self.arm.model, self.plant_arm.model, self._same_plant, self._K,
            self.torque_limits, self.dt / self.plant_substeps,
            self.plant_substeps // self.collision_substeps, self.collision_substeps,
            self.track_torque,
        )  # fmt: skip
        self._task_geometry = (
            self._lengths, self._hw, self._table, self._verts, self._gkind, self._gdata,
            self._gverts,
        )  # fmt: skip
        self._reward_constants = (self._weights, self._limits, self.goal_point)
        self._plant_state = (
            self.x, self.xi, self.joints, self.clear, self.margin, self.steps, self.obs,
            self._stats, self._v, self._goal_steps, self._failure,
        )  # fmt: skip

    # -- resets -----------------------------------------------------------------------------

    def sample_initial(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """Draw one initial ``(q, dq)`` from Init with ``rng`` (dq None for a rest Init)."""
        init = self.scenario.init
        q = rng.uniform(init.q_low, init.q_high)
        dq = None
        if init.has_velocity:
            assert init.dq_low is not None and init.dq_high is not None
            dq = rng.uniform(init.dq_low, init.dq_high)
        return q, dq

    def sample_initial_states(self, rngs: list[np.random.Generator]) -> np.ndarray:
        """Initial states (len(rngs), 4N) drawn from Init, the i-th exactly as
        :meth:`sample_initial` with ``rngs[i]`` draws it, then built in one batched call.

        ``Generator.uniform(low, high)`` is ``low + (high - low) * u`` with ``u`` the generator's
        next doubles in order (NumPy's definition), so one ``random`` call per generator gives
        the same numbers as the two ``uniform`` calls of :meth:`sample_initial`.
        """
        init = self.scenario.init
        n = self.n_links
        k = 2 * n if init.has_velocity else n
        u = np.array([rng.random(k) for rng in rngs]).reshape(len(rngs), k)
        q = init.q_low + (init.q_high - init.q_low) * u[:, :n]
        dq = None
        if init.has_velocity:
            assert init.dq_low is not None and init.dq_high is not None
            dq = init.dq_low + (init.dq_high - init.dq_low) * u[:, n:]
        return self.scenario.initial_state(q, dq)

    def reset_rows(self, rows: np.ndarray, x0: np.ndarray) -> None:
        """Start arms ``rows`` from states ``x0`` (len(rows), 4N)."""
        x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
        if x0.shape != (len(rows), 4 * self.n_links):
            raise ValueError(
                f"x0: expected shape ({len(rows)}, {4 * self.n_links}), got {x0.shape}"
            )
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0: has non-finite entries")
        xi0 = self.arm.xi(x0)
        self.x[rows] = x0
        self.xi[rows] = xi0
        self.steps[rows] = 0
        self._torque_valid[rows] = False
        self._goal_steps[rows] = 0
        q = np.ascontiguousarray(xi0[:, : self.n_links])
        joints = np.empty((len(rows), self.n_links + 1, 2))
        clear = np.empty((len(rows), self.n_links))
        coll = np.empty(len(rows), dtype=np.bool_)
        margin = np.empty(len(rows))
        self._evaluate(q, joints, clear, coll, margin)
        self.joints[rows] = joints
        self.clear[rows] = clear
        self.collision[rows] = coll
        self.margin[rows] = margin
        _tk.write_observations(
            np.asarray(rows, dtype=np.int64), self.xi, self.joints, self.clear, self.margin,
            self.steps, self.goal_point, self._limits[1], self._limits[2], self.obs,
        )  # fmt: skip

    def _evaluate(self, q, joints, clear, coll, margin) -> None:
        _tk.evaluate_batch(
            q, self._lengths, self._hw, self._table, self._verts, self._gkind, self._gdata,
            self._gverts, joints, clear, coll, margin,
        )  # fmt: skip

    # -- transition -------------------------------------------------------------------------

    def step(self, action: np.ndarray, name: str = "action") -> dict[str, np.ndarray]:
        """Advance every arm one control period under normalised actions (B, N) in [-1, 1]
        (``name``: the actions' name in error messages).

        Returns arrays (B,) ``reward, terminated, truncated, collision, in_goal, min_clearance,
        peak_torque, numerical_failure`` and ``v`` (B, N) (the physical input applied, rad/s^4),
        plus the reward terms ``reward_progress, reward_success, reward_collision,
        reward_action``. The caller has checked the shape of ``action``; a non-finite action raises
        ``ValueError`` (see :meth:`step_raw`).
        """
        stats, v, failure = self.step_raw(action, name)
        return {
            "reward": stats[:, _tk.S_REWARD].copy(),
            "terminated": self.flags[:, _tk.F_TERMINATED].copy(),
            "truncated": self.flags[:, _tk.F_TRUNCATED].copy(),
            "collision": self.flags[:, _tk.F_COLLISION].copy(),
            "in_goal": self.flags[:, _tk.F_IN_GOAL].copy(),
            "min_clearance": stats[:, _tk.S_MIN_CLEARANCE].copy(),
            "peak_torque": stats[:, _tk.S_PEAK_TORQUE].copy(),
            "numerical_failure": failure.copy(),
            "v": v.copy(),
            "reward_progress": stats[:, _tk.S_PROGRESS].copy(),
            "reward_success": stats[:, _tk.S_SUCCESS].copy(),
            "reward_collision": stats[:, _tk.S_COLLISION_PENALTY].copy(),
            "reward_action": stats[:, _tk.S_ACTION_PENALTY].copy(),
        }

    def step_raw(
        self, action: np.ndarray, name: str = "action"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` without packaging: ``(stats (B, N_STATS), v (B, N), failure (B,))``, the
        columns of ``stats`` named by ``task_kernels.S_*``; the boolean results are in
        :attr:`flags`, the observation in :attr:`obs`. The arrays are reused by the next call.

        Raises:
            ValueError: ``"<name>: must be finite"`` when some action is NaN or infinite (the
                compiled step checks them before it changes anything).
        """
        if self.simulation == "exact":
            a = np.ascontiguousarray(action, dtype=np.float64)
            if self._parallel_chunks():
                n_bad = _tk.exact_task_step_chunked(
                    self._parallel_chunks(), self._exact_constants, a, self._exact_state,
                    self._torque_cache,
                )  # fmt: skip
            else:
                n_bad = _tk.exact_task_step(
                    0, self.num_arms, self._exact_constants, a, *self._exact_state,
                    *self._torque_cache,
                )  # fmt: skip
            if n_bad < 0:
                raise ValueError(f"{name}: must be finite, got {np.asarray(action)}")
            self._set_flags()
            if n_bad:  # some |xi| >= XI_BOUND, inf or NaN
                return self._stats, self._v, self._exact_failures()
            return self._stats, self._v, self._no_failure
        if not all_finite(np.ascontiguousarray(action, dtype=np.float64)):
            raise ValueError(f"{name}: must be finite, got {np.asarray(action)}")
        return self._plant_step_raw(action)

    def _exact_failures(self) -> np.ndarray:
        """The arms whose exact-mode step left a non-finite ``xi`` or state ``x`` (B,) bool.

        Below ``XI_BOUND`` in every entry of ``xi`` the state is finite (it is a polynomial of
        degree 3 in ``dq, ddq, dddq`` whose coefficients are bounded functions of ``q`` and the
        arm's parameters), so only arms with a larger entry are converted and checked. A failed
        arm is handled as plant mode does: its ``xi`` and geometry go back to the period's start
        (the step count still advances), and the step is truncated with no collision, no
        progress reward and ``numerical_failure``.
        """
        xi = self.xi
        failure = np.zeros(self.num_arms, dtype=np.bool_)
        suspect = np.flatnonzero(~(np.abs(xi) < _tk.XI_BOUND).all(axis=1))
        finite = np.all(np.isfinite(xi[suspect]), axis=1)
        bad = ~finite
        if finite.any():
            x = self.arm.state_from_xi(xi[suspect[finite]])
            bad[finite] = ~np.isfinite(x).all(axis=1)
        rows = suspect[bad]
        if rows.size == 0:
            return failure
        failure[rows] = True
        xi[rows] = self._xi_start[rows]
        self._torque_valid[rows] = False  # the kernel cached the torque terms of the bad state
        n = self.n_links
        q = np.ascontiguousarray(xi[rows, :n])
        joints = np.empty((len(rows), n + 1, 2))
        clear = np.empty((len(rows), n))
        coll = np.empty(len(rows), dtype=np.bool_)
        margin = np.empty(len(rows))
        self._evaluate(q, joints, clear, coll, margin)
        self.joints[rows] = joints
        self.clear[rows] = clear
        self.margin[rows] = margin
        self.collision[rows] = False
        st = self._stats[rows]
        in_goal = margin >= 0.0
        st[:, _tk.S_PROGRESS] = 0.0
        st[:, _tk.S_SUCCESS] = np.where(in_goal, self._weights[1], 0.0)
        st[:, _tk.S_COLLISION_PENALTY] = 0.0
        st[:, _tk.S_REWARD] = st[:, _tk.S_SUCCESS] + st[:, _tk.S_ACTION_PENALTY]
        st[:, _tk.S_TERMINATED] = 0.0
        st[:, _tk.S_TRUNCATED] = 1.0
        st[:, _tk.S_COLLISION] = 0.0
        st[:, _tk.S_IN_GOAL] = in_goal
        st[:, _tk.S_MIN_CLEARANCE] = clear.min(axis=1)
        self._stats[rows] = st
        self.flags[rows, _tk.F_TERMINATED] = False
        self.flags[rows, _tk.F_TRUNCATED] = True
        self.flags[rows, _tk.F_COLLISION] = False
        self.flags[rows, _tk.F_IN_GOAL] = in_goal
        for r in rows:
            _tk.write_observation(
                self.xi[r], self.joints[r], self.clear[r], self.margin[r], self.steps[r],
                self.goal_point, self._limits[1], self._limits[2], self.obs[r],
            )  # fmt: skip
        return failure

    def _parallel_chunks(self) -> int:
        """0 for the serial kernel (small batches, or one thread), else the number of chunks of
        the parallel one (from :data:`PARALLEL_MIN_ARMS` arms on; the same arithmetic per arm,
        so the same transitions)."""
        if self.num_arms < PARALLEL_MIN_ARMS or numba.get_num_threads() < 2:
            return 0
        return min(self.num_arms, 4 * numba.get_num_threads())

    def _kernel(self, serial: Any, parallel: Any) -> tuple[Any, tuple[int, ...]]:
        """The serial kernel with ``(0, B)`` or the parallel one with ``(chunks,)``."""
        chunks = self._parallel_chunks()
        return (parallel, (chunks,)) if chunks else (serial, (0, self.num_arms))

    def _plant_step_raw(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        kernel, lead = self._kernel(_tk.plant_task_step_rows, _tk.plant_task_step_parallel)
        kernel(
            *lead, np.ascontiguousarray(action, dtype=np.float64), self._plant_constants,
            self._task_geometry, self._reward_constants, self._plant_state,
        )  # fmt: skip
        self._set_flags()
        self.collision[:] = self.flags[:, _tk.F_COLLISION]
        return self._stats, self._v, self._failure

    def _set_flags(self) -> None:
        """:attr:`flags` from the step's statistics (the kernels write 0.0 or 1.0 there)."""
        np.greater(self._stats[:, _FLAG_COLUMNS], 0.5, out=self.flags)

    def observe(self) -> np.ndarray:
        """(B, 5N + 6) float32 observations (layout in the env docstring); a fresh copy."""
        return self.obs.copy()
