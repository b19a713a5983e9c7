"""SynthesisConfig: the settings of a synthesis run as one frozen, checked value, equivalent to
synthesize's keywords; and the synthesis package keeps every name it exported."""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import numpy as np
import pytest

import ej_gym.synthesis as synthesis
from ej_gym.cli import witness_waypoints
from ej_gym.coverage import make_coverage
from ej_gym.demonstrators.protocol import WaypointDemonstrator
from ej_gym.synthesis import STRATEGIES, SynthesisConfig, executors, synthesize
from ej_gym.synthesis.config import CONFIG_FIELDS
from ej_gym.synthesis.executors import LocalExecutor
from ej_gym.synthesis.jobs import Job, JobItem, JobSpec
from ej_gym.task.scenario import InitSet, load_scenario

# every name ej_gym.synthesis exported when it was one module, and the constants others import
EXPORTED = (
    "CELL_ORDERS", "COVERAGE_METHODS", "RESUME_KEYS", "STAGES", "STOP_REASONS", "STRATEGIES",
    "DemonstrationRecord", "SynthesisReport", "VerificationResult", "describe_demonstrator",
    "inscribed_halfwidths", "sample_covered_states", "synthesize", "verify_controller",
)  # fmt: skip


@pytest.fixture(scope="module")
def small():
    planar = load_scenario("planar-2r")
    c = planar.init.center
    return planar.replace(init=InitSet(q_low=c - 0.05, q_high=c + 0.05))


class Flaky:
    """The witness demonstrator, refusing about a third of the starts (seeded by the job)."""

    def __init__(self, scenario):
        self.inner = WaypointDemonstrator(scenario, witness_waypoints(scenario))
        self.last_failure = None

    def demonstrate(self, x0, rng):
        if rng.random() < 0.35:
            self.last_failure = "refused on purpose"
            return None
        return self.inner.demonstrate(x0, rng)


def test_the_package_keeps_every_exported_name():
    for name in (*EXPORTED, "SynthesisConfig"):
        assert hasattr(synthesis, name), name
        assert name in synthesis.__all__, name
    assert synthesis.STRATEGIES[0] == SynthesisConfig().strategy == "boxes"


def test_fields_are_synthesize_keywords_with_the_same_defaults():
    params = inspect.signature(synthesize).parameters
    for f in dataclasses.fields(SynthesisConfig):
        assert f.name in params, f.name
        assert params[f.name].kind is inspect.Parameter.KEYWORD_ONLY
        assert params[f.name].default == f.default, f.name
    assert CONFIG_FIELDS == tuple(f.name for f in dataclasses.fields(SynthesisConfig))
    # what synthesize takes that is not a setting: the objects the run works with
    others = set(params) - set(CONFIG_FIELDS)
    assert others == {
        "scenario", "demonstrator", "config", "executor", "coverage", "checkpoint", "resume",
    }  # fmt: skip


