"""Demonstrations from trained Stable-Baselines3 policies (docs/theory.md#demonstrations).

:class:`PolicyDemonstrator` runs a policy deterministically from an initial state through
``ej_gym/ElasticArm-v0`` in the exact mode, records the physical input ``v`` the env applied at
every control period, and certifies that record as an open-loop signal
(:func:`ej_gym.certificates.rollout.certify_rollout`). :func:`load_policy` loads and checks a saved
policy; :func:`policy_rollouts` is the batched rollout that the demonstrator and the training's
evaluation (:mod:`planners.training`) share.

Stable-Baselines3 and torch are imported inside the functions that need them (only here and in
:mod:`planners.training`), so ``import planners.policy`` is cheap.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.task.scenario import Scenario, load_scenario

__all__ = [
    "ACTION_WRAPPER_ATTRIBUTE",
    "ALGORITHMS",
    "ENV_ID",
    "ENV_ID_ATTRIBUTE",
    "JOINT_VELOCITY_ENV_ID",
    "POLICY_DIR",
    "SHIPPED_POLICIES",
    "PolicyDemonstrator",
    "Rollouts",
    "action_wrapper_of",
    "algorithm_class",
    "algorithm_of",
    "env_id_of",
    "load_policy",
    "policy_demonstrator",
    "policy_rollouts",
    "record_env_id",
    "shipped_policy_path",
]

ENV_ID = "ej_gym/ElasticArm-v0"
"""The Gymnasium id of the env the policies are rolled out in (its own action: the input
``v``); a policy trained in :class:`~ej_gym.wrappers.JointVelocityAction` acts through the same
servo on top of it (:func:`policy_rollouts`)."""

JOINT_VELOCITY_ENV_ID = "ej_gym/ElasticArmJointVelocity-v0"
"""The Gymnasium id of the task acted on through joint-velocity targets
(:data:`ej_gym.wrappers.joint_velocity_action.JOINT_VELOCITY_ENV_ID`)."""

ENV_ID_ATTRIBUTE = "env_id"
"""Name of the model attribute (saved with the model by SB3's ``save``, restored by its
``load``) naming the Gymnasium env id a policy was trained on: :data:`ENV_ID` or
:data:`JOINT_VELOCITY_ENV_ID`. With SB3's own loader: ``model = PPO.load(path);
env = gymnasium.make(model.env_id)``."""

ALGORITHMS: tuple[str, ...] = ("ppo", "sac", "td3")
"""The Stable-Baselines3 algorithms supported (lower-case names)."""

POLICY_DIR = Path(__file__).resolve().parent / "policies"
"""The folder of the shipped policies (package data)."""

SHIPPED_POLICIES: dict[str, str] = {"paper-5r": "paper-5r-ppo.zip"}
"""Scenario name -> file name (in ``planners/policies/``) of the policy shipped for it."""

ACTION_WRAPPER_ATTRIBUTE = "ej_gym_action_wrapper"
"""Name of the model attribute (saved with the model by SB3's ``save``) that records the action
wrapper a policy was trained in: ``{"name": "JointVelocityAction", "servo_bandwidth": ...,
"speed_fraction": ...}``, or absent / None for the env's own action (the input ``v``)."""

_ACTION_WRAPPERS = ("JointVelocityAction",)

# module of the saved policy class -> algorithm (SB3 writes it into the zip's "data" JSON)
_POLICY_MODULES = {
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
}


def shipped_policy_path(scenario: str | Scenario = "paper-5r") -> Path:
    """The path of the policy shipped for ``scenario`` (a name or a :class:`Scenario`).

    Raises:
        ValueError: no policy is shipped for that scenario, or its file is missing.
    """
    name = scenario.name if isinstance(scenario, Scenario) else str(scenario)
    if name not in SHIPPED_POLICIES:
        raise ValueError(
            f"scenario {name!r}: no shipped policy (shipped: {', '.join(SHIPPED_POLICIES)}); "
            "train one with `ej-gym train` and pass its path"
        )
    path = POLICY_DIR / SHIPPED_POLICIES[name]
    if not path.is_file():
        raise ValueError(f"shipped policy for {name!r}: {path} is missing (reinstall ej-gym)")
    return path


def algorithm_of(path: str | os.PathLike[str]) -> str:
    """The algorithm (``"ppo"``, ``"sac"`` or ``"td3"``) of a policy saved by SB3's ``save``.

    Read from the policy class recorded in the zip's ``data`` entry; nothing is unpickled.

    Raises:
        ValueError: the file is missing, not a zip, not an SB3 save, or of another algorithm.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"policy file {str(p)!r}: no such file")
    try:
        with zipfile.ZipFile(p) as zf:
            data = json.loads(zf.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(
            f"policy file {str(p)!r}: not a Stable-Baselines3 save (corrupt or wrong format: "
            f"{type(exc).__name__}: {exc})"
        ) from None
    cls = data.get("policy_class", {})
    module = cls.get("__module__") if isinstance(cls, dict) else None
    if module not in _POLICY_MODULES:
        raise ValueError(
            f"policy file {str(p)!r}: policy class from module {module!r}; supported: "
            f"{', '.join(ALGORITHMS)}"
        )
    return _POLICY_MODULES[module]


def algorithm_class(name: str) -> Any:
    """The Stable-Baselines3 class of an algorithm name (``"ppo"``, ``"sac"``, ``"td3"``)."""
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"ppo": PPO, "sac": SAC, "td3": TD3}
    if name not in classes:
        raise ValueError(f"algorithm: must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return classes[name]


def action_wrapper_of(model: Any) -> dict[str, Any] | None:
    """The action wrapper ``model`` was trained in (its :data:`ACTION_WRAPPER_ATTRIBUTE`), as
    ``{"name": ..., **keywords}``, or None (the env's own action).

    Raises:
        ValueError: an unknown wrapper name or malformed record.
    """
    record = getattr(model, ACTION_WRAPPER_ATTRIBUTE, None)
    if record is None:
        return None
    if not isinstance(record, dict) or record.get("name") not in _ACTION_WRAPPERS:
        raise ValueError(
            f"policy: {ACTION_WRAPPER_ATTRIBUTE} must be None or a dict with name in "
            f"{list(_ACTION_WRAPPERS)}, got {record!r}"
        )
    return dict(record)


def _expected_env_id(model: Any) -> str:
    """The env id the model's action wrapper record implies."""
    return ENV_ID if action_wrapper_of(model) is None else JOINT_VELOCITY_ENV_ID


def env_id_of(model: Any) -> str:
    """The Gymnasium env id ``model`` was trained on: its :data:`ENV_ID_ATTRIBUTE`, or, for a
    file saved before policies recorded it, the id its action wrapper record implies.

    Raises:
        ValueError: an unknown env id, or one that contradicts the model's action wrapper
            record (a policy would act with the wrong meaning of its actions).
    """
    expected = _expected_env_id(model)
    recorded = getattr(model, ENV_ID_ATTRIBUTE, None)
    if recorded is None:
        return expected
    if recorded not in (ENV_ID, JOINT_VELOCITY_ENV_ID):
        raise ValueError(
            f"policy: trained on env {recorded!r}; ej-gym policies act in {ENV_ID!r} or "
            f"{JOINT_VELOCITY_ENV_ID!r}"
        )
    if recorded != expected:
        raise ValueError(
            f"policy: trained on env {recorded!r}, but its action wrapper record "
            f"({ACTION_WRAPPER_ATTRIBUTE} = {getattr(model, ACTION_WRAPPER_ATTRIBUTE, None)!r}) "
            f"says {expected!r}: the file is inconsistent"
        )
    return str(recorded)


def record_env_id(model: Any) -> str:
    """Set ``model``'s :data:`ENV_ID_ATTRIBUTE` to the env id its action wrapper record implies
    (before saving, so that the file names the env it acts in); the id."""
    env_id = _expected_env_id(model)
    setattr(model, ENV_ID_ATTRIBUTE, env_id)
    return env_id


def _servo(model: Any, scenario: Scenario) -> Any:
    """The :class:`~ej_gym.wrappers.VelocityServo` of a policy trained in
    ``JointVelocityAction``, or None."""
    record = action_wrapper_of(model)
    if record is None:
        return None
    from ej_gym.wrappers import VelocityServo

    kwargs = {k: v for k, v in record.items() if k != "name"}
    return VelocityServo(scenario, scenario.design, **kwargs)


def check_spaces(model: Any, scenario: Scenario) -> None:
    """Raise ``ValueError`` unless ``model``'s observation and action spaces are the env's for
    ``scenario`` (shape ``(5N + 6,)`` and ``(N,)``)."""
    from ej_gym.envs.core import observation_size

    n = scenario.n_links
    obs_shape = tuple(getattr(model.observation_space, "shape", ()) or ())
    act_shape = tuple(getattr(model.action_space, "shape", ()) or ())
    if obs_shape != (observation_size(n),):
        raise ValueError(
            f"policy: observation shape {obs_shape}, but scenario {scenario.name!r} (N = {n}) "
            f"has ({observation_size(n)},): a policy for another scenario"
        )
    if act_shape != (n,):
        raise ValueError(
            f"policy: action shape {act_shape}, but scenario {scenario.name!r} has ({n},): "
            "a policy for another number of links"
        )


def load_policy(path: str | os.PathLike[str] | io.BytesIO, scenario: Scenario | None = None) -> Any:
    """Load an SB3 model saved by ``model.save`` (PPO, SAC or TD3, detected from the file) on the
    CPU, check the env id it names (:func:`env_id_of`) and its spaces against ``scenario`` when
    given.

    Raises:
        ValueError: a missing or corrupt file, an unsupported algorithm, an env id that is not
            ours or contradicts the file's action wrapper record, or spaces that do not match
            the scenario's env.
    """
    if isinstance(path, io.BytesIO):
        raw = path.getvalue()
        with _temporary_zip(raw) as tmp:
            return load_policy(tmp, scenario)
    algo = algorithm_of(path)
    try:
        model = algorithm_class(algo).load(str(path), device="cpu")
    except (zipfile.BadZipFile, KeyError, RuntimeError, EOFError, OSError) as exc:
        raise ValueError(
            f"policy file {str(path)!r}: cannot load the {algo.upper()} model "
            f"({type(exc).__name__}: {exc})"
        ) from None
    env_id_of(model)  # a file naming another env, or contradicting itself, is refused
    if scenario is not None:
        check_spaces(model, scenario)
    return model


class _temporary_zip:
    """A context manager writing bytes to a temporary ``.zip`` path."""

    def __init__(self, raw: bytes) -> None:
        self.raw = raw
        self.path: str | None = None

    def __enter__(self) -> str:
        import tempfile

        fd, self.path = tempfile.mkstemp(suffix=".zip")
        with os.fdopen(fd, "wb") as fh:
            fh.write(self.raw)
        return self.path

    def __exit__(self, *exc: object) -> None:
        if self.path is not None:
            os.unlink(self.path)


class Rollouts(NamedTuple):
    """Deterministic policy rollouts over the scenario's full horizon (B episodes, T periods).

    Attributes:
        x0: (B, 4N) initial states.
        v: (B, T, N) the physical inputs the env applied, rad/s^4 (T = ``scenario.max_steps``).
        xi: (B, T + 1, 4N) the env's linear coordinates at the control periods (exact mode).
        success: (B,) the episode's first end was the Goal (terminated, in Goal, no collision).
        collided: (B,) the episode's first end was a collision.
        episode_length: (B,) control periods until the episode's first end (T if truncated).
        returns: (B,) the summed reward up to the episode's first end.
    """

    x0: np.ndarray
    v: np.ndarray
    xi: np.ndarray
    success: np.ndarray
    collided: np.ndarray
    episode_length: np.ndarray
    returns: np.ndarray


def policy_rollouts(
    model: Any,
    scenario: Scenario,
    x0: np.ndarray | None = None,
    *,
    n_episodes: int | None = None,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> Rollouts:
    """Run ``model`` deterministically in B exact-mode envs, in lockstep (one batched policy
    call per control period), for the scenario's full horizon.

    Each env is ``gym.make(ENV_ID, scenario=scenario, **env_kwargs).unwrapped`` (the
    registered wrappers only check call order, and stepping past termination, below, is
    deliberate; the env itself allows it). The episode is judged
    as the env ends it (first termination or truncation), and then the policy keeps acting for
    the rest of the horizon (the exact-mode env keeps integrating its linear recursion past
    termination): that continuation, inside the Goal, is what lets the certificate choose an
    arrival time deeper in the Goal than the entry point. After a collision the policy also keeps
    acting (the episode has failed; the record only fills the arrays).

    Args:
        model: an SB3 model (``predict(obs, deterministic=True)``).
        scenario: the task.
        x0: (B, 4N) initial states; or None to draw ``n_episodes`` from Init, episode ``i``
            by ``reset(seed=seed + i)``.
        n_episodes: number of episodes when ``x0`` is None.
        seed: base seed of the Init draws.
        env_kwargs: further ``gym.make`` keywords (``simulation`` must stay ``"exact"``).

    A policy trained in :class:`~ej_gym.wrappers.JointVelocityAction` (recorded in its
    :data:`ACTION_WRAPPER_ATTRIBUTE`, see :func:`action_wrapper_of`) acts through the same servo:
    its actions are joint-velocity targets, mapped to the env's actions at every period's start
    state exactly as the wrapper does; ``v`` is still what the env applied.
    """
    import gymnasium as gym

    import ej_gym  # noqa: F401  (registers the env)

    kwargs = dict(env_kwargs or {})
    if kwargs.get("simulation", "exact") != "exact":
        raise ValueError("policy_rollouts: simulation must be 'exact' (the certificate's model)")
    kwargs.pop("scenario", None)
    if x0 is None:
        if n_episodes is None or int(n_episodes) < 1:
            raise ValueError("policy_rollouts: give x0 or n_episodes >= 1")
        b = int(n_episodes)
    else:
        x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
        b = x0.shape[0]
    n, steps = scenario.n_links, scenario.max_steps
    envs: list[Any] = [gym.make(ENV_ID, scenario=scenario, **kwargs).unwrapped for _ in range(b)]
    check_spaces(model, scenario)
    obs_shape = envs[0].observation_space.shape
    obs = np.empty((b, obs_shape[0]), dtype=np.float32)
    starts = np.empty((b, 4 * n))
    for i, env in enumerate(envs):
        if x0 is None:
            obs[i], _ = env.reset(seed=int(seed) + i)
        else:
            obs[i], _ = env.reset(options={"x0": x0[i]})
        starts[i] = env.state
    v = np.zeros((b, steps, n))
    xi = np.empty((b, steps + 1, 4 * n))
    xi[:, 0] = [env.xi for env in envs]
    done = np.zeros(b, dtype=bool)
    success = np.zeros(b, dtype=bool)
    collided = np.zeros(b, dtype=bool)
    length = np.full(b, steps, dtype=np.int64)
    returns = np.zeros(b)
    servo = _servo(model, scenario)
    for k in range(steps):
        actions, _ = model.predict(obs, deterministic=True)
        actions = np.asarray(actions, dtype=np.float64).reshape(b, n)
        if servo is not None:  # velocity targets -> the env's actions, at each period's start
            actions = servo.env_actions(xi[:, k], servo.targets(actions))
        for i, env in enumerate(envs):
            o, r, term, trunc, info = env.step(actions[i])
            obs[i] = o
            v[i, k] = info["v"]
            xi[i, k + 1] = env.xi
            if not done[i]:
                returns[i] += float(r)
                if term or trunc:
                    done[i] = True
                    length[i] = k + 1
                    collided[i] = bool(info["collision"])
                    success[i] = bool(term and info["in_goal"] and not info["collision"])
    for env in envs:
        env.close()
    return Rollouts(starts, v, xi, success, collided, length, returns)


class PolicyDemonstrator:
    """Demonstrations from a trained SB3 policy, certified as open-loop signals.

    From ``x0`` the policy acts deterministically in ``ej_gym/ElasticArm-v0`` (exact mode, reset
    with ``options={"x0": x0}``) for the scenario's whole horizon (``max_steps`` control
    periods); the physical inputs the env applied (``info["v"]``, rad/s^4, already clipped to
    ``[-1, 1] * action_scale``) are the demonstration's signal ``v``. The rollout does not stop
    where the env terminates (Goal entry): the policy keeps acting inside the Goal until
    ``t_max``, so the signal needs no padding, and the certificate may pick an arrival time
    deeper in the Goal than the entry point (docs/theory.md#rollout-certificate); the signal
    certified is
    exactly the one recorded, every period of it.

    Why open loop: the control autobisimulation argument (docs/theory.md#overview) proves that every
    state in the ball ``psi(x0, x0') <= delta`` reaches the Goal safely under the *same* signal
    ``v(t)``; a policy fed back from another state would produce another signal, about which the
    certificate says nothing. So the record is replayed open loop, and the
    :class:`~ej_gym.certificates.controller.CertifiedController` replays it the same way.

    The demonstration is checked before it is returned: its certificate
    (:func:`ej_gym.certificates.rollout.certify_rollout`, ``certify_samples`` sub-samples per
    period) must have ``delta > 0`` (``stats["delta"]``); otherwise ``demonstrate`` returns None and
    :attr:`last_failure` says why (collision, never in the Goal, grazing).

    Picklable: it stores the policy file's path (or, for a model object, its saved bytes) and
    loads the model lazily in the process that first demonstrates, so the synthesis loop's
    process-pool executor can ship it to workers.

    Args:
        model_or_path: an SB3 model (PPO, SAC or TD3), or the path of one saved with ``save``.
        scenario: the task (name, TOML path or :class:`~ej_gym.task.scenario.Scenario`); the
            policy's spaces must match its env.
        certify_samples: geometry sub-samples per period of the check's certificate.
        env_kwargs: further ``gym.make`` keywords of the env (reward weights do not change the
            rollout; ``simulation`` must stay ``"exact"``).

    Attributes:
        last_failure: why the last call returned None (None after a success).
        path: the policy file (None for a model object).
        algorithm: ``"ppo"``, ``"sac"`` or ``"td3"``.
        description: a one-line description (used in synthesis reports).

    Raises:
        ValueError: a missing or corrupt policy file, or a policy for another observation or
            action shape (checked at construction).
    """

    def __init__(
        self,
        model_or_path: Any,
        scenario: str | Scenario = "paper-5r",
        *,
        certify_samples: int = 8,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(self.scenario, Scenario):
            raise ValueError(f"scenario: must be a name or a Scenario, got {type(scenario)!r}")
        if int(certify_samples) != certify_samples or certify_samples < 1:
            raise ValueError(f"certify_samples: must be a positive integer, got {certify_samples}")
        self.certify_samples = int(certify_samples)
        self.env_kwargs = dict(env_kwargs or {})
        if self.env_kwargs.get("simulation", "exact") != "exact":
            raise ValueError("env_kwargs: simulation must be 'exact' (the certificate's model)")
        self.last_failure: str | None = None
        self._bytes: bytes | None = None
        if isinstance(model_or_path, str | os.PathLike):
            self.path: str | None = str(model_or_path)
            self.algorithm = algorithm_of(self.path)
            self._model = load_policy(self.path, self.scenario)
        else:
            if not callable(getattr(model_or_path, "predict", None)):
                raise ValueError(
                    "model_or_path: must be an SB3 model or a path, got "
                    f"{type(model_or_path).__name__}"
                )
            check_spaces(model_or_path, self.scenario)
            self.path = None
            self.algorithm = type(model_or_path).__name__.lower()
            self._model = model_or_path
        source = self.path if self.path is not None else "an in-memory model"
        self.description = f"SB3 {self.algorithm.upper()} policy ({source})"

    @property
    def model(self) -> Any:
        """The SB3 model (loaded on first use in this process).

        Loaded lazily after unpickling (in an executor's worker process), it also sets that
        process's torch to one thread: a policy acts on one observation at a time, and several
        threads per worker only oversubscribe the cores the workers share.
        """
        if self._model is None:
            import torch

            torch.set_num_threads(1)
            if self.path is not None:
                self._model = load_policy(self.path, self.scenario)
            else:
                assert self._bytes is not None  # a model object's saved bytes
                self._model = load_policy(io.BytesIO(self._bytes), self.scenario)
        return self._model

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if self.path is None and self._bytes is None and self._model is not None:
            buf = io.BytesIO()
            self._model.save(buf)
            state["_bytes"] = buf.getvalue()
        state["_model"] = None
        return state

    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """Roll the policy out from ``x0`` and certify the record (``rng`` is unused: the
        rollout is deterministic). The :class:`~ej_gym.demonstrators.protocol.Demonstration`, or
        None with :attr:`last_failure` set."""
        from ej_gym.certificates.rollout import certify_rollout

        sc = self.scenario
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * sc.n_links,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0: must be a finite ({4 * sc.n_links},) state, got {x0.shape}")
        t0 = time.perf_counter()
        ro = policy_rollouts(self.model, sc, x0[None, :], env_kwargs=self.env_kwargs)
        rollout_time = time.perf_counter() - t0
        v, xi = ro.v[0], ro.xi[0]
        dt = sc.control_period
        stats: dict[str, Any] = {
            "planner": f"sb3-{self.algorithm}",
            "policy": self.path or "in-memory",
            "planning_time": rollout_time,
            "episode_success": bool(ro.success[0]),
            "episode_length": int(ro.episode_length[0]),
            "duration": float(ro.episode_length[0] * dt),
            "peak_action": float(np.max(np.abs(v) / sc.action_scale)),
        }
        if ro.collided[0]:
            self.last_failure = (
                f"the policy's rollout collides at t = {ro.episode_length[0] * dt:.2f} s"
            )
            return None
        if not ro.success[0]:
            self.last_failure = f"the policy's rollout misses the Goal by t_max = {sc.t_max} s"
            return None
        cert = certify_rollout(sc, x0, v, trajectory=xi, samples_per_period=self.certify_samples)
        stats.update(
            delta=float(cert.delta),
            goal_time=cert.goal_time,
            arrival_time=cert.arrival_time,
            binding=cert.binding,
            min_clearance=float(np.min(cert.clearance)),
        )
        if not cert.valid:
            self.last_failure = (
                "the policy reaches the Goal but its record is not certified (delta = 0 with "
                f"{self.certify_samples} samples per period: grazes an obstacle or the Goal)"
            )
            return None
        self.last_failure = None
        return Demonstration(x0, v, xi, stats)


def policy_demonstrator(
    scenario: Scenario, path: str | os.PathLike[str] | None = None, **kwargs: Any
) -> PolicyDemonstrator:
    """A :class:`PolicyDemonstrator` of a saved policy (registered as ``sb3[:PATH]``).

    Args:
        scenario: the task.
        path: a saved SB3 model; None: the policy shipped for the scenario
            (:func:`shipped_policy_path`).
        **kwargs: passed to :class:`PolicyDemonstrator`.
    """
    source = str(shipped_policy_path(scenario)) if path is None else str(path)
    return PolicyDemonstrator(source, scenario, **kwargs)
