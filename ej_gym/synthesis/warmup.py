"""Compile ahead: the kernels a synthesis run's jobs use, compiled in parallel across its workers
before the first round.

A job demonstrates from a start and certifies the rollout (:class:`~ej_gym.synthesis.jobs.Job`).
On a cold numba cache its first call compiles every kernel of both stages one after the other in
one worker while the other workers wait for the round. :func:`start_warm_up` instead hands the
workers one unit each, through the run's executor, and returns at once: ``"certify"``
(:func:`certify_rollout` of the scenario's witness demonstration, which compiles the dynamics, task
and box-certificate kernels) and ``"demonstrate"`` (one demonstration from the Init centre, which
compiles the demonstrator's kernels). Each unit compiles into numba's shared on-disk cache, so the
first round's jobs load every kernel instead of compiling it again. The units' results are thrown
away: a job is a pure function of its item, so a run gives the same controller with or without the
warm-up; a unit that fails (a scenario whose witness path does not fit, a demonstrator that raises)
is skipped and its kernels compile in the first round, as without the warm-up.

On a warm cache the units only load kernels (what the first round would load) and take one
short demonstration and certification. The in-process executor gets no units (the run's first
job compiles in that same process anyway).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ej_gym.certificates.rollout import certify_rollout
from ej_gym.demonstrators.waypoints import witness_demonstration
from ej_gym.model import compile_cache
from ej_gym.synthesis.executors import Executor, LocalExecutor, submit
from ej_gym.task.scenario import Scenario

__all__ = ["UNITS", "WarmUnit", "WarmUp", "run_unit", "start_warm_up", "warm_up"]

UNITS: tuple[str, ...] = ("certify", "demonstrate")
"""The warm-up units, the longest to compile first."""


@dataclasses.dataclass(frozen=True, eq=False)
class WarmUnit:
    """One warm-up unit, sent to a worker (picklable).

    Attributes:
        name: one of :data:`UNITS`.
        scenario: the run's task.
        demonstrator: the run's demonstrator (used by ``"demonstrate"`` only).
        samples_per_period: the certificate's geometry sub-samples per control period.
        per_link: certify per-link radii too, as the run's jobs do.
        stream, token: the parent's compile notice (:func:`ej_gym.model.compile_cache.
            worker_announcer`); ``token`` None: no notice.
    """

    name: str
    scenario: Scenario
    demonstrator: Any
    samples_per_period: int
    per_link: bool
    stream: str | None = None
    token: str | None = None


def _init_centre_state(scenario: Scenario) -> np.ndarray:
    init = scenario.init
    dq = None
    if init.has_velocity:
        assert init.dq_low is not None and init.dq_high is not None
        dq = 0.5 * (init.dq_low + init.dq_high)
    return scenario.initial_state(init.center, dq)


def run_unit(unit: WarmUnit) -> dict[str, Any]:
    """Run ``unit`` (in a worker): its kernels are compiled or loaded into this process and
    numba's cache. Returns ``{"name", "seconds", "compiled", "error"}``: the kernels compiled
    here (cache misses) and why the unit stopped early (None when it ran through)."""
    if unit.name not in UNITS:
        raise ValueError(f"run_unit: name must be one of {UNITS}, got {unit.name!r}")
    if unit.token is not None:
        compile_cache.worker_announcer(unit.stream, unit.token)
    before = compile_cache.compile_count()
    t0 = time.perf_counter()
    error = None
    sc = unit.scenario
    try:
        if unit.name == "certify":
            x0, v = witness_demonstration(sc)
            certify_rollout(
                sc, x0, v, samples_per_period=unit.samples_per_period, per_link=unit.per_link
            )
        else:
            unit.demonstrator.demonstrate(_init_centre_state(sc), np.random.default_rng(0))
    except Exception as exc:  # a unit is an optimisation: its failure only forgoes it
        error = f"{type(exc).__name__}: {exc}"
    return {
        "name": unit.name,
        "seconds": time.perf_counter() - t0,
        "compiled": compile_cache.compile_count() - before,
        "error": error,
    }


class WarmUp:
    """The warm-up units in flight on a run's workers (:func:`start_warm_up`).

    The parent goes on with the run's set-up and hands the first rounds to the executor meanwhile:
    a worker takes the first round's items after its unit (the executor keeps the items' order),
    so every round's jobs find the kernels compiled.
    """

    def __init__(self, pending: Any, started: float) -> None:
        self._pending = pending
        self._started = started
        self.reports: list[dict[str, Any]] | None = None
        self.seconds = 0.0

    def collect(self) -> list[dict[str, Any]]:
        """The units' reports (:func:`run_unit`), waiting for them once; empty when the executor
        failed them (a worker that died: the executor replaces its pool and counts it, as after
        a round). :attr:`seconds` is then the time from the start of the warm-up to this first
        collection (the units' own times are in the reports)."""
        if self.reports is None:
            try:
                self.reports = list(self._pending.result())
            except Exception:  # a worker lost in the warm-up (say, a demonstrator that kills it)
                self.reports = []  # the run goes on (the executor counts the pool it replaced)
            self.seconds = time.perf_counter() - self._started
        return self.reports


def start_warm_up(
    executor: Executor,
    scenario: Scenario,
    demonstrator: Any,
    *,
    samples_per_period: int,
    per_link: bool,
) -> WarmUp | None:
    """Hand one :data:`UNITS` entry each to ``executor``'s workers (see the module docstring)
    and return at once; None for an in-process executor or one worker. The parent's compile
    notice (:func:`ej_gym.model.compile_cache.announce_compiles`) is passed on, so the workers'
    compiles show it too, once per run."""
    if isinstance(executor, LocalExecutor) or getattr(executor, "workers", 1) < 2:
        return None
    announcer = compile_cache.current_announcer()
    stream = None if announcer is None else announcer.stream
    token = None if announcer is None else announcer.token
    units = [
        WarmUnit(name, scenario, demonstrator, samples_per_period, per_link, stream, token)
        for name in UNITS
    ]
    started = time.perf_counter()
    try:
        pending = submit(executor, run_unit, units)
    except Exception:  # a pool that cannot take them: the first round compiles, as without
        return None
    return WarmUp(pending, started)


def warm_up(
    executor: Executor,
    scenario: Scenario,
    demonstrator: Any,
    *,
    samples_per_period: int,
    per_link: bool,
) -> list[dict[str, Any]]:
    """:func:`start_warm_up` and wait for it: the units' reports (:func:`run_unit`), empty when
    nothing was sent or the executor failed them."""
    started = start_warm_up(
        executor, scenario, demonstrator, samples_per_period=samples_per_period, per_link=per_link
    )
    return [] if started is None else started.collect()
