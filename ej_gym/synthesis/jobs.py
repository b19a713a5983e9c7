"""What a synthesis run sends to its executor's workers: one job per start point, demonstrate
and certify, a pure function of the run's :class:`JobSpec` and the :class:`JobItem`.

For the process pool and Ray the spec (the scenario and the demonstrator) travels with every
task as one pickled payload, unpickled once per worker process and reused by every later task of
the same run (:func:`ej_gym.synthesis.executors.cached_job`, keyed by the job's token), so each
worker builds the scenario's cached world, dynamics and design once.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
import uuid
from typing import Any

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.rollout import Certificate, certify_rollout
from ej_gym.demonstrators.info import capabilities
from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.synthesis.executors import Executor, cached_job
from ej_gym.synthesis.refine import refine_demonstration
from ej_gym.synthesis.report import to_plain
from ej_gym.task.scenario import Scenario

__all__ = [
    "NOT_STARTED",
    "Job",
    "JobItem",
    "JobResult",
    "JobSpec",
    "check_picklable",
    "invalid_reason",
]

NOT_STARTED = "not_started"
"""The ``failure_stage`` of a job that started no demonstration because its item's deadline had
passed (the loop drops such results: they are not demonstrations)."""


@dataclasses.dataclass(frozen=True, eq=False)
class JobItem:
    """One start point of a round.

    Attributes:
        index: the demonstration's 0-based number (it seeds the demonstration).
        point: the Init point (``q``, or ``(q, dq)``).
        x0: (4N,) its initial state.
        seed: the run's seed.
        path_hint: (K, N) waypoints of an earlier demonstration's path for a demonstrator that
            takes one (its :func:`~ej_gym.demonstrators.info.capabilities` say ``path_hint``; see
            :meth:`planners.ompl_geometric.OMPLDemonstrator.demonstrate`), or None.
        deadline: the wall-clock time (``time.time()``, s) after which the job starts no
            demonstration (its result is then :data:`NOT_STARTED`), or None.
    """

    index: int
    point: np.ndarray
    x0: np.ndarray
    seed: int
    path_hint: np.ndarray | None = None
    deadline: float | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class JobResult:
    """What a job sends back (picklable): a ball or a failure, and the stage times.

    Attributes:
        index: the item's index.
        ball: the certified ball, None on failure.
        failure_stage: ``"demonstrate"`` or ``"certify"`` (None on success), or
            :data:`NOT_STARTED` (the deadline had passed); ``failure``: why.
        certificate: on success, the certificate's summary (radii, binding, times, refine gain).
        stats: the demonstrator's statistics.
        times: s per stage: ``demonstrate``, ``certify``, ``refine``.
    """

    index: int
    ball: CertifiedBall | None
    failure_stage: str | None
    failure: str | None
    certificate: dict[str, Any] | None
    stats: dict[str, Any]
    times: dict[str, float]


@dataclasses.dataclass(frozen=True, eq=False)
class JobSpec:
    """What every job of a run shares.

    Attributes:
        scenario: the task.
        demonstrator: gives the signal ``v(t)`` from a start.
        per_link: certify per-link radii too.
        samples_per_period: the certificate's geometry sub-samples per control period.
        refine_candidates: most deformed signals certified per demonstration; 0: demonstrations
            are not refined.
    """

    scenario: Scenario
    demonstrator: Any
    per_link: bool
    samples_per_period: int
    refine_candidates: int = 0


def invalid_reason(scenario: Scenario, cert: Certificate) -> str:
    """Why a certificate has no positive radius, in words (a robust certificate's own reason
    first: a torque limit that binds, or a model error the tube does not absorb)."""
    if cert.robust_reason is not None:
        return cert.robust_reason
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


class Job:
    """Demonstrate from one start point and certify: a pure function of (spec, item), seeded by
    ``np.random.default_rng([item.seed, item.index])``.

    Args:
        spec: what every job of the run shares.
        token: the job's identity in the workers' cache (default a fresh ``uuid4`` hex).
    """

    def __init__(self, spec: JobSpec, token: str | None = None) -> None:
        self.spec = spec
        self.token = uuid.uuid4().hex if token is None else token
        self._payload: bytes | None = None

    def payload(self) -> bytes:
        """The pickled spec (pickled once)."""
        if self._payload is None:
            self._payload = pickle.dumps(self.spec, protocol=pickle.HIGHEST_PROTOCOL)
        return self._payload

    def __reduce__(self) -> tuple[Any, ...]:
        return (cached_job, (self.token, self.payload(), Job))

    def __call__(self, item: JobItem) -> JobResult:
        """Demonstrate from ``item``, certify (and refine), and say what came of it."""
        spec = self.spec
        times = {"demonstrate": 0.0, "certify": 0.0, "refine": 0.0}

        def failed(stage: str, reason: str, stats: dict[str, Any] | None = None) -> JobResult:
            return JobResult(item.index, None, stage, reason, None, stats or {}, times)

        if item.deadline is not None and time.time() >= item.deadline:
            return failed(NOT_STARTED, "the deadline (time limit) had passed")
        rng = np.random.default_rng([item.seed, item.index])
        t0 = time.perf_counter()
        try:
            if item.path_hint is not None and capabilities(spec.demonstrator).path_hint:
                demo = spec.demonstrator.demonstrate(
                    np.array(item.x0), rng, path_hint=np.array(item.path_hint)
                )
            else:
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
        stats = to_plain(dict(demo.stats))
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
            return failed("certify", invalid_reason(spec.scenario, cert), stats)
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
        return JobResult(item.index, cert.ball(), None, None, summary, stats, times)


def check_picklable(demonstrator: Any, executor: Executor) -> None:
    """Raise a clear error when ``demonstrator`` cannot be sent to ``executor``'s workers.

    Raises:
        ValueError: it does not pickle (the message names the executor and the cause).
    """
    try:
        pickle.dumps(demonstrator, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        raise ValueError(
            f"synthesize: the demonstrator ({type(demonstrator).__name__}) cannot be sent to the "
            f"{executor.name!r} executor's workers: it does not pickle ({type(exc).__name__}: "
            f"{exc}); use executor='local'"
        ) from None
