"""What the single env, the vector env and the SB3 adapter share: their constructor checks, the
start states ``reset`` options ask for, the ``info`` entries of their steps and resets, and
the frames they draw.

Each function works on an :class:`~ej_gym.envs.core.ArmTask` of B arms (the single env is the
B = 1 case), so the three front ends report the same keys with the same values by construction.
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ej_gym.envs import task_kernels as _tk
from ej_gym.envs.arguments import check_task_arguments, real_array
from ej_gym.envs.core import ArmTask
from ej_gym.task.scenario import Scenario, load_scenario

__all__ = [
    "RESET_OPTIONS",
    "StepInfo",
    "check_render_arguments",
    "checked_start_states",
    "episode_success",
    "make_renderer",
    "make_task",
    "requested_state",
    "reset_infos",
    "resolve_scenario",
]

RESET_OPTIONS = ("x0", "q0", "dq0")
"""The keys of a single arm's ``reset`` options."""

_SCENARIO_OVERRIDES = ("n_links", "obstacles", "control_period", "t_max")


def resolve_scenario(
    scenario: str | os.PathLike[str] | Scenario,
    *,
    n_links: int | None = None,
    obstacles: Any = None,
    control_period: float | None = None,
    t_max: float | None = None,
) -> Scenario:
    """A scenario from a preset name, a TOML path (``str`` or ``os.PathLike``) or a
    :class:`Scenario`, with ``make`` overrides (``obstacles=False`` removes every obstacle)."""
    if isinstance(scenario, str | os.PathLike):
        scenario = load_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        raise ValueError(
            f"scenario: must be a preset name, a TOML path or a Scenario, got {type(scenario)!r}"
        )
    if n_links is None and obstacles is None and control_period is None and t_max is None:
        return scenario
    return scenario.with_overrides(
        n_links=n_links, obstacles=obstacles, control_period=control_period, t_max=t_max
    )


