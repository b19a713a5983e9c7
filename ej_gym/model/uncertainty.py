"""Bounded model error: the box of plants a robust certificate holds for.

The controller keeps its nominal :class:`~ej_gym.model.params.ArmParameters`; a plant may have
any parameters whose relative error from the nominal ones is at most the stated bound, per
parameter and per link: ``|p_i - p_hat_i| <= eps_i |p_hat_i|``. The link lengths and gear ratios
are exact (the kinematics and the gearing are known), and so is gravity.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from ej_gym.model.params import ArmParameters

__all__ = ["UNCERTAIN_FIELDS", "ModelUncertainty"]

UNCERTAIN_FIELDS: tuple[str, ...] = (
    "link_masses",
    "link_inertias",
    "link_coms",
    "motor_masses",
    "motor_inertias",
    "stiffness",
    "link_damping",
    "motor_damping",
)
"""The :class:`~ej_gym.model.params.ArmParameters` fields an uncertainty may bound."""


@dataclasses.dataclass(frozen=True, eq=False)
class ModelUncertainty:
    """Relative bounds on the plant's parameters.

    Args:
        relative: field name (one of :data:`UNCERTAIN_FIELDS`) -> one number (every link) or one
            per link, each in ``[0, 1)``; fields not named are exact.
        n_links: N, the arm's number of links.

    Raises:
        ValueError: naming the field and the reason: an unknown field (with the closest name), a
            bound that is not a finite number in ``[0, 1)``, or a list of the wrong length.
    """

    relative: Mapping[str, Any]
    n_links: int

    def __post_init__(self) -> None:
        n = int(self.n_links)
        if n < 1:
            raise ValueError(f"ModelUncertainty.n_links: must be >= 1, got {self.n_links!r}")
        if not isinstance(self.relative, Mapping):
            raise ValueError("ModelUncertainty: the bounds must be a table of field -> bound")
        out: dict[str, np.ndarray] = {}
        for name, value in self.relative.items():
            if name not in UNCERTAIN_FIELDS:
                close = difflib.get_close_matches(str(name), UNCERTAIN_FIELDS, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(
                    f"uncertainty.{name}: the arm has no such parameter{hint}; known: "
                    f"{', '.join(UNCERTAIN_FIELDS)}"
                )
            items = value if isinstance(value, list | tuple | np.ndarray) else [value]
            if any(
                isinstance(x, bool) or not isinstance(x, int | float | np.number) for x in items
            ):
                raise ValueError(f"uncertainty.{name}: must be a number or a list of numbers")
            arr = np.array(items, dtype=np.float64)
            if arr.ndim != 1 or arr.shape[0] not in {1, n}:
                raise ValueError(
                    f"uncertainty.{name}: must be one number or {n} (one per link), got "
                    f"{arr.shape[0] if arr.ndim == 1 else arr.shape}"
                )
            if not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr >= 1):
                raise ValueError(
                    f"uncertainty.{name}: each relative error must be finite and in [0, 1), "
                    f"got {arr.tolist()}"
                )
            full = np.broadcast_to(arr, (n,)).copy()
            full.setflags(write=False)
            out[name] = full
        object.__setattr__(self, "relative", MappingProxyType(out))
        object.__setattr__(self, "n_links", n)

    @classmethod
    def uniform(cls, eps: float, n_links: int, fields: tuple[str, ...] = UNCERTAIN_FIELDS):
        """The same relative bound ``eps`` on every field in ``fields``."""
        return cls({f: float(eps) for f in fields}, n_links)

    @property
    def is_exact(self) -> bool:
        """True when every bound is 0 (the plant is the model)."""
        return all(not np.any(v > 0) for v in self.relative.values())

    @property
    def largest(self) -> float:
        """The largest relative bound."""
        return max((float(np.max(v)) for v in self.relative.values()), default=0.0)

    def scaled(self, factor: float) -> ModelUncertainty:
        """Every bound multiplied by ``factor`` (each must stay below 1)."""
        return ModelUncertainty(
            {k: (v * float(factor)).tolist() for k, v in self.relative.items()}, self.n_links
        )

    def to_dict(self) -> dict[str, Any]:
        """``{field: [N floats]}`` (the TOML ``[uncertainty]`` table, every field per link)."""
        return {k: v.tolist() for k, v in self.relative.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], n_links: int) -> ModelUncertainty:
        """Inverse of :meth:`to_dict` (one number per field is accepted too)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"uncertainty: must be a table, got {type(data).__name__}")
        return cls(dict(data), n_links)

    def bounds(self, params: ArmParameters) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """``(low, high)`` per bounded field of ``params``: the parameter box."""
        self._check_arm(params)
        lo, hi = {}, {}
        for name, eps in self.relative.items():
            value = np.asarray(getattr(params, name), dtype=np.float64)
            lo[name], hi[name] = value * (1.0 - eps), value * (1.0 + eps)
        return lo, hi

    def corners(
        self, params: ArmParameters, limit: int = 1024, rng: Any = None
    ) -> Iterator[ArmParameters]:
        """The plants at the corners of the parameter box (every bounded scalar at its low or high
        end); a seeded random subset of ``limit`` of them when there are more."""
        lo, hi = self.bounds(params)
        slots = [(name, i) for name, eps in self.relative.items() for i in range(self.n_links)
                 if eps[i] > 0]  # fmt: skip
        count = 2 ** len(slots) if len(slots) < 62 else math.inf
        gen = np.random.default_rng(rng)
        if count <= limit:
            patterns: Iterator[Any] = itertools.product((0, 1), repeat=len(slots))
        else:
            patterns = (gen.integers(0, 2, len(slots)) for _ in range(int(limit)))
        for bits in patterns:
            change = {k: np.asarray(getattr(params, k), dtype=np.float64).copy() for k in lo}
            for (name, i), b in zip(slots, bits, strict=True):
                change[name][i] = hi[name][i] if b else lo[name][i]
            yield params.replace(**change)

    def sample(self, params: ArmParameters, n: int, rng: Any = None) -> list[ArmParameters]:
        """``n`` plants drawn uniformly from the parameter box."""
        lo, hi = self.bounds(params)
        gen = np.random.default_rng(rng)
        return [params.replace(**{k: gen.uniform(lo[k], hi[k]) for k in lo}) for _ in range(int(n))]

    def _check_arm(self, params: ArmParameters) -> None:
        if params.n_links != self.n_links:
            raise ValueError(
                f"ModelUncertainty: bounds for {self.n_links} links, the arm has {params.n_links}"
            )

    def __reduce__(self) -> tuple[Any, ...]:
        return (ModelUncertainty, (self.to_dict(), self.n_links))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ModelUncertainty):
            return NotImplemented
        return self.n_links == other.n_links and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash((self.n_links, tuple(sorted((k, tuple(v)) for k, v in self.to_dict().items()))))

    def __repr__(self) -> str:
        return f"ModelUncertainty(largest={self.largest:g}, fields={sorted(self.relative)})"
