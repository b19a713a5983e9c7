"""Controller synthesis: cover ``Init`` with certified balls, one demonstration at a time,
and the verification of a synthesised controller by simulation.

:func:`synthesize` repeats: choose a start point of Init, ask a
:class:`~ej_gym.demonstrator.Demonstrator` for a signal ``v(t)`` from there, certify the rollout
(:func:`~ej_gym.certify.certify_rollout`) and add its ball to the
:class:`~ej_gym.controller.CertifiedController` and the :class:`~ej_gym.coverage.Coverage`, until
the *certified* coverage (a lower bound) reaches the target or the budget (demonstrations, time)
ends. It returns the controller and a :class:`SynthesisReport`.

Strategies. ``"boxes"`` (the default) drives the exact box coverage
(:class:`~ej_gym.box_coverage.BoxCoverage`): each round demonstrates from the ``workers``
uncovered boxes with the most uncredited volume (ties oldest first; the whole Init box first),
each from :meth:`~ej_gym.box_coverage.BoxCoverage.start_point` (its centre, or outside its
credit), and each ball added subtracts its certified boxes from the uncovered ones, or credits
them where a cut would gain too little. When the box a demonstration started from is still
uncovered whole afterwards (the demonstration failed, or its ball was only credited or certified
none of it), it is split in two at the midpoint of its longest
normalised side, an exact split, one failed generation deeper; after ``max_failed_splits``
generations in a row it is given up (left uncovered, never proposed again, counted in
``settings["boxes_given_up"]``); a success resets its generation. The certified fraction is the
exact box coverage's (one minus the uncovered volume plus the credits, rounded down).

``"cells"`` drives the coverage's dyadic partition itself: the start
points are the centres of the largest uncertified cells (the whole Init box first). A ball is
added without refining the partition (it certifies every existing cell it contains); when it
does not contain its own cell, the cell is split to the ball's size: ``ceil(log2(h_d / r_d))``
halvings of dimension ``d`` (``h`` the cell's half-widths, ``r`` those of the box inscribed in the
ball's per-link set, :func:`inscribed_halfwidths`; at most ``max_splits`` halvings per split,
the largest counts reduced first), and the children are tested against every ball near them.
``cell_order="fitted"`` demonstrates first from the cells already split to their parent ball's
size (certified progress from the start when balls are small, more demonstrations in all).
A failed demonstration halves its cell's longest normalised side; after ``max_failed_splits``
failed generations in a row the region is given up (left uncovered, counted in the report's
``settings["cells_given_up"]``). Every demonstration thus starts where its ball is most useful
(its centre at a cell's centre), the partition never spends cells on the boundary layers of
balls, and the certified fraction stays the exact dyadic sum of cells each proven inside one
piece of one ball (the corner test of :mod:`ej_gym.coverage`): the same lower bound as before,
at a cost of ``O(cells near the ball)`` per ball. ``"balls"`` is the earlier loop: the uncovered
point farthest from every ball centre (:meth:`Coverage.next_uncovered`) and the coverage's own
breadth-first refinement (:meth:`Coverage.add`), which certifies little of Init from about 5
dimensions on.

Rounds and determinism. The loop runs in rounds of ``batch = workers`` start points, proposed in
the main process from the coverage at the round's start (``"boxes"``: the ``batch`` largest
uncovered boxes not given up, ties by age; ``"cells"``: the ``batch`` largest uncertified cells,
ties by row; ``"balls"``: with the run's generator
``np.random.default_rng(seed)``, a proposal repeating an earlier one of the same round, as the
Init centre does while no ball exists, replaced by a uniform point of Init; a proposal that a
ball of the same round ends up covering is still demonstrated). The demonstrate-and-certify jobs
of a round run in an :class:`~ej_gym.executors.Executor`; each is a pure function of the scenario,
the demonstrator, its start and ``np.random.default_rng([seed, index])``, ``index`` the
demonstration's 0-based number. Balls are then added in index order. So the in-process, process
pool and Ray executors give identical controllers for the same ``seed`` and ``workers`` (the batch
size, not the executor, shapes the run), provided the demonstrator itself is deterministic given
its generator (a planner stopped by a wall-clock limit before it finds a path is not); a
``time_limit`` stops between rounds and is the only stopping rule that depends on the machine.

Workers. For the process pool and Ray the scenario and the demonstrator travel with every job as
one pickled payload, unpickled once per worker process and reused (keyed by a token of the run),
so each worker builds the scenario's cached world, dynamics and design once. A script that uses
the process executor must guard its entry point with ``if __name__ == "__main__":`` (``spawn``).

Refining. With ``refine=True`` each certified demonstration is deformed locally for a larger
box (:func:`ej_gym.refine.refine_demonstration`, at most ``refine_candidates`` candidates, so the
run stays deterministic) before its ball is made; the ball is the fresh certificate of the signal
kept, the gain in box log-volume goes into the record (``refine_gain``) and the time into the
``"refine"`` stage. Off by default: it cuts the demonstrations a target needs (most with a
demonstrator whose paths keep little clearance), but a refined demonstration costs about two to
three certificates more, which so far outweighs the demonstrations saved in wall time.

What is certified. Each ball is certified for the scenario's design, in the model (see
:mod:`ej_gym.certify` and :mod:`ej_gym.controller`): its single-ball radius and its Init-slice box
(:mod:`ej_gym.box_certificate`), which is what the coverage counts in practice (hundreds of times
the per-link set's volume at 5 links). With ``per_link=True`` each ball also carries per-link
radii, whose inscribed box the coverage subtracts too (rarely more than the box adds).

:func:`verify_controller` samples covered initial states (inside the balls' sets, in Init) and
simulates them in *plant mode* (RK4 on the nonlinear arm under the linearizing feedback, fine
steps; no torque limits, the plant equal to the model: the certificate's setting) under the
selected ball's signal, checking reach-the-Goal-without-collision at fine sub-samples.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
import uuid
from collections import Counter
from typing import Any, NamedTuple

import numpy as np

from ej_gym.certify import Certificate, CertifiedBall, certify_rollout
from ej_gym.controller import CertifiedController
from ej_gym.coverage import Coverage, IncrementalEstimate, QuadraticForms
from ej_gym.demonstrator import Demonstration, Demonstrator
from ej_gym.executors import Executor, LocalExecutor, make_executor
from ej_gym.refine import refine_demonstration
from ej_gym.scenario import Scenario

__all__ = [
    "CELL_ORDERS",
    "STAGES",
    "STRATEGIES",
    "DemonstrationRecord",
    "SynthesisReport",
    "VerificationResult",
    "describe_demonstrator",
    "inscribed_halfwidths",
    "sample_covered_states",
    "synthesize",
    "verify_controller",
]

STAGES: tuple[str, ...] = ("propose", "demonstrate", "certify", "refine", "coverage", "estimate")
"""The timed stages of one demonstration: proposing its start point, demonstrating, certifying,
refining it for a larger box (:mod:`ej_gym.refine`; 0 when off), adding the ball (controller and
coverage partition), estimating the coverage (Monte Carlo)."""

STOP_REASONS: dict[str, str] = {
    "target": "the certified coverage reached the target",
    "max_demonstrations": "the demonstration budget is spent",
    "time_limit": "the time limit was reached",
    "no_uncovered": "no uncovered point of Init was found (every probe is covered)",
    "cells_exhausted": "every uncertified cell left was given up (its demonstrations failed)",
    "boxes_exhausted": "every uncovered box left was given up (its demonstrations failed)",
    "interrupted": "the run was interrupted (SIGINT or SIGTERM); what was done is kept",
}

RESUME_KEYS: tuple[str, ...] = (
    "scenario_fingerprint",
    "design_fingerprint",
    "demonstrator",
    "seed",
    "workers",
    "per_link",
    "samples_per_period",
    "estimate_samples",
    "estimate_every",
    "strategy",
    "cell_order",
    "max_splits",
    "max_failed_splits",
    "refine",
)
"""The settings a resumed run must share with the run it continues (the budgets and the target
may differ: they only decide when it stops)."""


# -- plain values for JSON ---------------------------------------------------------------------


def _plain(obj: Any) -> Any:
    """``obj`` as JSON-ready Python values (numpy to lists and floats; unknown objects to str)."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else str(f)
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.bool_):
        return bool(obj)
    return str(obj)


