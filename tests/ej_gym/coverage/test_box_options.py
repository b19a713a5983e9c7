"""The box coverage's settings dataclass (ej_gym.coverage.box_options): every keyword
``BoxCoverage`` took before the options existed is still a keyword, a keyword and the same field
in ``options=`` make the same coverage, a keyword overrides the options, and a bad setting is
an error naming it."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ej_gym.coverage.box_options import BoxCoverageOptions
from ej_gym.coverage.boxes import BoxCoverage
from ej_gym.coverage.registry import make_coverage

FORMER_KEYWORDS = (
    "max_boxes max_pieces single_cross min_gain max_credits dust deep_boxes deep_nodes "
    "deep_per_add deep_new_share deep_work_per_add deep_growth deep_threads"
).split()

OTHER = {
    "max_boxes": 500,
    "max_pieces": 10,
    "single_cross": False,
    "min_gain": 0.25,
    "max_credits": 2,
    "dust": 1e-6,
    "deep_boxes": 7,
    "deep_nodes": 20,
    "deep_per_add": 3,
    "deep_new_share": 0.5,
    "deep_work_per_add": 1000.0,
    "deep_growth": 2.0,
    "deep_threads": 1,
}


def test_every_former_keyword_is_a_setting_and_lands_where_it_did(planar2r):
    assert sorted(f.name for f in dataclasses.fields(BoxCoverageOptions)) == sorted(FORMER_KEYWORDS)
    by_keyword = make_coverage("boxes", planar2r, **OTHER)
    by_options = BoxCoverage(planar2r, options=BoxCoverageOptions(**OTHER))
    assert by_keyword.options == by_options.options == BoxCoverageOptions(**OTHER)
    for name, value in OTHER.items():
        assert getattr(by_keyword, name) == value, name
        assert getattr(by_options, name) == value, name


def test_defaults_are_resolved_from_the_dimensions(planar2r):
    cov = BoxCoverage(planar2r)
    assert cov.options == BoxCoverageOptions()
    assert cov.max_credits == 4 and cov.deep_nodes == 300 and cov.deep_per_add == 32
    assert cov.deep_work_per_add == math.inf and cov.deep_growth == 1.0
    assert cov.single_cross is True and cov.min_gain == 0.0 and cov.deep_boxes == 0  # few dims
    assert cov.max_boxes >= 1 and cov.deep_threads >= 1


def test_a_keyword_overrides_the_options_and_bad_settings_name_themselves(planar2r):
    options = BoxCoverageOptions(max_credits=3, deep_nodes=50)
    cov = BoxCoverage(planar2r, options=options, max_credits=1)
    assert (cov.max_credits, cov.deep_nodes) == (1, 50)
    assert options.max_credits == 3
    with pytest.raises(TypeError, match="max_cells"):
        BoxCoverage(planar2r, max_cells=10)
    with pytest.raises(TypeError, match="options must be a BoxCoverageOptions"):
        BoxCoverage(planar2r, options={"max_credits": 2})  # type: ignore[arg-type]
    for name, bad in (
        ("min_gain", 1.0),
        ("dust", math.nan),
        ("max_boxes", 0),
        ("deep_threads", True),
        ("deep_new_share", 1.5),
        ("deep_work_per_add", 0.0),
        ("deep_growth", math.inf),
    ):
        with pytest.raises(ValueError, match=name):
            BoxCoverageOptions(**{name: bad})
