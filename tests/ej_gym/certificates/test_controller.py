"""CertifiedController: covers / select / replay, the save/load format and its rejections."""

from __future__ import annotations

import json
import re
import zipfile

import numpy as np
import pytest

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import (
    FORMAT,
    VERSION,
    CertifiedController,
    ReplayPolicy,
    _checksum,
    exact_actions,
)
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.envs import ElasticArmEnv
from ej_gym.model.linear import LinearDesign
from ej_gym.task.scenario import DesignSpec, load_scenario
from tests.ej_gym.demos import witness_demo


def _kind(meta, ball, kind):
    """The metadata of ball ``ball``'s set of ``kind`` (None when it has none)."""
    return next((s for s in meta["balls"][ball]["sets"] if s["kind"] == kind), None)


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-5r")


@pytest.fixture(scope="module")
def demo(sc):
    return witness_demo(sc)


@pytest.fixture(scope="module")
def cert(sc, demo):
    x0, v = demo
    c = certify_rollout(sc, x0, v, per_link=True)
    assert c.valid and 0.07 < c.delta < 0.085 and c.deltas is not None
    return c


@pytest.fixture(scope="module")
def cert2(sc):
    """A second valid demonstration, from a shifted start inside Init."""
    start = sc.init.center + 0.4 * sc.init.half_widths * np.array([1, -1, 1, -1, 1])
    x0, v = witness_demo(sc, start)
    c = certify_rollout(sc, x0, v)
    assert c.valid
    return c


@pytest.fixture(scope="module")
def env(sc):
    e = ElasticArmEnv(sc, simulation="exact")
    yield e
    e.close()


def _ctl(sc, *certs):
    return CertifiedController.from_certificates(sc, certs)


def _sample_rest_in_ball(sc, ball, rng, size, *, boundary=False):
    """Rest states ``q = q0 + dq`` with ``psi = sqrt(sum P_i11 dq_i^2) <= delta`` (uniform in the
    ellipsoid, or at 0.999 delta on its boundary)."""
    n = sc.n_links
    p11 = sc.design.P[:, 0, 0]
    z = rng.standard_normal((size, n))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    r = np.full(size, 0.999) if boundary else rng.uniform(size=size) ** (1.0 / n)
    dq = ball.delta * r[:, None] * z / np.sqrt(p11)
    q = ball.x0[:n] + dq
    xi = np.zeros((size, 4 * n))
    xi[:, :n] = q
    assert np.all(sc.design.psi(xi, ball.xi0) <= ball.delta)
    return sc.rest_state(q)


# -- construction and validation ----------------------------------------------------------------


def test_basic_attributes(sc, cert):
    ctl = _ctl(sc, cert)
    assert ctl.scenario is sc and ctl.design == sc.design
    assert isinstance(ctl.balls, tuple) and len(ctl.balls) == len(ctl) == 1
    ball = ctl.balls[0]
    assert isinstance(ball, CertifiedBall)
    assert ball.v.shape == (sc.max_steps, sc.n_links) and ball.dt == sc.control_period
    assert ball.delta == cert.delta and np.array_equal(ball.deltas, cert.deltas)
    with pytest.raises((AttributeError, TypeError)):
        ball.delta = 1.0  # frozen record
    with pytest.raises(ValueError):
        ball.v[0, 0] = 0.0  # read-only arrays


def test_from_certificates_skips_invalid_and_checks_design(sc, demo, cert):
    x0, v = demo
    invalid = certify_rollout(sc, x0, np.zeros_like(v))  # stays at rest outside the goal
    assert not invalid.valid
    ctl = CertifiedController.from_certificates(sc, [invalid, cert])
    assert len(ctl) == 1
    other = LinearDesign.lqr(sc.n_links, alpha=0.3)
    with pytest.raises(ValueError, match="design"):
        CertifiedController.from_certificates(sc, [cert], design=other)
    with pytest.raises(ValueError, match="not a Certificate"):
        CertifiedController.from_certificates(sc, [cert.ball()])


