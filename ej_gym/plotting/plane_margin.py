"""A certified ball's margin on a plane of linear coordinates, for drawing its sets on a slice
(each set's :meth:`~ej_gym.certificates.sets.CertifiedSet.margin_on_plane`)."""

from __future__ import annotations

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.model.linear import LinearDesign

__all__ = ["margin_on_plane"]


def margin_on_plane(
    ball: CertifiedBall,
    design: LinearDesign,
    xi_base: np.ndarray,
    i: int,
    j: int,
    xs: np.ndarray,
    ys: np.ndarray,
) -> np.ndarray:
    """``ball.margin_xi`` on the grid ``xi = xi_base`` with ``xi[i] = x``, ``xi[j] = y``.

    Args:
        ball: the certified ball.
        design: the design it was certified under.
        xi_base: (4N,) the plane's base point (linear coordinates).
        i, j: two distinct coordinates of ``xi`` spanning the plane.
        xs: (G,) values of ``xi[i]`` (the grid's columns).
        ys: (H,) values of ``xi[j]`` (the grid's rows).

    Returns:
        (H, G) margins: ``> 0`` inside the ball's certified set (single ball, per-link set or
        box), as :meth:`~ej_gym.certificates.ball.CertifiedBall.margin_xi`.
    """
    n = design.n_links
    base = np.asarray(xi_base, dtype=np.float64)
    if base.shape != (4 * n,) or i == j or not (0 <= i < 4 * n and 0 <= j < 4 * n):
        raise ValueError(f"margin_on_plane: xi_base must be ({4 * n},), i != j in [0, {4 * n})")
    return ball.margin_on_plane(
        design, base, i, j, np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    )
