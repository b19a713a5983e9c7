"""Numba's compilation as a user meets it: one line on screen when kernels really compile.

Every compiled kernel of ej-gym is cached on disk by numba (``cache=True``): in the package's
``__pycache__`` folders, or under ``NUMBA_CACHE_DIR`` when that is set (every process of a run,
worker processes included, inherits the same environment and so the same cache). A kernel
compiles once per machine, Python and numba version, and again only when its source changes;
later processes load it from the cache.

:func:`announce_compiles` prints :data:`COMPILE_NOTICE` once per run when a kernel really
compiles (numba's ``numba:compile`` event, which fires only on a cache miss, never on a cache
load), in this process or in a worker that :func:`worker_announcer` set up. The processes of one
run share a token file, so the line appears once, whichever process compiles first.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
import threading
from typing import Any

from numba.core import event

__all__ = [
    "COMPILE_NOTICE",
    "Announcer",
    "announce_compiles",
    "compile_count",
    "current_announcer",
    "worker_announcer",
]

COMPILE_NOTICE = "compiling kernels, first run only"
"""The line shown when a kernel compiles (a cache miss)."""

_STREAMS = ("stdout", "stderr")


class Announcer:
    """Prints :data:`COMPILE_NOTICE` to ``stream`` at the first compile, once per ``token``.

    Args:
        stream: ``"stdout"``, ``"stderr"`` or None (count compiles, print nothing).
        token: a file path shared by the processes of one run: the process that creates it
            first prints the line (``O_CREAT | O_EXCL``); None: a fresh token of this process.

    Raises:
        ValueError: ``stream`` is not one of those.
    """

    def __init__(self, stream: str | None, token: str | None = None) -> None:
        if stream is not None and stream not in _STREAMS:
            raise ValueError(f"stream: must be one of {_STREAMS} or None, got {stream!r}")
        self.stream = stream
        if token is None:
            folder = tempfile.mkdtemp(prefix="ej_gym-compile-")
            atexit.register(shutil.rmtree, folder, True)
            token = os.path.join(folder, "announced")
        self.token = token
        self.compiles = 0
        self._depth = 0
        self._lock = threading.Lock()

    def claim(self) -> bool:
        """Take the run's token: True for the first caller of all the run's processes."""
        try:
            fd = os.open(self.token, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        except OSError:  # an unwritable token folder: say it here, at worst once per process
            return self.compiles == 1
        os.close(fd)
        return True

    @property
    def announced(self) -> bool:
        """Whether some process of the run has shown the line (its token exists)."""
        return os.path.exists(self.token)

    def _start(self) -> None:
        with self._lock:
            self._depth += 1
            if self._depth > 1:
                return  # a kernel compiled on behalf of another one
            self.compiles += 1
            if self.stream is None or not self.claim():
                return
        out = sys.stdout if self.stream == "stdout" else sys.stderr
        try:
            print(f"  {COMPILE_NOTICE}", file=out, flush=True)
        except (OSError, ValueError):  # a closed stream: the notice is not worth an error
            pass

    def _end(self) -> None:
        with self._lock:
            self._depth -= 1


class _Listener(event.Listener):
    def __init__(self, announcer: Announcer) -> None:
        self.announcer = announcer

    def on_start(self, event: Any) -> None:
        self.announcer._start()

    def on_end(self, event: Any) -> None:
        self.announcer._end()


_CURRENT: list[Announcer] = []
_LISTENERS: list[_Listener] = []


def _install(announcer: Announcer) -> Announcer:
    for listener in _LISTENERS:
        event.unregister("numba:compile", listener)
    _LISTENERS.clear()
    _CURRENT.clear()
    listener = _Listener(announcer)
    event.register("numba:compile", listener)
    _LISTENERS.append(listener)
    _CURRENT.append(announcer)
    return announcer


def announce_compiles(stream: str | None) -> Announcer:
    """Show :data:`COMPILE_NOTICE` on ``stream`` (``"stdout"``, ``"stderr"``, None: nowhere) at
    the first kernel compile of this process or of the workers a synthesis starts
    (:mod:`ej_gym.synthesis.warmup`); replaces an earlier announcer. Returns it."""
    return _install(Announcer(stream))


def current_announcer() -> Announcer | None:
    """The announcer of this process (None when no one asked for the notice)."""
    return _CURRENT[0] if _CURRENT else None


def worker_announcer(stream: str | None, token: str) -> Announcer:
    """In a worker process: announce its compiles on the parent's ``stream`` under the run's
    ``token`` (so the line appears once per run). Installed once per process and token."""
    current = current_announcer()
    if current is not None and current.token == token and current.stream == stream:
        return current
    return _install(Announcer(stream, token))


def compile_count() -> int:
    """Kernels compiled (cache misses, counting a kernel compiled for another once) in this
    process since its announcer was installed (0 without one)."""
    current = current_announcer()
    return 0 if current is None else current.compiles
