"""Validation of the arguments both environments take, each error naming its field."""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from ej_gym.envs.core import RewardWeights

__all__ = ["check_task_arguments", "real_array"]

_REWARD_FIELDS = tuple(f.name for f in dataclasses.fields(RewardWeights))


def real_array(value: Any, field: str) -> np.ndarray:
    """``value`` as a float64 array; ``ValueError`` naming ``field`` unless it holds real numbers
    (booleans, complex numbers, strings and objects are refused, not coerced)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{field}: must hold real numbers, got {arr.dtype} {value!r}")
    return arr.astype(np.float64, copy=False)


def check_task_arguments(
    n_links: int,
    *,
    plant_substeps: Any,
    collision_substeps: Any,
    torque_limits: Any,
    track_torque: Any,
    reward_weights: Any,
) -> tuple[np.ndarray | None, RewardWeights | None]:
    """Validate the env arguments that :class:`~ej_gym.envs.core.ArmTask` takes, naming the field.

    Returns:
        ``(torque_limits, reward_weights)``: the limits as an (N,) float array (or None) and the
        weights as :class:`RewardWeights` (or None).

    Raises:
        ValueError: ``"<field>: <reason>"``.
    """
    for name, value in (
        ("plant_substeps", plant_substeps),
        ("collision_substeps", collision_substeps),
    ):
        if isinstance(value, bool | np.bool_):
            raise ValueError(f"{name}: must be a positive integer, got {value!r}")
    if not isinstance(track_torque, bool | np.bool_):
        raise ValueError(f"track_torque: must be True or False, got {track_torque!r}")
    limits = None
    if torque_limits is not None:
        limits = real_array(torque_limits, "torque_limits")
        if limits.ndim == 0:
            limits = np.full(n_links, float(limits))
        if limits.shape != (n_links,):
            raise ValueError(
                f"torque_limits: must be one number or {n_links} (one per link), got shape "
                f"{limits.shape}"
            )
        if np.any(np.isnan(limits)) or np.any(limits <= 0):
            raise ValueError(f"torque_limits: every entry must be > 0 (N m), got {limits.tolist()}")
    if reward_weights is None or isinstance(reward_weights, RewardWeights):
        return limits, reward_weights
    if not isinstance(reward_weights, Mapping):
        raise ValueError(
            "reward_weights: must be a RewardWeights, a dict of its fields "
            f"({', '.join(_REWARD_FIELDS)}) or None, got {type(reward_weights).__name__}"
        )
    for key, value in reward_weights.items():
        if key not in _REWARD_FIELDS:
            raise ValueError(
                f"reward_weights.{key}: unknown field; known: {', '.join(_REWARD_FIELDS)}"
            )
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"reward_weights.{key}: must be a real number, got {value!r}")
    return limits, RewardWeights(**{k: float(v) for k, v in reward_weights.items()})
