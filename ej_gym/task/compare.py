"""What differs between two scenarios, in words: the check that a controller file claims the task
it is said to claim (``ej-gym verify``).

:func:`scenario_differences` compares the canonical forms (:meth:`Scenario.to_dict`, the form
:meth:`Scenario.fingerprint` hashes) part by part: the obstacles (added, removed, changed), Init,
the Goal, the arm (each parameter), the design recipe, the horizon and period, and every other
field. Two scenarios with equal fingerprints have no differences; any difference changes the
fingerprint. The name and the description are labels, not the task, and are not compared.
"""

from __future__ import annotations

from typing import Any

from ej_gym.task.scenario import Scenario

__all__ = ["PARTS", "scenario_differences"]

PARTS: dict[str, str] = {
    "obstacles": "obstacles",
    "init": "Init",
    "goal": "Goal",
    "arm": "arm",
    "design_spec": "design",
    "link_half_widths": "link half-widths",
    "t_max": "t_max",
    "control_period": "control period",
    "action_scale": "action scale",
    "max_joint_speed": "speed limits",
    "max_joint_acceleration": "acceleration limits",
    "torque_limits": "torque limits",
}
"""The parts compared, by ``to_dict`` key, with the word a message uses for each."""

_LABELS = ("name", "description")


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _dict_changes(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    keys = sorted(set(a) | set(b))
    return [f"{k}: {_short(a.get(k))} vs {_short(b.get(k))}" for k in keys if a.get(k) != b.get(k)]


def _obstacle_changes(a: list[Any], b: list[Any]) -> list[str]:
    out = []
    for i in range(max(len(a), len(b))):
        if i >= len(a):
            out.append(f"obstacles[{i}] {_short(b[i])} only in the reference")
        elif i >= len(b):
            out.append(f"obstacles[{i}] {_short(a[i])} only in the file")
        elif a[i] != b[i]:
            out.append(f"obstacles[{i}]: {_short(a[i])} vs {_short(b[i])}")
    return out


def scenario_differences(scenario: Scenario, reference: Scenario) -> list[tuple[str, str]]:
    """What differs between ``scenario`` (e.g. a controller file's) and ``reference``.

    Returns:
        ``[(part, detail), ...]``, ``part`` a word of :data:`PARTS` (``"obstacles"``, ``"Init"``,
        ``"Goal"``, ``"arm"``, ``"design"``, ...) or another field's name, ``detail`` saying how
        (``"<value here> vs <value in the reference>"``). Empty when the two are the same task
        (equal fingerprints, the name and description aside).
    """
    a, b = scenario.to_dict(), reference.to_dict()
    out: list[tuple[str, str]] = []
    for key in sorted(set(a) | set(b), key=lambda k: list(PARTS).index(k) if k in PARTS else 99):
        if key in _LABELS or a.get(key) == b.get(key):
            continue
        part = PARTS.get(key, key)
        va, vb = a.get(key), b.get(key)
        if key == "obstacles":
            details = _obstacle_changes(list(va or []), list(vb or []))
            counts = f"{len(va or [])} obstacles vs {len(vb or [])}"
            out.append((part, counts + (": " + "; ".join(details) if details else "")))
        elif isinstance(va, dict) and isinstance(vb, dict):
            out.append((part, "; ".join(_dict_changes(va, vb))))
        else:
            out.append((part, f"{_short(va)} vs {_short(vb)}"))
    return out