def describe_demonstrator(demonstrator: Any) -> dict[str, Any]:
    """``{"class": module.Class, "description": ...}`` of a demonstrator (its ``description`` or
    ``name`` attribute when it has one)."""
    cls = type(demonstrator)
    text = getattr(demonstrator, "description", None) or getattr(demonstrator, "name", None)
    return {
        "class": f"{cls.__module__}.{cls.__qualname__}",
        "description": None if text is None else str(text),
    }


# -- the job run by the executors --------------------------------------------------------------


class _JobItem(NamedTuple):
    index: int
    point: np.ndarray  # the Init point (q, or (q, dq))
    x0: np.ndarray  # (4N,) its initial state
    seed: int


@dataclasses.dataclass(frozen=True, eq=False)
class _JobResult:
    """What a job sends back (picklable): a ball or a failure, and the stage times."""

    index: int
    ball: CertifiedBall | None
    failure_stage: str | None
    failure: str | None
    certificate: dict[str, Any] | None
    stats: dict[str, Any]
    times: dict[str, float]


@dataclasses.dataclass(frozen=True, eq=False)
class _JobSpec:
    scenario: Scenario
    demonstrator: Any
    per_link: bool
    samples_per_period: int
    refine_candidates: int = 0  # 0: demonstrations are not refined


_WORKER_JOBS: dict[str, _Job] = {}  # jobs unpickled in this (worker) process, by token


def _job_from_payload(token: str, payload: bytes) -> _Job:
    """Unpickle a job, once per process: later tasks of the same run reuse it (so the scenario's
    cached world, dynamics and design and the demonstrator's state are built once per worker)."""
    job = _WORKER_JOBS.get(token)
    if job is None:
        job = _Job(pickle.loads(payload), token=token)
        _WORKER_JOBS[token] = job
        while len(_WORKER_JOBS) > 4:
            _WORKER_JOBS.pop(next(iter(_WORKER_JOBS)))
    return job


class _Job:
    """Demonstrate from one start point and certify: a pure function of (spec, item)."""

    def __init__(self, spec: _JobSpec, token: str | None = None) -> None:
        self.spec = spec
        self.token = uuid.uuid4().hex if token is None else token
        self._payload: bytes | None = None

    def payload(self) -> bytes:
        if self._payload is None:
            self._payload = pickle.dumps(self.spec, protocol=pickle.HIGHEST_PROTOCOL)
        return self._payload

    def __reduce__(self) -> tuple[Any, ...]:
        return (_job_from_payload, (self.token, self.payload()))

    def __call__(self, item: _JobItem) -> _JobResult:
        spec = self.spec
        times = {"demonstrate": 0.0, "certify": 0.0, "refine": 0.0}

        def failed(stage: str, reason: str, stats: dict[str, Any] | None = None) -> _JobResult:
            return _JobResult(item.index, None, stage, reason, None, stats or {}, times)

        rng = np.random.default_rng([item.seed, item.index])
        t0 = time.perf_counter()
        try:
            demo = spec.demonstrator.demonstrate(np.array(item.x0), rng)
        except Exception as exc:  # a demonstrator's bug or crash is recorded, the run goes on
            times["demonstrate"] = time.perf_counter() - t0
            return failed("demonstrate", f"raised {type(exc).__name__}: {exc}")
        times["demonstrate"] = time.perf_counter() - t0
        if demo is None:
            reason = getattr(spec.demonstrator, "last_failure", None)
            return failed("demonstrate", str(reason) if reason else "the demonstrator gave none")
        if not isinstance(demo, Demonstration):
            return failed("demonstrate", f"returned a {type(demo).__name__}, not a Demonstration")
        stats = _plain(dict(demo.stats))
        t1 = time.perf_counter()
        try:
            cert = certify_rollout(
                spec.scenario, demo.x0, demo.v, trajectory=demo.trajectory,
                samples_per_period=spec.samples_per_period, per_link=spec.per_link,
            )  # fmt: skip
        except ValueError as exc:
            times["certify"] = time.perf_counter() - t1
            return failed("certify", f"rejected: {exc}", stats)
        times["certify"] = time.perf_counter() - t1
        if not cert.valid:
            return failed("certify", _invalid_reason(spec.scenario, cert), stats)
        gain = None
        if spec.refine_candidates > 0:
            t2 = time.perf_counter()
            refined = refine_demonstration(
                spec.scenario, demo.x0, demo.v, certificate=cert,
                samples_per_period=spec.samples_per_period, per_link=spec.per_link,
                budget=math.inf, max_candidates=spec.refine_candidates,
            )  # fmt: skip
            times["refine"] = time.perf_counter() - t2
            cert, gain = refined.certificate, refined.gain  # certified from scratch
        summary = {
            "delta": cert.delta,
            "deltas": None if cert.deltas is None else cert.deltas.tolist(),
            "binding": cert.binding,
            "binding_time": cert.binding_time,
            "binding_link": cert.binding_link,
            "goal_time": cert.goal_time,
            "arrival_time": cert.arrival_time,
            "delta_goal": cert.delta_goal,
            "delta_unsafe": cert.delta_unsafe,
            "refine_gain": gain,
        }
        return _JobResult(item.index, cert.ball(), None, None, summary, stats, times)


