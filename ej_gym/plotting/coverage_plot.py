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

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ej_gym.coverage.base import Coverage

if TYPE_CHECKING:
    from ej_gym.coverage.boxes import BoxCoverage
    from ej_gym.coverage.dyadic import DyadicCoverage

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


def _rects(
    lo: np.ndarray, hi: np.ndarray, i: int, j: int, xr: tuple, yr: tuple
) -> Sequence[np.ndarray]:
    """Vertices (K, 4, 2) of the boxes' (i, j) faces clipped to the axes ranges."""
    x0, x1 = np.clip(lo[:, i], *xr), np.clip(hi[:, i], *xr)
    y0, y1 = np.clip(lo[:, j], *yr), np.clip(hi[:, j], *yr)
    # one array, typed as the sequence of (4, 2) polygons matplotlib's PolyCollection stub names
    return cast(
        "Sequence[np.ndarray]",
        np.stack(
            [
                np.stack([x0, y0], 1),
                np.stack([x1, y0], 1),
                np.stack([x1, y1], 1),
                np.stack([x0, y1], 1),
            ],
            axis=1,
        ),
    )


def _label(coverage: Coverage, dim: int) -> str:
    n = coverage.scenario.n_links
    if dim < n:
        return f"q[{dim}] (rad)"
    return f"dq[{dim - n}] (rad/s)"


