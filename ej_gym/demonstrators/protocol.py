"""The ``Demonstrator`` protocol: anything that maps an initial state to an input signal ``v(t)``.

Defined here, in ``ej_gym``, so that ``ej_gym`` never imports ``planners``:
OMPL planners, trained policies, waypoint files and people all implement it.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Demonstration",
    "Demonstrator",
    "DescribedDemonstrator",
    "WaypointDemonstrator",
    "load_waypoints",
    "waypoint_file_demonstrator",
    "witness_demonstrator",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Demonstration:
    """A demonstrated rollout.

    Attributes:
        x0: (4N,) initial state ``(q, theta, dq, dtheta)``.
        v: (steps, N) input signal, rad/s^4, one row per control period (physical units).
        trajectory: (steps + 1, 4N) nominal ``xi`` at the control periods as the demonstrator
            simulated it, or None. Certification recomputes it and never trusts it.
        stats: planner statistics (plain Python values: e.g. ``planning_time`` s, ``path_length``
            rad, ``duration`` s, ``planner`` name, ``iterations``).
    """

    x0: np.ndarray
    v: np.ndarray
    trajectory: np.ndarray | None = None
    stats: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        x0 = np.array(self.x0, dtype=np.float64)
        v = np.array(self.v, dtype=np.float64)
        if x0.ndim != 1 or v.ndim != 2 or x0.shape[0] != 4 * v.shape[1] or v.shape[0] < 1:
            raise ValueError(
                f"Demonstration: x0 must be (4N,) and v (steps >= 1, N), got {x0.shape}, {v.shape}"
            )
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(v))):
            raise ValueError("Demonstration: x0 and v must be finite")
        x0.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "v", v)
        if self.trajectory is not None:
            traj = np.array(self.trajectory, dtype=np.float64)
            if traj.shape != (v.shape[0] + 1, x0.shape[0]):
                raise ValueError(
                    f"Demonstration: trajectory must be ({v.shape[0] + 1}, {x0.shape[0]}), "
                    f"got {traj.shape}"
                )
            traj.setflags(write=False)
            object.__setattr__(self, "trajectory", traj)


@runtime_checkable
class Demonstrator(Protocol):
    """Maps an initial state to a demonstration.

    ``demonstrate`` returns None when it cannot demonstrate from ``x0`` (no path in time, nominal
    invalid, ...) and then records why in ``last_failure`` (a short human-readable string); the
    synthesis loop goes on. Randomness comes only from ``rng`` so that a seeded run is
    reproducible.
    """

    last_failure: str | None

    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """A checked demonstration from ``x0`` (4N,), or None with :attr:`last_failure` set."""


@runtime_checkable
class DescribedDemonstrator(Demonstrator, Protocol):
    """A demonstrator that describes itself in one line (``description``, used in reports in
    place of its registry entry's description)."""

    description: str


class WaypointDemonstrator:
    """Demonstrations through fixed joint-space waypoints (after the start configuration).

    From any rest state ``x0`` it moves rest-to-rest to each waypoint in turn at the scenario's
    speed and acceleration limits (:func:`ej_gym.demonstrators.waypoints.waypoint_demonstration`); a
    recorded human demonstration replayed, or the presets' witness path. The nominal passes the
    checks of :func:`ej_gym.demonstrators.nominal_checks.check_nominal` (collision-free, in the
    Goal at the end; not certified: synthesis certifies it).

    Args:
        scenario: the task.
        waypoints: (W, N) joint configurations visited after ``x0``'s, rad.
    """

    def __init__(self, scenario: Any, waypoints: np.ndarray) -> None:
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != scenario.n_links or not np.all(np.isfinite(wp)):
            raise ValueError(f"waypoints: must be a finite (W, {scenario.n_links}) array")
        self.scenario = scenario
        self.waypoints = wp
        self.last_failure: str | None = None

    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """A checked demonstration from ``x0`` (4N,), or None with :attr:`last_failure` set."""
        from ej_gym.demonstrators.nominal_checks import DemonstrationFailure, check_nominal
        from ej_gym.demonstrators.waypoints import waypoint_demonstration

        n = self.scenario.n_links
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"WaypointDemonstrator: x0 must be a finite ({4 * n},) state")
        try:
            _, v = waypoint_demonstration(self.scenario, np.vstack([x0[:n], self.waypoints]))
            demo = check_nominal(
                self.scenario, None, x0, v, {"planner": "waypoints"}, certify=False
            )
        except (ValueError, DemonstrationFailure) as exc:
            self.last_failure = str(exc)
            return None
        self.last_failure = None
        return demo


def witness_demonstrator(scenario: Any) -> WaypointDemonstrator:
    """The witness path demonstrator: waypoints of
    :func:`ej_gym.demonstrators.waypoints.witness_waypoints` (registered as ``witness``)."""
    from ej_gym.demonstrators.waypoints import witness_waypoints

    return WaypointDemonstrator(scenario, witness_waypoints(scenario))


def load_waypoints(path: str | os.PathLike[str]) -> np.ndarray:
    """Joint-space waypoints (W, N), rad, from a ``.npy``, ``.json`` (a list of lists), ``.csv``
    or whitespace-separated text file.

    Raises:
        ValueError: no such file, or a file that does not hold a numeric table.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"demonstrator waypoints:{path}: no such file")
    try:
        if p.suffix == ".npy":
            return np.load(p, allow_pickle=False)
        if p.suffix == ".json":
            return np.asarray(json.loads(p.read_text()), dtype=np.float64)
        return np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None, ndmin=2)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"demonstrator waypoints:{path}: cannot read waypoints: {exc}") from None


def waypoint_file_demonstrator(scenario: Any, path: str | os.PathLike[str]) -> WaypointDemonstrator:
    """A :class:`WaypointDemonstrator` through the waypoints of a file (:func:`load_waypoints`;
    registered as ``waypoints:FILE``)."""
    return WaypointDemonstrator(scenario, load_waypoints(path))