def test_a_config_is_frozen_hashable_and_replace_checks():
    cfg = SynthesisConfig(max_demonstrations=5, seed=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3
    assert hash(cfg) == hash(SynthesisConfig(max_demonstrations=5, seed=2))
    assert cfg == SynthesisConfig(max_demonstrations=5, seed=2) != SynthesisConfig()
    other = cfg.replace(seed=7)
    assert other.seed == 7 and cfg.seed == 2 and other.max_demonstrations == 5
    with pytest.raises(ValueError, match="SynthesisConfig: seed must be an integer >= 0"):
        cfg.replace(seed=-1)
    with pytest.raises(TypeError):
        cfg.replace(no_such_field=1)


def test_values_are_normalised():
    cfg = SynthesisConfig(
        target_coverage=np.float32(0.5), max_demonstrations=np.int64(3), seed=np.int32(4),
        workers=np.int16(2), refine=np.bool_(True), checkpoint_every=1, per_link=1,
        reuse_paths=np.bool_(True), recount_share=np.float32(0.25),
    )  # fmt: skip
    assert type(cfg.target_coverage) is float and cfg.target_coverage == 0.5
    assert type(cfg.max_demonstrations) is int and cfg.max_demonstrations == 3
    assert type(cfg.seed) is int and type(cfg.workers) is int
    assert cfg.refine is True and cfg.per_link is True and cfg.reuse_paths is True
    assert type(cfg.checkpoint_every) is float
    assert type(cfg.recount_share) is float and cfg.recount_share == 0.25


BAD = [
    ("target_coverage", 0.0),
    ("target_coverage", 1.5),
    ("target_coverage", float("nan")),
    ("target_coverage", "high"),
    ("max_demonstrations", -1),
    ("max_demonstrations", 2.5),
    ("max_demonstrations", True),
    ("time_limit", -1.0),
    ("time_limit", float("inf")),
    ("time_limit", "60"),
    ("seed", -1),
    ("seed", 1.0),
    ("workers", 0),
    ("workers", 1.5),
    ("samples_per_period", 0),
    ("estimate_samples", 0),
    ("estimate_every", 0),
    ("final_estimate_samples", 0),
    ("strategy", "grid"),
    ("cell_order", "random"),
    ("max_splits", 0),
    ("max_failed_splits", 0),
    ("checkpoint_every", -1.0),
    ("checkpoint_every", float("nan")),
    ("refine", "yes"),
    ("refine_candidates", 0),
    ("reuse_paths", "yes"),
    ("reuse_paths", 1),
    ("flush", -0.1),
    ("flush", 1.5),
    ("flush", float("nan")),
    ("flush", True),
    ("recount_share", 1.0),
    ("recount_share", -0.1),
    ("recount_share", float("nan")),
    ("recount_share", True),
    ("recount_share", "0.1"),
]


@pytest.mark.parametrize(("field", "value"), BAD)
def test_a_bad_value_is_refused_naming_its_field(field, value):
    with pytest.raises(ValueError, match=rf"^SynthesisConfig: {field} ") as info:
        SynthesisConfig(**{field: value})
    assert repr(value) in str(info.value) or str(value) in str(info.value)


def test_synthesize_names_the_field_as_before(small):
    dem = Flaky(small)
    for field, value in BAD[::3]:
        with pytest.raises(ValueError, match=rf"^synthesize: {field} "):
            synthesize(small, dem, **{field: value})
    with pytest.raises(ValueError, match="unbounded"):
        SynthesisConfig(max_demonstrations=None)
    assert SynthesisConfig(max_demonstrations=None, time_limit=5).time_limit == 5


def test_a_setting_given_twice_is_refused(small):
    dem = Flaky(small)
    cfg = SynthesisConfig(max_demonstrations=1)
    with pytest.raises(ValueError, match="seed given together with config"):
        synthesize(small, dem, config=cfg, seed=0)  # even at its default
    with pytest.raises(ValueError, match="max_demonstrations, seed given together"):
        synthesize(small, dem, config=cfg, seed=1, max_demonstrations=1)
    with pytest.raises(ValueError, match="config must be a SynthesisConfig"):
        synthesize(small, dem, config={"seed": 1})
    # config=None is the keyword way
    _, report = synthesize(small, dem, config=None, max_demonstrations=1, estimate_samples=50,
                           final_estimate_samples=50)  # fmt: skip
    assert report.n_demonstrations == 1


def _records(report):
    drop = {"elapsed", "times"}
    return [{k: v for k, v in r.to_dict().items() if k not in drop} for r in report.records]


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_config_and_keywords_give_the_same_run(small, strategy):
    """The same settings as keywords or as a config: the same controller, records (failures
    included) and settings; the run's objects (executor, coverage) are keywords in both."""
    settings = dict(max_demonstrations=6, seed=1, estimate_samples=200, estimate_every=2,
                    final_estimate_samples=300, strategy=strategy, workers=2,
                    max_splits=3)  # fmt: skip
    method = synthesis.COVERAGE_METHODS[strategy]
    ctrl_kw, rep_kw = synthesize(small, Flaky(small), coverage=make_coverage(method, small),
                                 **settings)  # fmt: skip
    with LocalExecutor() as ex:
        ctrl_cfg, rep_cfg = synthesize(
            small, Flaky(small), config=SynthesisConfig(**settings), executor=ex,
            coverage=make_coverage(method, small),
        )  # fmt: skip
    assert rep_kw.n_failures > 0 and rep_kw.n_successes > 0  # both paths exercised
    assert ctrl_cfg == ctrl_kw and len(ctrl_kw) == rep_kw.n_successes
    for a, b in zip(ctrl_cfg.balls, ctrl_kw.balls, strict=True):
        np.testing.assert_array_equal(a.v, b.v)
        np.testing.assert_array_equal(a.box, b.box)
    assert _records(rep_cfg) == _records(rep_kw)
    assert rep_cfg.settings == rep_kw.settings
    assert rep_cfg.certified_fraction == rep_kw.certified_fraction
    assert rep_cfg.estimated == rep_kw.estimated


def test_a_job_is_unpickled_once_per_worker(monkeypatch, small):
    """The synthesis job goes through the executors' per-process cache: unpickled once per
    token, and the copy computes what the original does."""
    monkeypatch.setattr(executors, "_WORKER_JOBS", {})
    dem = WaypointDemonstrator(small, witness_waypoints(small))
    job = Job(JobSpec(small, dem, per_link=False, samples_per_period=8))
    a, b = (pickle.loads(pickle.dumps(job)) for _ in range(2))
    assert a is b and a is not job and a.token == job.token
    assert list(executors._WORKER_JOBS) == [job.token]
    x0 = small.initial_state(small.init.center)
    item = JobItem(0, np.asarray(small.init.center), x0, 0)
    mine, theirs = job(item), a(item)
    assert mine.ball is not None and theirs.ball is not None
    np.testing.assert_array_equal(mine.ball.v, theirs.ball.v)
    assert mine.certificate == theirs.certificate
