"""The certificate figures (paper Figs. 4-6 style) render to non-empty images."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.plotting.rollout_figures import certificate_figure, deviation_at
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.demos import witness_demo


@pytest.fixture(scope="module")
def certified():
    sc = load_scenario("paper-5r")
    x0, v = witness_demo(sc)
    return sc, certify_rollout(sc, x0, v)


def test_certificate_figure_saves_a_png(tmp_path, certified):
    sc, cert = certified
    fig = certificate_figure(sc, cert)
    path = tmp_path / "cert.png"
    fig.savefig(path, dpi=50)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert len(fig.axes) == 3


def test_displaced_arm_stays_inside_the_certified_tube(certified):
    """The drawn deviation respects the bound it illustrates: every joint of the displaced arm is
    within the tube radius of the nominal joint."""
    sc, cert = certified
    for t, link in [(cert.binding_time, max(cert.binding_link, 0)), (cert.arrival_time, -1)]:
        nominal, displaced, radii = deviation_at(sc, cert, t, link)
        gaps = np.linalg.norm(displaced[1:] - nominal[1:], axis=1)
        assert np.all(gaps <= radii + 1e-12)
        assert np.any(gaps > 0)


def test_invalid_certificate_figure(certified):
    sc, _ = certified
    x0 = sc.rest_state(sc.init.center)
    bad = certify_rollout(sc, x0, np.tile(sc.action_scale * np.ones(5), (sc.max_steps, 1)))
    assert not bad.valid
    fig = certificate_figure(sc, bad)
    assert len(fig.axes) == 3


def test_rollout_frames_are_large_and_state_the_certificate(certified):
    """The rollout animation's frames: at least 480 px, labelled with the certificate's own
    numbers (delta, the box half-widths, what binds)."""
    from ej_gym.plotting.animation import certificate_lines, rollout_frames

    sc, cert = certified
    lines = certificate_lines(cert)
    assert lines[0] == f"certified: delta = {cert.delta:.4g}"
    text = "\n".join(lines)
    assert f"binding: {cert.binding}" in text
    if cert.box is not None:
        assert f"max {float(np.max(cert.box)):.3g}" in text
        assert f"min {float(np.min(cert.box)):.3g}" in text
    frames = rollout_frames(sc, cert, n_frames=2)
    assert len(frames) == 2 and frames[0].shape == (480, 480, 3)
    plain = rollout_frames(sc, cert, n_frames=2, info=False)
    # the text panel changes the top-left corner only
    diff = np.any(frames[0] != plain[0], axis=-1)
    rows, cols = np.nonzero(diff)
    assert rows.size and rows.max() < 480 // 2 and cols.min() < 20


def test_certificate_lines_of_an_invalid_certificate(certified):
    import dataclasses

    from ej_gym.plotting.animation import certificate_lines

    _, cert = certified
    assert certificate_lines(dataclasses.replace(cert, valid=False)) == ["certificate: not valid"]


@pytest.mark.parametrize("name", ["paper-5r", "planar-10r"])
def test_margin_on_plane_matches_margin_xi(name):
    """The plane evaluation gives the ball's full margin on a grid, for synthetic balls with a
    single ball, per-link radii and a box, planes of two joints of one link or of two links."""
    from ej_gym.coverage import make_coverage, synthetic_ball
    from ej_gym.plotting.plane_margin import margin_on_plane

    sc = load_scenario(name)
    cov = make_coverage("boxes", sc)
    n = sc.n_links
    rng = np.random.default_rng(5)
    design = sc.design
    for trial in range(6):
        q = rng.uniform(sc.init.q_low, sc.init.q_high)
        box = None if trial % 3 == 0 else rng.uniform(0.05, 0.3, size=n)
        deltas = None if trial % 2 else rng.uniform(0.1, 0.4, size=n)
        ball = synthetic_ball(sc, q, float(rng.uniform(0.1, 0.5)), deltas, box=box)
        base = cov.to_xi(q + rng.normal(scale=0.01, size=n))  # near the ball: both sides show
        i, j = rng.choice(n, size=2, replace=False) if trial < 4 else (trial % n, n + trial % n)
        xs = np.linspace(base[i] - 0.5, base[i] + 0.5, 31)
        ys = np.linspace(base[j] - 0.5, base[j] + 0.5, 29)
        got = margin_on_plane(ball, design, base, int(i), int(j), xs, ys)
        xi = np.broadcast_to(base, (ys.size, xs.size, 4 * n)).copy()
        xi[..., i] = xs[None, :]
        xi[..., j] = ys[:, None]
        want = ball.margin_xi(xi, design)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        assert (want > 0).any() and (want < 0).any()


def test_nominal_paths_have_a_legend_and_the_right_plural():
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.demonstrators.waypoints import witness_demonstration
    from ej_gym.plotting.animation import plot_nominal_paths
    from ej_gym.task.scenario import load_scenario

    sc = load_scenario("planar-2r")
    ball = certify_rollout(sc, *witness_demonstration(sc)).ball()
    one = plot_nominal_paths(sc, [ball]).axes[0]
    assert one.get_title().endswith("paths of 1 certified nominal")
    labels = [t.get_text() for t in one.get_legend().get_texts()]
    assert labels[0].startswith("end-effector path") and "start" in labels and "Goal" in labels
    assert "obstacles" in labels and "the arm at the Init centre" in labels
    two = plot_nominal_paths(sc, [ball, ball]).axes[0]
    assert two.get_title().endswith("paths of 2 certified nominals")
