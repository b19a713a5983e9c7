"""The teach window's geometry and the text of its status panel, as plain data (no pygame):
:func:`compute_layout` places the arm view, the sliders, the buttons, the status lines and the
help bar; :func:`status_lines` says what the panel shows for a
:class:`~ej_gym.teach.session.TeachSession`. :mod:`ej_gym.teach.app` draws them."""

from __future__ import annotations

import dataclasses

import numpy as np

from ej_gym.teach.session import TeachResult, TeachSession

__all__ = [
    "ARM_SIZE",
    "BUTTONS",
    "HELP_LINES",
    "PAD",
    "PANEL_WIDTH",
    "Layout",
    "compute_layout",
    "format_vector",
    "inside",
    "status_lines",
]

ARM_SIZE = 640
"""Side of the square arm view, px."""
PANEL_WIDTH = 380
"""Width of the slider and status panel, px."""
PAD = 10
"""Padding inside the panel, px."""
HELP_LINES = (
    "A add waypoint   U undo   C clear   Enter certify   S save   R random start   I Init centre",
    "P play   T auto-record   Up/Down joint   Left/Right nudge (Shift x10)   "
    "drag the red tip (IK)   Esc quit",
)
"""The help bar's lines of keys."""
BUTTONS: tuple[tuple[str, str], ...] = (
    ("add", "Add [A]"),
    ("undo", "Undo [U]"),
    ("clear", "Clear [C]"),
    ("certify", "Certify [Enter]"),
    ("save", "Save [S]"),
    ("start", "New start [R]"),
)
"""The panel's buttons: ``(action, label)``."""

