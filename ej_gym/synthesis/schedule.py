"""The adaptive count schedule of a synthesis run (``adaptive_counts``): between rounds it spends
the run's time on chunks of recounts or deeper counts of the box coverage, or on more
demonstrations, by the certified fraction each kind of work gained per second of wall time
lately (the policy: :class:`CountSchedule`).

Every chunk made is a :class:`CountEvent`, recorded in the report
(``SynthesisReport.schedule["events"]``) with the number of records when it was made. The chunks
change the coverage that later rounds are proposed from, and their timing depends on the
machine, so a resumed run makes the recorded chunks again at the same points
(:func:`recorded_events`), whatever its own setting, and replays what was demonstrated; after
the recorded records it decides anew. Every count is a proven lower bound like any deep count
(``docs/theory.md#deep-counts``): the schedule decides only what is counted when.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

__all__ = [
    "CHUNK_SECONDS",
    "COUNT_KINDS",
    "DEEPER_NODES",
    "DEEPER_SHARE",
    "DEMO_WINDOW",
    "FIRST_WAIT",
    "MAX_WAIT",
    "CountEvent",
    "CountSchedule",
    "recorded_events",
]

COUNT_KINDS: tuple[str, ...] = ("deeper", "recount")
"""The kinds of counts the schedule makes, in the order they are first tried."""

DEEPER_NODES = 3000
"""Nodes of each deeper count (ten times the deep counts' default)."""

DEEPER_SHARE = 1e-6
"""The least slab share of each deeper count (the deep counts' is ``1e-4``)."""

CHUNK_SECONDS = 1.0
"""The wall time each chunk of counts is sized for, s."""

DEMO_WINDOW = 30.0
"""The demonstrations' rate is measured over the latest rounds spanning this much wall time, s."""

FIRST_WAIT = 20.0
"""Demonstration time before a kind of counts is first tried, and after a burst that won, s."""

MAX_WAIT = 60.0
"""The most demonstration time between two tries of a kind of counts, s (or a tenth of the
run's demonstration time when that is longer)."""

_FIRST_CHUNK = {"deeper": 16, "recount": 256}  # counts in a kind's first chunk
_CHUNK_RANGE = (4, 4096)  # least and most counts in a chunk


@dataclasses.dataclass(frozen=True)
class CountEvent:
    """One chunk of counts made between two rounds.

    Attributes:
        after: the records of the run when it was made (it came after that many
            demonstrations were added, before the next round's).
        kind: one of :data:`COUNT_KINDS`.
        asked: the boxes asked for (``k`` of the call).
        made: the boxes counted.
        seconds: its wall time, s.
        certified_before, certified_after: the certified fraction before and after it.
    """

    after: int
    kind: str
    asked: int
    made: int
    seconds: float
    certified_before: float
    certified_after: float

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any) -> CountEvent:
        """The event of :meth:`to_dict`.

        Raises:
            ValueError: not such a dict (the message says what is wrong).
        """
        if not isinstance(data, dict):
            raise ValueError(f"a count event must be a dict, got {type(data).__name__}")
        try:
            ev = cls(
                after=int(data["after"]), kind=str(data["kind"]), asked=int(data["asked"]),
                made=int(data["made"]), seconds=float(data["seconds"]),
                certified_before=float(data["certified_before"]),
                certified_after=float(data["certified_after"]),
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"a count event lacks or has a bad field ({exc})") from None
        if ev.kind not in COUNT_KINDS or ev.after < 0 or ev.asked < 0 or ev.made < 0:
            raise ValueError(f"a count event has a bad kind or count: {data!r}")
        return ev


def recorded_events(report: Any) -> list[CountEvent]:
    """The count events recorded in a report (a
    :class:`~ej_gym.synthesis.report.SynthesisReport` or its ``to_dict()``; one written before
    the schedule existed has none), in order.

    Raises:
        ValueError: a damaged schedule (the message says what is wrong).
    """
    if isinstance(report, dict):
        schedule = report.get("schedule")
    else:
        schedule = getattr(report, "schedule", None)
    if schedule is None:
        return []
    events = schedule.get("events") if isinstance(schedule, dict) else None
    if not isinstance(events, list):
        raise ValueError("synthesize: resume: the report's schedule has no list of events")
    out = [CountEvent.from_dict(e) for e in events]
    if any(b.after < a.after for a, b in itertools.pairwise(out)):
        raise ValueError("synthesize: resume: the report's count events are out of order")
    return out


@dataclasses.dataclass
class _Kind:
    """What the schedule knows of one kind of counts."""

    rate: float | None = None  # certified fraction per second of its last chunk
    next_try: float = FIRST_WAIT  # demonstration time at which it is tried again, s
    wait: float = FIRST_WAIT  # the wait after its last try that lost, s
    chunk: int = 16  # counts in its next chunk
    chunks: int = 0
    counts: int = 0
    seconds: float = 0.0
    gain: float = 0.0


