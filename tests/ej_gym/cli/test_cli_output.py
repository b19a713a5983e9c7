"""The output options every ``ej-gym`` command shares: ``--json`` summaries checked against the
schema ``docs/cli.md`` documents, ``--quiet`` / ``--verbose`` through logging, one progress-bar
rule, the option aliases, and ``verify --out``."""

from __future__ import annotations

import argparse
import json
import logging
import re
from pathlib import Path

import pytest

from ej_gym.cli import build_parser, main
from ej_gym.cli.common import JSON_FORMAT_VERSION, configure_output, progress_enabled

DOCS = Path(__file__).resolve().parents[3] / "docs" / "cli.md"
TYPES = {
    "int": (int,),
    "float": (int, float),
    "string": (str,),
    "bool": (bool,),
    "object": (dict,),
    "list": (list,),
}


def documented_schema(command: str) -> dict[str, tuple[type, ...]]:
    """``{key: accepted JSON types}`` of ``command``'s table in docs/cli.md."""
    text = DOCS.read_text()
    section = text.split(f"### `{command}`\n", 1)[1].split("\n### ", 1)[0]
    schema: dict[str, tuple[type, ...]] = {}
    for key, kind in re.findall(r"^\| `(\w+)` \| ([a-z ]+) \|", section, flags=re.M):
        types: tuple[type, ...] = ()
        for word in kind.split(" or "):
            types += (type(None),) if word == "null" else TYPES[word]
        schema[key] = types
    assert schema, f"no table for {command} in {DOCS}"
    return schema


def check_against_docs(command: str, data: dict) -> None:
    schema = documented_schema(command)
    assert set(data) == set(schema), set(data) ^ set(schema)
    for key, value in data.items():
        ok = isinstance(value, schema[key]) and not (
            isinstance(value, bool) and bool not in schema[key]
        )
        assert ok, (command, key, value, schema[key])
    assert data["format_version"] == JSON_FORMAT_VERSION and data["command"] == command


def run_json(capsys, *argv: str) -> tuple[int, dict, str]:
    code = main([*argv, "--json"])
    out, err = capsys.readouterr()
    return code, json.loads(out), err  # stdout holds the JSON object alone


@pytest.fixture(scope="module")
def synthesized_json(tmp_path_factory):
    """A 2-demonstration synthesis run in this process with ``--json`` (stdout, stderr)."""
    out = tmp_path_factory.mktemp("json") / "run"
    mp = pytest.MonkeyPatch()
    import io
    import sys

    fake_out, fake_err = io.StringIO(), io.StringIO()
    mp.setattr(sys, "stdout", fake_out)
    mp.setattr(sys, "stderr", fake_err)
    try:
        code = main(["synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
                     "--max-demos", "2", "--workers", "1", "--executor", "local",
                     "--out", str(out), "--json"])  # fmt: skip
    finally:
        mp.undo()
    return out, code, fake_out.getvalue(), fake_err.getvalue()


def test_synthesize_json_matches_the_documented_schema(synthesized_json):
    out, code, stdout, stderr = synthesized_json
    data = json.loads(stdout)
    check_against_docs("synthesize", data)
    assert code == data["exit_status"] == 3  # 2 demonstrations do not reach 0.99
    assert data["n_demonstrations"] == 2 and data["target_reached"] is False
    report = json.loads((out / "report.json").read_text())
    assert data["certified_fraction"] == report["certified_fraction"]
    assert data["estimated"]["n_samples"] == report["estimated"]["n_samples"]
    assert set(data["files"]) == {p.name for p in out.iterdir() if not p.name.startswith(".")}
    # the report lines went to stderr, not into the JSON
    assert "ej-gym synthesize: scenario planar-2r" in stderr


def test_verify_json_and_out_files(synthesized_json, capsys, tmp_path):
    out = synthesized_json[0]
    files = [tmp_path / "r" / "verify.json", tmp_path / "verify.md"]
    code, data, err = run_json(
        capsys, "verify", str(out / "controller.npz"), "--samples", "5", "--workers", "1",
        "--out", str(files[0]), "--out", str(files[1]),
    )  # fmt: skip
    check_against_docs("verify", data)
    assert code == data["exit_status"] == 0
    assert data["n_samples"] == 5 == data["n_succeeded"] and data["recertified"] is True
    assert data["rk4_steps_per_period"] == 8 * data["substeps"] == 16
    written = json.loads(files[0].read_text())
    assert {k: v for k, v in written.items() if "time" not in k} == {
        k: v for k, v in data.items() if "time" not in k
    }
    md = files[1].read_text()
    assert "| succeeded | 5/5 (seed 0) |" in md and "8 sub-samples x 2 steps = 16" in md
    # the printed count agrees with the help text: 8 sub-samples x --substeps RK4 steps
    assert "8 sub-samples x 2 steps = 16 steps per control period" in err


def test_verify_out_needs_a_json_or_md_name(synthesized_json, capsys, tmp_path):
    code = main(["verify", str(synthesized_json[0] / "controller.npz"), "--out",
                 str(tmp_path / "report.txt")])  # fmt: skip
    assert code == 2 and "--out" in capsys.readouterr().err


