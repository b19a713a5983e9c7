"""The compile notice: one line per run, on the stream the command's output options pick
(stdout, stderr under ``--json``, nowhere under ``--quiet``), whichever process compiles first."""

from __future__ import annotations

import argparse

import numba
import pytest

from ej_gym.cli.common import configure_output
from ej_gym.model import compile_cache
from ej_gym.model.compile_cache import COMPILE_NOTICE, Announcer, worker_announcer


@pytest.fixture(autouse=True)
def _restore_announcer():
    """Each test installs announcers of its own; the process's is put back after it."""
    before = compile_cache.current_announcer()
    yield
    if before is not None:
        compile_cache._install(before)


@pytest.mark.parametrize(
    ("options", "stream"),
    [({}, "stdout"), ({"json": True}, "stderr"), ({"quiet": True}, None),
     ({"quiet": True, "json": True}, None)],
)  # fmt: skip
def test_the_output_options_route_the_notice(options, stream):
    configure_output(argparse.Namespace(**options))
    assert compile_cache.current_announcer().stream == stream


def test_one_line_per_run_at_a_real_compile(capsys, tmp_path):
    token = str(tmp_path / "announced")
    compile_cache._install(Announcer("stderr", token))

    @numba.njit(cache=False)
    def fresh(x):
        return x + 1

    assert fresh(1) == 2 and fresh(2.5) == 3.5  # two compiles
    out, err = capsys.readouterr()
    assert out == "" and err.count(COMPILE_NOTICE) == 1
    assert compile_cache.compile_count() == 2
    # a worker of the same run (the same token) stays silent
    worker_announcer("stderr", token)

    @numba.njit(cache=False)
    def other(x):
        return 2 * x

    assert other(3) == 6
    assert COMPILE_NOTICE not in capsys.readouterr().err
    with pytest.raises(ValueError, match="stream: must be one of"):
        Announcer("stdin")
