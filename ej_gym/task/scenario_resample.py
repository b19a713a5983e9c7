"""Resampling a scenario to another number of links (the ``n_links`` override of
:meth:`Scenario.with_overrides <ej_gym.task.scenario.Scenario.with_overrides>`): per-link values
and configurations interpolated along the arm."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.model.dynamics import joint_positions
from ej_gym.model.params import ArmParameters, uniform_arm
from ej_gym.task.goals import JointBoxGoal
from ej_gym.task.init_set import InitSet
from ej_gym.task.scenario_errors import ScenarioError
from ej_gym.task.scenario_fields import SCENARIO_FIELDS

if TYPE_CHECKING:
    from ej_gym.task.scenario import Scenario

__all__ = ["link_midpoints", "resample_configuration", "resample_per_link", "resampled_fields"]


def link_midpoints(lengths: np.ndarray) -> np.ndarray:
    """Arc length of each link's midpoint as a fraction of the reach, (N,)."""
    return (np.cumsum(lengths) - 0.5 * lengths) / lengths.sum()


def resample_per_link(values: np.ndarray, old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Linear interpolation over the normalised link-midpoint position (constant at the ends)."""
    return np.interp(link_midpoints(new), link_midpoints(old), values)


def resample_configuration(q: np.ndarray, old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Joint angles of the ``new`` arm that trace the ``old`` arm's shape.

    The new joints are placed at the same fractions of the reach along the old arm's polyline,
    and each new link takes the direction of the chord between its two joints (unwrapped to the
    old link direction at the chord's midpoint).
    """
    phi_old = np.cumsum(q)
    pts_old = joint_positions(q, old)
    s_old = np.concatenate([[0.0], np.cumsum(old)]) / old.sum()
    s_new = np.concatenate([[0.0], np.cumsum(new)]) / new.sum()
    s_new[-1] = 1.0

    def point(s: float) -> np.ndarray:
        k = min(int(np.searchsorted(s_old, s, side="right")) - 1, old.shape[0] - 1)
        t = (s - s_old[k]) * old.sum()
        return pts_old[k] + t * np.array([math.cos(phi_old[k]), math.sin(phi_old[k])])

    pts = np.array([point(s) for s in s_new])
    chord = np.diff(pts, axis=0)
    phi = np.arctan2(chord[:, 1], chord[:, 0])
    mids = 0.5 * (s_new[:-1] + s_new[1:])
    idx = np.minimum(np.searchsorted(s_old, mids, side="right") - 1, old.shape[0] - 1)
    ref = phi_old[idx]
    phi = ref + np.mod(phi - ref + math.pi, 2.0 * math.pi) - math.pi
    return np.diff(np.concatenate([[0.0], phi]))


def resampled_fields(scenario: Scenario, n: int, changes: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of ``scenario`` for ``n`` links that ``changes`` does not give.

    The arm becomes ``uniform_arm(n, ...)`` with the same reach, total link mass and mean
    per-link motor, gear, stiffness and damping values (and gravity); every per-link field
    (:data:`~ej_gym.task.scenario_fields.SCENARIO_FIELDS` with ``per_link``) is interpolated
    over the normalised link midpoints; the Init centre becomes the configuration tracing the
    old centre's shape, its half-widths (and velocity bounds) interpolated and scaled by
    ``N_old / n``.

    Raises:
        ScenarioError: an ``arm`` change of another length, or a joint-space Goal without a
            ``goal`` change.
    """
    old_arm = scenario.arm
    arm = changes.get("arm")
    if arm is None:
        arm = uniform_arm(
            n,
            total_length=old_arm.reach,
            total_link_mass=float(old_arm.link_masses.sum()),
            motor_mass=float(old_arm.motor_masses.mean()),
            motor_inertia=float(old_arm.motor_inertias.mean()),
            gear_ratio=float(old_arm.gear_ratios.mean()),
            stiffness=float(old_arm.stiffness.mean()),
            link_damping=float(old_arm.link_damping.mean()),
            motor_damping=float(old_arm.motor_damping.mean()),
            gravity=old_arm.gravity,
        )
    elif not isinstance(arm, ArmParameters) or arm.n_links != n:
        raise ScenarioError("Scenario", "arm", f"must be ArmParameters with n_links = {n} links")
    old_l, new_l = old_arm.link_lengths, arm.link_lengths
    out: dict[str, Any] = {"arm": arm}
    for field in SCENARIO_FIELDS:
        value = getattr(scenario, field.name)
        if field.per_link and field.name not in changes and value is not None:
            out[field.name] = resample_per_link(value, old_l, new_l)
    if "init" not in changes:
        init = scenario.init
        scale = scenario.n_links / n
        center = resample_configuration(init.center, old_l, new_l)
        half = resample_per_link(init.half_widths, old_l, new_l) * scale
        kwargs: dict[str, Any] = {"q_low": center - half, "q_high": center + half}
        if init.has_velocity:
            assert init.dq_low is not None and init.dq_high is not None
            kwargs["dq_low"] = resample_per_link(init.dq_low, old_l, new_l) * scale
            kwargs["dq_high"] = resample_per_link(init.dq_high, old_l, new_l) * scale
        out["init"] = InitSet(**kwargs)
    if "goal" not in changes and isinstance(scenario.goal, JointBoxGoal):
        raise ScenarioError(
            "Scenario",
            "goal",
            f"a joint-space goal cannot follow n_links = {n}; pass goal= as well",
        )
    return out
