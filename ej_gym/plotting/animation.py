"""Animations and path overviews of certified rollouts.

- :func:`rollout_frames`: rgb frames (:class:`~ej_gym.envs.rendering.ArmRenderer`, off-screen
pygame)
  of a certificate's nominal rollout up to its arrival in the Goal over the obstacles and the
  Goal, each with the end-effector's trail, the certified workspace tube at that time (the proven
  bound on how far any rollout from the ball can be from the nominal,
  :meth:`~ej_gym.certificates.rollout.Certificate.tube`) and the certificate's numbers
  (:func:`certificate_lines`: delta, the box half-widths, what binds).
- :func:`save_gif`: frames to an animated GIF with Pillow (installed with matplotlib).
- :func:`rollout_gif`: both.
- :func:`plot_nominal_paths`: the end-effector paths of many certified nominals over the scenario
  (matplotlib, a bare :class:`~matplotlib.figure.Figure`).

pygame, Pillow and matplotlib are imported inside the functions only.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.rollout import Certificate, nominal_trajectory
from ej_gym.task.scenario import Scenario

__all__ = ["certificate_lines", "plot_nominal_paths", "rollout_frames", "rollout_gif", "save_gif"]

DEFAULT_SIZE = 480
"""The side of :func:`rollout_frames`' frames, px."""


def certificate_lines(certificate: Certificate) -> list[str]:
    """Short text lines of a certificate's numbers: validity and ``delta`` (psi units), the
    per-link radii's range, the certified box's half-widths (min / median / max over its
    coordinates, in the Init units: rad and rad/s) and what binds (goal or an obstacle, at which
    time, which link)."""
    c = certificate
    if not c.valid:
        return ["certificate: not valid"]
    lines = [f"certified: delta = {c.delta:.4g}"]
    if c.deltas is not None and len(c.deltas):
        d = np.asarray(c.deltas, dtype=np.float64)
        lines.append(f"per-link radii {d.min():.3g} .. {d.max():.3g}")
    if c.box is not None and np.size(c.box):
        b = np.asarray(c.box, dtype=np.float64)
        lines.append(
            f"box half-widths ({b.size} coords): min {b.min():.3g}, median "
            f"{float(np.median(b)):.3g}, max {b.max():.3g}"
        )
    if c.binding is not None:
        where = f", link {c.binding_link + 1}" if c.binding == "unsafe" else ""
        at = f" at {c.binding_time:.2f} s" if c.binding_time is not None else ""
        lines.append(f"binding: {c.binding}{at}{where}")
    if c.arrival_time is not None:
        lines.append(f"arrival {c.arrival_time:.2f} s")
    return lines


def _end_time(certificate: Certificate, caller: str) -> float:
    """The arrival time of a valid certificate, else the signal's end, s."""
    if not certificate.valid:
        return float(certificate.times[-1])
    if certificate.arrival_time is None:
        raise ValueError(f"{caller}: arrival_time is None (a box-only certificate)")
    return certificate.arrival_time


def rollout_frames(
    scenario: Scenario,
    certificate: Certificate,
    *,
    n_frames: int = 60,
    size: int = DEFAULT_SIZE,
    tube: bool = True,
    info: bool = True,
) -> list[np.ndarray]:
    """``n_frames`` rgb frames ``(size, size, 3)`` uint8 of the nominal from ``t = 0`` to the
    arrival time (the signal's end when the certificate is invalid), evenly spaced in time. With
    ``info`` each frame is labelled with its time and :func:`certificate_lines`.

    Raises:
        ValueError: ``n_frames < 2`` or ``size < 16``.
    """
    from ej_gym.envs.rendering import ArmRenderer

    if int(n_frames) < 2:
        raise ValueError(f"rollout_frames: n_frames must be >= 2, got {n_frames}")
    n = scenario.n_links
    end = _end_time(certificate, "rollout_frames")
    upto = np.flatnonzero(certificate.times <= end + 1e-12)
    picks = upto[np.round(np.linspace(0, upto.size - 1, int(n_frames))).astype(int)]
    q = certificate.nominal_xi[:, :n]
    ee = scenario.end_effector(q[upto])
    band = certificate.tube(scenario) if (tube and certificate.valid) else None
    renderer = ArmRenderer(scenario, width=int(size), height=int(size))
    frames = []
    numbers = certificate_lines(certificate) if info else []
    try:
        for m in picks:
            pose = None if band is None else (band[0][m], band[1][m])
            text = None
            if info:
                text = [f"t = {certificate.times[m]:.2f} s", *numbers]
                if pose is not None:  # the orange band's width: the proven deviation bound
                    text.append(f"certified tube (orange): tip within {pose[1][-1]:.3g} m")
            frame = renderer.render(q[m], trail=ee[: m + 1], tube=pose, info_text=text)
            assert frame is not None  # an "rgb_array" renderer returns the frame
            frames.append(frame)
    finally:
        renderer.close()
    return frames


