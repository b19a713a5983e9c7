"""``ej-gym verify`` checks the file against the task it names, not the file's own copy: a file
whose scenario was doctored (checksum recomputed with the project's own ``save``) fails naming
what differs; the output ends with the paragraph of what is proven; and malformed controller
files are refused in one line (exit status 2) with their file closed."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from ej_gym.certificates.controller import CertifiedController, _checksum
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.cli import main
from ej_gym.task.geometry import DiskRegion
from ej_gym.task.scenario import InitSet, load_scenario
from tests.ej_gym.demos import witness_demo


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    sc = load_scenario("planar-2r")
    x0, v = witness_demo(sc)
    ctrl = CertifiedController(sc, balls=[certify_rollout(sc, x0, v).ball()])
    return sc, ctrl, ctrl.save(tmp_path_factory.mktemp("verify") / "honest.npz")


def _doctored(ctrl, scenario, path):
    """The same balls claimed for ``scenario`` (a consistent file: the project's own save)."""
    out = CertifiedController(scenario, ctrl.design)
    for b in ctrl.balls:
        out.add(b)
    return out.save(path)


def _verify(capsys, *argv):
    code = main(["verify", *map(str, argv), "--samples", "4", "--box-samples", "4",
                 "--workers", "1", "--no-progress", "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip() else None), err


def test_an_honest_file_ends_with_what_is_proven(honest, capsys):
    sc, _, path = honest
    code, data, err = _verify(capsys, path)
    assert code == 0 and data["recertified"] is True and data["scenario_differences"] == []
    assert data["scenario_fingerprint"] == sc.fingerprint() in err
    assert data["reference"] == "the built-in preset 'planar-2r'"
    claim = data["claim"]
    assert claim.startswith("Proven: for scenario 'planar-2r' (fingerprint " + sc.fingerprint())
    assert f"{data['certified_fraction']:.6f} of Init" in claim
    assert "the arm model exactly (the plant equal to the model), no torque limits" in claim
    assert f"checker version {data['checker_version']}" in claim and claim in err
    # --scenario as a file: the same task, however it is named
    toml = path.parent / "task.toml"
    sc.replace(name="my-task").save(toml)
    assert _verify(capsys, path, "--scenario", toml)[0] == 0


def test_a_robust_file_is_verified_on_its_plants(capsys, tmp_path):
    from ej_gym.model.uncertainty import ModelUncertainty
    from ej_gym.task.scenario import DesignSpec

    spec = DesignSpec(method="place", alpha=0.5, options={"poles": [-10, -11, -12, -13]})
    sc = load_scenario("planar-2r").replace(design_spec=spec, action_scale=1e7, name="robust-2r")
    x0, v = witness_demo(sc)
    unc = ModelUncertainty.uniform(1e-4, 2)
    cert = certify_rollout(sc, x0, v, uncertainty=unc, torque_limits=[400.0, 200.0])
    path = CertifiedController(sc, balls=[cert.ball()]).save(tmp_path / "robust.npz")
    code, data, err = _verify(capsys, path)
    assert code == 0 and data["n_plants"] == 4 and data["torque_limits"] == [400.0, 200.0]
    assert "on 4 plants of the claimed parameter box" in err
    assert "every plant whose parameters lie within the relative bounds" in data["claim"]
    assert "the commanded torque within the limits (400, 200 N m)" in data["claim"]


@pytest.mark.parametrize(
    ("part", "edit"),
    [
        ("obstacles", lambda sc: sc.replace(obstacles=sc.obstacles[1:])),
        ("Goal", lambda sc: sc.replace(goal=DiskRegion(sc.goal.center, 3 * sc.goal.radius))),
        ("Init", lambda sc: sc.replace(init=InitSet(sc.init.q_low + 0.05, sc.init.q_high))),
        ("arm", lambda sc: sc.replace(arm=sc.arm.__class__.from_dict(
            {**sc.arm.to_dict(), "link_masses": [1.5 * m for m in sc.arm.link_masses]}))),
    ],
)  # fmt: skip
def test_a_doctored_scenario_fails_naming_what_differs(honest, capsys, tmp_path, part, edit):
    sc, ctrl, _ = honest
    path = _doctored(ctrl, edit(sc), tmp_path / "doctored.npz")
    CertifiedController.load(path)  # the file itself is consistent
    code, data, err = _verify(capsys, path)
    assert code == 1 and [d["part"] for d in data["scenario_differences"]] == [part]
    assert f"    {part}: " in err and "differs from the built-in preset 'planar-2r'" in err
    assert data["claim"].startswith("Nothing is proven for the task it names")


def test_a_forged_ball_fails_the_check(honest, capsys, tmp_path):
    path = honest[2]
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        arrays = {k: data[k] for k in data.files if k != "metadata"}
    ball = next(s for s in meta["balls"][0]["sets"] if s["kind"] == "ball")
    ball["delta"] *= 1.5
    meta["checksum"]["hexdigest"] = _checksum(arrays, meta)
    forged = tmp_path / "forged.npz"
    np.savez_compressed(forged, metadata=np.array(json.dumps(meta)), **arrays)
    code, data, err = _verify(capsys, forged)
    assert code == 1 and data["recertified"] is False and "ball 0: not proven: set" in err
    assert data["claim"].startswith("Not proven: 1 of 1 balls")


def _rewritten(src, dst, edit):
    with np.load(src, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        arrays = {k: data[k] for k in data.files if k != "metadata"}
    edit(meta)
    meta["checksum"]["hexdigest"] = _checksum(arrays, meta)
    np.savez_compressed(dst, metadata=np.array(json.dumps(meta)), **arrays)
    return dst


def _open_files() -> int:
    return len(os.listdir("/proc/self/fd"))


def _set(meta, kind):
    return next(s for s in meta["balls"][0]["sets"] if s["kind"] == kind)


MALFORMED = [
    ("n_balls float", lambda m: m.update(n_balls=1.0), r"'n_balls' must be an integer"),
    ("steps float", lambda m: m["balls"][0].update(steps=400.7), r"steps must be an integer"),
    ("delta string", lambda m: _set(m, "ball").update(delta="0.1"), r"delta: must be a number"),
    ("arrival float", lambda m: _set(m, "box").update(arrival=3.0), r"arrival: must be an int"),
    ("arrival zero", lambda m: _set(m, "box").update(arrival=0), r"arrival: must be >= 1"),
    ("off_slice short", lambda m: _set(m, "box").update(off_slice=[1e-9]), "off_slice: must be 3"),
    ("epsilon negative", lambda m: _set(m, "ball").update(epsilon=-1.0), r"epsilon: must be"),
    ("unknown field", lambda m: _set(m, "ball").update(arrivals=3), r"unknown field\(s\)"),
]


@pytest.mark.parametrize(("case", "edit", "message"), MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_files_are_refused_in_one_line(honest, capsys, tmp_path, case, edit, message):
    _, _, path = honest
    bad = _rewritten(path, tmp_path / "bad.npz", edit)
    before = _open_files()
    with pytest.raises(ValueError, match=message):
        CertifiedController.load(bad)
    assert _open_files() == before  # the failed load left no file open
    assert main(["verify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "cannot load the controller" in err and "Traceback" not in err


def test_paths_that_are_not_files_and_bad_workers(honest, tmp_path, capsys):
    _, _, path = honest
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        CertifiedController.load(fifo)  # refused before open(): no hang
    assert main(["verify", str(fifo)]) == 2
    with pytest.raises(ValueError, match="a folder"):
        CertifiedController.load(tmp_path)
    for workers in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers must be an integer >= 1"):
            CertifiedController.load(path, recertify=True, workers=workers)
    truncated = tmp_path / "cut.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    before = _open_files()
    with pytest.raises(ValueError, match="not a readable controller file"):
        CertifiedController.load(truncated)
    assert _open_files() == before
    assert zipfile.is_zipfile(path)
    capsys.readouterr()


def test_the_stored_xi0_is_not_used(honest, tmp_path):
    """A stored xi0 a hair off xi(x0) loads, centred at the recomputed xi(x0); one far off is
    refused."""
    sc, _, path = honest
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        arrays = {k: data[k] for k in data.files if k != "metadata"}
    for shift, ok in ((1e-12, True), (1e-6, False)):
        edited = dict(arrays, ball_00000_xi0=arrays["ball_00000_xi0"] + shift)
        meta["checksum"]["hexdigest"] = _checksum(edited, meta)
        f = tmp_path / f"xi0-{shift}.npz"
        np.savez_compressed(f, metadata=np.array(json.dumps(meta)), **edited)
        if ok:
            back = CertifiedController.load(f)
            assert np.array_equal(back.balls[0].xi0, sc.dynamics.xi(back.balls[0].x0))
        else:
            with pytest.raises(ValueError, match="xi0 is not xi"):
                CertifiedController.load(f)
