"""Scenarios: the arm, its obstacles, ``Init``, ``Goal``, the horizon, the control period, the
linear design and the action scaling, loaded from TOML presets or built in Python.

A :class:`Scenario` is a frozen, validated bundle. Every error is a :class:`ScenarioError` (a
``ValueError``) whose message reads ``"<file or 'Scenario'>: <dotted.field>: <reason>"``, e.g.
``"paper-5r.toml: init.q_low: has 4 entries but the arm has 5 links"``. An unknown field anywhere
(top level or nested) is an error, so a typo never falls back to a default silently; every
missing required field is reported in one error (``"x.toml: name, goal.radius: missing"``).

A scenario that is legal but cannot work as meant is loaded with a :class:`ScenarioWarning`
(a ``UserWarning``; filter it, or turn it into an error with ``warnings.simplefilter("error",
ScenarioWarning)``), one per problem, with the reason: a goal whose reachable part lies
entirely within the tip link's half-width of the obstacles, Init configurations that collide,
an Init of zero volume, a ``t_max`` that is not a whole number of control periods.

TOML layout (the keys are the dataclass fields; ``[design_spec]`` holds the method, ``alpha`` and
the method's options; per-link arrays may be given as one number for every link). Only ``name``,
``[arm]``, ``[init]`` and ``[goal]`` are required; the other fields have the defaults shown
(``docs/scenarios.md`` describes every field)::

    name = "paper-5r"
    description = "..."             # default ""
    t_max = 8.0                      # s, default 8.0
    control_period = 0.02            # s, default 0.02
    link_half_widths = [0.04, ...]   # m, (N,), default 0.06 x each link's length
    action_scale = 4000.0            # rad/s^4 of v per unit action, (N,), default 4000
    max_joint_speed = 1.5            # rad/s, (N,), default 1.5
    max_joint_acceleration = 3.0     # rad/s^2, (N,), default 3.0
    # torque_limits = [...]          # N m, (N,), default none (unlimited)

    [arm]                            # a preset, optionally with fields replaced ...
    preset = "paper-5r"              # ... or every ArmParameters field explicitly

    [init]                           # rad; dq_low / dq_high (rad/s) optional
    q_low = [...]
    q_high = [...]

    [goal]                           # "disk" | "polygon" (end-effector, m) | "joint_box" (rad)
    type = "disk"
    center = [-0.94, 0.342]
    radius = 0.12

    [design_spec]                    # LinearDesign.sdp / .lqr / .place and their options;
    method = "sdp"                   # default method "sdp", alpha 0.5, the method's own
    alpha = 0.5                      # defaults for the options (sdp: gain_bound 10)
    gain_bound = 10.0

    [[obstacles]]                    # "circle" | "polygon" | "segment" (pymunk static shapes);
    type = "circle"                  # default none
    center = [0.804, 0.675]
    radius = 0.17

Presets (``ej_gym/scenarios/<name>.toml``; :data:`SCENARIO_PRESETS`) share one workspace, sized to
the 1.5 m reach of every preset arm (base at the origin, angles from +x):

- five obstacles on a ring of radii about 0.9 ... 1.5 m: a circle at 40 deg, a polygon post at
  82 deg, a capsule (segment of radius 0.05 m) at 122 deg, polygon posts at -65 deg and 205 deg.
  A curled arm (every point within 0.9 m of the base) passes under them; an extended arm sweeping
  round hits them.
- Goal: an end-effector disk of radius 0.12 m centred 1.0 m from the base at 160 deg.
- Init: a box of rest configurations around the constant-curvature arc leaving the base at
  ``phi0 = -0.9`` rad with curvature ``kappa = 0.8`` rad/m (link k points along
  ``phi0 + kappa s_k``, ``s_k`` the arc length of its midpoint), every configuration of the box
  at least 5 cm clear of every obstacle (measured on 10^6 samples, corners included). The box is
  widest at the distal joints, whose motion moves little of the arm.
- Dynamics and control, the same for all: ``design_spec`` SDP with ``alpha = 0.5`` 1/s and pole
  radius 10 rad/s (K = [-583.6, -1047.5, -116.3, -11.4], P_11 = 1.186), ``control_period = 0.02`` s,
  ``t_max = 8`` s (400 periods), ``max_joint_speed = 1.5`` rad/s, ``max_joint_acceleration = 3``
  rad/s^2, ``action_scale = 4000`` rad/s^4, no torque limits.

Why these numbers:

- Straight-line collision: interpolating every joint linearly from the Init centre to a goal
  configuration collides, for each preset (tested on the arc configuration ``phi0 = 1.2``,
  ``kappa = 2.1`` whose tip is in the goal, and for paper-5r on the 452 collision-free goal
  configurations among 10^5 random ones, all colliding). A collision-free path exists: the
  piecewise-linear path through the arcs ``(phi0, kappa)`` = (-0.9, 0.8), (-1.35, 2.6),
  (-1.2, 2.65), (0.3, 2.55), (1.2, 2.1) (curl, turn, uncurl into the goal) is free for every
  preset (tested).
- ``t_max``: that path, run as rest-to-rest smootherstep segments within the speed and acceleration
  limits, takes 5.2 ... 6.1 s (tested below 8 s).
- ``action_scale``: at rest the feedback holds ``v = -K_0 q``, and a motion adds ``-K_1 q' - K_2 q''
  - K_3 q''' + q''''``; ``|K_0| pi + |K_1| 1.5 + |K_2| 3 = 3754`` rad/s^4 covers every joint angle
  in ``[-pi, pi]`` at the speed and acceleration limits, rounded up to 4000 for the jerk and snap
  terms. The witness path's signal peaks at 1700 ... 2210 rad/s^4 (tested to stay below).
- The Init box is large enough that one demonstration started at its centre certifies at most a
  quarter of it. The certificate of docs/theory.md#rollout-certificate bounds the displacement of
  link k by
  ``sum_{j<=k} rho_jk |dq_j|`` (``rho_jk = l_j + ... + l_k``) with ``|dq_j| <= g_j psi_j``; over a
  ball ``psi <= delta`` the largest such bound is ``delta ||(rho_jk g_j)_j||_2`` (Cauchy-Schwarz),
  and at t = 0 it must stay below link k's clearance. So no demonstration from the rest state at
  ``q`` is certified beyond :meth:`Scenario.lever_radius_bound` ``= min_k c_k(q) / ||(rho_jk
  g_j)_j||``, and such a ball meets the rest slice in the ellipsoid ``sum_i P_i11 dq_i^2 <=
  delta^2``. :meth:`Scenario.ball_fraction_bound` is that ellipsoid's volume over the box's. At
  the Init centre (tested <= 1/4): paper-5r 0.115, planar-2r 0.165, planar-3r 0.146, planar-10r
  0.102, planar-20r 0.099. Two limits of this figure: it holds for demonstrations from the
  centre (over the whole box the same bound reaches, at the configurations farthest from the
  obstacles, about 0.47 for 2r, 0.63 for 3r, 1.1 for 5r, 4 for 10r and 60 for 20r, sampled), and
  for the lever-arm certificate (one that used the true distance to the nearest colliding state
  could do better: in a collision-free box that distance exceeds the inscribed ball's radius,
  and for a cube that ball already fills 0.79 of it in 2 joints and 0.52 in 3).

Preset specifics: ``paper-5r`` uses arm preset ``paper-5r`` (tapered links 0.40 ... 0.20 m) with
half-widths 0.04 ... 0.02 m and Init half-widths 0.15, 0.2, 0.25, 0.3, 0.4 rad; ``planar-Nr``
(N = 2, 3, 10, 20) use arm preset ``planar-Nr`` (N equal links) with half-widths 0.03 m and Init
half-widths from the same profile scaled by 5/N, then to 85 % of the largest collision-free box.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.resources
import json
import math
import numbers
import os
import re
import sys
import tomllib
import types
import warnings
from collections.abc import Mapping, Sequence
from contextvars import ContextVar
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ej_gym.model.dynamics import ElasticArm, joint_positions
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ARM_PRESETS, ArmParameters, arm_preset, uniform_arm
from ej_gym.task import scenario_bounds
from ej_gym.task.geometry import (
    Circle,
    DiskRegion,
    ObstacleWorld,
    Polygon,
    PolygonRegion,
    Segment,
)
from ej_gym.task.scenario_resample import resample_configuration, resample_per_link
from ej_gym.task.scenario_toml import toml_dumps

_toml_dumps = toml_dumps  # the name before the writer had its own module

if TYPE_CHECKING:
    from ej_gym.task.arrays import TaskArrays

__all__ = [
    "DESIGN_OPTIONS",
    "SCENARIO_PRESETS",
    "DesignSpec",
    "Goal",
    "InitSample",
    "InitSet",
    "JointBoxGoal",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "load_scenario",
    "scenario_preset_path",
]

SCENARIO_PRESETS: tuple[str, ...] = (
    "paper-5r",
    "planar-2r",
    "planar-3r",
    "planar-10r",
    "planar-20r",
)
"""Names of the shipped presets (files ``ej_gym/scenarios/<name>.toml``)."""


# ---------------------------------------------------------------------------------------------
# errors and validation helpers
# ---------------------------------------------------------------------------------------------


class ScenarioError(ValueError):
    """A validation error: ``"<source>: <field>: <reason>"``.

    Attributes:
        source: the file, or the class that was constructed (``"Scenario"``, ``"InitSet"``, ...).
        field: the dotted field path (``"init.q_low"``, ``"obstacles[2].radius"``), or ``None``
            for an error about the whole file (malformed TOML).
        reason: what is wrong.
    """

    def __init__(self, source: str, field: str | None, reason: str) -> None:
        self.source = str(source)
        self.field = field
        self.reason = str(reason)
        where = f"{self.source}: {field}: " if field else f"{self.source}: "
        super().__init__(where + self.reason)

    def __reduce__(self) -> tuple[Any, ...]:
        return (ScenarioError, (self.source, self.field, self.reason))

    def with_source(self, source: str) -> ScenarioError:
        """The same error reported against another source (a file name)."""
        return ScenarioError(source, self.field, self.reason)

    def nested(self, source: str, prefix: str) -> ScenarioError:
        """The error of a nested object, reported as ``source: prefix.field: reason`` (each of
        several comma-separated fields prefixed)."""
        if not self.field:
            return ScenarioError(source, prefix, self.reason)
        parts = [
            prefix + part if part.startswith("[") else f"{prefix}.{part}"
            for part in self.field.split(", ")
        ]
        return ScenarioError(source, ", ".join(parts), self.reason)


class ScenarioWarning(UserWarning):
    """A scenario that is legal but cannot work as meant, warned once per problem at load.

    The message reads like a :class:`ScenarioError`'s, ``"<source>: <field>: <reason>"``. Filter
    it like any warning, or make it an error::

        warnings.simplefilter("error", ScenarioWarning)   # load_scenario now raises it
    """


MAX_CONTROL_STEPS = 10**7
"""The most control periods ``t_max / control_period`` a scenario may have (more is an error)."""

DEFAULT_T_MAX = 8.0
"""Default horizon ``t_max``, s (400 control periods of the default length)."""
DEFAULT_CONTROL_PERIOD = 0.02
"""Default ``control_period``, s."""
DEFAULT_ACTION_SCALE = 4000.0
"""Default ``action_scale``, rad/s^4: covers ``|K_0| pi + |K_1| 1.5 + |K_2| 3 = 3754`` rad/s^4
for the default design (SDP, ``alpha = 0.5``, gain bound 10) at the default speed and
acceleration limits, with room for the jerk and snap terms."""
DEFAULT_MAX_JOINT_SPEED = 1.5
"""Default ``max_joint_speed``, rad/s."""
DEFAULT_MAX_JOINT_ACCELERATION = 3.0
"""Default ``max_joint_acceleration``, rad/s^2."""
DEFAULT_HALF_WIDTH_RATIO = 0.06
"""Default ``link_half_widths`` as a fraction of each link's length (0.03 m for a 0.5 m link)."""

