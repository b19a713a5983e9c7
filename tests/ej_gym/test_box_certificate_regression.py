"""The box certificate against boxes it proved before its compiled kernels.

On a fixed set of rollouts (the witness demonstrations of every preset, a velocity Init, random
starts) every box half-width is at least the stored one at the same arrival time, up to a
relative 1e-9 (the rounding of the two implementations differs by ~1e-15): a change that makes
the certificate faster must not make it smaller. The stored boxes are plain numbers printed from
the earlier implementation.
"""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certify import certify_rollout
from ej_gym.scenario import InitSet, load_scenario
from tests.ej_gym.demos import witness_demo

# (case, start or None for the preset's own, box arrival time in s, box half-widths in rad and
# rad/s)
STORED = [
    (
        "planar-2r",
        None,
        5.66,
        [0.03911809558336571, 0.08971710406279193],
    ),
    (
        "planar-3r",
        None,
        5.25,
        [0.0660317462610567, 0.10531816544800024, 0.3048084337988966],
    ),
    (
        "paper-5r",
        None,
        5.09,
        [
            0.05822678900877017,
            0.10044068071939001,
            0.1523114305829337,
            0.1780521007103141,
            0.3345222066784876,
        ],
    ),
    (
        "planar-10r",
        None,
        4.72,
        [
            0.02581526569717756,
            0.02851622072095421,
            0.03389403761737424,
            0.04351231899607568,
            0.05079584755636203,
            0.05577076656538485,
            0.06538689035371113,
            0.08413755815863168,
            0.12195753150369573,
            0.21538998470532547,
        ],
    ),
    (
        "planar-20r",
        None,
        4.82,
        [
            0.01318240585799089,
            0.01397500327659716,
            0.01511217622740677,
            0.01669987384398594,
            0.0189061317813261,
            0.02198597798800878,
            0.02495832665992824,
            0.02593691473397533,
            0.02714442649497461,
            0.02875651811951721,
            0.03088538232781808,
            0.0337340068871963,
            0.03755746218470407,
            0.03928835315633292,
            0.04215566712055277,
            0.04708858625687296,
            0.05538724444805976,
            0.07014515608938543,
            0.1006013586221657,
            0.18771022809406135,
        ],
    ),
    (
        "paper-5r-velocity",
        None,
        5.09,
        [
            0.04775048135149446,
            0.08023276728563065,
            0.13459116541248153,
            0.16194334392842163,
            0.3054812786909922,
            0.09998488146734755,
            0.09998749560507719,
            0.09998864805940726,
            0.09998888722763004,
            0.09998943949262538,
        ],
    ),
    (
        "paper-5r-random0",
        [
            -0.8643052498569127,
            0.1947242026384399,
            0.41063723260319845,
            0.26929722163862063,
            -0.14469708620768065,
        ],
        5.19,
        [
            0.0712790325618594,
            0.11901007345799483,
            0.1558377532289464,
            0.22386252926686806,
            0.3513510337442555,
        ],
    ),
    (
        "paper-5r-random1",
        [
            -0.7600619179290579,
            0.2916205192563336,
            0.08986945731853928,
            0.36074629084552867,
            -0.1290623840628773,
        ],
        5.16,
        [
            0.06037329997407884,
            0.09636982069751686,
            0.1487799440531396,
            0.19369145514390212,
            0.38197533591818505,
        ],
    ),
    (
        "planar-10r-random0",
        [
            -0.7673387986861318,
            0.12190302887281274,
            0.21048630408446378,
            0.03113723706586766,
            0.14533597635082698,
            0.08763948510684542,
            0.20694754761191253,
            0.01649984553380105,
            0.2604781336429341,
            0.13924633353441224,
        ],
        4.8100000000000005,
        [
            0.02364213877024919,
            0.02600797846401184,
            0.03069783240219864,
            0.03933368135266568,
            0.04771356711638827,
            0.05318806941723175,
            0.06317062087397776,
            0.08223254320601774,
            0.12433880036751037,
            0.2186764564849159,
        ],
    ),
]


def _scenario(case: str):
    if case == "paper-5r-velocity":
        sc = load_scenario("paper-5r")
        n = sc.n_links
        init = InitSet(sc.init.q_low, sc.init.q_high, -0.05 * np.ones(n), 0.05 * np.ones(n))
        return sc.replace(init=init, name=case)
    return load_scenario(case.split("-random")[0])


@pytest.mark.parametrize(("case", "start", "arrival", "box"), STORED, ids=[s[0] for s in STORED])
def test_box_is_not_smaller_than_stored(case, start, arrival, box):
    sc = _scenario(case)
    x0, v = witness_demo(sc, None if start is None else np.array(start))
    cert = certify_rollout(sc, x0, v)
    assert cert.box is not None
    assert cert.box_arrival_time == pytest.approx(arrival, abs=1e-9)
    assert np.all(cert.box >= np.array(box) * (1.0 - 1e-9)), cert.box / np.array(box)
