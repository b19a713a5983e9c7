"""Figures of certified rollouts in the style of the paper's Figs. 4-6 (matplotlib imported lazily).

- :func:`plot_nominal`: the nominal arm over time with the obstacles and the Goal, and the path of
  every link tip (Fig. 4).
- :func:`plot_deviation`: the nominal arm (black) at one time beside the arm displaced to the edge
  of what the certificate allows (blue), with the certified workspace tube around each link
  (Figs. 5-6): at the time the obstacle term binds and at the arrival in the Goal.
- :func:`certificate_figure`: the three panels side by side.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ej_gym.certificates.rollout import Certificate, lever_matrix
from ej_gym.task.geometry import DiskRegion, PolygonRegion, WorkspaceGoal
from ej_gym.task.scenario import JointBoxGoal, Scenario

__all__ = [
    "certificate_figure",
    "deviation_at",
    "draw_arm_pose",
    "draw_world",
    "plot_deviation",
    "plot_nominal",
]


def draw_world(ax: Any, scenario: Scenario) -> None:
    """Draw a scenario's obstacles and Goal on matplotlib axes ``ax`` and frame the reach
    (equal aspect, metres)."""
    from matplotlib.patches import Circle as MplCircle
    from matplotlib.patches import Polygon as MplPolygon

    for ob in scenario.obstacles:
        _draw_obstacle(ax, *ob.core())
    goal = scenario.goal
    region = goal.region() if isinstance(goal, WorkspaceGoal) else None
    if isinstance(region, DiskRegion):
        ax.add_patch(MplCircle(region.center, region.radius, color="#9be39b", alpha=0.8, zorder=0))  # type: ignore[arg-type]
    elif isinstance(region, PolygonRegion):
        ax.add_patch(MplPolygon(region.vertices, closed=True, color="#9be39b", alpha=0.8, zorder=0))
    elif isinstance(goal, JointBoxGoal):
        joints = scenario.joint_positions(goal.center)
        ax.plot(joints[:, 0], joints[:, 1], color="#2ca02c", lw=4, alpha=0.4, zorder=0)
    reach = scenario.reach
    ax.set_xlim(-1.1 * reach, 1.1 * reach)
    ax.set_ylim(-1.1 * reach, 1.1 * reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_obstacle(ax: Any, verts: np.ndarray, radius: float) -> None:
    """Draw a convex core grown by ``radius`` (m), the form of every obstacle: a disc (1 vertex),
    a capsule (2: the segment and its outline) or a polygon (3 or more), rounded by a capsule
    along each edge when ``radius > 0``."""
    from matplotlib.patches import Circle as MplCircle
    from matplotlib.patches import Polygon as MplPolygon

    if len(verts) == 1:
        ax.add_patch(MplCircle(verts[0], radius, color="0.35", zorder=1))
        return
    if len(verts) == 2:
        ax.plot(*verts.T, color="0.35", lw=1, zorder=1)
    else:
        ax.add_patch(MplPolygon(verts, closed=True, color="0.35", zorder=1))
        if radius <= 0.0:
            return
    for i in range(1 if len(verts) == 2 else len(verts)):
        a, b = verts[i], verts[(i + 1) % len(verts)]
        d = b - a
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d) * radius
        quad = np.array([a + nrm, b + nrm, b - nrm, a - nrm])
        ax.add_patch(MplPolygon(quad, closed=True, color="0.35", zorder=1))
        for end in (a, b):
            ax.add_patch(MplCircle(end, radius, color="0.35", zorder=1))


def draw_arm_pose(
    ax: Any, joints: np.ndarray, color: str, alpha: float = 1.0, lw: float = 2.5
) -> None:
    """Draw one arm pose on matplotlib axes ``ax``: the links through ``joints`` ((N + 1, 2)
    positions, m, from the base), the joints (squares) and the end-effector (a dot)."""
    ax.plot(joints[:, 0], joints[:, 1], "-", color=color, lw=lw, alpha=alpha, zorder=3)
    ax.plot(joints[:-1, 0], joints[:-1, 1], "s", color=color, ms=4, alpha=alpha, zorder=4)
    ax.plot(joints[-1, 0], joints[-1, 1], "o", color=color, ms=4, alpha=alpha, zorder=4)


def plot_nominal(scenario: Scenario, cert: Certificate, ax: Any = None, frames: int = 10) -> Any:
    """The nominal arm at ``frames`` times up to the arrival (or the end), and the link tips' paths.

    Returns the matplotlib Axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    draw_world(ax, scenario)
    n = scenario.n_links
    end = cert.arrival_time if cert.arrival_time is not None else cert.times[-1]
    upto = cert.times <= end + 1e-12
    q = cert.nominal_xi[upto, :n]
    joints = scenario.joint_positions(q)  # (M, N+1, 2)
    for k in range(1, n + 1):
        ax.plot(joints[:, k, 0], joints[:, k, 1], lw=0.8, color=f"C{k % 10}", alpha=0.8, zorder=2)
    for i, idx in enumerate(np.linspace(0, q.shape[0] - 1, frames).astype(int)):
        draw_arm_pose(ax, joints[idx], "k", alpha=0.2 + 0.8 * i / max(frames - 1, 1), lw=1.5)
    status = f"delta = {cert.delta:.4f}" if cert.valid else "invalid"
    ax.set_title(f"nominal trajectory ({status})")
    return ax


