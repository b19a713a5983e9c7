"""Comparison of demonstrators on one scenario: per-demonstration metrics, synthesis runs, tables,
plots and a benchmark database that Planner Arena and plain SQL can read (issue 7).

:func:`run_comparison` does two things for every demonstrator of a :class:`ComparisonConfig`:

1. **Runs.** For every seed and Init sample index it demonstrates from the same initial state
   (:func:`init_sample`: uniform in Init from ``default_rng([seed, sample, 0])``; the
   demonstrator's generator is ``default_rng([seed, sample, 1])``, the same for every
   demonstrator) and measures the demonstration (:func:`measure_demonstration`,
   :class:`RunResult`): success, the failure reason, planning time, joint-space path length,
   trajectory duration, peak motor torque, and the certificate (single-ball ``delta``, per-link
   ``deltas``, the per-link box's share of Init, the single ball's certified share of Init).
   The runs go through an executor (:func:`ej_gym.executors.make_executor`: in-process, process
   pool or Ray) in chunks, with a tqdm bar (runs, rate, ETA), each chunk appended to
   ``runs.csv`` as it finishes.
2. **Synthesis.** For the first ``synthesis_seeds`` seeds it runs
   :func:`ej_gym.synthesis.synthesize` with the demonstrator (target 99 % certified coverage,
   budget ``synthesis_time`` s and/or ``synthesis_demos`` demonstrations, the same executor) and
   records the demonstrations and wall time to reach 90 % and 99 % certified coverage (None when
   not reached within the budget) and the coverage after the budget (:class:`SynthesisResult`;
   the coverage curve goes to ``synthesis_curves.csv``).

Resuming. ``--out DIR`` is the state: a rerun with the same folder skips the runs already in
``runs.csv`` (key: demonstrator, seed, sample) and the synthesis runs already in
``synthesis.csv`` (key: demonstrator, seed), and appends the rest. A partial trailing line left
by an interrupt is cut off before anything is appended (every record is one physical line:
strings are written without line breaks). More samples, seeds or demonstrators extend a
comparison; settings that change the measurements (scenario, planning time limits, certificate
kind, synthesis budget) must match the folder's ``comparison.json``, otherwise it is an error.

Outputs (:func:`write_report`, recomputed from the CSV files after every run): ``runs.csv``,
``synthesis.csv``, ``synthesis_curves.csv``, ``summary.md`` (medians and interquartile ranges),
``coverage_vs_demonstrations.png``, ``coverage_vs_time.png``, ``delta_distributions.png``, the
OMPL benchmark logs ``demonstrations.log`` and ``synthesis.log`` and ``benchmark.db``.

The benchmark database. OMPL's ``ompl::tools::Benchmark`` runs OMPL planners on one
``SimpleSetup``; our demonstrators (planning, smoothing, timing, simulation, certification) do not
fit it, so this module writes the *log format* that ``Benchmark::saveResultsToStream`` writes and
that ``ompl_benchmark_statistics`` (``ompl/_benchmark_statistics.py``) parses, and runs that
script to make the SQLite database Planner Arena reads. Two experiments:
``<scenario>-demonstrations`` (one "planner" per demonstrator, one run per demonstration,
properties ``time`` (planning time, s), ``solved`` (certified), ``solution length`` (rad),
``trajectory duration``, ``peak torque``, ``delta``, ``delta link k``, ``per link box fraction``,
``ball certified fraction``, ... as ``runs`` columns) and ``<scenario>-synthesis`` (one run per
synthesis, its coverage curve as ``progress`` rows: time, demonstrations, certified and estimated
coverage).

Timings are wall-clock on whatever machine runs the comparison; with a process pool the
workers share the CPUs, so planning times are those of a loaded machine. Every worker process
makes one untimed warm-up demonstration with each demonstrator first (:data:`WARMUP_SEED`), so
compilation is not in the times; a synthesis run has no warm-up (its times are end to end).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import pickle
import platform
import re
import shlex
import socket
import subprocess
import sys
import time
import uuid
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RUN_FIELDS",
    "SYNTHESIS_FIELDS",
    "THRESHOLDS",
    "WARMUP_SEED",
    "ComparisonConfig",
    "ComparisonResult",
    "DemonstratorSpec",
    "RunResult",
    "SynthesisResult",
    "benchmark_log_text",
    "build_benchmark_database",
    "build_demonstrator",
    "init_sample",
    "main",
    "measure_demonstration",
    "parse_demonstrator",
    "run_comparison",
    "summary_markdown",
    "write_report",
]

THRESHOLDS: tuple[float, float] = (0.90, 0.99)
"""Certified coverage levels whose demonstrations and wall time are reported; the synthesis runs
stop at the last."""

SETTLING_FRACTION = 0.02
"""The trajectory duration is the settling time: the last sub-sample at which the largest joint
speed exceeds this fraction of its peak (the nominal of a sampled signal keeps a small, slowly
decaying residual motion after the reference stops, so an absolute threshold would measure that)."""


# -- demonstrators -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DemonstratorSpec:
    """A demonstrator of the comparison.

    Attributes:
        label: the canonical name used in every output (``RRTConnect``, ``kinodynamic``,
            ``witness``, ``sb3``, ``sb3:PATH``).
        kind: ``"geometric"`` (an OMPL geometric planner), ``"kinodynamic"``, ``"sb3"`` or
            ``"witness"``.
        planner: the ``ompl.geometric`` class name for ``"geometric"``, else None.
        path: the policy path of ``sb3:PATH``, else None.
    """

    label: str
    kind: str
    planner: str | None = None
    path: str | None = None


def parse_demonstrator(text: str) -> DemonstratorSpec:
    """The :class:`DemonstratorSpec` of a ``--demonstrators`` entry.

    Accepted: any OMPL geometric planner name (case-insensitive, from
    :func:`planners.ompl_geometric.geometric_planner_names`), ``kinodynamic``, ``witness``,
    ``sb3`` or ``sb3:PATH`` (a Stable-Baselines3 policy, built by
    :func:`ej_gym.cli.make_demonstrator` when it supports it).

    Raises:
        ValueError: an unknown or empty name, or a planner name while OMPL does not import.
    """
    raw = str(text).strip()
    low = raw.lower()
    if not raw:
        raise ValueError("demonstrators: an empty demonstrator name")
    if low == "kinodynamic":
        return DemonstratorSpec("kinodynamic", "kinodynamic")
    if low == "witness":
        return DemonstratorSpec("witness", "witness")
    if low == "sb3" or low.startswith("sb3:"):
        path = raw.split(":", 1)[1] if ":" in raw else None
        if path is not None and not path:
            raise ValueError("demonstrators: 'sb3:' needs a policy path after the colon")
        return DemonstratorSpec(raw if path is not None else "sb3", "sb3", path=path)
    try:
        from planners.ompl_geometric import geometric_planner_names

        names = geometric_planner_names()
    except ImportError as exc:
        raise ValueError(
            f"demonstrators: {raw!r} looks like an OMPL planner, but OMPL does not import "
            f"({type(exc).__name__}: {exc}); 'witness' needs no OMPL"
        ) from None
    by_lower = {n.lower(): n for n in names}
    if low not in by_lower:
        raise ValueError(
            f"demonstrators: unknown {raw!r}; choose an OMPL geometric planner "
            f"({', '.join(names)}), kinodynamic, witness or sb3[:PATH]"
        )
    name = by_lower[low]
    return DemonstratorSpec(name, "geometric", planner=name)


def build_demonstrator(
    spec: DemonstratorSpec, scenario: Any, plan_time: float, kinodynamic_time: float
) -> Any:
    """A :class:`~ej_gym.demonstrator.Demonstrator` for ``spec``.

    Args:
        spec: from :func:`parse_demonstrator`.
        scenario: the task.
        plan_time: the geometric planners' time limit per attempt, s.
        kinodynamic_time: the kinodynamic planner's time limit, s.

    Raises:
        ValueError: ``sb3`` while :func:`ej_gym.cli.make_demonstrator` does not support it, or
            a policy it cannot load.
    """
    if spec.kind == "geometric":
        from planners.ompl_geometric import OMPLDemonstrator

        return OMPLDemonstrator(scenario, planner=spec.planner, time_limit=float(plan_time))
    if spec.kind == "kinodynamic":
        from planners.ompl_control import KinodynamicDemonstrator

        return KinodynamicDemonstrator(scenario, time_limit=float(kinodynamic_time))
    from ej_gym.cli import make_demonstrator

    if spec.kind == "witness":
        return make_demonstrator("witness", scenario, plan_time)[0]
    if spec.kind == "sb3":
        try:
            return make_demonstrator(spec.label, scenario, plan_time)[0]
        except ValueError as exc:
            if "unknown" in str(exc):
                raise ValueError(
                    f"demonstrators: {spec.label!r}: this ej_gym.cli.make_demonstrator does not "
                    "support Stable-Baselines3 policies (sb3[:PATH]) yet"
                ) from None
            raise
    raise ValueError(f"build_demonstrator: unknown kind {spec.kind!r}")


def init_sample(scenario: Any, seed: int, sample: int) -> tuple[np.ndarray, np.ndarray]:
    """``(point, x0)``: the Init point (``q``, or ``(q, dq)`` with a velocity box) of run
    ``(seed, sample)``, uniform in Init from ``default_rng([seed, sample, 0])``, and its state
    (4N,). The same for every demonstrator, and independent of how many samples are drawn."""
    s = scenario.init.sample(np.random.default_rng([int(seed), int(sample), 0]))
    if scenario.init.has_velocity:
        return np.concatenate([s.q, s.dq]), scenario.initial_state(s.q, s.dq)
    return np.array(s.q), scenario.initial_state(s.q)


# -- one demonstration ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunResult:
    """The measurements of one demonstration (one row of ``runs.csv``).

    Attributes:
        demonstrator: the demonstrator's label; ``seed``, ``sample``: the run's key.
        q0: the start configuration, rad.
        demonstrated: the demonstrator returned a demonstration.
        certified: its certificate is valid (``delta > 0``): the run's success.
        failure_stage: ``"demonstrate"`` or ``"certify"`` (None on success).
        failure: why, in words (None on success).
        planning_time: the planner's own time (``total_planning_time`` or ``planning_time``
            of its statistics), else the whole ``demonstrate`` call, s.
        demonstrate_time: wall time of the ``demonstrate`` call (planning, smoothing, timing,
            the demonstrator's own checks), s; ``certify_time``: of the certification, s.
        path_length: joint-space length of the nominal, ``sum ||q(t_{m+1}) - q(t_m)||_2`` over
            the certificate's sub-samples, rad (None without a demonstration).
        planner_path_length: the demonstrator's reported path length (the shortcut planner
            path for the geometric planners), rad, or None.
        duration: the nominal's settling time: the last sub-sample time at which
            ``max_i |dq_i|`` exceeds :data:`SETTLING_FRACTION` of its peak, s (the same measure
            for every demonstrator).
        planner_duration: the motion's duration as the demonstrator reports it (the timed
            spline's for the geometric planners), s, or None.
        goal_time: when the nominal first enters Goal, s; ``arrival_time``: the certificate's
            chosen arrival time, s.
        peak_torque: ``max |u_i(t)|`` of the linearizing motor torque
            (:meth:`ej_gym.dynamics.ElasticArm.linearizing_torque`) along the nominal, at the
            sub-samples (both one-sided limits at the control-period boundaries, where ``v``
            jumps), N m.
        peak_action: ``max |v| / action_scale``.
        delta: the single-ball radius (psi units), 0 when not certified.
        deltas: the per-link radii, or None.
        box_fraction: the share of Init's (rest-slice) volume inside the per-link set's box
            ``|q_i - q0_i| <= deltas_i / sqrt((P_i)_11)`` (exact for a rest ``x0``), or None.
        ball_certified_fraction: the certified (lower-bound) coverage of Init by this ball alone
            (:class:`ej_gym.coverage.Coverage`), or None.
        binding: ``"goal"`` or ``"unsafe"`` (what limits delta), or None.
    """

    demonstrator: str
    seed: int
    sample: int
    q0: tuple[float, ...]
    demonstrated: bool
    certified: bool
    failure_stage: str | None
    failure: str | None
    planning_time: float | None
    demonstrate_time: float
    certify_time: float | None
    path_length: float | None
    planner_path_length: float | None
    duration: float | None
    planner_duration: float | None
    goal_time: float | None
    arrival_time: float | None
    peak_torque: float | None
    peak_action: float | None
    delta: float | None
    deltas: tuple[float, ...] | None
    box_fraction: float | None
    ball_certified_fraction: float | None
    binding: str | None

    @property
    def key(self) -> tuple[str, int, int]:
        """``(demonstrator, seed, sample)``."""
        return (self.demonstrator, self.seed, self.sample)

    def to_row(self) -> dict[str, str]:
        return _to_row(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> RunResult:
        return _from_row(cls, row)


def _per_link_box_fraction(scenario: Any, q0: np.ndarray, deltas: np.ndarray) -> float:
    """Share of Init's q-box inside ``|q_i - q0_i| <= deltas_i / sqrt((P_i)_11)``."""
    init = scenario.init
    half = np.asarray(deltas, dtype=np.float64) / np.sqrt(scenario.design.overshoot_factor)
    lo = np.maximum(init.q_low, q0 - half)
    hi = np.minimum(init.q_high, q0 + half)
    width = init.q_high - init.q_low
    frac = 1.0
    for i in range(q0.shape[0]):
        if width[i] > 0:
            frac *= max(0.0, hi[i] - lo[i]) / width[i]
        elif abs(q0[i] - init.q_low[i]) > half[i]:
            return 0.0
    return float(frac)


