"""Plot of the coverage of Init: a 2D slice with the balls drawn and the certified cells shaded.

The two fractions are labelled apart, never merged: "certified (lower bound)" is the volume of the
partition's proven cells (:meth:`Coverage.certified_fraction`), "estimated (Monte Carlo)" the
sampled fraction with its confidence interval (:meth:`Coverage.estimated_fraction`). Both are
fractions of the whole Init box, not of the slice drawn.

matplotlib is imported inside the function (importing this module stays cheap); with ``ax=None``
the figure is a bare :class:`matplotlib.figure.Figure` (no pyplot state, any backend saves it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ej_gym.coverage import Coverage, _Forms

__all__ = ["plot_coverage"]

_GRID = 241


def _label(coverage: Coverage, dim: int) -> str:
    n = coverage.scenario.n_links
    if dim < n:
        return f"q[{dim}] (rad)"
    return f"dq[{dim - n}] (rad/s)"


def _interval(
    form: tuple[np.ndarray, ...], link: int, comp: int, point: np.ndarray, bound2: float
) -> tuple[float, float] | None:
    """Where ``f_link`` restricted to its component ``comp`` (others at ``point``'s values) is
    ``<= bound2``: an interval, or None."""
    mu, h, kappa = form[0][link], form[1][link], form[2][link]
    w = point - mu  # (m,)
    a = h[comp, comp]
    others = [k for k in range(mu.shape[0]) if k != comp]
    b = sum(2.0 * h[comp, k] * w[k] for k in others)
    c = sum(h[k, l] * w[k] * w[l] for k in others for l in others) + kappa - bound2
    disc = b * b - 4.0 * a * c
    if disc < 0:
        return None
    r = np.sqrt(disc)
    return mu[comp] + (-b - r) / (2 * a), mu[comp] + (-b + r) / (2 * a)


def plot_coverage(
    coverage: Coverage,
    *,
    dims: tuple[int, int] = (0, 1),
    fixed: Any = None,
    ax: Any = None,
    title: str | None = None,
    estimate_samples: int = 4000,
) -> Any:
    """A 2D slice of Init through ``fixed`` in the Init coordinates ``dims``.

    Drawn: the Init box outline, each ball's single-ball slice (contour ``psi = delta`` on a grid),
    its per-link set (an exact rectangle when the two dims belong to different links, else the
    contour ``max_i psi_i / delta_i = 1``), the ball centres, and the certified cells that meet the
    slice (shaded; each lies inside one ball, so its slice does too). The text box states the
    certified fraction (lower bound) and the estimated fraction (Monte Carlo, 95 % interval, seed 0)
    separately.

    Args:
        coverage: the :class:`~ej_gym.coverage.Coverage`.
        dims: two distinct Init coordinates (``0 .. N-1`` joints; ``N .. 2N-1`` velocities).
        fixed: (D,) the slice's point for the other coordinates (default the Init centre).
        ax: a matplotlib Axes to draw in (default a new Figure).
        title: the axes title (default the scenario name and the slice).
        estimate_samples: Monte Carlo samples for the estimated fraction.

    Returns:
        The matplotlib Figure.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    d = coverage.dims
    n = coverage.scenario.n_links
    i, j = (int(k) for k in dims)
    if i == j or not (0 <= i < d and 0 <= j < d):
        raise ValueError(
            f"plot_coverage: dims must be two distinct indices in [0, {d}), got {dims}"
        )
    point = coverage.center if fixed is None else np.asarray(fixed, dtype=np.float64)
    if point.shape != (d,) or not np.all(np.isfinite(point)):
        raise ValueError(f"plot_coverage: fixed must be a finite ({d},) Init point")
    if ax is None:
        fig = Figure(figsize=(6.4, 5.6))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    lo, hi = coverage.low, coverage.high
    span = np.maximum(hi - lo, 1e-3)
    xr = (lo[i] - 0.12 * span[i], hi[i] + 0.12 * span[i])
    yr = (lo[j] - 0.12 * span[j], hi[j] + 0.12 * span[j])

    # certified cells meeting the slice
    clo, chi = coverage.certified_cells()
    others = [k for k in range(d) if k not in (i, j)]
    on = np.all((clo[:, others] <= point[others]) & (chi[:, others] >= point[others]), axis=1)
    clo, chi = clo[on], chi[on]
    if clo.shape[0]:
        verts = np.stack(
            [
                np.stack([clo[:, i], clo[:, j]], axis=1),
                np.stack([chi[:, i], clo[:, j]], axis=1),
                np.stack([chi[:, i], chi[:, j]], axis=1),
                np.stack([clo[:, i], chi[:, j]], axis=1),
            ],
            axis=1,
        )
        ax.add_collection(
            PolyCollection(verts, facecolors="#9fd89f", edgecolors="#5fa85f", linewidths=0.2)
        )
    ax.add_patch(
        Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False, color="k", lw=1.5)
    )

    # the balls
    gx = np.linspace(*xr, _GRID)
    gy = np.linspace(*yr, _GRID)
    mx, my = np.meshgrid(gx, gy)
    z = np.broadcast_to(point, (*mx.shape, d)).copy()
    z[..., i], z[..., j] = mx, my
    xi = coverage.to_xi(z)
    design = coverage.design
    link_i, link_j = i % n, j % n
    m = 2 if coverage.velocity else 1
    block = np.arange(m)[None, :] * n + np.arange(n)[:, None]
    for ball in coverage.balls:
        if ball.delta > 0:
            psi = design.psi(xi, ball.xi0)
            if psi.min() < ball.delta < psi.max():
                ax.contour(mx, my, psi, levels=[ball.delta], colors="C0", linewidths=1.2)
        if ball.deltas is not None:
            if link_i != link_j:
                form = _Forms.of_ball(ball, design, m)
                bound2 = np.asarray(ball.deltas) ** 2
                rest_ok = all(
                    _contains_1d(form, k, point[block[k]], bound2[k])
                    for k in range(n)
                    if k not in (link_i, link_j)
                )
                iv = _interval(form, link_i, i // n, point[block[link_i]], bound2[link_i])
                jv = _interval(form, link_j, j // n, point[block[link_j]], bound2[link_j])
                if rest_ok and iv is not None and jv is not None:
                    ax.add_patch(
                        Rectangle(
                            (iv[0], jv[0]), iv[1] - iv[0], jv[1] - jv[0], fill=False,
                            color="C1", lw=1.2, ls="--",
                        )
                    )  # fmt: skip
            else:
                ratio = (design.psi_links(xi, ball.xi0) / np.asarray(ball.deltas)).max(axis=-1)
                if ratio.min() < 1.0 < ratio.max():
                    ax.contour(mx, my, ratio, levels=[1.0], colors="C1", linewidths=1.2)
        ax.plot(ball.xi0[i], ball.xi0[j], "k+", ms=6)  # Init coordinates lead xi

    cert = coverage.certified_fraction()
    est = coverage.estimated_fraction(estimate_samples, rng=0)
    text = (
        f"certified (lower bound): {cert:.4f}\n"
        f"estimated (Monte Carlo): {est.fraction:.4f}, "
        f"{100 * est.confidence:g} % CI [{est.low:.4f}, {est.high:.4f}], n = {est.n_samples}\n"
        f"fractions of all of Init; {len(coverage.balls)} balls, {coverage.n_cells} cells"
    )
    ax.text(
        0.01, 0.01, text, transform=ax.transAxes, fontsize=7.5, va="bottom", ha="left",
        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"},
    )  # fmt: skip
    handles = [
        Patch(facecolor="#9fd89f", edgecolor="#5fa85f", label="certified cells"),
        Line2D([], [], color="C0", label="ball: psi = delta"),
        Line2D([], [], color="C1", ls="--", label="per-link set"),
        Line2D([], [], color="k", lw=1.5, label="Init box"),
        Line2D([], [], color="k", marker="+", ls="", label="ball centre (projected)"),
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7.5)
    ax.set_xlim(*xr)
    ax.set_ylim(*yr)
    ax.set_xlabel(_label(coverage, i))
    ax.set_ylabel(_label(coverage, j))
    if title is None:
        fixed_note = "centre" if fixed is None else "given point"
        title = f"{coverage.scenario.name}: Init slice through the {fixed_note}"
    ax.set_title(title, fontsize=10)
    return fig


def _contains_1d(form: tuple[np.ndarray, ...], link: int, u: np.ndarray, bound2: float) -> bool:
    """Whether link ``link``'s block value ``u`` (m,) satisfies ``f_link(u) <= bound2``."""
    w = u - form[0][link]
    return bool(w @ form[1][link] @ w + form[2][link] <= bound2)
