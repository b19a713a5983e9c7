"""``Init``, the set of start states: a box of joint angles, optionally with a box of joint
velocities (:class:`InitSet`)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ej_gym.task.scenario_errors import ScenarioError
from ej_gym.task.scenario_values import arrays_equal, check_keys, points, vector

__all__ = ["InitSample", "InitSet", "check_box_bounds"]


class InitSample(NamedTuple):
    """Initial joint angles ``q`` (rad) and velocities ``dq`` (rad/s), each ``(..., N)``."""

    q: np.ndarray
    dq: np.ndarray


def check_box_bounds(
    lo: np.ndarray, hi: np.ndarray, source: str, names: tuple[str, str], *, strict: bool
) -> None:
    """Check the bounds ``lo <= hi`` (``lo < hi`` when ``strict``) of a box whose side lengths
    and centre are finite floats (``hi - lo`` and ``lo + hi`` do not overflow). Joints are
    numbered from 1 in the messages.

    Raises:
        ScenarioError: naming the field (``names[0]`` or ``names[1]``) and the joint.
    """
    low, high = names
    if hi.shape != lo.shape:
        raise ScenarioError(source, high, f"has {hi.shape[0]} entries but {low} has {lo.shape[0]}")
    bad = lo >= hi if strict else lo > hi
    if np.any(bad):
        i = int(np.argmax(bad))
        if strict:
            reason = f"must be < {high} at every joint (joint {i + 1}: {lo[i]} >= {hi[i]})"
        else:
            reason = f"exceeds {high} at joint {i + 1} ({lo[i]} > {hi[i]})"
        raise ScenarioError(source, low, reason)
    with np.errstate(over="ignore", invalid="ignore"):
        width = hi - lo
        middle = lo + hi
    for values, what in ((width, f"{high} - {low}"), (middle, f"{low} + {high}")):
        if not np.all(np.isfinite(values)):
            i = int(np.argmax(~np.isfinite(values)))
            raise ScenarioError(
                source,
                high if np.abs(hi[i]) >= np.abs(lo[i]) else low,
                f"too large: {what} overflows at joint {i + 1} ({lo[i]:.3g}, {hi[i]:.3g}); the "
                "box's sides and centre must be finite floats",
            )


@dataclasses.dataclass(frozen=True, eq=False)
class InitSet:
    """``Init``: a box of rest configurations in joint space, optionally with a velocity box.

    The initial state for joint angles ``q`` is the static balance (motor angles from
    :meth:`ElasticArm.rest_state <ej_gym.model.dynamics.ElasticArm.rest_state>`); with a
    velocity box the joints may also start moving (:meth:`Scenario.initial_state
    <ej_gym.task.scenario.Scenario.initial_state>`).

    Attributes:
        q_low, q_high: (N,) joint-angle bounds, rad, finite, ``q_low <= q_high`` (equal bounds
            fix a joint), with finite sides ``q_high - q_low`` and centre.
        dq_low, dq_high: (N,) joint-velocity bounds, rad/s, or both ``None`` (start at rest),
            likewise.

    Raises:
        ScenarioError: naming the field and the reason (joints numbered from 1).
    """

    q_low: np.ndarray
    q_high: np.ndarray
    dq_low: np.ndarray | None = None
    dq_high: np.ndarray | None = None

    def __post_init__(self) -> None:
        src = "InitSet"
        lo = vector(self.q_low, src, "q_low")
        hi = vector(self.q_high, src, "q_high")
        check_box_bounds(lo, hi, src, ("q_low", "q_high"), strict=False)
        object.__setattr__(self, "q_low", lo)
        object.__setattr__(self, "q_high", hi)
        if (self.dq_low is None) != (self.dq_high is None):
            missing = "dq_high" if self.dq_high is None else "dq_low"
            raise ScenarioError(src, missing, "dq_low and dq_high must be given together")
        if self.dq_low is not None:
            dlo = vector(self.dq_low, src, "dq_low", lo.shape[0])
            dhi = vector(self.dq_high, src, "dq_high", lo.shape[0])
            check_box_bounds(dlo, dhi, src, ("dq_low", "dq_high"), strict=False)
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
        """Volume of the joint box, rad^N (the velocity box is not included; ``inf`` past the
        largest float)."""
        with np.errstate(over="ignore"):
            return float(np.prod(self.q_high - self.q_low))

    def contains(self, q: Any, dq: Any = None) -> np.ndarray:
        """Whether ``(q, dq)`` lies in Init (closed box), shape ``(...)``.

        Args:
            q: (..., N) joint angles, rad.
            dq: (..., N) joint velocities, rad/s; ``None`` means at rest (then, with a velocity
                box, zero must lie in it).
        """
        q = points(q, self.n_joints, "InitSet.contains")
        inside = np.all((q >= self.q_low) & (q <= self.q_high), axis=-1)
        dqa = np.zeros_like(q) if dq is None else points(dq, self.n_joints, "InitSet.contains")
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

    def velocity_corners(self) -> np.ndarray:
        """The velocity box's extreme points tested at load: ``dq_low``, ``dq_high`` and the
        corner of the largest ``|dq|`` per joint, (3, N), rad/s; (0, N) at rest."""
        if not self.has_velocity:
            return np.zeros((0, self.n_joints))
        assert self.dq_low is not None and self.dq_high is not None
        widest = np.where(np.abs(self.dq_low) > np.abs(self.dq_high), self.dq_low, self.dq_high)
        return np.stack([self.dq_low, self.dq_high, widest])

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
        """Inverse of :meth:`to_dict`; an unknown key is an error.

        Raises:
            ScenarioError: an unknown or missing key, or an invalid value.
        """
        check_keys(data, "InitSet", "", ("q_low", "q_high"), ("dq_low", "dq_high"))
        return cls(**data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InitSet):
            return NotImplemented
        return all(
            arrays_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))