def _invalid_reason(scenario: Scenario, cert: Certificate) -> str:
    """Why a certificate has no positive radius, in words."""
    clear = cert.clearance - cert.epsilon
    end = cert.goal_time if cert.goal_time is not None else float(cert.times[-1])
    upto = cert.times <= end + 1e-12
    hit = np.argwhere(clear[upto] <= 0)
    if hit.shape[0]:
        m, k = (int(i) for i in hit[0])
        return f"the nominal collides (link {k + 1} at t = {cert.times[m]:.2f} s)"
    if cert.goal_time is None:
        return f"the nominal never enters the Goal (signal of {cert.times[-1]:.2f} s)"
    if cert.goal_time > scenario.t_max:
        return f"the nominal enters the Goal at {cert.goal_time:.2f} s, after t_max"
    return "no positive radius (the nominal grazes an obstacle or the Goal's boundary)"


# -- the report ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DemonstrationRecord:
    """One demonstration of a synthesis run.

    Attributes:
        index: 0-based demonstration number; ``round``: the round it ran in.
        start: the Init point it started from (``q``, or ``(q, dq)``).
        success: whether its ball was added.
        failure_stage: ``"demonstrate"``, ``"certify"`` or ``"controller"`` (the controller
            rejected the ball, e.g. a signal beyond the action scale), None on success.
        failure: why, in words (None on success).
        ball_index: index of its ball in the controller (None on failure).
        delta, deltas: certified single-ball and per-link radii (None on failure).
        binding: ``"goal"`` or ``"unsafe"``: what limits delta; ``arrival_time``: s.
        certified_fraction: certified coverage (lower bound) after it.
        estimated_fraction, estimated_ci: Monte Carlo coverage and its 95 % interval after it
            (None where not computed: see ``estimate_every``).
        elapsed: wall time since the run started when it was added, s.
        times: seconds per stage (:data:`STAGES`).
        stats: the demonstrator's statistics.
        refine_gain: with ``refine``: the gain in the log-volume of the certified box from
            refining the demonstration (:attr:`ej_gym.refine.RefinedDemonstration.gain`, >= 0);
            None without refining or on failure.
    """

    index: int
    round: int
    start: tuple[float, ...]
    success: bool
    failure_stage: str | None
    failure: str | None
    ball_index: int | None
    delta: float | None
    deltas: tuple[float, ...] | None
    binding: str | None
    arrival_time: float | None
    certified_fraction: float
    estimated_fraction: float | None
    estimated_ci: tuple[float, float] | None
    elapsed: float
    times: dict[str, float]
    stats: dict[str, Any]
    refine_gain: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of the record."""
        return _plain(dataclasses.asdict(self))


@dataclasses.dataclass(frozen=True)
class SynthesisReport:
    """What a :func:`synthesize` run did.

    Attributes:
        settings: the run's settings (scenario name and fingerprint, design fingerprint,
            demonstrator, seed, executor, workers, target, budgets, certificate options).
        records: one :class:`DemonstrationRecord` per demonstration, in index order.
        stop_reason: a key of ``STOP_REASONS``: ``"target"``, ``"max_demonstrations"``,
            ``"time_limit"``, ``"no_uncovered"``, ``"cells_exhausted"`` or ``"boxes_exhausted"``;
            ``stop_message``: the same in words.
        wall_time: s, the whole run.
        stage_times: total seconds per stage (:data:`STAGES`; ``demonstrate`` and ``certify``
            summed over the workers) and ``executor``: the wall time spent waiting for the
            executor's rounds.
        certified_fraction: final certified coverage (a lower bound).
        estimated: final Monte Carlo coverage ``{"fraction", "low", "high", "n_samples",
            "confidence"}`` (NOT a bound).
        coverage: :meth:`Coverage.report` at the end.
    """

    settings: dict[str, Any]
    records: tuple[DemonstrationRecord, ...]
    stop_reason: str
    stop_message: str
    wall_time: float
    stage_times: dict[str, float]
    certified_fraction: float
    estimated: dict[str, Any]
    coverage: dict[str, Any]

    @property
    def n_demonstrations(self) -> int:
        """Number of demonstrations run."""
        return len(self.records)

    @property
    def n_successes(self) -> int:
        """Number of demonstrations that became balls."""
        return sum(r.success for r in self.records)

    @property
    def n_failures(self) -> int:
        """Number of demonstrations that did not."""
        return self.n_demonstrations - self.n_successes

    @property
    def failures_by_stage(self) -> dict[str, int]:
        """Failures counted by the stage that failed."""
        return dict(Counter(r.failure_stage for r in self.records if not r.success))

    @property
    def target_reached(self) -> bool:
        """Whether the certified fraction reached the target."""
        return self.certified_fraction >= self.settings["target_coverage"]

    @property
    def deltas(self) -> list[float]:
        """The certified single-ball radii of the successful demonstrations."""
        return [float(r.delta) for r in self.records if r.success and r.delta is not None]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (records as a list of dicts, plus the derived counts)."""
        deltas = self.deltas
        return _plain(
            {
                "settings": self.settings,
                "stop_reason": self.stop_reason,
                "stop_message": self.stop_message,
                "target_reached": self.target_reached,
                "n_demonstrations": self.n_demonstrations,
                "n_successes": self.n_successes,
                "n_failures": self.n_failures,
                "failures_by_stage": self.failures_by_stage,
                "certified_fraction": self.certified_fraction,
                "estimated": self.estimated,
                "coverage": self.coverage,
                "wall_time": self.wall_time,
                "stage_times": self.stage_times,
                "delta_max": max(deltas) if deltas else None,
                "delta_min": min(deltas) if deltas else None,
                "records": [r.to_dict() for r in self.records],
            }
        )


# -- the progress bar --------------------------------------------------------------------------


