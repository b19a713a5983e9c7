"""The reach-avoid task: the scenario (arm, Init, Goal, obstacles, timing, design) and its TOML
form, the exact workspace geometry, and the task in compiled form.

Imports only :mod:`ej_gym.model`: :mod:`~ej_gym.task.scenario` (``Scenario``,
``load_scenario``), its parts (:mod:`~ej_gym.task.scenario_fields` the declared fields,
:mod:`~ej_gym.task.init_set`, :mod:`~ej_gym.task.goals`, :mod:`~ej_gym.task.design_spec`,
:mod:`~ej_gym.task.scenario_toml`, :mod:`~ej_gym.task.scenario_checks`,
:mod:`~ej_gym.task.scenario_presets`, :mod:`~ej_gym.task.scenario_errors`,
:mod:`~ej_gym.task.scenario_values`, :mod:`~ej_gym.task.scenario_bounds`,
:mod:`~ej_gym.task.scenario_resample`), :mod:`~ej_gym.task.geometry` (the shape registry, exact
distances, the obstacle world) and :mod:`~ej_gym.task.arrays` (``TaskArrays`` and the numba
kernels that evaluate the task at a batch of configurations).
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
