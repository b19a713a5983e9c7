"""What several ``ej-gym`` commands share: the demonstrator names and factory, the linear design
by name, a pickling check, the option types, the parsing that reports every mistake at once, and
the output options every subcommand takes.

Parsing (:func:`parse_command_line`, the options made by :func:`check_every_option`): a bad value
does not stop the parse, an unknown option or name gets the closest one (:func:`suggestion`), and
every mistake is raised at once as a :class:`UsageError` (one line each, naming the option).

Output options (:func:`add_output_options`, configured by :func:`configure_output`):

- ``-q/--quiet``: warnings and errors only; ``-v/--verbose``: debug messages too (the library
  loggers included). The report lines go through :mod:`logging` (logger ``ej_gym.cli``,
  :func:`say`) to stdout, the library's messages through their modules' loggers.
- ``--json``: the run's summary as one JSON object on stdout (:func:`emit_json`, schema in
  ``docs/cli.md``: every object has ``format_version`` (:data:`JSON_FORMAT_VERSION`),
  ``command`` and ``exit_status``); the report lines then go to stderr.
- A progress bar is drawn only when stderr is a terminal, unless ``--no-progress``, ``--quiet``
  or ``--json`` is given (:func:`progress_enabled`), the same rule for every subcommand.
- Warnings (a scenario's :class:`~ej_gym.task.scenario.ScenarioWarning`) are one line each on
  stderr, each message once (:class:`showing_warnings`); a closed stdout or stderr is no error.
"""

from __future__ import annotations

import argparse
import difflib
import json
import logging
import math
import os
import pickle
import re
import sys
import time
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ej_gym.demonstrators import registry as demonstrators

