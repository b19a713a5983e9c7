"""What a demonstrator can do: :class:`DemonstratorInfo`, the capabilities a registry entry states
and a demonstrator object may declare, and :func:`capabilities`, the one place that reads them.

Code that needs a capability (does this demonstrator take a path hint, a time limit, a
``certify`` switch?) asks the registry entry (:attr:`DemonstratorEntry.info
<ej_gym.demonstrators.registry.DemonstratorEntry.info>`) when it has a name, or
:func:`capabilities` when it has an object; it never probes attributes of its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

__all__ = [
    "KINDS",
    "NO_CAPABILITIES",
    "DeclaresCapabilities",
    "DemonstratorInfo",
    "capabilities",
]

KINDS: tuple[str, ...] = (
    "geometric",
    "kinodynamic",
    "sb3",
    "witness",
    "waypoints",
    "teach",
    "other",
)
"""The kinds the built-in demonstrators use (a package may name its own)."""


@dataclasses.dataclass(frozen=True)
class DemonstratorInfo:
    """The capabilities of a demonstrator and how its registered name is built.

    Attributes:
        kind: what it is, for callers that pass kind-specific options: ``"geometric"`` (an OMPL
            geometric planner), ``"kinodynamic"``, ``"sb3"``, ``"witness"``, ``"waypoints"``,
            ``"teach"``, ``"other"``, or a kind of the registering package's own.
        description: a one-line description; ``{argument}`` and the defaults' names are filled in
            by :func:`ej_gym.demonstrators.registry.describe`.
        time_limit: the factory takes a planning time limit ``time_limit`` (s).
        path_hint: ``demonstrate(x0, rng, path_hint=...)`` takes an earlier demonstration's
            joint-space waypoints (K, N), rad (synthesis with ``reuse_paths`` offers them).
        certifies: the demonstrations it returns have been certified by the demonstrator itself
            (a certificate with ``delta > 0``), unless ``certify=False`` switches that off.
        certify_option: the factory takes ``certify`` (bool), switching that check on or off
            (``ej-gym synthesize`` passes False: synthesis certifies every demonstration itself).
        requires: what to install when the entry point does not import, in errors.
        argument: the factory keyword that a ``NAME:ARG`` suffix is passed as, or None when the
            name takes no argument.
        metavar: how the argument is shown (``PATH`` in ``sb3[:PATH]``).
        argument_required: whether ``NAME`` alone (no ``:ARG``) is an error.
        argument_help: what the argument is, in errors (``"policy path"``).
        defaults: keyword arguments of the factory (overridden by ``make``'s), read-only.

    Raises:
        ValueError: a field of the wrong type (named in the message).
    """

    kind: str = "other"
    description: str = ""
    time_limit: bool = False
    path_hint: bool = False
    certifies: bool = False
    certify_option: bool = False
    requires: str | None = None
    argument: str | None = None
    metavar: str = "ARG"
    argument_required: bool = False
    argument_help: str = "value"
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("kind", "description", "metavar", "argument_help"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"DemonstratorInfo.{name}: must be a string")
        if not self.kind:
            raise ValueError("DemonstratorInfo.kind: must be a non-empty string")
        for name in ("time_limit", "path_hint", "certifies", "certify_option", "argument_required"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"DemonstratorInfo.{name}: must be a bool")
        for name in ("requires", "argument"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, str) and value):
                raise ValueError(f"DemonstratorInfo.{name}: must be a non-empty string or None")
        if self.argument_required and self.argument is None:
            raise ValueError("DemonstratorInfo.argument_required: needs an argument name")
        if not isinstance(self.defaults, Mapping) or not all(
            isinstance(k, str) for k in self.defaults
        ):
            raise ValueError("DemonstratorInfo.defaults: must be a mapping with string keys")
        object.__setattr__(self, "defaults", MappingProxyType(dict(self.defaults)))

    def replace(self, **changes: Any) -> DemonstratorInfo:
        """A copy with ``changes`` (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


NO_CAPABILITIES = DemonstratorInfo()
"""The capabilities of a demonstrator that declares none: no time limit, no path hint, does not
certify itself."""


@runtime_checkable
class DeclaresCapabilities(Protocol):
    """A demonstrator that states its capabilities as an ``info`` attribute (usually a class
    attribute)."""

    info: DemonstratorInfo


def capabilities(demonstrator: Any) -> DemonstratorInfo:
    """The capabilities ``demonstrator`` declares (its ``info``, a :class:`DemonstratorInfo`),
    else :data:`NO_CAPABILITIES`."""
    if isinstance(demonstrator, DeclaresCapabilities) and isinstance(
        demonstrator.info, DemonstratorInfo
    ):
        return demonstrator.info
    return NO_CAPABILITIES
