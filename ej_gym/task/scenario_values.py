"""Checks of the values a scenario is made of (tables and their keys, numbers, per-link
vectors), each raising or collecting a :class:`~ej_gym.task.scenario_errors.ScenarioError` that
names the field and the reason."""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

from ej_gym.task.geometry.registry import closest_name
from ej_gym.task.scenario_errors import ScenarioError, foreign_error

__all__ = [
    "Problems",
    "ProblemsRecorded",
    "arrays_equal",
    "check_keys",
    "number",
    "points",
    "unknown_key_reason",
    "vector",
]

_T = TypeVar("_T")


def unknown_key_reason(key: Any, known: Sequence[str]) -> str:
    """``"unknown field (did you mean 'x'?); known: a, b"`` for a mistyped key."""
    hint = closest_name(str(key), known)
    near = f" (did you mean {hint!r}?)" if hint else ""
    return f"unknown field{near}; known: {', '.join(sorted(known))}"


class ProblemsRecorded(Exception):
    """Raised by a reader that recorded its problems in a :class:`Problems` and has no value."""


class Problems:
    """The problems found while reading a scenario, to report all of them at once.

    Args:
        source: the file (or class) they are reported against.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.errors: list[ScenarioError] = []
        self.missing: list[str] = []

    def add(self, field: str | None, reason: str) -> None:
        """Record one problem."""
        self.errors.append(ScenarioError(self.source, field, reason))

    def add_error(self, exc: ScenarioError, prefix: str | None = None) -> None:
        """Record every problem of ``exc`` (reported under ``prefix`` when given)."""
        self.errors.append(exc.nested(self.source, prefix) if prefix else exc)

    def attempt(self, build: Callable[[], _T], prefix: str | None = None) -> tuple[bool, _T | None]:
        """``(True, build())``, or ``(False, None)`` with its error recorded (a
        :class:`ScenarioError` under ``prefix``; another ``ValueError`` of a class that names
        its field as ``"<Class>.<field>: <reason>"``, likewise)."""
        try:
            return True, build()
        except ProblemsRecorded:
            pass
        except ScenarioError as exc:
            self.add_error(exc, prefix)
        except ValueError as exc:
            self.errors.append(foreign_error(self.source, prefix or "", exc))
        return False, None

    def __bool__(self) -> bool:
        return bool(self.errors or self.missing)

    def mark(self) -> tuple[int, int]:
        """A mark of what is recorded so far, for :meth:`changed_since`."""
        return len(self.errors), len(self.missing)

    def changed_since(self, mark: tuple[int, int]) -> bool:
        """Whether a problem was recorded after :meth:`mark` gave ``mark``."""
        return self.mark() != mark

    def error(self, order: Sequence[str] = ()) -> ScenarioError:
        """One error with every problem: the missing fields first (one problem ``"a, b:
        missing"``), then the others, in the order of their top-level field in ``order``
        (unknown ones first), else in the order found."""
        rank = {name: i for i, name in enumerate(order)}

        def key(exc: ScenarioError) -> int:
            top = re.split(r"[.\[]", exc.field or "", maxsplit=1)[0]
            return rank.get(top, -1)

        found = sorted(self.errors, key=key) if order else list(self.errors)
        if self.missing:
            found.insert(0, ScenarioError(self.source, ", ".join(self.missing), "missing"))
        return ScenarioError.combine(self.source, found)

    def raise_if_any(self, order: Sequence[str] = ()) -> None:
        """Raise :meth:`error` (in ``order``) when a problem was recorded."""
        if self:
            raise self.error(order)


def check_keys(
    data: Any,
    source: str,
    field: str,
    required: Sequence[str],
    optional: Sequence[str] = (),
    problems: Problems | None = None,
) -> bool:
    """Check a table's keys: each unknown key is a problem (with the closest known name), the
    missing required keys are collected (but for one that a mistyped key is closest to: the
    typo's problem names it).

    Without ``problems`` the first problem is raised (every missing key together); with it,
    everything is recorded there. Returns whether ``data`` is a table.

    Raises:
        ScenarioError: without ``problems``, on a non-table, an unknown or a missing key.
    """
    sink = Problems(source) if problems is None else problems
    if not isinstance(data, Mapping):
        sink.add(field or None, f"expected a table, got {type(data).__name__}")
        if problems is None:
            sink.raise_if_any()
        return False
    known = [*required, *optional]
    meant: set[str] = set()
    for key in data:
        if key not in known:
            sink.add(f"{field}.{key}" if field else str(key), unknown_key_reason(key, known))
            meant.add(closest_name(str(key), known) or "")
    # a required key that a mistyped one stands for is reported by the typo alone
    sink.missing.extend(
        f"{field}.{key}" if field else key
        for key in required
        if key not in data and key not in meant
    )
    if problems is None:
        if sink.errors:
            raise sink.errors[0]
        sink.raise_if_any()
    return True


def number(value: Any, source: str, field: str) -> float:
    """``value`` as a finite float: a real number, not a bool or a string.

    Raises:
        ScenarioError: naming the field: not a real number, not finite, or an integer too
            large for a float.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(source, field, f"must be a real number, got {value!r}")
    try:
        x = float(value)
    except OverflowError:
        digits = len(str(value).lstrip("-"))
        raise ScenarioError(
            source, field, f"must be finite, got an integer of {digits} digits"
        ) from None
    if not math.isfinite(x):
        raise ScenarioError(source, field, f"must be finite, got {x}")
    return x


def _numeric_array(value: Any, source: str, field: str) -> np.ndarray:
    try:
        raw = np.asarray(value)
        if raw.dtype == object and any(
            isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in raw.ravel()
        ):
            raw = np.asarray(raw.tolist(), dtype=np.float64)
        if raw.dtype.kind not in "iuf":
            raise TypeError(f"entries of type {raw.dtype}")
        return np.array(raw, dtype=np.float64)
    except OverflowError:
        raise ScenarioError(source, field, "has an integer too large to be a float") from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(source, field, f"not a numeric array ({exc})") from None


def vector(
    value: Any,
    source: str,
    field: str,
    n: int | None = None,
    *,
    sign: str | None = None,
    broadcast: bool = False,
) -> np.ndarray:
    """A read-only finite float vector; ``sign`` is ``"positive"``, ``"nonnegative"`` or None.

    Args:
        value: a number (with ``broadcast`` and ``n``: one for every link) or a 1-D array.
        source, field: named by the error.
        n: the required length (the number of links), or None for any.
        sign: the entries' sign requirement.
        broadcast: whether a single number stands for every entry.

    Raises:
        ScenarioError: naming the field and the reason.
    """
    arr = _numeric_array(value, source, field)
    if arr.ndim == 0 and broadcast and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim == 0 and broadcast and n is None:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ScenarioError(source, field, f"must be a 1-D array, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ScenarioError(source, field, f"has {arr.shape[0]} entries but the arm has {n} links")
    if arr.shape[0] == 0:
        raise ScenarioError(source, field, "must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(source, field, f"every entry must be finite, got {arr.tolist()}")
    if sign == "positive" and np.any(arr <= 0):
        raise ScenarioError(source, field, f"every entry must be > 0, got {arr.tolist()}")
    if sign == "nonnegative" and np.any(arr < 0):
        raise ScenarioError(source, field, f"every entry must be >= 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def points(q: Any, n: int, owner: str) -> np.ndarray:
    """``q`` as a float array of shape ``(..., n)``.

    Raises:
        ValueError: another shape, naming ``owner``.
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != n:
        raise ValueError(f"{owner}: q must have shape (..., {n}), got {arr.shape}")
    return arr


def arrays_equal(a: Any, b: Any) -> bool:
    """Equality of two field values, arrays compared by shape and entries."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and np.array_equal(a, b)
        )
    return a == b