__all__ = [
    "DEMONSTRATORS",  # noqa: F822 (module __getattr__: read from the registry when asked for)
    "JSON_FORMAT_VERSION",
    "Parser",
    "UsageError",
    "add_output_options",
    "check_every_option",
    "check_output_dir",
    "command_parsers",
    "command_time",
    "configure_output",
    "design_by_name",
    "emit_json",
    "finite_number",
    "fraction",
    "given_options",
    "json_document",
    "load_scenario_once",
    "make_demonstrator",
    "nonnegative_float",
    "nonnegative_int",
    "parse_command_line",
    "picklable",
    "positive_float",
    "positive_int",
    "process_age",
    "progress_enabled",
    "say",
    "share",
    "showing_warnings",
    "suggestion",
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


def finite_number(text: str, kind: type) -> Any:
    """An option's text as ``kind`` (``int`` or ``float``, finite).

    Raises:
        argparse.ArgumentTypeError: not such a number (argparse names the option).
    """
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
    value = finite_number(text, kind)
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
    value = finite_number(text, float)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def unit_interval(text: str) -> float:
    """An option's number in [0, 1]."""
    value = finite_number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def share(text: str) -> float:
    """An option's number in [0, 1)."""
    value = finite_number(text, float)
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


# -- the command line: every mistake at once, with the closest name ------------------------------


class UsageError(ValueError):
    """What is wrong with a command's input: one line per mistake, all of them at once.

    Args:
        problems: the mistakes, each a line naming the option (``--scenario: ...``).
    """

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = [" ".join(str(p).split()) for p in problems]
        super().__init__("; ".join(self.problems))


class _ParseFailure(Exception):
    """argparse gave up on the command line (:meth:`Parser.error`)."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are raised (:func:`parse_command_line` collects them)
    instead of printed with an exit, so that every mistake is reported at once."""

    def error(self, message: str) -> Any:
        """Raise the message (for :func:`parse_command_line` to report)."""
        raise _ParseFailure(message)


def suggestion(word: str, candidates: Iterable[str]) -> str:
    """``" (did you mean X?)"`` with the candidate closest to ``word`` (case-insensitive), or
    ``""`` when none is close."""
    pool = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(str(word).lower(), list(pool), n=1, cutoff=0.6)
    return f" (did you mean {pool[close[0]]}?)" if close else ""


class _Invalid:
    """A value that failed its option's check, kept in the namespace until it is reported."""

    def __init__(self, option: str, message: str) -> None:
        self.option, self.message = option, message

    def __repr__(self) -> str:
        return f"<invalid {self.option}: {self.message}>"


class _Checked:
    """An option's type (and choices) that returns an :class:`_Invalid` instead of raising, so
    argparse goes on parsing the other options."""

    def __init__(self, option: str, kind: Any, choices: Sequence[Any] | None) -> None:
        self.option, self.kind, self.choices = option, kind, choices
        self.__name__ = getattr(kind, "__name__", "value")

    def __call__(self, text: str) -> Any:
        try:
            value = text if self.kind is None else self.kind(text)
        except argparse.ArgumentTypeError as exc:
            return _Invalid(self.option, str(exc))
        except (TypeError, ValueError):
            return _Invalid(self.option, f"invalid {self.__name__} value: {text!r}")
        if self.choices is not None and value not in self.choices:
            names = [str(c) for c in self.choices]
            return _Invalid(
                self.option,
                f"invalid choice {text!r}{suggestion(text, names)}; choose from {', '.join(names)}",
            )
        return value


def command_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """``parser`` and every subparser below it (each command's parser once)."""
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                found += command_parsers(sub)
    return found


def check_every_option(parser: argparse.ArgumentParser) -> None:
    """Make every option of ``parser`` and its subparsers report a bad value instead of stopping
    the parse (:func:`parse_command_line` then reports every mistake at once). The choices move
    into the check; the help still shows them."""
    for each in command_parsers(parser):
        for action in each._actions:
            if isinstance(action, argparse._SubParsersAction) or action.nargs == 0:
                continue
            if isinstance(action.type, _Checked) or (action.type is None and not action.choices):
                continue
            option = action.option_strings[-1] if action.option_strings else action.dest
            choices = list(action.choices) if action.choices else None
            if choices and action.metavar is None:
                action.metavar = "{" + ",".join(str(c) for c in choices) + "}"
            action.type = _Checked(option, action.type, choices)
            action.choices = None


def _command_parser(parser: argparse.ArgumentParser, name: str | None) -> Any:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    return None


def given_options(parser: argparse.ArgumentParser, tokens: Sequence[str]) -> frozenset[str]:
    """The destinations of the options ``tokens`` (a command's arguments) give explicitly
    (unique prefixes resolved as argparse resolves them)."""
    given: set[str] = set()
    strings = parser._option_string_actions
    for token in tokens:
        if token == "--":
            break
        if not token.startswith("-") or token == "-":
            continue
        name = token.split("=", 1)[0]
        action = strings.get(name)
        if action is None and name.startswith("--"):
            matches = {a for s, a in strings.items() if s.startswith(name)}
            action = matches.pop() if len(matches) == 1 else None
        if action is not None:
            given.add(action.dest)
    return frozenset(given)


def _unrecognized(extras: Sequence[str], parser: Any) -> list[str]:
    """One problem per unknown option (with the closest option's name); a bare word right after
    one is taken as its value."""
    known = list(parser._option_string_actions) if parser is not None else []
    problems: list[str] = []
    after_option = False
    for token in extras:
        if token.startswith("-") and token != "-":
            name = token.split("=", 1)[0]
            problems.append(f"{name}: no such option{suggestion(name, known)}")
            after_option = "=" not in token
        elif after_option:
            after_option = False
        else:
            problems.append(f"unexpected argument {token!r}")
    return problems


def _with_suggestion(message: str, parser: argparse.ArgumentParser) -> str:
    """argparse's message, with the closest name added to an invalid choice."""
    found = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if found:
        names = re.findall(r"'([^']*)'", found.group(2))
        return message.replace(found.group(0), found.group(0) + suggestion(found.group(1), names))
    return message


def parse_command_line(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.Namespace:
    """Parse ``argv`` with ``parser`` (its options made by :func:`check_every_option`) and
    report every mistake at once: bad values, unknown options (with the closest option) and
    argparse's own errors, and, when there are such mistakes, those the command's own quick
    checks find in the rest (its ``checks`` default: ``checks(args) -> problems``, the bad
    values set to None), in the order of the command line. The namespace also says which
    options were given (``given``: :func:`given_options` of the command's arguments).

    Raises:
        UsageError: the mistakes, one per line, each naming its option.
    """
    argv = list(argv)
    try:
        args, extras = parser.parse_known_args(argv)
    except _ParseFailure as exc:
        raise UsageError([_with_suggestion(str(exc), parser)]) from None
    command = getattr(args, "command", None)
    sub = _command_parser(parser, command)
    tokens = argv[argv.index(command) + 1 :] if command in argv else argv
    args.given = given_options(sub, tokens) if sub is not None else frozenset()
    invalid = {
        dest: value
        for dest, item in vars(args).items()
        for value in (item if isinstance(item, list) else [item])
        if isinstance(value, _Invalid)
    }
    problems = [(v.option, f"{v.option}: {v.message}") for v in invalid.values()]
    problems += [(p.split(":", 1)[0], p) for p in _unrecognized(extras, sub or parser)]
    if problems:
        # the command's own checks of what did parse (a mistyped name among bad values)
        checks = getattr(args, "checks", None)
        if callable(checks):
            for dest in invalid:
                setattr(args, dest, None)
            problems += [(p.split(":", 1)[0], p) for p in checks(args)]

        def position(option: str) -> int:
            hits = [i for i, t in enumerate(tokens) if t.split("=", 1)[0] == option]
            return hits[0] if hits else len(tokens)

        raise UsageError([text for _, text in sorted(problems, key=lambda p: position(p[0]))])
    return args


def command_time(args: argparse.Namespace) -> float:
    """Seconds since the command started: since the process started when ``ej-gym`` is the
    process (start-up and imports included: :func:`process_age`), else since :func:`main`
    was called (``args.started``, a ``time.perf_counter()`` value)."""
    return time.perf_counter() - float(getattr(args, "started", _IMPORTED))


def process_age() -> float:
    """Seconds since this process started (from ``/proc`` on Linux; elsewhere since this module
    was imported)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        age = uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        age = -1.0
    return age if age >= 0.0 else time.perf_counter() - _IMPORTED


_IMPORTED = time.perf_counter()


def load_scenario_once(spec: Any, option: str = "--scenario") -> Any:
    """Load a scenario for a command: its :class:`~ej_gym.task.scenario.ScenarioWarning` are
    shown once each, as one line (:func:`configure_output` installs the display), and an
    unknown preset's error names the closest preset.

    Raises:
        ValueError: naming ``option`` (an unknown preset, a bad file).
        OSError: a missing or unreadable file.
    """
    from ej_gym.task.scenario import SCENARIO_PRESETS, load_scenario

    try:
        return load_scenario(spec)
    except OSError as exc:
        text = " ".join(str(exc).split()).removeprefix("load_scenario: ")
        raise ValueError(f"{option}: {text}") from exc
    except ValueError as exc:
        text = " ".join(str(exc).split())
        if "unknown preset" in text:
            hint = suggestion(str(spec), SCENARIO_PRESETS)
            text = text.replace(f"unknown preset {str(spec)!r}", f"unknown preset {str(spec)!r}"
                                f"{hint}")  # fmt: skip
        raise ValueError(f"{option}: {text.removeprefix('load_scenario: ')}") from None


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

    def emit(self, record: logging.LogRecord) -> None:
        if self.stream is None:  # the stream is closed (``>&-``): the line goes nowhere
            return
        super().emit(record)

    def handleError(self, record: logging.LogRecord) -> None:
        if isinstance(sys.exc_info()[1], OSError | ValueError):
            return  # a closed or broken stream (a pipe whose reader left): nothing to report
        super().handleError(record)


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
    ``--json``; and the line that says kernels are compiling
    (:func:`ej_gym.model.compile_cache.announce_compiles`) to the same stream, nowhere with
    ``--quiet``. Replaces the handler an earlier call installed (calling it twice is harmless)."""
    from ej_gym.model.compile_cache import announce_compiles

    json_out = bool(getattr(args, "json", False))
    announce_compiles(
        None if getattr(args, "quiet", False) else ("stderr" if json_out else "stdout")
    )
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


class showing_warnings:
    """A context in which Python warnings (a scenario's
    :class:`~ej_gym.task.scenario.ScenarioWarning` among them) are shown as one line on stderr,
    ``"<prefix>: warning: <message>"``, each distinct message once, without the source line;
    the previous display is restored at the end.

    Args:
        prefix: the command (``"ej-gym synthesize"``).
    """

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.shown: set[str] = set()
        self._old: Any = None

    def show(self, message: Any, category: Any, filename: str, lineno: int, file: Any = None,
             line: Any = None) -> None:  # fmt: skip
        """``warnings.showwarning``'s replacement."""
        text = " ".join(str(message).split())
        stream = sys.stderr
        if text in self.shown or stream is None:
            return
        self.shown.add(text)
        try:
            stream.write(f"{self.prefix}: warning: {text}\n")
            stream.flush()
        except (OSError, ValueError):
            pass

    def __enter__(self) -> showing_warnings:
        self._old = warnings.showwarning
        warnings.showwarning = self.show
        return self

    def __exit__(self, *exc: object) -> None:
        warnings.showwarning = self._old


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
    """Print :func:`json_document` on stdout (nothing when stdout is closed)."""
    text = json_document(command, exit_status, summary)
    if sys.stdout is None:
        return
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except (OSError, ValueError):
        pass  # a closed or broken stdout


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
