"""The certified evaluation of a policy during and after training (:mod:`planners.training`):
:func:`evaluate_certified` runs the deterministic policy from Init in exact mode, counts the
episodes that reach the Goal without a collision and certifies every successful rollout's
record; :class:`Evaluation` is its result, :func:`evaluation_score` ranks evaluations, and
:func:`record_evaluation` logs one to an SB3 logger."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from ej_gym.task.scenario import Scenario
from planners.policy import policy_rollouts

__all__ = [
    "Evaluation",
    "evaluate_certified",
    "evaluation_score",
    "format_delta",
    "record_evaluation",
]


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The certified evaluation of a policy (see :func:`evaluate_certified`).

    Attributes:
        step: environment steps simulated before this evaluation: the imitation rounds'
            rollouts (every arm of every round, ``starts x max_steps`` per round), then the RL
            steps on top (one axis for both stages).
        stage: ``"imitation"``, ``"rl"`` or ``"final"``.
        n_episodes: episodes from Init.
        success_rate: fraction that reached the Goal without a collision (exact mode).
        collision_rate: fraction that ended in a collision.
        mean_episode_length: mean control periods until the episode ended.
        mean_return: mean episode return.
        n_certified: successful rollouts whose record certified a ball (``delta > 0``).
        mean_delta: mean radius of those balls (psi units; NaN when none).
        coverage_estimated: Monte Carlo fraction of Init inside the union of the balls.
        coverage_low, coverage_high: its 95 % Clopper-Pearson interval.
        coverage_certified: certified (lower-bound) fraction of Init.
        wall_time: seconds the evaluation took.
    """

    step: int
    stage: str
    n_episodes: int
    success_rate: float
    collision_rate: float
    mean_episode_length: float
    mean_return: float
    n_certified: int
    mean_delta: float
    coverage_estimated: float
    coverage_low: float
    coverage_high: float
    coverage_certified: float
    wall_time: float

    def to_dict(self) -> dict[str, Any]:
        """Plain values (NaN as None)."""
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in dataclasses.asdict(self).items()
        }


def evaluate_certified(
    model: Any,
    scenario: Scenario,
    n_episodes: int = 200,
    *,
    seed: int = 10_000,
    step: int = 0,
    stage: str = "final",
    env_kwargs: dict[str, Any] | None = None,
    coverage_samples: int = 20_000,
    certify_samples: int = 8,
) -> Evaluation:
    """Evaluate ``model`` deterministically on ``n_episodes`` exact-mode episodes from Init
    (episode ``i`` reset with ``seed + i``) and certify the successful ones.

    Each successful rollout's record, the policy continued to ``t_max`` as
    :class:`~planners.policy.PolicyDemonstrator` does (:func:`~planners.policy.policy_rollouts`),
    is certified as an open-loop signal (:func:`ej_gym.certificates.rollout.certify_rollout`); the
    valid balls are added to a :class:`~ej_gym.coverage.base.Coverage` of Init.
    """
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.coverage.registry import make_coverage

    t0 = time.perf_counter()
    ro = policy_rollouts(model, scenario, n_episodes=n_episodes, seed=seed, env_kwargs=env_kwargs)
    cov = make_coverage("boxes", scenario)
    deltas = []
    for i in np.flatnonzero(ro.success):
        cert = certify_rollout(
            scenario, ro.x0[i], ro.v[i], trajectory=ro.xi[i], samples_per_period=certify_samples
        )
        if cert.valid:
            deltas.append(cert.delta)
            cov.add(cert.ball())
    est = cov.estimated_fraction(n_samples=coverage_samples, rng=seed)
    return Evaluation(
        step=int(step),
        stage=stage,
        n_episodes=int(n_episodes),
        success_rate=float(np.mean(ro.success)),
        collision_rate=float(np.mean(ro.collided)),
        mean_episode_length=float(np.mean(ro.episode_length)),
        mean_return=float(np.mean(ro.returns)),
        n_certified=len(deltas),
        mean_delta=float(np.mean(deltas)) if deltas else math.nan,
        coverage_estimated=float(est.fraction),
        coverage_low=float(est.low),
        coverage_high=float(est.high),
        coverage_certified=float(cov.certified_fraction()),
        wall_time=time.perf_counter() - t0,
    )


def format_delta(delta: float) -> str:
    """A mean radius for printing: ``"n/a"`` when no rollout certified (NaN), else 4 digits."""
    return f"{delta:.4g}" if math.isfinite(delta) else "n/a (none certified)"


def record_evaluation(logger: Any, ev: Evaluation) -> None:
    """Write an evaluation to an SB3 logger (``eval/...`` keys) and dump it at its step (nothing
    without a logger)."""
    if logger is None:
        return
    for key in ("success_rate", "collision_rate", "mean_episode_length", "mean_return",
                "n_certified", "coverage_estimated", "coverage_certified"):  # fmt: skip
        logger.record(f"eval/{key}", getattr(ev, key))
    if math.isfinite(ev.mean_delta):
        logger.record("eval/mean_delta", ev.mean_delta)
    logger.dump(ev.step)


def evaluation_score(ev: Evaluation) -> tuple[float, float, float]:
    """How :class:`CertifiedEvalCallback` ranks evaluations (larger is better): the success
    rate, then the negated collision rate, then the mean delta (NaN counts as 0)."""
    delta = ev.mean_delta if ev.mean_delta == ev.mean_delta else 0.0
    return (ev.success_rate, -ev.collision_rate, float(delta))