def test_rejects_v_that_needs_clipping(sc, cert):
    ball = cert.ball()
    big = CertifiedBall.from_radii(ball.x0, ball.xi0, ball.delta, None, ball.v * 3.0, ball.dt)
    assert np.max(np.abs(big.v) / sc.action_scale) > 1
    ctl = _ctl(sc, cert)
    with pytest.raises(ValueError, match=r"ball 1: .*\|action\|.* > 1"):
        ctl.add(big)
    assert len(ctl) == 1
    with pytest.raises(ValueError, match=r"ball 0: .*would clip"):
        CertifiedController(sc, balls=[big])
    # exactly at the bound is fine
    edge_v = ball.v.copy()
    edge_v[0] = sc.action_scale
    CertifiedController(
        sc, balls=[CertifiedBall.from_radii(ball.x0, ball.xi0, 0.01, None, edge_v, ball.dt)]
    )


def test_add_validates_ball(sc, cert):
    ball = cert.ball()
    ctl = CertifiedController(sc)
    with pytest.raises(ValueError, match="control period"):
        ctl.add(CertifiedBall.from_radii(ball.x0, ball.xi0, ball.delta, None, ball.v, 0.01))
    with pytest.raises(ValueError, match="xi0"):
        ctl.add(
            CertifiedBall.from_radii(ball.x0, ball.xi0 + 0.01, ball.delta, None, ball.v, ball.dt)
        )
    with pytest.raises(ValueError, match="no initial state other than x0"):
        ctl.add(CertifiedBall.from_radii(ball.x0, ball.xi0, 0.0, None, ball.v, ball.dt))
    sc2 = load_scenario("planar-2r")
    with pytest.raises(ValueError, match="links"):
        CertifiedController(sc2).add(ball)
    with pytest.raises(ValueError, match="CertifiedBall"):
        ctl.add("ball")
    assert len(ctl) == 0


def test_merge(sc, cert, cert2):
    a, b = _ctl(sc, cert), _ctl(sc, cert2)
    a.merge(b)
    assert len(a) == 2 and a.balls[1] is b.balls[0]
    with pytest.raises(ValueError, match="scenario mismatch"):
        a.merge(CertifiedController(load_scenario("planar-2r")))
    other = CertifiedController(sc, LinearDesign.lqr(sc.n_links, alpha=0.3))
    with pytest.raises(ValueError, match="design mismatch"):
        a.merge(other)
    assert len(a) == 2


# -- covers / select / policy -------------------------------------------------------------------


def test_covers_and_select(sc, cert, cert2):
    ctl = _ctl(sc, cert, cert2)
    b0, b1 = ctl.balls
    assert ctl.covers(b0.x0) is True and ctl.select(b0.x0) == 0
    assert ctl.select(b1.x0) == 1
    corner = sc.rest_state(sc.init.q_low)
    assert ctl.covers(corner) is False and ctl.select(corner) is None
    with pytest.raises(ValueError, match="not covered"):
        ctl.policy(corner)
    batch = np.stack([b0.x0, corner, b1.x0])
    assert ctl.covers(batch).tolist() == [True, False, True]
    assert ctl.select(batch).tolist() == [0, -1, 1]
    assert ctl.covers(batch.reshape(1, 3, -1)).shape == (1, 3)
    # margins agree with the balls' own margin and the choice is the largest margin
    m = ctl.margins(batch)
    xi = sc.dynamics.xi(batch)
    assert m[0, 0] == pytest.approx(b0.margin_xi(xi[0], sc.design))
    assert m[1].tolist() == [-np.inf, -np.inf]
    # empty controller covers nothing
    empty = CertifiedController(sc)
    assert empty.covers(b0.x0) is False and empty.select(b0.x0) is None
    assert empty.select(batch).tolist() == [-1, -1, -1]


def test_select_prefers_largest_margin(sc, cert, cert2):
    ctl = _ctl(sc, cert, cert2)
    rng = np.random.default_rng(3)
    xs = np.concatenate(
        [_sample_rest_in_ball(sc, b, rng, 200) for b in ctl.balls]
        + [sc.rest_state(sc.init.sample(rng, 200).q)]
    )
    idx = ctl.select(xs)
    m = ctl.margins(xs)
    covered = np.isfinite(m).any(axis=1)
    assert np.array_equal(idx >= 0, covered) and np.array_equal(ctl.covers(xs), covered)
    assert np.all(m[covered, idx[covered]] == m[covered].max(axis=1))
    xi = sc.dynamics.xi(xs)
    inside = np.stack([b.contains_xi(xi, sc.design) for b in ctl.balls], axis=1)
    assert np.array_equal(covered, inside.any(axis=1))


