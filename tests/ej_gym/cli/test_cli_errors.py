"""``ej-gym`` turns what a user can get wrong into one line naming it, with exit status 2."""

from __future__ import annotations

import pytest

from ej_gym.cli import main


def run(capsys, *argv: str) -> tuple[int, str]:
    """Exit status and stderr of ``ej-gym argv`` run in this process."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's usage errors
        code = int(exc.code)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (("demo", "--dt", "0"), "--dt: must be > 0"),
        (("demo", "--dt", "nan"), "--dt: must be finite"),
        (("demo", "--horizon", "0"), "--horizon: must be > 0"),
        (("synthesize", "--seed", "-1"), "--seed: must be >= 0"),
        (("synthesize", "--time-limit", "-1"), "--time-limit: must be >= 0"),
        (("synthesize", "--max-demos", "-3"), "--max-demos: must be >= 0"),
        (("synthesize", "--target", "1.5"), "--target: must be in (0, 1]"),
        (("synthesize", "--workers", "0"), "--workers: must be >= 1"),
        (("synthesize", "--recount-share", "1"), "--recount-share: must be in [0, 1)"),
        (("verify", "x.npz", "--samples", "0"), "--samples: must be > 0"),
        (("teach", "--fps", "-5"), "--fps: must be > 0"),
        (("synthesize", "--torque-limits", "0"), "--torque-limits: every limit must be"),
        (("synthesize", "--torque-limits", "1,x"), "--torque-limits: '1,x' is not a number"),
        (("synthesize", "--uncertainty", "1"), "--uncertainty: must be in [0, 1)"),
        (("synthesize", "--uncertainty", "masses=0.1"), "--uncertainty: 'masses=0.1': expected"),
        (("synthesize", "--uncertainty", "stiffness=2"), "--uncertainty: stiffness: must be in"),
        (("synthesize", "--uncertainty", "stiffness=.1,stiffness=.2"), "stiffness given twice"),
        (
            ("synthesize", "--torque-limits", "1,2"),
            "--torque-limits: Scenario: torque_limits: has 2",
        ),
    ],
)
def test_bad_options_name_the_option(capsys, argv, names):
    code, err = run(capsys, *argv)
    assert code == 2
    assert names in err and "Traceback" not in err


def test_train_threads_must_be_positive(capsys):
    pytest.importorskip("planners.commands.train")
    code, err = run(capsys, "train", "--threads", "0")
    assert code == 2 and "--threads: must be > 0" in err


def test_missing_folder_binary_and_bad_name_scenarios(capsys, tmp_path):
    cases = {
        str(tmp_path / "missing.toml"): "no such scenario file",
        str(tmp_path): "is a folder",
    }
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(128, 256)))
    cases[str(binary)] = "not a text (UTF-8 TOML) file"
    for path, expected in cases.items():
        code, err = run(capsys, "synthesize", "--scenario", path, "--max-demos", "1")
        assert code == 2, (path, err)
        assert expected in err and str(path).split("/")[-1] in err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_scenario_name_with_control_characters_is_rejected():
    from ej_gym.task.scenario import ScenarioError, load_scenario

    sc = load_scenario("planar-2r")
    for bad in ("a\x00b", "two\nlines"):
        with pytest.raises(ScenarioError, match="name: must not contain control characters"):
            sc.replace(name=bad)


def test_debug_shows_the_traceback(capsys, tmp_path):
    with pytest.raises(ValueError, match="no such scenario file") as info:
        main(["--debug", "synthesize", "--scenario", str(tmp_path / "missing.toml")])
    assert isinstance(info.value.__cause__, FileNotFoundError)  # what failed first, chained


def test_version_and_defaults_in_help(capsys):
    from ej_gym import __version__

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and __version__ in capsys.readouterr().out
    for command, shown in (
        ("demo", ["--dt", "(default: 0.02)", "--horizon", "(default: 5.0)"]),
        ("synthesize", ["--target", "(default: 0.99)", "--seed", "(default: 0)"]),
        ("verify", ["--samples", "(default: 200)"]),
        ("teach", ["--fps", "(default: 60.0)"]),
    ):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        for piece in shown:
            assert piece in text, (command, piece)