class CountSchedule:
    """The adaptive schedule's state and policy. It is told what happened
    (:meth:`observe_round`, :meth:`observe_chunk`) and says what to do next (:meth:`next_chunk`);
    the times are the run's wall clock, s, given by the caller, so the policy is a pure function
    of what it is told.

    The kinds of work:

    - ``"demonstrate"``: the rounds, with the deep counts each ball brings
      (:meth:`~ej_gym.coverage.boxes.BoxCoverage.add`, made beside the workers). Its rate is the
      certified fraction gained over the wall time between rounds, over the latest
      :data:`DEMO_WINDOW` seconds of rounds not interrupted by counts.
    - ``"deeper"``: a chunk of :meth:`~ej_gym.coverage.boxes.BoxCoverage.count_deeper` (the boxes
      with the most volume not proven covered, counted with :data:`DEEPER_NODES` nodes and slabs
      down to :data:`DEEPER_SHARE` of the box).
    - ``"recount"``: a chunk of :meth:`~ej_gym.coverage.boxes.BoxCoverage.recount` (the
      deep-counted boxes that certified boxes met since their last count).

    A chunk's rate is its own gain over its wall time. A kind of counts whose last chunk gained
    more per second than the demonstrations do now gets the next chunk too (a burst, one chunk
    between two rounds, so the workers' rounds keep being added); otherwise each kind is tried
    again once the demonstrations have run for its wait: twice the last wait after a try that
    lost (at most :data:`MAX_WAIT` seconds, or a tenth of the run's demonstration time when that
    is longer), :data:`FIRST_WAIT` after a burst that won, and at least four times the burst's
    own length, so that counts that prove little take a small share of the run. Chunks are sized
    to take about :data:`CHUNK_SECONDS` each.

    Args:
        kinds: the kinds of counts it may choose (default :data:`COUNT_KINDS`).
    """

    def __init__(self, kinds: tuple[str, ...] = COUNT_KINDS) -> None:
        for kind in kinds:
            if kind not in COUNT_KINDS:
                raise ValueError(f"CountSchedule: unknown kind {kind!r}; known: {COUNT_KINDS}")
        self.kinds = {k: _Kind(chunk=_FIRST_CHUNK[k]) for k in kinds}
        self.demo_time = 0.0  # wall time of the rounds, chunks left out, s
        self.demo_gain = 0.0
        self._steps: list[tuple[float, float]] = []  # (seconds, gain) between rounds
        self._last: tuple[float, float] | None = None  # (time, fraction) of the last round
        self._burst: str | None = None  # the kind whose last chunk won
        self._burst_seconds = 0.0

    def observe_round(self, now: float, fraction: float) -> None:
        """A round was added at wall time ``now`` with the certified fraction ``fraction``
        after it. The step since the previous round counts for the demonstrations' rate unless
        a chunk was made in between."""
        if self._last is not None:
            dt, df = now - self._last[0], fraction - self._last[1]
            if dt > 0.0:
                self._steps.append((dt, df))
                self.demo_time += dt
                self.demo_gain += df
                while len(self._steps) > 1 and sum(t for t, _ in self._steps[1:]) >= DEMO_WINDOW:
                    self._steps.pop(0)
        self._last = (now, fraction)

    def demo_rate(self) -> float | None:
        """The demonstrations' certified fraction per second over the latest rounds (None
        until rounds spanning a sixth of :data:`DEMO_WINDOW` were seen)."""
        span = sum(t for t, _ in self._steps)
        if span < DEMO_WINDOW / 6.0:
            return None
        return sum(g for _, g in self._steps) / span

    def next_chunk(self) -> tuple[str, int] | None:
        """``(kind, k)``: the chunk of counts to make now, or None (demonstrate): the kind of
        the burst in progress, else the kind whose wait is over that was tried longest ago."""
        rate = self.demo_rate()
        if rate is None:
            return None
        if self._burst is not None:
            return self._burst, self.kinds[self._burst].chunk
        due = [k for k, s in self.kinds.items() if self.demo_time >= s.next_try]
        if not due:
            return None
        kind = min(due, key=lambda k: self.kinds[k].next_try)
        return kind, self.kinds[kind].chunk

    def observe_chunk(self, kind: str, asked: int, made: int, seconds: float, gain: float) -> None:
        """A chunk of ``kind`` was made: ``made`` of the ``asked`` boxes counted in ``seconds``
        of wall time, the certified fraction up by ``gain``. It goes on with the burst while
        the chunk's rate beats the demonstrations', else sets the kind's next try."""
        s = self.kinds[kind]
        s.chunks += 1
        s.counts += made
        s.seconds += seconds
        s.gain += gain
        self._last = None  # the next round's step is not the demonstrations' alone
        rate = gain / seconds if seconds > 0.0 else (math.inf if gain > 0.0 else 0.0)
        s.rate = rate
        if seconds > 0.0 and made > 0:
            low, high = _CHUNK_RANGE
            s.chunk = int(min(high, max(low, round(asked * CHUNK_SECONDS / seconds))))
        demos = self.demo_rate()
        won = made > 0 and gain > 0.0 and (demos is None or rate > demos)
        if won:
            self._burst = kind
            self._burst_seconds += seconds
            return
        cap = max(MAX_WAIT, 0.1 * self.demo_time)
        if self._burst == kind:  # a burst that won ends
            s.wait = FIRST_WAIT
            wait = max(s.wait, 4.0 * self._burst_seconds)
        else:  # a try that lost
            s.wait = min(cap, 2.0 * s.wait)
            wait = max(s.wait, 4.0 * seconds)
        s.next_try = self.demo_time + min(cap, wait)
        self._burst, self._burst_seconds = None, 0.0

    def summary(self) -> dict[str, Any]:
        """Per kind of work, the seconds spent and the certified fraction gained (and, for the
        counts, the chunks and the boxes counted): ``{"demonstrate": {...}, "deeper": {...},
        ...}`` (plain values)."""
        out: dict[str, Any] = {
            "demonstrate": {"seconds": self.demo_time, "gain": self.demo_gain},
        }
        for kind, s in self.kinds.items():
            out[kind] = {
                "chunks": s.chunks, "counts": s.counts, "seconds": s.seconds, "gain": s.gain,
            }  # fmt: skip
        return out
