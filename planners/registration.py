"""The demonstrators of ``planners``, registered in :mod:`ej_gym.demonstrators.registry`.

This module is the registration module named by the package's entry point (``planners =
"planners.registration"`` in the ``ej_gym.demonstrators`` group of ``pyproject.toml``): the
registry imports it the first time it is consulted and registers every entry of
:data:`DEMONSTRATORS`. It imports nothing but the registry's types, so naming a demonstrator
still imports neither OMPL nor Stable-Baselines3; each factory's module is imported by
``ej_gym.demonstrators.make`` only. Adding a demonstrator to ``planners`` is one entry here.
"""

from __future__ import annotations

from ej_gym.demonstrators.info import DemonstratorInfo
from ej_gym.demonstrators.registry import DemonstratorEntry

__all__ = [
    "CONTROL_INFO",
    "DEMONSTRATORS",
    "GEOMETRIC_INFO",
    "GEOMETRIC_PLANNERS",
    "POLICY_INFO",
    "STEERING_INFO",
]

GEOMETRIC_PLANNERS: tuple[str, ...] = (
    "AORRTC",
    "BFMT",
    "BITstar",
    "BKPIECE1",
    "FMT",
    "InformedRRTstar",
    "KPIECE1",
    "LBKPIECE1",
    "PRM",
    "PRMstar",
    "RRT",
    "RRTConnect",
    "RRTstar",
    "SORRTstar",
)
"""The planner classes of OMPL's Python ``ompl.geometric`` module (OMPL 2.0.1), each registered
under its class name as a geometric demonstrator."""

_OMPL = "the planners package with OMPL (pip install -e '.[planners]')"
_SB3 = "the planners package with Stable-Baselines3 (pip install -e '.[rl]')"

GEOMETRIC_INFO = DemonstratorInfo(
    kind="geometric", time_limit=True, path_hint=True, certifies=True, certify_option=True,
    requires=_OMPL, description="OMPL {planner} (geometric)",
)  # fmt: skip
"""The capabilities of :class:`planners.ompl_geometric.OMPLDemonstrator`."""

STEERING_INFO = DemonstratorInfo(
    kind="kinodynamic", time_limit=True, certifies=True, certify_option=True, requires=_OMPL,
    description="kinodynamic OMPL {planner} with exact steering of the linearized arm",
)  # fmt: skip
"""The capabilities of :class:`planners.kinodynamic.SteeringDemonstrator`."""

CONTROL_INFO = DemonstratorInfo(
    kind="kinodynamic", time_limit=True, certifies=True, certify_option=True, requires=_OMPL,
    description="OMPL control planner with sampled controls",
)  # fmt: skip
"""The capabilities of :class:`planners.ompl_control.KinodynamicDemonstrator`."""

POLICY_INFO = DemonstratorInfo(
    kind="sb3", argument="path", metavar="PATH", argument_help="policy path", certifies=True,
    description="SB3 policy", requires=_SB3,
)  # fmt: skip
"""The capabilities of :func:`planners.policy.policy_demonstrator` (``sb3[:PATH]``)."""

DEMONSTRATORS: tuple[DemonstratorEntry, ...] = (
    *(
        DemonstratorEntry(
            name,
            "planners.ompl_geometric:OMPLDemonstrator",
            GEOMETRIC_INFO.replace(defaults={"planner": name}),
        )
        for name in GEOMETRIC_PLANNERS
    ),
    DemonstratorEntry(
        "kinodynamic",
        "planners.kinodynamic:SteeringDemonstrator",
        STEERING_INFO.replace(defaults={"planner": "RRTConnect"}),
    ),
    DemonstratorEntry(
        "kinodynamic-control", "planners.ompl_control:KinodynamicDemonstrator", CONTROL_INFO
    ),
    DemonstratorEntry("sb3", "planners.policy:policy_demonstrator", POLICY_INFO),
)
"""Every demonstrator of ``planners``, registered by name."""
