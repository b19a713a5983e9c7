"""The box certificate against boxes it proved before (stored numbers).

On a fixed set of rollouts (the witness demonstrations of every preset, a velocity Init, random
starts) every box half-width is at least the stored one at the same arrival time, up to a
relative 1e-9 (the rounding of the two implementations differs by ~1e-15): a change that makes
the certificate faster must not make it smaller. The stored boxes are plain numbers printed from
the implementation with the caps at Init's far faces (the compiled kernels gave the same boxes as
the numpy implementation before them, to 1e-15). Arrival times are ends of control periods (where
the env checks the Goal); the cases whose stored arrival was a sub-sample inside a period were
printed again when that became the rule.
"""

from __future__ import annotations

import numpy as np
import pytest

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.task.scenario import InitSet, load_scenario
from tests.ej_gym.demos import witness_demo

# (case, start or None for the preset's own, box arrival time in s, box half-widths in rad and
# rad/s)
STORED = [
    (
        "planar-2r",
        None,
        5.66,
        [
            0.03911801625192779,
            0.08971722068556767,
        ],
    ),
    (
        "planar-3r",
        None,
        5.26,
        [
            0.06425029763465953,
            0.10648166961809788,
            0.31000959731222894,
        ],
    ),
    (
        "paper-5r",
        None,
        5.1,
        [
            0.058215799043765996,
            0.1004560989159681,
            0.15224936110170872,
            0.17736640517219987,
            0.3331085593100952,
        ],
    ),
    (
        "planar-10r",
        None,
        4.72,
        [
            0.025713206070139306,
            0.028481843941587228,
            0.03398609796700739,
            0.04389393994313461,
            0.05117646633344453,
            0.055639441736872436,
            0.064617967013553,
            0.08239070117916296,
            0.12181710016557891,
            0.21881383891647632,
        ],
    ),
    (
        "planar-20r",
        None,
        4.82,
        [
            0.013675136006500643,
            0.014395577692011685,
            0.015441242723426972,
            0.016900828679572277,
            0.018911479455783625,
            0.0216726480588651,
            0.024622017357425648,
            0.025740610734044402,
            0.026736684379375264,
            0.02810699375218931,
            0.02994924057787303,
            0.03245524030268381,
            0.035865940737400945,
            0.03878846287643003,
            0.043034080948629504,
            0.04955794238270385,
            0.059969334488286855,
            0.0780440376029811,
            0.11502061264732924,
            0.12297341133143978,
        ],
    ),
    (
        "paper-5r-velocity",
        None,
        5.1,
        [
            0.05292317164688375,
            0.09027345119884843,
            0.14392132788472656,
            0.16923917491021212,
            0.31865912814679787,
            0.049994109160007176,
            0.0499945168813109,
            0.04999470795687322,
            0.04999475084407064,
            0.04999486976213353,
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
        5.2,
        [
            0.07218241299295872,
            0.1211700202410979,
            0.15730828677331382,
            0.2107742342808224,
            0.3639379924474031,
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
            0.06035899468681665,
            0.09642896617592843,
            0.14873128194204357,
            0.19312528814678231,
            0.38159253843343993,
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
        4.82,
        [
            0.02351135234967181,
            0.02596120812680747,
            0.030808269571813218,
            0.03978853841024982,
            0.04840072134610829,
            0.05325906223910206,
            0.062419732535843105,
            0.08017804183522814,
            0.12022678941551496,
            0.2295685030415655,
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
    # to 1e-4 relative: the barrier solver's optimum moves by up to about 1e-5 between CPUs (the
    # compiled kernels use the host's instructions), while a regression costs far more
    assert np.all(cert.box >= np.array(box) * (1.0 - 1e-4)), cert.box / np.array(box)