INIT_CHECK_SAMPLES = 1000
"""Uniform Init samples (seed 0) tested for collisions at load, besides the corners."""
INIT_CHECK_CORNERS = 1024
"""The most Init box corners tested at load (all of them up to 10 joints, else a seeded subset)."""

# The source (file name) a scenario is being loaded from, for its warnings.
_LOAD_SOURCE: ContextVar[str] = ContextVar("ej_gym_scenario_source", default="Scenario")


# Messages of the geometry and parameter classes start with "Class.field: ".
_FOREIGN_FIELD = re.compile(
    r"^(?:ArmParameters|Circle|Polygon|Segment|DiskRegion|PolygonRegion)\.(\w+): (.*)$", re.S
)


def _foreign(source: str, prefix: str, exc: Exception) -> ScenarioError:
    """Re-report a ValueError of ArmParameters or a geometry class under ``prefix``."""
    match = _FOREIGN_FIELD.match(str(exc))
    if match:
        return ScenarioError(source, f"{prefix}.{match.group(1)}", match.group(2))
    return ScenarioError(source, prefix, str(exc))


def _check_keys(
    data: Any,
    source: str,
    field: str,
    required: Sequence[str],
    optional: Sequence[str] = (),
    missing: list[str] | None = None,
) -> None:
    """Raise on a non-table or an unknown key; missing required keys are raised together, or
    appended to ``missing`` when it is given (so that a caller reports every one at once)."""
    if not isinstance(data, Mapping):
        raise ScenarioError(source, field, f"expected a table, got {type(data).__name__}")
    known = {*required, *optional}
    for key in data:
        if key not in known:
            raise ScenarioError(
                source,
                f"{field}.{key}" if field else str(key),
                f"unknown field; known: {', '.join(sorted(known))}",
            )
    absent = [f"{field}.{key}" if field else key for key in required if key not in data]
    if missing is not None:
        missing.extend(absent)
    elif absent:
        raise ScenarioError(source, ", ".join(absent), "missing")