def save_gif(
    frames: Sequence[np.ndarray], path: str | os.PathLike[str], *, duration_ms: float = 100
) -> Path:
    """Write rgb frames (H, W, 3) uint8 as a looping GIF (a 64-colour palette per frame, by
    Pillow's fast octree quantizer, no dithering); returns the path."""
    from PIL import Image

    if len(frames) == 0:
        raise ValueError("save_gif: no frames")
    images = [
        Image.fromarray(np.ascontiguousarray(f, dtype=np.uint8)).quantize(
            64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
        )
        for f in frames
    ]
    out = Path(path)
    images[0].save(
        out,
        save_all=True,
        append_images=images[1:],
        duration=max(20, round(duration_ms)),
        loop=0,
        optimize=True,
    )
    return out


def rollout_gif(
    scenario: Scenario,
    certificate: Certificate,
    path: str | os.PathLike[str],
    *,
    n_frames: int = 60,
    size: int = DEFAULT_SIZE,
) -> Path:
    """An animated GIF of :func:`rollout_frames`, played at real time (at most 5x slower or
    faster than 10 frames per second)."""
    frames = rollout_frames(scenario, certificate, n_frames=n_frames, size=size)
    end = _end_time(certificate, "rollout_gif")
    per_frame = 1000.0 * end / max(1, len(frames) - 1)
    return save_gif(frames, path, duration_ms=float(np.clip(per_frame, 20.0, 500.0)))


def plot_nominal_paths(
    scenario: Scenario,
    balls: Sequence[CertifiedBall],
    *,
    arrival_times: Sequence[float | None] | None = None,
    max_paths: int = 300,
    ax: Any = None,
    title: str | None = None,
) -> Any:
    """The end-effector paths of the balls' nominal rollouts over the obstacles and the Goal,
    each up to its arrival time when given (else the whole signal), with the start and end
    points and the arm at the Init centre. At most ``max_paths`` (evenly chosen) are drawn.

    Returns:
        The matplotlib Figure.
    """
    from matplotlib.figure import Figure

    from ej_gym.plotting.rollout_figures import draw_arm_pose, draw_world

    if ax is None:
        fig = Figure(figsize=(6, 6))
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    draw_world(ax, scenario)
    n = scenario.n_links
    draw_arm_pose(ax, scenario.joint_positions(scenario.init.center), "0.6", alpha=0.6)
    idx = np.arange(len(balls))
    if idx.size > max_paths:
        idx = idx[np.round(np.linspace(0, idx.size - 1, max_paths)).astype(int)]
    design = scenario.design
    for j in idx:
        ball = balls[int(j)]
        xi, times = nominal_trajectory(design, ball.xi0, ball.v, ball.dt, 2)
        end = None if arrival_times is None else arrival_times[int(j)]
        if end is not None:
            xi = xi[times <= end + 1e-12]
        ee = scenario.end_effector(xi[:, :n])
        ax.plot(ee[:, 0], ee[:, 1], lw=0.7, alpha=0.6, color=f"C{int(j) % 10}", zorder=2)
        ax.plot(*ee[0], "o", ms=2, color="k", zorder=3)
        ax.plot(*ee[-1], "x", ms=3, color="#2ca02c", zorder=3)
    shown = f"{idx.size} of {len(balls)}" if idx.size < len(balls) else f"{len(balls)}"
    noun = "nominal" if len(balls) == 1 else "nominals"
    ax.set_title(title or f"{scenario.name}: end-effector paths of {shown} certified {noun}")
    _nominal_legend(ax, scenario)
    return fig


def _nominal_legend(ax: Any, scenario: Scenario) -> None:
    """The legend of :func:`plot_nominal_paths`: the paths, their starts and ends, the arm at
    the Init centre, the obstacles and the Goal (proxy artists in the figure's colours)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Any] = [
        Line2D([], [], color="C0", lw=0.9, label="end-effector path (one per nominal)"),
        Line2D([], [], ls="", marker="o", ms=3, color="k", label="start"),
        Line2D([], [], ls="", marker="x", ms=4, color="#2ca02c", label="end (arrival)"),
        Line2D(
            [],
            [],
            color="0.6",
            lw=2.5,
            alpha=0.6,
            marker="s",
            ms=3,
            label="the arm at the Init centre",
        ),
    ]
    if scenario.obstacles:
        handles.append(Patch(color="0.35", label="obstacles"))
    handles.append(Patch(color="#9be39b", alpha=0.8, label="Goal"))
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.85)
