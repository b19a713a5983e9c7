"""The ``ej-gym`` console script: :func:`ej_gym.cli.main`, with Ctrl-C handled from the first
instant.

Importing :mod:`ej_gym.cli` imports the library (numba, scipy, cvxpy, Gymnasium), which takes a
second or more; an interrupt then would end the process with a ``KeyboardInterrupt``
traceback. This module is outside the ``ej_gym`` package so that nothing is imported before
:func:`main` is running: an interrupt at any time prints ``ej-gym: interrupted`` and exits with
status 130, as one during a command does.
"""

from __future__ import annotations

import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``ej-gym`` (:func:`ej_gym.cli.main`); 130 on an interrupt at any time, the import of
    the library included."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        from ej_gym.cli import main as cli_main

        return cli_main(args)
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