def _peak_torque(scenario: Any, cert: Any) -> float:
    """``max |u|`` along the certificate's nominal at its sub-samples, N m (see
    :attr:`RunResult.peak_torque`)."""
    s = int(cert.samples_per_period)
    v = np.asarray(cert.v)
    steps = v.shape[0]
    idx = np.arange(steps)[:, None] * s + np.arange(s + 1)[None, :]  # (steps, S + 1)
    xi = cert.nominal_xi[idx.ravel()]
    w = scenario.design.feedback(xi, np.repeat(v, s + 1, axis=0))
    x = scenario.dynamics.state_from_xi(xi)
    return float(np.max(np.abs(scenario.dynamics.linearizing_torque(x, w))))


def _clean(text: Any) -> str:
    """One line of text (CSV records are one physical line each)."""
    return re.sub(r"\s+", " ", str(text)).strip()


def _stat(stats: dict[str, Any], *names: str) -> float | None:
    for name in names:
        value = stats.get(name)
        if isinstance(value, int | float | np.integer | np.floating) and math.isfinite(value):
            return float(value)
    return None


def measure_demonstration(
    scenario: Any,
    demonstrator: Any,
    label: str,
    seed: int,
    sample: int,
    *,
    per_link: bool = True,
    samples_per_period: int = 8,
) -> RunResult:
    """Demonstrate from run ``(seed, sample)``'s initial state (:func:`init_sample`), certify
    the rollout from scratch (:func:`ej_gym.certify.certify_rollout`) and measure it.

    A demonstrator that raises is recorded as a failure (``"raised TypeError: ..."``), like one
    that returns None (its ``last_failure``).

    Args:
        scenario: the task.
        demonstrator: a :class:`~ej_gym.demonstrator.Demonstrator`.
        label: its name in the outputs.
        seed, sample: the run's key (integers >= 0).
        per_link: also certify per-link radii.
        samples_per_period: the certificate's sub-samples per control period.
    """
    from ej_gym.certify import certify_rollout
    from ej_gym.coverage import Coverage

    seed, sample = int(seed), int(sample)
    point, x0 = init_sample(scenario, seed, sample)
    n = scenario.n_links
    rng = np.random.default_rng([seed, sample, 1])
    base: dict[str, Any] = {f.name: None for f in dataclasses.fields(RunResult)}
    base.update(demonstrator=label, seed=seed, sample=sample, demonstrated=False, certified=False)
    base["q0"] = tuple(float(a) for a in point[:n])
    t0 = time.perf_counter()
    try:
        demo = demonstrator.demonstrate(x0, rng)
        reason = None if demo is not None else getattr(demonstrator, "last_failure", None)
    except Exception as exc:  # a demonstrator's crash is a result, the comparison goes on
        demo, reason = None, f"raised {type(exc).__name__}: {exc}"
    base["demonstrate_time"] = time.perf_counter() - t0
    stats = dict(demo.stats) if demo is not None else dict(getattr(demonstrator, "last_stats", {}))
    base["planning_time"] = _stat(stats, "total_planning_time", "planning_time")
    if base["planning_time"] is None:
        base["planning_time"] = base["demonstrate_time"]
    if demo is None:
        base.update(failure_stage="demonstrate", failure=_clean(reason or "no demonstration"))
        return RunResult(**base)
    base["demonstrated"] = True
    base["planner_path_length"] = _stat(stats, "path_length")
    base["planner_duration"] = _stat(stats, "duration")
    t1 = time.perf_counter()
    try:
        cert = certify_rollout(
            scenario, demo.x0, demo.v, trajectory=demo.trajectory,
            samples_per_period=samples_per_period, per_link=per_link,
        )  # fmt: skip
    except ValueError as exc:
        base.update(certify_time=time.perf_counter() - t1, failure_stage="certify")
        base["failure"] = _clean(f"certificate rejected the demonstration: {exc}")
        return RunResult(**base)
    base["certify_time"] = time.perf_counter() - t1
    q = cert.nominal_xi[:, :n]
    dq = cert.nominal_xi[:, n : 2 * n]
    speed = np.max(np.abs(dq), axis=1)
    moving = np.flatnonzero(speed > SETTLING_FRACTION * np.max(speed))
    base["path_length"] = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))
    base["duration"] = float(cert.times[moving[-1]]) if moving.size else 0.0
    base["goal_time"] = cert.goal_time
    base["peak_torque"] = _peak_torque(scenario, cert)
    base["peak_action"] = float(np.max(np.abs(demo.v) / scenario.action_scale))
    base["delta"] = float(cert.delta)
    if not cert.valid:
        clear = float(np.min(cert.clearance))
        where = "never enters Goal" if cert.goal_time is None else (
            f"enters Goal at {cert.goal_time:.2f} s")  # fmt: skip
        base.update(failure_stage="certify")
        base["failure"] = (
            f"not certified (delta = 0): the nominal {where}, min clearance {clear:.3g} m"
        )
        return RunResult(**base)
    base.update(certified=True, arrival_time=cert.arrival_time, binding=cert.binding)
    if cert.deltas is not None:
        base["deltas"] = tuple(float(d) for d in cert.deltas)
        base["box_fraction"] = _per_link_box_fraction(scenario, x0[:n], cert.deltas)
    cov = Coverage(scenario)
    cov.add(cert.ball())
    base["ball_certified_fraction"] = float(cov.certified_fraction())
    return RunResult(**base)


