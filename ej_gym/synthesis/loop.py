"""The synthesis loop: :func:`synthesize` checks its arguments and runs rounds of
demonstrate-and-certify jobs until a stopping rule holds, with checkpoints, interrupts (SIGINT,
SIGTERM) and resuming."""

from __future__ import annotations

import collections
import inspect
import logging
import signal
import threading
import time
from collections.abc import Callable
from time import time as _wall_clock
from typing import Any

import numpy as np

from ej_gym.certificates.controller import CertifiedController
from ej_gym.coverage.base import Coverage
from ej_gym.coverage.boxes import BoxCoverage
from ej_gym.coverage.cell_proposals import CellStartPoints
from ej_gym.coverage.estimate import IncrementalEstimate
from ej_gym.coverage.proposals import propose_ahead
from ej_gym.demonstrators.protocol import Demonstrator
from ej_gym.synthesis.config import (
    AHEAD_SHARE,
    AHEAD_WINDOW,
    CONFIG_FIELDS,
    FINAL_CHUNK,
    FINAL_NODES,
    FINAL_SHARE,
    RECOUNT_CHUNK,
    REUSE_WINDOW,
    SynthesisConfig,
    config_for,
)
from ej_gym.synthesis.executors import Executor, LocalExecutor, Pending, make_executor, submit
from ej_gym.synthesis.jobs import (
    NOT_STARTED,
    Job,
    JobItem,
    JobResult,
    JobSpec,
    check_picklable,
)
from ej_gym.synthesis.progress import Progress
from ej_gym.synthesis.reach import InitCollisions, init_collisions
from ej_gym.synthesis.report import (
    STAGES,
    STOP_REASONS,
    DemonstrationRecord,
    SynthesisReport,
    run_settings,
)
from ej_gym.synthesis.resume import Replay
from ej_gym.synthesis.schedule import (
    CHUNK_SECONDS,
    DEEPER_NODES,
    DEEPER_SHARE,
    CountEvent,
    CountSchedule,
    recorded_events,
)
from ej_gym.synthesis.strategy import Proposal, coverage_for, start_points
from ej_gym.synthesis.warmup import WarmUp, start_warm_up
from ej_gym.task.scenario import Scenario

__all__ = ["Checkpoint", "Interrupt", "run_loop", "synthesize"]

_LOG = logging.getLogger(__name__)

Checkpoint = Callable[[CertifiedController, SynthesisReport], object]
"""``checkpoint(controller, report)``: called with the run so far (``stop_reason =
"running"``)."""


class Interrupt:
    """SIGINT and SIGTERM set :attr:`requested` instead of raising (main thread only) until
    :meth:`restore` puts the previous handlers back.

    Args:
        enabled: install the handlers (nothing is installed outside the main thread).
    """

    def __init__(self, enabled: bool) -> None:
        self.requested = False
        self._old: dict[int, Any] = {}
        if not enabled or threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._set)
            except (ValueError, OSError):  # pragma: no cover - not settable here
                pass

    def _set(self, signum: int, frame: Any) -> None:
        self.requested = True

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


class _Ready:
    """A :class:`~ej_gym.synthesis.executors.Pending` whose results are known (replayed)."""

    def __init__(self, results: list[JobResult]) -> None:
        self._results = results

    def result(self) -> list[JobResult]:
        return self._results

    def cancel(self) -> None:
        self._results = []


class _Round:
    """A round handed to the executor, its results not yet added."""

    def __init__(self, proposal: Proposal, items: list[JobItem], pending: Pending) -> None:
        self.proposal, self.items, self.pending = proposal, items, pending


