"""Hand-made demonstrations: joint-space waypoints turned into the tracking signal ``v``.

The paper's demonstrations came from a person moving sliders; this module holds the same kind of
demonstration written down as waypoints, for the preset scenarios: the arm shapes are arcs
(link ``k`` points along ``phi0 + kappa * s_k``, ``s_k`` the arc length to the link's middle),
joined by rest-to-rest smootherstep segments at the scenario's joint speed and acceleration limits
(:mod:`ej_gym.model.reference`), and ``v = q_des'''' - K xi_des`` (paper eq. 33). Planners
(:mod:`planners`) produce the general case; these serve tests, benchmarks and examples.
"""

from __future__ import annotations

import numpy as np

from ej_gym.model.reference import segment_durations, waypoint_signal
from ej_gym.task.scenario import Scenario

__all__ = [
    "PRESET_ARCS",
    "arc_config",
    "waypoint_demonstration",
    "witness_demonstration",
    "witness_waypoints",
]

PRESET_ARCS: tuple[tuple[float, float], ...] = (
    (-0.9, 0.8),
    (-1.35, 2.6),
    (-1.2, 2.65),
    (0.3, 2.55),
    (1.2, 2.1),
)
"""Arcs ``(phi0 rad, kappa rad/m)`` of the witness path shared by the presets: from the Init centre
the arm curls, turns and uncurls past the obstacle ring into the Goal (collision-free for every
preset, tested in tests/ej_gym/task/test_scenario.py)."""


def arc_config(lengths: np.ndarray, phi0: float, kappa: float) -> np.ndarray:
    """Joint angles of the arm tracing an arc: link k points along ``phi0 + kappa * s_k``."""
    lengths = np.asarray(lengths, dtype=np.float64)
    mid = np.cumsum(lengths) - 0.5 * lengths
    return np.diff(np.concatenate([[0.0], phi0 + kappa * mid]))


def witness_waypoints(scenario: Scenario) -> np.ndarray:
    """The witness path's waypoints after the start: :data:`PRESET_ARCS` without its first arc
    (the Init centre), for any number of links; (len(PRESET_ARCS) - 1, N), rad."""
    return np.array([arc_config(scenario.arm.link_lengths, *arc) for arc in PRESET_ARCS[1:]])


def waypoint_demonstration(
    scenario: Scenario, waypoints: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, v)``: rest at the first waypoint, then the tracking signal through the waypoints at
    the scenario's limits, for ``max_steps`` control periods (resting at the last one).

    Raises:
        ValueError: when the waypoints are malformed or do not fit in ``t_max``.
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    n = scenario.n_links
    if wp.ndim != 2 or wp.shape[1] != n or wp.shape[0] < 2 or not np.all(np.isfinite(wp)):
        raise ValueError(f"waypoints: must be a finite (W >= 2, {n}) array, got {wp.shape}")
    dur = segment_durations(wp, scenario.max_joint_speed, scenario.max_joint_acceleration)
    if dur.sum() > scenario.t_max:
        raise ValueError(
            f"waypoints: the motion takes {dur.sum():.2f} s at the limits, more than "
            f"t_max = {scenario.t_max} s"
        )
    v = waypoint_signal(wp, dur, scenario.design.K, scenario.control_period, scenario.max_steps)
    return scenario.rest_state(wp[0]), v


def witness_demonstration(
    scenario: Scenario, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The witness path of :data:`PRESET_ARCS` from ``start`` (default the Init centre)."""
    wp = np.array([arc_config(scenario.arm.link_lengths, *arc) for arc in PRESET_ARCS])
    wp[0] = scenario.init.center if start is None else np.asarray(start, dtype=np.float64)
    return waypoint_demonstration(scenario, wp)
