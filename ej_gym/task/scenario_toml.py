"""The TOML form of a scenario: reading a file's text into a table (:func:`read_toml_file`,
:func:`parse_toml`), every problem of the file itself named, and writing a table with
``tomli_w``, the writer paired with the standard library's reader (:func:`toml_dumps`)."""

from __future__ import annotations

import numbers
import os
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ej_gym.task.scenario_errors import ScenarioError

__all__ = ["MAX_TOML_NESTING", "parse_toml", "read_toml_file", "toml_dumps"]

MAX_TOML_NESTING = 100
"""Arrays and inline tables nested deeper than this are reported by name when the TOML reader
runs out of recursion depth."""


def _plain(value: Any, path: str) -> Any:
    """``value`` with numpy arrays and scalars as Python values and ``None`` entries of tables
    left out."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{path}.{k}") for k, v in value.items() if v is not None}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), path)
    if isinstance(value, list | tuple):
        return [_plain(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML (at {path or 'top'})")


def toml_dumps(data: Mapping[str, Any]) -> str:
    """TOML text for nested mappings of numbers, strings, booleans and arrays (``tomli_w``).

    ``None`` values are left out (TOML has no null); numpy arrays and scalars are written as
    their Python values. Floats are written in their shortest round-trip form, so
    :mod:`tomllib` reads back the same floats (signed zeros, infinities and NaN included) and
    strings (escaped on one line, control characters and carriage returns kept).

    Raises:
        TypeError: a value of another type, naming where it is.
    """
    plain = _plain(data, "")
    try:
        return tomli_w.dumps(plain)
    except TypeError as exc:  # pragma: no cover - _plain leaves only TOML types
        raise TypeError(f"cannot write as TOML: {exc}") from None


def _deep_statement(text: str, limit: int) -> tuple[str | None, int]:
    """The dotted key (``"[table].key"``) and line of the first statement whose value nests
    arrays or inline tables more than ``limit`` deep, or ``(None, 0)``: a scan of the text that
    skips strings and comments (it does not validate; the reader does)."""
    table = ""
    key: str | None = None
    depth = 0
    line = 1
    start = 0
    i = 0
    n = len(text)
    in_value = False
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            if depth == 0:
                in_value = False
            start = i + 1
        elif c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end
            continue
        elif c in "\"'":
            triple = text.startswith(c * 3, i)
            delim = c * 3 if triple else c
            j = i + len(delim)
            while j < n and not text.startswith(delim, j):
                if c == '"' and text[j] == "\\":
                    j += 1
                if text[j] == "\n":
                    line += 1
                j += 1
            i = j + len(delim)
            continue
        elif not in_value and depth == 0 and c == "[":
            end = text.find("\n", i)
            header = text[i : (n if end < 0 else end)].split("#")[0].strip()
            table = header.strip("[]").strip()
            i = n if end < 0 else end
            continue
        elif not in_value and c == "=":
            key = text[start:i].strip()
            in_value = True
        elif in_value and c in "[{":
            depth += 1
            if depth > limit:
                return (f"{table}.{key}" if table else key), line
        elif in_value and c in "]}":
            depth = max(0, depth - 1)
        i += 1
    return None, 0


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The table of a scenario's TOML text.

    A leading UTF-8 byte-order mark is ignored (editors on some systems write one).

    Raises:
        ScenarioError: ``"<source>: malformed TOML: <the reader's message>"``, or, for arrays
            or inline tables nested too deeply to read, the key and line that nest them.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, None, f"malformed TOML: {exc}") from None
    except RecursionError:
        key, line = _deep_statement(text, MAX_TOML_NESTING)
        where = f" (line {line})" if key else ""
        raise ScenarioError(
            source,
            key,
            f"arrays or inline tables nested more than {MAX_TOML_NESTING} deep{where}: too deep "
            "to read",
        ) from None


def read_toml_file(path: str | os.PathLike[str], what: str = "load_scenario") -> str:
    """The UTF-8 text of a scenario file, opened only once it is known to be a regular file.

    Raises:
        FileNotFoundError: no such file.
        IsADirectoryError: a folder.
        ScenarioError: not a regular file (a FIFO, a device, a socket: never opened, so never
            waited on), or not UTF-8 text.
    """
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"{what}: no such scenario file: {p}") from None
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(f"{what}: {p} is a folder, not a scenario file")
    if not stat.S_ISREG(mode):
        kinds = {stat.S_ISFIFO: "a FIFO", stat.S_ISSOCK: "a socket", stat.S_ISCHR: "a device"}
        kind = next((name for test, name in kinds.items() if test(mode)), "special")
        raise ScenarioError(
            str(p), None, f"is {kind}, not a regular file: a scenario is a TOML file"
        )
    data = p.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            str(p), None, f"not a text (UTF-8 TOML) file: byte {exc.start} is not UTF-8"
        ) from None
