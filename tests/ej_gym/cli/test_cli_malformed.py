"""Malformed command lines, table-driven: every case exits with its status, prints every
mistake as one line naming the option (all at once, the closest name of a mistyped one), never
a traceback, and writes nothing. A new class of malformed input is one more row.

Also the cases that need a process of their own: stdout closed, Ctrl-C during the imports."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ej_gym.cli import main

ROOT = Path(__file__).resolve().parents[3]
WITNESS = ("--scenario", "planar-2r", "--demonstrator", "witness", "--executor", "local",
           "--no-progress")  # fmt: skip


def run(capsys, argv) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:  # --help, --version
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A folder holding a finished run (one demonstration)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    code = main(["synthesize", *WITNESS, "--max-demos", "1", "--out", str(out), "-q"])
    assert code == 3
    return out


def _variant(finished: Path, tmp: Path, name: str, edit) -> Path:
    """A copy of the finished run whose report.json is ``edit(report)`` (text or an object)."""
    folder = tmp / name
    shutil.copytree(finished, folder)
    report = json.loads((folder / "report.json").read_text())
    new = edit(report)
    (folder / "report.json").write_text(new if isinstance(new, str) else json.dumps(new))
    return folder


def _no_settings(report):
    del report["settings"]
    return report


# (argv, exit status, pieces every one of which must be in stderr); {run} is a finished run's
# folder, {list}/{nosettings}/{notjson}/{empty} variants of it, {tmp} an empty folder
CASES = [
    # unknown options and names: the closest one suggested
    (
        ("synthesize", "--senario", "paper-5r"),
        2,
        ["--senario: no such option", "did you mean --scenario?"],
    ),
    (("synthesize", "--max-demo", "3", "--senario=x"), 2, ["--senario: no such option"]),
    (("synthesise",), 2, ["invalid choice", "did you mean synthesize?"]),
    (
        ("synthesize", "--executor", "proces"),
        2,
        ["--executor: invalid choice 'proces'", "did you mean process?"],
    ),
    (("synthesize", "--strategy", "boxs"), 2, ["--strategy", "did you mean boxes?"]),
    (
        ("synthesize", "--scenario", "paper-5"),
        2,
        ["--scenario: unknown preset 'paper-5'", "did you mean paper-5r?"],
    ),
    (
        ("synthesize", "--demonstrator", "RTT"),
        2,
        ["--demonstrator: unknown demonstrator 'RTT'", "did you mean RRT?"],
    ),
    (
        ("demo", "--arm", "paper-5", "--scenario", ""),
        2,
        ["--arm: unknown preset", "did you mean paper-5r?"],
    ),
    # every mistake at once, in the order of the command line
    (
        ("synthesize", "--senario", "x", "--seed", "-1", "--demonstrator", "RTT", "--target", "2"),
        2,
        ["--senario:", "--seed: must be >= 0", "--demonstrator: unknown", "--target: must be in"],
    ),
    # numbers out of range or not numbers
    (("synthesize", "--seed", "1.5"), 2, ["--seed: not an integer"]),
    (("synthesize", "--target", "nan"), 2, ["--target: must be finite"]),
    (("synthesize", "--time-limit", "1e999"), 2, ["--time-limit: must be finite"]),
    (("synthesize", "--flush", "2"), 2, ["--flush: must be in [0, 1]"]),
    (("synthesize", "--recount-share", "1"), 2, ["--recount-share: must be in [0, 1)"]),
    (("synthesize", "--workers", "two"), 2, ["--workers: not an integer"]),
    (
        ("synthesize", "--max-demos", "0", "--time-limit", "0", "--out", "{tmp}/new"),
        2,
        ["unbounded"],
    ),
    (("verify", "x.npz", "--samples", "0"), 2, ["--samples: must be > 0"]),
    (("teach", "--fps", "-5"), 2, ["--fps: must be > 0"]),
    (
        ("demo", "--dt", "5", "--horizon", "1", "--scenario", ""),
        2,
        ["--horizon: 1 s is shorter than one control period"],
    ),
    # a mistyped demonstrator with an existing run folder: the demonstrator named first
    (
        ("synthesize", *WITNESS[:2], "--demonstrator", "RTT", "--out", "{run}"),
        2,
        ["--demonstrator: unknown demonstrator 'RTT'"],
    ),
    # output folders
    (
        ("synthesize", *WITNESS, "--out", "{run}"),
        2,
        ["holds a run already", "--resume {run}", "--overwrite", "--out"],
    ),
    (("synthesize", *WITNESS, "--out", "{run}/report.json"), 2, ["is a file, not a folder"]),
    # resuming
    (("synthesize", "--resume", "{tmp}/missing"), 2, ["--resume: no such folder"]),
    (("synthesize", "--resume", "{tmp}"), 2, ["--resume:", "holds no run"]),
    (("synthesize", "--resume", "{list}"), 2, ["not a synthesis report (a JSON list"]),
    (("synthesize", "--resume", "{nosettings}"), 2, ["not a synthesis report (no settings)"]),
    (("synthesize", "--resume", "{notjson}"), 2, ["not a readable report"]),
    (
        ("synthesize", "--resume", "{run}", "--scenario", "planar-3r"),
        2,
        ["--scenario: 'planar-3r' given", "--resume continues the run"],
    ),
    (("synthesize", "--resume", "{run}", "--strategy", "cells"), 2, ["--strategy: 'cells' given"]),
    (("synthesize", "--resume", "{run}", "--overwrite"), 2, ["--overwrite: not with --resume"]),
    (("synthesize", "--resume", "{run}", "--out", "{tmp}/else"), 2, ["--out: --resume DIR"]),
    # files that are not what they should be
    (("synthesize", "--scenario", "{tmp}/missing.toml"), 2, ["no such scenario file"]),
    (("synthesize", "--scenario", "{tmp}"), 2, ["is a folder"]),
    (("verify", "{tmp}/missing.npz"), 2, ["cannot load the controller"]),
]


@pytest.mark.parametrize(("argv", "status", "pieces"), CASES, ids=[" ".join(c[0]) for c in CASES])
def test_a_malformed_command_line_is_refused_clearly(capsys, tmp_path, finished, argv, status,
                                                     pieces):  # fmt: skip
    names = {
        "run": finished,
        "tmp": tmp_path,
        "list": _variant(finished, tmp_path, "list", lambda r: [r]),
        "nosettings": _variant(finished, tmp_path, "nosettings", _no_settings),
        "notjson": _variant(finished, tmp_path, "notjson", lambda r: "{not json"),
    }
    argv = [a.format(**names) for a in argv]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    report = (finished / "report.json").read_text()
    code, out, err = run(capsys, argv)
    assert code == status, err
    for piece in pieces:
        assert piece.format(**names) in err, (piece, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines and all(line.startswith(("ej-gym", "(ej-gym")) for line in lines), err
    if argv[0] == "demo":
        assert out == ""  # nothing printed before the mistakes were found
    # nothing was written, and the finished run is untouched
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert (finished / "report.json").read_text() == report


def test_the_mistyped_demonstrator_comes_before_the_folder(capsys, finished):
    code, _, err = run(capsys, ["synthesize", "--demonstrator", "RTT", "--out", str(finished)])
    assert code == 2
    lines = err.splitlines()
    assert "unknown demonstrator 'RTT'" in lines[0] and "holds a run already" in lines[1]


def test_every_option_has_help_and_a_default_without_code():
    """Every option of every command says what it does and its default (a flag's is off), in
    words: no reST markup, no ``None``."""
    from ej_gym.cli import DefaultsHelpFormatter, build_parser
    from ej_gym.cli.common import command_parsers

    parser = build_parser()
    for each in command_parsers(parser)[1:]:
        if each.prefix_chars != "-":
            continue  # a command that forwards its arguments documents them itself
        formatter = DefaultsHelpFormatter(each.prog)
        for action in each._actions:
            if action.dest in ("help", "version") or not action.option_strings:
                continue  # positional arguments have no default
            assert action.help, (each.prog, action.dest)
            text = formatter._get_help_string(action) or ""
            for code in ("``", ":class:", ":func:", "None"):
                assert code not in text, (each.prog, action.dest, text)
            if action.nargs != 0:
                assert "default" in text, (each.prog, action.dest, text)
        assert "``" not in (each.description or ""), each.prog


def _closed_stdout(argv: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "import sys, ej_gym_main; sys.exit(ej_gym_main.main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *argv], stderr=subprocess.PIPE, text=True, timeout=300,
        env=env, cwd=ROOT,
        preexec_fn=lambda: os.close(1),
    )  # fmt: skip


def test_a_closed_stdout_is_no_error(finished):
    proc = _closed_stdout(["verify", str(finished / "controller.npz"), "--samples", "2",
                           "--box-samples", "0", "--no-recertify", "--no-progress"])  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Logging error" not in proc.stderr and "Traceback" not in proc.stderr


def test_an_interrupt_during_the_imports_says_interrupted(capsys, monkeypatch):
    """Ctrl-C while the library imports: "interrupted", status 130, no traceback."""
    import importlib.abc

    import ej_gym_main

    class Interrupting(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "ej_gym.cli":
                raise KeyboardInterrupt
            return None

    monkeypatch.delitem(sys.modules, "ej_gym.cli")
    monkeypatch.setattr(sys, "meta_path", [Interrupting(), *sys.meta_path])
    assert ej_gym_main.main(["synthesize"]) == 130
    assert capsys.readouterr().err.strip() == "ej-gym: interrupted"


@pytest.mark.slow
def _wait_for_python_handler(pid: int, timeout: float = 60.0) -> None:
    """Wait until the interpreter of ``pid`` catches SIGINT (Linux: ``SigCgt`` in
    ``/proc/PID/status``; elsewhere return at once): on a loaded machine the process may not
    have started Python yet when the test's delay is over."""
    status = Path(f"/proc/{pid}/status")
    end = time.monotonic() + timeout
    while status.exists() and time.monotonic() < end:
        caught = [ln for ln in status.read_text().splitlines() if ln.startswith("SigCgt:")]
        if caught and int(caught[0].split()[1], 16) & (1 << (signal.SIGINT - 1)):
            return
        time.sleep(0.005)


def test_ctrl_c_in_the_first_second(tmp_path):
    """A real SIGINT soon after the start (during the imports or the run's start): status 130,
    "interrupted", no traceback."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for delay in (0.3, 0.6, 1.0):
        proc = subprocess.Popen(
            [sys.executable, "-m", "ej_gym_main", "synthesize", *WITNESS, "--max-demos", "50",
             "--out", str(tmp_path / f"run-{delay}")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
        )  # fmt: skip
        _wait_for_python_handler(proc.pid)  # before it, SIGINT kills any process, not ours
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 130, (delay, err)
        assert "Traceback" not in err and "interrupted" in out + err, (delay, err)


def test_the_total_time_counts_from_the_process_start(monkeypatch, capsys, tmp_path):
    """Run as the process (no argv: the console script), the command's total time starts when
    the process did (start-up and imports included); called in-process, when main was."""
    import ej_gym.cli as cli
    from ej_gym.cli.common import process_age

    code = ("import time; t0 = time.time(); import ej_gym.cli.common as c; time.sleep(0.2); "
            "print(c.process_age(), time.time() - t0)")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    age, since_first_line = map(float, out.stdout.split())
    assert age >= since_first_line >= 0.2
    assert process_age() > 0.0
    monkeypatch.setattr(cli, "process_age", lambda: 1000.0)
    run_dir = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", ["ej-gym", "synthesize", *WITNESS, "--max-demos", "1",
                                      "--out", str(run_dir), "-q"])  # fmt: skip
    assert cli.main() == 3
    assert json.loads((run_dir / "report.json").read_text())["total_time"] >= 1000.0
    assert main(["synthesize", *WITNESS, "--max-demos", "1", "--out", str(tmp_path / "b"),
                 "-q"]) == 3  # fmt: skip
    assert json.loads((tmp_path / "b" / "report.json").read_text())["total_time"] < 1000.0
