"""What several ``ej-gym`` commands share: the demonstrator names and factory, the linear design
by name, a pickling check, the option types, and the output options every subcommand takes.

Output options (:func:`add_output_options`, configured by :func:`configure_output`):

- ``-q/--quiet``: warnings and errors only; ``-v/--verbose``: debug messages too (of ``ej_gym``
  and ``planners``, the library loggers included). The report lines go through :mod:`logging`
  (logger ``ej_gym.cli``, :func:`say`) to stdout, the library's progress messages through their
  modules' loggers (``logging.getLogger(__name__)``).
- ``--json``: the run's summary as one JSON object on stdout (:func:`emit_json`, schema in
  ``docs/cli.md``: every object has ``format_version`` (:data:`JSON_FORMAT_VERSION`),
  ``command`` and ``exit_status``); the report lines then go to stderr.
- A progress bar is drawn only when stderr is a terminal, unless ``--no-progress``, ``--quiet``
  or ``--json`` is given (:func:`progress_enabled`), the same rule for every subcommand.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import pickle
import sys
from pathlib import Path
from typing import Any

from ej_gym.demonstrators import registry as demonstrators

__all__ = [
    "DEMONSTRATORS",  # noqa: F822 (module __getattr__: read from the registry when asked for)
    "JSON_FORMAT_VERSION",
    "add_output_options",
    "check_output_dir",
    "configure_output",
    "design_by_name",
    "emit_json",
    "fraction",
    "json_document",
    "make_demonstrator",
    "nonnegative_float",
    "nonnegative_int",
    "picklable",
    "positive_float",
    "positive_int",
    "progress_enabled",
    "say",
    "share",
    "unit_interval",
]


def __getattr__(name: str) -> Any:
    # DEMONSTRATORS: the ``--demonstrator`` forms (:func:`ej_gym.demonstrators.registry.usages`:
    # ``RRT``, ``kinodynamic``, ``sb3[:PATH]``, ``teach:FILE``, ...), read from the registry when
    # asked for, so that importing the CLI loads no package's registration module
    if name == "DEMONSTRATORS":
        return demonstrators.usages()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


DEFAULT_DEMONSTRATOR = "RRT"
"""The demonstrator used when none is named and it can be loaded (else ``witness``)."""


def design_by_name(name: str, n: int, alpha: float) -> Any:
    """The :class:`ej_gym.model.linear.LinearDesign` ``"lqr"``, ``"sdp"`` or ``"place"`` for ``n``
    links with decay rate ``alpha`` (1/s; ``place`` caps it at 1.9).

    Raises:
        ValueError: an unknown name.
    """
    from ej_gym.model.linear import LinearDesign

    if name == "lqr":
        return LinearDesign.lqr(n, alpha=alpha)
    if name == "sdp":
        return LinearDesign.sdp(n, alpha=alpha)
    if name == "place":
        return LinearDesign.place(n, [-2.0, -2.5, -3.0, -3.5], alpha=min(alpha, 1.9))
    raise ValueError(f"unknown design {name!r}")


def make_demonstrator(
    spec: str | None,
    scenario: Any,
    plan_time: float | None = None,
    certify: bool | None = None,
) -> tuple[Any, str]:
    """``(demonstrator, description)`` for a ``--demonstrator`` value, resolved through
    :mod:`ej_gym.demonstrators.registry` (None: ``RRT`` when its entry point imports, else
    ``witness``).

    Args:
        spec: a registered name as typed (``rrt``, ``sb3:PATH``, ``teach:FILE``), or None.
        scenario: the task.
        plan_time: the planning time limit, s, for demonstrators that take one (None: theirs).
        certify: for demonstrators whose entry has a ``certify_option`` (whether they certify
            a demonstration before returning it), its value (None: theirs). ``ej-gym synthesize``
            passes False: synthesis certifies every demonstration in full itself.

    Raises:
        ValueError: an unknown name, a demonstrator whose optional dependencies are missing, a bad
            file.
    """
    if spec is None:
        try:
            demonstrators.entry(DEFAULT_DEMONSTRATOR).load()
        except ImportError as exc:
            say(
                f"  planners/OMPL not importable ({type(exc).__name__}: {exc}); using the witness "
                "path demonstrator (no OMPL needed)"
            )
            spec = "witness"
        else:
            spec = DEFAULT_DEMONSTRATOR
    kwargs = {}
    if plan_time is not None and demonstrators.entry(spec).time_limit:
        kwargs["time_limit"] = plan_time
    if certify is not None and demonstrators.entry(spec).certify_option:
        kwargs["certify"] = bool(certify)
    demonstrator = demonstrators.make(spec, scenario, **kwargs)
    return demonstrator, demonstrators.describe(spec, demonstrator)


def picklable(obj: Any) -> bool:
    """Whether ``obj`` pickles (and so can run in a process pool)."""
    try:
        pickle.dumps(obj)
    except Exception:
        return False
    return True


# -- option types: argparse names the option and exits with status 2 ------------------------------


def _number(text: str, kind: type) -> Any:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a{'n integer' if kind is int else ' number'}: "
                                         f"{text!r}") from None  # fmt: skip
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _at_least(text: str, kind: type, low: float, strict: bool) -> Any:
    """``text`` as ``kind`` (finite), ``> low`` (``strict``) or ``>= low``."""
    value = _number(text, kind)
    if value < low or (strict and value == low):
        raise argparse.ArgumentTypeError(f"must be {'>' if strict else '>='} {low:g}, got {text}")
    return value


def positive_int(text: str) -> int:
    """An option's integer, > 0."""
    return _at_least(text, int, 0, True)


