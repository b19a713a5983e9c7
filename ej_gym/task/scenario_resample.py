"""Resampling a scenario's per-link values and configurations to another number of links (the
``n_links`` override of :meth:`Scenario.replace <ej_gym.task.scenario.Scenario.replace>`)."""

from __future__ import annotations

import math

import numpy as np

from ej_gym.model.dynamics import joint_positions

__all__ = ["link_midpoints", "resample_configuration", "resample_per_link"]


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