class _Run:
    """One synthesis run's state: the controller, the coverage, the records and the stage
    totals, filled round by round (see the package docstring for the rounds)."""

    def __init__(
        self,
        scenario: Scenario,
        demonstrator: Any,
        config: SynthesisConfig,
        cov: Coverage,
        ex: Executor,
        batch: int,
        resume: tuple[CertifiedController, Any] | None,
    ) -> None:
        self.start_time = time.perf_counter()
        self.wall_start = _wall_clock()
        self.scenario = scenario
        self.config = config
        self.cov = cov
        self.ex = ex
        self.demonstrator = demonstrator
        self.batch = batch
        self.estimate = IncrementalEstimate(cov, config.estimate_samples, config.seed)
        self.ctrl = CertifiedController(scenario)
        refine_candidates = config.refine_candidates if config.refine else 0
        self.job = Job(
            JobSpec(scenario, demonstrator, config.per_link, config.samples_per_period,
                    refine_candidates)
        )  # fmt: skip
        self.settings = run_settings(
            scenario, demonstrator, config, init_dims=cov.dims,
            executor=getattr(ex, "name", type(ex).__name__), workers=batch,
        )  # fmt: skip
        self.replay: Replay | None = None
        self.recorded: list[CountEvent] = []  # the resumed run's chunks of counts, to make again
        if resume is not None:
            self.replay = Replay(resume, self.settings)
            self.recorded = recorded_events(resume[1])
            if self.recorded and self.recorded[-1].after > self.replay.n_records:
                raise ValueError(
                    "synthesize: resume: the report's count events go beyond its records"
                )
        self.starts = start_points(
            config.strategy, cov, cell_order=config.cell_order, max_splits=config.max_splits,
            max_failed_splits=config.max_failed_splits, flush=config.flush, seed=config.seed,
        )  # fmt: skip
        self.records: list[DemonstrationRecord] = []
        self.totals = dict.fromkeys((*STAGES, "executor"), 0.0)
        self.last_est: tuple[float, tuple[float, float]] | None = None
        self.est_balls = -1  # number of balls when last_est was computed
        self.round_no = 0
        # (delta, index, waypoints) of the latest certified planned demonstrations
        self.reusable: collections.deque[tuple[float, int, np.ndarray]] = collections.deque(
            maxlen=REUSE_WINDOW
        )
        self.final_recounts: dict[str, Any] | None = None
        # every certified state is collision-free: the colliding share of Init bounds the reach
        self.reach: InitCollisions = init_collisions(scenario, seed=config.seed)
        # whether a round dropped demonstrations not started by the deadline
        self.deadline_passed = False
        # the share of the time limit kept for final recounts: only with deep counts to make
        deep = isinstance(cov, BoxCoverage) and cov.deep_boxes > 0
        self.recount_share = config.recount_share if deep else 0.0
        # the adaptive schedule of counts between rounds: only with deep counts to make
        adaptive = deep and config.adaptive_counts and config.strategy == "boxes"
        self.schedule = CountSchedule() if adaptive else None
        self.events: list[CountEvent] = []  # the chunks of counts made, in order
        self.index = 0  # the index of the next demonstration handed to the executor
        self.pending: collections.deque[_Round] = collections.deque()  # rounds in flight
        self.lookahead = config.lookahead if config.strategy == "boxes" else 0
        self.ahead_rounds = 0  # the rounds proposed ahead of the rounds in flight
        self.warm_up_seconds = 0.0
        self.warm: WarmUp | None = None  # the warm-up units in flight on the workers
        self.first_round: float | None = None  # s since the start when the first round was handed

    def path_hint(self) -> np.ndarray | None:
        """The path offered to the round's demonstrations of odd index with ``reuse_paths``: of
        the latest :data:`REUSE_WINDOW` certified demonstrations that planned their path (not
        reused) and recorded its waypoints, the one with the largest radius (the latest of
        equals); None when there is none. It depends on the records alone, so a run and its
        resume offer the same paths."""
        if not self.reusable:
            return None
        best = max(self.reusable, key=lambda item: (item[0], item[1]))
        return best[2]

    def replayed(self) -> bool:
        """Whether every recorded demonstration of a resumed run has been replayed."""
        return self.replay is None or self.replay.done(len(self.records))

    def report(self, reason: str, samples: int) -> SynthesisReport:
        """The report of the run so far, its coverage estimated with ``samples`` samples."""
        cov = self.cov
        final = cov.report(samples, rng=self.config.seed)
        done = dict(self.settings)
        strategy = self.config.strategy
        cells = self.starts if isinstance(self.starts, CellStartPoints) else None
        done["cells_given_up"] = len(cells.given_up) if cells is not None else None
        done["boxes_given_up"] = final.get("n_given_up_boxes") if strategy == "boxes" else None
        done["executor_restarts"] = int(getattr(self.ex, "restarts", 0))
        return SynthesisReport(
            settings=done,
            records=tuple(self.records),
            stop_reason=reason,
            stop_message=STOP_REASONS.get(reason, "the run is in progress"),
            wall_time=time.perf_counter() - self.start_time,
            stage_times=dict(self.totals),
            certified_fraction=cov.certified_fraction(),
            estimated={
                "fraction": final["estimated_fraction"],
                "low": final["estimated_ci"][0],
                "high": final["estimated_ci"][1],
                "n_samples": final["estimated_n_samples"],
                "confidence": final["estimated_confidence"],
            },
            coverage=final,
            final_recounts=None if self.final_recounts is None else dict(self.final_recounts),
            init_collisions=self.reach.to_dict(),
            schedule=self.schedule_report(),
        )

    def schedule_report(self) -> dict[str, Any]:
        """The report's ``schedule``: how the run's rounds and counts went (see
        :class:`SynthesisReport`)."""
        kinds = self.schedule.summary() if self.schedule is not None else None
        return {
            "lookahead": self.lookahead,
            "ahead_rounds": self.ahead_rounds,
            "adaptive_counts": self.schedule is not None,
            "warm_up_seconds": self.warm_up_seconds,
            "first_round": self.first_round,
            "kinds": kinds,
            "events": [e.to_dict() for e in self.events],
        }

    def stop_reason(self) -> str | None:
        """The stopping rule that holds before the next round, or None."""
        cfg = self.config
        elapsed = time.perf_counter() - self.start_time
        if self.cov.certified_fraction() >= cfg.target_coverage:
            return "target"
        if cfg.max_demonstrations is not None and len(self.records) >= cfg.max_demonstrations:
            return "max_demonstrations"
        if cfg.time_limit is not None and self.replayed():
            if elapsed >= cfg.time_limit or self.deadline_passed:
                return "time_limit"  # never while replaying a resumed run's records
        return None

    def deadline(self) -> float | None:
        """The wall-clock time (``time.time()``, the clock every process shares) after which the
        round's jobs start no demonstration: the run's start plus ``time_limit``; None without a
        time limit and while a resumed run's records are replayed."""
        limit = self.config.time_limit
        if limit is None or not self.replayed():
            return None
        return self.wall_start + limit

    def submit_round(self, proposal: Proposal) -> _Round:
        """Hand the proposed points to the executor (the recorded ones of a resumed run are
        served from its records at once) and return the round in flight."""
        cfg, cov = self.config, self.cov
        first = self.index
        hint = self.path_hint() if cfg.reuse_paths else None
        # only the odd ones are offered a path: the even ones plan, so new paths keep coming
        deadline = self.deadline()
        items = [
            JobItem(first + j, p, cov.initial_state(p), cfg.seed,
                    hint if (first + j) % 2 else None, deadline)
            for j, p in enumerate(proposal.points)
        ]  # fmt: skip
        self.index += len(items)
        if self.first_round is None:
            self.first_round = time.perf_counter() - self.start_time
        pending: Pending
        if self.replay is not None and first < self.replay.n_records:
            pending = _Ready(self.replay.map(self.ex, self.job, items))
        else:
            pending = submit(self.ex, self.job, items)
        return _Round(proposal, items, pending)

    def fill(self) -> str | None:
        """Hand rounds to the executor until ``1 + lookahead`` are in flight: the first from the
        coverage as it is, the others proposed ahead of the rounds in flight (the strategy leaves
        their boxes out); a round proposed ahead that would not be full is not made (the loop
        adds the rounds in flight first). Returns the strategy's stop reason when it proposes
        nothing and no round is in flight, else None."""
        cfg = self.config
        max_demos = cfg.max_demonstrations
        while len(self.pending) <= self.lookahead:
            if self.deadline_passed or self.time_is_up():
                return None
            size = self.batch
            if max_demos is not None:
                size = min(size, max_demos - self.index)
            if size <= 0:
                return None
            if self.pending:
                if not self.ahead_pays():
                    return None
                proposal = propose_ahead(self.starts, size, [r.proposal for r in self.pending])
                if proposal is None:
                    return None
                self.ahead_rounds += 1
            else:
                proposal = self.starts.propose(size)
                if not proposal.points:
                    return self.starts.exhausted
            self.totals["propose"] += sum(proposal.times)
            self.pending.append(self.submit_round(proposal))
        return None

    def ahead_pays(self) -> bool:
        """Whether a round may be proposed ahead of the rounds in flight now: once the run has
        :data:`AHEAD_WINDOW` records, when the demonstrations in flight, at the certified
        fraction the latest ones gained each, would take at most :data:`AHEAD_SHARE` of what is
        left uncertified (a round proposed without their balls then mostly goes where the
        coverage would send it anyway). It depends on the records alone: runs stay
        deterministic."""
        n = len(self.records)
        if n < AHEAD_WINDOW:
            return False
        recs = self.records
        gain = (recs[-1].certified_fraction - recs[-AHEAD_WINDOW].certified_fraction) / (
            AHEAD_WINDOW - 1
        )
        in_flight = sum(len(r.items) for r in self.pending)
        return in_flight * gain <= AHEAD_SHARE * (1.0 - recs[-1].certified_fraction)

    def time_is_up(self) -> bool:
        """Whether the time limit has passed (never while a resumed run's records replay)."""
        limit = self.config.time_limit
        return (
            limit is not None and self.replayed() and time.perf_counter() - self.start_time >= limit
        )

    def finish_round(self) -> None:
        """Wait for the oldest round in flight and add its balls in index order, recording each
        demonstration. The coverage's deferred work (the deep counts of the balls added last)
        runs beside the wait, in a thread, and is done before the round's balls are added: the
        same work in the same order whatever the timing."""
        cov = self.cov
        if self.warm is not None:  # the workers' warm-up ran before this round's jobs
            self.warm.collect()
            self.warm_up_seconds = self.warm.seconds
            self.warm = None
        rnd = self.pending.popleft()
        t0 = time.perf_counter()
        beside = None
        failed: list[BaseException] = []

        def deep_counts(boxes: BoxCoverage) -> None:
            try:
                boxes.deepen_pending()
            except BaseException as exc:  # re-raised in this thread after the join
                failed.append(exc)

        if isinstance(cov, BoxCoverage) and cov.deep_pending > 0:
            beside = threading.Thread(target=deep_counts, args=(cov,), name="coverage-deep-counts")
            beside.start()
        try:
            results = rnd.pending.result()
        finally:
            t1 = time.perf_counter()
            self.totals["executor"] += t1 - t0
            if beside is not None:
                beside.join()  # the wait beyond the executor is the coverage's own time
                self.totals["coverage"] += time.perf_counter() - t1
        if failed:
            raise failed[0]
        items = rnd.items
        if len(results) != len(items):
            raise RuntimeError(
                f"synthesize: the executor returned {len(results)} results for {len(items)} jobs"
            )
        for res, item in zip(results, items, strict=True):
            if res.index != item.index:
                raise RuntimeError("synthesize: the executor did not preserve the item order")
        # the demonstrations the deadline stopped before they started are dropped, and those
        # after the first of them too (in this round and the rounds after it): the records stay
        # the run's first demonstrations, in order
        if self.deadline_passed:
            return
        kept = next((j for j, r in enumerate(results) if r.failure_stage == NOT_STARTED), None)
        if kept is not None:
            self.deadline_passed = True
            results = results[:kept]
        for j, (item, res) in enumerate(zip(items, results, strict=False)):
            self.add(rnd.proposal, j, item, res)
        self.round_no += 1

    def cancel_rounds(self) -> None:
        """Give up the rounds in flight (their demonstrations are not recorded)."""
        while self.pending:
            self.pending.popleft().pending.cancel()

    def counts_between_rounds(self, boxes: BoxCoverage, interrupt: Interrupt) -> None:
        """After a round is added: make the chunks of counts a resumed run recorded at this
        point, then (every record replayed) the chunk the adaptive schedule chooses, if any,
        when its expected length leaves the time limit unpassed. Each chunk makes the deferred
        deep counts first, then its counts, and is recorded (:class:`CountEvent`)."""
        n = len(self.records)
        while self.recorded and self.recorded[0].after == n:
            ev = self.recorded.pop(0)
            made = self.count_chunk(boxes, ev.kind, ev.asked)
            if made != ev.made:
                raise ValueError(
                    f"synthesize: resume: the {ev.kind} counts after record {n} counted {made} "
                    f"boxes, the run it continues {ev.made} (other settings or code)"
                )
        sched = self.schedule
        if sched is None or not self.replayed() or interrupt.requested:
            return
        now = time.perf_counter() - self.start_time
        sched.observe_round(now, boxes.certified_fraction())
        if boxes.n_deep_boxes == 0 or boxes.certified_fraction() >= self.config.target_coverage:
            return
        choice = sched.next_chunk()
        if choice is None:
            return
        kind, k = choice
        state = sched.kinds[kind]
        expected = state.seconds / state.chunks if state.chunks else CHUNK_SECONDS
        limit = self.config.time_limit
        if limit is not None and now + 2.0 * expected >= limit:
            return
        made = self.count_chunk(boxes, kind, k)
        ev = self.events[-1]
        sched.observe_chunk(kind, k, made, ev.seconds, ev.certified_after - ev.certified_before)

    def count_chunk(self, boxes: BoxCoverage, kind: str, k: int) -> int:
        """One chunk of counts of ``kind`` (``"deeper"``: :meth:`BoxCoverage.count_deeper` with
        :data:`~ej_gym.synthesis.schedule.DEEPER_NODES` nodes and slabs down to
        :data:`~ej_gym.synthesis.schedule.DEEPER_SHARE`; ``"recount"``:
        :meth:`BoxCoverage.recount`) of up to ``k`` boxes, after the deferred deep counts;
        recorded. Returns the boxes counted."""
        t_pending = time.perf_counter()
        boxes.deepen_pending()
        t0 = time.perf_counter()
        self.totals["coverage"] += t0 - t_pending
        before = boxes.certified_fraction()
        if kind == "deeper":
            made = boxes.count_deeper(int(k), DEEPER_NODES, DEEPER_SHARE)
        else:
            made = boxes.recount(int(k))
        self.events.append(
            CountEvent(
                after=len(self.records), kind=kind, asked=int(k), made=int(made),
                seconds=time.perf_counter() - t0, certified_before=before,
                certified_after=boxes.certified_fraction(),
            )
        )  # fmt: skip
        return int(made)

    def add(self, proposal: Proposal, j: int, item: JobItem, res: JobResult) -> None:
        """Add the ``j``-th result of the round: its ball (if the controller takes it), the
        strategy's update of the coverage, the estimate, and its record."""
        cfg, cov, ctrl = self.config, self.cov, self.ctrl
        times = {"propose": proposal.times[j], **res.times, "coverage": 0.0, "estimate": 0.0}
        ball_index = None
        stage, reason = res.failure_stage, res.failure
        if res.ball is not None:
            t0 = time.perf_counter()
            try:
                ball_index = ctrl.add(res.ball)
            except ValueError as exc:
                stage, reason = "controller", str(exc)
            else:
                self.starts.credit(proposal, j)
                cov.add(res.ball, refine=self.starts.refine_partition)
            times["coverage"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.starts.settle(proposal, j, None if ball_index is None else res.ball)
        times["coverage"] += time.perf_counter() - t0
        max_demos = cfg.max_demonstrations
        last_of_run = max_demos is not None and item.index + 1 >= max_demos
        est = None
        if len(ctrl) == self.est_balls:
            est = self.last_est
        elif (item.index + 1) % cfg.estimate_every == 0 or last_of_run:
            t0 = time.perf_counter()
            e = self.estimate.update()
            times["estimate"] = time.perf_counter() - t0
            est, self.est_balls = (e.fraction, (e.low, e.high)), len(ctrl)
            self.last_est = est
        for key in ("demonstrate", "certify", "refine", "coverage", "estimate"):
            self.totals[key] += times[key]
        cert = res.certificate if ball_index is not None else None
        waypoints = res.stats.get("waypoints") if cert is not None else None
        if cert is not None and waypoints is not None and not res.stats.get("reused_path", False):
            path = np.asarray(waypoints, dtype=np.float64)
            if path.ndim == 2 and path.shape[0] >= 2 and np.all(np.isfinite(path)):
                self.reusable.append((float(cert["delta"]), item.index, path))
        self.records.append(
            DemonstrationRecord(
                index=item.index,
                round=self.round_no,
                start=tuple(float(z) for z in item.point),
                success=ball_index is not None,
                failure_stage=None if ball_index is not None else stage,
                failure=None if ball_index is not None else reason,
                ball_index=ball_index,
                delta=None if cert is None else float(cert["delta"]),
                deltas=None
                if cert is None or cert["deltas"] is None
                else tuple(float(d) for d in cert["deltas"]),
                binding=None if cert is None else cert["binding"],
                arrival_time=None if cert is None else cert["arrival_time"],
                certified_fraction=cov.certified_fraction(),
                estimated_fraction=None if est is None else est[0],
                estimated_ci=None if est is None else est[1],
                elapsed=time.perf_counter() - self.start_time,
                times=times,
                stats=res.stats,
                refine_gain=None if cert is None else cert.get("refine_gain"),
            )
        )

    def recount_due(self) -> bool:
        """Whether the final recounts of ``recount_share`` start now: not made yet, every
        recorded demonstration replayed, and ``(1 - recount_share) x time_limit`` passed."""
        limit = self.config.time_limit
        return (
            self.recount_share > 0.0
            and limit is not None
            and self.final_recounts is None
            and self.replayed()
            and time.perf_counter() - self.start_time >= limit * (1.0 - self.recount_share)
        )

    def recount(self, boxes: BoxCoverage, interrupt: Interrupt, bar: Progress) -> None:
        """The final recounts of ``recount_share`` (:class:`SynthesisConfig`): the counts the
        last round deferred; then chunks of :data:`FINAL_CHUNK` deeper counts of the boxes with
        the most volume not proven covered (:meth:`BoxCoverage.count_deeper`, with
        :data:`FINAL_NODES` nodes and slabs down to :data:`FINAL_SHARE`), and chunks of
        :data:`RECOUNT_CHUNK` recounts of the boxes met since their last count
        (:meth:`BoxCoverage.recount`), each until none is left, all until the target, the time
        limit or a signal."""
        cfg = self.config
        assert cfg.time_limit is not None
        end = self.start_time + cfg.time_limit
        t0 = time.perf_counter()
        before = boxes.certified_fraction()
        counts = boxes.report(1)["n_deep_counts"]
        boxes.deepen_pending()
        deeper, complete = 0, False

        def more() -> bool:
            bar.update(
                boxes.certified_fraction(), len(self.records), len(self.ctrl),
                time.perf_counter() - self.start_time,
                None if self.last_est is None else self.last_est[0],
            )  # fmt: skip
            return (
                time.perf_counter() < end
                and not interrupt.requested
                and boxes.certified_fraction() < cfg.target_coverage
            )

        while more():
            made = boxes.count_deeper(FINAL_CHUNK, FINAL_NODES, FINAL_SHARE)
            deeper += made
            if made == 0:
                break
        t_deeper = time.perf_counter() - t0
        while more():
            if boxes.recount(RECOUNT_CHUNK) == 0:
                complete = True
                break
        t1 = time.perf_counter()
        self.final_recounts = {
            "counts": int(boxes.report(1)["n_deep_counts"] - counts),
            "seconds": t1 - t0,
            "deeper_counts": deeper,
            "deeper_seconds": t_deeper,
            "certified_before": before,
            "certified_after": boxes.certified_fraction(),
            "elapsed": t1 - self.start_time,
            "complete": complete,
            "target": boxes.certified_fraction() >= cfg.target_coverage,
        }

    def run(self, checkpoint: Checkpoint | None) -> tuple[CertifiedController, SynthesisReport]:
        """Rounds until a stopping rule holds; the controller and the final report.

        Raises:
            ValueError: a resumed run stopped before replaying its records, or whose target is
                out of reach.
            RuntimeError: the executor lost or reordered results.
        """
        cfg = self.config
        interrupt = Interrupt(cfg.handle_signals)
        bar = Progress(
            cfg.progress, cfg.target_coverage, f"synthesize {self.scenario.name}", cfg.time_limit
        )
        stop: str | None = None
        boxes = self.cov if isinstance(self.cov, BoxCoverage) else None
        defer = False
        if boxes is not None:
            defer, boxes.defer_deep = boxes.defer_deep, True  # deep counts beside the workers
        last_checkpoint = time.perf_counter()
        wait = cfg.checkpoint_every
        if self.reach.n_colliding:
            _LOG.warning("  Init: %s", self.reach.describe())

        def show() -> None:
            bar.update(
                self.cov.certified_fraction(), len(self.records), len(self.ctrl),
                time.perf_counter() - self.start_time,
                None if self.last_est is None else self.last_est[0],
            )  # fmt: skip

        try:
            if not self.reach.reachable(cfg.target_coverage):
                if self.replay is not None:
                    raise ValueError(
                        f"synthesize: resume: the target {cfg.target_coverage:g} is out of reach "
                        f"({self.reach.describe()}); give a target of at most "
                        f"{self.reach.free_high:.4f}"
                    )
                stop = "target_unreachable"
            if stop is None and self.replay is None and not isinstance(self.ex, LocalExecutor):
                # compile the jobs' kernels on the workers at once, beside the parent's set-up
                # of the first rounds (collected before the first round's results)
                self.warm = start_warm_up(
                    self.ex, self.scenario, self.demonstrator,
                    samples_per_period=cfg.samples_per_period, per_link=cfg.per_link,
                )  # fmt: skip
            recounts = False
            while stop is None:
                stop = self.stop_reason()
                if stop is None and boxes is not None and self.recount_due():
                    stop, recounts = "time_limit", True
                if stop is None and interrupt.requested and self.replayed():
                    stop = "interrupted"
                if stop is not None:
                    break
                stop = self.fill()
                if stop is not None or not self.pending:
                    stop = stop or self.stop_reason() or "time_limit"
                    break
                self.finish_round()
                show()
                if boxes is not None:
                    self.counts_between_rounds(boxes, interrupt)
                    show()
                if checkpoint is not None and time.perf_counter() - last_checkpoint >= wait:
                    t0 = time.perf_counter()
                    checkpoint(self.ctrl, self.report("running", cfg.estimate_samples))
                    last_checkpoint = time.perf_counter()
                    # a checkpoint grows with the controller: keep it to a tenth of the run's time
                    # (0 asks for one after every round)
                    if cfg.checkpoint_every > 0.0:
                        wait = max(cfg.checkpoint_every, 9.0 * (last_checkpoint - t0))
            # the rounds in flight (proposed ahead) finish and are recorded when the time is up
            # (the deadline keeps their demonstrations from starting late); a signal or the
            # target gives them up, so a signal is answered after the round that was being
            # added (the records stay the run's first demonstrations, in order: a resumed run
            # proposes those rounds again, the same way)
            if stop == "time_limit":
                while self.pending:
                    self.finish_round()
            else:
                self.cancel_rounds()
            show()
            if recounts and boxes is not None:
                boxes.defer_deep = defer
                self.recount(boxes, interrupt, bar)
                # the run ends here: demonstrations after the recounts would start from a
                # coverage that a resumed run's replay could not rebuild
                stop = "interrupted" if interrupt.requested else "time_limit"
                if self.final_recounts is not None and self.final_recounts["target"]:
                    stop = "target"
        except BaseException:
            self.cancel_rounds()
            bar.close()
            raise
        finally:
            interrupt.restore()
            if boxes is not None:
                boxes.defer_deep = defer
        if boxes is not None:
            boxes.deepen_pending()  # the last round's counts (not on an error: they stay pending)
        # the bar ends at the run's own certified fraction (after the last round's counts)
        show()
        bar.close()
        if self.replay is not None and not self.replayed():
            raise ValueError(
                f"synthesize: resume: the run stopped ({stop}) before replaying the "
                f"{self.replay.n_records} recorded demonstrations: give it at least that budget"
            )
        if self.recorded:
            raise ValueError(
                f"synthesize: resume: the run stopped ({stop}) before making the "
                f"{len(self.recorded)} chunks of counts its records end with"
            )
        return self.ctrl, self.report(str(stop), cfg.final_estimate_samples)


def run_loop(
    scenario: Scenario,
    demonstrator: Any,
    config: SynthesisConfig,
    coverage: Coverage,
    executor: Executor,
    batch: int,
    *,
    checkpoint: Checkpoint | None = None,
    resume: tuple[CertifiedController, Any] | None = None,
) -> tuple[CertifiedController, SynthesisReport]:
    """The synthesis loop on checked arguments (what :func:`synthesize` runs).

    Args:
        scenario: the task.
        demonstrator: gives the signals (picklable for a parallel executor).
        config: the run's settings.
        coverage: an empty coverage of ``scenario`` of the strategy's method, filled here.
        executor: runs each round's jobs (left open).
        batch: start points per round, >= 1.
        checkpoint: called with the run so far (see :func:`synthesize`).
        resume: ``(controller, report)`` of a stopped run to continue.
    """
    run = _Run(scenario, demonstrator, config, coverage, executor, batch, resume)
    return run.run(checkpoint)


_SETTINGS = frozenset(CONFIG_FIELDS)


def synthesize(
    scenario: Scenario,
    demonstrator: Demonstrator,
    *,
    config: SynthesisConfig | None = None,
    executor: str | Executor = "local",
    coverage: Coverage | None = None,
    checkpoint: Checkpoint | None = None,
    resume: tuple[CertifiedController, Any] | None = None,
    **settings: Any,
) -> tuple[CertifiedController, SynthesisReport]:
    """Synthesise a certified controller for ``scenario`` from ``demonstrator``'s demonstrations.

    Settings. The run's settings are the fields of :class:`SynthesisConfig` (each described in
    its metadata; the table in ``docs/cli.md`` lists them with their defaults, units and
    ranges), given in one of two ways, never both: as keywords of the same names and defaults
    (``synthesize(sc, dem, max_demonstrations=20, seed=1)``; this function's signature lists
    them), or as one checked value (``synthesize(sc, dem, config=SynthesisConfig(
    max_demonstrations=20, seed=1))``). With ``config`` every setting comes from it: a setting
    keyword given as well, even at its default value, raises ``ValueError`` naming it (change a
    config with :meth:`SynthesisConfig.replace`). The two ways give the same run. ``executor``,
    ``coverage``, ``checkpoint`` and ``resume`` (what the run works with) are keywords in either
    way.

    Deadline. ``time_limit`` is a deadline: no round starts after it, and a round in flight
    starts none of its demonstrations once it has passed (those not yet started are dropped,
    not recorded), so the demonstrations end at most one demonstration's time after it; the
    final estimate comes after it.

    Reach. Every certified state of Init is collision-free, so the collision-free share of Init
    bounds what any run certifies (:func:`~ej_gym.synthesis.reach.init_collisions`: uniform
    samples of Init and a one-sided 99.9 % Clopper-Pearson bound). It is logged as a warning
    when some of Init collides, and recorded (``SynthesisReport.init_collisions``); a target
    above the bound is out of reach: the run stops before its first round with ``stop_reason
    = "target_unreachable"`` (a resumed run raises instead, so the run it continues is kept).

    Interrupts and resuming. With ``handle_signals`` (and in the main thread) SIGINT and SIGTERM
    do not abort the run: the round in progress is finished, the run stops with
    ``stop_reason = "interrupted"``, and the controller and report of what was done are returned
    (the previous handlers are restored afterwards). ``checkpoint(controller, report)`` is called
    after a round whenever ``checkpoint_every`` seconds (or nine times the last call's duration,
    if longer: a large controller's checkpoints take at most a tenth of the run) have passed since
    the last call (after every round with ``checkpoint_every = 0``), with the
    report of the run so far (``stop_reason = "running"``). ``resume=(controller, report)`` (a
    :class:`SynthesisReport` or its :meth:`~SynthesisReport.to_dict`) continues a stopped run: its
    recorded demonstrations are replayed through the same loop without being demonstrated again
    (every start point must match the record, every ball the controller's), so the resumed run
    gives the controller and records a single run with the same budget in demonstrations would
    give. The settings in :data:`RESUME_KEYS` must equal the recorded ones (the error names the
    one that differs).

    Args:
        scenario: the task.
        demonstrator: any :class:`~ej_gym.demonstrators.protocol.Demonstrator`; for the
            ``"process"`` and ``"ray"`` executors it must pickle, and ``demonstrate`` must depend
            only on its arguments (the run's determinism rests on it).
        config: the run's settings as one :class:`SynthesisConfig` (None: from the setting
            keywords).
        executor: ``"local"``, ``"process"``, ``"ray"`` (made here with ``workers`` and closed at
            the end) or an :class:`~ej_gym.synthesis.executors.Executor` (left open).
        coverage: an empty :class:`~ej_gym.coverage.base.Coverage` of ``scenario`` to fill (to
            keep it, e.g. for a plot, or to choose its limits); default a new one of the
            strategy's method (:data:`COVERAGE_METHODS`: ``"boxes"`` needs ``method="boxes"``,
            ``"cells"`` ``method="dyadic"``, ``"balls"`` takes either).
        checkpoint: ``checkpoint(controller, report)``, called with the run so far (see above).
        resume: ``(controller, report)`` of a stopped run to continue (see above).
        **settings: the :class:`SynthesisConfig` fields, by name (without ``config``).

    Returns:
        ``(controller, report)``: the :class:`~ej_gym.certificates.controller.CertifiedController`
        of every certified ball, in demonstration order, and the :class:`SynthesisReport`.

    Raises:
        TypeError: an unknown setting keyword (the closest name suggested).
        ValueError: bad arguments (the message names the setting), a setting given both in
            ``config`` and as a keyword, a non-empty ``coverage`` or one of another scenario, a
            demonstrator that does not pickle for a parallel executor, or a resumed run whose
            target is out of reach.
    """
    unknown = sorted(k for k in settings if k not in _SETTINGS)
    if unknown:
        config_for("synthesize", **dict.fromkeys(unknown))  # raises the TypeError
    if config is not None:
        if settings:
            raise ValueError(
                f"synthesize: {', '.join(sorted(settings))} given together with config: give "
                "each setting once, in the SynthesisConfig (config.replace(...)) or as keywords "
                "without config"
            )
    if not isinstance(scenario, Scenario):
        raise ValueError(f"synthesize: scenario must be a Scenario, got {type(scenario).__name__}")
    if not callable(getattr(demonstrator, "demonstrate", None)):
        raise ValueError(
            f"synthesize: demonstrator must have a demonstrate(x0, rng) method, got "
            f"{type(demonstrator).__name__}"
        )
    if config is None:
        config = config_for("synthesize", **settings)
    elif not isinstance(config, SynthesisConfig):
        raise ValueError(
            f"synthesize: config must be a SynthesisConfig, got {type(config).__name__}"
        )
    coverage = coverage_for(config.strategy, scenario, coverage)
    owns = isinstance(executor, str)
    ex: Executor
    if config.ray_address is not None and executor != "ray":
        made = "an executor object" if not isinstance(executor, str) else repr(executor)
        raise ValueError(
            f"synthesize: ray_address is the Ray cluster of executor='ray', given with {made} "
            "(a RayExecutor made by hand takes its address itself)"
        )
    if isinstance(executor, str):
        if config.ray_address is not None:
            ex = make_executor(executor, config.workers, address=config.ray_address)
        else:
            ex = make_executor(executor, config.workers)
    else:
        ex = executor
    if not hasattr(ex, "map"):
        raise ValueError(f"synthesize: executor must be a name or an Executor, got {executor!r}")
    try:
        batch = int(ex.workers if config.workers is None else config.workers)
        if batch < 1:
            raise ValueError(f"synthesize: workers must be >= 1, got {config.workers}")
        if not isinstance(ex, LocalExecutor):
            check_picklable(demonstrator, ex)
        return run_loop(
            scenario, demonstrator, config, coverage, ex, batch,
            checkpoint=checkpoint, resume=resume,
        )  # fmt: skip
    finally:
        if owns:
            ex.close()


def _signature() -> inspect.Signature:
    """:func:`synthesize`'s signature with the :class:`SynthesisConfig` fields as keywords (after
    ``config``, with their defaults), for ``help()``, ``inspect`` and the docs."""
    import dataclasses

    base = inspect.signature(synthesize)
    params = [p for p in base.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    at = [p.name for p in params].index("config") + 1
    keyword = inspect.Parameter.KEYWORD_ONLY
    fields = [
        inspect.Parameter(f.name, keyword, default=f.default, annotation=f.type)
        for f in dataclasses.fields(SynthesisConfig)
    ]
    return base.replace(parameters=[*params[:at], *fields, *params[at:]])


synthesize.__signature__ = _signature()  # type: ignore[attr-defined]
