"""``CertifyRollouts``: certify every episode of an :class:`~ej_gym.envs.ElasticArmEnv` (modelled on
Gymnasium's ``RecordEpisodeStatistics``)."""

from __future__ import annotations

from collections import deque
from typing import Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import Certificate, certify_rollout

__all__ = ["CertifyRollouts"]


class CertifyRollouts(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                      gym.utils.RecordConstructorArgs):  # fmt: skip
    """Record the initial state and the applied input of every episode and certify it when the
    episode ends (:func:`~ej_gym.certificates.rollout.certify_rollout`).

    On ``reset`` the wrapper records ``x0 = env.unwrapped.state``; on every ``step`` it appends
    ``info["v"]``, the physical input the env actually applied (rad/s^4, already clipped to the
    action bounds, so the recorded signal is exactly what was applied and always replayable within
    ``[-1, 1]``). When the episode terminates or is truncated it certifies ``(x0, v)`` against the
    env's scenario and design and adds to ``info``::

        info["certificate"] = Certificate.summary()
        # {"valid", "delta", "delta_goal", "delta_unsafe", "goal_time", "arrival_time",
        #  "binding", "binding_time", "binding_link", "deltas", "design_fingerprint", "x0"}

    A valid certificate's ball (:meth:`~ej_gym.certificates.rollout.Certificate.ball`) is added to
    :attr:`coverage` and to :attr:`controller`.

    Certificate reward: when the env's ``reward_weights.certificate`` is positive, the last
    step's reward gets :func:`~ej_gym.envs.core.certificate_reward` of the certificate (``w *
    max(0, ln(delta / 1e-4))``, 0 for an invalid one), also in ``info["reward_certificate"]``.

    The episode's signal ends where the episode ends (at the Goal), so the certificate is for that
    signal; a demonstration run past the Goal (e.g. to rest inside it) may certify a larger ball.

    Guarantee. The certificate is about the arm *model*: the same ``v`` applied open loop through
    the exact feedback linearization and ``w = K xi + v`` of the env's design. That is exactly what
    ``simulation="exact"`` simulates. In ``simulation="plant"`` the wrapper still certifies (the
    recorded ``x0`` is the plant's state, the ``v`` the plant's input), but the certificate states
    what the model does from there, not what the plant did: with ``plant_params`` different from
    the model, torque limits or integration error it may disagree with the episode.

    The wrapper changes neither spaces nor observations, nor rewards (but for the certificate
    term) or the other ``info`` keys.

    Args:
        env: an :class:`~ej_gym.envs.ElasticArmEnv`, possibly wrapped.
        coverage: the coverage object to add balls to (``add(ball)``); default a new
            ``ej_gym.coverage.make_coverage("boxes", scenario, design)``.
        per_link: also compute per-link radii (``certify_rollout(per_link=True)``).
        samples_per_period: geometry sub-samples per control period for the certificate.
        buffer_length: length of :attr:`certificate_queue`.

    Attributes:
        certificate_queue: the summaries of the last ``buffer_length`` episodes.
        certificates: number of episodes certified.
        valid_count: number of those with a valid certificate.
        last_certificate: the last :class:`~ej_gym.certificates.rollout.Certificate` (None
            before the first).
        coverage: the coverage object.
        controller: a :class:`~ej_gym.certificates.controller.CertifiedController` of every
            valid ball.
    """

    def __init__(
        self,
        env: gym.Env[np.ndarray, np.ndarray],
        *,
        coverage: Any = None,
        per_link: bool = False,
        samples_per_period: int = 8,
        buffer_length: int = 100,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, per_link=per_link, samples_per_period=samples_per_period,
            buffer_length=buffer_length,
        )  # fmt: skip
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        scenario = getattr(base, "scenario", None)
        design = getattr(base, "design", None)
        if scenario is None or design is None or not hasattr(base, "state"):
            raise ValueError(
                "CertifyRollouts: env must be an ElasticArmEnv (needs unwrapped.scenario, "
                f".design and .state), got {type(base).__name__}"
            )
        if int(samples_per_period) != samples_per_period or samples_per_period < 1:
            raise ValueError(
                f"CertifyRollouts: samples_per_period must be a positive integer, got "
                f"{samples_per_period!r}"
            )
        if int(buffer_length) != buffer_length or buffer_length < 1:
            raise ValueError(
                f"CertifyRollouts: buffer_length must be a positive integer, got {buffer_length!r}"
            )
        self.scenario = scenario
        self.design = design
        self.per_link = bool(per_link)
        self.samples_per_period = int(samples_per_period)
        if coverage is None:
            from ej_gym.coverage.registry import make_coverage

            coverage = make_coverage("boxes", scenario, design)
        else:
            _check_coverage(coverage, scenario, design)
        self.coverage = coverage
        self.controller = CertifiedController(scenario, design)
        self.certificate_queue: deque[dict[str, Any]] = deque(maxlen=int(buffer_length))
        self.certificates = 0
        self.valid_count = 0
        self.last_certificate: Certificate | None = None
        self._x0: np.ndarray | None = None
        self._v: list[np.ndarray] = []

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env and start recording from its state."""
        obs, info = super().reset(seed=seed, options=options)
        base = cast(Any, self.env.unwrapped)  # has .state (checked at construction)
        self._x0 = np.array(base.state, dtype=np.float64)
        self._v = []
        return obs, info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step the env, record ``info["v"]``, and certify the episode when it ends."""
        obs, reward, terminated, truncated, info = super().step(action)
        if self._x0 is None:  # stepping past the end of an episode: nothing to certify
            return obs, reward, terminated, truncated, info
        self._v.append(np.array(info["v"], dtype=np.float64))
        if terminated or truncated:
            if "certificate" in info:
                raise ValueError("CertifyRollouts: info already has a 'certificate' key")
            cert = certify_rollout(
                self.scenario, self._x0, np.array(self._v), design=self.design,
                samples_per_period=self.samples_per_period, per_link=self.per_link,
            )  # fmt: skip
            summary = cert.summary()
            info["certificate"] = summary
            weights = getattr(self.env.unwrapped, "reward_weights", None)
            if weights is not None and getattr(weights, "certificate", 0.0) > 0.0:
                from ej_gym.envs.core import certificate_reward

                bonus = certificate_reward(weights, cert.valid, cert.delta)
                info["reward_certificate"] = bonus
                reward = float(reward) + bonus
            self.certificate_queue.append(summary)
            self.certificates += 1
            self.last_certificate = cert
            if cert.valid:
                ball = cert.ball()
                self.valid_count += 1
                self.controller.add(ball)
                self.coverage.add(ball)
            self._x0 = None
            self._v = []
        return obs, reward, terminated, truncated, info


def _check_coverage(coverage: Any, scenario: Any, design: Any) -> None:
    if not callable(getattr(coverage, "add", None)):
        raise ValueError(
            f"CertifyRollouts: coverage must have an add(ball) method, got {type(coverage)!r}"
        )
    other = getattr(coverage, "scenario", None)
    if other is not None and hasattr(other, "fingerprint"):
        if other.fingerprint() != scenario.fingerprint():
            raise ValueError("CertifyRollouts: the coverage object is for another scenario")
    other_design = getattr(coverage, "design", None)
    if other_design is not None and hasattr(other_design, "fingerprint"):
        if other_design.fingerprint() != design.fingerprint():
            raise ValueError("CertifyRollouts: the coverage object is for another design")
