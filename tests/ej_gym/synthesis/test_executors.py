"""ej_gym.synthesis.executors: a job unpickled once per process and reused by its token, and a
process pool that survives a worker's death at any moment."""

from __future__ import annotations

import os
import pickle
import signal
import time
import uuid

import pytest

from ej_gym.synthesis import executors
from ej_gym.synthesis.executors import (
    WORKER_CACHE_SIZE,
    LocalExecutor,
    ProcessExecutor,
    cached_job,
)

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


def _pid(_item):
    return os.getpid()


def _kill_worker(ex: ProcessExecutor) -> None:
    """SIGKILL one worker of the executor's pool and wait until it is gone."""
    pid = ex.map(_pid, [0])[0]
    os.kill(pid, signal.SIGKILL)
    t0 = time.time()
    while time.time() - t0 < 30:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    time.sleep(0.5)  # the pool's manager thread notices the death and marks the pool broken


@pytest.mark.parametrize("collect", ["submit", "map"])
def test_a_worker_killed_between_rounds_is_replaced_when_the_next_round_starts(collect):
    """A worker that dies while nothing is in flight leaves a pool that refuses new items; the
    next round starts a new pool instead of failing, and its results are those of a fresh one."""
    with ProcessExecutor(2) as ex:
        assert ex.map(abs, [-1, -2]) == [1, 2]
        _kill_worker(ex)
        if collect == "submit":
            pending = ex.submit(abs, [-3, -4, -5])
            assert pending.result() == [3, 4, 5]
        else:
            assert ex.map(abs, [-3, -4, -5]) == [3, 4, 5]
        assert ex.restarts >= 1
        assert ex.map(abs, [-6]) == [6]


def test_a_worker_killed_with_a_round_in_flight_reruns_that_round():
    """Rounds submitted ahead survive a death found when the next round is submitted."""
    with ProcessExecutor(2) as ex:
        first = ex.submit(abs, [-1, -2])
        assert first.result() == [1, 2]
        ahead = ex.submit(time.sleep, [0.2, 0.2])
        _kill_worker(ex)
        nxt = ex.submit(abs, [-7])
        assert ahead.result() == [None, None]
        assert nxt.result() == [7]
        assert ex.restarts >= 1
