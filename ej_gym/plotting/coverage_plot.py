"""Plot of the coverage of Init: a 2D slice with the balls drawn and the certified regions shaded.

For the exact box coverage (``method="boxes"``, the default) the slice shows the certified pieces
(shaded by which certified box of its ball each was cut from: the ball's own box, the box
inscribed in its per-link set, the box inscribed in its single ball) and the uncovered boxes
(outlined; hatched where given up), every one that meets the slice; for the dyadic partition the
certified cells. All are clipped to the axes, and the legend sits outside them.

The two fractions are labelled apart, never merged: "certified (lower bound)" is the volume of the
proven part (:meth:`Coverage.certified_fraction`), "estimated (Monte Carlo)" the
sampled fraction with its confidence interval (:meth:`Coverage.estimated_fraction`). Both are
fractions of the whole Init box, not of the slice drawn.

matplotlib is imported inside the function (importing this module stays cheap); with ``ax=None``
the figure is a bare :class:`matplotlib.figure.Figure` (no pyplot state, any backend saves it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ej_gym.coverage import Coverage, QuadraticForms

__all__ = ["plot_coverage"]

_GRID = 241
_MAX_DRAWN = 20_000  # most boxes drawn per kind (the largest first)
_PIECE_COLOURS = {0: ("#8fd0f0", "#3f90c0"), 1: ("#9fd89f", "#5fa85f"), 2: ("#f0d890", "#c0a040")}
_PIECE_LABELS = {
    0: "certified: ball's box",
    1: "certified: per-link set's box",
    2: "certified: single ball's box",
}


def _on_slice(lo: np.ndarray, hi: np.ndarray, point: np.ndarray, others: list[int]) -> np.ndarray:
    return np.all((lo[:, others] <= point[others]) & (hi[:, others] >= point[others]), axis=1)


def _rects(lo: np.ndarray, hi: np.ndarray, i: int, j: int, xr: tuple, yr: tuple) -> np.ndarray:
    """Vertices (K, 4, 2) of the boxes' (i, j) faces clipped to the axes ranges."""
    x0, x1 = np.clip(lo[:, i], *xr), np.clip(hi[:, i], *xr)
    y0, y1 = np.clip(lo[:, j], *yr), np.clip(hi[:, j], *yr)
    return np.stack(
        [
            np.stack([x0, y0], 1),
            np.stack([x1, y0], 1),
            np.stack([x1, y1], 1),
            np.stack([x0, y1], 1),
        ],
        axis=1,
    )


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
    contour ``max_i psi_i / delta_i = 1``), its certified box when it has one, the ball centres,
    and what meets the slice: the certified pieces and uncovered boxes of the box coverage, or the
    certified cells of the dyadic partition (shaded; each lies inside one ball, so its slice does
    too; at most 20 000 of each; the pieces the coverage recorded, see ``max_pieces``). The text
    box states the certified fraction (lower bound) and the estimated fraction (Monte Carlo, 95 %
    interval, seed 0) separately.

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
        fig = Figure(figsize=(8.6, 5.6))
        ax = fig.add_subplot()
        fig.subplots_adjust(left=0.09, right=0.68, bottom=0.1, top=0.93)
    else:
        fig = ax.figure
    lo, hi = coverage.low, coverage.high
    span = np.maximum(hi - lo, 1e-3)
    xr = (lo[i] - 0.12 * span[i], hi[i] + 0.12 * span[i])
    yr = (lo[j] - 0.12 * span[j], hi[j] + 0.12 * span[j])

    others = [k for k in range(d) if k not in (i, j)]
    handles: list[Any] = []
    boxes = coverage.method == "boxes"
    if boxes:
        plo, phi, _, kind = coverage.certified_pieces()
        on = _on_slice(plo, phi, point, others)
        for k in (0, 1, 2):
            sel = on & (kind == k)
            if not sel.any():
                continue
            face, edge = _PIECE_COLOURS[k]
            lo_k, hi_k = plo[sel][:_MAX_DRAWN], phi[sel][:_MAX_DRAWN]
            ax.add_collection(
                PolyCollection(_rects(lo_k, hi_k, i, j, xr, yr), facecolors=face,
                               edgecolors=edge, linewidths=0.2)
            )  # fmt: skip
            handles.append(Patch(facecolor=face, edgecolor=edge, label=_PIECE_LABELS[k]))
        ulo, uhi = coverage.uncovered_boxes()
        on = _on_slice(ulo, uhi, point, others)
        given_up = coverage.uncovered_tags() < 0
        for sel, hatch, label in ((on & ~given_up, None, "uncovered box"),
                                  (on & given_up, "////", "uncovered box (given up)")):  # fmt: skip
            if not sel.any():
                continue
            ax.add_collection(
                PolyCollection(
                    _rects(ulo[sel][:_MAX_DRAWN], uhi[sel][:_MAX_DRAWN], i, j, xr, yr),
                    facecolors="none", edgecolors="#d06060", linewidths=0.5, hatch=hatch,
                )
            )  # fmt: skip
            handles.append(Patch(facecolor="none", edgecolor="#d06060", hatch=hatch, label=label))
    else:
        clo, chi = coverage.certified_cells()
        on = _on_slice(clo, chi, point, others)
        clo, chi = clo[on][:_MAX_DRAWN], chi[on][:_MAX_DRAWN]
        if clo.shape[0]:
            ax.add_collection(
                PolyCollection(_rects(clo, chi, i, j, xr, yr), facecolors="#9fd89f",
                               edgecolors="#5fa85f", linewidths=0.2)
            )  # fmt: skip
        handles.append(Patch(facecolor="#9fd89f", edgecolor="#5fa85f", label="certified cells"))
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
    for ball, hull in zip(coverage.balls, coverage.bounding_boxes, strict=True):
        # the grid part the ball's set can meet (its Init-slice hull, one grid step wider)
        sub: tuple[slice, slice] | None = None
        if hull is not None and all(hull[0][k] <= point[k] <= hull[1][k] for k in others):
            x0, x1 = np.searchsorted(gx, [hull[0][i], hull[1][i]])
            y0, y1 = np.searchsorted(gy, [hull[0][j], hull[1][j]])
            sub = (slice(max(y0 - 1, 0), y1 + 1), slice(max(x0 - 1, 0), x1 + 1))
            if min(y1 + 1, _GRID) - max(y0 - 1, 0) < 2 or min(x1 + 1, _GRID) - max(x0 - 1, 0) < 2:
                sub = None
        if ball.delta > 0 and sub is not None:
            psi = design.psi(xi[sub], ball.xi0)
            if psi.min() < ball.delta < psi.max():
                ax.contour(mx[sub], my[sub], psi, levels=[ball.delta], colors="C0", linewidths=1.2)
        if ball.deltas is not None:
            if link_i != link_j:
                form = QuadraticForms.of_ball(ball, design, m)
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
            elif sub is not None:
                links = design.psi_links(xi[sub], ball.xi0)
                ratio = (links / np.asarray(ball.deltas)).max(axis=-1)
                if ratio.min() < 1.0 < ratio.max():
                    ax.contour(mx[sub], my[sub], ratio, levels=[1.0], colors="C1", linewidths=1.2)
        bb = ball.box_bounds()
        if bb is not None and max(i, j) < bb[0].shape[0]:
            blo, bhi = bb
            inside = all(blo[k] <= point[k] <= bhi[k] for k in others if k < blo.shape[0])
            inside &= all(point[k] == 0.0 for k in others if k >= blo.shape[0])
            if inside:
                ax.add_patch(
                    Rectangle((blo[i], blo[j]), bhi[i] - blo[i], bhi[j] - blo[j], fill=False,
                              color="C2", lw=1.0, ls=":")
                )  # fmt: skip
        ax.plot(ball.xi0[i], ball.xi0[j], "k+", ms=6)  # Init coordinates lead xi

    if boxes:
        counts = f"{coverage.n_uncovered} uncovered boxes, {coverage.n_pieces} certified pieces"
    else:
        counts = f"{coverage.n_cells} cells"
    cert = coverage.certified_fraction()
    est = coverage.estimated_fraction(estimate_samples, rng=0)
    text = (
        f"certified (lower bound): {cert:.4f}\n"
        f"estimated (Monte Carlo): {est.fraction:.4f}, "
        f"{100 * est.confidence:g} % CI [{est.low:.4f}, {est.high:.4f}], n = {est.n_samples}\n"
        f"fractions of all of Init; {len(coverage.balls)} balls, {counts}"
    )
    ax.text(
        0.01, 0.01, text, transform=ax.transAxes, fontsize=7.5, va="bottom", ha="left",
        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"},
    )  # fmt: skip
    handles += [
        Line2D([], [], color="C0", label="ball: psi = delta"),
        Line2D([], [], color="C1", ls="--", label="per-link set"),
        Line2D([], [], color="C2", ls=":", label="certified box"),
        Line2D([], [], color="k", lw=1.5, label="Init box"),
        Line2D([], [], color="k", marker="+", ls="", label="ball centre (projected)"),
    ]
    ax.legend(
        handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
        fontsize=7.5,
    )  # fmt: skip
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