def test_per_link_set_is_covered(sc, cert):
    """States outside the single ball but inside the per-link box are covered (and selected)."""
    ctl = _ctl(sc, cert)
    ball = ctl.balls[0]
    n = sc.n_links
    p11 = sc.design.P[:, 0, 0]
    q = ball.x0[:n] + 0.999 * ball.deltas / np.sqrt(p11)
    x = sc.rest_state(q)
    xi = sc.dynamics.xi(x)
    assert sc.design.psi(xi, ball.xi0) > ball.delta  # outside the single ball
    assert ctl.covers(x) and ctl.select(x) == 0


def test_replay_policy(sc, cert, env):
    ctl = _ctl(sc, cert)
    ball = ctl.balls[0]
    pol = ctl.policy(ball.x0)
    assert isinstance(pol, ReplayPolicy) and pol.ball_index == 0 and pol.ball is ball
    assert pol.steps == ball.v.shape[0]
    assert np.all(np.abs(pol.actions) <= 1.0)
    assert np.allclose(pol.actions * sc.action_scale, ball.v, rtol=1e-15, atol=1e-12)
    # the applied v is the certified one up to one rounding unit
    assert np.max(np.abs(pol.actions * sc.action_scale - ball.v)) <= np.max(np.spacing(ball.v))
    assert np.array_equal(pol.action(3), pol.actions[3])
    # call interface: internal counter, or an explicit step
    assert np.array_equal(pol(None), pol.actions[0]) and np.array_equal(pol(None), pol.actions[1])
    assert np.array_equal(pol(None, 7), pol.actions[7])
    pol.reset()
    assert np.array_equal(pol(None), pol.actions[0])
    # after the signal: the hold action -K0 q_end / scale, where q_end is the nominal's end
    hold = pol.action(pol.steps + 10)
    q_end = cert.nominal_xi[-1, : sc.n_links]
    assert np.allclose(hold, -sc.design.K[:, 0] * q_end / sc.action_scale, atol=1e-12)
    assert np.array_equal(ctl.hold_action(0), hold)
    with pytest.raises(ValueError):
        pol.action(-1)
    with pytest.raises(ValueError, match="out of range"):
        ctl.policy_for_ball(5)


def test_exact_actions_reproduce_env_inputs(sc):
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (1000, sc.n_links))
    v = a * sc.action_scale  # what the env applies (and reports as info["v"])
    b = exact_actions(v, sc.action_scale)
    assert np.array_equal(b * sc.action_scale, v) and np.all(np.abs(b) <= 1)
    edge = np.array([sc.action_scale, -sc.action_scale])
    assert np.array_equal(exact_actions(edge, sc.action_scale), [[1.0] * 5, [-1.0] * 5])


def test_replay_from_random_covered_states_always_succeeds(sc, cert, env):
    """50 random rest states inside the certified ball (plus 10 near its boundary, 10 at corners
    of the per-link box): the replay reaches the goal without collision every time."""
    ctl = _ctl(sc, cert)
    ball = ctl.balls[0]
    rng = np.random.default_rng(12345)
    n = sc.n_links
    corners = rng.choice([-1.0, 1.0], (10, n)) * 0.999 * ball.deltas / np.sqrt(sc.design.P[:, 0, 0])
    xs = np.concatenate(
        [
            _sample_rest_in_ball(sc, ball, rng, 50),
            _sample_rest_in_ball(sc, ball, rng, 10, boundary=True),
            sc.rest_state(ball.x0[:n] + corners),
        ]
    )
    assert np.all(ctl.covers(xs))
    for x in xs:
        res = ctl.run(env, x)
        assert res.reached_goal and not res.collided, res
        assert 0 < res.steps <= sc.max_steps
    # the nominal itself
    reached, collided, steps, total = ctl.run(env, ball.x0)
    assert steps == 254
    assert reached and not collided and total > 0


