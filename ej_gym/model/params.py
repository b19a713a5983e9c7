"""Physical parameters of a planar N-link arm with elastic joints, and presets.

Conventions (docs/theory.md#model): link ``i`` starts at joint ``i``, has length ``l_i``, mass
``m_i``, centre of mass at distance ``c_i`` along the link and rotational inertia ``I_i`` about
its centre of mass. Motor ``i`` sits at joint ``i``: motor 1 on the fixed base, motor ``i > 1``
carried at the tip of link ``i - 1`` (mass ``mr_i``, rotor inertia ``Jm_i`` turning with link
``i - 1``). The reflected motor inertia is ``J_i = Jm_i r_i**2``. Joint ``i`` is a linear
torsional spring of stiffness ``Ke_i`` between the link angle ``q_i`` and the reflected motor
angle ``theta_i``. Viscous friction acts on the links (``Fq``) and on the motors (``Ftheta``).

Every array is per link, shape ``(N,)``, in SI units. ``motor_masses[0]`` and ``motor_inertias[0]``
belong to the motor on the base: they do not move with any link, so they enter only ``J_1``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["ARM_PRESETS", "ArmParameters", "arm_preset", "uniform_arm"]

_ARRAY_FIELDS: dict[str, str] = {
    # name: requirement ("positive" or "nonnegative")
    "link_lengths": "positive",
    "link_masses": "positive",
    "link_coms": "nonnegative",
    "link_inertias": "positive",
    "motor_masses": "nonnegative",
    "motor_inertias": "positive",
    "gear_ratios": "positive",
    "stiffness": "positive",
    "link_damping": "nonnegative",
    "motor_damping": "nonnegative",
}


@dataclasses.dataclass(frozen=True, eq=False)
class ArmParameters:
    """Parameters of a planar elastic-joint arm (all per-link arrays have shape ``(N,)``).

    Attributes:
        link_lengths: ``l_i``, m. Positive.
        link_masses: ``m_i``, kg. Positive.
        link_coms: ``c_i``, distance of link i's centre of mass from joint i along the link, m.
            Non-negative (and at most ``2 l_i`` is not enforced: a counterweighted link is allowed).
        link_inertias: ``I_i``, rotational inertia of link i about its centre of mass, kg m^2.
            Positive.
        motor_masses: ``mr_i``, kg. Non-negative. Motor i > 1 is carried at the tip of link i - 1.
        motor_inertias: ``Jm_i``, rotor inertia about its own axis, kg m^2. Positive.
        gear_ratios: ``r_i``, dimensionless. Positive.
        stiffness: ``Ke_i``, joint stiffness, N m/rad. Positive.
        link_damping: ``Fq_i``, viscous friction on link i, N m s/rad. Non-negative.
        motor_damping: ``Ftheta_i``, viscous friction on motor i (reflected), N m s/rad.
            Non-negative.
        gravity: gravitational acceleration along -y, m/s^2; 0 for an arm in a horizontal plane.

    Raises:
        ValueError: naming the field, when shapes disagree, a value is not finite, or a value
            violates its sign requirement. Nothing is constructed in that case.
    """

    link_lengths: np.ndarray
    link_masses: np.ndarray
    link_coms: np.ndarray
    link_inertias: np.ndarray
    motor_masses: np.ndarray
    motor_inertias: np.ndarray
    gear_ratios: np.ndarray
    stiffness: np.ndarray
    link_damping: np.ndarray
    motor_damping: np.ndarray
    gravity: float = 0.0

    def __post_init__(self) -> None:
        n = None
        for name, requirement in _ARRAY_FIELDS.items():
            raw = getattr(self, name)
            try:
                arr = np.array(raw, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"ArmParameters.{name}: not a numeric array ({exc})") from None
            if arr.ndim != 1:
                raise ValueError(
                    f"ArmParameters.{name}: must be a 1-D per-link array, got shape {arr.shape}"
                )
            if n is None:
                n = arr.shape[0]
                if n < 1:
                    raise ValueError(f"ArmParameters.{name}: needs at least one link, got 0")
            elif arr.shape[0] != n:
                raise ValueError(
                    f"ArmParameters.{name}: has {arr.shape[0]} entries but link_lengths has {n}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"ArmParameters.{name}: every entry must be finite, got {arr}")
            if requirement == "positive" and np.any(arr <= 0):
                raise ValueError(f"ArmParameters.{name}: every entry must be > 0, got {arr}")
            if requirement == "nonnegative" and np.any(arr < 0):
                raise ValueError(f"ArmParameters.{name}: every entry must be >= 0, got {arr}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        try:
            gravity = float(self.gravity)
        except (TypeError, ValueError):
            raise ValueError(f"ArmParameters.gravity: not a number ({self.gravity!r})") from None
        if not math.isfinite(gravity):
            raise ValueError(f"ArmParameters.gravity: must be finite, got {gravity}")
        object.__setattr__(self, "gravity", gravity)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # pickle brings numpy arrays back writeable: keep them read-only, as built (one array
        # type for the compiled kernels in every process, and the same immutability)
        for name, value in state.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_links(self) -> int:
        """Number of links N."""
        return int(self.link_lengths.shape[0])

    @property
    def reflected_motor_inertias(self) -> np.ndarray:
        """``J_i = Jm_i r_i**2``, kg m^2."""
        return self.motor_inertias * self.gear_ratios**2

    @property
    def reach(self) -> float:
        """Sum of the link lengths, m."""
        return float(self.link_lengths.sum())

    def replace(self, **changes: Any) -> ArmParameters:
        """A copy with some fields changed (validated like a new instance)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """Plain-Python representation (lists and floats), suitable for JSON or TOML."""
        out: dict[str, object] = {name: getattr(self, name).tolist() for name in _ARRAY_FIELDS}
        out["gravity"] = self.gravity
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> ArmParameters:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming the key."""
        known = {*_ARRAY_FIELDS, "gravity"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"ArmParameters: unknown field(s) {unknown}; known: {sorted(known)}")
        missing = sorted(set(_ARRAY_FIELDS) - set(data))
        if missing:
            raise ValueError(f"ArmParameters: missing field(s) {missing}")
        return cls(**data)  # type: ignore[arg-type]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ArmParameters):
            return NotImplemented
        return self.gravity == other.gravity and all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in _ARRAY_FIELDS
        )

    def __hash__(self) -> int:
        return hash((self.gravity, *(getattr(self, f).tobytes() for f in _ARRAY_FIELDS)))


def uniform_arm(
    n_links: int,
    *,
    total_length: float = 1.5,
    total_link_mass: float = 6.0,
    motor_mass: float = 0.5,
    motor_inertia: float = 3.0e-5,
    gear_ratio: float = 100.0,
    stiffness: float = 2000.0,
    link_damping: float = 0.1,
    motor_damping: float = 0.05,
    gravity: float = 0.0,
) -> ArmParameters:
    """An arm of ``n_links`` equal thin uniform links (a discretised flexible beam, refs [16-17]).

    Each link has length ``total_length / N``, mass ``total_link_mass / N``, centre of mass at mid
    length and the thin-rod inertia ``m l**2 / 12``. All motors and joints are equal.

    Args:
        n_links: N >= 1.
        total_length: reach of the arm, m.
        total_link_mass: sum of the link masses, kg.
        motor_mass: mass of each motor, kg.
        motor_inertia: rotor inertia of each motor, kg m^2.
        gear_ratio: gear reduction of each joint.
        stiffness: joint stiffness, N m/rad.
        link_damping: link viscous friction, N m s/rad.
        motor_damping: motor viscous friction, N m s/rad.
        gravity: m/s^2 along -y (0: horizontal plane).
    """
    if int(n_links) != n_links or n_links < 1:
        raise ValueError(f"uniform_arm: n_links must be a positive integer, got {n_links!r}")
    n = int(n_links)
    length = total_length / n
    mass = total_link_mass / n
    ones = np.ones(n)
    return ArmParameters(
        link_lengths=length * ones,
        link_masses=mass * ones,
        link_coms=0.5 * length * ones,
        link_inertias=mass * length**2 / 12.0 * ones,
        motor_masses=motor_mass * ones,
        motor_inertias=motor_inertia * ones,
        gear_ratios=gear_ratio * ones,
        stiffness=stiffness * ones,
        link_damping=link_damping * ones,
        motor_damping=motor_damping * ones,
        gravity=gravity,
    )


def _paper_5r() -> ArmParameters:
    """The 5R planar elastic-joint arm of the paper's example (section IV), horizontal plane.

    The paper gives no numbers; these are plausible values of the magnitudes reported in the
    elastic-joint literature, chosen by us (not copied from any one table):

    - Links: tapering aluminium links of 0.40 ... 0.20 m (reach 1.5 m) and 2.0 ... 0.6 kg, centre of
      mass at mid length, thin-rod inertia ``m l^2 / 12`` (the modelling of Spong, "Modeling and
      control of elastic joint robots", ASME J. Dyn. Sys. Meas. Control 109, 1987).
    - Motors: 1.0 ... 0.4 kg with rotor inertias 6e-5 ... 1e-5 kg m^2 and gear ratio 100, the range
      of brushless servo motors with harmonic drives (De Luca and Book, "Robots with flexible
      elements", Springer Handbook of Robotics, 2016, ch. 11); reflected inertias J = 0.6 ... 0.1
      kg m^2.
    - Joint stiffness 3000 ... 1000 N m/rad: harmonic-drive torsional stiffness is of order 1e3-1e4
      N m/rad (De Luca and Book, ibid.; Albu-Schaeffer et al., "The DLR lightweight robot", Ind.
      Robot 34, 2007, report ~1e4 for the large joints).
    - Viscous friction 0.1 N m s/rad on the links and 0.05 on the motors (small, as in Spong 1987).
    - Gravity 0: the paper's arm moves in a horizontal plane (g(q) = 0, section IV-A).
    """
    lengths = np.array([0.40, 0.35, 0.30, 0.25, 0.20])
    masses = np.array([2.0, 1.6, 1.2, 0.9, 0.6])
    return ArmParameters(
        link_lengths=lengths,
        link_masses=masses,
        link_coms=0.5 * lengths,
        link_inertias=masses * lengths**2 / 12.0,
        motor_masses=np.array([1.0, 0.8, 0.6, 0.5, 0.4]),
        motor_inertias=np.array([6e-5, 5e-5, 4e-5, 2e-5, 1e-5]),
        gear_ratios=np.full(5, 100.0),
        stiffness=np.array([3000.0, 2500.0, 2000.0, 1500.0, 1000.0]),
        link_damping=np.full(5, 0.1),
        motor_damping=np.full(5, 0.05),
        gravity=0.0,
    )


ARM_PRESETS: dict[str, Callable[[], ArmParameters]] = {
    "paper-5r": _paper_5r,
    "planar-2r": lambda: uniform_arm(2),
    "planar-3r": lambda: uniform_arm(3),
    "planar-10r": lambda: uniform_arm(10),
    "planar-20r": lambda: uniform_arm(20),
    "planar-30r": lambda: uniform_arm(30),
    "vertical-2r": lambda: uniform_arm(2, gravity=9.81),
}
"""Named arm presets. ``paper-5r``: see :func:`_paper_5r`. ``planar-Nr``: :func:`uniform_arm` with N
links in a horizontal plane (scaling studies). ``vertical-2r``: a 2-link arm under gravity."""


def arm_preset(name: str) -> ArmParameters:
    """Arm parameters of a named preset (one of :data:`ARM_PRESETS`).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    try:
        factory = ARM_PRESETS[name]
    except KeyError:
        raise ValueError(
            f"arm_preset: unknown preset {name!r}; known: {sorted(ARM_PRESETS)}"
        ) from None
    return factory()