def check_render_arguments(
    render_mode: Any, modes: list[str], render_size: Any, trail_length: Any, note: str = ""
) -> None:
    """Raise ``ValueError`` naming the field unless ``render_mode`` is None or one of ``modes``
    (``note`` is added to that message), ``render_size`` an integer >= 1 and ``trail_length``
    an integer >= 0."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode: must be None or one of {modes}{note}, got {render_mode!r}")
    for name, value, least in (("render_size", render_size, 1), ("trail_length", trail_length, 0)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
            raise ValueError(f"{name}: must be an integer >= {least}, got {value!r}")


def make_task(
    num_arms: int, scenario: str | os.PathLike[str] | Scenario, options: Mapping[str, Any]
) -> ArmTask:
    """The :class:`ArmTask` of ``num_arms`` arms an env's keywords ask for: ``options`` holds
    the scenario overrides (``n_links``, ``obstacles``, ``control_period``, ``t_max``) and the
    task's keywords (``simulation``, ``plant_substeps``, ... , ``goal_dwell``), each checked
    and named in its error."""
    overrides = {k: options[k] for k in _SCENARIO_OVERRIDES}
    rest = {k: v for k, v in options.items() if k not in _SCENARIO_OVERRIDES}
    sc = resolve_scenario(scenario, **overrides)
    torque_limits, reward_weights = check_task_arguments(
        sc.n_links,
        plant_substeps=rest["plant_substeps"],
        collision_substeps=rest["collision_substeps"],
        torque_limits=rest["torque_limits"],
        track_torque=rest["track_torque"],
        reward_weights=rest["reward_weights"],
    )
    rest.update(torque_limits=torque_limits, reward_weights=reward_weights)
    return ArmTask(sc, num_arms, **rest)


def checked_start_states(task: ArmTask, x0: np.ndarray, field: str) -> np.ndarray:
    """``xi`` (B, 4N) of the start states ``x0`` (B, 4N), or ``ValueError`` naming ``field``
    when a state's linear coordinates are not finite (an overflow of a huge but finite state:
    the arm cannot start there)."""
    xi = task.arm.xi(x0)
    if not np.all(np.isfinite(xi)):
        raise ValueError(
            f"{field}: its linear coordinates xi = (q, dq, ddq, dddq) overflow (not finite); "
            "the state is too large to start from"
        )
    return xi


def requested_state(task: ArmTask, options: Any) -> np.ndarray | None:
    """The start state (4N,) a single arm's ``reset`` ``options`` ask for, checked, or None to
    draw one from Init.

    Raises:
        ValueError: ``"reset options: <key> ..."``: not a dict, an unknown key, ``x0`` with
            ``q0``, ``dq0`` without ``q0``, entries that are not finite real numbers of the
            arm's shape, or a start state that is not finite (such as ``q0`` of 1e308, whose
            absolute angles overflow), naming ``options["q0"]`` (and ``dq0``) or ``options["x0"]``.
    """
    scenario = task.scenario
    n = scenario.n_links
    if options is None:
        return None
    if not isinstance(options, Mapping):
        raise ValueError(
            f"options: must be a dict with keys among {sorted(RESET_OPTIONS)} or None, got "
            f"{type(options).__name__} {options!r}"
        )
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(
            f"reset options: unknown key(s) {sorted(unknown)}; known {sorted(RESET_OPTIONS)}"
        )
    if "x0" in options:
        if "q0" in options or "dq0" in options:
            raise ValueError("reset options: give either x0 or q0 (and dq0), not both")
        x0 = real_array(options["x0"], "reset options: x0")
        if x0.shape != (4 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"reset options: x0 must be a finite ({4 * n},) state")
        checked_start_states(task, x0[None, :], 'reset options: options["x0"]')
        return x0
    if "q0" in options:
        q0 = real_array(options["q0"], "reset options: q0")
        dq0 = options.get("dq0")
        if q0.shape != (n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"reset options: q0 must be finite joint angles of shape ({n},)")
        if dq0 is not None:
            dq0 = real_array(dq0, "reset options: dq0")
            if dq0.shape != (n,) or not np.all(np.isfinite(dq0)):
                raise ValueError(f"reset options: dq0 must be finite, shape ({n},)")
        named = 'options["q0"]' if dq0 is None else 'options["q0"] and options["dq0"]'
        with np.errstate(all="ignore"):  # an overflow is reported below, naming the option
            x0 = scenario.initial_state(q0, dq0)
        if not np.all(np.isfinite(x0)):
            raise ValueError(
                f"reset options: {named}: the start state they give is not finite (the absolute "
                f"angles or the motor angles overflow); got q0 = {q0.tolist()}"
            )
        checked_start_states(task, x0[None, :], f"reset options: {named}")
        return x0
    if "dq0" in options:
        raise ValueError("reset options: dq0 needs q0")
    return None


def reset_infos(task: ArmTask, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The reset ``info`` entries of arms ``rows``, one array (len(rows),) per key:
    ``collision``, ``in_goal``, ``min_clearance``."""
    return {
        "collision": task.collision[rows].copy(),
        "in_goal": task.margin[rows] >= 0.0,
        "min_clearance": task.clear[rows].min(axis=1),
    }


def episode_success(task: ArmTask) -> np.ndarray:
    """(B,) bool: whether each arm's last step ended its episode in the Goal (terminated there,
    without collision; with ``goal_dwell`` once settled): ``info["is_success"]`` at an
    episode's end. False for every other episode end (collision, ``t_max``, numerical
    failure)."""
    flags = task.flags
    return flags[:, _tk.F_TERMINATED] & flags[:, _tk.F_IN_GOAL] & ~flags[:, _tk.F_COLLISION]


