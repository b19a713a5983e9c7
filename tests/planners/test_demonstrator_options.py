"""The demonstrators' settings dataclasses (planners.demonstrator_options): every keyword the
constructors took before the options existed is still a keyword (the names are a public
contract), a keyword and the same field in ``options=`` make the same demonstrator, a keyword
overrides the options, and an unknown setting is a TypeError naming it."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("ompl", reason="the planners extra (OMPL) is not installed")

from ej_gym.demonstrators import make
from planners.demonstrator_options import (
    KinodynamicDemonstratorOptions,
    OMPLDemonstratorOptions,
    SteeringDemonstratorOptions,
)
from planners.kinodynamic import SteeringDemonstrator
from planners.ompl_control import KinodynamicDemonstrator
from planners.ompl_geometric import OMPLDemonstrator

# The keyword parameters of each constructor before the options dataclasses (besides scenario).
GEOMETRIC_KEYWORDS = (
    "planner time_limit inflation goal_samples simplify seed_offset shortcut_iterations goal_depth "
    "ik_candidates goal_pool timing spline_refinements max_slowdowns joint_bounds planner_options "
    "check_substeps attempts optimize certify certify_samples"
).split()
STEERING_KEYWORDS = (
    "planner time_limit inflation attempt_time goal_samples goal_depth goal_pool attempts "
    "metric_time sample_fractions max_jerk speed_fraction max_segment_time substeps shortcut "
    "retime split_time smoothing_iterations lever_weighted lever_floor planner_options "
    "seed_offset certify certify_samples"
).split()
CONTROL_KEYWORDS = (
    "time_limit control_duration planner inflation goal_depth goal_samples basin settle_time "
    "settle_tries goal_bias derivative_bounds jerk_scale derivative_weight control_fraction "
    "time_dimension time_weight propagation_substeps check_substeps seed_offset control "
    "servo_bandwidth settle_substeps certify certify_samples"
).split()

# A valid value other than the default for every setting
OTHER = {
    "planner": "RRT",
    "time_limit": 0.75,
    "inflation": (0.1, 0.05),
    "goal_samples": 7,
    "simplify": False,
    "seed_offset": 3,
    "shortcut_iterations": 50,
    "goal_depth": 0.3,
    "ik_candidates": 64,
    "goal_pool": 128,
    "timing": "rest_to_rest",
    "spline_refinements": 2,
    "max_slowdowns": 1,
    "planner_options": {"Range": 0.5},
    "check_substeps": 4,
    "attempts": 2,
    "optimize": True,
    "certify": False,
    "certify_samples": 4,
    "attempt_time": 0.2,
    "metric_time": 0.4,
    "sample_fractions": (0.2, 0.05, 0.0),
    "max_jerk": 50.0,
    "speed_fraction": 0.8,
    "max_segment_time": 2.0,
    "substeps": 4,
    "shortcut": False,
    "retime": False,
    "split_time": 0.5,
    "smoothing_iterations": 10,
    "lever_weighted": False,
    "lever_floor": 0.5,
    "control_duration": (2, 5),
    "basin": 0.4,
    "settle_time": 1.5,
    "settle_tries": 2,
    "goal_bias": 0.1,
    "derivative_bounds": (1.5, 1.5, 1.5),
    "jerk_scale": 30.0,
    "derivative_weight": 0.3,
    "control_fraction": 0.5,
    "time_dimension": False,
    "time_weight": 0.25,
    "propagation_substeps": 2,
    "control": "v",
    "servo_bandwidth": 6.0,
    "settle_substeps": 3,
}

KINODYNAMIC = KinodynamicDemonstratorOptions

CASES = [
    (OMPLDemonstrator, OMPLDemonstratorOptions, GEOMETRIC_KEYWORDS),
    (SteeringDemonstrator, SteeringDemonstratorOptions, STEERING_KEYWORDS),
    (KinodynamicDemonstrator, KinodynamicDemonstratorOptions, CONTROL_KEYWORDS),
]


@pytest.mark.parametrize(
    ("cls", "kind", "keywords"), CASES, ids=lambda c: getattr(c, "__name__", "")
)
def test_every_former_keyword_is_a_setting_and_lands_where_it_did(planar2r, cls, kind, keywords):
    fields = [f.name for f in dataclasses.fields(kind)]
    assert sorted(fields) == sorted(keywords)
    other = {**OTHER, "planner": "EST", "inflation": 0.05} if kind is KINODYNAMIC else OTHER
    settings = {name: other[name] for name in keywords if name in other}
    by_keyword = cls(planar2r, **settings)
    by_options = cls(planar2r, options=kind(**settings))
    assert by_keyword.options == by_options.options
    for name, value in settings.items():
        assert getattr(by_keyword.options, name) == value, name
        if name in ("planner", "time_limit", "goal_samples", "certify", "seed_offset", "control"):
            assert getattr(by_keyword, name) == value, name
    # defaults: the options' defaults, unchanged
    assert cls(planar2r).options == kind()


def test_geometric_positional_arguments_keep_their_order(planar2r):
    d = OMPLDemonstrator(planar2r, "RRT", 0.5, 0.06, 4, False, 2)
    assert (d.planner, d.time_limit, d.inflations, d.goal_samples, d.simplify, d.seed_offset) == (
        "RRT",
        0.5,
        (0.06,),
        4,
        False,
        2,
    )
    s = SteeringDemonstrator(planar2r, "RRT", 2.0, 0.05)
    assert (s.planner, s.time_limit, s.inflations) == ("RRT", 2.0, (0.05,))
    assert KinodynamicDemonstrator(planar2r, 3.0).time_limit == 3.0


def test_a_keyword_overrides_the_options_and_bad_settings_name_themselves(planar2r):
    options = OMPLDemonstratorOptions(time_limit=2.0, goal_samples=5)
    d = OMPLDemonstrator(planar2r, options=options, goal_samples=9)
    assert (d.time_limit, d.goal_samples) == (2.0, 9)
    assert options.goal_samples == 5  # the options are not changed
    with pytest.raises(TypeError, match="unknown setting 'goal_sample'"):
        OMPLDemonstrator(planar2r, goal_sample=3)
    with pytest.raises(TypeError, match="options must be a SteeringDemonstratorOptions"):
        SteeringDemonstrator(planar2r, options=OMPLDemonstratorOptions())
    with pytest.raises(ValueError, match="goal_depth"):
        KinodynamicDemonstratorOptions(goal_depth=1.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.time_limit = 3.0  # type: ignore[misc]


def test_the_registry_forwards_keywords_and_options(planar2r):
    d = make("rrtconnect", planar2r, time_limit=2.0, inflation=0.06, certify=False)
    assert isinstance(d, OMPLDemonstrator)
    assert (d.planner, d.time_limit, d.inflations, d.certify) == ("RRTConnect", 2.0, (0.06,), False)
    s = make("kinodynamic", planar2r, options=SteeringDemonstratorOptions(attempts=1))
    assert isinstance(s, SteeringDemonstrator) and s.attempts == 1