def _number(value: Any, source: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ScenarioError(source, field, f"must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(source, field, f"must be finite, got {x}")
    return x


def _vector(
    value: Any,
    source: str,
    field: str,
    n: int | None = None,
    *,
    sign: str | None = None,
    broadcast: bool = False,
) -> np.ndarray:
    """A read-only finite float vector; ``sign`` is ``"positive"``, ``"nonnegative"`` or None."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "iuf":
            raise TypeError(f"entries of type {raw.dtype}")
        arr = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(source, field, f"not a numeric array ({exc})") from None
    if arr.ndim == 0 and broadcast and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim != 1:
        raise ScenarioError(source, field, f"must be a 1-D array, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ScenarioError(source, field, f"has {arr.shape[0]} entries but the arm has {n} links")
    if arr.shape[0] == 0:
        raise ScenarioError(source, field, "must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(source, field, f"every entry must be finite, got {arr.tolist()}")
    if sign == "positive" and np.any(arr <= 0):
        raise ScenarioError(source, field, f"every entry must be > 0, got {arr.tolist()}")
    if sign == "nonnegative" and np.any(arr < 0):
        raise ScenarioError(source, field, f"every entry must be >= 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _points(q: Any, n: int, owner: str) -> np.ndarray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != n:
        raise ValueError(f"{owner}: q must have shape (..., {n}), got {arr.shape}")
    return arr


def _arrays_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and np.array_equal(a, b)
        )
    return a == b


# ---------------------------------------------------------------------------------------------
# Init
# ---------------------------------------------------------------------------------------------


class InitSample(NamedTuple):
    """Initial joint angles ``q`` (rad) and velocities ``dq`` (rad/s), each ``(..., N)``."""

    q: np.ndarray
    dq: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class InitSet:
    """``Init``: a box of rest configurations in joint space, optionally with a velocity box.

    The initial state for joint angles ``q`` is the static balance (motor angles from
    :meth:`ElasticArm.rest_state`); with a velocity box the joints may also start moving
    (:meth:`Scenario.initial_state`).

    Attributes:
        q_low, q_high: (N,) joint-angle bounds, rad, finite, ``q_low <= q_high`` (equal bounds
            fix a joint).
        dq_low, dq_high: (N,) joint-velocity bounds, rad/s, or both ``None`` (start at rest).

    Raises:
        ScenarioError: naming the field and the reason.
    """

    q_low: np.ndarray
    q_high: np.ndarray
    dq_low: np.ndarray | None = None
    dq_high: np.ndarray | None = None

    def __post_init__(self) -> None:
        src = "InitSet"
        lo = _vector(self.q_low, src, "q_low")
        hi = _vector(self.q_high, src, "q_high")
        if hi.shape != lo.shape:
            raise ScenarioError(
                src, "q_high", f"has {hi.shape[0]} entries but q_low has {lo.shape[0]}"
            )
        if np.any(lo > hi):
            i = int(np.argmax(lo > hi))
            raise ScenarioError(src, "q_low", f"exceeds q_high at joint {i} ({lo[i]} > {hi[i]})")
        object.__setattr__(self, "q_low", lo)
        object.__setattr__(self, "q_high", hi)
        if (self.dq_low is None) != (self.dq_high is None):
            missing = "dq_high" if self.dq_high is None else "dq_low"
            raise ScenarioError(src, missing, "dq_low and dq_high must be given together")
        if self.dq_low is not None:
            dlo = _vector(self.dq_low, src, "dq_low", lo.shape[0])
            dhi = _vector(self.dq_high, src, "dq_high", lo.shape[0])
            if np.any(dlo > dhi):
                i = int(np.argmax(dlo > dhi))
                raise ScenarioError(
                    src, "dq_low", f"exceeds dq_high at joint {i} ({dlo[i]} > {dhi[i]})"
                )
            object.__setattr__(self, "dq_low", dlo)
            object.__setattr__(self, "dq_high", dhi)

    @property
    def n_joints(self) -> int:
        """N."""
        return int(self.q_low.shape[0])

    @property
    def has_velocity(self) -> bool:
        """Whether the joints may start moving (a velocity box is given)."""
        return self.dq_low is not None

    @property
    def center(self) -> np.ndarray:
        """Centre of the joint box, (N,), rad."""
        return 0.5 * (self.q_low + self.q_high)

    @property
    def half_widths(self) -> np.ndarray:
        """Half the side lengths of the joint box, (N,), rad."""
        return 0.5 * (self.q_high - self.q_low)

    @property
    def volume(self) -> float:
        """Volume of the joint box, rad^N (the velocity box is not included)."""
        return float(np.prod(self.q_high - self.q_low))

    def contains(self, q: Any, dq: Any = None) -> np.ndarray:
        """Whether ``(q, dq)`` lies in Init (closed box), shape ``(...)``.

        Args:
            q: (..., N) joint angles, rad.
            dq: (..., N) joint velocities, rad/s; ``None`` means at rest (then, with a velocity
                box, zero must lie in it).
        """
        q = _points(q, self.n_joints, "InitSet.contains")
        inside = np.all((q >= self.q_low) & (q <= self.q_high), axis=-1)
        dqa = np.zeros_like(q) if dq is None else _points(dq, self.n_joints, "InitSet.contains")
        if self.has_velocity:
            assert self.dq_low is not None and self.dq_high is not None
            ok = np.all((dqa >= self.dq_low) & (dqa <= self.dq_high), axis=-1)
        else:
            ok = np.all(dqa == 0.0, axis=-1)
        return inside & ok

    def sample(self, rng: Any = None, size: int | tuple[int, ...] | None = None) -> InitSample:
        """Uniform samples of Init.

        Args:
            rng: a ``numpy.random.Generator`` (or a seed for ``numpy.random.default_rng``).
            size: number (or shape) of samples; ``None`` for one sample of shape (N,).

        Returns:
            :class:`InitSample` ``(q, dq)``, each ``(*size, N)``; ``dq`` is zero without a
            velocity box.
        """
        gen = np.random.default_rng(rng)
        shape = () if size is None else ((size,) if isinstance(size, int) else tuple(size))
        q = gen.uniform(self.q_low, self.q_high, size=(*shape, self.n_joints))
        if self.has_velocity:
            assert self.dq_low is not None and self.dq_high is not None
            dq = gen.uniform(self.dq_low, self.dq_high, size=(*shape, self.n_joints))
        else:
            dq = np.zeros_like(q)
        return InitSample(q=q, dq=dq)

    def to_dict(self) -> dict[str, Any]:
        """Plain lists; the velocity bounds only when given."""
        out: dict[str, Any] = {"q_low": self.q_low.tolist(), "q_high": self.q_high.tolist()}
        if self.has_velocity:
            assert self.dq_low is not None and self.dq_high is not None
            out["dq_low"] = self.dq_low.tolist()
            out["dq_high"] = self.dq_high.tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InitSet:
        """Inverse of :meth:`to_dict`; an unknown key is an error."""
        _check_keys(data, "InitSet", "", ("q_low", "q_high"), ("dq_low", "dq_high"))
        return cls(**data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InitSet):
            return NotImplemented
        return all(
            _arrays_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))


# ---------------------------------------------------------------------------------------------
# Goal
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class JointBoxGoal:
    """A goal given as a box in joint space (closed).

    Attributes:
        q_low, q_high: (N,) bounds, rad, finite, ``q_low < q_high`` (a goal needs an interior).
    """

    q_low: np.ndarray
    q_high: np.ndarray

    def __post_init__(self) -> None:
        src = "JointBoxGoal"
        lo = _vector(self.q_low, src, "q_low")
        hi = _vector(self.q_high, src, "q_high")
        if hi.shape != lo.shape:
            raise ScenarioError(
                src, "q_high", f"has {hi.shape[0]} entries but q_low has {lo.shape[0]}"
            )
        if np.any(lo >= hi):
            i = int(np.argmax(lo >= hi))
            raise ScenarioError(
                src, "q_low", f"must be < q_high at every joint (joint {i}: {lo[i]} >= {hi[i]})"
            )
        object.__setattr__(self, "q_low", lo)
        object.__setattr__(self, "q_high", hi)

    @property
    def n_joints(self) -> int:
        """N."""
        return int(self.q_low.shape[0])

    @property
    def center(self) -> np.ndarray:
        """Centre of the box, (N,), rad."""
        return 0.5 * (self.q_low + self.q_high)

    def margin(self, q: Any) -> np.ndarray:
        """``min_i min(q_i - q_low_i, q_high_i - q_i)``, rad, shape ``(...)``.

        The exact signed max-norm distance to the box boundary: positive inside (distance to the
        nearest face), 0 on the boundary, minus the max-norm distance to the box outside.
        """
        q = _points(q, self.n_joints, "JointBoxGoal.margin")
        return np.minimum(q - self.q_low, self.q_high - q).min(axis=-1)

    def contains(self, q: Any) -> np.ndarray:
        """Whether each configuration lies in the closed box, shape ``(...)``."""
        return self.margin(q) >= 0.0

    def to_dict(self) -> dict[str, Any]:
        """``{"type": "joint_box", "q_low": [...], "q_high": [...]}``."""
        return {"type": "joint_box", "q_low": self.q_low.tolist(), "q_high": self.q_high.tolist()}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, JointBoxGoal):
            return NotImplemented
        return np.array_equal(self.q_low, other.q_low) and np.array_equal(self.q_high, other.q_high)

    def __hash__(self) -> int:
        return hash((self.q_low.tobytes(), self.q_high.tobytes()))


Goal = DiskRegion | PolygonRegion | JointBoxGoal
"""A workspace region for the end-effector (m) or a joint-space box (rad)."""

_GOAL_KEYS: dict[str, tuple[type, tuple[str, ...]]] = {
    "disk": (DiskRegion, ("center", "radius")),
    "polygon": (PolygonRegion, ("vertices",)),
    "joint_box": (JointBoxGoal, ("q_low", "q_high")),
}

_OBSTACLE_KEYS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    "circle": (Circle, ("center", "radius"), ()),
    "polygon": (Polygon, ("vertices",), ()),
    "segment": (Segment, ("a", "b"), ("radius",)),
}


def _typed_from_dict(
    data: Any, source: str, field: str, table: Mapping[str, tuple], what: str
) -> Any:
    if not isinstance(data, Mapping):
        raise ScenarioError(source, field, f"expected a table, got {type(data).__name__}")
    if "type" not in data:
        raise ScenarioError(source, f"{field}.type", f"missing (one of {', '.join(table)})")
    kind = data["type"]
    if kind not in table:
        raise ScenarioError(
            source, f"{field}.type", f"unknown {what} type {kind!r}; known: {', '.join(table)}"
        )
    cls, required, *rest = table[kind]
    optional = rest[0] if rest else ()
    _check_keys(data, source, field, ("type", *required), optional)
    kwargs = {k: v for k, v in data.items() if k != "type"}
    try:
        return cls(**kwargs)
    except ScenarioError as exc:
        raise exc.nested(source, field) from None
    except ValueError as exc:
        raise _foreign(source, field, exc) from None


def _goal_from_dict(data: Any, source: str = "Scenario", field: str = "goal") -> Goal:
    return _typed_from_dict(data, source, field, _GOAL_KEYS, "goal")


def _obstacle_from_dict(data: Any, source: str, field: str) -> Circle | Polygon | Segment:
    return _typed_from_dict(data, source, field, _OBSTACLE_KEYS, "obstacle")


# ---------------------------------------------------------------------------------------------
# the linear design
# ---------------------------------------------------------------------------------------------

DESIGN_OPTIONS: dict[str, tuple[str, ...]] = {
    "sdp": ("gain_bound", "margin", "solver"),
    "lqr": ("Q", "R", "lyap_Q"),
    "place": ("lyap_Q", "poles"),
}
"""The design methods of :class:`DesignSpec` and the options each takes."""


def _freeze(value: Any) -> Any:
    """Lists to tuples, recursively (hashable options)."""
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        return _freeze(value.tolist())
    return value


def _thaw(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


def _weight_option(value: Any, source: str, field: str) -> None:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(
            source, field, "must be 4 diagonal entries or a 4x4 array of numbers"
        ) from None
    if arr.shape not in ((4,), (4, 4)) or not np.all(np.isfinite(arr)):
        raise ScenarioError(
            source, field, f"must be 4 finite diagonal entries or a finite 4x4 array, got {value!r}"
        )


def _poles(value: Any, source: str, field: str) -> list[complex]:
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise ScenarioError(source, field, f"must be 4 poles, got {value!r}")
    out = []
    for p in value:
        if isinstance(p, list | tuple) and len(p) == 2:
            re_, im = (_number(x, source, field) for x in p)
            out.append(complex(re_, im))
        else:
            out.append(complex(_number(p, source, field), 0.0))
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class DesignSpec:
    """How to build the :class:`~ej_gym.model.linear.LinearDesign` (identical for every link).

    Attributes:
        method: ``"sdp"`` (:meth:`LinearDesign.sdp`), ``"lqr"`` or ``"place"``.
        alpha: decay rate of the CAF, 1/s, ``>= 0`` (``> 0`` for ``"sdp"``).
        options: the method's keyword arguments: ``sdp``: ``gain_bound`` (rad/s), ``solver``,
            ``margin``; ``lqr``: ``Q`` (4 diagonal entries or 4x4), ``R``, ``lyap_Q``; ``place``:
            ``poles`` (required; 4 numbers or ``[re, im]`` pairs, 1/s), ``lyap_Q``. An unknown
            option is an error.

    Cheap checks (names, types, signs) run at construction; the design itself is built (and
    verified by :class:`LinearDesign`) on :meth:`build`, cached per ``(spec, n_links)``.
    """

    method: str = "sdp"
    alpha: float = 0.5
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        src = "DesignSpec"
        if self.method not in DESIGN_OPTIONS:
            raise ScenarioError(
                src, "method", f"must be one of {', '.join(DESIGN_OPTIONS)}, got {self.method!r}"
            )
        alpha = _number(self.alpha, src, "alpha")
        if alpha < 0 or (self.method == "sdp" and alpha == 0):
            need = "> 0 for method 'sdp'" if self.method == "sdp" else ">= 0"
            raise ScenarioError(src, "alpha", f"must be {need} (1/s), got {alpha}")
        if not isinstance(self.options, Mapping):
            raise ScenarioError(src, "options", f"must be a mapping, got {self.options!r}")
        known = DESIGN_OPTIONS[self.method]
        for key in self.options:
            if key not in known:
                raise ScenarioError(
                    src,
                    str(key),
                    f"unknown option for method {self.method!r}; known: {', '.join(known)}",
                )
        opts = {k: _freeze(self.options[k]) for k in sorted(self.options)}
        if "gain_bound" in opts:
            gb = _number(opts["gain_bound"], src, "gain_bound")
            if gb <= alpha:
                raise ScenarioError(src, "gain_bound", f"must be > alpha = {alpha}, got {gb}")
        if "margin" in opts and not 0 < _number(opts["margin"], src, "margin") <= 1e-3:
            raise ScenarioError(src, "margin", f"must be in (0, 1e-3], got {opts['margin']}")
        if "solver" in opts and not isinstance(opts["solver"], str):
            raise ScenarioError(src, "solver", f"must be a solver name, got {opts['solver']!r}")
        if "R" in opts and _number(opts["R"], src, "R") <= 0:
            raise ScenarioError(src, "R", f"must be > 0, got {opts['R']}")
        for key in ("Q", "lyap_Q"):
            if key in opts:
                _weight_option(opts[key], src, key)
        if self.method == "place":
            if "poles" not in opts:
                raise ScenarioError(src, "poles", "required for method 'place'")
            poles = _poles(opts["poles"], src, "poles")
            if any(p.real >= -alpha for p in poles):
                raise ScenarioError(
                    src, "poles", f"every pole needs real part < -alpha = {-alpha}, got {poles}"
                )
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "options", types.MappingProxyType(opts))

    def build(self, n_links: int) -> LinearDesign:
        """The verified design for ``n_links`` links (cached; LinearDesign is immutable)."""
        return _build_design(self, int(n_links))

    def to_dict(self) -> dict[str, Any]:
        """``{"method": ..., "alpha": ..., <options>}`` (the TOML ``[design_spec]`` table)."""
        out: dict[str, Any] = {"method": self.method, "alpha": self.alpha}
        out.update({k: _thaw(v) for k, v in self.options.items()})
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DesignSpec:
        """Inverse of :meth:`to_dict`; ``method`` defaults to ``"sdp"``, ``alpha`` to 0.5."""
        if not isinstance(data, Mapping):
            raise ScenarioError("DesignSpec", None, f"expected a table, got {data!r}")
        options = {k: v for k, v in data.items() if k not in ("method", "alpha")}
        return cls(method=data.get("method", "sdp"), alpha=data.get("alpha", 0.5), options=options)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DesignSpec):
            return NotImplemented
        return (self.method, self.alpha, dict(self.options)) == (
            other.method,
            other.alpha,
            dict(other.options),
        )

    def __hash__(self) -> int:
        return hash((self.method, self.alpha, tuple(self.options.items())))

    def __reduce__(self) -> tuple[Any, ...]:
        return (DesignSpec, (self.method, self.alpha, dict(self.options)))


@functools.lru_cache(maxsize=64)
def _build_design(spec: DesignSpec, n_links: int) -> LinearDesign:
    opts = dict(spec.options)
    if spec.method == "sdp":
        return LinearDesign.sdp(n_links, alpha=spec.alpha, **opts)
    for key in ("Q", "lyap_Q"):
        if key in opts:
            opts[key] = np.array(opts[key], dtype=np.float64)
    if spec.method == "lqr":
        return LinearDesign.lqr(n_links, alpha=spec.alpha, **opts)
    opts["poles"] = _poles(opts["poles"], "DesignSpec", "poles")
    return LinearDesign.place(n_links, alpha=spec.alpha, **opts)


# ---------------------------------------------------------------------------------------------
# the scenario
# ---------------------------------------------------------------------------------------------

_PER_LINK = ("link_half_widths", "action_scale", "max_joint_speed", "max_joint_acceleration")
_TOP_REQUIRED = ("name", "arm", "init", "goal")
_TOP_OPTIONAL = (
    "description",
    "t_max",
    "control_period",
    *_PER_LINK,
    "torque_limits",
    "design_spec",
    "obstacles",
)
_PLAIN = ("description", "t_max", "control_period", *_PER_LINK, "torque_limits")
_ARM_FIELDS = tuple(f.name for f in dataclasses.fields(ArmParameters))


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class Scenario:
    """A reach-avoid task for a planar elastic-joint arm, validated at construction.

    Attributes:
        name: a non-empty label without control characters (it names files and figures).
        arm: the arm's physical parameters (N links).
        obstacles: the static obstacles (:class:`~ej_gym.task.geometry.Circle`, ``Polygon``,
            ``Segment``), a tuple; may be empty.
        link_half_widths: (N,) half-width of each link's capsule, m, > 0; default (``None``)
            :data:`DEFAULT_HALF_WIDTH_RATIO` times each link's length.
        init: ``Init`` (:class:`InitSet` with N joints).
        goal: ``Goal``: a :class:`~ej_gym.task.geometry.DiskRegion` or ``PolygonRegion`` for the
            end-effector (m), or a :class:`JointBoxGoal` (rad).
        t_max: horizon ``T_max``, s; ``t_max > control_period``; default 8.
        control_period: the period over which ``v`` is held constant, s, > 0; default 0.02.
            At most :data:`MAX_CONTROL_STEPS` periods fit in ``t_max``.
        design_spec: how to build the linear design (:class:`DesignSpec`); default SDP with
            ``alpha = 0.5``.
        action_scale: (N,) physical ``v`` per unit action, rad/s^4, > 0 (an action in ``[-1, 1]``
            maps to ``v = action_scale * action``); default :data:`DEFAULT_ACTION_SCALE`.
        max_joint_speed: (N,) rad/s, > 0, for the planners' time parameterisation; default 1.5.
        max_joint_acceleration: (N,) rad/s^2, > 0, likewise; default 3.
        torque_limits: (N,) N m, > 0, or ``None`` (unlimited, the default).
        description: free text.

    Per-link arrays may be given as one number for every link.

    Cross-field checks: every per-link array has N entries; ``t_max > control_period > 0``
    and ``t_max / control_period <= MAX_CONTROL_STEPS``; the Init centre is collision-free and
    not in the goal; the goal is reachable (a workspace goal meets the annulus ``r_min <= |p| <=
    reach`` the end-effector can reach).

    Warnings (:class:`ScenarioWarning`, legal but cannot work as meant): some Init
    configurations collide (the box's corners and :data:`INIT_CHECK_SAMPLES` uniform samples,
    seed 0, are tested; the message gives the colliding fraction); Init has zero volume; every
    tested point of a workspace goal that the end-effector can reach lies within the tip
    link's half-width of an obstacle (or every tested configuration of a joint-space goal
    collides); ``t_max`` is not a whole number of control periods (episodes are cut to
    :attr:`max_steps`).

    Raises:
        ScenarioError: ``"Scenario: <field>: <reason>"`` (from a file: the file's name instead).
    """

    name: str
    arm: ArmParameters
    obstacles: tuple[Circle | Polygon | Segment, ...] = ()
    link_half_widths: np.ndarray = None  # type: ignore[assignment]
    init: InitSet
    goal: Goal
    t_max: float = DEFAULT_T_MAX
    control_period: float = DEFAULT_CONTROL_PERIOD
    design_spec: DesignSpec = DesignSpec()
    action_scale: np.ndarray = DEFAULT_ACTION_SCALE  # type: ignore[assignment]
    max_joint_speed: np.ndarray = DEFAULT_MAX_JOINT_SPEED  # type: ignore[assignment]
    max_joint_acceleration: np.ndarray = DEFAULT_MAX_JOINT_ACCELERATION  # type: ignore[assignment]
    torque_limits: np.ndarray | None = None
    description: str = ""

    # -- validation ------------------------------------------------------------------------
    def __post_init__(self) -> None:
        src = "Scenario"
        if not isinstance(self.name, str) or not self.name.strip():
            raise ScenarioError(src, "name", f"must be a non-empty string, got {self.name!r}")
        if any(ord(c) < 32 or ord(c) == 127 for c in self.name):
            raise ScenarioError(
                src,
                "name",
                f"must not contain control characters (NUL, newline, ...): {self.name!r}",
            )
        if not isinstance(self.description, str):
            raise ScenarioError(src, "description", "must be a string")
        if not isinstance(self.arm, ArmParameters):
            raise ScenarioError(src, "arm", f"must be ArmParameters, got {type(self.arm).__name__}")
        n = self.arm.n_links
        if isinstance(self.obstacles, str | bytes) or not isinstance(
            self.obstacles, Sequence | tuple
        ):
            raise ScenarioError(src, "obstacles", "must be a sequence of obstacles")
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, Circle | Polygon | Segment):
                raise ScenarioError(
                    src, f"obstacles[{i}]", f"must be a Circle, Polygon or Segment, got {ob!r}"
                )
        object.__setattr__(self, "obstacles", obstacles)
        if self.link_half_widths is None:
            object.__setattr__(
                self, "link_half_widths", DEFAULT_HALF_WIDTH_RATIO * self.arm.link_lengths
            )
        for name in _PER_LINK:
            object.__setattr__(
                self,
                name,
                _vector(getattr(self, name), src, name, n, sign="positive", broadcast=True),
            )
        if self.torque_limits is not None:
            object.__setattr__(
                self,
                "torque_limits",
                _vector(
                    self.torque_limits, src, "torque_limits", n, sign="positive", broadcast=True
                ),
            )
        if not isinstance(self.init, InitSet):
            raise ScenarioError(src, "init", f"must be an InitSet, got {type(self.init).__name__}")
        if self.init.n_joints != n:
            raise ScenarioError(
                src, "init.q_low", f"has {self.init.n_joints} entries but the arm has {n} links"
            )
        if not isinstance(self.goal, DiskRegion | PolygonRegion | JointBoxGoal):
            raise ScenarioError(
                src,
                "goal",
                f"must be a DiskRegion, PolygonRegion or JointBoxGoal, got "
                f"{type(self.goal).__name__}",
            )
        if isinstance(self.goal, JointBoxGoal) and self.goal.n_joints != n:
            raise ScenarioError(
                src, "goal.q_low", f"has {self.goal.n_joints} entries but the arm has {n} links"
            )
        period = _number(self.control_period, src, "control_period")
        if period <= 0:
            raise ScenarioError(src, "control_period", f"must be > 0 (s), got {period}")
        t_max = _number(self.t_max, src, "t_max")
        if t_max <= period:
            raise ScenarioError(
                src, "t_max", f"must exceed control_period = {period} s, got {t_max}"
            )
        if t_max / period > MAX_CONTROL_STEPS:
            raise ScenarioError(
                src,
                "t_max, control_period",
                f"t_max / control_period = {t_max / period:.4g} control periods, more than the "
                f"{MAX_CONTROL_STEPS:.0e} allowed (t_max = {t_max} s, control_period = "
                f"{period} s): shorten t_max or lengthen control_period",
            )
        object.__setattr__(self, "control_period", period)
        object.__setattr__(self, "t_max", t_max)
        if not isinstance(self.design_spec, DesignSpec):
            raise ScenarioError(
                src, "design_spec", f"must be a DesignSpec, got {type(self.design_spec).__name__}"
            )
        self._check_goal_reachable(src)
        self._check_init_center(src)
        source = _LOAD_SOURCE.get()
        for field, reason in self._diagnose():
            _warn(f"{source}: {field}: {reason}")

    def _check_goal_reachable(self, src: str) -> None:
        if isinstance(self.goal, JointBoxGoal):
            return
        lengths = self.arm.link_lengths
        reach = float(lengths.sum())
        r_min = max(0.0, 2.0 * float(lengths.max()) - reach)
        if isinstance(self.goal, DiskRegion):
            dist = float(np.hypot(*self.goal.center))
            nearest, farthest = max(0.0, dist - self.goal.radius), dist + self.goal.radius
        else:
            nearest = max(0.0, -float(self.goal.margin(np.zeros((1, 2)))[0]))
            farthest = float(np.hypot(self.goal.vertices[:, 0], self.goal.vertices[:, 1]).max())
        if nearest >= reach:
            raise ScenarioError(
                src,
                "goal",
                f"unreachable: its nearest point is {nearest:.6g} m from the base, beyond the "
                f"arm's reach of {reach:.6g} m",
            )
        if farthest <= r_min:
            raise ScenarioError(
                src,
                "goal",
                f"unreachable: its farthest point is {farthest:.6g} m from the base, inside the "
                f"{r_min:.6g} m the end-effector cannot come closer than",
            )

    def _check_init_center(self, src: str) -> None:
        center = self.init.center
        clearance = self.link_clearances(center)
        if np.any(clearance <= 0):
            k = int(np.argmin(clearance))
            nearest = self.world.nearest(self.joint_positions(center), self.link_half_widths)
            ob = int(nearest.obstacle[k])
            raise ScenarioError(
                src,
                "init",
                f"the centre configuration {center.tolist()} collides: link {k} meets "
                f"obstacles[{ob}] (clearance {clearance[k]:.4g} m)",
            )
        if bool(self.in_goal(center)):
            raise ScenarioError(
                src, "init", f"the centre configuration {center.tolist()} is already in the goal"
            )

    def _diagnose(self) -> list[tuple[str, str]]:
        """``(field, reason)`` of every legal-but-unworkable property (the class docstring)."""
        out: list[tuple[str, str]] = []
        steps = self.max_steps
        if not math.isclose(steps * self.control_period, self.t_max, rel_tol=1e-9):
            out.append(
                (
                    "t_max",
                    f"{self.t_max} s is not a multiple of control_period = {self.control_period} "
                    f"s: episodes are cut to K = {steps} control periods "
                    f"({steps * self.control_period:.6g} s)",
                )
            )
        init = self.init
        flat = np.flatnonzero(init.q_low == init.q_high)
        if flat.size:
            out.append(
                (
                    "init",
                    f"has zero volume (q_low == q_high at joint(s) {flat.tolist()}): a "
                    "lower-dimensional slice, of volume 0 and infinite ball_fraction_bound; "
                    "certified fractions are fractions of the slice",
                )
            )
        if self.obstacles:
            corners, samples = _box_test_points(init.q_low, init.q_high)
            hit_c = self.in_collision(corners)
            hit_s = self.in_collision(samples)
            if hit_c.any() or hit_s.any():
                q = samples[hit_s][0] if hit_s.any() else corners[hit_c][0]
                out.append(("init", self._init_collision_reason(q, hit_c, hit_s)))
        reason = self._goal_blocked_reason()
        if reason:
            out.append(("goal", reason))
        return out

    def _init_collision_reason(self, q: np.ndarray, hit_c: np.ndarray, hit_s: np.ndarray) -> str:
        clearance = self.link_clearances(q)
        k = int(np.argmin(clearance))
        nearest = self.world.nearest(self.joint_positions(q), self.link_half_widths)
        ob = int(nearest.obstacle[k])
        where = f"e.g. q = {np.round(q, 6).tolist()} (link {k} meets obstacles[{ob}])"
        corners = f"{int(hit_c.sum())} of its {hit_c.size} corners tested"
        if hit_s.any():
            return (
                f"{100.0 * hit_s.mean():.3g} % of its configurations collide ({int(hit_s.sum())} "
                f"of {hit_s.size} uniform samples, seed 0; {corners}); {where}"
            )
        return f"{corners} collide (none of {hit_s.size} uniform samples, seed 0, does); {where}"

    def _goal_blocked_reason(self) -> str | None:
        """Why no tested point of the goal can be reached without a collision, or None."""
        if isinstance(self.goal, JointBoxGoal):
            if not self.obstacles:
                return None
            corners, samples = _box_test_points(self.goal.q_low, self.goal.q_high)
            pts = np.concatenate([corners, samples])
            if not self.in_collision(pts).all():
                return None
            return (
                f"every one of the {len(pts)} configurations of the joint box tested (its "
                f"corners and {len(samples)} uniform samples, seed 0) collides"
            )
        pts = _region_test_points(self.goal)
        lengths = self.arm.link_lengths
        reach = float(lengths.sum())
        r_min = max(0.0, 2.0 * float(lengths.max()) - reach)
        r = np.hypot(pts[:, 0], pts[:, 1])
        reachable = pts[(r >= r_min) & (r <= reach)]
        if len(reachable) == 0:
            return (
                f"none of the {len(pts)} points of it tested lies in the annulus "
                f"{r_min:.6g} m <= |p| <= {reach:.6g} m the end-effector can reach"
            )
        if not self.obstacles:
            return None
        tip = self.n_links - 1
        h = float(self.link_half_widths[tip])
        nearest = self.world.point_nearest(reachable)
        if np.any(nearest.distance > h):
            return None
        blocking = sorted({int(i) for i in nearest.obstacle})
        return (
            f"lies inside the obstacles once the tip link's half-width is counted: every one of "
            f"the {len(reachable)} points of it tested within the end-effector's reach is "
            f"within link_half_widths[{tip}] = {h:.6g} m of obstacles {blocking}, so the last "
            "link collides wherever the end-effector is in the goal"
        )

    # -- derived quantities ----------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """N."""
        return self.arm.n_links

    @property
    def reach(self) -> float:
        """Sum of the link lengths, m."""
        return self.arm.reach

    @property
    def max_steps(self) -> int:
        """Whole control periods within ``t_max``: ``floor(t_max / control_period)``."""
        return math.floor(self.t_max / self.control_period * (1 + 1e-12))

    @functools.cached_property
    def world(self) -> ObstacleWorld:
        """The obstacles as an :class:`~ej_gym.task.geometry.ObstacleWorld` (pymunk static
        shapes)."""
        return ObstacleWorld(self.obstacles)

    @functools.cached_property
    def task_arrays(self) -> TaskArrays:
        """The task packed for the compiled kernels (:class:`~ej_gym.task.arrays.TaskArrays`; built
        once, read-only, shared by the env, the certificate and the planners)."""
        from ej_gym.task.arrays import task_arrays

        return task_arrays(self)

    @functools.cached_property
    def dynamics(self) -> ElasticArm:
        """The arm's dynamics and feedback linearization."""
        return ElasticArm(self.arm)

    @functools.cached_property
    def design(self) -> LinearDesign:
        """The linear design built from :attr:`design_spec` (once; shared between equal specs).

        Raises:
            ScenarioError: ``"Scenario: design_spec: <reason>"`` if it cannot be built.
        """
        try:
            return self.design_spec.build(self.n_links)
        except (ValueError, RuntimeError) as exc:
            raise ScenarioError("Scenario", "design_spec", str(exc)) from None

    # -- geometry and goal -----------------------------------------------------------------
    def joint_positions(self, q: Any) -> np.ndarray:
        """Forward kinematics, (..., N + 1, 2), m (row 0 the base, row N the end-effector)."""
        return joint_positions(_points(q, self.n_links, "Scenario"), self.arm.link_lengths)

    def end_effector(self, q: Any) -> np.ndarray:
        """End-effector position, (..., 2), m."""
        return self.joint_positions(q)[..., -1, :]

    def link_clearances(self, q: Any) -> np.ndarray:
        """Exact clearance of each link capsule from the obstacles, (..., N), m (<= 0: collision;
        +inf without obstacles)."""
        return self.world.link_clearances(self.joint_positions(q), self.link_half_widths)

    def in_collision(self, q: Any) -> np.ndarray:
        """Whether each configuration collides (some link clearance <= 0), shape ``(...)``."""
        return self.world.in_collision(self.joint_positions(q), self.link_half_widths)

    def goal_margin(self, q: Any) -> np.ndarray:
        """Signed distance to the goal's boundary, positive inside, shape ``(...)``: of the
        end-effector in m for a workspace goal, the max-norm joint distance in rad for a
        :class:`JointBoxGoal`."""
        if isinstance(self.goal, JointBoxGoal):
            return self.goal.margin(_points(q, self.n_links, "Scenario"))
        ee = self.end_effector(q)
        # (M, 2) in, reshaped after: PolygonRegion.margin fails on a single point outside.
        return self.goal.margin(ee.reshape(-1, 2)).reshape(ee.shape[:-1])

    def in_goal(self, q: Any) -> np.ndarray:
        """Whether each configuration is in the (closed) goal, shape ``(...)``."""
        return self.goal_margin(q) >= 0.0

    # -- states ------------------------------------------------------------------------------
    def rest_state(self, q: Any) -> np.ndarray:
        """The equilibrium ``x = (q, theta, 0, 0)`` at link angles ``q`` (static balance), (4N,)
        or (B, 4N)."""
        return self.dynamics.rest_state(q)

    def initial_state(self, q: Any, dq: Any = None) -> np.ndarray:
        """The state with link angles ``q``, velocities ``dq`` and zero link acceleration and jerk
        (``xi = (q, dq, 0, 0)``); with ``dq = None`` the rest state."""
        if dq is None:
            return self.rest_state(q)
        q = np.asarray(q, dtype=np.float64)
        dq = np.broadcast_to(np.asarray(dq, dtype=np.float64), q.shape)
        xi = np.concatenate([q, dq, np.zeros_like(q), np.zeros_like(q)], axis=-1)
        return self.dynamics.state_from_xi(xi)

    # -- certificate size bounds -------------------------------------------------------------
    def lever_radius_bound(self, q: Any) -> np.ndarray:
        """Largest CAF radius the lever-arm certificate can grant a demonstration from rest at q.

        Shape ``(...)`` (``+inf`` with no obstacles); the bound is proven at
        :func:`ej_gym.task.scenario_bounds.lever_radius_bound`.
        """
        return scenario_bounds.lever_radius_bound(self, q)

    def ball_fraction_bound(self, q: Any = None) -> np.ndarray:
        """Upper bound on the fraction of the Init box one demonstration from rest at q
        certifies: :func:`ej_gym.task.scenario_bounds.ball_fraction_bound`, where it is proven.

        Args:
            q: (..., N) rest configurations, rad; default the Init centre.
        """
        return scenario_bounds.ball_fraction_bound(self, q)

    # -- copies --------------------------------------------------------------------------
    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed, validated like a new instance."""
        return dataclasses.replace(self, **changes)

    def with_overrides(
        self,
        *,
        n_links: int | None = None,
        obstacles: Any = None,
        control_period: float | None = None,
        t_max: float | None = None,
        **changes: Any,
    ) -> Scenario:
        """A validated copy for environment ``make`` kwargs.

        Args:
            n_links: a different number of links. The arm becomes
                ``uniform_arm(n_links, ...)`` with the same reach, the same total link mass and
                the means of the per-link motor, gear, stiffness and damping values (and the
                same gravity); unless given in ``changes``, the per-link arrays
                (``link_half_widths``, ``action_scale``, the speed and acceleration limits,
                ``torque_limits``) are interpolated over the normalised position of the link
                midpoints along the arm; the Init centre becomes the configuration of the new
                arm that traces the old centre's shape (new joints at the same fractions of the
                reach along the old arm, links along the chords); the Init half-widths (and the
                velocity bounds) are interpolated the same way and scaled by ``N_old / N_new``,
                which about keeps their sum (the spread of the tip link's absolute angle); a
                workspace goal is kept; a joint-space goal cannot be resampled and must then be
                given as ``goal=``. The name gets the suffix ``[n_links=N]``.
            obstacles: ``None`` keeps them, ``False`` removes them all (name suffix
                ``[no obstacles]``), a sequence (obstacles or their dicts) replaces them.
            control_period, t_max: s.
            **changes: any other field, as in :meth:`replace`.

        Only the Init centre must be collision-free (as for every scenario): a resampled box may
        reach into the obstacles (paper-5r with ``n_links=2``: 3.5 % of the box collides, and a
        :class:`ScenarioWarning` says so). The ``planar-Nr`` presets have boxes sized and
        checked for their arms.

        Raises:
            ScenarioError: if the result is invalid (e.g. the resampled Init centre collides).
        """
        new: dict[str, Any] = {}
        suffix = ""
        if obstacles is False:
            new["obstacles"] = ()
            suffix += "[no obstacles]"
        elif obstacles is not None:
            if isinstance(obstacles, str | bytes | Mapping) or not isinstance(obstacles, Sequence):
                raise ScenarioError("Scenario", "obstacles", "must be False, None or a sequence")
            new["obstacles"] = tuple(
                _obstacle_from_dict(ob, "Scenario", f"obstacles[{i}]")
                if isinstance(ob, Mapping)
                else ob
                for i, ob in enumerate(obstacles)
            )
        if control_period is not None:
            new["control_period"] = control_period
        if t_max is not None:
            new["t_max"] = t_max
        if n_links is not None and n_links != self.n_links:
            if (
                isinstance(n_links, bool)
                or not isinstance(n_links, numbers.Integral)
                or n_links < 1
            ):
                raise ScenarioError(
                    "Scenario", "n_links", f"must be a positive integer, got {n_links!r}"
                )
            new.update(self._resampled(int(n_links), changes))
            suffix += f"[n_links={int(n_links)}]"
        if suffix and "name" not in changes:
            new["name"] = self.name + suffix
        new.update(changes)
        return self.replace(**new)

    def _resampled(self, n: int, changes: Mapping[str, Any]) -> dict[str, Any]:
        old_arm = self.arm
        arm = changes.get("arm")
        if arm is None:
            arm = uniform_arm(
                n,
                total_length=old_arm.reach,
                total_link_mass=float(old_arm.link_masses.sum()),
                motor_mass=float(old_arm.motor_masses.mean()),
                motor_inertia=float(old_arm.motor_inertias.mean()),
                gear_ratio=float(old_arm.gear_ratios.mean()),
                stiffness=float(old_arm.stiffness.mean()),
                link_damping=float(old_arm.link_damping.mean()),
                motor_damping=float(old_arm.motor_damping.mean()),
                gravity=old_arm.gravity,
            )
        elif not isinstance(arm, ArmParameters) or arm.n_links != n:
            raise ScenarioError(
                "Scenario", "arm", f"must be ArmParameters with n_links = {n} links"
            )
        old_l, new_l = old_arm.link_lengths, arm.link_lengths
        out: dict[str, Any] = {"arm": arm}
        for name in (*_PER_LINK, "torque_limits"):
            value = getattr(self, name)
            if name not in changes and value is not None:
                out[name] = resample_per_link(value, old_l, new_l)
        if "init" not in changes:
            init = self.init
            scale = self.n_links / n
            center = resample_configuration(init.center, old_l, new_l)
            half = resample_per_link(init.half_widths, old_l, new_l) * scale
            kwargs: dict[str, Any] = {"q_low": center - half, "q_high": center + half}
            if init.has_velocity:
                assert init.dq_low is not None and init.dq_high is not None
                kwargs["dq_low"] = resample_per_link(init.dq_low, old_l, new_l) * scale
                kwargs["dq_high"] = resample_per_link(init.dq_high, old_l, new_l) * scale
            out["init"] = InitSet(**kwargs)
        if "goal" not in changes and isinstance(self.goal, JointBoxGoal):
            raise ScenarioError(
                "Scenario",
                "goal",
                f"a joint-space goal cannot follow n_links = {n}; pass goal= as well",
            )
        return out

    # -- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats, strings), the keys of the TOML file.

        :meth:`from_dict` inverts it exactly; the arm is written out in full.
        """
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "t_max": self.t_max,
            "control_period": self.control_period,
        }
        for name in _PER_LINK:
            out[name] = getattr(self, name).tolist()
        if self.torque_limits is not None:
            out["torque_limits"] = self.torque_limits.tolist()
        out["arm"] = self.arm.to_dict()
        out["init"] = self.init.to_dict()
        out["goal"] = self.goal.to_dict()
        out["design_spec"] = self.design_spec.to_dict()
        out["obstacles"] = [ob.to_dict() for ob in self.obstacles]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "Scenario") -> Scenario:
        """Build from the TOML/dict form; every error names ``source``, the field and the reason.

        ``name``, ``arm``, ``init`` and ``goal`` are required; every other field has the
        default of the class (see its attributes). ``arm`` is either every
        :class:`ArmParameters` field (``gravity`` optional), or ``preset = "<name>"`` (one of
        :data:`~ej_gym.model.params.ARM_PRESETS`) with any of those fields to replace. An unknown
        field is an error; every missing required field (nested ones included) is reported in one
        error, ``"<source>: name, goal.radius: missing"``. Warnings
        (:class:`ScenarioWarning`) name ``source`` too.
        """
        src = str(source)
        try:
            missing: list[str] = []
            _check_keys(data, src, "", _TOP_REQUIRED, _TOP_OPTIONAL, missing)
            _collect_missing(data, src, missing)
            if missing:
                raise ScenarioError(src, ", ".join(missing), "missing")
            kwargs: dict[str, Any] = {"name": data["name"]}
            kwargs.update({k: data[k] for k in _PLAIN if k in data})
            kwargs["arm"] = _arm_from_dict(data["arm"], src)
            try:
                kwargs["init"] = InitSet.from_dict(data["init"])
            except ScenarioError as exc:
                raise exc.nested(src, "init") from None
            kwargs["goal"] = _goal_from_dict(data["goal"], src, "goal")
            try:
                kwargs["design_spec"] = DesignSpec.from_dict(data.get("design_spec", {}))
            except ScenarioError as exc:
                raise exc.nested(src, "design_spec") from None
            raw_obstacles = data.get("obstacles", [])
            if not isinstance(raw_obstacles, list | tuple):
                raise ScenarioError(src, "obstacles", "must be an array of tables")
            kwargs["obstacles"] = tuple(
                _obstacle_from_dict(ob, src, f"obstacles[{i}]")
                for i, ob in enumerate(raw_obstacles)
            )
            token = _LOAD_SOURCE.set(src)
            try:
                return cls(**kwargs)
            finally:
                _LOAD_SOURCE.reset(token)
        except ScenarioError as exc:
            if exc.source == src:
                raise
            raise exc.with_source(src) from None

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>") -> Scenario:
        """Parse TOML text (see the module docstring for the layout).

        Raises:
            ScenarioError: ``"<source>: malformed TOML: ..."`` or a validation error.
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(source, None, f"malformed TOML: {exc}") from None
        return cls.from_dict(data, source=source)

    def to_toml(self) -> str:
        """TOML text that :meth:`from_toml` reads back to an equal scenario (floats by repr)."""
        header = f"# ej_gym scenario {self.name!r} (written by Scenario.to_toml)\n"
        return header + toml_dumps(self.to_dict())

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_toml` to ``path`` (UTF-8); returns the path."""
        out = Path(path)
        out.write_text(self.to_toml(), encoding="utf-8")
        return out

    def fingerprint(self) -> str:
        """Short stable hex digest (16 hex digits, SHA-256) of :meth:`to_dict`."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(("ej_gym.Scenario.v1" + text).encode()).hexdigest()[:16]

    # -- identity ------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return all(
            _arrays_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    def __hash__(self) -> int:
        return hash(self.fingerprint())

    def __repr__(self) -> str:
        return (
            f"Scenario(name={self.name!r}, n_links={self.n_links}, "
            f"obstacles={len(self.obstacles)}, goal={type(self.goal).__name__}, "
            f"t_max={self.t_max}, control_period={self.control_period})"
        )

    def __getstate__(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            if isinstance(value, np.ndarray):  # pickle brings arrays back writeable
                value.setflags(write=False)
            object.__setattr__(self, key, value)


def _collect_missing(data: Mapping[str, Any], source: str, missing: list[str]) -> None:
    """Append the missing required fields of the nested tables to ``missing`` (unknown fields
    and non-tables raise at once, as when the tables are built)."""
    arm = data.get("arm")
    if isinstance(arm, Mapping):
        if "preset" in arm:
            _check_keys(arm, source, "arm", ("preset",), _ARM_FIELDS, missing)
        else:
            required = tuple(f for f in _ARM_FIELDS if f != "gravity")
            _check_keys(arm, source, "arm", required, ("gravity", "preset"), missing)
    init = data.get("init")
    if isinstance(init, Mapping):
        _check_keys(init, source, "init", ("q_low", "q_high"), ("dq_low", "dq_high"), missing)
    typed: list[tuple[Any, str, Mapping[str, tuple]]] = [(data.get("goal"), "goal", _GOAL_KEYS)]
    obstacles = data.get("obstacles", [])
    if isinstance(obstacles, list | tuple):
        typed += [(ob, f"obstacles[{i}]", _OBSTACLE_KEYS) for i, ob in enumerate(obstacles)]
    for table, field, kinds in typed:
        if not isinstance(table, Mapping):
            continue
        if "type" not in table:
            missing.append(f"{field}.type")
        elif table["type"] in kinds:
            _, required, *rest = kinds[table["type"]]
            _check_keys(table, source, field, ("type", *required), rest[0] if rest else (), missing)


def _box_test_points(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(corners, samples)`` of the box ``[lo, hi]`` tested at load: every distinct corner up to
    10 joints, else :data:`INIT_CHECK_CORNERS` seeded ones; :data:`INIT_CHECK_SAMPLES` uniform
    samples, seed 0."""
    n = lo.shape[0]
    rng = np.random.default_rng(0)
    if 2**n <= INIT_CHECK_CORNERS:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
    else:
        bits = rng.integers(0, 2, size=(INIT_CHECK_CORNERS, n))
    corners = np.unique(np.where(bits == 1, hi, lo), axis=0)
    samples = rng.uniform(lo, hi, size=(INIT_CHECK_SAMPLES, n))
    return corners, samples


