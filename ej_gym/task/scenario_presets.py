"""The shipped scenario presets (``ej_gym/scenarios/<name>.toml``; what they are and why their
numbers are what they are is in ``docs/scenarios.md``)."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from ej_gym.task.geometry.registry import closest_name

__all__ = ["SCENARIO_PRESETS", "scenario_preset_path"]

SCENARIO_PRESETS: tuple[str, ...] = (
    "paper-5r",
    "planar-2r",
    "planar-3r",
    "planar-10r",
    "planar-20r",
    "planar-30r",
)
"""Names of the shipped presets (files ``ej_gym/scenarios/<name>.toml``)."""


def scenario_preset_path(name: str) -> Path:
    """Path of a shipped preset's TOML file.

    Raises:
        ValueError: for an unknown name, listing the known ones (and the closest).
    """
    if name not in SCENARIO_PRESETS:
        hint = closest_name(name, SCENARIO_PRESETS)
        near = f" (did you mean {hint!r}?)" if hint else ""
        raise ValueError(
            f"load_scenario: unknown preset {name!r}{near}; known: {', '.join(SCENARIO_PRESETS)} "
            "(or give the path of a .toml file)"
        )
    return Path(str(importlib.resources.files("ej_gym").joinpath("scenarios", f"{name}.toml")))
