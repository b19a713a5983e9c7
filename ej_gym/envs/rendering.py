"""Rendering of the elastic arm in its workspace (pygame), for the Gymnasium environment.

Modelled on gymnasium's ``classic_control/cartpole.py``: pygame is imported inside the methods
that draw, never when this module is imported, so the package works without the ``render``
extra until a frame is asked for. ``"rgb_array"`` frames are drawn on an off-screen
``pygame.Surface`` (no window, no display needed; with no display configured the SDL video
driver defaults to ``"dummy"``); ``"human"`` opens a window and paces it at ``fps``.

What a frame shows (the layers, their colours, the certified tube):
``docs/environment.md#what-a-frame-shows``. A renderer pickles (its pygame objects are dropped
and rebuilt on the next :meth:`render`), so an environment holding one still pickles.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ej_gym.task.geometry import DiskRegion, PolygonRegion, WorkspaceGoal

if TYPE_CHECKING:  # pragma: no cover
    from ej_gym.task.scenario import Scenario

__all__ = ["RENDER_MODES", "ArmRenderer", "import_pygame", "no_display_configured"]

RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")
"""The render modes :class:`ArmRenderer` supports."""

# Colours (RGB).
BACKGROUND = (255, 255, 255)
OBSTACLE = (70, 70, 70)
GOAL = (170, 230, 170)
GOAL_GHOST = (40, 170, 60)
INIT_GHOST = (60, 110, 230)
LINK = (40, 90, 200)
MOTOR = (35, 35, 45)
JOINT_AXIS = (225, 225, 235)
MOTOR_NEEDLE = (245, 160, 30)
END_EFFECTOR = (220, 30, 30)
TRAIL = (220, 40, 40)
TUBE = (255, 150, 40)
TEXT = (20, 20, 20)

GHOST_ALPHA = 70  # of 255
TUBE_ALPHA = 90
# Colour key of the translucent layers: a colour nothing is drawn in.
_KEY = (255, 0, 255)
# Attributes holding pygame objects (dropped when pickling, rebuilt lazily).
_PYGAME_ATTRS = ("_canvas", "_background", "_layer", "_window", "_clock", "_font")


def no_display_configured() -> bool:
    """Whether no display server is configured (Linux/BSD without X11 or Wayland)."""
    if sys.platform.startswith(("win", "darwin")) or sys.platform == "cygwin":
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def import_pygame() -> Any:
    """The ``pygame`` module (its support prompt hidden).

    Raises:
        ImportError: pygame is not installed (the message names the extra to install).
    """
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - pygame is in the test extra
        raise ImportError(
            "ArmRenderer needs pygame: install the render extra (pip install 'ej-gym[render]')"
        ) from exc
    return pygame


def _disc_hull(a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray | None:
    """Corners (4, 2) of the quadrilateral that, with the two discs, makes their convex hull.

    ``None`` when one disc contains the other (the hull is then the larger disc).
    """
    d_vec = b - a
    d = math.hypot(float(d_vec[0]), float(d_vec[1]))
    if d <= abs(ra - rb) or d == 0.0:
        return None
    u = d_vec / d
    perp = np.array([-u[1], u[0]])
    c = (ra - rb) / d  # cosine between the tangent normal and u
    s = math.sqrt(max(0.0, 1.0 - c * c))
    n_plus = c * u + s * perp
    n_minus = c * u - s * perp
    return np.array([a + ra * n_plus, b + rb * n_plus, b + rb * n_minus, a + ra * n_minus])


class ArmRenderer:
    """Draws a :class:`~ej_gym.task.scenario.Scenario`'s arm, obstacles, goal and Init.

    Args:
        scenario: the scenario (its obstacles, goal, Init, link half-widths and reach).
        width, height: frame size, px (at least 16 each).
        render_mode: ``"rgb_array"`` (:meth:`render` returns the frame) or ``"human"`` (a
            window, paced at ``fps``; :meth:`render` returns ``None``).
        fps: frames per second of the ``"human"`` window (> 0).

    Attributes:
        scale: pixels per metre.
        origin: pixel position of the base (the world origin), ``(x, y)``.
    """

    # the pygame objects (_PYGAME_ATTRS), made on first use; None until then and after close
    _canvas: Any
    _background: Any
    _layer: Any
    _window: Any
    _clock: Any
    _font: Any

    def __init__(
        self,
        scenario: Scenario,
        *,
        width: int = 600,
        height: int = 600,
        render_mode: str = "rgb_array",
        fps: float = 50,
    ) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(
                f"ArmRenderer: render_mode must be one of {', '.join(RENDER_MODES)}, "
                f"got {render_mode!r}"
            )
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 16:
                raise ValueError(f"ArmRenderer: {name} must be an integer >= 16, got {value!r}")
        if isinstance(fps, bool) or not (isinstance(fps, int | float) and fps > 0):
            raise ValueError(f"ArmRenderer: fps must be a number > 0, got {fps!r}")
        self.scenario = scenario
        self.width = int(width)
        self.height = int(height)
        self.render_mode = render_mode
        self.fps = fps
        self.n_links = int(scenario.n_links)
        self.link_lengths = np.asarray(scenario.arm.link_lengths, dtype=np.float64)
        self.half_widths = np.asarray(scenario.link_half_widths, dtype=np.float64)
        side = 2.2 * float(scenario.reach)
        self.scale = min(self.width, self.height) / side
        self.origin = (0.5 * self.width, 0.5 * self.height)
        self._init_pygame_attrs()

    def _init_pygame_attrs(self) -> None:
        for name in _PYGAME_ATTRS:
            setattr(self, name, None)
        self._font_failed = False

    # -- coordinates -------------------------------------------------------------------------
    def world_to_pixel(self, points: Any) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` (x right, y down, float) of world points (m)."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"ArmRenderer.world_to_pixel: points must be (..., 2), got {p.shape}")
        out = np.empty_like(p)
        out[..., 0] = self.origin[0] + self.scale * p[..., 0]
        out[..., 1] = self.origin[1] - self.scale * p[..., 1]
        return out

    def length_to_pixels(self, length: float) -> float:
        """A world length (m) in pixels."""
        return float(length) * self.scale

    # -- primitives --------------------------------------------------------------------------
    def draw_capsule(
        self, pygame: Any, surf: Any, color: tuple[int, ...], a: Any, b: Any, ra: float, rb: float
    ) -> None:
        """Convex hull of the discs (world centres ``a``, ``b``; pixel radii ``ra``, ``rb``)."""
        pa, pb = self.world_to_pixel(np.stack([a, b]))
        ra, rb = max(ra, 1.0), max(rb, 1.0)
        quad = _disc_hull(pa, pb, ra, rb)
        if quad is not None:
            pygame.draw.polygon(surf, color, [tuple(p) for p in quad.tolist()])
        pygame.draw.circle(surf, color, tuple(pa.tolist()), ra)
        pygame.draw.circle(surf, color, tuple(pb.tolist()), rb)

    def draw_core(
        self, pygame: Any, surf: Any, color: tuple[int, ...], verts: np.ndarray, radius: float
    ) -> None:
        """Draw a convex core grown by ``radius`` (m), the form of every obstacle
        (:meth:`Obstacle.core <ej_gym.task.geometry.registry.Obstacle.core>`): a disc (1
        vertex), a capsule (2) or a polygon (3 or more) with a capsule along each edge when
        ``radius > 0``; a disc or capsule is at least 1 px wide."""
        r = self.length_to_pixels(radius)
        if len(verts) == 1:
            centre = self.world_to_pixel(verts[0])
            pygame.draw.circle(surf, color, tuple(centre.tolist()), max(r, 1.0))
        elif len(verts) == 2:
            self.draw_capsule(pygame, surf, color, verts[0], verts[1], r, r)
        else:
            pixels = self.world_to_pixel(np.asarray(verts))
            pygame.draw.polygon(surf, color, [tuple(p) for p in pixels.tolist()])
            if radius > 0.0:
                for i in range(len(verts)):
                    j = (i + 1) % len(verts)
                    self.draw_capsule(pygame, surf, color, verts[i], verts[j], r, r)

    def draw_ghost_arm(self, pygame: Any, surf: Any, q: np.ndarray, color: tuple[int, ...]) -> None:
        """Draw the links of configuration ``q`` (N,), rad, in one flat ``color`` (no motors)."""
        joints = self.scenario.joint_positions(q)
        for k in range(self.n_links):
            r = max(self.length_to_pixels(self.half_widths[k]), 1.0)
            self.draw_capsule(pygame, surf, color, joints[k], joints[k + 1], r, r)

    def draw_translucent(self, pygame: Any, target: Any, alpha: int, draw: Any) -> None:
        """Run ``draw(layer)`` on a colour-keyed layer and blend it onto ``target``."""
        if self._layer is None:
            self._layer = pygame.Surface((self.width, self.height))
            self._layer.set_colorkey(_KEY)
        layer = self._layer
        layer.fill(_KEY)
        draw(layer)
        layer.set_alpha(alpha)
        target.blit(layer, (0, 0))

    def canvas_surface(self, pygame: Any) -> Any:
        """The off-screen surface (width x height) frames are drawn on, made on first use."""
        if self._canvas is None:
            self._canvas = pygame.Surface((self.width, self.height))
        return self._canvas

    # -- static background -------------------------------------------------------------------
    def build_background(self, pygame: Any) -> Any:
        """A new surface with the static scene: the world's obstacles, the Goal and Init."""
        from ej_gym.task.scenario import JointBoxGoal

        sc = self.scenario
        bg = pygame.Surface((self.width, self.height))
        bg.fill(BACKGROUND)
        goal = sc.goal
        region = goal.region() if isinstance(goal, WorkspaceGoal) else None
        if isinstance(region, DiskRegion):
            self.draw_core(pygame, bg, GOAL, region.center[None, :], region.radius)
        elif isinstance(region, PolygonRegion):
            self.draw_core(pygame, bg, GOAL, region.vertices, 0.0)
        for ob in sc.obstacles:
            self.draw_core(pygame, bg, OBSTACLE, *ob.core())
        if isinstance(goal, JointBoxGoal):
            self.draw_translucent(
                pygame,
                bg,
                GHOST_ALPHA,
                lambda s: self.draw_ghost_arm(pygame, s, goal.center, GOAL_GHOST),
            )
        self.draw_translucent(
            pygame,
            bg,
            GHOST_ALPHA,
            lambda s: self.draw_ghost_arm(pygame, s, np.asarray(sc.init.center), INIT_GHOST),
        )
        return bg

    # -- inputs ------------------------------------------------------------------------------
    def _check_q(self, q: Any) -> np.ndarray:
        arr = np.asarray(q, dtype=np.float64)
        if arr.shape != (self.n_links,):
            raise ValueError(
                f"ArmRenderer.render: q must have shape ({self.n_links},), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"ArmRenderer.render: q must be finite, got {arr.tolist()}")
        return arr

    def _check_motor_angles(self, motor_angles: Any) -> np.ndarray:
        arr = np.asarray(motor_angles, dtype=np.float64)
        if arr.shape != (self.n_links,):
            raise ValueError(
                f"ArmRenderer.render: motor_angles must have shape ({self.n_links},), "
                f"got {arr.shape}"
            )
        return arr

    @staticmethod
    def _check_trail(trail: Any) -> np.ndarray:
        arr = np.asarray(trail, dtype=np.float64)
        if arr.size == 0:
            return np.zeros((0, 2))
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"ArmRenderer.render: trail must have shape (M, 2), got {arr.shape}")
        return arr[np.all(np.isfinite(arr), axis=1)]

    @staticmethod
    def _pose_array(value: Any) -> np.ndarray | None:
        """``value`` as a float array if it is one (not a ragged sequence of pairs)."""
        if isinstance(value, np.ndarray):
            return value.astype(np.float64, copy=False)
        try:
            return np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            return None

    @classmethod
    def tube_poses(cls, tube: Any) -> list[tuple[np.ndarray, np.ndarray]]:
        """Normalise a tube to a list of ``(joints (K, 2), radii (K,))`` pairs (m).

        Accepted forms: a sequence of ``(joints (K, 2), radii (K,) or scalar)`` pairs; a pair
        ``(poses (M, K, 2), radii (M, K), (M,) or scalar)``; or one pair ``(joints (K, 2),
        radii)``. Radii must be finite and >= 0.
        """
        if tube is None:
            return []
        if isinstance(tube, str | bytes) or not isinstance(tube, Sequence | np.ndarray):
            raise ValueError(
                f"ArmRenderer.render: tube must be a sequence of (joints, radii) pairs or a "
                f"(poses, radii) pair, got {type(tube).__name__}"
            )
        if len(tube) == 0:
            return []
        pairs: list[tuple[Any, Any]]
        first = cls._pose_array(tube[0]) if len(tube) == 2 else None
        if first is not None and first.ndim == 3 and first.shape[-1] == 2:
            radii = np.asarray(tube[1], dtype=np.float64)
            try:
                radii = np.broadcast_to(
                    radii.reshape(radii.shape + (1,) * (2 - radii.ndim)), first.shape[:2]
                )
            except ValueError:
                raise ValueError(
                    f"ArmRenderer.render: tube radii of shape {radii.shape} do not fit poses of "
                    f"shape {first.shape} (need (M, K), (M,) or a scalar)"
                ) from None
            pairs = list(zip(first, radii, strict=True))
        elif first is not None and first.ndim == 2 and first.shape[-1] == 2:
            pairs = [(first, tube[1])]
        else:
            pairs = []
            for i, item in enumerate(tube):
                if not isinstance(item, Sequence | np.ndarray) or len(item) != 2:
                    raise ValueError(
                        f"ArmRenderer.render: tube[{i}] must be a (joints, radii) pair"
                    )
                pairs.append((item[0], item[1]))
        out = []
        for i, (joints, radii) in enumerate(pairs):
            j = np.asarray(joints, dtype=np.float64)
            if j.ndim != 2 or j.shape[1] != 2:
                raise ValueError(
                    f"ArmRenderer.render: tube pose {i}: joints must be (K, 2), got {j.shape}"
                )
            r = np.asarray(radii, dtype=np.float64)
            try:
                r = np.broadcast_to(r, (j.shape[0],))
            except ValueError:
                raise ValueError(
                    f"ArmRenderer.render: tube pose {i}: radii of shape {r.shape} do not fit "
                    f"{j.shape[0]} joints"
                ) from None
            if not (np.all(np.isfinite(j)) and np.all(np.isfinite(r)) and np.all(r >= 0)):
                raise ValueError(
                    f"ArmRenderer.render: tube pose {i}: joints and radii must be finite, "
                    "radii >= 0"
                )
            out.append((j, r))
        return out

    # -- drawing -----------------------------------------------------------------------------
    def draw_tube(self, pygame: Any, surf: Any, poses: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Draw a tube's poses (:meth:`tube_poses`) as capsules of their radii."""
        for joints, radii in poses:
            rpx = radii * self.scale
            if joints.shape[0] == 1:
                centre = self.world_to_pixel(joints[0])
                pygame.draw.circle(surf, TUBE, tuple(centre.tolist()), max(float(rpx[0]), 1.0))
            for k in range(joints.shape[0] - 1):
                self.draw_capsule(
                    pygame, surf, TUBE, joints[k], joints[k + 1], float(rpx[k]), float(rpx[k + 1])
                )

    def draw_arm(
        self, pygame: Any, surf: Any, q: np.ndarray, motor_angles: np.ndarray | None
    ) -> None:
        """Draw the arm at configuration ``q`` (N,), rad: links, motors (with a needle per
        motor angle when ``motor_angles`` is given, rad) and the end-effector."""
        joints = self.scenario.joint_positions(q)
        px = self.world_to_pixel(joints)
        w_px = np.maximum(2.0 * self.half_widths * self.scale, 2.0)
        for k in range(self.n_links):
            r = 0.5 * float(w_px[k])
            self.draw_capsule(pygame, surf, LINK, joints[k], joints[k + 1], r, r)
        phi_before = np.concatenate([[0.0], np.cumsum(q)[:-1]])  # direction of link i-1
        for i in range(self.n_links):  # motor i+1 at joint i (the base for i = 0)
            side = max(6.0, 1.3 * float(w_px[i]))
            centre = px[i]
            rect = pygame.Rect(0, 0, round(side), round(side))
            rect.center = (round(float(centre[0])), round(float(centre[1])))
            pygame.draw.rect(surf, MOTOR, rect)
            if motor_angles is not None:
                ang = float(phi_before[i] + motor_angles[i])
                length = 0.5 * side + max(6.0, 0.5 * side)
                tip = (centre[0] + length * math.cos(ang), centre[1] - length * math.sin(ang))
                pygame.draw.line(
                    surf, MOTOR_NEEDLE, tuple(centre.tolist()), tip, max(2, round(0.2 * side))
                )
            pygame.draw.circle(surf, JOINT_AXIS, tuple(centre.tolist()), max(1.5, 0.22 * side))
        ee_r = max(3.0, 1.1 * float(w_px[-1]) * 0.5 + 1.0)
        pygame.draw.circle(surf, END_EFFECTOR, tuple(px[-1].tolist()), ee_r)

    def _get_font(self, pygame: Any) -> Any:
        if self._font is None and not self._font_failed:
            try:
                if not pygame.font.get_init():
                    pygame.font.init()
                self._font = pygame.font.Font(
                    None, max(12, round(min(self.width, self.height) / 28))
                )
            except (pygame.error, OSError, RuntimeError):  # pragma: no cover - no font module
                self._font_failed = True
        return self._font

    def _draw_text(self, pygame: Any, surf: Any, info_text: Any) -> None:
        lines = [info_text] if isinstance(info_text, str) else list(info_text)
        lines = [ln for text in lines for ln in str(text).splitlines()]
        font = self._get_font(pygame)
        if font is None or not lines:
            return
        images = [font.render(line, True, TEXT) for line in lines]
        # a translucent white backing keeps the text readable over obstacles and the arm
        width = max(img.get_width() for img in images) + 8
        height = sum(img.get_height() + 1 for img in images) + 6
        backing = pygame.Surface((width, height), pygame.SRCALPHA)
        backing.fill((255, 255, 255, 200))
        surf.blit(backing, (2, 2))
        y = 4
        for img in images:
            surf.blit(img, (6, y))
            y += img.get_height() + 1

    # -- public API --------------------------------------------------------------------------
    def render(
        self,
        q: Any,
        *,
        trail: Any = None,
        motor_angles: Any = None,
        tube: Any = None,
        info_text: str | Sequence[str] | None = None,
    ) -> np.ndarray | None:
        """Draw one frame.

        Args:
            q: (N,) link angles, rad (relative, as :meth:`Scenario.joint_positions` takes them).
            trail: (M, 2) past end-effector positions, m, drawn as a polyline (non-finite rows
                are skipped).
            motor_angles: (N,) motor angles, rad (relative like ``q``), drawn as a needle per
                motor; ``None`` for none.
            tube: a certified tube (see :meth:`tube_poses` for the accepted forms): translucent
                discs of the given workspace radii (m) around each pose's joints, joined along
                its links.
            info_text: a string (lines split on newlines) or a sequence of short lines, drawn
                at the top left.

        Returns:
            ``"rgb_array"``: the frame, ``(height, width, 3)`` uint8. ``"human"``: ``None``
            (the window is updated, its events pumped and the clock ticked at ``fps``).
        """
        q = self._check_q(q)
        angles = None if motor_angles is None else self._check_motor_angles(motor_angles)
        trail_pts = None if trail is None else self._check_trail(trail)
        poses = self.tube_poses(tube)
        if self.render_mode == "rgb_array" and no_display_configured():
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        pygame = import_pygame()

        if self._background is None:
            self._background = self.build_background(pygame)
        canvas = self.canvas_surface(pygame)
        canvas.blit(self._background, (0, 0))
        if poses:
            self.draw_translucent(
                pygame, canvas, TUBE_ALPHA, lambda s: self.draw_tube(pygame, s, poses)
            )
        if trail_pts is not None and trail_pts.shape[0] >= 2:
            pts = [tuple(p) for p in self.world_to_pixel(trail_pts).tolist()]
            width = max(1, round(min(self.width, self.height) / 300))
            pygame.draw.lines(canvas, TRAIL, False, pts, width)
        elif trail_pts is not None and trail_pts.shape[0] == 1:
            pygame.draw.circle(canvas, TRAIL, tuple(self.world_to_pixel(trail_pts[0]).tolist()), 2)
        self.draw_arm(pygame, canvas, q, angles)
        if info_text is not None:
            self._draw_text(pygame, canvas, info_text)

        if self.render_mode == "human":
            if self._window is None:
                pygame.display.init()
                pygame.display.set_caption(f"ej_gym: {self.scenario.name}")
                self._window = pygame.display.set_mode((self.width, self.height))
            if self._clock is None:
                self._clock = pygame.time.Clock()
            self._window.blit(canvas, (0, 0))
            pygame.event.pump()
            self._clock.tick(self.fps)
            pygame.display.flip()
            return None
        frame = pygame.surfarray.array3d(canvas)  # (width, height, 3)
        return np.ascontiguousarray(np.transpose(frame, (1, 0, 2)), dtype=np.uint8)

    def close(self) -> None:
        """Close the window (``"human"``) and drop the pygame objects; safe to call repeatedly."""
        if self._window is not None:
            pygame = sys.modules.get("pygame")
            if pygame is not None:
                pygame.display.quit()
        self._init_pygame_attrs()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in _PYGAME_ATTRS:
            state[name] = None
        state["_font_failed"] = False
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return (
            f"ArmRenderer(scenario={self.scenario.name!r}, width={self.width}, "
            f"height={self.height}, render_mode={self.render_mode!r})"
        )