def _region_test_points(goal: DiskRegion | PolygonRegion) -> np.ndarray:
    """Points of a workspace goal tested at load, (M, 2), m: for a disk 512 points of a Vogel
    spiral and 64 on the circle; for a convex polygon its vertices, 16 points on each edge and
    the points of a 32 x 32 grid over its bounding box that lie inside."""
    if isinstance(goal, DiskRegion):
        k = np.arange(512) + 0.5
        r = goal.radius * np.sqrt(k / 512.0)
        theta = k * math.pi * (3.0 - math.sqrt(5.0))
        ring = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
        r = np.concatenate([r, np.full(64, goal.radius)])
        theta = np.concatenate([theta, ring])
        return goal.center + r[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    v = goal.vertices
    t = np.linspace(0.0, 1.0, 16, endpoint=False)[:, None, None]
    edges = (v + t * (np.roll(v, -1, axis=0) - v)).reshape(-1, 2)
    lo, hi = v.min(axis=0), v.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 32), np.linspace(lo[1], hi[1], 32))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    return np.concatenate([edges, grid[goal.margin(grid) >= 0.0]])


def _warn(message: str) -> None:
    """Warn a :class:`ScenarioWarning` at the first caller outside this module."""
    internal = {__file__, dataclasses.__file__, "<string>"}
    frame: Any = sys._getframe(0)
    level = 1
    while frame is not None and frame.f_code.co_filename in internal:
        frame = frame.f_back
        level += 1
    warnings.warn(message, ScenarioWarning, stacklevel=level)


