"""The ``ej-gym`` command line.

Subcommands, one module each:

- ``ej-gym demo`` (:mod:`ej_gym.cli.demo`): simulates the default arm tracking a rest-to-rest
  reference in the exact mode, the RK4 plant mode and a tight reference integrator, and certifies
  a scenario's witness demonstration.
- ``ej-gym synthesize`` (:mod:`ej_gym.cli.synthesize`): the main job, covering a scenario's Init
  with certified balls and writing the controller, a report, a summary and figures.
- ``ej-gym verify CONTROLLER`` (:mod:`ej_gym.cli.verify`): simulates covered initial states of a
  saved controller in plant mode and prints how many succeeded (exit code 0 iff all did).
- ``ej-gym teach`` (:mod:`ej_gym.cli.teach`): a pygame window to demonstrate by hand, certifying
  each demonstration as it is made (:mod:`ej_gym.teach`).
- Commands of installed packages, registered through the ``ej_gym.commands`` entry-point group
  (:data:`COMMAND_GROUP`): ``ej-gym compare`` (compares demonstrators: metrics, synthesis runs,
  tables, plots and an OMPL benchmark database) and ``ej-gym train`` (trains an SB3 agent with a
  certified evaluation) come this way from this project's own pyproject.

Every ``--demonstrator`` name is resolved by :mod:`ej_gym.demonstrators.registry`; the commands
and demonstrators of other packages are found by entry point and imported only when used.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import logging
import sys
import time
from collections.abc import Sequence
from typing import Any

from ej_gym.cli import demo, synthesize, teach, verify
from ej_gym.cli.common import (
    Parser,
    UsageError,
    add_output_options,
    check_every_option,
    configure_output,
    make_demonstrator,
    parse_command_line,
    process_age,
    showing_warnings,
)
from ej_gym.demonstrators.waypoints import witness_waypoints

__all__ = [
    "COMMAND_GROUP",
    "DEMONSTRATORS",
    "build_parser",
    "main",
    "make_demonstrator",
    "witness_waypoints",
]

COMMAND_GROUP = "ej_gym.commands"
"""The entry-point group of further subcommands: each entry names a callable
``add_parser(subparsers) -> argparse.ArgumentParser`` that adds one subparser whose ``func``
default runs the command (``args -> exit code``)."""

_BUILT_IN = (demo, synthesize, verify, teach)


def __getattr__(name: str) -> Any:
    if name == "DEMONSTRATORS":  # read from the registry when asked for (ej_gym.cli.common)
        from ej_gym.cli import common

        return common.DEMONSTRATORS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _plugin_commands() -> list[importlib.metadata.EntryPoint]:
    names = {"demo", "synthesize", "verify", "teach"}
    found = [
        ep for ep in importlib.metadata.entry_points(group=COMMAND_GROUP) if ep.name not in names
    ]
    unique = {ep.name: ep for ep in found}
    return sorted(unique.values(), key=lambda ep: ep.name)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default in its help, except where there is nothing to show (flags)
    or the help says it already (``(default: ...)`` in its text; an option whose default is None
    says in words what happens without it)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default is None or action.nargs == 0 or "default" in text:
            return action.help
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The ``ej-gym`` argument parser: the built-in commands, then those of the
    :data:`COMMAND_GROUP` entry points (in name order; one that does not import is left out).
    Every subcommand's help shows the defaults, and every one takes the output options
    ``-q/--quiet``, ``-v/--verbose`` and ``--json`` (:func:`ej_gym.cli.common.add_output_options`).
    Every option reports a bad value without stopping the parse
    (:func:`ej_gym.cli.common.check_every_option`), so all mistakes are reported at once.
    """
    from ej_gym import __version__

    parser = Parser(prog="ej-gym", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"ej-gym {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    plain_add = sub.add_parser

    def add_parser(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        command = plain_add(name, **kwargs)
        if command.prefix_chars == "-":  # a command that forwards its arguments adds its own
            add_output_options(command)
        return command

    sub.add_parser = add_parser  # type: ignore[method-assign,assignment]
    for module in _BUILT_IN:
        module.add_parser(sub)
    for ep in _plugin_commands():
        try:
            add = ep.load()
        except ImportError:
            continue  # its package's optional dependencies are missing: no such command
        add(sub)
    check_every_option(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ej-gym`` with ``argv`` (default ``sys.argv[1:]``); the exit code.

    Exit statuses: 0 success (for ``synthesize``: the target was reached; ``verify``: every ball
    recertifies and every sample succeeds); 1 the command ran but its check failed; 2 a usage
    error (bad option, missing or unreadable file, bad scenario, missing optional dependency):
    every mistake printed as one line naming it, all at once, with the closest name of a
    mistyped one (``--debug`` shows the traceback); 3 ``synthesize`` stopped without reaching
    its target; 4 ``synthesize``'s target is out of reach (more of Init collides than it
    leaves); 130 interrupted (Ctrl-C, at any time). With ``--json`` stdout holds one JSON
    object, the run's summary (``docs/cli.md``).
    """
    # the command's time counts from the process's start when ej-gym is the process
    started = time.perf_counter() - (process_age() if argv is None else 0.0)
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _main(argv, started)
    except KeyboardInterrupt:
        if "--debug" in argv[:1]:
            raise
        _error_line("ej-gym: interrupted")
        return 130


def _main(argv: list[str], started: float) -> int:
    parser = build_parser()
    try:
        args = parse_command_line(parser, argv)
    except UsageError as exc:
        prog = "ej-gym"
        command = _command_of(parser, argv)
        if command:
            prog += f" {command}"
        for line in exc.problems:
            _error_line(f"{prog}: error: {line}")
        _error_line(f"({prog} --help lists the options)")
        return 2
    args.started = started
    configure_output(args)
    hidden = ("func", "given", "parser", "checks", "started")
    options = {k: v for k, v in vars(args).items() if k not in hidden}
    logging.getLogger(__name__).debug("ej-gym %s: options %s", args.command, options)
    prefix = f"ej-gym {args.command}"
    try:
        _command_starts()
        with showing_warnings(prefix):
            return int(args.func(args))
    except KeyboardInterrupt:
        if args.debug:
            raise
        _error_line("ej-gym: interrupted")
        return 130
    except UsageError as exc:
        if args.debug:
            raise
        for line in exc.problems:
            _error_line(f"{prefix}: error: {line}")
        return 2
    except (ValueError, ImportError, OSError, UnicodeDecodeError) as exc:
        # bad input, a missing or unreadable file, or an optional dependency missing
        if args.debug:
            raise
        _error_line(f"{prefix}: error: {_one_line(exc)}")
        return 2


def _command_starts() -> None:
    """Put Python's SIGINT handler back where the console script's start-up handler
    (``ej_gym_main``: exit at once) still holds: from here on an interrupt is the command's to
    handle (synthesize keeps what it did)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    if getattr(signal.getsignal(signal.SIGINT), "_ej_gym_startup", False):
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _command_of(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """The command named in ``argv`` (the first known command name), or None."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return next((a for a in argv if a in action.choices), None)
    return None


def _error_line(text: str) -> None:
    """Print a line on stderr (nothing when stderr is closed)."""
    if sys.stderr is None:
        return
    try:
        print(text, file=sys.stderr)
    except (OSError, ValueError):
        pass


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, FileNotFoundError) and exc.filename:
        return f"no such file: {exc.filename}"
    if isinstance(exc, IsADirectoryError) and exc.filename:
        return f"{exc.filename} is a folder, not a file"
    if isinstance(exc, PermissionError) and exc.filename:
        return f"permission denied: {exc.filename}"
    return text
