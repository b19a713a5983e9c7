"""A certified ball's margin on a plane of linear coordinates, for drawing its set on a slice.

:meth:`ej_gym.certificates.rollout.CertifiedBall.margin_xi` evaluates the CAF of every link at every
point. On a plane through a point ``xi_base`` spanned by two coordinates ``i`` and ``j`` of ``xi``
only the links owning those two coordinates change (``xi``'s flat layout puts coordinate ``k N + l``
in link ``l``, derivative order ``k``), so the others' terms ``e_l^T P_l e_l`` are computed once
and the grid costs the work of at most two 4x4 blocks per point instead of ``N``. The result is
the same margin up to the rounding of the sums' order.
"""

from __future__ import annotations

import numpy as np

from ej_gym.certificates.box import OFF_SLICE_TOLERANCE
from ej_gym.certificates.rollout import CertifiedBall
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
        box), as :meth:`~ej_gym.certificates.rollout.CertifiedBall.margin_xi`.
    """
    n = design.n_links
    base = np.asarray(xi_base, dtype=np.float64)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if base.shape != (4 * n,) or i == j or not (0 <= i < 4 * n and 0 <= j < 4 * n):
        raise ValueError(f"margin_on_plane: xi_base must be ({4 * n},), i != j in [0, {4 * n})")
    e0 = (base - ball.xi0).reshape(4, n)  # (order, link)
    f_base = np.einsum("kl,lkm,ml->l", e0, design.P, e0)  # each link's e^T P e at the base
    links = sorted({i % n, j % n})
    grid = np.broadcast_to(e0[:, links].T, (ys.size, xs.size, len(links), 4)).copy()
    for c, vals, axis in ((i, xs, 1), (j, ys, 0)):
        shape = (1, -1) if axis == 1 else (-1, 1)
        grid[..., links.index(c % n), c // n] = (vals - ball.xi0[c]).reshape(shape)
    f_grid = np.stack(
        [np.sum((grid[..., a, :] @ design.P[link]) * grid[..., a, :], axis=-1) for a, link in
         enumerate(links)],
        axis=-1,
    )  # (H, G, L): each changing link's e^T P e on the grid  # fmt: skip
    rest = np.ones(n, dtype=bool)
    rest[links] = False
    sq = float(f_base[rest].sum()) + f_grid.sum(axis=-1)
    out = 1.0 - np.sqrt(np.maximum(sq, 0.0)) / max(ball.delta, 1e-300)
    if ball.deltas is not None:
        dl = np.maximum(ball.deltas, 1e-300)
        ratio = np.sqrt(np.maximum(f_grid, 0.0)) / dl[links]
        worst = ratio.max(axis=-1)
        if rest.any():
            worst = np.maximum(
                worst, float(np.max(np.sqrt(np.maximum(f_base[rest], 0.0)) / dl[rest]))
            )
        out = np.maximum(out, 1.0 - worst)
    if ball.box is not None:
        d = ball.box.shape[0]
        half = np.maximum(ball.box, 1e-300)
        off = np.abs(base).copy()  # the coordinates beyond the box must be ~0 (on its slice)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio_base = np.abs(base[:d] - ball.xi0[:d]) / half
        fixed = np.ones(d, dtype=bool)
        worst = np.zeros((ys.size, xs.size))
        on = np.ones((ys.size, xs.size), dtype=bool)
        for c, vals, shape in ((i, xs, (1, -1)), (j, ys, (-1, 1))):
            if c < d:
                fixed[c] = False
                with np.errstate(divide="ignore", invalid="ignore"):
                    worst = np.maximum(worst, (np.abs(vals - ball.xi0[c]) / half[c]).reshape(shape))
            else:
                off[c] = 0.0
                on = on & (np.abs(vals) <= OFF_SLICE_TOLERANCE).reshape(shape)
        if fixed.any():
            worst = np.maximum(worst, float(np.max(ratio_base[fixed])))
        on = on & bool(np.all(off[d:] <= OFF_SLICE_TOLERANCE))
        out = np.maximum(out, np.where(on, 1.0 - worst, -np.inf))
    return out