def nonnegative_int(text: str) -> int:
    """An option's integer, >= 0."""
    return _at_least(text, int, 0, False)


def positive_float(text: str) -> float:
    """An option's finite number, > 0."""
    return _at_least(text, float, 0.0, True)


def nonnegative_float(text: str) -> float:
    """An option's finite number, >= 0."""
    return _at_least(text, float, 0.0, False)


def fraction(text: str) -> float:
    """An option's number in (0, 1]."""
    value = _number(text, float)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def unit_interval(text: str) -> float:
    """An option's number in [0, 1]."""
    value = _number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def share(text: str) -> float:
    """An option's number in [0, 1)."""
    value = _number(text, float)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def check_output_dir(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """``path`` as an output folder: it may not exist yet, but must not be a file, and it (or
    its nearest existing parent) must be writable.

    Raises:
        ValueError: naming the option and the reason.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option}: {out} is a file, not a folder")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{option}: {probe} is not writable")
    return out


# -- output: logging levels, --json, progress bars -----------------------------------------------

JSON_FORMAT_VERSION = 1
"""The version of the ``--json`` summaries' schema (``docs/cli.md``); raised when a key changes
meaning or goes away (new keys do not raise it)."""

_LOGGERS = ("ej_gym", "planners")
_CLI_LOG = logging.getLogger("ej_gym.cli")


class _StdHandler(logging.StreamHandler):
    """Writes to the current ``sys.stdout`` or ``sys.stderr`` (looked up at each record, so a
    replaced stream, such as pytest's capture, is honoured)."""

    def __init__(self, to_stderr: bool) -> None:
        super().__init__()
        self.to_stderr = to_stderr

    @property
    def stream(self) -> Any:
        return sys.stderr if self.to_stderr else sys.stdout

    @stream.setter
    def stream(self, value: Any) -> None:
        pass  # always the current standard stream


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """Add ``-q/--quiet``, ``-v/--verbose`` and ``--json`` (see the module docstring)."""
    group = parser.add_argument_group("output")
    level = group.add_mutually_exclusive_group()
    level.add_argument(
        "-q", "--quiet", action="store_true", help="warnings and errors only, no progress bar"
    )
    level.add_argument(
        "-v", "--verbose", action="store_true", help="debug messages too (the library's included)"
    )
    group.add_argument(
        "--json",
        action="store_true",
        help="print the run's summary as one JSON object on stdout (schema: docs/cli.md); the "
        "report lines go to stderr",
    )


def configure_output(args: argparse.Namespace) -> None:
    """Route the ``ej_gym`` and ``planners`` loggers for ``args``' output options: INFO by
    default, WARNING with ``--quiet``, DEBUG with ``--verbose``; to stdout, or to stderr with
    ``--json``. Replaces the handler an earlier call installed (calling it twice is harmless)."""
    level = logging.INFO
    if getattr(args, "quiet", False):
        level = logging.WARNING
    elif getattr(args, "verbose", False):
        level = logging.DEBUG
    handler = _StdHandler(to_stderr=bool(getattr(args, "json", False)))
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler._ej_gym_cli = True  # type: ignore[attr-defined]
    for name in _LOGGERS:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if getattr(h, "_ej_gym_cli", False)]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)


def say(message: str, *args: Any) -> None:
    """A report line of a command (logger ``ej_gym.cli``, level INFO: hidden by ``--quiet``)."""
    _CLI_LOG.info(message, *args)


def progress_enabled(args: argparse.Namespace) -> bool:
    """Whether to draw a progress bar: stderr is a terminal and none of ``--no-progress``,
    ``--quiet``, ``--json`` was given."""
    if any(getattr(args, name, False) for name in ("no_progress", "quiet", "json")):
        return False
    return bool(sys.stderr.isatty())


def json_document(command: str, exit_status: int, summary: dict[str, Any]) -> str:
    """The ``--json`` text of a run: ``{"format_version", "command", "exit_status", **summary}``
    (numpy values as plain numbers and lists, non-finite floats as null, paths as strings)."""
    data = {"format_version": JSON_FORMAT_VERSION, "command": command,
            "exit_status": int(exit_status), **summary}  # fmt: skip
    return json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n"


def emit_json(command: str, exit_status: int, summary: dict[str, Any]) -> None:
    """Print :func:`json_document` on stdout."""
    sys.stdout.write(json_document(command, exit_status, summary))
    sys.stdout.flush()


def _jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and arrays, tuples, paths and non-finite floats made JSON."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _jsonable(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)
