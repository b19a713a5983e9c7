"""Long runs never lose work: interrupts keep what was done, resuming gives the single run's
result, output folders are protected, and no worker process outlives the command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController
from ej_gym.cli import main
from ej_gym.cli.summary import synthesis_summary_markdown
from ej_gym.demonstrators.registry import make
from ej_gym.synthesis import synthesize
from ej_gym.synthesis.config import REUSE_WINDOW
from ej_gym.task.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def planar3r():
    return load_scenario("planar-3r")


def test_resume_gives_the_single_run_result(planar3r):
    demo = make("witness", planar3r)
    kw = {"target_coverage": 0.999, "seed": 2}
    part, part_report = synthesize(planar3r, demo, max_demonstrations=5, **kw)
    whole, whole_report = synthesize(
        planar3r, demo, max_demonstrations=12, resume=(part, part_report.to_dict()), **kw
    )
    single, single_report = synthesize(planar3r, demo, max_demonstrations=12, **kw)
    assert len(part) == 5 and whole == single
    assert [r.start for r in whole_report.records] == [r.start for r in single_report.records]
    assert whole_report.certified_fraction == single_report.certified_fraction
    # another setting is refused, naming it
    with pytest.raises(ValueError, match="setting 'seed' differs"):
        synthesize(planar3r, demo, max_demonstrations=12, target_coverage=0.999, seed=3,
                   resume=(part, part_report))  # fmt: skip
    # a budget smaller than what was recorded cannot replay it
    with pytest.raises(ValueError, match="before replaying"):
        synthesize(planar3r, demo, max_demonstrations=3, resume=(part, part_report), **kw)
    # another flush is another run; a run recorded without the setting had start points at
    # the regions' centres, so it resumes with flush 0 and only with that
    with pytest.raises(ValueError, match="setting 'flush' differs"):
        synthesize(planar3r, demo, max_demonstrations=12, flush=0.5, resume=(part, part_report),
                   **kw)  # fmt: skip
    centre, centre_report = synthesize(planar3r, demo, max_demonstrations=5, flush=0.0, **kw)
    assert [r.start for r in centre_report.records] != [r.start for r in part_report.records]
    legacy = centre_report.to_dict()
    del legacy["settings"]["flush"]
    resumed, _ = synthesize(planar3r, demo, max_demonstrations=8, flush=0.0,
                            resume=(centre, legacy), **kw)  # fmt: skip
    assert resumed == synthesize(planar3r, demo, max_demonstrations=8, flush=0.0, **kw)[0]
    with pytest.raises(ValueError, match="setting 'flush' differs"):
        synthesize(planar3r, demo, max_demonstrations=8, resume=(centre, legacy), **kw)


def test_reused_paths_are_the_best_recent_planned_ones_and_a_run_with_them_resumes(planar3r):
    pytest.importorskip("ompl", reason="the planners extra (OMPL) is not installed")
    demo = make("rrt", planar3r, time_limit=2.0)
    kw = {"target_coverage": 0.999, "seed": 1, "workers": 2, "reuse_paths": True}
    single, report = synthesize(planar3r, demo, max_demonstrations=10, **kw)
    records = report.records
    assert report.settings["reuse_paths"] is True
    # even indices always plan; odd ones from the second round on are offered the path of the
    # planned certified demonstration with the largest radius among the latest REUSE_WINDOW
    # before their round, and take it when it holds
    reused = 0
    for rec in records:
        offered = rec.index % 2 == 1 and rec.round > 0
        if not offered:
            assert "reused_path" not in rec.stats
            continue
        earlier = [
            r for r in records
            if r.round < rec.round and r.success and not r.stats.get("reused_path", False)
        ][-REUSE_WINDOW:]  # fmt: skip
        if not earlier:
            assert "reused_path" not in rec.stats
            continue
        best = max(earlier, key=lambda r: (r.delta, r.index))
        if rec.stats.get("reused_path"):
            reused += 1
            assert rec.stats["planning_time"] == 0.0
            np.testing.assert_array_equal(
                np.array(rec.stats["waypoints"])[1:], np.array(best.stats["waypoints"])[1:]
            )
            np.testing.assert_array_equal(rec.stats["waypoints"][0], rec.start)
    assert reused >= 1
    offered = sum("reused_path" in r.stats for r in records)
    summary = synthesis_summary_markdown(planar3r, report, "RRT")
    assert f"| reused paths | {reused} of {offered} offered taken; median delta " in summary
    # a demonstrator that takes no path hint is never offered one
    _, witness_report = synthesize(planar3r, make("witness", planar3r),
                                   max_demonstrations=4, **kw)  # fmt: skip
    assert not any("reused_path" in r.stats for r in witness_report.records)
    assert "| reused paths | on (no path offered" in synthesis_summary_markdown(
        planar3r, witness_report, "witness"
    )
    # the offers depend on the records alone: a resumed run is the single run
    part, part_report = synthesize(planar3r, demo, max_demonstrations=5, **kw)
    whole, whole_report = synthesize(
        planar3r, demo, max_demonstrations=10, resume=(part, part_report.to_dict()), **kw
    )
    assert whole == single
    assert [r.stats.get("reused_path") for r in whole_report.records] == [
        r.stats.get("reused_path") for r in records
    ]
    with pytest.raises(ValueError, match="setting 'reuse_paths' differs"):
        synthesize(planar3r, demo, max_demonstrations=10, resume=(part, part_report),
                   **{**kw, "reuse_paths": False})  # fmt: skip
    # a run recorded before the setting existed never reused a path: it resumes without
    off = {**kw, "reuse_paths": False}
    legacy_ctrl, legacy_report = synthesize(planar3r, demo, max_demonstrations=3, **off)
    assert not any("reused_path" in r.stats for r in legacy_report.records)
    legacy = legacy_report.to_dict()
    del legacy["settings"]["reuse_paths"]
    with pytest.raises(ValueError, match="setting 'reuse_paths' differs"):
        synthesize(planar3r, demo, max_demonstrations=4, resume=(legacy_ctrl, legacy), **kw)
    resumed, _ = synthesize(planar3r, demo, max_demonstrations=4, resume=(legacy_ctrl, legacy),
                            **off)  # fmt: skip
    assert resumed == synthesize(planar3r, demo, max_demonstrations=4, **off)[0]


def test_checkpoints_report_the_run_so_far(planar3r):
    seen = []

    def checkpoint(ctrl, report):
        seen.append((len(ctrl), report.stop_reason, report.n_demonstrations))

    synthesize(planar3r, make("witness", planar3r), max_demonstrations=4,
               checkpoint=checkpoint, checkpoint_every=0.0)  # fmt: skip
    assert [n for _, _, n in seen] == [1, 2, 3, 4]
    assert {reason for _, reason, _ in seen} == {"running"}


def _cli(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = int(exc.code)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_output_folders_are_protected(capsys, tmp_path):
    """A folder that holds a run is never resumed or rewritten without being asked: the same
    command again is refused naming --resume, --overwrite and --out; only --resume continues
    it, and the first run's timings stay as they were until then."""
    base = ("synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
            "--executor", "local", "--no-progress")  # fmt: skip
    out = tmp_path / "run"
    code, text, _ = _cli(capsys, *base, "--max-demos", "2", "--out", str(out))
    assert code == 3 and "NOT reached" in text  # a distinct status: the target was not reached
    first = (out / "report.json").read_text()
    report = json.loads(first)
    assert report["n_demonstrations"] == 2 and report["cli_args"]["seed"] == 0
    # the same command (or a larger budget) in the same folder: refused, the run untouched
    for more in ("2", "4"):
        code, text, err = _cli(capsys, *base, "--max-demos", more, "--out", str(out))
        assert code == 2 and "resuming" not in text
        assert "holds a run already" in err
        assert all(name in err for name in ("--resume", "--overwrite", "--out"))
        assert (out / "report.json").read_text() == first
    # --resume continues it, to the larger budget
    code, text, _ = _cli(capsys, *base, "--max-demos", "4", "--resume", str(out))
    assert "resuming the run" in text
    assert json.loads((out / "report.json").read_text())["n_demonstrations"] == 4
    # --resume with a recorded setting given anew: refused, naming it
    code, _, err = _cli(capsys, *base, "--seed", "5", "--resume", str(out))
    assert code == 2 and "--seed: 5 given" in err and "seed 0" in err
    code, _, err = _cli(capsys, *base, "--resume", str(out), "--scenario", "planar-3r")
    assert code == 2 and "--scenario: 'planar-3r' given" in err
    # a folder holding something else: refused; --overwrite replaces the results
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    code, _, err = _cli(capsys, *base, "--max-demos", "1", "--out", str(junk))
    assert code == 2 and "holds no run" in err
    code, _, _ = _cli(capsys, *base, "--seed", "5", "--max-demos", "1", "--out", str(out),
                      "--overwrite")  # fmt: skip
    assert code == 3 and json.loads((out / "report.json").read_text())["n_demonstrations"] == 1
    # --out that is a file
    code, _, err = _cli(capsys, *base, "--out", str(junk / "notes.txt"))
    assert code == 2 and "is a file" in err


