"""Demonstrators: the protocol (anything that maps an initial state to a signal ``v(t)``), the
registry every command resolves ``--demonstrator`` names in, and the built-in waypoint
demonstrations.

:mod:`~ej_gym.demonstrators.registry` (``register``, ``make``, ``names``; third-party entry
points), :mod:`~ej_gym.demonstrators.protocol` (``Demonstrator``, ``Demonstration``) and
:mod:`~ej_gym.demonstrators.waypoints` (the witness path). ``ej_gym`` never imports ``planners``:
its demonstrators are registered by entry-point strings.
"""

from ej_gym.demonstrators.registry import (
    ENTRY_POINT_GROUP,
    OMPL_GEOMETRIC_PLANNERS,
    DemonstratorEntry,
    canonical,
    describe,
    entry,
    make,
    names,
    parse,
    register,
    usages,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "OMPL_GEOMETRIC_PLANNERS",
    "DemonstratorEntry",
    "canonical",
    "describe",
    "entry",
    "make",
    "names",
    "parse",
    "register",
    "usages",
]