class _Progress:
    """tqdm bar of the certified coverage (percent) toward the target: its rate and ETA are those
    of the coverage; the postfix shows demonstrations, successes and demonstrations per second."""

    def __init__(self, enabled: bool, target: float, label: str) -> None:
        self._bar = None
        self._shown = 0.0
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=round(100.0 * target, 6),
                desc=label,
                unit="%",
                disable=None,  # off when not a TTY
                dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| cert {n:.3f}/{total:.3g}% "
                "[{elapsed}<{remaining}{postfix}]",
            )

    def update(self, certified: float, done: int, ok: int, elapsed: float, est: Any) -> None:
        if self._bar is None:
            return
        value = min(100.0 * certified, self._bar.total)
        if value > self._shown:
            self._bar.update(value - self._shown)
            self._shown = value
        post = {"demos": done, "ok": ok, "demos/s": f"{done / max(elapsed, 1e-9):.2f}"}
        if est is not None:
            post["est"] = f"{100.0 * est:.2f}%"
        self._bar.set_postfix(post, refresh=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


# -- synthesis ---------------------------------------------------------------------------------

STRATEGIES: tuple[str, ...] = ("boxes", "cells", "balls")
"""The start-point strategies of :func:`synthesize`; the first is the default."""

COVERAGE_METHODS: dict[str, str] = {"boxes": "boxes", "cells": "dyadic", "balls": "boxes"}
"""The :class:`~ej_gym.coverage.Coverage` method each strategy works on (``"balls"`` works on
either; this is the one it gets by default)."""

CELL_ORDERS: tuple[str, ...] = ("largest", "fitted")
"""The cell orders of the ``"cells"`` strategy of :func:`synthesize`."""


def inscribed_halfwidths(cov: Coverage, ball: CertifiedBall) -> np.ndarray:
    """Half-widths (D,) of a box about the ball's centre that (nearly) fits in it, in Init
    coordinates: the per-link piece's ``deltas_i / sqrt(m H_ii)`` (``m`` the Init components per
    link, ``H`` the leading block of ``P_i``) or the single ball's ``delta / sqrt(D H_ii)``,
    whichever is larger in volume. A sizing heuristic for splitting cells only: containment is
    always decided by the exact corner test."""
    m = 2 if cov.velocity else 1
    p = cov.design.P
    diag = np.concatenate([p[:, c, c] for c in range(m)])  # (D,), link-block layout j * N + i
    single = ball.delta / np.sqrt(cov.dims * diag) if ball.delta > 0 else np.zeros(cov.dims)
    if ball.deltas is None:
        return single
    links = np.tile(np.asarray(ball.deltas, dtype=np.float64), m) / np.sqrt(m * diag)
    if np.sum(np.log(np.maximum(links, 1e-300))) >= np.sum(np.log(np.maximum(single, 1e-300))):
        return links
    return single


def _refine_cell(
    cov: Coverage,
    row: int,
    ball: CertifiedBall | None,
    max_splits: int,
    max_failed: int,
    failed: dict[int, int],
    given_up: set[int],
    fitted: set[int],
) -> None:
    """After the demonstration from cell ``row``'s centre: nothing when the cell is certified;
    else split it, to the size of its ball (``ceil(log2(half-width / inscribed half-width))``
    halvings per dimension, at most ``max_splits`` in all, the largest counts reduced first), or
    halve its longest normalised side when the demonstration failed (given up after
    ``max_failed`` failed generations in a row, or when it cannot be split any more)."""
    fitted.discard(row)
    if cov.cell_ball(row) >= 0:
        failed.pop(row, None)
        return
    lo, hi = cov.cell_bounds(row)
    half = 0.5 * (hi - lo)
    active = half > 0
    generation = failed.pop(row, 0)
    h = np.zeros(cov.dims, dtype=np.int64)
    if ball is None:
        generation += 1
        if generation >= max_failed:
            given_up.add(row)
            return
        norm = np.where(active, half / np.maximum(cov.high - cov.low, 1e-300), -np.inf)
        h[int(np.argmax(norm))] = 1
    else:
        generation = 0
        fit = inscribed_halfwidths(cov, ball)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(active, half / np.maximum(fit, 1e-300), 0.0)
        h = np.where(ratio > 1.0, np.ceil(np.log2(np.maximum(ratio, 1.0))), 0).astype(np.int64)
        h = np.minimum(h, 40)
        fits = h.sum() <= max_splits  # the children are the ball's size: expected to fit
        while h.sum() > max_splits:
            h[int(np.argmax(h))] -= 1
        if h.sum() == 0:  # the box fits by the heuristic but not by the exact test
            h[int(np.argmax(ratio))] = 1
    try:
        rows = cov.split_cell(row, h)
    except ValueError:  # no room left in the partition
        given_up.add(row)
        return
    if rows.size == 1:  # at the depth limit
        given_up.add(row)
        return
    if generation:
        for r in rows:
            if cov.cell_ball(int(r)) < 0:
                failed[int(r)] = generation
    elif ball is not None and fits:
        fitted.update(int(r) for r in rows if cov.cell_ball(int(r)) < 0)


def _after_box(cov: Any, box_id: int, max_failed: int) -> None:
    """After the demonstration from uncovered box ``box_id`` is added (in index order within the
    round): when that box is still
    uncovered whole (its demonstration failed, or its ball certified none of it), split it in two
    (:meth:`~ej_gym.box_coverage.BoxCoverage.split_box`, an exact split) with one more failed
    generation; after ``max_failed`` generations, or when it cannot be split, give it up (tag
    -1: left uncovered, never proposed again; the pieces a later ball cuts from it stay given
    up). A box another ball of the round cut is left to its pieces."""
    if not cov.has_box(box_id):
        return
    generation = cov.box_tag(box_id) + 1
    if generation >= max_failed:
        cov.set_box_tag(box_id, -1)
        return
    halves = cov.split_box(box_id)
    if not halves:
        cov.set_box_tag(box_id, -1)
        return
    for h in halves:
        cov.set_box_tag(h, generation)


def _next_cells(cov: Coverage, k: int, given_up: set[int], fitted: set[int]) -> list[int]:
    """The next ``k`` cells to demonstrate from: first the cells split to their parent ball's
    size (expected to be certified by their own ball: finishing them turns estimated coverage
    into certified coverage), then the largest uncertified cells; ties by depth, then row."""
    rows = cov.uncovered_cells(None, exclude=given_up)
    if not fitted:
        return [int(r) for r in rows[:k]]
    first = np.fromiter((int(r) in fitted for r in rows), dtype=bool, count=rows.size)
    order = np.argsort(~first, kind="stable")  # stable: largest first within each group
    return [int(r) for r in rows[order[:k]]]


def _check_picklable(demonstrator: Any, executor: Executor) -> None:
    try:
        pickle.dumps(demonstrator, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        raise ValueError(
            f"synthesize: the demonstrator ({type(demonstrator).__name__}) cannot be sent to the "
            f"{executor.name!r} executor's workers: it does not pickle ({type(exc).__name__}: "
            f"{exc}); use executor='local'"
        ) from None


class _Interrupt:
    """SIGINT and SIGTERM set :attr:`requested` instead of raising (main thread only)."""

    def __init__(self, enabled: bool) -> None:
        import signal
        import threading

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
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


class _Replay:
    """The recorded demonstrations of a run being resumed, served in place of the executor."""

    def __init__(self, resume: tuple[CertifiedController, Any], settings: dict[str, Any]) -> None:
        ctrl, report = resume
        data = report.to_dict() if isinstance(report, SynthesisReport) else report
        if not isinstance(ctrl, CertifiedController) or not isinstance(data, dict):
            raise ValueError("synthesize: resume must be (CertifiedController, report)")
        old = data.get("settings", {})
        for key in RESUME_KEYS:
            if _plain(old.get(key)) != _plain(settings.get(key)):
                raise ValueError(
                    f"synthesize: resume: setting {key!r} differs from the run it continues "
                    f"({_plain(old.get(key))!r} there, {_plain(settings.get(key))!r} here)"
                )
        self.records = list(data.get("records", []))
        self.balls = ctrl.balls
        self.n_records = len(self.records)

    def done(self, n: int) -> bool:
        return n >= self.n_records

    def _result(self, item: _JobItem) -> _JobResult:
        rec = self.records[item.index]
        if tuple(float(z) for z in rec["start"]) != tuple(float(z) for z in item.point):
            raise ValueError(
                f"synthesize: resume: demonstration {item.index} started at {rec['start']}, the "
                "replay proposes another point (the recorded run used other settings or code)"
            )
        times = {k: float(rec["times"].get(k, 0.0)) for k in ("demonstrate", "certify", "refine")}
        if rec["success"]:
            b = rec["ball_index"]
            if b is None or not 0 <= int(b) < len(self.balls):
                raise ValueError(f"synthesize: resume: record {item.index} names no ball")
            cert = {
                "delta": rec["delta"], "deltas": rec["deltas"], "binding": rec["binding"],
                "arrival_time": rec["arrival_time"], "refine_gain": rec.get("refine_gain"),
            }  # fmt: skip
            return _JobResult(item.index, self.balls[int(b)], None, None, cert, rec["stats"], times)
        return _JobResult(
            item.index, None, rec["failure_stage"], rec["failure"], None, rec["stats"], times
        )

    def map(self, ex: Executor, job: Any, items: list[_JobItem]) -> list[_JobResult]:
        old = [it for it in items if it.index < self.n_records]
        new = [it for it in items if it.index >= self.n_records]
        out = {it.index: self._result(it) for it in old}
        if new:
            out.update((r.index, r) for r in ex.map(job, new))
        return [out[it.index] for it in items]


def synthesize(
    scenario: Scenario,
    demonstrator: Demonstrator,
    *,
    target_coverage: float = 0.99,
    max_demonstrations: int | None = 100,
    time_limit: float | None = None,
    seed: int = 0,
    executor: str | Executor = "local",
    workers: int | None = None,
    per_link: bool = False,
    samples_per_period: int = 8,
    estimate_samples: int = 2000,
    estimate_every: int = 1,
    final_estimate_samples: int = 20_000,
    coverage: Coverage | None = None,
    progress: bool = False,
    strategy: str = "boxes",
    cell_order: str = "largest",
    max_splits: int = 6,
    max_failed_splits: int = 3,
    checkpoint: Any = None,
    checkpoint_every: float = 10.0,
    resume: tuple[CertifiedController, Any] | None = None,
    handle_signals: bool = True,
    refine: bool = False,
    refine_candidates: int = 4,
) -> tuple[CertifiedController, SynthesisReport]:
    """Synthesise a certified controller for ``scenario`` from ``demonstrator``'s demonstrations.

    Interrupts and resuming. With ``handle_signals`` (and in the main thread) SIGINT and SIGTERM
    do not abort the run: the round in progress is finished, the run stops with
    ``stop_reason = "interrupted"``, and the controller and report of what was done are returned
    (the previous handlers are restored afterwards). ``checkpoint(controller, report)`` is called
    after a round whenever ``checkpoint_every`` seconds (or nine times the last call's duration,
    if longer: a large controller's checkpoints take at most a tenth of the run) have passed since
    the last call, with the
    report of the run so far (``stop_reason = "running"``). ``resume=(controller, report)`` (a
    :class:`SynthesisReport` or its :meth:`~SynthesisReport.to_dict`) continues a stopped run: its
    recorded demonstrations are replayed through the same loop without being demonstrated again
    (every start point must match the record, every ball the controller's), so the resumed run
    gives the controller and records a single run with the same budget in demonstrations would
    give. The settings in :data:`RESUME_KEYS` must equal the recorded ones (the error names the
    one that differs).

    Args:
        scenario: the task.
        demonstrator: any :class:`~ej_gym.demonstrator.Demonstrator`; for the ``"process"`` and
            ``"ray"`` executors it must pickle, and ``demonstrate`` must depend only on its
            arguments (the run's determinism rests on it).
        target_coverage: stop once the certified fraction of Init is at least this, in (0, 1].
        max_demonstrations: stop after this many demonstrations (None: no limit).
        time_limit: stop after this many seconds (checked between rounds; None: no limit). At
            least one of ``max_demonstrations`` and ``time_limit`` must be set.
        seed: seeds the proposals (``default_rng(seed)``) and each demonstration
            (``default_rng([seed, index])``); an integer >= 0.
        executor: ``"local"``, ``"process"``, ``"ray"`` (made here with ``workers`` and closed at
            the end) or an :class:`~ej_gym.executors.Executor` (left open).
        workers: start points per round (default the executor's ``workers``: 1 for
            ``"local"``, ``os.cpu_count()`` for the others). The same ``seed`` and ``workers``
            give the same controller whatever the executor.
        per_link: certify per-link radii too (off by default: the box holds far more, and the
            per-link program costs a convex solve per demonstration).
        samples_per_period: the certificate's geometry sub-samples per control period.
        estimate_samples: Monte Carlo samples of the estimated coverage recorded after the
            demonstrations (the same points every time, so the estimate never decreases).
        estimate_every: compute it after every k-th demonstration (and the last; unchanged
            coverage copies the previous value; otherwise None).
        final_estimate_samples: samples of the final estimate in the report.
        coverage: an empty :class:`~ej_gym.coverage.Coverage` of ``scenario`` to fill (to keep
            it, e.g. for a plot, or to choose its limits); default a new one of the strategy's
            method (:data:`COVERAGE_METHODS`: ``"boxes"`` needs ``method="boxes"``, ``"cells"``
            ``method="dyadic"``, ``"balls"`` takes either).
        progress: show a progress bar (tqdm; also off when stderr is not a terminal).
        strategy: how start points are chosen (see the module docstring; :data:`STRATEGIES`):
            ``"boxes"`` (default: demonstrate from the uncovered box of the exact box coverage
            with the most uncredited volume; a box left whole is split in two), ``"cells"``
            (the centre of the largest uncertified cell of the dyadic partition; a cell its own
            ball does not contain is split to the ball's size) or ``"balls"`` (the uncovered
            point farthest from every ball, :meth:`Coverage.next_uncovered`, with the
            coverage's own adaptive refinement).
        cell_order: ``"cells"``: which uncertified cells go first: ``"largest"`` (default,
            breadth first: later cells are often certified by earlier balls without a
            demonstration of their own, the fewest demonstrations to a high target) or
            ``"fitted"`` (first the cells already split to their parent ball's size: certified
            coverage grows from the start even when balls are small, at the price of more
            demonstrations in all; for budgets that will not reach the target).
        max_splits: ``"cells"``: most halvings of one split (at most ``2^max_splits`` children).
        max_failed_splits: ``"boxes"`` and ``"cells"``: a box (cell) whose demonstration fails
            is halved; after this many failed generations in a row its region is given up (left
            uncovered, counted in ``settings["boxes_given_up"]`` / ``["cells_given_up"]``).
        refine: refine every certified demonstration for a larger box
            (:func:`ej_gym.refine.refine_demonstration`: local deformations of its signal, each
            certified from scratch, the largest valid box kept); the gain is recorded per
            demonstration (``refine_gain``) and the time as the ``"refine"`` stage.
        refine_candidates: with ``refine``: most deformed signals certified per demonstration
            (a count, not a time, so the run stays deterministic), an integer >= 1.

    Returns:
        ``(controller, report)``: the :class:`~ej_gym.controller.CertifiedController` of every
        certified ball, in demonstration order, and the :class:`SynthesisReport`.

    Raises:
        ValueError: bad arguments, a non-empty ``coverage`` or one of another scenario, or a
            demonstrator that does not pickle for a parallel executor.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"synthesize: scenario must be a Scenario, got {type(scenario).__name__}")
    if not callable(getattr(demonstrator, "demonstrate", None)):
        raise ValueError(
            f"synthesize: demonstrator must have a demonstrate(x0, rng) method, got "
            f"{type(demonstrator).__name__}"
        )
    target = float(target_coverage)
    if not 0.0 < target <= 1.0:
        raise ValueError(f"synthesize: target_coverage must be in (0, 1], got {target_coverage}")
    if max_demonstrations is not None and (
        isinstance(max_demonstrations, bool)
        or not isinstance(max_demonstrations, int | np.integer)
        or max_demonstrations < 0
    ):
        raise ValueError(
            f"synthesize: max_demonstrations must be an integer >= 0, got {max_demonstrations!r}"
        )
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit >= 0):
        raise ValueError(f"synthesize: time_limit must be a finite number >= 0, got {time_limit}")
    if max_demonstrations is None and time_limit is None:
        raise ValueError("synthesize: give max_demonstrations or time_limit (the run is unbounded)")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"synthesize: seed must be an integer >= 0, got {seed!r}")
    for name, value in (("estimate_samples", estimate_samples), ("estimate_every", estimate_every),
                        ("final_estimate_samples", final_estimate_samples),
                        ("samples_per_period", samples_per_period)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"synthesize: {name} must be an integer >= 1, got {value!r}")
    if strategy not in STRATEGIES:
        raise ValueError(f"synthesize: strategy must be one of {STRATEGIES}, got {strategy!r}")
    if cell_order not in CELL_ORDERS:
        raise ValueError(f"synthesize: cell_order must be one of {CELL_ORDERS}, got {cell_order!r}")
    for name, value in (("max_splits", max_splits), ("max_failed_splits", max_failed_splits)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"synthesize: {name} must be an integer >= 1, got {value!r}")
    if not isinstance(refine, bool | np.bool_):
        raise ValueError(f"synthesize: refine must be a bool, got {refine!r}")
    if (
        isinstance(refine_candidates, bool)
        or not isinstance(refine_candidates, int | np.integer)
        or refine_candidates < 1
    ):
        raise ValueError(
            f"synthesize: refine_candidates must be an integer >= 1, got {refine_candidates!r}"
        )
    if coverage is None:
        coverage = Coverage(scenario, method=COVERAGE_METHODS[strategy])
    elif not isinstance(coverage, Coverage) or coverage.balls:
        raise ValueError("synthesize: coverage must be an empty Coverage")
    elif strategy != "balls" and coverage.method != COVERAGE_METHODS[strategy]:
        raise ValueError(
            f"synthesize: strategy {strategy!r} needs a Coverage with method="
            f"{COVERAGE_METHODS[strategy]!r}, got method={coverage.method!r}"
        )
    elif coverage.scenario.fingerprint() != scenario.fingerprint():
        raise ValueError("synthesize: coverage is for another scenario")
    elif coverage.design.fingerprint() != scenario.design.fingerprint():
        raise ValueError("synthesize: coverage is for another design than the scenario's")
    owns = isinstance(executor, str)
    ex: Executor = make_executor(executor, workers) if owns else executor  # type: ignore[arg-type]
    if not hasattr(ex, "map"):
        raise ValueError(f"synthesize: executor must be a name or an Executor, got {executor!r}")
    try:
        batch = int(ex.workers if workers is None else workers)
        max_demos = None if max_demonstrations is None else int(max_demonstrations)
        if batch < 1:
            raise ValueError(f"synthesize: workers must be >= 1, got {workers}")
        if not isinstance(ex, LocalExecutor):
            _check_picklable(demonstrator, ex)
        return _run(
            scenario, demonstrator, coverage, ex, batch,
            target=target, max_demos=max_demos,
            time_limit=time_limit, seed=int(seed), per_link=bool(per_link),
            samples_per_period=int(samples_per_period), estimate_samples=int(estimate_samples),
            estimate_every=int(estimate_every), final_samples=int(final_estimate_samples),
            progress=progress, strategy=strategy, cell_order=cell_order,
            max_splits=int(max_splits),
            max_failed_splits=int(max_failed_splits),
            checkpoint=checkpoint, checkpoint_every=float(checkpoint_every), resume=resume,
            handle_signals=bool(handle_signals),
            refine_candidates=int(refine_candidates) if refine else 0,
        )  # fmt: skip
    finally:
        if owns:
            ex.close()


def _run(
    scenario: Scenario,
    demonstrator: Any,
    cov: Coverage,
    ex: Executor,
    batch: int,
    *,
    target: float,
    max_demos: int | None,
    time_limit: float | None,
    seed: int,
    per_link: bool,
    samples_per_period: int,
    estimate_samples: int,
    estimate_every: int,
    final_samples: int,
    progress: bool,
    strategy: str,
    cell_order: str,
    max_splits: int,
    max_failed_splits: int,
    checkpoint: Any = None,
    checkpoint_every: float = 10.0,
    resume: tuple[CertifiedController, Any] | None = None,
    handle_signals: bool = True,
    refine_candidates: int = 0,
) -> tuple[CertifiedController, SynthesisReport]:
    start_time = time.perf_counter()
    interrupt = _Interrupt(handle_signals)
    cells = strategy == "cells"
    boxes = strategy == "boxes"
    given_up: set[int] = set()  # cells: rows left uncovered after failed splits
    fitted: set[int] = set()  # cells: rows split to their parent ball's size (expected to fit)
    failed_generations: dict[int, int] = {}  # cells: row -> failed demonstrations in a row
    estimate = IncrementalEstimate(cov, estimate_samples, seed)
    ctrl = CertifiedController(scenario)
    job = _Job(_JobSpec(scenario, demonstrator, per_link, samples_per_period, refine_candidates))
    settings = {
        "scenario": scenario.name,
        "scenario_fingerprint": scenario.fingerprint(),
        "design_fingerprint": scenario.design.fingerprint(),
        "n_links": scenario.n_links,
        "init_dims": cov.dims,
        "demonstrator": describe_demonstrator(demonstrator),
        "seed": seed,
        "executor": getattr(ex, "name", type(ex).__name__),
        "workers": batch,
        "target_coverage": target,
        "max_demonstrations": max_demos,
        "time_limit": time_limit,
        "per_link": per_link,
        "samples_per_period": samples_per_period,
        "estimate_samples": estimate_samples,
        "estimate_every": estimate_every,
        "strategy": strategy,
        "cell_order": cell_order if cells else None,
        "max_splits": max_splits if cells else None,
        "max_failed_splits": max_failed_splits if cells or boxes else None,
        "refine": {"max_candidates": refine_candidates} if refine_candidates else None,
    }
    replay = _Replay(resume, settings) if resume is not None else None
    rng = np.random.default_rng(seed)
    records: list[DemonstrationRecord] = []
    totals = dict.fromkeys((*STAGES, "executor"), 0.0)
    bar = _Progress(progress, target, f"synthesize {scenario.name}")
    last_est: tuple[float, tuple[float, float]] | None = None
    est_balls = -1  # number of balls when last_est was computed
    stop = None
    round_no = 0
    last_checkpoint = time.perf_counter()
    wait = checkpoint_every

    def make_report(reason: str, samples: int) -> SynthesisReport:
        final = cov.report(samples, rng=seed)
        done = dict(settings)
        done["cells_given_up"] = len(given_up) if cells else None
        done["boxes_given_up"] = final.get("n_given_up_boxes") if boxes else None
        done["executor_restarts"] = int(getattr(ex, "restarts", 0))
        return SynthesisReport(
            settings=done,
            records=tuple(records),
            stop_reason=reason,
            stop_message=STOP_REASONS.get(reason, "the run is in progress"),
            wall_time=time.perf_counter() - start_time,
            stage_times=dict(totals),
            certified_fraction=cov.certified_fraction(),
            estimated={
                "fraction": final["estimated_fraction"],
                "low": final["estimated_ci"][0],
                "high": final["estimated_ci"][1],
                "n_samples": final["estimated_n_samples"],
                "confidence": final["estimated_confidence"],
            },
            coverage=final,
        )

    try:
        while True:
            elapsed = time.perf_counter() - start_time
            if cov.certified_fraction() >= target:
                stop = "target"
            elif max_demos is not None and len(records) >= max_demos:
                stop = "max_demonstrations"
            elif (
                time_limit is not None
                and elapsed >= time_limit
                and (replay is None or replay.done(len(records)))
            ):
                stop = "time_limit"  # never while replaying a resumed run's records
            if stop is not None:
                break
            size = batch if max_demos is None else min(batch, max_demos - len(records))
            points: list[np.ndarray] = []
            propose_times: list[float] = []
            cell_rows: list[int] = []
            box_ids: list[int] = []
            if boxes:
                t0 = time.perf_counter()
                box_ids = [int(i) for i in cov.uncovered_ids(size, skip_negative_tags=True)]
                for bid in box_ids:
                    points.append(cov.start_point(bid))
                share = (time.perf_counter() - t0) / max(1, len(box_ids))
                propose_times = [share] * len(box_ids)
                size = 0
            if cells:
                t0 = time.perf_counter()
                cell_rows = _next_cells(
                    cov, size, given_up, fitted if cell_order == "fitted" else set()
                )
                for r in cell_rows:
                    lo, hi = cov.cell_bounds(r)
                    points.append(0.5 * (lo + hi))
                share = (time.perf_counter() - t0) / max(1, len(cell_rows))
                propose_times = [share] * len(cell_rows)
                size = 0
            for _ in range(size):
                t0 = time.perf_counter()
                p = cov.next_uncovered(rng)
                if p is not None and any(np.array_equal(p, q) for q in points):
                    p = cov.sample(1, rng)[0]  # e.g. the Init centre again while no ball exists
                propose_times.append(time.perf_counter() - t0)
                if p is None:
                    break
                points.append(p)
            totals["propose"] += sum(propose_times)
            if not points:
                stop = (
                    "boxes_exhausted" if boxes else "cells_exhausted" if cells else "no_uncovered"
                )
                break
            first = len(records)
            items = [
                _JobItem(first + j, p, cov.initial_state(p), seed) for j, p in enumerate(points)
            ]
            t0 = time.perf_counter()
            results = replay.map(ex, job, items) if replay is not None else ex.map(job, items)
            totals["executor"] += time.perf_counter() - t0
            if len(results) != len(items):
                raise RuntimeError(
                    f"synthesize: the executor returned {len(results)} results for {len(items)} "
                    "jobs"
                )
            for j, (item, res) in enumerate(zip(items, results, strict=True)):
                if res.index != item.index:
                    raise RuntimeError("synthesize: the executor did not preserve the item order")
                times = {"propose": propose_times[j], **res.times, "coverage": 0.0, "estimate": 0.0}
                ball_index = None
                stage, reason = res.failure_stage, res.failure
                if res.ball is not None:
                    t0 = time.perf_counter()
                    try:
                        ball_index = ctrl.add(res.ball)
                    except ValueError as exc:
                        stage, reason = "controller", str(exc)
                    else:
                        if boxes and cov.has_box(box_ids[j]):
                            cov.set_box_tag(box_ids[j], 0)  # a success resets its generation
                        cov.add(res.ball, refine=not cells)
                    times["coverage"] = time.perf_counter() - t0
                if boxes:
                    t0 = time.perf_counter()
                    _after_box(cov, box_ids[j], max_failed_splits)
                    times["coverage"] += time.perf_counter() - t0
                if cells:
                    t0 = time.perf_counter()
                    _refine_cell(
                        cov, cell_rows[j], None if ball_index is None else res.ball,
                        max_splits, max_failed_splits, failed_generations, given_up, fitted,
                    )  # fmt: skip
                    times["coverage"] += time.perf_counter() - t0
                last_of_run = max_demos is not None and item.index + 1 >= max_demos
                est = None
                if len(ctrl) == est_balls:
                    est = last_est
                elif (item.index + 1) % estimate_every == 0 or last_of_run:
                    t0 = time.perf_counter()
                    e = estimate.update()
                    times["estimate"] = time.perf_counter() - t0
                    est, est_balls = (e.fraction, (e.low, e.high)), len(ctrl)
                    last_est = est
                for key in ("demonstrate", "certify", "refine", "coverage", "estimate"):
                    totals[key] += times[key]
                cert = res.certificate if ball_index is not None else None
                records.append(
                    DemonstrationRecord(
                        index=item.index,
                        round=round_no,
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
                        elapsed=time.perf_counter() - start_time,
                        times=times,
                        stats=res.stats,
                        refine_gain=None if cert is None else cert.get("refine_gain"),
                    )
                )
            round_no += 1
            bar.update(
                cov.certified_fraction(), len(records), len(ctrl),
                time.perf_counter() - start_time, None if last_est is None else last_est[0],
            )  # fmt: skip
            if interrupt.requested and (replay is None or replay.done(len(records))):
                stop = "interrupted"
                break
            if checkpoint is not None and time.perf_counter() - last_checkpoint >= wait:
                t0 = time.perf_counter()
                checkpoint(ctrl, make_report("running", estimate_samples))
                last_checkpoint = time.perf_counter()
                # a checkpoint grows with the controller: keep it to a tenth of the run's time
                wait = max(checkpoint_every, 9.0 * (last_checkpoint - t0))
    finally:
        bar.close()
        interrupt.restore()
    if replay is not None and not replay.done(len(records)):
        raise ValueError(
            f"synthesize: resume: the run stopped ({stop}) before replaying the "
            f"{replay.n_records} recorded demonstrations: give it at least that budget"
        )
    return ctrl, make_report(str(stop), final_samples)


# -- verification by simulation ------------------------------------------------------------------


class VerificationResult(NamedTuple):
    """Outcome of :func:`verify_controller`.

    Attributes:
        n_samples: initial states simulated; ``n_succeeded``: how many reached the Goal without a
            collision (checked at every sub-sample) by ``t_max``.
        states: (M, 4N) the initial states; ``ball_indices``: (M,) the ball replayed for each.
        succeeded: (M,) bool; ``reasons``: per state, None or why it failed.
        wall_time: s.
    """

    n_samples: int
    n_succeeded: int
    states: np.ndarray
    ball_indices: np.ndarray
    succeeded: np.ndarray
    reasons: tuple[str | None, ...]
    wall_time: float

    @property
    def all_succeeded(self) -> bool:
        """Whether every sampled state succeeded."""
        return self.n_samples > 0 and self.n_succeeded == self.n_samples


def sample_covered_states(
    controller: CertifiedController, n: int, rng: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` initial states of Init inside the controller's balls: the balls in turn (a random
    order), each sampled uniformly in its set on the Init slice (rejection from the set's
    bounding box clipped to the Init box).

    Returns:
        ``(states (n, 4N), points (n, D) in Init coordinates, ball (n,) the ball sampled)``.

    Raises:
        ValueError: no ball meets Init (nothing to sample).
    """
    gen = np.random.default_rng(rng)
    scen, design = controller.scenario, controller.design
    cov = Coverage(scen, design)
    forms = QuadraticForms(scen.n_links, 2 if cov.velocity else 1)
    boxes: list[tuple[int, np.ndarray, np.ndarray]] = []
    for j, ball in enumerate(controller.balls):
        forms.append(ball, design)
        bb = forms.bbox(j)
        if bb is None:
            continue
        lo = np.maximum(bb[0].T.reshape(-1), cov.low)  # (N, m) -> Init order (q..., dq...)
        hi = np.minimum(bb[1].T.reshape(-1), cov.high)
        if np.all(lo <= hi):
            boxes.append((j, lo, hi))
    if not boxes:
        raise ValueError("sample_covered_states: no ball of the controller meets Init")
    order = gen.permutation(len(boxes))
    points = np.empty((int(n), cov.dims))
    which = np.empty(int(n), dtype=np.int64)
    filled = 0
    turn = 0
    dead: set[int] = set()
    while filled < n:
        if len(dead) == len(boxes):
            raise ValueError("sample_covered_states: could not sample inside any ball in Init")
        k = int(order[turn % len(boxes)])
        turn += 1
        if k in dead:
            continue
        j, lo, hi = boxes[k]
        for _ in range(50):
            cand = lo + (hi - lo) * gen.random((64, cov.dims))
            inside = controller.balls[j].contains_xi(cov.to_xi(cand), design)
            if inside.any():
                points[filled] = cand[int(np.argmax(inside))]
                which[filled] = j
                filled += 1
                break
        else:
            dead.add(k)
    states = (
        np.stack([cov.initial_state(z) for z in points]) if n else np.zeros((0, 4 * scen.n_links))
    )
    return states, points, which


def verify_controller(
    controller: CertifiedController,
    n_samples: int = 200,
    seed: int = 0,
    *,
    samples_per_period: int = 8,
    substeps: int = 2,
) -> VerificationResult:
    """Simulate covered initial states in plant mode under the controller's choice of ball.

    States come from :func:`sample_covered_states`; each is replayed with the signal of the ball
    :meth:`CertifiedController.select` picks (the sampled ball if rounding puts the state just
    outside every ball). The plant is RK4 on the nonlinear arm under the linearizing feedback
    (:class:`~ej_gym.simulate.PlantClosedLoop`, the plant equal to the model, no torque limits),
    ``samples_per_period * substeps`` steps per control period. A state succeeds when at some
    sub-sample ``t <= t_max`` the arm is in the Goal and no sub-sample up to ``t`` collides.

    Raises:
        ValueError: an empty controller, or no ball meets Init.
    """
    from ej_gym.simulate import PlantClosedLoop

    t_start = time.perf_counter()
    if len(controller) == 0:
        raise ValueError("verify_controller: the controller has no balls")
    scen, design = controller.scenario, controller.design
    n = scen.n_links
    s = int(samples_per_period)
    states, _, sampled = sample_covered_states(controller, int(n_samples), seed)
    chosen = np.asarray(controller.select(states), dtype=np.int64).reshape(-1)
    chosen = np.where(chosen < 0, sampled, chosen)
    dt = scen.control_period
    loop = PlantClosedLoop(scen.dynamics, design, dt / s, substeps=int(substeps))
    m = states.shape[0]
    signals = [controller.balls[int(j)].v for j in chosen]
    lengths = np.array([v.shape[0] for v in signals])
    periods = min(int(lengths.max()), scen.max_steps)
    vs = np.stack([np.concatenate([v, np.repeat(v[-1:], periods - v.shape[0], 0)])
                   if v.shape[0] < periods else v[:periods] for v in signals])  # fmt: skip
    succeeded = np.zeros(m, dtype=bool)
    failed = np.zeros(m, dtype=bool)
    reasons: list[str | None] = [None] * m

    def check(q: np.ndarray, t: float) -> None:
        """Decide the undecided states at one sub-sample: a collision fails, the Goal succeeds."""
        open_ = ~(succeeded | failed)
        hit = open_ & scen.in_collision(q)
        for b in np.flatnonzero(hit):
            reasons[b] = f"collision at t = {t:.3f} s (ball {int(chosen[b])})"
        failed[hit] = True
        succeeded[open_ & ~hit & scen.in_goal(q)] = True

    x = states.copy()
    check(x[:, :n], 0.0)
    for k in range(periods):
        if np.all(succeeded | failed):
            break
        ended = ~(succeeded | failed) & (lengths <= k)
        for b in np.flatnonzero(ended):
            reasons[b] = f"never in the Goal during its signal (ball {int(chosen[b])})"
        failed[ended] = True
        vk = np.ascontiguousarray(vs[:, k])
        for sub in range(s):
            res = loop.step(x, vk)
            bad = ~np.asarray(res.ok) & ~(succeeded | failed)
            for b in np.flatnonzero(bad):
                reasons[b] = "the plant-mode integration failed (non-finite state)"
            failed[bad] = True
            x = np.where(np.asarray(res.ok)[:, None], res.x, x)
            check(x[:, :n], dt * (k + (sub + 1) / s))
    for b in np.flatnonzero(~(succeeded | failed)):
        reasons[b] = f"never in the Goal by t_max = {scen.t_max} s (ball {int(chosen[b])})"
    return VerificationResult(
        n_samples=int(states.shape[0]),
        n_succeeded=int(succeeded.sum()),
        states=states,
        ball_indices=chosen,
        succeeded=succeeded,
        reasons=tuple(reasons),
        wall_time=time.perf_counter() - t_start,
    )