WARMUP_SEED = 2**32 - 1
"""Seed of the untimed warm-up demonstration (sample 0) each worker process makes with each
demonstrator before its first run, so that numba compilation and first-call caches (the
geometric planners' goal pools, ...) stay out of the measured times."""


class _RunJob:
    """Picklable job of the executors: ``(label, seed, sample) -> RunResult``. Unpickled once
    per worker process (cached by token, as :mod:`ej_gym.synthesis` does), demonstrators built
    (and warmed up: :data:`WARMUP_SEED`) on first use there."""

    def __init__(self, scenario: Any, settings: dict[str, Any], token: str | None = None) -> None:
        self.scenario = scenario
        self.settings = dict(settings)
        self.token = uuid.uuid4().hex if token is None else token
        self._demonstrators: dict[str, Any] = {}
        self._payload: bytes | None = None

    def __reduce__(self) -> tuple[Any, ...]:
        if self._payload is None:
            self._payload = pickle.dumps((self.scenario, self.settings), pickle.HIGHEST_PROTOCOL)
        return (_job_from_payload, (self.token, self._payload))

    def __call__(self, item: tuple[str, int, int]) -> RunResult:
        label, seed, sample = item
        demonstrator = self._demonstrators.get(label)
        if demonstrator is None:
            s = self.settings
            demonstrator = build_demonstrator(
                parse_demonstrator(label), self.scenario, s["plan_time"], s["kinodynamic_time"]
            )
            self._demonstrators[label] = demonstrator
            if s.get("one_thread"):
                _one_thread()
            # compile and fill caches outside the timed runs
            measure_demonstration(
                self.scenario, demonstrator, label, WARMUP_SEED, 0, per_link=s["per_link"]
            )
        return measure_demonstration(
            self.scenario, demonstrator, label, seed, sample, per_link=self.settings["per_link"]
        )


_WORKER_JOBS: dict[str, _RunJob] = {}


