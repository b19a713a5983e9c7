"""The ``ej-gym`` console script: :func:`ej_gym.cli.main`, with Ctrl-C handled from the first
instant.

Importing :mod:`ej_gym.cli` imports the library (numba, scipy, cvxpy, Gymnasium), which takes a
second or more; an interrupt then would end the process with a ``KeyboardInterrupt``
traceback. This module is outside the ``ej_gym`` package so that nothing is imported before
:func:`main` is running: an interrupt at any time prints ``ej-gym: interrupted`` and exits with
status 130, as one during a command does.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

__all__ = ["main"]


def _interrupted_at_start(signum: int, frame: Any) -> None:
    """SIGINT before the command runs: nothing is done yet, so exit at once (130), whatever the
    library being imported would make of a ``KeyboardInterrupt``."""
    try:
        os.write(2, b"ej-gym: interrupted\n")
    except OSError:
        pass
    os._exit(130)


_interrupted_at_start._ej_gym_startup = True  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    """Run ``ej-gym`` (:func:`ej_gym.cli.main`); 130 on an interrupt at any time, the import of
    the library included.

    Until the command starts, SIGINT ends the process at once with status 130 (a handler
    installed here: a library that catches every exception while it imports cannot swallow
    it); :func:`ej_gym.cli.main` puts Python's own handler back when the command starts.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGINT)
        if previous is signal.default_int_handler:  # not ignored by the caller
            signal.signal(signal.SIGINT, _interrupted_at_start)
    try:
        from ej_gym.cli import main as cli_main

        return cli_main(argv)
    except KeyboardInterrupt:
        if args[:1] == ["--debug"]:
            raise
        if sys.stderr is not None:
            try:
                print("ej-gym: interrupted", file=sys.stderr)
            except (OSError, ValueError):
                pass
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