def deviation_at(
    scenario: Scenario, cert: Certificate, t: float, link: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal joints, a maximally displaced arm and the tube radii at time ``t``.

    The displaced arm moves each joint by ``Delta q_j = g_j exp(-alpha t) delta A_kj / Lambda_k``
    (the Cauchy-Schwarz maximiser of the bound (I4) for link ``k = link``), signed to push link
    ``k`` toward its nearest obstacle (or, for ``link = -1``, the end-effector out of the Goal).
    The tube radius of link ``k`` is ``Lambda_k exp(-alpha t) delta`` (I3-I4).

    Returns:
        ``(nominal joints (N+1, 2), displaced joints (N+1, 2), tube radii (N,))``.
    """
    n = scenario.n_links
    design = cert.design
    i = int(np.argmin(np.abs(cert.times - t)))
    q = cert.nominal_xi[i, :n]
    g = np.asarray(design.joint_deviation_gain)
    A = lever_matrix(scenario.arm.link_lengths) * g[None, :]
    lam = np.sqrt(np.sum(A**2, axis=1))
    scale = np.exp(-design.alpha * cert.times[i]) * cert.delta
    k = n - 1 if link < 0 else link
    direction = A[k] / lam[k]
    # choose the sign pattern that most reduces the binding margin, by trying both signs per joint
    best, best_val = None, np.inf
    rng = np.random.default_rng(0)
    signs = np.vstack([np.ones(n), -np.ones(n), rng.choice([-1.0, 1.0], size=(62, n))])
    for s in signs:
        qd = q + s * g * direction * scale
        val = (
            float(scenario.goal_margin(qd)) if link < 0 else float(scenario.link_clearances(qd)[k])
        )
        if val < best_val:
            best, best_val = qd, val
    return scenario.joint_positions(q), scenario.joint_positions(best), lam * scale


def plot_deviation(
    scenario: Scenario, cert: Certificate, t: float, link: int, ax: Any = None, title: str = ""
) -> Any:
    """Nominal (black) and maximally displaced (blue) arm at time ``t``, with the tube."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as MplCircle

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    draw_world(ax, scenario)
    nominal, displaced, radii = deviation_at(scenario, cert, t, link)
    for k in range(scenario.n_links):
        for s in np.linspace(0.0, 1.0, 6):
            p = nominal[k] + s * (nominal[k + 1] - nominal[k])
            ax.add_patch(MplCircle(p, radii[k], color="#1f77b4", alpha=0.05, lw=0, zorder=2))
    draw_arm_pose(ax, nominal, "k")
    draw_arm_pose(ax, displaced, "#1f77b4")
    ax.set_title(title or f"t = {t:.2f} s")
    return ax


def certificate_figure(scenario: Scenario, cert: Certificate) -> Any:
    """Three panels: the nominal (Fig. 4), the deviation where the obstacles bind (Fig. 5) and at
    the arrival in the Goal (Fig. 6). Returns the Figure."""
    import matplotlib.pyplot as plt

    if cert.valid and (cert.binding_time is None or cert.arrival_time is None):
        raise ValueError(
            "certificate_figure: binding_time and arrival_time are None (a box-only "
            "certificate has no ball to draw)"
        )
    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    plot_nominal(scenario, cert, axes[0])
    if cert.valid:
        assert cert.binding_time is not None and cert.arrival_time is not None  # checked above
        if cert.binding == "unsafe":
            t_u, link = cert.binding_time, cert.binding_link
        else:  # the obstacle term does not bind: show its tightest point before arrival
            t_u, link = cert.binding_time, int(np.argmin(cert.clearance.min(axis=0)))
        plot_deviation(
            scenario, cert, t_u, link, axes[1],
            f"obstacle term: link {link + 1} at t = {t_u:.2f} s",
        )  # fmt: skip
        plot_deviation(
            scenario, cert, cert.arrival_time, -1, axes[2],
            f"goal term: arrival at t = {cert.arrival_time:.2f} s",
        )  # fmt: skip
    else:
        for ax in axes[1:]:
            ax.set_axis_off()
            ax.text(0.5, 0.5, "no certificate", ha="center", va="center")
    fig.tight_layout()
    return fig