def _one_thread() -> None:
    """One compute thread in this (worker) process for torch and numba's parallel kernels, where
    they are loaded: each worker runs one demonstration at a time, and more threads per worker
    only oversubscribe the cores the workers share (an SB3 policy's rollout: about 1 s instead
    of 0.1 s on 2 cores with 2 workers)."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    if "numba" in sys.modules:
        with contextlib.suppress(Exception):  # numba without a threading layer
            sys.modules["numba"].set_num_threads(1)


def _job_from_payload(token: str, payload: bytes) -> _RunJob:
    job = _WORKER_JOBS.get(token)
    if job is None:
        scenario, settings = pickle.loads(payload)
        job = _WORKER_JOBS[token] = _RunJob(scenario, settings, token)
        while len(_WORKER_JOBS) > 4:
            _WORKER_JOBS.pop(next(iter(_WORKER_JOBS)))
    return job


# -- synthesis -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SynthesisResult:
    """One synthesis run of a demonstrator (one row of ``synthesis.csv``).

    Attributes:
        demonstrator, seed: the key.
        executor, workers: where it ran (``workers``: start points per round).
        time_budget: s, and ``demo_budget``: demonstrations (None: no such limit).
        n_demonstrations, n_successes: demonstrations made and certified.
        wall_time: s; ``stop_reason``: :attr:`ej_gym.synthesis.SynthesisReport.stop_reason`.
        certified_fraction: certified coverage after the budget (a lower bound).
        estimated_fraction, estimated_low, estimated_high: Monte Carlo coverage and its 95 %
            interval after the budget (not a bound).
        demos_to_90, time_to_90, demos_to_99, time_to_99: demonstrations and wall time (s)
            until the certified coverage first reached 90 % / 99 %; None: not reached.
    """

    demonstrator: str
    seed: int
    executor: str
    workers: int
    time_budget: float | None
    demo_budget: int | None
    n_demonstrations: int
    n_successes: int
    wall_time: float
    stop_reason: str
    certified_fraction: float
    estimated_fraction: float | None
    estimated_low: float | None
    estimated_high: float | None
    demos_to_90: int | None
    time_to_90: float | None
    demos_to_99: int | None
    time_to_99: float | None

    @property
    def key(self) -> tuple[str, int]:
        return (self.demonstrator, self.seed)

    def to_row(self) -> dict[str, str]:
        return _to_row(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> SynthesisResult:
        return _from_row(cls, row)


CURVE_FIELDS: tuple[str, ...] = (
    "demonstrator", "seed", "index", "elapsed", "success", "certified_fraction",
    "estimated_fraction",
)  # fmt: skip
"""Columns of ``synthesis_curves.csv``: one row per demonstration of a synthesis run."""


def _threshold_hits(records: Sequence[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for level in THRESHOLDS:
        tag = f"{round(100 * level)}"
        hit = next((r for r in records if r.certified_fraction >= level), None)
        out[f"demos_to_{tag}"] = None if hit is None else int(hit.index) + 1
        out[f"time_to_{tag}"] = None if hit is None else float(hit.elapsed)
    return out


def _synthesis_run(
    scenario: Any,
    spec: DemonstratorSpec,
    config: ComparisonConfig,
    executor: Any,
    seed: int,
) -> tuple[SynthesisResult, list[dict[str, Any]]]:
    """One :func:`~ej_gym.synthesis.synthesize` run and its coverage curve rows."""
    from ej_gym.executors import LocalExecutor
    from ej_gym.synthesis import synthesize

    demonstrator = build_demonstrator(spec, scenario, config.plan_time, config.kinodynamic_time)
    ex = executor
    if not isinstance(ex, LocalExecutor):
        try:
            pickle.dumps(demonstrator, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            print(f"  {spec.label}: the demonstrator does not pickle ({type(exc).__name__}); its "
                  "synthesis runs in-process", file=sys.stderr)  # fmt: skip
            ex = LocalExecutor()
    _, report = synthesize(
        scenario, demonstrator, target_coverage=THRESHOLDS[-1],
        max_demonstrations=config.synthesis_demos, time_limit=config.synthesis_time,
        seed=int(seed), executor=ex, per_link=config.per_link, progress=config.progress,
    )  # fmt: skip
    est = report.estimated
    result = SynthesisResult(
        demonstrator=spec.label, seed=int(seed), executor=ex.name, workers=int(ex.workers),
        time_budget=config.synthesis_time, demo_budget=config.synthesis_demos,
        n_demonstrations=report.n_demonstrations, n_successes=report.n_successes,
        wall_time=float(report.wall_time), stop_reason=report.stop_reason,
        certified_fraction=float(report.certified_fraction),
        estimated_fraction=_finite(est.get("fraction")), estimated_low=_finite(est.get("low")),
        estimated_high=_finite(est.get("high")), **_threshold_hits(report.records),
    )  # fmt: skip
    curve = [
        {"demonstrator": spec.label, "seed": int(seed), "index": int(r.index),
         "elapsed": float(r.elapsed), "success": bool(r.success),
         "certified_fraction": float(r.certified_fraction),
         "estimated_fraction": _finite(r.estimated_fraction)}
        for r in report.records
    ]  # fmt: skip
    return result, curve


def _finite(value: Any) -> float | None:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


# -- configuration -------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ComparisonConfig:
    """What a comparison runs (validated and canonicalised at construction).

    Attributes:
        scenario: a preset name or TOML file.
        demonstrators: ``--demonstrators`` entries (:func:`parse_demonstrator`), stored as their
            canonical labels, duplicates removed.
        samples: Init samples per seed (>= 1).
        seeds: the seeds (distinct integers >= 0).
        plan_time: geometric planners' time limit per attempt, s (> 0).
        kinodynamic_time: the kinodynamic planner's time limit, s (> 0).
        synthesis_time: synthesis time budget per run, s (None: none).
        synthesis_demos: synthesis demonstration budget per run (None: none). With neither
            budget there is no synthesis.
        synthesis_seeds: synthesis runs per demonstrator, for the first this many seeds.
        executor: ``"local"``, ``"process"`` or ``"ray"``; ``workers``: its processes / CPUs.
        per_link: certify per-link radii too.
        progress: show progress bars.
    """

    scenario: str = "paper-5r"
    demonstrators: tuple[str, ...] = ("RRT", "RRTConnect")
    samples: int = 30
    seeds: tuple[int, ...] = (0,)
    plan_time: float = 5.0
    kinodynamic_time: float = 10.0
    synthesis_time: float | None = 60.0
    synthesis_demos: int | None = None
    synthesis_seeds: int = 1
    executor: str = "local"
    workers: int = 1
    per_link: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        from ej_gym.executors import EXECUTORS

        specs = [parse_demonstrator(d) for d in self.demonstrators]
        if not specs:
            raise ValueError("ComparisonConfig.demonstrators: give at least one demonstrator")
        labels = tuple(dict.fromkeys(s.label for s in specs))
        object.__setattr__(self, "demonstrators", labels)
        seeds = tuple(self.seeds)
        if not seeds or any(_bad_int(s, 0) for s in seeds) or len(set(seeds)) != len(seeds):
            raise ValueError(
                f"ComparisonConfig.seeds: need distinct integers >= 0, got {self.seeds!r}"
            )
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        for name, low in (("samples", 1), ("workers", 1), ("synthesis_seeds", 0)):
            if _bad_int(getattr(self, name), low):
                raise ValueError(
                    f"ComparisonConfig.{name}: must be an integer >= {low}, got "
                    f"{getattr(self, name)!r}"
                )
        if self.synthesis_seeds > len(seeds):
            raise ValueError(
                f"ComparisonConfig.synthesis_seeds: {self.synthesis_seeds} > {len(seeds)} seeds"
            )
        for name in ("plan_time", "kinodynamic_time"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ComparisonConfig.{name}: must be a number > 0 s, got {value!r}")
        if self.synthesis_time is not None and not (
            math.isfinite(self.synthesis_time) and self.synthesis_time > 0
        ):
            raise ValueError(
                f"ComparisonConfig.synthesis_time: must be > 0 s or None, got "
                f"{self.synthesis_time!r}"
            )
        if self.synthesis_demos is not None and _bad_int(self.synthesis_demos, 1):
            raise ValueError(
                f"ComparisonConfig.synthesis_demos: must be an integer >= 1 or None, got "
                f"{self.synthesis_demos!r}"
            )
        if self.executor not in EXECUTORS:
            raise ValueError(
                f"ComparisonConfig.executor: {self.executor!r} is not one of {EXECUTORS}"
            )

    @property
    def specs(self) -> tuple[DemonstratorSpec, ...]:
        return tuple(parse_demonstrator(d) for d in self.demonstrators)

    @property
    def synthesis(self) -> bool:
        """Whether there are synthesis runs (a budget and ``synthesis_seeds >= 1``)."""
        budget = self.synthesis_time is not None or self.synthesis_demos is not None
        return budget and self.synthesis_seeds >= 1

    def fixed_settings(self, scenario: Any) -> dict[str, Any]:
        """The settings a resumed comparison must share (``comparison.json``)."""
        return {
            "scenario": scenario.name,
            "scenario_fingerprint": scenario.fingerprint(),
            "plan_time": float(self.plan_time),
            "kinodynamic_time": float(self.kinodynamic_time),
            "per_link": bool(self.per_link),
            "synthesis_time": self.synthesis_time,
            "synthesis_demos": self.synthesis_demos,
        }


def _bad_int(value: Any, low: int) -> bool:
    return isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low


# -- CSV tables ----------------------------------------------------------------------------------

RUN_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RunResult))
"""Columns of ``runs.csv`` (the :class:`RunResult` fields)."""
SYNTHESIS_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SynthesisResult))
"""Columns of ``synthesis.csv`` (the :class:`SynthesisResult` fields)."""

_BOOL = {"demonstrated", "certified", "success"}
_INT = {"seed", "sample", "workers", "demo_budget", "n_demonstrations", "n_successes", "index",
        "demos_to_90", "demos_to_99"}  # fmt: skip
_TUPLE = {"q0", "deltas"}
_STR = {"demonstrator", "failure_stage", "failure", "binding", "executor", "stop_reason"}


def _format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return repr(float(value)) if math.isfinite(value) else ""
    if isinstance(value, tuple | list | np.ndarray):
        return " ".join(repr(float(v)) for v in value)
    return _clean(value)


def _parse_value(name: str, text: str) -> Any:
    if text == "":
        return None
    if name in _STR:
        return text
    if name in _BOOL:
        return text == "1"
    if name in _INT:
        return int(text)
    if name in _TUPLE:
        return tuple(float(t) for t in text.split())
    return float(text)


def _to_row(obj: Any) -> dict[str, str]:
    return {f.name: _format_value(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def _from_row(cls: Any, row: dict[str, str]) -> Any:
    kwargs = {}
    for f in dataclasses.fields(cls):
        try:
            kwargs[f.name] = _parse_value(f.name, row[f.name])
        except (KeyError, ValueError) as exc:
            raise ValueError(f"{cls.__name__}: bad {f.name} {row.get(f.name)!r}: {exc}") from None
    for name in ("demonstrate_time", "wall_time", "certified_fraction"):
        if name in kwargs and kwargs[name] is None:
            raise ValueError(f"{cls.__name__}: {name} is empty")
    return cls(**kwargs)


def load_table(path: Path, fields: Sequence[str]) -> tuple[list[dict[str, str]], bool]:
    """The rows of a CSV table written by :func:`append_table`, and whether a partial trailing
    line (an interrupted write) was cut off the file.

    Raises:
        ValueError: a header other than ``fields`` or a complete line with the wrong number of
            fields (the file is not this comparison's).
    """
    path = Path(path)
    if not path.exists():
        return [], False
    data = path.read_bytes()
    cut = False
    if data and not data.endswith(b"\n"):
        keep = data.rfind(b"\n") + 1
        with path.open("r+b") as fh:
            fh.truncate(keep)
        data, cut = data[:keep], True
    if not data:
        return [], cut
    reader = csv.reader(io.StringIO(data.decode("utf-8")))
    header = next(reader)
    if tuple(header) != tuple(fields):
        raise ValueError(
            f"{path}: columns {header} are not this version's {list(fields)}; use another --out"
        )
    rows = []
    for lineno, rec in enumerate(reader, start=2):
        if len(rec) != len(fields):
            raise ValueError(f"{path}: line {lineno} has {len(rec)} fields, not {len(fields)}")
        rows.append(dict(zip(fields, rec, strict=True)))
    return rows, cut


def append_table(path: Path, fields: Sequence[str], rows: Iterable[dict[str, Any]]) -> None:
    """Append rows (values formatted one line each), writing the header to a new or empty
    file; flushed before returning."""
    path = Path(path)
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        if new:
            writer.writerow(fields)
        for row in rows:
            writer.writerow([_format_value(row.get(f)) for f in fields])
        fh.flush()
        os.fsync(fh.fileno())


def _rewrite_table(path: Path, fields: Sequence[str], rows: Iterable[dict[str, str]]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(fields)
        for row in rows:
            writer.writerow([row[f] for f in fields])
    tmp.replace(path)


# -- the comparison ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ComparisonResult:
    """What :func:`run_comparison` did.

    Attributes:
        out: the output folder.
        runs: every run in ``runs.csv`` (old and new), in file order.
        synthesis: every synthesis run in ``synthesis.csv``.
        new_runs, new_synthesis: how many this call added.
        skipped_runs: how many were already there (resumed); ``cut_partial``: whether a partial
            trailing line was cut off a CSV file.
        wall_time: s, this call.
        files: the output files by name.
    """

    out: Path
    runs: tuple[RunResult, ...]
    synthesis: tuple[SynthesisResult, ...]
    new_runs: int
    new_synthesis: int
    skipped_runs: int
    cut_partial: bool
    wall_time: float
    files: dict[str, Path]


def _check_settings(out: Path, settings: dict[str, Any]) -> None:
    path = out / "comparison.json"
    if path.exists():
        old = json.loads(path.read_text())
        for key, value in settings.items():
            if old.get(key) != value:
                raise ValueError(
                    f"{out}: holds a comparison with {key} = {old.get(key)!r}, this one has "
                    f"{value!r}; use another --out (or the same settings to resume)"
                )
    else:
        path.write_text(json.dumps(settings, indent=1) + "\n")


def run_comparison(
    config: ComparisonConfig, out: str | Path, command: str | None = None
) -> ComparisonResult:
    """Run (or resume) the comparison into ``out`` and write its report (see the module
    docstring).

    Args:
        config: what to run.
        out: the output folder (created; its CSV files are the comparison's state).
        command: the command line to record in ``summary.md``.

    Raises:
        ValueError: bad settings, a folder holding another comparison, or CSV files of another
            layout.
    """
    from ej_gym.executors import make_executor
    from ej_gym.scenario import load_scenario

    t_start = time.perf_counter()
    out = Path(out)
    scenario = load_scenario(config.scenario)
    specs = config.specs
    for spec in specs:  # fail early (e.g. sb3 unsupported), before any file is written
        build_demonstrator(spec, scenario, config.plan_time, config.kinodynamic_time)
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, config.fixed_settings(scenario))
    runs_path, syn_path, curve_path = (
        out / "runs.csv", out / "synthesis.csv", out / "synthesis_curves.csv"
    )  # fmt: skip
    rows, cut_runs = load_table(runs_path, RUN_FIELDS)
    done = {(r["demonstrator"], int(r["seed"]), int(r["sample"])) for r in rows}
    items = [
        (spec.label, seed, sample)
        for seed in config.seeds
        for sample in range(config.samples)
        for spec in specs
        if (spec.label, seed, sample) not in done
    ]
    wanted = {(s.label, seed, k) for s in specs for seed in config.seeds
              for k in range(config.samples)}  # fmt: skip
    skipped = len(wanted & done)
    syn_rows, cut_syn = load_table(syn_path, SYNTHESIS_FIELDS)
    curve_rows, cut_curve = load_table(curve_path, CURVE_FIELDS)
    syn_done = {(r["demonstrator"], int(r["seed"])) for r in syn_rows}
    kept = [r for r in curve_rows if (r["demonstrator"], int(r["seed"])) in syn_done]
    if len(kept) != len(curve_rows):  # curves of synthesis runs that never finished
        _rewrite_table(curve_path, CURVE_FIELDS, kept)
    syn_items = [
        (spec, seed)
        for seed in config.seeds[: config.synthesis_seeds if config.synthesis else 0]
        for spec in specs
        if (spec.label, seed) not in syn_done
    ]
    print(f"compare: scenario {scenario.name} (N = {scenario.n_links}), "
          f"{len(specs)} demonstrator(s): {', '.join(config.demonstrators)}; "
          f"{config.samples} Init samples x {len(config.seeds)} seed(s); {len(items)} runs to do, "
          f"{skipped} already in {runs_path.name}; {len(syn_items)} synthesis run(s) to do; "
          f"executor {config.executor} ({config.workers} worker(s))")  # fmt: skip
    new_runs = new_syn = 0
    if items or syn_items:
        with make_executor(config.executor, config.workers) as ex:
            new_runs = _run_items(scenario, config, ex, items, runs_path)
            for spec, seed in syn_items:
                print(f"compare: synthesis with {spec.label}, seed {seed}")
                result, curve = _synthesis_run(scenario, spec, config, ex, seed)
                append_table(curve_path, CURVE_FIELDS, curve)
                append_table(syn_path, SYNTHESIS_FIELDS, [dataclasses.asdict(result)])
                new_syn += 1
    runs = tuple(RunResult.from_row(r) for r in load_table(runs_path, RUN_FIELDS)[0])
    syn = tuple(SynthesisResult.from_row(r) for r in load_table(syn_path, SYNTHESIS_FIELDS)[0])
    curves = load_table(curve_path, CURVE_FIELDS)[0]
    wall = time.perf_counter() - t_start
    files = write_report(out, scenario, config, runs, syn, curves, command=command)
    return ComparisonResult(
        out=out, runs=runs, synthesis=syn, new_runs=new_runs, new_synthesis=new_syn,
        skipped_runs=skipped, cut_partial=cut_runs or cut_syn or cut_curve, wall_time=wall,
        files=files,
    )  # fmt: skip


def _run_items(
    scenario: Any, config: ComparisonConfig, ex: Any, items: list[Any], path: Path
) -> int:
    """Run ``items`` in chunks through ``ex`` (a progress bar of runs), appending each chunk to
    ``path`` as it completes; the number of runs made."""
    if not items:
        return 0
    from ej_gym.executors import LocalExecutor

    job = _RunJob(
        scenario,
        {"plan_time": config.plan_time, "kinodynamic_time": config.kinodynamic_time,
         "per_link": config.per_link, "one_thread": not isinstance(ex, LocalExecutor)},
    )  # fmt: skip
    chunk = 1 if isinstance(ex, LocalExecutor) else 2 * int(ex.workers)
    bar = None
    if config.progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(items), desc="compare", unit="run", dynamic_ncols=True,
                   mininterval=1.0)  # fmt: skip
    made = ok = 0
    try:
        for start in range(0, len(items), chunk):
            results = ex.map(job, items[start : start + chunk])
            append_table(path, RUN_FIELDS, [dataclasses.asdict(r) for r in results])
            made += len(results)
            ok += sum(r.certified for r in results)
            if bar is not None:
                bar.update(len(results))
                bar.set_postfix({"certified": f"{ok}/{made}", "last": results[-1].demonstrator})
    finally:
        if bar is not None:
            bar.close()
    return made


# -- statistics and the summary ------------------------------------------------------------------


def _quartiles(values: Iterable[float | None]) -> tuple[float, float, float] | None:
    vals = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if vals.size == 0:
        return None
    q1, med, q3 = np.percentile(vals, [25.0, 50.0, 75.0])
    return float(med), float(q1), float(q3)


def median_iqr(values: Iterable[float | None], digits: int = 3) -> str:
    """``"median [q1, q3]"`` of the finite values (``"-"`` when there are none)."""
    q = _quartiles(values)
    if q is None:
        return "-"
    med, q1, q3 = q
    return f"{med:.{digits}g} [{q1:.{digits}g}, {q3:.{digits}g}]"


def _fmt(value: float | None, spec: str = ".3g", none: str = "not reached") -> str:
    return none if value is None else format(value, spec)


def _reason_key(text: str) -> str:
    """A failure reason with its numbers replaced by ``#`` (so alike reasons group)."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", text)[:160]


def summary_markdown(
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    command: str | None = None,
) -> str:
    """The ``summary.md`` text: settings, the per-demonstration table (medians and interquartile
    ranges), the synthesis table and the commonest failure reasons per demonstrator."""
    labels = list(dict.fromkeys([*config.demonstrators, *(r.demonstrator for r in runs)]))
    syn_budget = []
    if config.synthesis_demos is not None:
        syn_budget.append(f"{config.synthesis_demos} demonstrations")
    if config.synthesis_time is not None:
        syn_budget.append(f"{config.synthesis_time:g} s")
    lines = [
        f"# Demonstrator comparison on {scenario.name}",
        "",
    ]
    if command:
        lines += ["Command:", "", "```bash", command, "```", ""]
    lines += [
        f"- scenario: {scenario.name} (N = {scenario.n_links}, fingerprint "
        f"{scenario.fingerprint()})",
        f"- runs: {config.samples} Init samples x seeds {list(config.seeds)} per demonstrator "
        f"(the same initial states and generators for every demonstrator); geometric planners "
        f"{config.plan_time:g} s per attempt, kinodynamic {config.kinodynamic_time:g} s",
        f"- synthesis: target {THRESHOLDS[-1]:.0%} certified coverage, budget "
        f"{' or '.join(syn_budget) or 'none (no synthesis runs)'} per run, seeds "
        f"{list(config.seeds[: config.synthesis_seeds]) if config.synthesis else []}",
        f"- executor: {config.executor}, {config.workers} worker(s); certificate: "
        f"{'single ball and per-link' if config.per_link else 'single ball'}; timings are "
        "wall-clock on this machine",
        "",
        "## Demonstrations",
        "",
        "Median [25 %, 75 %] over the runs: planning time (the planner's own) and demonstration "
        "time (the whole demonstrate call: planning, smoothing, timing, the demonstrator's own "
        "checks) over all runs, the other columns over the certified demonstrations. Path "
        "length: joint space (rad) of the nominal; duration: "
        "the nominal's settling time (2 % of its peak joint speed); peak torque: the "
        "linearizing motor torque along the nominal; delta: the single-ball radius; per-link "
        "delta: the smallest per-link radius; box share: the per-link set's share of Init's "
        "volume.",
        "",
        "| demonstrator | runs | certified | planning time (s) | demonstration time (s) "
        "| path length (rad) | duration (s) | peak torque (N m) | delta | per-link delta (min) "
        "| box share of Init |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label in labels:
        rs = [r for r in runs if r.demonstrator == label]
        if not rs:
            continue
        okr = [r for r in rs if r.certified]
        lines.append(
            f"| {label} | {len(rs)} | {len(okr)} ({len(okr) / len(rs):.0%}) "
            f"| {median_iqr(r.planning_time for r in rs)} "
            f"| {median_iqr(r.demonstrate_time for r in rs)} "
            f"| {median_iqr(r.path_length for r in okr)} "
            f"| {median_iqr(r.duration for r in okr)} "
            f"| {median_iqr(r.peak_torque for r in okr)} "
            f"| {median_iqr(r.delta for r in okr)} "
            f"| {median_iqr(min(r.deltas) if r.deltas else None for r in okr)} "
            f"| {median_iqr((r.box_fraction for r in okr), digits=2)} |"
        )
    lines += ["", "## Synthesis", ""]
    if synthesis:
        lines += [
            "Certified coverage is a proven lower bound; estimated is Monte Carlo (95 % "
            "interval), not a bound. Demonstrations / wall time to reach a level: the first "
            "demonstration after which the certified coverage was at least that.",
            "",
            "| demonstrator | seed | demos | certified | wall (s) | certified coverage "
            "| estimated coverage | demos to 90 % | time to 90 % (s) | demos to 99 % "
            "| time to 99 % (s) | stopped |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        order = {label: k for k, label in enumerate(labels)}
        for s in sorted(synthesis, key=lambda s: (order.get(s.demonstrator, len(order)), s.seed)):
            est = (
                "-"
                if s.estimated_fraction is None
                else f"{s.estimated_fraction:.4f} "
                f"[{_fmt(s.estimated_low, '.4f', '-')}, {_fmt(s.estimated_high, '.4f', '-')}]"
            )
            lines.append(
                f"| {s.demonstrator} | {s.seed} | {s.n_demonstrations} | {s.n_successes} "
                f"| {s.wall_time:.1f} | {s.certified_fraction:.4f} | {est} "
                f"| {_fmt(s.demos_to_90, 'd')} | {_fmt(s.time_to_90, '.1f')} "
                f"| {_fmt(s.demos_to_99, 'd')} | {_fmt(s.time_to_99, '.1f')} | {s.stop_reason} |"
            )
    else:
        lines.append("No synthesis runs (no synthesis budget).")
    lines += ["", "## Failures", ""]
    failed = [r for r in runs if not r.certified]
    if failed:
        lines += ["| demonstrator | runs | stage | reason (an example) |"]
        lines += ["| --- | --- | --- | --- |"]
        for label in labels:
            groups: Counter[tuple[str, str]] = Counter()
            example: dict[tuple[str, str], str] = {}
            for r in failed:
                if r.demonstrator == label:
                    key = (r.failure_stage or "?", _reason_key(r.failure or ""))
                    groups[key] += 1
                    example.setdefault(key, r.failure or "")
            for key, count in groups.most_common(5):
                text = example[key].replace("|", "/")[:200]
                lines.append(f"| {label} | {count} | {key[0]} | {text} |")
    else:
        lines.append("None: every run was certified.")
    lines.append("")
    return "\n".join(lines)


# -- the OMPL benchmark log and database ---------------------------------------------------------


def _log_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    f = float(value)
    return repr(f) if math.isfinite(f) else ""


_OUTCOMES = ("certified", "no demonstration", "not certified")


def benchmark_log_text(
    experiment: str,
    planners: Sequence[dict[str, Any]],
    *,
    setup: str,
    time_limit: float,
    total_time: float,
    seed: int = 0,
    enums: dict[str, Sequence[str]] | None = None,
    experiment_properties: dict[str, tuple[str, Any]] | None = None,
    version: str = "unknown",
) -> str:
    """One experiment in the log format of ``ompl::tools::Benchmark::saveResultsToStream``, as
    parsed by ``ompl_benchmark_statistics``.

    Args:
        experiment: the experiment's name (one word: spaces become ``_``).
        planners: per planner ``{"name": str, "settings": {key: value}, "properties":
            [(name, TYPE)], "runs": [[value per property]], "progress": None or
            {"properties": [(name, TYPE)], "runs": [[[value per property] per sample] per
            run]}}``. TYPE is an SQLite type (``REAL``, ``INTEGER``, ``BOOLEAN``, ``ENUM``,
            ``VARCHAR(n)``); names may hold spaces (columns get underscores) but no ``;``.
        setup: free text (no line starting with ``|>>>``).
        time_limit: s per run; ``total_time``: s spent; ``seed``: the random seed line.
        enums: ``{name: labels}`` for ``ENUM`` properties (value ``k`` is ``labels[k]``).
        experiment_properties: ``{name: (TYPE, value)}`` columns of the experiments table.
        version: the OMPL version written on the first line (Planner Arena shows it).

    Raises:
        ValueError: a run with another number of values than properties, or a value or name
            holding the separators.
    """
    out = io.StringIO()
    w = out.write
    w(f"OMPL version {version}\n")
    w(f"Experiment {_clean(experiment).replace(' ', '_')}\n")
    props = experiment_properties or {}
    w(f"{len(props)} experiment properties\n")
    for name, (typ, value) in props.items():
        _check_name(name)
        w(f"{name} {typ} = {_clean(value)}\n")
    w(f"Running on {socket.gethostname().split()[0] or 'localhost'}\n")
    w(f"Starting at {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
    if any(line.startswith("|>>>") for line in setup.splitlines()):
        raise ValueError("benchmark log: setup text must not have a line starting with '|>>>'")
    w("<<<|\n" + setup.rstrip("\n") + "\n|>>>\n")
    w(f"<<<|\n{platform.platform()}; {os.cpu_count()} CPUs; {platform.processor()}\n|>>>\n")
    w(f"{int(seed)} is the random seed\n")
    w(f"{float(time_limit)!r} seconds per run\n")
    w("0 MB per run\n")
    counts = {len(p["runs"]) for p in planners}
    if len(counts) == 1:
        w(f"{counts.pop()} runs per planner\n")
    w(f"{float(total_time)!r} seconds spent to collect the data\n")
    enums = enums or {}
    w(f"{len(enums)} enum types\n")
    for name, labels in enums.items():
        w("|".join([name, *labels]) + "\n")
    w(f"{len(planners)} planners\n")
    for p in planners:
        w(_clean(p["name"]) + "\n")
        settings = p.get("settings", {})
        w(f"{len(settings)} common properties\n")
        for key, value in settings.items():
            w(f"{_clean(key)} = {_clean(value)}\n")
        properties = p["properties"]
        w(f"{len(properties)} properties for each run\n")
        for name, typ in properties:
            _check_name(name)
            w(f"{name} {typ}\n")
        w(f"{len(p['runs'])} runs\n")
        for values in p["runs"]:
            if len(values) != len(properties):
                raise ValueError(
                    f"benchmark log: planner {p['name']}: a run has {len(values)} values for "
                    f"{len(properties)} properties"
                )
            w("".join(f"{_log_value(v)}; " for v in values) + "\n")
        progress = p.get("progress")
        if progress:
            pprops = progress["properties"]
            w(f"{len(pprops)} progress properties for each run\n")
            for name, typ in pprops:
                _check_name(name)
                w(f"{name} {typ}\n")
            w(f"{len(progress['runs'])} runs\n")
            for series in progress["runs"]:
                w("".join("".join(f"{_log_value(v)}," for v in s) + ";" for s in series) + "\n")
        w(".\n")
    return out.getvalue()


def _check_name(name: str) -> None:
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_ ]*", name):
        raise ValueError(f"benchmark log: property name {name!r} must be letters, digits, spaces")


def build_benchmark_database(logs: Sequence[Path], database: Path) -> Path:
    """Run OMPL's ``ompl_benchmark_statistics`` on ``logs`` (as ``python -m
    ompl.ompl_benchmark_statistics``, this interpreter) to make the SQLite ``database`` (replaced
    when it exists) with the views Planner Arena uses.

    Raises:
        RuntimeError: the script failed (its output in the message).
    """
    database = Path(database)
    if database.exists():
        database.unlink()
    cmd = [sys.executable, "-m", "ompl.ompl_benchmark_statistics", *map(str, logs), "-d",
           str(database)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0 or not database.exists():
        raise RuntimeError(
            f"ompl_benchmark_statistics failed (exit {res.returncode}): "
            f"{(res.stderr or res.stdout).strip()[-2000:]}"
        )
    return database


def _demonstration_planners(
    config: ComparisonConfig, runs: Sequence[RunResult], n_links: int, labels: Sequence[str]
) -> list[dict[str, Any]]:
    props = [
        ("time", "REAL"), ("solved", "BOOLEAN"), ("outcome", "ENUM"), ("demonstrated", "BOOLEAN"),
        ("solution length", "REAL"), ("planner path length", "REAL"),
        ("demonstration time", "REAL"), ("certification time", "REAL"),
        ("trajectory duration", "REAL"), ("planner duration", "REAL"), ("goal time", "REAL"),
        ("peak torque", "REAL"),
        ("peak action", "REAL"), ("delta", "REAL"), ("delta per link min", "REAL"),
        *[(f"delta link {k + 1}", "REAL") for k in range(n_links)],
        ("per link box fraction", "REAL"), ("ball certified fraction", "REAL"),
        ("seed", "INTEGER"), ("sample", "INTEGER"),
    ]  # fmt: skip
    planners = []
    for label in labels:
        rows = []
        for r in runs:
            if r.demonstrator != label:
                continue
            outcome = 0 if r.certified else (2 if r.demonstrated else 1)
            deltas = list(r.deltas) if r.deltas else [None] * n_links
            rows.append([
                r.planning_time, r.certified, outcome, r.demonstrated, r.path_length,
                r.planner_path_length, r.demonstrate_time, r.certify_time, r.duration,
                r.planner_duration, r.goal_time, r.peak_torque, r.peak_action, r.delta,
                min(r.deltas) if r.deltas else None, *deltas, r.box_fraction,
                r.ball_certified_fraction, r.seed, r.sample,
            ])  # fmt: skip
        spec = parse_demonstrator(label)
        limit = config.kinodynamic_time if spec.kind == "kinodynamic" else config.plan_time
        planners.append({
            "name": label,
            "settings": {"kind": spec.kind, "time_limit": limit},
            "properties": props,
            "runs": rows,
        })  # fmt: skip
    return planners


def _synthesis_planners(
    synthesis: Sequence[SynthesisResult], curves: Sequence[dict[str, str]], labels: Sequence[str]
) -> list[dict[str, Any]]:
    props = [
        ("time", "REAL"), ("solved", "BOOLEAN"), ("demonstrations", "INTEGER"),
        ("successful demonstrations", "INTEGER"), ("certified coverage", "REAL"),
        ("estimated coverage", "REAL"), ("demonstrations to 90", "INTEGER"),
        ("time to 90", "REAL"), ("demonstrations to 99", "INTEGER"), ("time to 99", "REAL"),
        ("seed", "INTEGER"),
    ]  # fmt: skip
    pprops = [("time", "REAL"), ("demonstrations", "INTEGER"), ("certified coverage", "REAL"),
              ("estimated coverage", "REAL")]  # fmt: skip
    planners = []
    for label in labels:
        rows, series = [], []
        for s in synthesis:
            if s.demonstrator != label:
                continue
            rows.append([
                s.wall_time, s.demos_to_99 is not None, s.n_demonstrations, s.n_successes,
                s.certified_fraction, s.estimated_fraction, s.demos_to_90, s.time_to_90,
                s.demos_to_99, s.time_to_99, s.seed,
            ])  # fmt: skip
            samples: dict[str, list[Any]] = {}  # one sample per distinct time (the primary key)
            for c in curves:
                if c["demonstrator"] == label and int(c["seed"]) == s.seed:
                    t = float(c["elapsed"])
                    samples[_log_value(t)] = [
                        t, int(c["index"]) + 1, float(c["certified_fraction"]),
                        _finite(c["estimated_fraction"] or None),
                    ]  # fmt: skip
            series.append(list(samples.values()))
        if rows:
            planners.append({
                "name": label,
                "settings": {"target": THRESHOLDS[-1]},
                "properties": props,
                "runs": rows,
                "progress": {"properties": pprops, "runs": series},
            })  # fmt: skip
    return planners


def _write_benchmark(
    out: Path,
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    curves: Sequence[dict[str, str]],
    labels: Sequence[str],
) -> tuple[dict[str, Path], str | None]:
    """The logs and (when OMPL's statistics script runs) ``benchmark.db``; and why no database,
    or None."""
    try:
        from importlib.metadata import version

        ompl_version = version("ompl")
    except Exception:
        ompl_version = "unknown"
    setup = "\n".join([
        f"ej-gym demonstrator comparison (planners.compare), scenario {scenario.name} "
        f"(N = {scenario.n_links}, fingerprint {scenario.fingerprint()})",
        "Written by planners.compare in the ompl::tools::Benchmark log format from ej-gym runs",
        "(planning, smoothing, timing, exact simulation and certification of each demonstration);",
        "not produced by ompl::tools::Benchmark.",
        f"settings: {json.dumps(config.fixed_settings(scenario))}",
    ])  # fmt: skip
    common = {"setup": setup, "enums": {"outcome": _OUTCOMES}, "version": ompl_version,
              "seed": config.seeds[0]}  # fmt: skip
    files: dict[str, Path] = {}
    demo_log = out / "demonstrations.log"
    total = sum(r.demonstrate_time + (r.certify_time or 0.0) for r in runs)
    demo_log.write_text(benchmark_log_text(
        f"{scenario.name}-demonstrations", _demonstration_planners(config, runs,
        scenario.n_links, labels), time_limit=config.plan_time, total_time=total,
        experiment_properties={"scenario": ("VARCHAR(128)", scenario.name),
                               "samples": ("INTEGER", config.samples)},
        **common,
    ))  # fmt: skip
    files["demonstrations_log"] = demo_log
    logs = [demo_log]
    if synthesis:
        syn_log = out / "synthesis.log"
        syn_log.write_text(benchmark_log_text(
            f"{scenario.name}-synthesis", _synthesis_planners(synthesis, curves, labels),
            time_limit=config.synthesis_time or 0.0,
            total_time=sum(s.wall_time for s in synthesis),
            experiment_properties={"scenario": ("VARCHAR(128)", scenario.name)}, **common,
        ))  # fmt: skip
        files["synthesis_log"] = syn_log
        logs.append(syn_log)
    try:
        import ompl  # noqa: F401
    except ImportError as exc:
        return files, f"OMPL does not import ({exc}): no benchmark.db (the logs are written)"
    files["database"] = build_benchmark_database(logs, out / "benchmark.db")
    return files, None


# -- plots ---------------------------------------------------------------------------------------


def _plots(
    out: Path,
    runs: Sequence[RunResult],
    curves: Sequence[dict[str, str]],
    labels: Sequence[str],
) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files: dict[str, Path] = {}
    colors = {label: f"C{k % 10}" for k, label in enumerate(labels)}
    by_key: dict[tuple[str, int], list[dict[str, str]]] = {}
    for c in curves:
        by_key.setdefault((c["demonstrator"], int(c["seed"])), []).append(c)
    for name, xlabel, xkey in (
        ("coverage_vs_demonstrations", "demonstrations", "index"),
        ("coverage_vs_time", "wall time (s)", "elapsed"),
    ):
        fig, ax = plt.subplots(figsize=(9.5, 4.8))
        top = 0.0
        order = {label: k for k, label in enumerate(labels)}
        for (label, seed), rows in sorted(
            by_key.items(), key=lambda kv: (order.get(kv[0][0], len(order)), kv[0][1])
        ):
            x = np.array([float(r[xkey]) + (1 if xkey == "index" else 0) for r in rows])
            cert = np.array([float(r["certified_fraction"]) for r in rows])
            est = np.array([_finite(r["estimated_fraction"] or None) or np.nan for r in rows])
            color = colors.get(label, "k")
            ax.plot(x, cert, color=color, lw=1.8, label=f"{label} (seed {seed}) certified")
            if np.any(np.isfinite(est)):
                ax.plot(x, est, color=color, lw=1.0, ls="--", alpha=0.8,
                        label=f"{label} (seed {seed}) estimated")  # fmt: skip
            top = max(top, float(np.nanmax(np.concatenate([cert, est]))))
        ymax = min(1.02, max(0.05, 1.15 * top))
        for level in THRESHOLDS:
            if level <= ymax:
                ax.axhline(level, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(0.0, ymax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("coverage of Init (fraction)")
        ax.set_title(
            "Synthesis: certified (solid, lower bound) and estimated (dashed) coverage", fontsize=10
        )
        if by_key:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        else:
            ax.text(0.5, 0.5, "no synthesis runs", ha="center", transform=ax.transAxes)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files[name] = path
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    panels = (
        ("delta (single ball, psi units)", lambda r: r.delta, False),
        ("per-link delta, smallest link", lambda r: min(r.deltas) if r.deltas else None, False),
        ("per-link box share of Init", lambda r: r.box_fraction, True),
    )
    rng = np.random.default_rng(0)
    for ax, (title, get, log) in zip(axes, panels, strict=True):
        data, names = [], []
        for label in labels:
            vals = [get(r) for r in runs if r.demonstrator == label and r.certified]
            vals = [v for v in vals if v is not None and v > 0]
            data.append(vals)
            names.append(f"{label}\n(n = {len(vals)})")
        pos = np.arange(1, len(labels) + 1)
        nonempty = [k for k, d in enumerate(data) if d]
        if nonempty:
            ax.boxplot([data[k] for k in nonempty], positions=pos[nonempty], widths=0.5,
                       showfliers=False)  # fmt: skip
        for k, vals in enumerate(data):
            if vals:
                ax.scatter(pos[k] + rng.uniform(-0.15, 0.15, len(vals)), vals, s=10,
                           color=colors[labels[k]], alpha=0.7, zorder=3)  # fmt: skip
        ax.set_xticks(pos, names, fontsize=7)
        ax.set_title(title, fontsize=9)
        if log and any(data):
            ax.set_yscale("log")
    fig.suptitle("Certified demonstrations: radius distributions")
    fig.tight_layout()
    path = out / "delta_distributions.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    files["delta_distributions"] = path
    return files


def write_report(
    out: str | Path,
    scenario: Any,
    config: ComparisonConfig,
    runs: Sequence[RunResult],
    synthesis: Sequence[SynthesisResult],
    curves: Sequence[dict[str, str]],
    command: str | None = None,
) -> dict[str, Path]:
    """Write ``summary.md``, the plots, the benchmark logs and ``benchmark.db`` from the
    comparison's results; the files by name."""
    out = Path(out)
    labels = list(dict.fromkeys([*config.demonstrators, *(r.demonstrator for r in runs),
                                 *(s.demonstrator for s in synthesis)]))  # fmt: skip
    files = {"runs": out / "runs.csv"}
    if synthesis:
        files["synthesis"] = out / "synthesis.csv"
        files["synthesis_curves"] = out / "synthesis_curves.csv"
    bench_files, no_db = _write_benchmark(out, scenario, config, runs, synthesis, curves, labels)
    files.update(bench_files)
    text = summary_markdown(scenario, config, runs, synthesis, command)
    text += (
        "\n## Files\n\n`runs.csv` (every run), `synthesis.csv`, `synthesis_curves.csv`, the plots, "
        "and the OMPL benchmark logs `demonstrations.log`, `synthesis.log` (the log format of "
        "`ompl::tools::Benchmark`, written from these runs) turned by OMPL's "
        "`ompl_benchmark_statistics` into `benchmark.db` (SQLite; Planner Arena reads it).\n"
    )
    if no_db:
        text += f"\n{no_db}\n"
    (out / "summary.md").write_text(text)
    files["summary"] = out / "summary.md"
    files.update(_plots(out, runs, curves, labels))
    return files


# -- command line --------------------------------------------------------------------------------

_TEST_DEFAULTS = {
    "scenario": "planar-2r", "demonstrators": "RRT,RRTConnect", "samples": 2, "seeds": "0",
    "plan_time": 1.0, "kinodynamic_time": 2.0, "synthesis_time": 20.0, "synthesis_demos": 60,
    "executor": "local", "workers": 1,
}  # fmt: skip
_FULL_DEFAULTS = {
    "scenario": "paper-5r", "demonstrators": "RRT,RRTConnect,PRM,KPIECE1,kinodynamic",
    "samples": 30, "seeds": "0", "plan_time": 5.0, "kinodynamic_time": 10.0,
    "synthesis_time": 60.0, "synthesis_demos": 0, "executor": "auto", "workers": None,
}  # fmt: skip


def build_parser(prog: str = "compare_planners.py") -> argparse.ArgumentParser:
    """The command line of ``scripts/compare_planners.py`` and ``ej-gym compare``."""
    p = argparse.ArgumentParser(
        prog=prog,
        description="Compare demonstrators on a scenario: per-demonstration metrics over Init "
        "samples and seeds, a synthesis run per demonstrator, and summary.md, CSV files, plots "
        "and an OMPL benchmark database (Planner Arena) in --out. Resumable: rerun with the same "
        "--out to finish an interrupted comparison.",
    )
    add = p.add_argument
    add("--scenario", help="preset or TOML file (default paper-5r; --test: planar-2r)")
    add("--demonstrators", help="comma-separated: OMPL geometric planner names "
        "(case-insensitive), kinodynamic, witness, sb3[:PATH] (default "
        f"{_FULL_DEFAULTS['demonstrators']})")  # fmt: skip
    add("--samples", type=int, help="Init samples per seed (default 30)")
    add("--seeds", help="comma-separated seeds (default 0)")
    add("--plan-time", type=float, help="geometric planner time limit per attempt, s (default 5)")
    add("--kinodynamic-time", type=float, help="kinodynamic planner time limit, s (default 10)")
    add("--synthesis-time", type=float, help="synthesis time budget per run, s (0: none; "
        "default 60)")  # fmt: skip
    add("--synthesis-demos", type=int, help="synthesis demonstration budget (0: none; default 0)")
    add("--synthesis-seeds", type=int, default=1, help="synthesis runs per demonstrator (the "
        "first seeds; 0: no synthesis; default 1)")  # fmt: skip
    add("--executor", choices=["auto", "local", "process", "ray"],
        help="where runs go (auto: process with >= 2 workers, else local)")  # fmt: skip
    add("--workers", type=int, help="processes / CPUs (default: CPU count)")
    add("--single-ball", action="store_true", help="no per-link radii")
    add("--out", help="output folder, also the resume state (default out/compare-<scenario>)")
    add("--test", action="store_true", help="smoke mode: planar-2r, RRT and RRTConnect, "
        "2 samples, synthesis of at most 60 demonstrations or 20 s, in-process (explicit "
        "options win)")  # fmt: skip
    add("--no-progress", action="store_true", help="no progress bars")
    return p


def config_from_args(args: argparse.Namespace) -> tuple[ComparisonConfig, Path]:
    """The :class:`ComparisonConfig` and output folder of parsed arguments."""
    defaults = _TEST_DEFAULTS if args.test else _FULL_DEFAULTS

    def get(name: str) -> Any:
        value = getattr(args, name)
        return defaults[name] if value is None else value

    try:
        seeds = tuple(int(s) for s in str(get("seeds")).split(",") if s.strip())
    except ValueError:
        raise ValueError(f"--seeds: comma-separated integers, got {args.seeds!r}") from None
    workers = get("workers")
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    executor = get("executor")
    if executor == "auto":
        executor = "process" if workers > 1 else "local"
    syn_time = get("synthesis_time")
    syn_demos = get("synthesis_demos")
    for name, value in (("--synthesis-time", syn_time), ("--synthesis-demos", syn_demos),
                        ("--synthesis-seeds", args.synthesis_seeds)):  # fmt: skip
        if value < 0:
            raise ValueError(f"{name}: must be >= 0, got {value}")
    config = ComparisonConfig(
        scenario=str(get("scenario")),
        demonstrators=tuple(d for d in str(get("demonstrators")).split(",") if d.strip()),
        samples=int(get("samples")), seeds=seeds, plan_time=float(get("plan_time")),
        kinodynamic_time=float(get("kinodynamic_time")),
        synthesis_time=float(syn_time) if syn_time > 0 else None,
        synthesis_demos=int(syn_demos) if syn_demos > 0 else None,
        synthesis_seeds=min(int(args.synthesis_seeds), len(seeds)),
        executor=executor, workers=workers, per_link=not args.single_ball,
        progress=not args.no_progress,
    )  # fmt: skip
    name = Path(config.scenario).stem
    out = Path(args.out) if args.out else Path("out") / f"compare-{name}"
    return config, out


def main(argv: Sequence[str] | None = None, prog: str = "compare_planners.py") -> int:
    """Run the comparison command line; 0 on success, 2 on bad input (printed)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(prog).parse_args(argv)
    try:
        config, out = config_from_args(args)
        head = prog.split()
        command = shlex.join([*(["python"] if head[0].endswith(".py") else []), *head, *argv])
        result = run_comparison(config, out, command=command)
    except (ValueError, ImportError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"compare: {result.new_runs} new run(s), {result.skipped_runs} resumed from "
          f"runs.csv{' (a partial trailing line was cut off)' if result.cut_partial else ''}; "
          f"{result.new_synthesis} new synthesis run(s); {result.wall_time:.1f} s")  # fmt: skip
    summary = result.files["summary"].read_text()
    print(summary.split("## Files")[0].rstrip())
    print(f"\ncompare: wrote {', '.join(sorted(p.name for p in result.files.values()))} to {out}")
    return 0