def test_the_default_folder_is_never_rewritten(capsys, tmp_path, monkeypatch):
    """Without --out a run writes out/synthesize-<name>, and the next one the first free
    numbered folder beside it (said in the output)."""
    monkeypatch.chdir(tmp_path)
    base = ("synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
            "--executor", "local", "--no-progress", "--max-demos", "1")  # fmt: skip
    code, text, _ = _cli(capsys, *base)
    assert code == 3 and (tmp_path / "out" / "synthesize-planar-2r" / "report.json").is_file()
    first = (tmp_path / "out" / "synthesize-planar-2r" / "report.json").read_text()
    code, text, _ = _cli(capsys, *base)
    assert code == 3 and "writing to out/synthesize-planar-2r-2" in text
    assert (tmp_path / "out" / "synthesize-planar-2r-2" / "report.json").is_file()
    assert (tmp_path / "out" / "synthesize-planar-2r" / "report.json").read_text() == first


def test_flush_is_an_option_and_a_run_recorded_without_it_resumes(capsys, tmp_path):
    base = ("synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
            "--executor", "local", "--no-progress")  # fmt: skip
    out = tmp_path / "run"
    code, _, _ = _cli(capsys, *base, "--max-demos", "3", "--flush", "0", "--out", str(out))
    report = json.loads((out / "report.json").read_text())
    assert code == 3 and report["cli_args"]["flush"] == 0.0 and report["settings"]["flush"] == 0.0
    code, _, err = _cli(capsys, *base, "--max-demos", "4", "--flush", "0.85", "--resume", str(out))
    assert code == 2 and "--flush: 0.85 given" in err and "flush 0.0" in err
    # a run recorded before the option existed (start points at the centres) resumes with 0
    del report["cli_args"]["flush"], report["settings"]["flush"]
    (out / "report.json").write_text(json.dumps(report))
    code, text, _ = _cli(capsys, *base, "--max-demos", "5", "--resume", str(out))
    assert code == 3 and "resuming the run" in text
    assert json.loads((out / "report.json").read_text())["n_demonstrations"] == 5
    code, _, err = _cli(capsys, *base, "--flush", "1.5", "--out", str(tmp_path / "other"))
    assert code == 2 and "--flush" in err and "[0, 1]" in err


