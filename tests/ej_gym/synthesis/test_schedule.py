"""The adaptive count schedule's policy (pure: a fake clock, made-up gains) and its events."""

from __future__ import annotations

import json
import types

import pytest

from ej_gym.synthesis.schedule import (
    CHUNK_SECONDS,
    COUNT_KINDS,
    DEMO_WINDOW,
    FIRST_WAIT,
    MAX_WAIT,
    CountEvent,
    CountSchedule,
    recorded_events,
)


def simulate(sched, total, demo_rate, chunk_gain, round_s=1.0, per_count_s=0.01):
    """Run ``sched`` for ``total`` s of fake wall time: rounds of ``round_s`` gaining
    ``demo_rate * round_s`` each, and between them the chunk the schedule asks for, taking
    ``per_count_s`` per box and gaining ``chunk_gain(kind, k, made_so_far)``. Returns the
    seconds spent per kind and the chunks made, in order."""
    now, fraction = 0.0, 0.0
    spent = dict.fromkeys(("demonstrate", *COUNT_KINDS), 0.0)
    made_so_far = dict.fromkeys(COUNT_KINDS, 0)
    chunks = []
    sched.observe_round(now, fraction)
    while now < total:
        now += round_s
        fraction += demo_rate * round_s
        spent["demonstrate"] += round_s
        sched.observe_round(now, fraction)
        choice = sched.next_chunk()
        if choice is None:
            continue
        kind, k = choice
        seconds = k * per_count_s
        gain = chunk_gain(kind, k, made_so_far[kind])
        made_so_far[kind] += k
        now += seconds
        fraction += gain
        spent[kind] += seconds
        chunks.append((kind, k, gain))
        sched.observe_chunk(kind, k, k, seconds, gain)
    return spent, chunks


def test_no_counts_before_the_demonstrations_rate_is_known_and_the_first_wait():
    sched = CountSchedule()
    assert sched.next_chunk() is None
    t = 0.0
    for _ in range(int(FIRST_WAIT) - 1):  # rounds of 1 s: the rate is known, the wait not over
        sched.observe_round(t, 1e-3 * t)
        t += 1.0
        assert sched.next_chunk() is None
    assert sched.demo_rate() == pytest.approx(1e-3)
    sched.observe_round(t, 1e-3 * t)
    sched.observe_round(t + 1.0, 1e-3 * (t + 1.0))
    kind, k = sched.next_chunk()
    assert kind == COUNT_KINDS[0] and k > 0  # the kinds are first tried in order


def test_the_demonstrations_rate_is_over_the_latest_window_and_skips_steps_with_a_chunk():
    sched = CountSchedule()
    t, f = 0.0, 0.0
    for _ in range(100):  # 1e-3 per s for 100 s
        sched.observe_round(t, f)
        t, f = t + 1.0, f + 1e-3
    for _ in range(int(DEMO_WINDOW) + 2):  # then 1e-4 per s: the old rate has left the window
        sched.observe_round(t, f)
        t, f = t + 1.0, f + 1e-4
    assert sched.demo_rate() == pytest.approx(1e-4)
    before = sched.demo_time
    sched.observe_chunk("recount", 10, 10, 5.0, 0.0)  # a chunk: the next step is left out
    sched.observe_round(t + 50.0, f + 1.0)  # 50 s and a big gain, the chunk's time within
    assert sched.demo_time == before and sched.demo_rate() == pytest.approx(1e-4)
    sched.observe_round(t + 51.0, f + 1.0 + 1e-4)
    assert sched.demo_time == before + 1.0


def test_counts_that_gain_nothing_take_a_small_share_of_the_time():
    sched = CountSchedule()
    spent, chunks = simulate(sched, 3000.0, 1e-4, lambda kind, k, done: 0.0)
    counting = spent["deeper"] + spent["recount"]
    assert chunks and {c[0] for c in chunks} == set(COUNT_KINDS)  # both kinds were tried
    assert counting / (counting + spent["demonstrate"]) < 0.05
    # the waits grew: each kind's tries are at least MAX_WAIT of demonstrations apart late on
    late = [sched.kinds[k].wait for k in COUNT_KINDS]
    assert all(w >= MAX_WAIT for w in late)
    summary = sched.summary()
    # the demonstrations' time leaves out the step after each chunk (not theirs alone)
    assert summary["demonstrate"]["seconds"] == pytest.approx(spent["demonstrate"] - len(chunks))
    assert summary["deeper"]["gain"] == 0.0 and summary["recount"]["chunks"] > 0


