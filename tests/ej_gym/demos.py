"""Shared test demonstrations: a known-valid rollout of paper-5r (no planner needed)."""

from __future__ import annotations

import numpy as np

from ej_gym.reference import segment_durations, waypoint_signal
from ej_gym.scenario import Scenario

# Arcs (phi0 rad, kappa rad/m) of the witness path of paper-5r: the arm curls, turns and uncurls
# past the obstacles (see tests/ej_gym/test_scenario.py); the first is the Init centre.
WITNESS = [(-0.9, 0.8), (-1.35, 2.6), (-1.2, 2.65), (0.3, 2.55), (1.2, 2.1)]


def arc_config(lengths: np.ndarray, phi0: float, kappa: float) -> np.ndarray:
    """Joint angles of the arm tracing the arc: link k points along ``phi0 + kappa * s_k``."""
    mid = np.cumsum(lengths) - 0.5 * lengths
    return np.diff(np.concatenate([[0.0], phi0 + kappa * mid]))


def witness_waypoints(scenario: Scenario, start: np.ndarray | None = None) -> np.ndarray:
    wp = np.array([arc_config(scenario.arm.link_lengths, *w) for w in WITNESS])
    wp[0] = scenario.init.center if start is None else start
    return wp


def witness_demo(scenario: Scenario, start: np.ndarray | None = None):
    """``(x0, v)``: rest at ``start`` (default the Init centre), then the tracking signal of the
    witness waypoints at the scenario's speed and acceleration limits, for ``max_steps``."""
    wp = witness_waypoints(scenario, start)
    dur = segment_durations(wp, scenario.max_joint_speed, scenario.max_joint_acceleration)
    v = waypoint_signal(wp, dur, scenario.design.K, scenario.control_period, scenario.max_steps)
    return scenario.rest_state(wp[0]), v
