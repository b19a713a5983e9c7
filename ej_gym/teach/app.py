"""The ``ej-gym teach`` window: a thin pygame view and event loop over a :class:`TeachSession`.

Its layout, input handling, headless use and drawing: ``docs/teach.md#how-the-window-is-built``.
The layout, the colours and the status text are :mod:`ej_gym.teach.panel` (plain data, no pygame);
the ``ej-gym teach`` command around the window is :mod:`ej_gym.teach.command`.
"""

from __future__ import annotations

import collections
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.envs.rendering import BACKGROUND as ARM_BACKGROUND
from ej_gym.envs.rendering import ArmRenderer, import_pygame
from ej_gym.teach.panel import (
    ARM_SIZE,
    BAD,
    BINDING,
    BORDER,
    BUTTON,
    BUTTON_DOWN,
    BUTTON_HOVER,
    BUTTONS,
    GOOD,
    HANDLE,
    HELP_BG,
    HELP_LINES,
    INIT_MARK,
    KNOB,
    KNOB_ACTIVE,
    MUTED,
    NOMINAL,
    PAD,
    PANEL_BG,
    PANEL_WIDTH,
    TEXT,
    TRACK,
    TRACK_FILL,
    WAYPOINT,
    Layout,
    compute_layout,
    inside,
    status_lines,
)
from ej_gym.teach.session import JOINT_LIMIT, TeachResult, TeachSession

_LOG = logging.getLogger(__name__)

__all__ = [
    "ARM_SIZE",
    "BUTTONS",
    "PANEL_WIDTH",
    "Layout",
    "TeachApp",
    "compute_layout",
    "status_lines",
]


