"""What a synthesis run reports: one :class:`DemonstrationRecord` per demonstration and the
:class:`SynthesisReport` of the run, both frozen and turned into plain JSON-ready values by
``to_dict``.

The report's ``settings`` are the run's :class:`~ej_gym.synthesis.config.SynthesisConfig` as
recorded (:func:`run_settings`), with what the run resolved: the scenario's and the design's
fingerprints, the demonstrator, the executor and the start points per round. A resumed run
compares them with the run it continues (:data:`~ej_gym.synthesis.resume.RESUME_KEYS`).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Any

import numpy as np

from ej_gym.demonstrators.protocol import DescribedDemonstrator
from ej_gym.synthesis.config import CONFIG_FIELDS, SynthesisConfig, setting_of
from ej_gym.task.scenario import Scenario

__all__ = [
    "STAGES",
    "STOP_REASONS",
    "DemonstrationRecord",
    "SynthesisReport",
    "describe_demonstrator",
    "run_settings",
    "to_plain",
]

STAGES: tuple[str, ...] = ("propose", "demonstrate", "certify", "refine", "coverage", "estimate")
"""The timed stages of one demonstration: proposing its start point, demonstrating, certifying,
refining it for a larger box (:mod:`ej_gym.synthesis.refine`; 0 when off), adding the ball
(controller and coverage partition), estimating the coverage (Monte Carlo)."""

STOP_REASONS: dict[str, str] = {
    "target": "the certified coverage reached the target",
    "max_demonstrations": "the demonstration budget is spent",
    "time_limit": "the time limit was reached",
    "no_uncovered": "no uncovered point of Init was found (every probe is covered)",
    "cells_exhausted": "every uncertified cell left was given up (its demonstrations failed)",
    "boxes_exhausted": "every uncovered box left was given up (its demonstrations failed)",
    "interrupted": "the run was interrupted (SIGINT or SIGTERM); what was done is kept",
    "target_unreachable": "the target is out of reach: more of Init collides than it leaves "
    "(every certified state is collision-free); give a lower target",
}
"""Why a run stopped (:attr:`SynthesisReport.stop_reason`), and the same in words
(:attr:`SynthesisReport.stop_message`)."""


def to_plain(obj: Any) -> Any:
    """``obj`` as JSON-ready Python values (numpy to lists and floats, non-finite floats to
    their names, unknown objects to str)."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else str(f)
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.bool_):
        return bool(obj)
    return str(obj)


def describe_demonstrator(demonstrator: Any) -> dict[str, Any]:
    """``{"class": module.Class, "description": ...}`` of a demonstrator: its own one-line
    description (:class:`~ej_gym.demonstrators.protocol.DescribedDemonstrator`), else None."""
    cls = type(demonstrator)
    text: str | None = None
    if isinstance(demonstrator, DescribedDemonstrator):
        text = demonstrator.description or None
    return {
        "class": f"{cls.__module__}.{cls.__qualname__}",
        "description": None if text is None else str(text),
    }


def run_settings(
    scenario: Scenario,
    demonstrator: Any,
    config: SynthesisConfig,
    *,
    init_dims: int,
    executor: str,
    workers: int,
) -> dict[str, Any]:
    """The ``settings`` a run records (before the counts known only at its end).

    Args:
        scenario: the task; its name and fingerprint, its design's fingerprint are recorded.
        demonstrator: recorded by :func:`describe_demonstrator`.
        config: the run's settings: every field its metadata marks as recorded
            (:class:`~ej_gym.synthesis.config.Setting`), in field order; those of another
            strategy are recorded as None.
        init_dims: dimensions of Init (the coverage's ``dims``).
        executor: the executor's name.
        workers: start points per round, as resolved.
    """
    settings: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_fingerprint": scenario.fingerprint(),
        "design_fingerprint": scenario.design.fingerprint(),
        "n_links": scenario.n_links,
        "init_dims": init_dims,
        "demonstrator": describe_demonstrator(demonstrator),
        "seed": config.seed,
        "executor": executor,
        "workers": workers,
    }
    for name in CONFIG_FIELDS:
        s = setting_of(name)
        if not s.recorded or name in settings:
            continue
        applies = not s.applies or config.strategy in s.applies
        settings[name] = getattr(config, name) if applies else None
    # recorded in this form since refining existed (a resumed run compares it)
    settings["refine"] = {"max_candidates": config.refine_candidates} if config.refine else None
    return settings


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
            refining the demonstration (:attr:`ej_gym.synthesis.refine.RefinedDemonstration.gain`,
            >= 0); None without refining or on failure.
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
        plain: dict[str, Any] = to_plain(dataclasses.asdict(self))
        return plain


