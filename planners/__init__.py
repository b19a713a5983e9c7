"""Demonstrators for ej-gym: motion planners and policies that produce input signals ``v(t)``.

This package depends on :mod:`ej_gym`, never the other way round.

- :class:`OMPLDemonstrator` (:mod:`planners.ompl_geometric`): any OMPL geometric planner in joint
  space, the path shortcut and timed as a rest-to-rest spline (:mod:`planners.smoothing`).
- :class:`SteeringDemonstrator` (:mod:`planners.kinodynamic`, registered as ``kinodynamic``):
  OMPL planners over the full state ``xi`` whose motions are the exact steering of the linearized
  arm (:mod:`ej_gym.model.steering`).
- :class:`KinodynamicDemonstrator` (:mod:`planners.ompl_control`, ``kinodynamic-control``): OMPL
  control planners in ``xi`` with sampled controls and the exact closed-loop propagation.
- :class:`PolicyDemonstrator` (:mod:`planners.policy`): a trained Stable-Baselines3 policy.
- :mod:`planners.compare`: the demonstrator comparison (metrics, runs, tables, benchmark DB).
- :mod:`planners.commands`: the ``ej-gym compare`` and ``ej-gym train`` subcommands, found by
  ``ej_gym`` through the ``ej_gym.commands`` entry points.

The demonstrators implement :class:`ej_gym.demonstrators.protocol.Demonstrator` and register
themselves: :mod:`planners.registration` lists them with their capabilities, and the package's
``ej_gym.demonstrators`` entry point names that module, so every command accepts them. The names
are resolved lazily, so ``import planners`` imports neither OMPL nor the compiled kernels.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "KinodynamicDemonstrator",
    "OMPLDemonstrator",
    "PolicyDemonstrator",
    "SB3JointVelocityAction",
    "SB3VecEnv",
    "SteeringDemonstrator",
    "control_planner_names",
    "geometric_planner_names",
]

_LAZY = {
    "OMPLDemonstrator": "planners.ompl_geometric",
    "geometric_planner_names": "planners.ompl_geometric",
    "KinodynamicDemonstrator": "planners.ompl_control",
    "control_planner_names": "planners.ompl_control",
    "SteeringDemonstrator": "planners.kinodynamic",
    "PolicyDemonstrator": "planners.policy",
    "SB3VecEnv": "planners.sb3_vec_env",
    "SB3JointVelocityAction": "planners.sb3_vec_env",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'planners' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