# colours (RGB)
PANEL_BG = (244, 245, 248)
HELP_BG = (228, 230, 236)
TRACK = (196, 199, 210)
TRACK_FILL = (120, 150, 220)
KNOB = (40, 90, 200)
KNOB_ACTIVE = (230, 110, 20)
BUTTON = (226, 229, 236)
BUTTON_HOVER = (206, 216, 238)
BUTTON_DOWN = (170, 190, 235)
BORDER = (140, 142, 155)
TEXT = (25, 25, 30)
MUTED = (105, 108, 120)
GOOD = (20, 130, 50)
BAD = (200, 30, 30)
WAYPOINT = (110, 110, 120)
NOMINAL = (245, 130, 20)
BINDING = (200, 0, 160)
HANDLE = (220, 30, 30)
INIT_MARK = (60, 110, 230)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Pixel geometry of the window: rectangles as ``(x, y, width, height)``.

    Attributes:
        width, height: window size, px.
        arm: the arm view.
        panel: the right-hand panel.
        sliders: per joint the slider track (the knob's centre runs along its middle).
        rows: per joint the whole slider row (label, value and track: a press anywhere in it
            grabs the slider).
        buttons: action name -> button rectangle.
        status_top: y of the first status line.
        help: the help bar.
        row_height: height of one slider row.
    """

    width: int
    height: int
    arm: tuple[int, int, int, int]
    panel: tuple[int, int, int, int]
    sliders: tuple[tuple[int, int, int, int], ...]
    rows: tuple[tuple[int, int, int, int], ...]
    buttons: dict[str, tuple[int, int, int, int]]
    status_top: int
    help: tuple[int, int, int, int]
    row_height: int


def compute_layout(n_links: int, status_lines_count: int = 17, line_height: int = 15) -> Layout:
    """The window layout for ``n_links`` sliders (the window grows for many joints)."""
    row = int(np.clip(300 // max(1, n_links), 17, 30))
    top = 36
    sliders_h = n_links * row
    buttons_top = top + sliders_h + 8
    button_h = 26
    status_top = buttons_top + 2 * (button_h + 6) + 6
    help_h = 8 + line_height * len(HELP_LINES)
    body = max(ARM_SIZE, status_top + status_lines_count * line_height + PAD)
    width = ARM_SIZE + PANEL_WIDTH
    height = body + help_h
    px = ARM_SIZE
    label_w = 96
    track_x = px + PAD + label_w
    track_w = PANEL_WIDTH - 2 * PAD - label_w - 8
    sliders = tuple((track_x, top + i * row + row // 2 - 3, track_w, 6) for i in range(n_links))
    rows = tuple((px + PAD, top + i * row, PANEL_WIDTH - 2 * PAD, row) for i in range(n_links))
    bw = (PANEL_WIDTH - 2 * PAD - 2 * 6) // 3
    buttons = {}
    for k, (name, _) in enumerate(BUTTONS):
        r, c = divmod(k, 3)
        buttons[name] = (px + PAD + c * (bw + 6), buttons_top + r * (button_h + 6), bw, button_h)
    return Layout(
        width=width, height=height, arm=(0, (body - ARM_SIZE) // 2, ARM_SIZE, ARM_SIZE),
        panel=(px, 0, PANEL_WIDTH, body), sliders=sliders, rows=rows, buttons=buttons,
        status_top=status_top, help=(0, body, width, help_h), row_height=row,
    )  # fmt: skip


def inside(rect: tuple[int, int, int, int], pos: tuple[int, int]) -> bool:
    """Whether the pixel ``pos`` lies in the rectangle ``(x, y, width, height)``."""
    x, y, w, h = rect
    return x <= pos[0] < x + w and y <= pos[1] < y + h


def format_vector(values: np.ndarray, limit: int = 6) -> str:
    """``[a, b, ...]`` with 3 significant digits, at most ``limit`` entries shown."""
    vals = [f"{v:.3g}" for v in np.asarray(values).tolist()]
    if len(vals) > limit:
        vals = [*vals[:limit], "..."]
    return "[" + ", ".join(vals) + "]"


def status_lines(session: TeachSession) -> list[tuple[str, tuple[int, int, int]]]:
    """The status panel's lines and colours (plain data: no pygame)."""
    sc = session.scenario
    lines: list[tuple[str, tuple[int, int, int]]] = []
    w = len(session.waypoints)
    lines.append((f"start (x0): {session.start_label}", TEXT))
    dur = session.motion_duration()
    too_long = dur > sc.t_max
    lines.append(
        (
            f"waypoints: {w} after the start, motion {dur:.2f} s (t_max {sc.t_max:g} s)",
            BAD if too_long else TEXT,
        )
    )
    clear = session.pose_clearances()
    if np.any(clear <= 0):
        lines.append((f"pose: link {int(np.argmin(clear)) + 1} IN COLLISION", BAD))
    else:
        c = float(np.min(clear))
        text = "pose: no obstacles" if not np.isfinite(c) else f"pose: clearance {c:.3f} m"
        lines.append((text + (", in the Goal" if session.pose_in_goal() else ""), TEXT))
    lines.append(("", TEXT))
    res = session.last_result
    if res is None:
        lines.append(("certificate: none yet (Enter certifies the path)", MUTED))
    else:
        lines.extend(_result_lines(res, sc.n_links))
    lines.append(("", TEXT))
    taught = len(session.controller) - session.n_loaded
    lines.append(
        (f"controller: {len(session.controller)} balls ({session.n_loaded} loaded, "
         f"{taught} taught){' - unsaved' if session.unsaved else ''}", TEXT)
    )  # fmt: skip
    est = session.coverage_estimate
    lines.append(
        (f"Init coverage (estimated): {est.fraction:.4f} [{est.low:.4f}, {est.high:.4f}]", TEXT)
    )
    lines.append(
        (f"  95 % CI, {est.n_samples} MC samples; certified "
         f">= {session.coverage.certified_fraction():.4f}", MUTED)
    )  # fmt: skip
    lines.append(("", TEXT))
    lines.append((session.message, TEXT))
    return lines


def _result_lines(res: TeachResult, n: int) -> list[tuple[str, tuple[int, int, int]]]:
    cert = res.certificate
    if cert is None:
        return [("NOT CERTIFIED", BAD), (str(res.failure), BAD)]
    if not cert.valid:
        return [
            ("NOT CERTIFIED (delta = 0)", BAD),
            (str(res.failure), BAD),
            (f"motion {res.duration:.2f} s, certified in {1e3 * res.elapsed:.0f} ms", MUTED),
        ]
    if cert.binding == "unsafe":
        binding = (
            f"binding: link {cert.binding_link + 1} (obstacle) at t = {cert.binding_time:.2f} s"
        )
    else:
        binding = f"binding: the Goal at t = {cert.binding_time:.2f} s"
    out = [
        (f"CERTIFIED  delta = {cert.delta:.4f}", GOOD),
        (f"  goal term {cert.delta_goal:.4f}, obstacle term {cert.delta_unsafe:.4f}", MUTED),
        (binding, BINDING),
        (f"enters Goal {cert.goal_time:.2f} s, arrival {cert.arrival_time:.2f} s", TEXT),
    ]
    if cert.deltas is not None:
        out.append((f"per-link radii {format_vector(cert.deltas)}", TEXT))
    if res.added:
        note = f"ball {res.ball_index} added"
    elif res.ball_index is not None:
        note = f"already ball {res.ball_index}"
    else:
        note = f"not added: {res.failure}"
    out.append((f"{note}; certified in {1e3 * res.elapsed:.0f} ms", TEXT if res.added else BAD))
    return out
