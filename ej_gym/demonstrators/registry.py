"""The demonstrator registry: every command resolves ``--demonstrator`` names here.

In the manner of Gymnasium's environment registry, a demonstrator is registered under a name with
an *entry point*, a ``"module:attr"`` string naming a factory (a class or a function called as
``factory(scenario, **kwargs)``), and a :class:`~ej_gym.demonstrators.info.DemonstratorInfo`
stating its capabilities, so naming a demonstrator imports nothing: the module is imported by
:func:`make` only.

The functions, parameterised names, and how packages register theirs through entry points:
``docs/api/demonstrators.md#registering-demonstrators``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import tomllib
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from ej_gym.demonstrators.info import DemonstratorInfo
from ej_gym.demonstrators.protocol import DescribedDemonstrator

__all__ = [
    "ENTRY_POINT_GROUP",
    "DemonstratorEntry",
    "DemonstratorInfo",
    "canonical",
    "describe",
    "entries",
    "entry",
    "make",
    "names",
    "parse",
    "register",
    "usages",
]

ENTRY_POINT_GROUP = "ej_gym.demonstrators"
"""The package-metadata entry-point group through which packages register demonstrators."""

_INFO_FIELDS = frozenset(f.name for f in dataclasses.fields(DemonstratorInfo)) - {"defaults"}
"""The capability fields :func:`register` accepts as keywords (the rest are defaults)."""


@dataclasses.dataclass(frozen=True)
class DemonstratorEntry:
    """One registered demonstrator.

    Attributes:
        name: the canonical name (lookups are case-insensitive).
        entry_point: ``"module:attr"``, the factory, called as ``factory(scenario, **kwargs)``.
        info: its capabilities and how the name is built
            (:class:`~ej_gym.demonstrators.info.DemonstratorInfo`); its fields read through as
            properties of the entry (``entry.kind``, ``entry.time_limit``, ``entry.defaults``).

    Raises:
        ValueError: a malformed name, entry point or info.
    """

    name: str
    entry_point: str
    info: DemonstratorInfo = dataclasses.field(default_factory=DemonstratorInfo)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or ":" in self.name:
            raise ValueError(f"name: must be a non-empty string without ':', got {self.name!r}")
        module, sep, attr = str(self.entry_point).partition(":")
        if not (module and sep and attr):
            raise ValueError(
                f"entry_point: must be 'module:attr', got {self.entry_point!r} (for {self.name!r})"
            )
        if not isinstance(self.info, DemonstratorInfo):
            raise ValueError(f"info: must be a DemonstratorInfo, got {type(self.info).__name__}")

    @property
    def kind(self) -> str:
        """``info.kind``."""
        return self.info.kind

    @property
    def description(self) -> str:
        """``info.description``."""
        return self.info.description

    @property
    def time_limit(self) -> bool:
        """``info.time_limit``."""
        return self.info.time_limit

    @property
    def path_hint(self) -> bool:
        """``info.path_hint``."""
        return self.info.path_hint

    @property
    def certifies(self) -> bool:
        """``info.certifies``."""
        return self.info.certifies

    @property
    def certify_option(self) -> bool:
        """``info.certify_option``."""
        return self.info.certify_option

    @property
    def requires(self) -> str | None:
        """``info.requires``."""
        return self.info.requires

    @property
    def argument(self) -> str | None:
        """``info.argument``."""
        return self.info.argument

    @property
    def metavar(self) -> str:
        """``info.metavar``."""
        return self.info.metavar

    @property
    def argument_required(self) -> bool:
        """``info.argument_required``."""
        return self.info.argument_required

    @property
    def argument_help(self) -> str:
        """``info.argument_help``."""
        return self.info.argument_help

    @property
    def defaults(self) -> Mapping[str, Any]:
        """``info.defaults``."""
        return self.info.defaults

    @property
    def usage(self) -> str:
        """The form a user types: ``RRT``, ``sb3[:PATH]``, ``teach:FILE``."""
        info = self.info
        if info.argument is None:
            return self.name
        if info.argument_required:
            return f"{self.name}:{info.metavar}"
        return f"{self.name}[:{info.metavar}]"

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
    info: DemonstratorInfo | None = None,
    *,
    override: bool = False,
    **fields: Any,
) -> DemonstratorEntry:
    """Register a demonstrator.

    Args:
        name: the canonical name, unique case-insensitively.
        entry_point: ``"module:attr"``; nothing is imported now.
        info: its capabilities (:class:`~ej_gym.demonstrators.info.DemonstratorInfo`).
        override: replace an entry of the same name instead of raising.
        **fields: without ``info``, the info's fields by name (``kind="geometric"``,
            ``time_limit=True``, ...) and the remaining keywords as its ``defaults``; with
            ``info``, none may be given.

    Returns:
        The new entry.

    Raises:
        ValueError: a malformed name, entry point or info, keywords given beside ``info``, or a
            name already registered (without ``override``).
    """
    if info is None:
        known = {k: fields.pop(k) for k in list(fields) if k in _INFO_FIELDS}
        info = DemonstratorInfo(**known, defaults=fields)
    elif fields:
        raise ValueError(
            f"register({name!r}): give the capabilities in info, not as keywords "
            f"({', '.join(sorted(fields))})"
        )
    new = DemonstratorEntry(name=name, entry_point=entry_point, info=info)
    key = name.lower()
    if key in _REGISTRY and not override:
        raise ValueError(f"name: demonstrator {_REGISTRY[key].name!r} is already registered")
    _REGISTRY[key] = new
    return new


def _source_entry_points() -> dict[str, str]:
    """The ``ej_gym.demonstrators`` entries of the ``pyproject.toml`` of the source checkout
    ``ej_gym`` runs from ({} for an installed wheel, or a file that is not ej-gym's)."""
    path = Path(__file__).resolve().parents[2] / "pyproject.toml"
    try:
        project = tomllib.loads(path.read_text(encoding="utf-8")).get("project", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}
    if not isinstance(project, dict) or project.get("name") != "ej-gym":
        return {}
    table = project.get("entry-points", {}).get(ENTRY_POINT_GROUP, {})
    return {str(k): str(v) for k, v in table.items()} if isinstance(table, dict) else {}


def _plugin_entries() -> dict[str, str]:
    """``{name: value}`` of the entry-point group: installed metadata, then the source
    checkout's (which wins for a name in both)."""
    found = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    found.update(_source_entry_points())
    return found


def _add_module(name: str, module_name: str) -> None:
    """Register the ``DEMONSTRATORS`` of a registration module (names already registered are
    kept)."""
    module = importlib.import_module(module_name)
    listed = getattr(module, "DEMONSTRATORS", None)
    if not isinstance(listed, Iterable) or isinstance(listed, str | bytes | Mapping):
        raise ValueError(f"{module_name} has no DEMONSTRATORS sequence")
    found = list(listed)
    bad = [e for e in found if not isinstance(e, DemonstratorEntry)]
    if bad:
        raise ValueError(f"{module_name}.DEMONSTRATORS holds {type(bad[0]).__name__}, not entries")
    for e in found:
        _REGISTRY.setdefault(e.name.lower(), e)


def _load_plugins() -> None:
    """Register the entries of the ``ej_gym.demonstrators`` entry-point group (once)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    plugins = _plugin_entries()
    for name, value in plugins.items():  # registration modules first: their full info wins
        if ":" in value:
            continue
        try:
            _add_module(name, value.strip())
        except Exception as exc:  # a broken package must not break every command
            warnings.warn(
                f"{ENTRY_POINT_GROUP}: entry {name!r} skipped: registration module {value!r}: "
                f"{type(exc).__name__}: {exc}",
                stacklevel=3,
            )
    for name, value in plugins.items():
        if ":" not in value or name.lower() in _REGISTRY:
            continue  # a registration module, or a name registered already
        try:
            register(name, value, DemonstratorInfo(description=f"{name} ({value})"))
        except ValueError as exc:  # a malformed entry of some installed package: not ours to fail
            warnings.warn(f"{ENTRY_POINT_GROUP}: entry {name!r} skipped: {exc}", stacklevel=3)


def entries() -> tuple[DemonstratorEntry, ...]:
    """The registered entries, in :func:`names`' order."""
    _load_plugins()
    return tuple(sorted(_REGISTRY.values(), key=lambda e: e.name.lower()))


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
    (:class:`~ej_gym.demonstrators.protocol.DescribedDemonstrator`) when it has one, else the
    entry's description with ``{argument}`` and the defaults filled in."""
    if isinstance(demonstrator, DescribedDemonstrator):
        own = demonstrator.description
        if isinstance(own, str) and own:
            return own
    found, arg = parse(name)
    text = found.description or found.name
    try:
        return text.format(argument=arg, **found.defaults)
    except (KeyError, IndexError, ValueError):
        return text


def __getattr__(name: str) -> Any:
    if name == "OMPL_GEOMETRIC_PLANNERS":  # the names registered as OMPL geometric planners
        return tuple(e.name for e in entries() if e.kind == "geometric")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# -- ej_gym's own demonstrators (packages register theirs through entry points) ------------------

register(
    "witness", "ej_gym.demonstrators.protocol:witness_demonstrator",
    DemonstratorInfo(
        kind="witness",
        description="witness path (waypoints of ej_gym.demonstrators.waypoints.PRESET_ARCS[1:])",
    ),
)  # fmt: skip
register(
    "waypoints", "ej_gym.demonstrators.protocol:waypoint_file_demonstrator",
    DemonstratorInfo(
        kind="waypoints", argument="path", metavar="FILE", argument_required=True,
        argument_help="waypoint file", description="waypoints from {argument}",
    ),
)  # fmt: skip
register(
    "teach", "ej_gym.teach.record:teach_demonstrator",
    DemonstratorInfo(
        kind="teach", argument="path", metavar="FILE", argument_required=True,
        argument_help="waypoints.json file (ej-gym teach)",
        description="hand demonstrations from {argument} (ej-gym teach)",
    ),
)  # fmt: skip