def test_a_run_recorded_before_lookahead_and_the_count_schedule_resumes(capsys, tmp_path):
    base = ("synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
            "--executor", "local", "--no-progress")  # fmt: skip
    out = tmp_path / "run"
    code, _, _ = _cli(capsys, *base, "--max-demos", "3", "--lookahead", "0", "--out", str(out))
    report = json.loads((out / "report.json").read_text())
    assert code == 3 and report["cli_args"]["lookahead"] == 0
    assert report["settings"]["lookahead"] == 0 and report["schedule"]["events"] == []
    code, _, err = _cli(capsys, *base, "--max-demos", "4", "--lookahead", "2", "--resume", str(out))
    assert code == 2 and "--lookahead: 2 given" in err and "lookahead 0" in err
    # a run recorded before the settings and the schedule existed resumes with lookahead 0
    del report["cli_args"]["lookahead"], report["settings"]["lookahead"], report["schedule"]
    del report["cli_args"]["adaptive_counts"], report["settings"]["adaptive_counts"]
    (out / "report.json").write_text(json.dumps(report))
    code, text, _ = _cli(capsys, *base, "--max-demos", "5", "--resume", str(out))
    assert code == 3 and "resuming the run" in text
    again = json.loads((out / "report.json").read_text())
    assert again["n_demonstrations"] == 5 and again["settings"]["lookahead"] == 0