def test_counts_that_beat_the_demonstrations_burst_until_they_stop_paying():
    """Recounts gain 100 times the demonstrations' rate for their first 20,000 boxes, nothing
    after: the schedule spends a burst on them, sized to CHUNK_SECONDS a chunk, one chunk
    between two rounds, and goes back to demonstrating once they stop paying."""
    rate = 1e-4

    def gain(kind, k, done):
        if kind != "recount":
            return 0.0
        paying = max(0, min(k, 20_000 - done))
        return 100 * rate * paying * 0.01  # 0.01 s a box

    sched = CountSchedule()
    spent, chunks = simulate(sched, 2000.0, rate, gain)
    recounts = [c for c in chunks if c[0] == "recount"]
    assert sum(k for _, k, _ in recounts) >= 20_000  # every paying box was recounted
    # after the first, the chunks are sized to about CHUNK_SECONDS of counts (0.01 s a box)
    assert {k for _, k, _ in recounts[1:]} == {round(CHUNK_SECONDS / 0.01)}
    # after the paying ones, few chunks: counting that gains nothing stays a small share
    i_last = max(i for i, c in enumerate(chunks) if c[2] > 0)
    wasted = sum(k * 0.01 for _, k, g in chunks[i_last + 1 :])
    assert wasted < 0.05 * spent["demonstrate"]
    assert sched.summary()["recount"]["gain"] == pytest.approx(100 * rate * 20_000 * 0.01)


def test_the_kind_tried_longest_ago_goes_first():
    sched = CountSchedule()
    _, chunks = simulate(sched, 400.0, 1e-4, lambda kind, k, done: 0.0)
    kinds = [c[0] for c in chunks]
    assert kinds[:4] == ["deeper", "recount", "deeper", "recount"]


def test_a_schedule_refuses_unknown_kinds():
    with pytest.raises(ValueError, match="unknown kind 'shallower'"):
        CountSchedule(("deeper", "shallower"))


def test_count_events_round_trip_and_bad_ones_are_named():
    ev = CountEvent(
        after=12, kind="deeper", asked=16, made=9, seconds=0.5, certified_before=0.25,
        certified_after=0.375,
    )  # fmt: skip
    assert CountEvent.from_dict(json.loads(json.dumps(ev.to_dict()))) == ev
    with pytest.raises(ValueError, match="must be a dict"):
        CountEvent.from_dict([1, 2])
    with pytest.raises(ValueError, match="lacks or has a bad field"):
        CountEvent.from_dict({k: v for k, v in ev.to_dict().items() if k != "made"})
    with pytest.raises(ValueError, match="bad kind or count"):
        CountEvent.from_dict({**ev.to_dict(), "kind": "shallower"})
    with pytest.raises(ValueError, match="bad kind or count"):
        CountEvent.from_dict({**ev.to_dict(), "after": -1})


def test_recorded_events_of_old_new_and_damaged_reports():
    a = CountEvent(3, "deeper", 16, 16, 0.1, 0.1, 0.2)
    b = CountEvent(5, "recount", 256, 40, 0.2, 0.2, 0.25)
    assert recorded_events({"settings": {}, "records": []}) == []  # before the schedule
    assert recorded_events({"schedule": None}) == []
    assert recorded_events({"schedule": {"events": [a.to_dict(), b.to_dict()]}}) == [a, b]
    # a report object (a checkpoint's) as well as its dict
    assert recorded_events(types.SimpleNamespace(schedule={"events": [a.to_dict()]})) == [a]
    assert recorded_events(types.SimpleNamespace(schedule=None)) == []
    with pytest.raises(ValueError, match="no list of events"):
        recorded_events({"schedule": {"events": "x"}})
    with pytest.raises(ValueError, match="out of order"):
        recorded_events({"schedule": {"events": [b.to_dict(), a.to_dict()]}})