def _arm_from_dict(data: Any, source: str) -> ArmParameters:
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "arm", f"expected a table, got {type(data).__name__}")
    if "preset" in data:
        _check_keys(data, source, "arm", ("preset",), _ARM_FIELDS)
        name = data["preset"]
        if name not in ARM_PRESETS:
            raise ScenarioError(
                source,
                "arm.preset",
                f"unknown arm preset {name!r}; known: {', '.join(sorted(ARM_PRESETS))}",
            )
        base = arm_preset(name)
        changes = {k: v for k, v in data.items() if k != "preset"}
        try:
            return base.replace(**changes) if changes else base
        except ValueError as exc:
            raise _foreign(source, "arm", exc) from None
    required = tuple(f for f in _ARM_FIELDS if f != "gravity")
    _check_keys(data, source, "arm", required, ("gravity", "preset"))
    try:
        return ArmParameters.from_dict(dict(data))
    except ValueError as exc:
        raise _foreign(source, "arm", exc) from None


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------


def scenario_preset_path(name: str) -> Path:
    """Path of a shipped preset's TOML file.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    if name not in SCENARIO_PRESETS:
        raise ValueError(
            f"load_scenario: unknown preset {name!r}; known: {', '.join(SCENARIO_PRESETS)} "
            "(or give the path of a .toml file)"
        )
    return Path(str(importlib.resources.files("ej_gym").joinpath("scenarios", f"{name}.toml")))


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a preset by name (:data:`SCENARIO_PRESETS`) or a scenario TOML file by path.

    A string that is not a preset name is taken as a path if it ends in ``.toml``, contains a
    path separator or names an existing file; otherwise it is an unknown preset.

    Raises:
        ValueError: unknown preset name (listing the known ones).
        FileNotFoundError: a path that does not exist.
        IsADirectoryError: a folder given as the scenario file.
        ScenarioError: a file that is not UTF-8 text, malformed TOML or an invalid scenario,
            naming the file and the field.

    Warns:
        ScenarioWarning: a valid scenario that cannot work as meant (see :class:`Scenario`),
            naming the file, the field and the reason.
    """
    if isinstance(name_or_path, str) and name_or_path in SCENARIO_PRESETS:
        path = scenario_preset_path(name_or_path)
    else:
        text = os.fspath(name_or_path)
        looks_like_path = (
            not isinstance(name_or_path, str)
            or text.endswith(".toml")
            or os.sep in text
            or "/" in text
            or Path(text).is_file()
        )
        if not looks_like_path:
            scenario_preset_path(text)  # raises the unknown-preset error
        path = Path(text)
    if path.is_dir():
        raise IsADirectoryError(f"load_scenario: {path} is a folder, not a scenario file")
    if not path.is_file():
        raise FileNotFoundError(f"load_scenario: no such scenario file: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            str(path), None, f"not a text (UTF-8 TOML) file: byte {exc.start} is not UTF-8"
        ) from None
    return Scenario.from_toml(text, source=str(path))
