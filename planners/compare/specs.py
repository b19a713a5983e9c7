"""The demonstrators of a comparison: names resolved through :mod:`ej_gym.demonstrators.registry`
(the same names every ``ej-gym`` command accepts) and the Init sample every demonstrator starts
from."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ej_gym.demonstrators import registry as demonstrators

__all__ = ["DemonstratorSpec", "build_demonstrator", "init_sample", "parse_demonstrator"]


@dataclasses.dataclass(frozen=True)
class DemonstratorSpec:
    """A demonstrator of the comparison.

    Attributes:
        label: the canonical name used in every output (``RRTConnect``, ``kinodynamic``,
            ``witness``, ``sb3``, ``sb3:PATH``).
        kind: the registry entry's kind
        (:attr:`ej_gym.demonstrators.registry.DemonstratorEntry.kind`):
            ``"geometric"`` (an OMPL geometric planner), ``"kinodynamic"``, ``"sb3"``,
            ``"witness"``, ``"waypoints"``, ``"teach"`` or another registered kind.
        planner: the ``ompl.geometric`` class name for ``"geometric"``, else None.
        path: the argument of a parameterised name (the policy path of ``sb3:PATH``, the file
            of ``teach:FILE``), else None.
    """

    label: str
    kind: str
    planner: str | None = None
    path: str | None = None


def parse_demonstrator(text: str) -> DemonstratorSpec:
    """The :class:`DemonstratorSpec` of a ``--demonstrators`` entry: any name of
    :mod:`ej_gym.demonstrators.registry` (case-insensitive): the OMPL geometric planners by class
    name, ``kinodynamic``, ``witness``, ``sb3[:PATH]``, ``waypoints:FILE``, ``teach:FILE`` and those
    of installed packages.

    Raises:
        ValueError: an empty or unknown name (the message lists the registered ones), or a
            missing or empty argument.
    """
    raw = str(text).strip()
    if not raw:
        raise ValueError("demonstrators: an empty demonstrator name")
    entry, argument = demonstrators.parse(raw)
    label = demonstrators.canonical(raw)
    planner = entry.defaults.get("planner") if entry.kind == "geometric" else None
    return DemonstratorSpec(label, entry.kind, planner=planner, path=argument)


def build_demonstrator(
    spec: DemonstratorSpec, scenario: Any, plan_time: float, kinodynamic_time: float
) -> Any:
    """A :class:`~ej_gym.demonstrators.protocol.Demonstrator` for ``spec``
    (:func:`ej_gym.demonstrators.registry.make`).

    Args:
        spec: from :func:`parse_demonstrator`.
        scenario: the task.
        plan_time: the time limit per attempt, s, of the demonstrators that plan (the geometric
            planners and any other registered with a time limit).
        kinodynamic_time: the kinodynamic planner's time limit, s.

    Raises:
        ValueError: a demonstrator whose optional dependencies are missing, or one that cannot be
            built (a policy or file it cannot load).
    """
    entry = demonstrators.entry(spec.label)
    kwargs: dict[str, Any] = {}
    if entry.time_limit:
        limit = kinodynamic_time if entry.kind == "kinodynamic" else plan_time
        kwargs["time_limit"] = float(limit)
    return demonstrators.make(spec.label, scenario, **kwargs)


def init_sample(scenario: Any, seed: int, sample: int) -> tuple[np.ndarray, np.ndarray]:
    """``(point, x0)``: the Init point (``q``, or ``(q, dq)`` with a velocity box) of run
    ``(seed, sample)``, uniform in Init from ``default_rng([seed, sample, 0])``, and its state
    (4N,). The same for every demonstrator, and independent of how many samples are drawn."""
    s = scenario.init.sample(np.random.default_rng([int(seed), int(sample), 0]))
    if scenario.init.has_velocity:
        return np.concatenate([s.q, s.dq]), scenario.initial_state(s.q, s.dq)
    return np.array(s.q), scenario.initial_state(s.q)