@dataclasses.dataclass(frozen=True)
class SynthesisReport:
    """What a :func:`~ej_gym.synthesis.synthesize` run did.

    Attributes:
        settings: the run's settings (scenario name and fingerprint, design fingerprint,
            demonstrator, seed, executor, workers, target, budgets, certificate options).
        records: one :class:`DemonstrationRecord` per demonstration, in index order.
        stop_reason: a key of ``STOP_REASONS``: ``"target"``, ``"max_demonstrations"``,
            ``"time_limit"``, ``"no_uncovered"``, ``"cells_exhausted"``, ``"boxes_exhausted"``,
            ``"interrupted"`` or ``"target_unreachable"``; ``stop_message``: the same in words.
        wall_time: s, the whole run.
        stage_times: total seconds per stage (:data:`STAGES`; ``demonstrate`` and ``certify``
            summed over the workers) and ``executor``: the wall time spent waiting for the
            executor's rounds.
        certified_fraction: final certified coverage (a lower bound); with deep counts, at
            least the last record's (the counts deferred by the last round are made at the end).
        estimated: final Monte Carlo coverage ``{"fraction", "low", "high", "n_samples",
            "confidence"}`` (NOT a bound).
        coverage: :meth:`Coverage.report` at the end.
        final_recounts: with ``recount_share``, the recounts made after the demonstrations
            ``{"counts", "seconds", "deeper_counts", "deeper_seconds", "certified_before",
            "certified_after", "elapsed", "complete", "target"}``: the counts made, their wall
            time (s), how many of them were the deeper counts made first and the wall time
            until these ended (s, the counts the last round deferred included), the certified
            fraction before and after them, the wall time since the run started once they
            ended (s), whether every box due was recounted (False: the target, the time limit
            or a signal ended them) and whether they reached the target; None when none were
            made. Reports written before the deeper counts have no ``deeper_*`` or ``target``
            keys.
        schedule: how the run's rounds and counts went: ``{"lookahead", "ahead_rounds",
            "adaptive_counts", "warm_up_seconds", "first_round", "kinds", "events"}``: the rounds
            proposed ahead of the coverage (:class:`~ej_gym.synthesis.config.SynthesisConfig`
            ``lookahead`` as the run used it), how many rounds were proposed ahead, whether the
            adaptive count schedule ran, the wall time of the kernels' warm-up on the workers
            before the first round (s), the wall time since the start when the first round was
            handed to the executor (s, None before), per kind of work the seconds spent and the
            certified fraction gained (``{"demonstrate": {"seconds", "gain"}, "deeper":
            {"chunks", "counts", "seconds", "gain"}, "recount": {...}}``, None without the
            adaptive schedule) and the chunks of counts made between rounds, in order (each a
            :class:`~ej_gym.synthesis.schedule.CountEvent` as a dict: ``after``, ``kind``,
            ``asked``, ``made``, ``seconds``, ``certified_before``, ``certified_after``; a resumed
            run makes them again). None in reports written before it.
        init_collisions: how much of Init collides
            (:meth:`ej_gym.synthesis.reach.InitCollisions.to_dict`: ``n_samples``,
            ``n_colliding``, ``free_fraction``, ``free_high``, ``confidence``): ``free_high``
            bounds the certified fraction any run reaches; None in reports written before it.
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
    final_recounts: dict[str, Any] | None = None
    init_collisions: dict[str, Any] | None = None
    schedule: dict[str, Any] | None = None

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
    def failures_by_stage(self) -> dict[str | None, int]:
        """Failures counted by the stage that failed."""
        return dict(Counter(r.failure_stage for r in self.records if not r.success))

    @property
    def target_reached(self) -> bool:
        """Whether the certified fraction reached the target."""
        return bool(self.certified_fraction >= self.settings["target_coverage"])

    @property
    def deltas(self) -> list[float]:
        """The certified single-ball radii of the successful demonstrations."""
        return [float(r.delta) for r in self.records if r.success and r.delta is not None]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (records as a list of dicts, plus the derived counts)."""
        deltas = self.deltas
        plain: dict[str, Any] = to_plain(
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
                "final_recounts": self.final_recounts,
                "init_collisions": self.init_collisions,
                "schedule": self.schedule,
                "delta_max": max(deltas) if deltas else None,
                "delta_min": min(deltas) if deltas else None,
                "records": [r.to_dict() for r in self.records],
            }
        )
        return plain
