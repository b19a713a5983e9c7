"""What differs between two scenarios, in words: the check that a controller file claims the task
it is said to claim (``ej-gym verify``).

:func:`scenario_differences` compares the canonical forms (:meth:`Scenario.to_dict`, the form
:meth:`Scenario.fingerprint` hashes) part by part: the obstacles (added, removed, changed), Init,
the Goal, the arm (each parameter), the design recipe, the horizon and period, and every other
field. Two scenarios with equal fingerprints have no differences. The name and the description
are labels, not the task, and are not compared. The torque limits and the uncertainty are what a
file's certificates prove, beyond the task: they differ only where the file's proof does not
cover the reference's (no limits, or a limit above the reference's; a parameter bound below the
reference's), since a certificate that keeps the commanded torque within a limit holds with or
without a motor that saturates there, and one for a box of plants holds for every plant in it.
"""

from __future__ import annotations

from typing import Any

from ej_gym.task.scenario import Scenario

__all__ = ["PARTS", "claim_shortfall", "scenario_differences"]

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
    "uncertainty": "uncertainty",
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


def claim_shortfall(key: str, here: Any, reference: Any) -> str | None:
    """Where a file's ``torque_limits`` or ``uncertainty`` (``to_dict`` values) does not cover the
    reference's, in words, or None when it does (see the module docstring)."""
    if reference is None:
        return None
    if key == "torque_limits":
        if here is None:
            return f"the file proves no torque limits, the task has {_short(reference)}"
        over = [i + 1 for i, (a, b) in enumerate(zip(here, reference, strict=True)) if a > b]
        if over:
            return f"{_short(here)} vs {_short(reference)} (above the task's on links {over})"
        return None
    here = here or {}
    short = [
        f"{k} {_short(here.get(k))} vs {_short(v)}"
        for k, v in sorted(reference.items())
        if any(a < b for a, b in zip(here.get(k, [0.0] * len(v)), v, strict=True))
    ]
    return "; ".join(short) or None


def scenario_differences(scenario: Scenario, reference: Scenario) -> list[tuple[str, str]]:
    """What differs between ``scenario`` (e.g. a controller file's) and ``reference``.

    Returns:
        ``[(part, detail), ...]``, ``part`` a word of :data:`PARTS` (``"obstacles"``, ``"Init"``,
        ``"Goal"``, ``"arm"``, ``"design"``, ...) or another field's name, ``detail`` saying how
        (``"<value here> vs <value in the reference>"``). Empty when the two are the same task
        (equal fingerprints, the name and description aside, or differing only in a claim that
        covers the reference's).
    """
    a, b = scenario.to_dict(), reference.to_dict()
    out: list[tuple[str, str]] = []
    for key in sorted(set(a) | set(b), key=lambda k: list(PARTS).index(k) if k in PARTS else 99):
        if key in _LABELS or a.get(key) == b.get(key):
            continue
        part = PARTS.get(key, key)
        va, vb = a.get(key), b.get(key)
        if key in ("torque_limits", "uncertainty"):
            shortfall = claim_shortfall(key, va, vb)
            if shortfall is not None:
                out.append((part, shortfall))
        elif key == "obstacles":
            details = _obstacle_changes(list(va or []), list(vb or []))
            counts = f"{len(va or [])} obstacles vs {len(vb or [])}"
            out.append((part, counts + (": " + "; ".join(details) if details else "")))
        elif isinstance(va, dict) and isinstance(vb, dict):
            out.append((part, "; ".join(_dict_changes(va, vb))))
        else:
            out.append((part, f"{_short(va)} vs {_short(vb)}"))
    return out