class TeachApp:
    """The teach window over a :class:`TeachSession` (``docs/teach.md#how-the-window-is-built``).

    Args:
        session: the model the window shows and changes.
        out_dir: where "save" writes (``controller.npz``, ``waypoints.json``); None: save is
            refused with a message.
        fps: frame rate cap of :meth:`run` (> 0).

    Attributes:
        session, out_dir, fps, layout.
        selected: the joint the arrow keys move (0-based).
        playing: whether the nominal replay is animated.
        anim_time: the replay's time, s.
        running: False once quit was asked for.
        draw_times: the last 120 frame drawing times, s.
    """

    def __init__(
        self, session: TeachSession, *, out_dir: str | Path | None = None, fps: float = 60.0
    ) -> None:
        if not (isinstance(fps, int | float) and not isinstance(fps, bool) and fps > 0):
            raise ValueError(f"TeachApp: fps must be a number > 0, got {fps!r}")
        self.session = session
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.fps = float(fps)
        sc = session.scenario
        self.layout = compute_layout(sc.n_links)
        self.renderer = ArmRenderer(sc, width=ARM_SIZE, height=ARM_SIZE)
        self.selected = 0
        self.playing = False
        self.anim_time = 0.0
        self.running = True
        self.draw_times: collections.deque[float] = collections.deque(maxlen=120)
        self._pg: Any = None
        self._window: Any = None
        self._surface: Any = None
        self._fonts: dict[int, Any] = {}
        self._background: Any = None
        self._static: Any = None
        self._static_key: tuple | None = None
        self._panel: Any = None
        self._panel_key: tuple | None = None
        self._help: Any = None
        self._drag_slider: int | None = None
        self._drag_fine: tuple[int, float] | None = None
        self._drag_ee = False
        self._drag_moved = False
        self._pressed_button: str | None = None
        self._hover: tuple[int, int] = (-1, -1)

    # -- set-up ---------------------------------------------------------------------------------
    def open(self) -> None:
        """Initialise pygame and open the window (with ``SDL_VIDEODRIVER=dummy``: off screen)."""
        if self._window is not None:
            return
        pg = self._pg = import_pygame()
        pg.display.init()
        pg.font.init()
        pg.display.set_caption(f"ej-gym teach: {self.session.scenario.name}")
        self._window = pg.display.set_mode((self.layout.width, self.layout.height))
        self._surface = self._window
        self._background = self.renderer.build_background(pg)

    def close(self) -> None:
        """Close the window; safe to call repeatedly."""
        if self._window is not None and self._pg is not None:
            self._pg.display.quit()
        self._window = self._surface = None
        self._static = self._panel = self._help = self._background = None
        self._static_key = self._panel_key = None
        self._fonts.clear()
        self.renderer.close()

    def _font(self, size: int) -> Any:
        if size not in self._fonts:
            self._fonts[size] = self._pg.font.Font(None, size)
        return self._fonts[size]

    # -- coordinates ----------------------------------------------------------------------------
    def _arm_offset(self) -> tuple[int, int]:
        return self.layout.arm[0], self.layout.arm[1]

    def world_to_window(self, point: Any) -> tuple[int, int]:
        """Window pixel ``(x, y)`` of a world point (m)."""
        px = self.renderer.world_to_pixel(np.asarray(point, dtype=np.float64))
        ox, oy = self._arm_offset()
        return round(float(px[0]) + ox), round(float(px[1]) + oy)

    def window_to_world(self, pos: tuple[int, int]) -> np.ndarray:
        """World point (2,) m of a window pixel."""
        ox, oy = self._arm_offset()
        r = self.renderer
        return np.array(
            [(pos[0] - ox - r.origin[0]) / r.scale, (r.origin[1] - (pos[1] - oy)) / r.scale]
        )

    def slider_x(self, index: int, value: float) -> int:
        """Window x of joint ``index``'s slider at ``value`` (rad)."""
        x, _, w, _ = self.layout.sliders[index]
        frac = (float(np.clip(value, -JOINT_LIMIT, JOINT_LIMIT)) + JOINT_LIMIT) / (2 * JOINT_LIMIT)
        return x + round(frac * (w - 1))

    def slider_pos(self, index: int, value: float) -> tuple[int, int]:
        """Window pixel of joint ``index``'s slider knob at ``value`` (rad)."""
        _, y, _, h = self.layout.sliders[index]
        return self.slider_x(index, value), y + h // 2

    def slider_value(self, index: int, x: int) -> float:
        """The joint angle (rad) slider ``index`` gives at window x."""
        tx, _, w, _ = self.layout.sliders[index]
        frac = float(np.clip((x - tx) / (w - 1), 0.0, 1.0))
        return -JOINT_LIMIT + frac * 2 * JOINT_LIMIT

    def button_center(self, name: str) -> tuple[int, int]:
        """Window pixel of the centre of button ``name`` (see :data:`BUTTONS`)."""
        x, y, w, h = self.layout.buttons[name]
        return x + w // 2, y + h // 2

    def end_effector_pos(self) -> tuple[int, int]:
        """Window pixel of the current pose's end-effector."""
        return self.world_to_window(self.session.end_effector())

    # -- actions --------------------------------------------------------------------------------
    def action(self, name: str) -> None:
        """Run a named action (a button's or key's): ``add``, ``undo``, ``clear``, ``certify``,
        ``save``, ``start`` (random), ``centre``, ``play``, ``auto``, ``quit``."""
        s = self.session
        try:
            if name == "add":
                s.add_waypoint()
            elif name == "undo":
                s.undo()
            elif name == "clear":
                s.clear()
            elif name == "certify":
                res = s.certify()
                self.playing = res.certificate is not None
                self.anim_time = 0.0
            elif name == "save":
                if self.out_dir is None:
                    s.message = "save: no output folder (--out)"
                    s.version += 1
                else:
                    s.save(self.out_dir)
            elif name == "start":
                s.resample_start()
            elif name == "centre":
                s.reset_start()
            elif name == "play":
                self.playing = not self.playing and s.last_result is not None
                s.version += 1
            elif name == "auto":
                s.auto_record = not s.auto_record
                s.message = f"auto-record {'on' if s.auto_record else 'off'}"
                s.version += 1
            elif name == "quit":
                self.running = False
            else:
                raise ValueError(f"TeachApp.action: unknown action {name!r}")
        except (OSError, ValueError) as exc:
            if name not in {b for b, _ in BUTTONS} | {"centre", "play", "auto", "quit"}:
                raise
            s.message = f"{name}: error: {exc}"
            s.version += 1

    # -- events ---------------------------------------------------------------------------------
    def handle_event(self, event: Any) -> bool:
        """Apply one pygame event to the session; returns False once the app should quit."""
        pg = self._pg
        et = event.type
        if et == pg.QUIT:
            self.running = False
        elif et == pg.KEYDOWN:
            self._on_key(event.key, getattr(event, "mod", 0))
        elif et == pg.MOUSEBUTTONDOWN and getattr(event, "button", 1) == 1:
            self._on_press(tuple(event.pos))
        elif et == pg.MOUSEMOTION:
            self._on_motion(tuple(event.pos))
        elif et == pg.MOUSEBUTTONUP and getattr(event, "button", 1) == 1:
            self._on_release(tuple(event.pos))
        elif et == pg.MOUSEWHEEL:
            row = self._row_at(self._hover)
            if row is not None:
                self.selected = row
                self.session.nudge_joint(row, 0.01 * float(event.y))
        return self.running

    def _on_key(self, key: int, mod: int) -> None:
        pg = self._pg
        shift = bool(mod & pg.KMOD_SHIFT)
        ctrl = bool(mod & pg.KMOD_CTRL)
        n = self.session.n_links
        keymap = {
            pg.K_a: "add", pg.K_INSERT: "add", pg.K_KP_PLUS: "add",
            pg.K_u: "undo", pg.K_BACKSPACE: "undo",
            pg.K_c: "clear", pg.K_DELETE: "clear",
            pg.K_RETURN: "certify", pg.K_KP_ENTER: "certify", pg.K_SPACE: "certify",
            pg.K_s: "save", pg.K_r: "start", pg.K_i: "centre", pg.K_p: "play",
            pg.K_t: "auto", pg.K_ESCAPE: "quit", pg.K_q: "quit",
        }  # fmt: skip
        if ctrl and key == pg.K_z:
            self.action("undo")
        elif key in keymap:
            self.action(keymap[key])
        elif key in (pg.K_UP, pg.K_DOWN, pg.K_TAB):
            step = -1 if key == pg.K_UP or (key == pg.K_TAB and shift) else 1
            self.selected = (self.selected + step) % n
            self.session.version += 1
        elif key in (pg.K_LEFT, pg.K_RIGHT):
            nudge = (0.1 if shift else 0.01) * (1 if key == pg.K_RIGHT else -1)
            self.session.nudge_joint(self.selected, nudge)
        elif pg.K_1 <= key <= pg.K_9 and key - pg.K_1 < n:
            self.selected = key - pg.K_1
            self.session.version += 1

    def _row_at(self, pos: tuple[int, int]) -> int | None:
        for i, rect in enumerate(self.layout.rows):
            if inside(rect, pos):
                return i
        return None

    def _button_at(self, pos: tuple[int, int]) -> str | None:
        for name, rect in self.layout.buttons.items():
            if inside(rect, pos):
                return name
        return None

    def _near_end_effector(self, pos: tuple[int, int]) -> bool:
        if not inside(self.layout.arm, pos):
            return False
        ex, ey = self.end_effector_pos()
        return math.hypot(pos[0] - ex, pos[1] - ey) <= 16

    def _on_press(self, pos: tuple[int, int]) -> None:
        self._hover = pos
        self._drag_moved = False
        row = self._row_at(pos)
        if row is not None:
            self.selected = row
            self._drag_slider = row
            tx = self.layout.sliders[row][0]
            if pos[0] >= tx - 8:  # on the track (not the label): jump there
                self.session.set_joint(row, self.slider_value(row, pos[0]))
                self._drag_moved = True
            self._drag_fine = (pos[0], float(self.session.q[row]))
            self.session.version += 1
            return
        name = self._button_at(pos)
        if name is not None:
            self._pressed_button = name
            self.session.version += 1
            return
        if self._near_end_effector(pos):
            self._drag_ee = True

    def _on_motion(self, pos: tuple[int, int]) -> None:
        self._hover = pos
        if self._drag_slider is not None:
            i = self._drag_slider
            if self._pg.key.get_mods() & self._pg.KMOD_SHIFT and self._drag_fine is not None:
                x0, v0 = self._drag_fine
                _, _, w, _ = self.layout.sliders[i]
                value = v0 + 0.1 * (pos[0] - x0) * 2 * JOINT_LIMIT / (w - 1)
            else:
                value = self.slider_value(i, pos[0])
                self._drag_fine = (pos[0], value)
            self.session.set_joint(i, value)
            self._drag_moved = True
        elif self._drag_ee:
            self.session.drag_end_effector(self.window_to_world(pos))
            self._drag_moved = True

    def _on_release(self, pos: tuple[int, int]) -> None:
        self._hover = pos
        dragged = (self._drag_slider is not None or self._drag_ee) and self._drag_moved
        self._drag_slider = None
        self._drag_fine = None
        self._drag_ee = False
        if self._pressed_button is not None:
            name, self._pressed_button = self._pressed_button, None
            self.session.version += 1
            if self._button_at(pos) == name:
                self.action(name)
        elif dragged and self.session.auto_record:
            self.session.add_waypoint()

    # -- frame loop -----------------------------------------------------------------------------
    def update(self, dt: float) -> None:
        """Advance the nominal replay by ``dt`` s (looping over the nominal's interesting part)."""
        res = self.session.last_result
        if not self.playing or res is None or res.certificate is None:
            return
        self.anim_time = (self.anim_time + float(dt)) % max(self._anim_end(res), 1e-3)

    @staticmethod
    def _anim_end(res: TeachResult) -> float:
        cert = res.certificate
        assert cert is not None  # the callers check it
        if cert.valid:
            if cert.arrival_time is None:
                raise ValueError("TeachApp: arrival_time is None (a box-only certificate)")
            return float(cert.arrival_time) + 0.5
        if res.collision is not None:
            return float(res.collision[0]) + 0.5
        return float(cert.times[-1])

    def step(self, dt: float = 1 / 60) -> bool:
        """Handle the queued pygame events, advance by ``dt`` s and draw one frame; returns
        False once the app should quit."""
        self.open()
        for event in self._pg.event.get():
            self.handle_event(event)
        self.update(dt)
        self.draw()
        return self.running

    def run(self, max_frames: int | None = None, screenshot: str | Path | None = None) -> int:
        """The event loop: until quit (or ``max_frames`` frames); returns the frames drawn.
        ``screenshot``: save the last frame there (PNG)."""
        self.open()
        clock = self._pg.time.Clock()
        frames = 0
        dt = 0.0
        while self.running:
            self.step(dt)
            self._pg.display.flip()
            frames += 1
            if max_frames is not None and frames >= max_frames:
                break
            dt = clock.tick(self.fps) / 1000.0
        if screenshot is not None:
            self.save_screenshot(screenshot)
        return frames

    def frame(self) -> np.ndarray:
        """The window's current frame, ``(height, width, 3)`` uint8."""
        self.open()
        arr = self._pg.surfarray.array3d(self._surface)
        return np.ascontiguousarray(np.transpose(arr, (1, 0, 2)))

    def save_screenshot(self, path: str | Path) -> Path:
        """Save the current frame as PNG; returns the path."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        self._pg.image.save(self._surface, str(out))
        return out

    # -- drawing --------------------------------------------------------------------------------
    def draw(self) -> None:
        """Draw one frame onto the window surface."""
        t0 = time.perf_counter()
        self.open()
        surf = self._surface
        self._draw_arm_view(surf)
        self._draw_panel(surf)
        if self._help is None:
            self._help = self._build_help()
        surf.blit(self._help, self.layout.help[:2])
        self.draw_times.append(time.perf_counter() - t0)

    def _static_layer(self) -> Any:
        s = self.session
        key = (id(s.last_result), s.start.tobytes(), s.waypoints.tobytes())
        if self._static is None or key != self._static_key:
            self._static = self._build_static()
            self._static_key = key
        return self._static

    def _build_static(self) -> Any:
        pg, r, s = self._pg, self.renderer, self.session
        sc = s.scenario
        surf = self._background.copy()
        res = s.last_result
        n = sc.n_links
        if res is not None and res.certificate is not None:
            cert = res.certificate
            end = self._anim_end(res) - (0.5 if cert.valid or res.collision else 0.0)
            upto = np.flatnonzero(cert.times <= end + 1e-9)
            q_nom = res.nominal_q[upto]
            if cert.valid:
                poses, radii = cert.tube(sc, stride=max(1, len(upto) // 60))
                tube = r.tube_poses((poses, radii))
                r.draw_translucent(pg, surf, 70, lambda layer: r.draw_tube(pg, layer, tube))
            ghosts = q_nom[np.linspace(0, len(q_nom) - 1, min(14, len(q_nom))).astype(int)]

            def draw_ghosts(layer: Any) -> None:
                for q in ghosts:
                    r.draw_ghost_arm(pg, layer, q, NOMINAL)

            r.draw_translucent(pg, surf, 60, draw_ghosts)
            ee = sc.end_effector(q_nom)
            pts = [self.world_to_window(p) for p in ee]
            pts = [(x - self.layout.arm[0], y - self.layout.arm[1]) for x, y in pts]
            if len(pts) >= 2:
                pg.draw.lines(surf, GOOD if cert.valid else BAD, False, pts, 2)
            if cert.valid and cert.binding == "unsafe":
                k = int(np.argmin(np.abs(cert.times - cert.binding_time)))
                self._mark_link(surf, cert.nominal_xi[k, :n], cert.binding_link, BINDING)
            elif cert.valid:
                k = int(np.argmin(np.abs(cert.times - cert.binding_time)))
                tip = r.world_to_pixel(sc.end_effector(cert.nominal_xi[k, :n]))
                pg.draw.circle(surf, BINDING, tuple(tip.tolist()), 9, 2)
            if res.collision is not None:
                k = int(np.argmin(np.abs(cert.times - res.collision[0])))
                q_hit = cert.nominal_xi[k, :n]
                r.draw_translucent(
                    pg, surf, 150, lambda layer: r.draw_ghost_arm(pg, layer, q_hit, BAD)
                )
                self._mark_link(surf, q_hit, res.collision[1], BAD)
        # the path: waypoint ghosts and the numbered end-effector path
        path = s.path

        def draw_waypoints(layer: Any) -> None:
            for q in path[1:]:
                r.draw_ghost_arm(pg, layer, q, WAYPOINT)

        if path.shape[0] > 1:
            r.draw_translucent(pg, surf, 45, draw_waypoints)
        ee = r.world_to_pixel(sc.end_effector(path))
        if ee.shape[0] >= 2:
            pg.draw.lines(surf, WAYPOINT, False, [tuple(p) for p in ee.tolist()], 1)
        font = self._font(18)
        for i, p in enumerate(ee.tolist()):
            pg.draw.circle(surf, WAYPOINT, (round(p[0]), round(p[1])), 4)
            img = font.render(str(i), True, TEXT)
            surf.blit(img, (round(p[0]) + 6, round(p[1]) - 14))
        return surf

    def _mark_link(self, surf: Any, q: np.ndarray, link: int, color: tuple[int, int, int]) -> None:
        pg, r = self._pg, self.renderer
        joints = r.world_to_pixel(self.session.scenario.joint_positions(q))
        a, b = joints[link], joints[link + 1]
        pg.draw.line(surf, color, tuple(a.tolist()), tuple(b.tolist()), 4)
        mid = 0.5 * (a + b)
        pg.draw.circle(surf, color, (round(mid[0]), round(mid[1])), 7, 2)

    def _draw_arm_view(self, surf: Any) -> None:
        pg, r, s = self._pg, self.renderer, self.session
        canvas = r.canvas_surface(pg)
        canvas.blit(self._static_layer(), (0, 0))
        res = s.last_result
        lines = []
        if self.playing and res is not None and res.certificate is not None:
            cert = res.certificate
            k = min(int(self.anim_time / (cert.dt / cert.samples_per_period)), len(cert.times) - 1)
            r.draw_ghost_arm(pg, canvas, cert.nominal_xi[k, : s.n_links], NOMINAL)
            lines.append(f"nominal t = {cert.times[k]:.2f} s (P pauses)")
        q = s.q
        clear = s.pose_clearances()
        for link in np.flatnonzero(clear <= 0):
            joints = s.scenario.joint_positions(q)
            rad = r.length_to_pixels(r.half_widths[link]) + 3
            r.draw_capsule(pg, canvas, BAD, joints[link], joints[link + 1], rad, rad)
        r.draw_arm(pg, canvas, q, None)
        ex, ey = r.world_to_pixel(s.end_effector()).tolist()
        width = 3 if self._drag_ee else 2
        pg.draw.circle(canvas, HANDLE, (round(ex), round(ey)), 11, width)
        if self.draw_times:
            ms = 1e3 * float(np.median(self.draw_times))
            lines.append(f"frame {ms:.1f} ms")
        font = self._font(18)
        y = 6
        for line in lines:
            img = font.render(line, True, TEXT)
            canvas.blit(img, (6, y))
            y += img.get_height() + 2
        ax, ay, aw, ah = self.layout.arm
        if ay > 0:  # a window taller than the arm view (many joints): white bands around it
            surf.fill(ARM_BACKGROUND, (ax, 0, aw, ay))
            surf.fill(ARM_BACKGROUND, (ax, ay + ah, aw, self.layout.panel[3] - ay - ah))
        surf.blit(canvas, (ax, ay))

    def _panel_state(self) -> tuple:
        return (
            self.session.version, self.selected, self.playing, self._pressed_button,
            self._button_at(self._hover), self._drag_slider, self.session.auto_record,
        )  # fmt: skip

    def _draw_panel(self, surf: Any) -> None:
        key = self._panel_state()
        if self._panel is None or key != self._panel_key:
            self._panel = self._build_panel()
            self._panel_key = key
        surf.blit(self._panel, self.layout.panel[:2])

    def _build_panel(self) -> Any:
        pg, s, lay = self._pg, self.session, self.layout
        px, _, pw, ph = lay.panel
        panel = pg.Surface((pw, ph))
        panel.fill(PANEL_BG)
        pg.draw.line(panel, BORDER, (0, 0), (0, ph), 1)
        title = self._font(24).render(
            f"ej-gym teach: {s.scenario.name} (N = {s.n_links})", True, TEXT
        )
        panel.blit(title, (PAD, 10))
        font = self._font(18)
        q = s.q
        for i, (track, row) in enumerate(zip(lay.sliders, lay.rows, strict=True)):
            tx, ty, tw, th = track
            tx -= px
            if i == self.selected:
                pg.draw.rect(panel, (226, 232, 246), (row[0] - px, row[1], row[2], row[3]))
            label = font.render(f"q{i + 1} {q[i]:+.3f} rad", True, TEXT)
            panel.blit(label, (PAD + 2, row[1] + (row[3] - label.get_height()) // 2))
            pg.draw.rect(panel, TRACK, (tx, ty, tw, th), border_radius=3)
            zero = self.slider_x(i, 0.0) - px
            kx = self.slider_x(i, q[i]) - px
            pg.draw.rect(panel, TRACK_FILL, (min(zero, kx), ty, abs(kx - zero) + 1, th))
            start_x = self.slider_x(i, s.start[i]) - px
            pg.draw.line(panel, INIT_MARK, (start_x, ty - 4), (start_x, ty + th + 3), 2)
            active = self._drag_slider == i
            radius = max(5, min(8, lay.row_height // 3))
            pg.draw.circle(panel, KNOB_ACTIVE if active else KNOB, (kx, ty + th // 2), radius)
        hover = self._button_at(self._hover)
        bfont = self._font(19)
        for name, label in BUTTONS:
            bx, by, bw, bh = lay.buttons[name]
            color = BUTTON_DOWN if self._pressed_button == name else (
                BUTTON_HOVER if hover == name else BUTTON
            )  # fmt: skip
            rect = (bx - px, by, bw, bh)
            pg.draw.rect(panel, color, rect, border_radius=4)
            pg.draw.rect(panel, BORDER, rect, 1, border_radius=4)
            img = bfont.render(label, True, TEXT)
            panel.blit(
                img, (bx - px + (bw - img.get_width()) // 2, by + (bh - img.get_height()) // 2)
            )
        y = lay.status_top
        extra = [f"selected q{self.selected + 1}; auto-record {'on' if s.auto_record else 'off'}"]
        for text, color in [(extra[0], MUTED), *status_lines(s)]:
            for line in self._wrap(font, text, pw - 2 * PAD):
                panel.blit(font.render(line, True, color), (PAD, y))
                y += 15
        return panel

    def _wrap(self, font: Any, text: str, width: int) -> list[str]:
        if not text or font.size(text)[0] <= width:
            return [text]
        out, cur = [], ""
        for word in text.split(" "):
            trial = f"{cur} {word}".strip()
            if cur and font.size(trial)[0] > width:
                out.append(cur)
                cur = "  " + word
            else:
                cur = trial if not cur.startswith("  ") else f"{cur} {word}"
        out.append(cur)
        return out

    def _build_help(self) -> Any:
        pg = self._pg
        _, _, w, h = self.layout.help
        bar = pg.Surface((w, h))
        bar.fill(HELP_BG)
        font = self._font(18)
        for i, line in enumerate(HELP_LINES):
            bar.blit(font.render(line, True, TEXT), (PAD, 5 + 15 * i))
        return bar

    def __repr__(self) -> str:
        return f"TeachApp({self.session!r}, out_dir={str(self.out_dir)!r})"
