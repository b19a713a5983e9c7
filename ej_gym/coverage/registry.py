"""The coverage registry: representations of the coverage of Init by name.

A representation is registered under a name with an *entry point*, a ``"module:attr"`` string
naming a :class:`~ej_gym.coverage.base.Coverage` subclass (or a factory called as
``factory(scenario, design, **options)``), so naming one imports nothing: the module is imported
by :func:`make_coverage` only. The built-in ones are ``"boxes"``
(:class:`~ej_gym.coverage.boxes.BoxCoverage`, the default) and ``"dyadic"``
(:class:`~ej_gym.coverage.dyadic.DyadicCoverage`). A new representation is one module with a
:class:`~ej_gym.coverage.base.Coverage` subclass whose ``method`` is its name, registered by
:func:`register_coverage` (with an entry point string, or the class itself); nothing else changes.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

from ej_gym.coverage.base import Coverage
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import Scenario

__all__ = ["COVERAGES", "coverage_class", "coverage_names", "make_coverage", "register_coverage"]

_ENTRIES: dict[str, str | Callable[..., Coverage]] = {
    "boxes": "ej_gym.coverage.boxes:BoxCoverage",
    "dyadic": "ej_gym.coverage.dyadic:DyadicCoverage",
}
COVERAGES: Mapping[str, str | Callable[..., Coverage]] = MappingProxyType(_ENTRIES)
"""The registered coverages: name -> entry point (a ``"module:attr"`` string or the factory), in
registration order."""


def _check_entry(name: str, entry_point: Any) -> None:
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(
            f"register_coverage: name must be a non-empty string without ':', got {name!r}"
        )
    if isinstance(entry_point, str):
        module, sep, attr = entry_point.partition(":")
        if not (module and sep and attr):
            raise ValueError(
                f"register_coverage: entry_point must be 'module:attr', got {entry_point!r}"
            )
    elif not callable(entry_point):
        raise ValueError(
            f"register_coverage: entry_point must be 'module:attr' or a Coverage subclass, got "
            f"{entry_point!r}"
        )


def register_coverage(
    name: str, entry_point: str | Callable[..., Coverage], *, replace: bool = False
) -> None:
    """Register a coverage representation under ``name``.

    Args:
        name: the name :func:`make_coverage` takes, and the ``method`` its coverages report.
        entry_point: ``"module:attr"`` (imported by :func:`make_coverage` only) or the
            :class:`~ej_gym.coverage.base.Coverage` subclass (or factory) itself, called as
            ``entry_point(scenario, design, **options)``.
        replace: allow a name registered already to take the new entry point.

    Raises:
        ValueError: a bad name or entry point, or a name registered already (without
            ``replace``).
    """
    _check_entry(name, entry_point)
    if name in _ENTRIES and not replace and _ENTRIES[name] != entry_point:
        raise ValueError(f"register_coverage: {name!r} is registered already")
    _ENTRIES[name] = entry_point


def coverage_names() -> tuple[str, ...]:
    """The registered coverage names, in registration order."""
    return tuple(_ENTRIES)


def _unknown(name: Any) -> ValueError:
    close = difflib.get_close_matches(str(name), list(_ENTRIES), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ValueError(f"unknown coverage {name!r}{hint}; registered: {coverage_names()}")


def coverage_class(name: str) -> Callable[..., Coverage]:
    """The class (or factory) registered under ``name``, its module imported.

    Raises:
        ValueError: an unknown name (naming the closest registered one), or an entry point that
            does not import.
    """
    try:
        entry = _ENTRIES[name]
    except (KeyError, TypeError):
        raise _unknown(name) from None
    if not isinstance(entry, str):
        return entry
    module, _, attr = entry.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(
            f"coverage {name!r}: entry point {entry!r} does not import ({exc})"
        ) from exc


def make_coverage(
    name: str, scenario: Scenario, design: LinearDesign | None = None, **options: Any
) -> Coverage:
    """An empty coverage of ``scenario``'s Init of the representation registered as ``name``
    (``"boxes"``: :class:`~ej_gym.coverage.boxes.BoxCoverage`, exact disjoint boxes, the default
    one; ``"dyadic"``: :class:`~ej_gym.coverage.dyadic.DyadicCoverage`, the dyadic partition).

    Args:
        name: a registered name (:func:`coverage_names`).
        scenario: the task; its Init box defines the coordinates.
        design: the linear design the balls are certified under (default the scenario's).
        **options: the representation's own options (see its class) and ``balls``, balls to add
            at once.

    Returns:
        The coverage, a :class:`~ej_gym.coverage.base.Coverage` whose ``method`` is ``name``.

    Raises:
        ValueError: an unknown name, or an option out of its range (the message names it).
        TypeError: an option the representation does not take.
    """
    cov = coverage_class(name)(scenario, design, **options)
    if not isinstance(cov, Coverage):
        raise TypeError(
            f"coverage {name!r}: its entry point built a {type(cov).__name__}, not a Coverage"
        )
    if cov.method != name:
        raise ValueError(
            f"coverage {name!r}: its entry point built a Coverage whose method is {cov.method!r}"
        )
    return cov
