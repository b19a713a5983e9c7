"""The demonstrator registry: every command resolves ``--demonstrator`` names here.

In the manner of Gymnasium's environment registry, a demonstrator is registered under a name with
an *entry point*, a ``"module:attr"`` string naming a factory (a class or a function called as
``factory(scenario, **kwargs)``), so naming a demonstrator imports nothing: the module is imported
by :func:`make` only. ``ej_gym`` registers the built-in demonstrators this way, those that live in
``planners`` included, and never imports ``planners`` itself.

- :func:`register` adds a name (``register("RRT", "planners.ompl_geometric:OMPLDemonstrator",
  kind="geometric", planner="RRT")``: ``planner="RRT"`` is a default keyword of the factory).
- :func:`make` builds a demonstrator for a scenario: ``make("rrtconnect", scenario,
  time_limit=2.0)``. Names are case-insensitive; the canonical spelling is the registered one.
- A *parameterised* name carries an argument after a colon: ``sb3:PATH`` (the argument optional)
  or ``teach:FILE`` (required); the argument is passed to the factory as the keyword the entry
  declares (``path``).
- :func:`names` lists the registered names, :func:`usages` the forms a user types
  (``sb3[:PATH]``).

Third-party packages add demonstrators through the ``ej_gym.demonstrators`` entry-point group
of their package metadata (``pyproject.toml``)::

    [project.entry-points."ej_gym.demonstrators"]
    mine = "my_package.demonstrators:MyDemonstrator"

Each such entry is registered, the first time the registry is consulted (nothing is imported
then), as a plain name whose factory is called as ``factory(scenario, **kwargs)``; a name already
registered is kept. A package that needs more (defaults, an argument) calls :func:`register`
itself.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import warnings
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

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

ENTRY_POINT_GROUP = "ej_gym.demonstrators"
"""The package-metadata entry-point group third-party demonstrators are registered through."""

OMPL_GEOMETRIC_PLANNERS: tuple[str, ...] = (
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

_PLANNERS_OMPL = "the planners package with OMPL (pip install -e '.[planners]')"
_PLANNERS_SB3 = "the planners package with Stable-Baselines3 (pip install -e '.[rl]')"


@dataclasses.dataclass(frozen=True)
class DemonstratorEntry:
    """One registered demonstrator.

    Attributes:
        name: the canonical name (lookups are case-insensitive).
        entry_point: ``"module:attr"``, the factory, called as ``factory(scenario, **kwargs)``.
        kind: what it is, for callers that pass kind-specific options: ``"geometric"`` (an OMPL
            geometric planner), ``"kinodynamic"``, ``"sb3"``, ``"witness"``, ``"waypoints"``,
            ``"teach"``, or ``"other"``.
        argument: the factory keyword that a ``NAME:ARG`` suffix is passed as, or None when the
            name takes no argument.
        metavar: how the argument is shown (``PATH`` in ``sb3[:PATH]``).
        argument_required: whether ``NAME`` alone (no ``:ARG``) is an error.
        argument_help: what the argument is, in errors (``"policy path"``).
        time_limit: whether the factory takes a planning time limit ``time_limit`` (s).
        description: a one-line description; ``{argument}`` and the defaults' names are filled
            in by :func:`describe`.
        requires: what to install when the entry point does not import, in errors.
        defaults: keyword arguments of the factory (overridden by :func:`make`'s).
    """

    name: str
    entry_point: str
    kind: str = "other"
    argument: str | None = None
    metavar: str = "ARG"
    argument_required: bool = False
    argument_help: str = "value"
    time_limit: bool = False
    description: str = ""
    requires: str | None = None
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or ":" in self.name:
            raise ValueError(f"name: must be a non-empty string without ':', got {self.name!r}")
        module, sep, attr = str(self.entry_point).partition(":")
        if not (module and sep and attr):
            raise ValueError(
                f"entry_point: must be 'module:attr', got {self.entry_point!r} (for {self.name!r})"
            )
        object.__setattr__(self, "defaults", MappingProxyType(dict(self.defaults)))

    @property
    def usage(self) -> str:
        """The form a user types: ``RRT``, ``sb3[:PATH]``, ``teach:FILE``."""
        if self.argument is None:
            return self.name
        if self.argument_required:
            return f"{self.name}:{self.metavar}"
        return f"{self.name}[:{self.metavar}]"

    def load(self) -> Callable[..., Any]:
        """The factory (imports its module).

        Raises:
            ImportError: the module does not import (an optional dependency missing).
            AttributeError: the module has no such attribute.
        """
        module, _, attr = self.entry_point.partition(":")
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj


_REGISTRY: dict[str, DemonstratorEntry] = {}
_PLUGINS_LOADED = False


def register(
    name: str,
    entry_point: str,
    *,
    kind: str = "other",
    argument: str | None = None,
    metavar: str = "ARG",
    argument_required: bool = False,
    argument_help: str = "value",
    time_limit: bool = False,
    description: str = "",
    requires: str | None = None,
    override: bool = False,
    **defaults: Any,
) -> DemonstratorEntry:
    """Register a demonstrator (see :class:`DemonstratorEntry` for the fields).

    Args:
        name: the canonical name, unique case-insensitively.
        entry_point: ``"module:attr"``; nothing is imported now.
        override: replace an entry of the same name instead of raising.
        **defaults: default keyword arguments of the factory.

    Returns:
        The new entry.

    Raises:
        ValueError: a malformed name or entry point, or a name already registered (without
            ``override``).
    """
    new = DemonstratorEntry(
        name=name, entry_point=entry_point, kind=kind, argument=argument, metavar=metavar,
        argument_required=argument_required, argument_help=argument_help,
        time_limit=time_limit, description=description, requires=requires, defaults=defaults,
    )  # fmt: skip
    key = name.lower()
    if key in _REGISTRY and not override:
        raise ValueError(f"name: demonstrator {_REGISTRY[key].name!r} is already registered")
    _REGISTRY[key] = new
    return new


def _load_plugins() -> None:
    """Register the entries of the ``ej_gym.demonstrators`` entry-point group (once)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name.lower() in _REGISTRY:
            continue  # a built-in name, or registered already by the package itself
        try:
            register(ep.name, ep.value, description=f"{ep.name} ({ep.value})")
        except ValueError as exc:  # a malformed entry of some installed package: not ours to fail
            warnings.warn(f"{ENTRY_POINT_GROUP}: entry {ep.name!r} skipped: {exc}", stacklevel=2)


def names() -> tuple[str, ...]:
    """The registered names (canonical spelling), sorted case-insensitively."""
    _load_plugins()
    return tuple(sorted((e.name for e in _REGISTRY.values()), key=str.lower))


def usages() -> tuple[str, ...]:
    """The forms a user types, in :func:`names`' order (``sb3[:PATH]``, ``teach:FILE``)."""
    _load_plugins()
    return tuple(e.usage for e in sorted(_REGISTRY.values(), key=lambda e: e.name.lower()))


def _lookup(text: str) -> tuple[DemonstratorEntry, str, str, str]:
    """``(entry, raw, sep, argument)`` of a name as typed; raises for empty or unknown names."""
    _load_plugins()
    raw = str(text).strip()
    if not raw:
        raise ValueError("demonstrator: an empty demonstrator name")
    head, sep, arg = raw.partition(":")
    found = _REGISTRY.get(head.strip().lower())
    if found is None:
        raise ValueError(f"demonstrator: unknown {raw!r}; choose from {', '.join(usages())}")
    return found, raw, sep, arg


def parse(text: str) -> tuple[DemonstratorEntry, str | None]:
    """``(entry, argument)`` of a demonstrator name as typed (``" RRTConnect "``,
    ``"sb3:runs/ppo.zip"``).

    Raises:
        ValueError: an empty or unknown name (the message lists :func:`usages`), an argument given
            to a name that takes none, or a required or empty argument missing.
    """
    found, raw, sep, arg = _lookup(text)
    if found.argument is None:
        if sep:
            raise ValueError(f"demonstrator: {found.name!r} takes no argument, got {raw!r}")
        return found, None
    if sep and not arg:
        raise ValueError(f"demonstrator: {raw!r} needs a {found.argument_help} after the colon")
    if not sep and found.argument_required:
        raise ValueError(
            f"demonstrator: {found.name!r} needs an argument ({found.argument_help}): {found.usage}"
        )
    return found, (arg if sep else None)


def entry(text: str) -> DemonstratorEntry:
    """The :class:`DemonstratorEntry` of a name as typed, with or without its ``:ARG`` (the
    argument is not checked: see :func:`parse`).

    Raises:
        ValueError: an empty or unknown name.
    """
    return _lookup(text)[0]


def canonical(text: str) -> str:
    """The canonical spelling of a name as typed: ``"rrtconnect"`` -> ``"RRTConnect"``,
    ``"SB3:runs/p.zip"`` -> ``"sb3:runs/p.zip"`` (see :func:`parse`)."""
    found, arg = parse(text)
    return found.name if arg is None else f"{found.name}:{arg}"


def make(name: str, scenario: Any, **kwargs: Any) -> Any:
    """A demonstrator for ``scenario``: the entry's factory called with its defaults, the name's
    argument (if any) and ``kwargs``.

    Args:
        name: a name as typed (case-insensitive; ``NAME:ARG`` for parameterised names).
        scenario: the task (:class:`ej_gym.task.scenario.Scenario`).
        **kwargs: further factory keywords (override the registered defaults).

    Raises:
        ValueError: an unknown name or a bad argument (:func:`parse`), an entry point that does not
            import (the message says what to install), or the factory's own errors.
    """
    found, arg = parse(name)
    try:
        factory = found.load()
    except ImportError as exc:
        needs = found.requires or f"the module of {found.entry_point!r}"
        raise ValueError(
            f"demonstrator {found.usage}: needs {needs}: {type(exc).__name__}: {exc}"
        ) from None
    options = {**found.defaults, **kwargs}
    if arg is not None:
        options[found.argument] = arg  # type: ignore[index]
    return factory(scenario, **options)


def describe(name: str, demonstrator: Any = None) -> str:
    """A one-line description of a demonstrator made from ``name``: its own ``description``
    attribute when it has one, else the entry's description with ``{argument}`` and the defaults
    filled in."""
    own = getattr(demonstrator, "description", None)
    if isinstance(own, str) and own:
        return own
    found, arg = parse(name)
    text = found.description or found.name
    try:
        return text.format(argument=arg, **found.defaults)
    except (KeyError, IndexError, ValueError):
        return text


# -- the built-in demonstrators -------------------------------------------------------------------

for _planner in OMPL_GEOMETRIC_PLANNERS:
    register(
        _planner, "planners.ompl_geometric:OMPLDemonstrator", kind="geometric", time_limit=True,
        description="OMPL {planner} (geometric)", requires=_PLANNERS_OMPL, planner=_planner,
    )  # fmt: skip
del _planner
register(
    "kinodynamic", "planners.ompl_control:KinodynamicDemonstrator", kind="kinodynamic",
    time_limit=True, description="OMPL kinodynamic planner", requires=_PLANNERS_OMPL,
)  # fmt: skip
register(
    "witness", "ej_gym.demonstrators.protocol:witness_demonstrator", kind="witness",
    description="witness path (waypoints of ej_gym.demonstrators.waypoints.PRESET_ARCS[1:])",
)  # fmt: skip
register(
    "waypoints", "ej_gym.demonstrators.protocol:waypoint_file_demonstrator", kind="waypoints",
    argument="path", metavar="FILE", argument_required=True, argument_help="waypoint file",
    description="waypoints from {argument}",
)  # fmt: skip
register(
    "teach", "ej_gym.teach.record:teach_demonstrator", kind="teach", argument="path",
    metavar="FILE", argument_required=True, argument_help="waypoints.json file (ej-gym teach)",
    description="hand demonstrations from {argument} (ej-gym teach)",
)  # fmt: skip
register(
    "sb3", "planners.policy:policy_demonstrator", kind="sb3", argument="path", metavar="PATH",
    argument_help="policy path", description="SB3 policy", requires=_PLANNERS_SB3,
)  # fmt: skip
