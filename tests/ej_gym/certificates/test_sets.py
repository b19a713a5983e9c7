"""Certified sets: the built-in kinds' fields and volumes, and a new kind added in this file
only, used by the controller (covers, select, save, load, recertify), both coverages and the
plane margin the figures draw."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import pytest

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.rollout import certify_rollout
from ej_gym.certificates.sets import (
    SET_KINDS,
    InitSliceBox,
    PerLinkBall,
    RadiusBall,
    register_set_kind,
    set_from_fields,
)
from ej_gym.certificates.sets.base import check_unknown, vector_field
from ej_gym.coverage import make_coverage
from ej_gym.task.scenario import load_scenario
from tests.ej_gym.demos import witness_demo


class HalfBox(InitSliceBox):
    """A toy kind: the box of half the half-widths a certificate proves (so a sound subset),
    stored under its own kind name and field."""

    kind: ClassVar[str] = "half-box"

    def to_fields(self) -> dict[str, Any]:
        return {"half": self.half_widths.tolist()}

    @classmethod
    def from_fields(cls, data: Mapping[str, Any]) -> HalfBox:
        check_unknown(data, {"half"}, "HalfBox")
        return cls(vector_field(data, "half", "HalfBox"))

    def proven_by(self, certificate: Any) -> str | None:
        if certificate.box is None or np.any(self.half_widths > 0.5 * certificate.box):
            return "the half box exceeds half the recomputed box"
        return None


register_set_kind(HalfBox)


@pytest.fixture(scope="module")
def planar():
    return load_scenario("planar-2r")


@pytest.fixture(scope="module")
def cert(planar):
    x0, v = witness_demo(planar)
    return certify_rollout(planar, x0, v, per_link=True)


def test_fields_round_trip_and_bad_fields_are_refused():
    for s in (RadiusBall(0.25), PerLinkBall([0.1, 0.2]), InitSliceBox([0.1, 0.0, 0.3])):
        back = set_from_fields({"kind": s.kind, **s.to_fields()})
        assert type(back) is type(s) and back == s and hash(back) == hash(s)
    with pytest.raises(ValueError, match=r"RadiusBall\.delta: must be finite and >= 0"):
        set_from_fields({"kind": "ball", "delta": -1.0})
    with pytest.raises(ValueError, match=r"RadiusBall\.delta: must be a number"):
        set_from_fields({"kind": "ball", "delta": "0.1"})
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['deltas'\]"):
        set_from_fields({"kind": "ball", "delta": 0.1, "deltas": [1.0]})
    with pytest.raises(ValueError, match=r"did you mean 'ball'"):
        set_from_fields({"kind": "bal", "delta": 0.1})
    with pytest.raises(ValueError, match="lacks its 'kind'"):
        set_from_fields({"delta": 0.1})
    with pytest.raises(ValueError, match=r"InitSliceBox\.box: must be a 1-D list"):
        InitSliceBox([[0.1]])
    with pytest.raises(ValueError, match=r"PerLinkBall\.deltas: must be \(N,\)"):
        CertifiedBall(np.zeros(8), np.zeros(8), np.zeros((3, 2)), 0.02, (PerLinkBall([1.0]),))


def test_slice_volumes_match_monte_carlo(planar, cert):
    """Each kind's Init-slice volume against the fraction of uniform samples of a box around it
    that its ``contains_xi`` accepts."""
    ball = cert.ball()
    design = planar.design
    rng = np.random.default_rng(3)
    for s in ball.sets:
        lo, hi = s.slice_hull(ball.xi0, design, 2)
        pts = rng.uniform(lo, hi, size=(200_000, 2))
        xi = np.concatenate([pts, np.zeros((pts.shape[0], 6))], axis=1)
        share = s.contains_xi(xi, ball.xi0, design).mean()
        mc = share * np.prod(hi - lo)
        assert s.slice_volume(ball.xi0, design, 2) == pytest.approx(mc, rel=0.02), s.kind


def test_a_new_kind_works_everywhere(planar, cert, tmp_path):
    assert SET_KINDS["half-box"] is HalfBox
    real = cert.ball()
    toy = real.with_sets([HalfBox(0.5 * real.box)])
    assert not toy.is_empty and repr(toy).startswith("CertifiedBall(box=")
    np.testing.assert_array_equal(toy.box, 0.5 * real.box)  # a subclass is still a box
    ctl = CertifiedController(planar, balls=[toy])
    centre = planar.initial_state(real.xi0[:2])
    inside = planar.initial_state(real.xi0[:2] + 0.45 * real.box)
    outside = planar.initial_state(real.xi0[:2] + 0.55 * real.box)
    assert ctl.covers(centre) and ctl.covers(inside) and not ctl.covers(outside)
    assert ctl.select(inside) == 0
    path = ctl.save(tmp_path / "toy.npz")
    back = CertifiedController.load(path, recertify=True)
    assert back == ctl and isinstance(back.balls[0].sets[0], HalfBox)
    assert back.recertify() == []
    greedy = CertifiedController(planar, balls=[real.with_sets([HalfBox(0.9 * real.box)])])
    assert greedy.recertify()[0][1] == "the half box exceeds half the recomputed box"
    # both coverages count the toy box's volume (its share of Init, exactly for the boxes)
    share = float(np.prod(real.box / (planar.init.q_high - planar.init.q_low)))
    boxes = make_coverage("boxes", planar, balls=[toy])
    assert boxes.certified_fraction() == pytest.approx(share, rel=1e-6)
    dyadic = make_coverage("dyadic", planar, balls=[toy])
    assert 0.0 < dyadic.certified_fraction() <= boxes.certified_fraction()
    # the margin a figure contours: positive inside, the same as margin_xi on the grid
    xs = real.xi0[0] + np.linspace(-0.6, 0.6, 7) * real.box[0]
    ys = real.xi0[1] + np.linspace(-0.6, 0.6, 5) * real.box[1]
    m = toy.margin_on_plane(planar.design, real.xi0, 0, 1, xs, ys)
    grid = np.zeros((5, 7, 8))
    grid[..., 0], grid[..., 1] = xs[None, :], ys[:, None]
    np.testing.assert_allclose(m, toy.margin_xi(grid, planar.design))
    assert (m > 0).sum() == 5 * 3  # |x| < half the box: 5 of the 7 columns, 3 of the 5 rows
