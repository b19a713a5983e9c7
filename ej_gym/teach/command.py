"""The ``ej-gym teach`` command: :func:`run_teach` loads the scenario (and a controller to
extend, a recording to replay), opens the :class:`~ej_gym.teach.app.TeachApp` window (headless,
on SDL's dummy driver, when there is no display and no window is asked for), runs it until the
user quits, saves what is unsaved and reports."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ej_gym.envs.rendering import no_display_configured
from ej_gym.teach.app import TeachApp
from ej_gym.teach.session import TeachSession

__all__ = ["run_teach"]

_LOG = logging.getLogger(__name__)


def run_teach(
    scenario: str = "paper-5r",
    *,
    out: str | Path | None = None,
    controller: str | Path | None = None,
    replay: str | Path | None = None,
    random_start: bool = False,
    seed: int = 0,
    fps: float = 60.0,
    max_frames: int | None = None,
    screenshot: str | Path | None = None,
    summary: Callable[[dict[str, Any]], None] | None = None,
) -> int:
    """``ej-gym teach``: open the window on a scenario and run it until the user quits. Its
    report lines go to this module's logger (level INFO).

    Args:
        scenario: a preset name or TOML file.
        out: output folder for "save" (default ``out/teach-<name>``).
        controller: a saved controller to extend (``controller.npz`` of ``ej-gym synthesize`` or
            of an earlier session); must be for the same scenario.
        replay: a waypoint file: its last demonstration is loaded and certified at start.
        random_start: start from a random point of Init instead of its centre.
        seed: seed of the random starts.
        fps: frame rate cap.
        max_frames: stop after this many frames (headless runs, screenshots).
        screenshot: save the last frame there (PNG).
        summary: called at the end with the session's summary (``scenario``, ``out``,
            ``frames``, ``n_demonstrations``, ``balls_added``, ``n_balls``, ``saved``,
            ``screenshot``), as ``ej-gym teach --json`` prints it.

    Returns:
        0. On quitting, unsaved demonstrations are saved to ``out``.

    Without a display (no ``DISPLAY`` or ``WAYLAND_DISPLAY``, no ``SDL_VIDEODRIVER`` set) and
    with no window asked for (``replay``, ``max_frames`` or ``screenshot`` given), the window
    runs headless on SDL's ``dummy`` driver, one frame unless ``max_frames`` says more.

    Raises:
        ValueError: no display and a window asked for (none of ``replay``, ``max_frames``,
            ``screenshot``), a controller or waypoint file that does not load or is for another
            scenario.
    """
    from ej_gym.certificates.controller import CertifiedController
    from ej_gym.task.scenario import load_scenario
    from ej_gym.teach.record import load_waypoint_file

    headless = no_display_configured() and not os.environ.get("SDL_VIDEODRIVER")
    if headless and replay is None and max_frames is None and screenshot is None:
        raise ValueError(
            "ej-gym teach opens a window and needs a display (DISPLAY or WAYLAND_DISPLAY); "
            "without one give --replay FILE, --max-frames N or --screenshot PNG for a headless "
            "run"
        )
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {max_frames}")
    sc = load_scenario(scenario)
    ctrl = None
    if controller is not None:
        try:
            ctrl = CertifiedController.load(controller, sc)
        except FileNotFoundError as exc:
            raise ValueError(f"--controller: {exc}") from None
    session = TeachSession(sc, controller=ctrl, seed=seed)
    if random_start:
        session.resample_start()
    if replay is not None:
        try:
            rec = load_waypoint_file(replay, sc)
        except FileNotFoundError as exc:
            raise ValueError(f"--replay: {exc}") from None
        session.load_demonstration(rec.demonstrations[-1])
    out_dir = Path(out) if out is not None else Path("out") / f"teach-{sc.name}"
    app = TeachApp(session, out_dir=out_dir, fps=fps)
    _LOG.info(f"ej-gym teach: scenario {sc.name} (N = {sc.n_links}); "
              f"{len(session.controller)} ball(s) loaded; saving to {out_dir}")  # fmt: skip
    driver = os.environ.get("SDL_VIDEODRIVER")
    if headless:
        # no display and no window asked for: SDL's dummy driver draws off screen
        os.environ["SDL_VIDEODRIVER"] = "dummy"
        if max_frames is None:
            max_frames = 1  # the replay certified and drawn once
        _LOG.info(f"  no display: running headless (SDL_VIDEODRIVER=dummy), {max_frames} frame(s)")
    try:
        app.open()
        if replay is not None:
            app.action("certify")
            _LOG.info(f"  replayed {replay}: {session.message}")
        frames = app.run(max_frames=max_frames, screenshot=screenshot)
    finally:
        app.close()
        if headless:
            if driver is None:
                os.environ.pop("SDL_VIDEODRIVER", None)
            else:  # pragma: no cover - headless means it was unset
                os.environ["SDL_VIDEODRIVER"] = driver
    if screenshot is not None:
        _LOG.info(f"  screenshot written to {screenshot}")
    taught = len(session.controller) - session.n_loaded
    n_demos = len(session.demonstrations)
    _LOG.info(f"  {frames} frames; {n_demos} demonstration(s) certified (valid or not), "
              f"{taught} ball(s) added; the controller has {len(session.controller)}")  # fmt: skip
    saved: list[str] = []
    if session.unsaved:
        files = session.save(out_dir)
        saved = [str(p) for p in (files.controller, files.waypoints) if p]
        _LOG.info(
            f"  saved {files.controller}" + (f" and {files.waypoints}" if files.waypoints else "")
        )
    if len(session.controller):
        _LOG.info(f"  check it: ej-gym verify {out_dir / 'controller.npz'}")
    if summary is not None:
        summary({
            "scenario": sc.name, "out": str(out_dir), "frames": int(frames),
            "n_demonstrations": n_demos, "balls_added": taught,
            "n_balls": len(session.controller), "saved": saved,
            "screenshot": None if screenshot is None else str(screenshot),
        })  # fmt: skip
    return 0