def plot_coverage(
    coverage: Coverage,
    *,
    dims: tuple[int, int] = (0, 1),
    fixed: Any = None,
    ax: Any = None,
    title: str | None = None,
    estimate_samples: int = 4000,
    estimate: Mapping[str, Any] | None = None,
    history: Sequence[Any] | None = None,
    target: float | None = None,
) -> Any:
    """A 2D slice of Init through ``fixed`` in the Init coordinates ``dims`` (all of Init when it
    is 2-D), and optionally the coverage against time.

    Drawn: the Init box outline; what meets the slice: the certified pieces and uncovered boxes of
    the box coverage, or the certified cells of the dyadic partition (shaded; each lies inside one
    ball, so its slice does too; at most 20 000 of each; the pieces the coverage recorded, see
    ``max_pieces``); the union of the balls' certified sets on the slice (each ball's single
    ball, per-link set and box, :meth:`~ej_gym.certificates.ball.CertifiedBall.margin_xi`
    evaluated on the plane by :func:`~ej_gym.plotting.plane_margin.margin_on_plane`, on a grid: one
    outline however many balls there are) and the ball centres. The text box, outside the axes
    under the legend, states the certified fraction (lower bound) and the estimated fraction
    (Monte Carlo, 95 % interval) separately. The work is linear in the number of balls (each
    ball's margin on the grid part its set can meet; one contour).

    Args:
        coverage: the :class:`~ej_gym.coverage.base.Coverage`.
        dims: two distinct Init coordinates (``0 .. N-1`` joints; ``N .. 2N-1`` velocities).
        fixed: (D,) the slice's point for the other coordinates (default the Init centre).
        ax: a matplotlib Axes to draw the slice in (default a new Figure).
        title: the slice's title (default the scenario name and the slice).
        estimate_samples: Monte Carlo samples for the estimated fraction (seed 0), when no
            ``estimate`` is given.
        estimate: an estimate to show instead of sampling anew: ``{"fraction", "low", "high",
            "n_samples"}`` and optionally ``"confidence"`` (the report's
            :attr:`~ej_gym.synthesis.SynthesisReport.estimated`, so the figure and ``summary.md``
            agree).
        history: records with ``elapsed`` (s), ``certified_fraction`` and optionally
            ``estimated_fraction`` and ``estimated_ci`` (``(low, high)`` or None), such as
            :attr:`~ej_gym.synthesis.SynthesisReport.records`: adds a panel of the certified and
            estimated fraction against time (only in a new Figure, ``ax=None``).
        target: the target certified fraction, drawn in the time panel.

    Returns:
        The matplotlib Figure.
    """
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    from ej_gym.plotting.plane_margin import margin_on_plane

    d = coverage.dims
    i, j = (int(k) for k in dims)
    if i == j or not (0 <= i < d and 0 <= j < d):
        raise ValueError(
            f"plot_coverage: dims must be two distinct indices in [0, {d}), got {dims}"
        )
    point = coverage.center if fixed is None else np.asarray(fixed, dtype=np.float64)
    if point.shape != (d,) or not np.all(np.isfinite(point)):
        raise ValueError(f"plot_coverage: fixed must be a finite ({d},) Init point")
    if estimate is not None:
        missing = [k for k in ("fraction", "low", "high", "n_samples") if k not in estimate]
        if missing:
            raise ValueError(f"plot_coverage: estimate lacks {', '.join(missing)}")
    time_ax = None
    if ax is None:
        if history is not None:
            fig = Figure(figsize=(8.6, 8.4))
            grid = fig.add_gridspec(2, 1, height_ratios=(2.2, 1.0), hspace=0.32)
            ax = fig.add_subplot(grid[0])
            time_ax = fig.add_subplot(grid[1])
            fig.subplots_adjust(left=0.09, right=0.68, bottom=0.07, top=0.95)
        else:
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
    box_cov = cast("BoxCoverage", coverage)  # method "boxes" is BoxCoverage's
    if boxes:
        plo, phi, _, kind = box_cov.certified_pieces()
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
        ulo, uhi = box_cov.uncovered_boxes()
        on = _on_slice(ulo, uhi, point, others)
        given_up = box_cov.uncovered_tags() < 0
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
        clo, chi = cast("DyadicCoverage", coverage).certified_cells()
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

    # the union of the balls' certified sets: the largest margin over the balls, one contour
    gx = np.linspace(*xr, _GRID)
    gy = np.linspace(*yr, _GRID)
    mx, my = np.meshgrid(gx, gy)
    base = coverage.to_xi(point)  # Init coordinate k is linear coordinate k
    design = coverage.design
    margin = np.full(mx.shape, -np.inf)
    for ball, hull in zip(coverage.balls, coverage.bounding_boxes, strict=True):
        # the grid part the ball's set can meet (its Init-slice hull, one grid step wider)
        if hull is None or not all(hull[0][k] <= point[k] <= hull[1][k] for k in others):
            continue
        x0, x1 = np.searchsorted(gx, [hull[0][i], hull[1][i]])
        y0, y1 = np.searchsorted(gy, [hull[0][j], hull[1][j]])
        sub = (slice(max(y0 - 1, 0), y1 + 1), slice(max(x0 - 1, 0), x1 + 1))
        if min(y1 + 1, _GRID) - max(y0 - 1, 0) < 1 or min(x1 + 1, _GRID) - max(x0 - 1, 0) < 1:
            continue
        m = margin_on_plane(ball, design, base, i, j, gx[sub[1]], gy[sub[0]])
        np.maximum(margin[sub], m, out=margin[sub])
    if len(coverage.balls) and np.nanmax(margin) > 0.0 > np.nanmin(margin):
        shown = np.clip(np.nan_to_num(margin, nan=-1.0, neginf=-1.0), -1.0, 1.0)
        ax.contourf(mx, my, shown, levels=[0.0, 1.0], colors=["C0"], alpha=0.12, zorder=1)
        ax.contour(mx, my, shown, levels=[0.0], colors="C0", linewidths=1.0, zorder=4)
    if len(coverage.balls):
        centres = np.array([ball.xi0[[i, j]] for ball in coverage.balls])  # Init coords lead xi
        size = 6.0 if centres.shape[0] <= 100 else (3.0 if centres.shape[0] <= 500 else 1.5)
        ax.plot(centres[:, 0], centres[:, 1], "k+", ms=size, mew=0.6, zorder=5)

    if boxes:
        counts = f"{box_cov.n_uncovered} uncovered boxes,\n{box_cov.n_pieces} certified pieces"
    else:
        counts = f"{cast('DyadicCoverage', coverage).n_cells} cells"
    cert = coverage.certified_fraction()
    if estimate is None:
        est = coverage.estimated_fraction(estimate_samples, rng=0)
        e_frac, e_low, e_high, e_n, conf = (est.fraction, est.low, est.high, est.n_samples,
                                            est.confidence)  # fmt: skip
    else:
        e_frac, e_low, e_high = (float(estimate[k]) for k in ("fraction", "low", "high"))
        e_n, conf = int(estimate["n_samples"]), float(estimate.get("confidence", 0.95))
    text = (
        f"certified (lower bound): {cert:.4f}\n"
        f"estimated (Monte Carlo): {e_frac:.4f}\n"
        f"  {100 * conf:g} % CI [{e_low:.4f}, {e_high:.4f}], n = {e_n}\n"
        f"fractions of all of Init;\n{len(coverage.balls)} balls, {counts}"
    )
    ax.text(
        1.02, 0.0, text, transform=ax.transAxes, fontsize=7.5, va="bottom", ha="left",
        bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"},
    )  # fmt: skip
    handles += [
        Patch(facecolor=(0.12, 0.47, 0.71, 0.12), edgecolor="C0", label="union of certified sets"),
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
        if d == 2:
            title = f"{coverage.scenario.name}: Init"
        else:
            fixed_note = "centre" if fixed is None else "given point"
            title = f"{coverage.scenario.name}: Init slice through the {fixed_note}"
    ax.set_title(title, fontsize=10)
    if time_ax is not None:
        _plot_history(time_ax, history or (), target)
    return fig


def _plot_history(ax: Any, records: Sequence[Any], target: float | None) -> None:
    """The certified and estimated fraction of Init against the elapsed time."""
    t = np.array([float(r.elapsed) for r in records])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fraction of Init")
    ax.set_title("coverage against time", fontsize=10)
    if t.size == 0:
        ax.text(0.5, 0.5, "no data yet", transform=ax.transAxes, ha="center", va="center",
                color="0.4")  # fmt: skip
        return
    order = np.argsort(t, kind="stable")
    t = t[order]
    cert = np.array([float(records[k].certified_fraction) for k in order])
    ax.step(np.r_[0.0, t], np.r_[0.0, cert], where="post", color="C0",
            label="certified (lower bound)")  # fmt: skip
    est = [(t[m], records[k].estimated_fraction, getattr(records[k], "estimated_ci", None))
           for m, k in enumerate(order) if getattr(records[k], "estimated_fraction", None)
           is not None]  # fmt: skip
    if est:
        te = np.array([e[0] for e in est])
        fe = np.array([float(e[1]) for e in est])
        ax.plot(te, fe, ".-", color="C1", ms=3, lw=0.8, label="estimated (Monte Carlo)")
        ci = [(e[0], e[2]) for e in est if e[2] is not None]
        if ci:
            ax.fill_between([c[0] for c in ci], [float(c[1][0]) for c in ci],
                            [float(c[1][1]) for c in ci], color="C1", alpha=0.2, lw=0,
                            label="estimate's 95 % CI")  # fmt: skip
    if target is not None:
        ax.axhline(float(target), color="0.4", ls="--", lw=0.8, label=f"target {target:g}")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlim(0.0, max(float(t[-1]), 1e-9) * 1.02)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7.5)