def test_verify_help_matches_its_output(monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no wrapping inside "sub-samples"
    help_text = " ".join(subparser("verify").format_help().split())
    assert "a control period has 8 sub-samples, so 8 x this many RK4 steps per period" in (
        help_text
    )
    assert "--out FILE" in help_text and "--no-progress" in help_text


def test_demo_json_and_quiet(capsys):
    code, data, _ = run_json(capsys, "demo", "--scenario", "planar-2r", "--horizon", "2",
                             "--duration", "1")  # fmt: skip
    check_against_docs("demo", data)
    assert code == data["exit_status"] == 0
    assert data["witness"]["valid"] is True and data["witness"]["delta"] > 0
    assert main(["demo", "--scenario", "", "--horizon", "1", "--duration", "0.5", "-q"]) == 0
    assert capsys.readouterr().out == ""  # --quiet: no report lines


def test_verbose_shows_debug_messages(capsys):
    assert main(["demo", "--scenario", "", "--horizon", "1", "--duration", "0.5", "-v"]) == 0
    out = capsys.readouterr().out
    assert "ej-gym demo: options" in out and "ej-gym demo: arm paper-5r" in out
    assert main(["demo", "--scenario", "", "--horizon", "1", "--duration", "0.5"]) == 0
    assert "options" not in capsys.readouterr().out


def test_verbose_and_quiet_set_the_library_log_level():
    for flags, level in (({}, logging.INFO), ({"quiet": True}, logging.WARNING),
                         ({"verbose": True}, logging.DEBUG)):  # fmt: skip
        configure_output(argparse.Namespace(**flags))
        for name in ("ej_gym", "planners"):
            assert logging.getLogger(name).level == level
            assert len(logging.getLogger(name).handlers) == 1  # replaced, not stacked
    configure_output(argparse.Namespace())


def test_progress_bar_only_on_a_terminal(monkeypatch):
    import sys

    class Tty:
        def __init__(self, tty):
            self.tty = tty

        def isatty(self):
            return self.tty

        def write(self, text):
            return len(text)

    monkeypatch.setattr(sys, "stderr", Tty(False))
    assert not progress_enabled(argparse.Namespace())
    monkeypatch.setattr(sys, "stderr", Tty(True))
    assert progress_enabled(argparse.Namespace())
    for flag in ("no_progress", "quiet", "json"):
        assert not progress_enabled(argparse.Namespace(**{flag: True}))


def subparser(name):
    return build_parser()._subparsers._group_actions[0].choices[name]


def test_every_command_takes_the_output_options():
    for name in ("demo", "synthesize", "verify", "teach"):
        text = subparser(name).format_help()
        assert "--quiet" in text and "--verbose" in text and "--json" in text, name


def test_train_aliases_and_help(monkeypatch):
    pytest.importorskip("planners.commands.train")
    monkeypatch.setenv("COLUMNS", "400")
    p = subparser("train")
    assert p.parse_args(["--threads", "3"]).workers == 3
    assert p.parse_args(["--workers", "3"]).workers == 3
    text = p.format_help()
    assert "--workers WORKERS, --threads WORKERS" in text and "--n-envs" in text


def test_compare_aliases_and_help(monkeypatch):
    pytest.importorskip("planners.compare")
    from planners.compare.cli import build_parser as compare_parser

    monkeypatch.setenv("COLUMNS", "400")
    p = compare_parser("ej-gym compare")
    for spelling in ("--seed", "--seeds"):
        assert p.parse_args([spelling, "0,1"]).seeds == "0,1"
    for spelling in ("--time-limit", "--synthesis-time"):
        assert p.parse_args([spelling, "5"]).synthesis_time == 5.0
    text = " ".join(p.format_help().split())
    assert "--seed SEED[,SEED...], --seeds SEED[,SEED...]" in text
    assert "--time-limit SECONDS, --synthesis-time SECONDS" in text
    assert "--json" in text and "--quiet" in text


@pytest.mark.slow
@pytest.mark.requires("ompl")
def test_compare_json_lists_comparison_json(capsys, tmp_path):
    code, data, _ = run_json(
        capsys, "compare", "--test", "--demonstrators", "RRT", "--samples", "1",
        "--synthesis-seeds", "0", "--plan-time", "0.5", "--out", str(tmp_path / "cmp"),
    )  # fmt: skip
    check_against_docs("compare", data)
    assert code == 0 and "comparison.json" in data["files"]
    assert data["demonstrations"]["RRT"]["runs"] == 1
    assert (tmp_path / "cmp" / "comparison.json").is_file()


@pytest.mark.slow
@pytest.mark.requires("stable_baselines3")
def test_train_json(capsys, tmp_path):
    code, data, _ = run_json(capsys, "train", "--test", "--out", str(tmp_path / "t"),
                             "--no-progress")  # fmt: skip
    check_against_docs("train", data)
    assert code == 0 and Path(data["model"]).is_file()
