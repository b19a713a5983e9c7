"""The certificate figures (paper Figs. 4-6 style) render to non-empty images."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from ej_gym.certify import certify_rollout
from ej_gym.plotting.rollout_figures import certificate_figure, deviation_at
from ej_gym.scenario import load_scenario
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