def test_the_lock_keeps_two_runs_out_of_one_folder(capsys, tmp_path):
    base = ("synthesize", "--scenario", "planar-2r", "--demonstrator", "witness",
            "--executor", "local", "--no-progress", "--max-demos", "1")  # fmt: skip
    out = tmp_path / "locked"
    out.mkdir()
    (out / ".lock").write_text(str(os.getpid()))  # a live process holds it
    code, _, err = _cli(capsys, *base, "--out", str(out))
    assert code == 2 and "in use by another ej-gym synthesize" in err
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # fmt: skip
    (out / ".lock").write_text(dead)  # its process is gone: taken over
    code, _, _ = _cli(capsys, *base, "--out", str(out))
    assert code == 3 and not (out / ".lock").exists()


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (Linux /proc)."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = (task / "children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in found:
                    found.add(k)
                    todo.append(k)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"


def _start(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "ej_gym.cli", "synthesize", "--scenario", "paper-5r",
           "--demonstrator", "witness", "--executor", "process", "--workers", "2",
           "--time-limit", "120", "--target", "0.9999", "--no-progress", "--out", str(out),
           "--checkpoint-every", "0",
           *extra]  # fmt: skip
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def _wait_for_workers(
    proc: subprocess.Popen, count: int, out: Path, timeout: float = 120.0
) -> set[int]:
    """The command's processes once ``count`` run and its first checkpoint is written (the
    kernels' warm-up and a few rounds done)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        kids = _children(proc.pid)
        if len(kids) >= count and (out / "controller.npz").is_file():
            return _children(proc.pid)
        time.sleep(0.2)
    raise AssertionError(f"no {count} worker processes and checkpoint within {timeout} s")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_keeps_the_work_and_no_process_outlives_the_command(tmp_path, sig):
    out = tmp_path / "run"
    proc = _start(out)
    kids = _wait_for_workers(proc, 3, out)  # two workers and the resource tracker
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    time.sleep(1.0)
    assert not [k for k in kids if _alive(k)], "a worker outlived the command"
    ctrl = CertifiedController.load(out / "controller.npz")
    report = json.loads((out / "report.json").read_text())
    assert report["stop_reason"] == "interrupted" and len(ctrl) == report["n_successes"] > 0
    # resumed, it finishes the run from there
    done = subprocess.run(
        [sys.executable, "-m", "ej_gym.cli", "synthesize", "--resume", str(out), "--target",
         "0.99", "--no-progress"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    again = json.loads((out / "report.json").read_text())
    assert again["n_demonstrations"] >= report["n_demonstrations"]
    keys = ("index", "start", "success", "ball_index", "delta", "certified_fraction")
    n = report["n_demonstrations"]
    assert [{k: r[k] for k in keys} for r in again["records"][:n]] == [
        {k: r[k] for k in keys} for r in report["records"]
    ]


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_the_run_completes(tmp_path):
    out = tmp_path / "run"
    proc = _start(out, "--max-demos", "400")
    kids = _wait_for_workers(proc, 3, out)
    workers = [k for k in kids if "resource_tracker" not in Path(f"/proc/{k}/cmdline").read_text()]
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode in (0, 3), err
    report = json.loads((out / "report.json").read_text())
    assert report["settings"]["executor_restarts"] >= 1
    assert report["n_demonstrations"] > 0
