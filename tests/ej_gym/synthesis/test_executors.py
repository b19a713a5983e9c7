"""ej_gym.synthesis.executors.cached_job: a job unpickled once per process and reused by its
token."""

from __future__ import annotations

import pickle
import uuid

from ej_gym.synthesis import executors
from ej_gym.synthesis.executors import WORKER_CACHE_SIZE, LocalExecutor, cached_job

BUILT: list[str] = []


class CountingJob:
    """A job whose unpickling goes through cached_job."""

    def __init__(self, state, token=None):
        self.state = state
        self.token = uuid.uuid4().hex if token is None else token
        BUILT.append(self.token)

    def __reduce__(self):
        return (cached_job, (self.token, pickle.dumps(self.state), CountingJob))

    def __call__(self, item):
        return (self.state, item)


def test_cached_job_builds_once_per_token_and_evicts_the_oldest(monkeypatch):
    monkeypatch.setattr(executors, "_WORKER_JOBS", {})
    BUILT.clear()
    job = CountingJob({"a": 1}, token="t0")
    BUILT.clear()
    first = pickle.loads(pickle.dumps(job))
    second = pickle.loads(pickle.dumps(job))
    assert first is second and first is not job and BUILT == ["t0"]
    assert first.state == {"a": 1} and first(3) == ({"a": 1}, 3)
    others = [CountingJob(k, token=f"t{k + 1}") for k in range(WORKER_CACHE_SIZE)]
    for other in others:
        pickle.loads(pickle.dumps(other))
    assert list(executors._WORKER_JOBS) == [o.token for o in others]  # t0 dropped, oldest first
    assert pickle.loads(pickle.dumps(job)) is not first  # rebuilt after eviction
    assert LocalExecutor().map(job, [1, 2]) == [({"a": 1}, 1), ({"a": 1}, 2)]


def test_the_comparison_job_uses_the_cache(monkeypatch, planar2r):
    from planners.compare.runner import RunJob

    monkeypatch.setattr(executors, "_WORKER_JOBS", {})
    job = RunJob(planar2r, {"plan_time": 1.0, "kinodynamic_time": 1.0, "per_link": True})
    a, b = (pickle.loads(pickle.dumps(job)) for _ in range(2))
    assert a is b and a.token == job.token and a.settings == job.settings
    assert list(executors._WORKER_JOBS) == [job.token]
