"""A small TOML writer: the subset that :meth:`Scenario.to_dict
<ej_gym.task.scenario.Scenario.to_dict>` produces (nested tables of numbers, strings, booleans and
arrays), read back exactly by :mod:`tomllib`."""

from __future__ import annotations

import json
import math
import numbers
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["toml_dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_basic_string(key)


def _toml_basic_string(s: str) -> str:
    # JSON string escapes (\", \\, \n, \t, \uXXXX, ...) are all valid TOML basic-string escapes.
    return json.dumps(s, ensure_ascii=False)


def _toml_string(s: str) -> str:
    multiline_safe = (
        "\n" in s
        and "'''" not in s
        and not s.endswith("'")
        and all(c in "\n\t" or (" " <= c and c != "\x7f") for c in s)
    )
    if multiline_safe:
        return "'''\n" + s + "'''"
    return _toml_basic_string(s)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "nan"
        return repr(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf")
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, np.ndarray):
        return _toml_value(value.tolist())
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def _is_table_array(value: Any) -> bool:
    return (
        isinstance(value, list | tuple)
        and len(value) > 0
        and all(isinstance(v, Mapping) for v in value)
    )


def toml_dumps(data: Mapping[str, Any]) -> str:
    """TOML text for nested mappings of numbers, strings, booleans and arrays.

    ``None`` values are left out (TOML has no null). Mappings become ``[tables]``, non-empty
    lists of mappings ``[[arrays of tables]]``; everything else is written inline. Floats use
    ``repr`` (shortest round-trip form), so reading back gives the same floats.
    """
    lines: list[str] = []

    def emit(table: Mapping[str, Any], path: tuple[str, ...]) -> None:
        for key, value in table.items():
            if value is None or isinstance(value, Mapping) or _is_table_array(value):
                continue
            lines.append(f"{_toml_key(str(key))} = {_toml_value(value)}")
        for key, value in table.items():
            if isinstance(value, Mapping):
                header = ".".join(_toml_key(str(k)) for k in (*path, key))
                lines.extend(["", f"[{header}]"])
                emit(value, (*path, key))
        for key, value in table.items():
            if _is_table_array(value):
                header = ".".join(_toml_key(str(k)) for k in (*path, key))
                for item in value:
                    lines.extend(["", f"[[{header}]]"])
                    emit(item, (*path, key))

    emit(data, ())
    return "\n".join(lines).lstrip("\n") + "\n"
