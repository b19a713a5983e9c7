"""Demonstrators: the protocol (anything that maps an initial state to a signal ``v(t)``), the
capabilities a demonstrator states, the registry every command resolves ``--demonstrator`` names
in, the checks every demonstration's nominal passes, and the built-in waypoint demonstrations.

:mod:`~ej_gym.demonstrators.registry` (``register``, ``make``, ``names``; packages' entry
points), :mod:`~ej_gym.demonstrators.info` (``DemonstratorInfo``, ``capabilities``),
:mod:`~ej_gym.demonstrators.protocol` (``Demonstrator``, ``Demonstration``),
:mod:`~ej_gym.demonstrators.nominal_checks` (``check_nominal``, ``DemonstrationFailure``) and
:mod:`~ej_gym.demonstrators.waypoints` (the witness path). ``ej_gym`` never imports ``planners``:
``planners`` registers its demonstrators itself, through its package's entry points.
"""

from typing import Any

from ej_gym.demonstrators.info import DemonstratorInfo, capabilities
from ej_gym.demonstrators.registry import (
    ENTRY_POINT_GROUP,
    DemonstratorEntry,
    canonical,
    describe,
    entries,
    entry,
    make,
    names,
    parse,
    register,
    usages,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "DemonstratorEntry",
    "DemonstratorInfo",
    "canonical",
    "capabilities",
    "describe",
    "entries",
    "entry",
    "make",
    "names",
    "parse",
    "register",
    "usages",
]


def __getattr__(name: str) -> Any:
    if name == "OMPL_GEOMETRIC_PLANNERS":  # derived from the registry (registry.__getattr__)
        from ej_gym.demonstrators import registry

        return registry.OMPL_GEOMETRIC_PLANNERS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
