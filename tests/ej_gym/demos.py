"""Shared test demonstrations: known-valid rollouts of the presets (no planner needed)."""

from __future__ import annotations

import numpy as np

from ej_gym.demonstrators.waypoints import PRESET_ARCS as WITNESS
from ej_gym.demonstrators.waypoints import arc_config, witness_demonstration
from ej_gym.task.scenario import Scenario

__all__ = ["WITNESS", "arc_config", "witness_demo"]


def witness_demo(scenario: Scenario, start: np.ndarray | None = None):
    """``(x0, v)`` of the witness path (see
    :func:`ej_gym.demonstrators.waypoints.witness_demonstration`)."""
    return witness_demonstration(scenario, start)