class StepInfo:
    """The per-arm ``info`` dicts of a step (the single env's keys, Python types), built from
    one list per column.

    Keys: ``collision``, ``in_goal``, ``min_clearance``, ``peak_torque``, ``numerical_failure``,
    ``v``, ``reward_progress``, ``reward_success``, ``reward_collision``, ``reward_action``;
    ``is_success`` on an arm's last step of an episode (:func:`episode_success`).
    """

    @staticmethod
    def row(
        task: ArmTask, stats: np.ndarray, v: np.ndarray, failure: np.ndarray, i: int
    ) -> dict[str, Any]:
        """Arm ``i``'s dict alone (the single env's step: one row, no column lists)."""
        row = stats[i].tolist()
        flags = task.flags[i]
        terminated, truncated, collision, in_goal = flags.tolist()
        info = {
            "collision": collision,
            "in_goal": in_goal,
            "min_clearance": row[_tk.S_MIN_CLEARANCE],
            "peak_torque": row[_tk.S_PEAK_TORQUE],
            "numerical_failure": bool(failure[i]),
            "v": v[i].copy(),
            "reward_progress": row[_tk.S_PROGRESS],
            "reward_success": row[_tk.S_SUCCESS],
            "reward_collision": row[_tk.S_COLLISION_PENALTY],
            "reward_action": row[_tk.S_ACTION_PENALTY],
        }
        if terminated or truncated:
            info["is_success"] = bool(terminated and in_goal and not collision)
        return info

    @staticmethod
    def rows(
        task: ArmTask, stats: np.ndarray, v: np.ndarray, failure: np.ndarray, extra: Any = None
    ) -> list[dict[str, Any]]:
        """One dict per arm; ``extra`` (a key and a (B,) list) is added to every dict."""
        flags = task.flags
        columns = [
            flags[:, _tk.F_COLLISION].tolist(),
            flags[:, _tk.F_IN_GOAL].tolist(),
            stats[:, _tk.S_MIN_CLEARANCE].tolist(),
            stats[:, _tk.S_PEAK_TORQUE].tolist(),
            failure.tolist(),
            list(v.copy()),
            stats[:, _tk.S_PROGRESS].tolist(),
            stats[:, _tk.S_SUCCESS].tolist(),
            stats[:, _tk.S_COLLISION_PENALTY].tolist(),
            stats[:, _tk.S_ACTION_PENALTY].tolist(),
        ]
        if extra is None:
            infos = [
                {
                    "collision": c, "in_goal": g, "min_clearance": m, "peak_torque": p,
                    "numerical_failure": nf, "v": vi, "reward_progress": rp,
                    "reward_success": rs, "reward_collision": rc, "reward_action": ra,
                }
                for c, g, m, p, nf, vi, rp, rs, rc, ra in zip(*columns, strict=True)
            ]  # fmt: skip
        else:
            key, values = extra
            infos = [
                {
                    "collision": c, "in_goal": g, "min_clearance": m, "peak_torque": p,
                    "numerical_failure": nf, "v": vi, "reward_progress": rp,
                    "reward_success": rs, "reward_collision": rc, "reward_action": ra, key: e,
                }
                for c, g, m, p, nf, vi, rp, rs, rc, ra, e in zip(*columns, values, strict=True)
            ]  # fmt: skip
        ended = flags[:, _tk.F_TERMINATED] | flags[:, _tk.F_TRUNCATED]
        if ended.any():
            success = episode_success(task)
            for i in np.flatnonzero(ended).tolist():
                infos[i]["is_success"] = bool(success[i])
        return infos


def make_renderer(scenario: Scenario, size: int, render_mode: str, fps: float | None = None) -> Any:
    """An :class:`~ej_gym.envs.rendering.ArmRenderer` of ``size`` x ``size`` pixels (imported
    here: pygame is loaded only by an env that renders)."""
    from ej_gym.envs.rendering import ArmRenderer

    kwargs: dict[str, Any] = {} if fps is None else {"fps": fps}
    return ArmRenderer(scenario, width=size, height=size, render_mode=render_mode, **kwargs)
