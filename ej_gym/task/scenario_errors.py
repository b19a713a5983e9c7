"""The scenario's errors and warnings: :class:`ScenarioError` (one problem or several, each
naming the field and the reason) and :class:`ScenarioWarning`."""

from __future__ import annotations

import re
import sys
import warnings
from collections.abc import Iterable
from contextvars import ContextVar
from pathlib import Path
from typing import Any

__all__ = ["ScenarioError", "ScenarioWarning", "foreign_error", "warn_scenario"]


class ScenarioError(ValueError):
    """A validation error: ``"<source>: <field>: <reason>"``, or several at once.

    With several problems the message is ``"<source>: <n> problems:"`` followed by one line
    ``"  <field>: <reason>"`` per problem; :attr:`field` then joins their fields with ``", "``
    and :attr:`problems` lists them.

    Attributes:
        source: the file, or the class that was constructed (``"Scenario"``, ``"InitSet"``, ...).
        field: the dotted field path (``"init.q_low"``, ``"obstacles[2].radius"``), or ``None``
            for an error about the whole file (malformed TOML).
        reason: what is wrong (``"<n> problems"`` for several).
        problems: every ``(field, reason)``, one pair for a single problem.
    """

    def __init__(
        self,
        source: str,
        field: str | None,
        reason: str,
        problems: Iterable[tuple[str | None, str]] | None = None,
    ) -> None:
        self.source = str(source)
        self.field = field
        self.reason = str(reason)
        self.problems: tuple[tuple[str | None, str], ...] = (
            ((field, self.reason),) if problems is None else tuple(problems)
        )
        if len(self.problems) > 1:
            lines = [f"  {f}: {r}" if f else f"  {r}" for f, r in self.problems]
            message = f"{self.source}: {len(self.problems)} problems:\n" + "\n".join(lines)
        else:
            message = f"{self.source}: {field}: " if field else f"{self.source}: "
            message += self.reason
        super().__init__(message)

    @classmethod
    def combine(cls, source: str, errors: Iterable[ScenarioError]) -> ScenarioError:
        """One error reporting every problem of ``errors`` against ``source`` (a single problem
        keeps the plain ``"<source>: <field>: <reason>"`` form)."""
        problems = [p for e in errors for p in e.problems]
        if len(problems) == 1:
            field, reason = problems[0]
            return cls(source, field, reason)
        fields = ", ".join(f for f, _ in problems if f)
        return cls(source, fields or None, f"{len(problems)} problems", problems)

    def __reduce__(self) -> tuple[Any, ...]:
        return (ScenarioError, (self.source, self.field, self.reason, self.problems))

    def with_source(self, source: str) -> ScenarioError:
        """The same error reported against another source (a file name)."""
        return ScenarioError(source, self.field, self.reason, self.problems)

    def nested(self, source: str, prefix: str) -> ScenarioError:
        """The error of a nested object, reported as ``source: prefix.field: reason`` (each of
        several comma-separated fields, and each problem, prefixed)."""

        def join(field: str | None) -> str:
            if not field:
                return prefix
            return ", ".join(
                prefix + part if part.startswith("[") else f"{prefix}.{part}"
                for part in field.split(", ")
            )

        return ScenarioError.combine(
            source, [ScenarioError(source, join(f), r) for f, r in self.problems]
        )


class ScenarioWarning(UserWarning):
    """A scenario that is legal but cannot work as meant, warned once per problem at load.

    The message reads like a :class:`ScenarioError`'s, ``"<source>: <field>: <reason>"``. Filter
    it like any warning, or make it an error::

        warnings.simplefilter("error", ScenarioWarning)   # load_scenario now raises it
    """


# The source (file name) a scenario is being loaded from, for its warnings.
LOAD_SOURCE: ContextVar[str] = ContextVar("ej_gym_scenario_source", default="Scenario")

# Messages of the geometry and parameter classes start with "Class.field: ".
_FOREIGN_FIELD = re.compile(r"^([A-Z]\w*)\.(\w+): (.*)$", re.S)


def foreign_error(source: str, prefix: str, exc: Exception) -> ScenarioError:
    """Re-report a ``ValueError("<Class>.<field>: <reason>")`` of ``ArmParameters`` or a shape
    class as ``source: prefix.field: reason`` (as ``source: prefix: message`` otherwise)."""
    match = _FOREIGN_FIELD.match(str(exc))
    if match:
        return ScenarioError(source, f"{prefix}.{match.group(2)}", match.group(3))
    return ScenarioError(source, prefix, str(exc))


_TASK_DIR = str(Path(__file__).resolve().parent)


def warn_scenario(message: str) -> None:
    """Warn a :class:`ScenarioWarning` at the first caller outside :mod:`ej_gym.task` (and
    outside ``dataclasses``, whose generated ``__init__`` runs the checks)."""
    import dataclasses

    frame: Any = sys._getframe(0)
    level = 1
    while frame is not None:
        name = frame.f_code.co_filename
        internal = name.startswith(_TASK_DIR) or name in (dataclasses.__file__, "<string>")
        if not internal:
            break
        frame = frame.f_back
        level += 1
    warnings.warn(message, ScenarioWarning, stacklevel=level)
