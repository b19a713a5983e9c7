"""The Stable-Baselines3 callbacks of a training run (:mod:`planners.training`): the certified
evaluation every ``eval_freq`` steps (:class:`CertifiedEvalCallback`), the record of the
joint-velocity action and env id for runs outside ``ej-gym train``
(:class:`RecordJointVelocityAction`, RL Zoo's ``callback``), PPO's value warm-up
(:class:`ValueWarmup`) and a tqdm bar (:class:`TqdmCallback`). SB3 is imported when this module
is (its base class)."""

from __future__ import annotations

import copy
import sys
from collections.abc import Callable
from typing import Any

from ej_gym.task.scenario import Scenario
from planners import training_evaluation
from planners.imitation import is_actor_parameter
from planners.policy import ACTION_WRAPPER_ATTRIBUTE, record_env_id
from planners.training_evaluation import Evaluation, evaluation_score, record_evaluation

__all__ = ["CertifiedEvalCallback", "RecordJointVelocityAction", "TqdmCallback", "ValueWarmup"]


def _callback_base() -> type:
    """SB3's ``BaseCallback`` (imported when this module is)."""
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class RecordJointVelocityAction(_callback_base()):  # type: ignore[misc]
    """SB3 callback that records, at the start of training, that the model acts through
    :class:`~ej_gym.wrappers.JointVelocityAction` with these keywords
    (:data:`~planners.policy.ACTION_WRAPPER_ATTRIBUTE`, saved with the model), so that
    :func:`~planners.policy.policy_rollouts` and the demonstrator apply the same servo, and
    that it was trained on ``ej_gym/ElasticArmJointVelocity-v0``
    (:data:`~planners.policy.ENV_ID_ATTRIBUTE`: SB3's own ``load`` gives ``model.env_id``). For
    training outside ``ej-gym train``, e.g. RL Zoo's ``callback`` hyperparameter
    (``planners/hyperparams/ppo.yml``); give it the servo's keywords.
    """

    def __init__(self, servo_bandwidth: float = 8.0, speed_fraction: float = 1.0) -> None:
        super().__init__()
        self.record = {
            "name": "JointVelocityAction",
            "servo_bandwidth": float(servo_bandwidth),
            "speed_fraction": float(speed_fraction),
        }

    def _on_training_start(self) -> None:
        setattr(self.model, ACTION_WRAPPER_ATTRIBUTE, dict(self.record))
        record_env_id(self.model)  # the saved file names ej_gym/ElasticArmJointVelocity-v0

    def _on_step(self) -> bool:
        return True


class CertifiedEvalCallback(_callback_base()):  # type: ignore[misc]
    """SB3 callback: every ``eval_freq`` environment steps,
    :func:`~planners.training_evaluation.evaluate_certified` the model and log success rate, mean
    delta and certified coverage (``eval/*`` keys).

    Args:
        scenario: the task.
        eval_freq: environment steps between evaluations (counted over all envs).
        n_episodes: episodes per evaluation.
        seed: base seed of the evaluation episodes.
        env_kwargs: ``gym.make`` keywords of the evaluation envs.
        on_evaluation: called with every :class:`Evaluation`.
        step_offset: environment steps taken before RL (the imitation stage's), added to the
            evaluations' ``step``.
        keep_best: keep a copy of the policy's parameters at its best evaluation
            (:func:`evaluation_score`).

    Attributes:
        evaluations: the evaluations so far.
        best: ``(evaluation, parameters)`` of the best evaluation so far (``keep_best``), or
            None.
    """

    def __init__(
        self,
        scenario: Scenario,
        eval_freq: int,
        n_episodes: int,
        *,
        seed: int = 10_000,
        env_kwargs: dict[str, Any] | None = None,
        on_evaluation: Callable[[Evaluation], None] | None = None,
        step_offset: int = 0,
        keep_best: bool = False,
    ) -> None:
        super().__init__(verbose=0)
        if int(eval_freq) < 1:
            raise ValueError(f"eval_freq: must be >= 1, got {eval_freq}")
        self.scenario = scenario
        self.eval_freq = int(eval_freq)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed)
        self.env_kwargs = dict(env_kwargs or {})
        self.on_evaluation = on_evaluation
        self.evaluations: list[Evaluation] = []
        self.step_offset = int(step_offset)
        self.keep_best = bool(keep_best)
        self.best: tuple[Evaluation, dict[str, Any]] | None = None
        self._next = self.eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            ev = training_evaluation.evaluate_certified(
                self.model, self.scenario, self.n_episodes, seed=self.seed,
                step=self.step_offset + self.num_timesteps, stage="rl",
                env_kwargs=self.env_kwargs,
            )  # fmt: skip
            self.evaluations.append(ev)
            record_evaluation(self.logger, ev)
            if self.keep_best and (
                self.best is None or evaluation_score(ev) >= evaluation_score(self.best[0])
            ):
                self.best = (ev, copy.deepcopy(self.model.policy.state_dict()))
            if self.on_evaluation is not None:
                self.on_evaluation(ev)
        return True


class ValueWarmup(_callback_base()):  # type: ignore[misc]
    """SB3 callback for PPO: the updates that follow the rollouts ending within the first
    ``steps`` RL steps (``num_timesteps <= steps`` when the rollout ends) train the value
    function alone. Before such an update the policy's parameters (everything but the value net:
    the policy net, the action net and the log standard deviation) get ``requires_grad =
    False``, so their gradients stay None and Adam leaves them exactly unchanged; after the
    warm-up, and at the end of training, they are trainable again. The policy's action
    distribution is unchanged during the warm-up, so its rollouts are the starting policy's.

    Args:
        steps: RL steps of the warm-up (>= 0; 0: none).

    Attributes:
        frozen_updates: updates so far that ran with the policy frozen.
    """

    def __init__(self, steps: int) -> None:
        super().__init__(verbose=0)
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise ValueError(f"vf_warmup_steps: must be a non-negative integer, got {steps!r}")
        self.steps = int(steps)
        self.frozen_updates = 0

    def _set_trainable(self, trainable: bool) -> None:
        for name, p in self.model.policy.named_parameters():
            if is_actor_parameter(self.model, name):
                p.requires_grad_(trainable)

    def _on_rollout_end(self) -> None:
        frozen = self.num_timesteps <= self.steps
        self._set_trainable(not frozen)
        self.frozen_updates += int(frozen)
        if self.logger is not None:
            self.logger.record("train/policy_frozen", int(frozen))

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._set_trainable(True)


class TqdmCallback(_callback_base()):  # type: ignore[misc]
    """A tqdm progress bar over the RL steps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__(verbose=0)
        self.total = int(total)
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, desc="rl", unit="step", dynamic_ncols=True,
                        disable=not sys.stderr.isatty())  # fmt: skip

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()
