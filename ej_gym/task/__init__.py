"""The reach-avoid task: the scenario (arm, Init, Goal, obstacles, timing, design) and its TOML
form, the exact workspace geometry, and the task in compiled form.

Imports only :mod:`ej_gym.model`: :mod:`~ej_gym.task.scenario` (``Scenario``,
``load_scenario``, the presets), :mod:`~ej_gym.task.geometry` (shapes, exact distances, the
obstacle world), :mod:`~ej_gym.task.arrays` (``TaskArrays`` and the numba kernels that evaluate
the task at a batch of configurations), :mod:`~ej_gym.task.scenario_bounds`,
:mod:`~ej_gym.task.scenario_resample` and :mod:`~ej_gym.task.scenario_toml`.
"""

from ej_gym.task.scenario import (
    SCENARIO_PRESETS,
    DesignSpec,
    InitSet,
    JointBoxGoal,
    Scenario,
    ScenarioError,
    ScenarioWarning,
    load_scenario,
)

__all__ = [
    "SCENARIO_PRESETS",
    "DesignSpec",
    "InitSet",
    "JointBoxGoal",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "load_scenario",
]
