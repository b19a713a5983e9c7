"""The measurements of a comparison: one demonstration (:class:`RunResult`,
:func:`measure_demonstration`) and one synthesis run (:class:`SynthesisResult`)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from planners.compare.specs import init_sample
from planners.compare.tables import one_line, record_from_row, row_of

__all__ = [
    "CURVE_FIELDS",
    "RUN_FIELDS",
    "SETTLING_FRACTION",
    "SYNTHESIS_FIELDS",
    "THRESHOLDS",
    "RunResult",
    "SynthesisResult",
    "finite_or_none",
    "init_box_fraction",
    "measure_demonstration",
    "threshold_hits",
]


THRESHOLDS: tuple[float, float] = (0.90, 0.99)
"""Certified coverage levels whose demonstrations and wall time are reported; the synthesis runs
stop at the last."""


SETTLING_FRACTION = 0.02
"""The trajectory duration is the settling time: the last sub-sample at which the largest joint
speed exceeds this fraction of its peak (the nominal of a sampled signal keeps a small, slowly
decaying residual motion after the reference stops, so an absolute threshold would measure that)."""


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
            (:meth:`ej_gym.model.dynamics.ElasticArm.linearizing_torque`) along the nominal, at the
            sub-samples (both one-sided limits at the control-period boundaries, where ``v``
            jumps), N m.
        peak_action: ``max |v| / action_scale``.
        delta: the single-ball radius (psi units), 0 when not certified.
        deltas: the per-link radii, or None.
        box_fraction: the share of Init's (rest-slice) volume inside the per-link set's box
            ``|q_i - q0_i| <= deltas_i / sqrt((P_i)_11)`` (exact for a rest ``x0``), or None.
        ball_certified_fraction: the certified (lower-bound) coverage of Init by this ball alone
            (:class:`ej_gym.coverage.base.Coverage`), or None.
        binding: ``"goal"`` or ``"unsafe"`` (what limits delta), or None.
        init_box_fraction: the share of Init's volume inside the certificate's Init-slice box
            (:attr:`ej_gym.certificates.rollout.Certificate.box`, about the run's Init point; the
            set synthesis subtracts from Init), or None.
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
    init_box_fraction: float | None = None

    @property
    def key(self) -> tuple[str, int, int]:
        """``(demonstrator, seed, sample)``."""
        return (self.demonstrator, self.seed, self.sample)

    def to_row(self) -> dict[str, str]:
        """The CSV row of this result."""
        return row_of(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> RunResult:
        """The result of a CSV row (inverse of :meth:`to_row`)."""
        return record_from_row(cls, row)


RUN_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RunResult))
"""Columns of ``runs.csv`` (the :class:`RunResult` fields)."""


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


def init_box_fraction(scenario: Any, point: np.ndarray, box: np.ndarray) -> float:
    """Share of Init's volume inside the box ``|p - point| <= box`` (``point`` and ``box`` in
    Init's coordinates: ``q``, then ``dq`` with a velocity box); a dimension of zero width counts
    1 when the point lies within the box's half-width of it, else the share is 0."""
    init = scenario.init
    lo_i, hi_i = init.q_low, init.q_high
    if init.has_velocity:
        lo_i = np.concatenate([lo_i, init.dq_low])
        hi_i = np.concatenate([hi_i, init.dq_high])
    point = np.asarray(point, dtype=np.float64)
    half = np.asarray(box, dtype=np.float64)
    if half.shape != point.shape or point.shape != lo_i.shape:
        raise ValueError(f"init_box_fraction: box {half.shape} and point {point.shape} must be "
                         f"{lo_i.shape}")  # fmt: skip
    frac = 1.0
    for i in range(point.shape[0]):
        width = hi_i[i] - lo_i[i]
        if width > 0:
            frac *= max(0.0, min(hi_i[i], point[i] + half[i]) - max(lo_i[i], point[i] - half[i]))
            frac /= width
        elif abs(point[i] - lo_i[i]) > half[i]:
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
    the rollout from scratch (:func:`ej_gym.certificates.rollout.certify_rollout`) and measure it.

    A demonstrator that raises is recorded as a failure (``"raised TypeError: ..."``), like one
    that returns None (its ``last_failure``).

    Args:
        scenario: the task.
        demonstrator: a :class:`~ej_gym.demonstrators.protocol.Demonstrator`.
        label: its name in the outputs.
        seed, sample: the run's key (integers >= 0).
        per_link: also certify per-link radii.
        samples_per_period: the certificate's sub-samples per control period.
    """
    from ej_gym.certificates.rollout import certify_rollout
    from ej_gym.coverage.registry import make_coverage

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
        base.update(failure_stage="demonstrate", failure=one_line(reason or "no demonstration"))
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
        base["failure"] = one_line(f"certificate rejected the demonstration: {exc}")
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
    if cert.box is not None:
        base["init_box_fraction"] = init_box_fraction(scenario, point, cert.box)
    cov = make_coverage("boxes", scenario)
    cov.add(cert.ball())
    base["ball_certified_fraction"] = float(cov.certified_fraction())
    return RunResult(**base)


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
        """``(demonstrator, seed)``: the run this result belongs to."""
        return (self.demonstrator, self.seed)

    def to_row(self) -> dict[str, str]:
        """The CSV row of this result."""
        return row_of(self)

    @classmethod
    def from_row(cls, row: dict[str, str]) -> SynthesisResult:
        """The result of a CSV row (inverse of :meth:`to_row`)."""
        return record_from_row(cls, row)


SYNTHESIS_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SynthesisResult))
"""Columns of ``synthesis.csv`` (the :class:`SynthesisResult` fields)."""


CURVE_FIELDS: tuple[str, ...] = (
    "demonstrator", "seed", "index", "elapsed", "success", "certified_fraction",
    "estimated_fraction",
)  # fmt: skip
"""Columns of ``synthesis_curves.csv``: one row per demonstration of a synthesis run."""


def threshold_hits(records: Sequence[Any]) -> dict[str, Any]:
    """``demos_to_90``, ``time_to_90``, ... of synthesis records: the demonstrations and
    elapsed time (s) at which the certified coverage first reached each of :data:`THRESHOLDS`
    (None: never)."""
    out: dict[str, Any] = {}
    for level in THRESHOLDS:
        tag = f"{round(100 * level)}"
        hit = next((r for r in records if r.certified_fraction >= level), None)
        out[f"demos_to_{tag}"] = None if hit is None else int(hit.index) + 1
        out[f"time_to_{tag}"] = None if hit is None else float(hit.elapsed)
    return out


def finite_or_none(value: Any) -> float | None:
    """``float(value)`` when it is a finite number, else None."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None
