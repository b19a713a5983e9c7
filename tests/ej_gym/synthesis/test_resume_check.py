"""``--resume`` checks its checkpoint: a forged ball in the checkpointed controller is certified
afresh (or the resume refused), never carried forward into the resumed controller."""

from __future__ import annotations

import logging

import pytest

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.sets import RadiusBall
from ej_gym.demonstrators.registry import make
from ej_gym.synthesis import synthesize
from ej_gym.task.scenario import load_scenario


def test_a_forged_ball_is_recertified_on_resume(caplog):
    sc = load_scenario("planar-2r")
    demo = make("witness", sc)
    kw = {"target_coverage": 0.999, "seed": 3}
    part, report = synthesize(sc, demo, max_demonstrations=2, **kw)
    honest = part.balls[0]
    sets = [RadiusBall(s.delta * 1.5, s.proof) if isinstance(s, RadiusBall) else s
            for s in honest.sets]  # fmt: skip
    forged = CertifiedController(sc, part.design)
    forged.add(honest.with_sets(sets))
    for b in part.balls[1:]:
        forged.add(b)
    assert forged.check()[0][0] == 0  # the checker sees it
    with caplog.at_level(logging.WARNING, logger="ej_gym.synthesis.resume"):
        resumed, _ = synthesize(sc, demo, max_demonstrations=3, resume=(forged, report), **kw)
    assert "ball 0 of the checkpoint is not proven" in caplog.text
    assert resumed.balls[0].delta == pytest.approx(honest.delta, rel=1e-12)
    assert resumed.check() == []
    # a ball whose demonstration certifies nothing is refused, naming it
    dud = CertifiedBall(honest.x0, honest.xi0, honest.v * 0.0, honest.dt, honest.sets)
    broken = CertifiedController(sc, part.design, balls=[dud, *part.balls[1:]])
    with pytest.raises(ValueError, match="ball 0 of the checkpoint is not proven"):
        synthesize(sc, demo, max_demonstrations=3, resume=(broken, report), **kw)