def test_run_rejects_other_env_and_uncovered(sc, cert, env):
    ctl = _ctl(sc, cert)
    other = ElasticArmEnv("planar-2r")
    with pytest.raises(ValueError, match="scenario"):
        ctl.run(other, ctl.balls[0].x0)
    other.close()
    with pytest.raises(ValueError, match="not covered"):
        ctl.run(env, sc.rest_state(sc.init.q_high))


# -- files --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved(sc, cert, cert2, tmp_path_factory):
    ctl = _ctl(sc, cert, cert2)
    path = ctl.save(tmp_path_factory.mktemp("ctl") / "controller.npz")
    return ctl, path


def _rewrite(src, dst, edit_meta=None, edit_arrays=None, fix_checksum=False):
    with np.load(src, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        arrays = {k: data[k] for k in data.files if k != "metadata"}
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    if fix_checksum:
        meta["checksum"]["hexdigest"] = _checksum(arrays, meta)
    np.savez_compressed(dst, metadata=np.array(json.dumps(meta)), **arrays)
    return dst


def test_save_load_round_trip(sc, saved, tmp_path):
    ctl, path = saved
    assert path.suffix == ".npz" and path.exists()
    back = CertifiedController.load(path)
    assert back == ctl and back.scenario == sc and back.design == ctl.design
    for a, b in zip(back.balls, ctl.balls, strict=True):
        assert np.array_equal(a.v, b.v) and np.array_equal(a.x0, b.x0) and a.delta == b.delta
        assert (a.deltas is None) == (b.deltas is None)
    with_sc = CertifiedController.load(path, scenario=sc, design=sc.design)
    assert with_sc.scenario is sc and with_sc == ctl
    # the suffix is added when missing; an empty controller round-trips too
    p2 = CertifiedController(sc).save(tmp_path / "empty")
    assert p2.name == "empty.npz" and len(CertifiedController.load(p2, sc)) == 0
    # the documented layout
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        assert sorted(data.files) == sorted(
            ["metadata"] + [f"ball_{i:05d}_{k}" for i in range(2) for k in ("x0", "xi0", "v")]
        )
    assert meta["format"] == FORMAT == "ej-gym-controller" and meta["version"] == VERSION == 4
    assert meta["scenario"]["fingerprint"] == sc.fingerprint()
    assert meta["design"]["fingerprint"] == sc.design.fingerprint()
    assert _kind(meta, 0, "links")["deltas"] == ctl.balls[0].deltas.tolist()
    assert _kind(meta, 1, "links") is None and meta["balls"][0]["dt"] == sc.control_period
    assert [s["kind"] for s in meta["balls"][0]["sets"]] == [s.kind for s in ctl.balls[0].sets]
    assert meta["checksum"]["algorithm"] == "sha256" and len(meta["checksum"]["hexdigest"]) == 64


def test_uncompressed_file_loads_alike_and_is_checked_alike(sc, saved, tmp_path):
    """``save(compress=False)`` (checkpoints) writes the same arrays undeflated: larger, the same
    controller on load, and a file with an edited byte of an array is rejected cleanly, naming
    the file."""
    ctl, path = saved
    raw = ctl.save(tmp_path / "raw.npz", compress=False)
    assert raw.stat().st_size > path.stat().st_size
    back = CertifiedController.load(raw, scenario=sc)
    assert back == ctl
    for a, b in zip(back.balls, ctl.balls, strict=True):
        assert np.array_equal(a.v, b.v) and np.array_equal(a.x0, b.x0)
    with np.load(raw, allow_pickle=False) as data:
        v = data["ball_00000_v"]
    needle = v.tobytes()[:16]
    data = bytearray(raw.read_bytes())
    at = data.find(needle)
    assert at > 0  # stored as is: the array's bytes are in the file
    data[at + 3] ^= 0x01
    bad = tmp_path / "edited.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=rf"^{re.escape(str(bad))}: "):
        CertifiedController.load(bad)


def test_load_rejects_flipped_bytes(saved, tmp_path):
    _, path = saved
    raw = bytearray(path.read_bytes())
    rng = np.random.default_rng(0)
    for trial in range(8):
        bad = bytearray(raw)
        pos = rng.integers(40, len(raw) - 40, size=3)
        for p in pos:
            bad[p] ^= 0xFF
        f = tmp_path / f"flip{trial}.npz"
        f.write_bytes(bytes(bad))
        with pytest.raises(ValueError, match=rf"^{re.escape(str(f))}: "):
            CertifiedController.load(f)


def test_load_rejects_truncated_and_garbage(saved, tmp_path):
    _, path = saved
    raw = path.read_bytes()
    for frac in (0.0, 0.1, 0.5, 0.9, 0.999):
        f = tmp_path / f"trunc{frac}.npz"
        f.write_bytes(raw[: int(len(raw) * frac)])
        with pytest.raises(
            ValueError, match=rf"^{re.escape(str(f))}: .*not a readable controller file"
        ):
            CertifiedController.load(f)
    f = tmp_path / "garbage.npz"
    f.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(ValueError, match="not a readable controller file"):
        CertifiedController.load(f)
    f = tmp_path / "other.npz"
    np.savez(f, x=np.zeros(3))
    with pytest.raises(ValueError, match="no 'metadata' entry"):
        CertifiedController.load(f)
    f = tmp_path / "nojson.npz"
    np.savez(f, metadata=np.array("{not json"))
    with pytest.raises(ValueError, match="not valid JSON"):
        CertifiedController.load(f)
    with pytest.raises(FileNotFoundError):
        CertifiedController.load(tmp_path / "missing.npz")


def test_load_rejects_wrong_format_and_version(saved, tmp_path):
    _, path = saved

    def version(m):
        m["version"] = 5

    def fmt(m):
        m["format"] = "something-else"

    f = _rewrite(path, tmp_path / "v5.npz", version, fix_checksum=True)
    with pytest.raises(
        ValueError, match=rf"^{re.escape(str(f))}: unsupported controller file version 5"
    ):
        CertifiedController.load(f)
    f = _rewrite(path, tmp_path / "fmt.npz", fmt, fix_checksum=True)
    with pytest.raises(ValueError, match="not an ej-gym controller file"):
        CertifiedController.load(f)


def test_load_rejects_edits_by_checksum(saved, tmp_path):
    _, path = saved

    def bigger(m):
        _kind(m, 0, "ball")["delta"] *= 2.0

    def nudge(arrays):
        arrays["ball_00000_v"] = arrays["ball_00000_v"] + 1e-9

    for i, kw in enumerate([{"edit_meta": bigger}, {"edit_arrays": nudge}]):
        f = _rewrite(path, tmp_path / f"edit{i}.npz", **kw)
        with pytest.raises(ValueError, match=rf"^{re.escape(str(f))}: checksum mismatch"):
            CertifiedController.load(f)


def test_load_rejects_inconsistent_design_fingerprint(saved, tmp_path):
    _, path = saved

    def swap(m):
        other = LinearDesign.lqr(5, alpha=0.3)
        m["design"]["dict"] = other.to_dict()

    f = _rewrite(path, tmp_path / "design.npz", swap, fix_checksum=True)
    with pytest.raises(ValueError, match="does not reproduce its fingerprint"):
        CertifiedController.load(f)


def test_load_rejects_other_scenario_and_design(sc, saved):
    _, path = saved
    with pytest.raises(
        ValueError, match=rf"^{re.escape(str(path))}: scenario mismatch: .*'paper-5r'.*planar-2r"
    ):
        CertifiedController.load(path, scenario=load_scenario("planar-2r"))
    spec = sc.design_spec.to_dict()
    spec["alpha"] = 0.4
    other = sc.replace(design_spec=DesignSpec.from_dict(spec))
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: design mismatch"):
        CertifiedController.load(path, scenario=other)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: design mismatch"):
        CertifiedController.load(path, design=LinearDesign.lqr(5, alpha=0.3))


def test_load_error_is_not_a_zipfile_traceback(saved, tmp_path):
    _, path = saved
    f = tmp_path / "cut.npz"
    f.write_bytes(path.read_bytes()[:-30])
    with pytest.raises(ValueError) as info:
        CertifiedController.load(f)
    assert not isinstance(info.value, zipfile.BadZipFile)
    assert info.value.__cause__ is None and info.value.__suppress_context__


def test_boxes_round_trip_and_version_1_files_still_load(sc, saved, tmp_path):
    ctl, path = saved
    assert all(b.box is not None for b in ctl.balls)
    back = CertifiedController.load(path)
    for a, b in zip(back.balls, ctl.balls, strict=True):
        np.testing.assert_array_equal(a.box, b.box)

    def as_version(version):
        def edit(m):
            m["version"] = version
            for ball in m["balls"]:
                one = {s["kind"]: s for s in ball.pop("sets")}
                ball["delta"] = one["ball"]["delta"] if "ball" in one else 0.0
                ball["deltas"] = one["links"]["deltas"] if "links" in one else None
                if version >= 2:
                    ball["box"] = one["box"]["box"] if "box" in one else None

        return edit

    def as_version_3(m):
        m["version"] = 3
        for ball in m["balls"]:
            for one in ball["sets"]:
                for key in ("arrival", "samples_per_period", "epsilon", "off_slice"):
                    one.pop(key, None)

    v3 = CertifiedController.load(
        _rewrite(path, tmp_path / "v3.npz", as_version_3, fix_checksum=True), recertify=True
    )  # without a stored arrival the checker tries every period, and proves the same sets
    assert [[s.to_fields()["box" if s.kind == "box" else "delta" if s.kind == "ball" else
             "deltas"] for s in b.sets] for b in v3.balls] == [
        [s.to_fields()["box" if s.kind == "box" else "delta" if s.kind == "ball" else "deltas"]
         for s in b.sets] for b in ctl.balls]  # fmt: skip
    old = _rewrite(path, tmp_path / "v1.npz", as_version(1), fix_checksum=True)
    v1 = CertifiedController.load(old)
    assert len(v1) == len(ctl) and all(b.box is None for b in v1.balls)
    assert [b.delta for b in v1.balls] == [b.delta for b in ctl.balls]
    v2 = CertifiedController.load(
        _rewrite(path, tmp_path / "v2.npz", as_version(2), fix_checksum=True)
    )
    assert len(v2) == len(ctl) and all(
        np.array_equal(a.box, b.box) and a.delta == b.delta
        for a, b in zip(v2.balls, ctl.balls, strict=True)
    )


def test_recertify_rejects_inflated_radii_and_edited_signals(sc, saved, tmp_path):
    """A file edited consistently (checksum recomputed) loads, but fails the proof check, naming
    the ball and the row; the untouched file passes (and recertifies with the prover)."""
    ctl, path = saved
    assert CertifiedController.load(path, recertify=True) == ctl
    assert ctl.recertify() == []

    def inflate_box(m):
        box = _kind(m, 1, "box")
        box["box"] = [1.05 * h for h in box["box"]]

    def inflate_delta(m):
        _kind(m, 0, "ball")["delta"] *= 1.01

    for name, kind, edit in (("box", "box", inflate_box), ("delta", "ball", inflate_delta)):
        f = _rewrite(path, tmp_path / f"{name}.npz", edit, fix_checksum=True)
        CertifiedController.load(f)  # the checksum alone does not notice
        ball = 1 if name == "box" else 0
        with pytest.raises(ValueError, match=rf"ball {ball} is not proven: set \d \({kind}\)"):
            CertifiedController.load(f, recertify=True)
        assert CertifiedController.load(f).recertify()[0][1].startswith(f"stored {name}")

    def edit_signal(arrays):
        arrays["ball_00001_v"] = arrays["ball_00001_v"] * 1.2

    f = _rewrite(path, tmp_path / "signal.npz", edit_arrays=edit_signal, fix_checksum=True)
    edited = CertifiedController.load(f)
    bad = edited.recertify()
    assert [i for i, _ in bad] == [1]
    assert [i for i, _ in edited.check()] == [1]
