"""What a comparison runs: :class:`ComparisonConfig`."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from planners.compare.specs import DemonstratorSpec, parse_demonstrator

__all__ = [
    "ComparisonConfig",
    "bad_int",
]


@dataclasses.dataclass(frozen=True)
class ComparisonConfig:
    """What a comparison runs (validated and canonicalised at construction).

    Attributes:
        scenario: a preset name or TOML file.
        demonstrators: ``--demonstrators`` entries (:func:`parse_demonstrator`), stored as their
            canonical labels, duplicates removed.
        samples: Init samples per seed (>= 1).
        seeds: the seeds (distinct integers >= 0).
        plan_time: geometric planners' time limit per attempt, s (> 0).
        kinodynamic_time: the kinodynamic planner's time limit, s (> 0).
        synthesis_time: synthesis time budget per run, s (None: none).
        synthesis_demos: synthesis demonstration budget per run (None: none). With neither
            budget there is no synthesis.
        synthesis_seeds: synthesis runs per demonstrator, for the first this many seeds.
        executor: ``"local"``, ``"process"`` or ``"ray"``; ``workers``: its processes / CPUs.
        per_link: certify per-link radii too.
        progress: show progress bars (only when stderr is a terminal).
    """

    scenario: str = "paper-5r"
    demonstrators: tuple[str, ...] = ("RRT", "RRTConnect")
    samples: int = 30
    seeds: tuple[int, ...] = (0,)
    plan_time: float = 5.0
    kinodynamic_time: float = 10.0
    synthesis_time: float | None = 60.0
    synthesis_demos: int | None = None
    synthesis_seeds: int = 1
    executor: str = "local"
    workers: int = 1
    per_link: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        from ej_gym.synthesis.executors import EXECUTORS

        specs = [parse_demonstrator(d) for d in self.demonstrators]
        if not specs:
            raise ValueError("ComparisonConfig.demonstrators: give at least one demonstrator")
        labels = tuple(dict.fromkeys(s.label for s in specs))
        object.__setattr__(self, "demonstrators", labels)
        seeds = tuple(self.seeds)
        if not seeds or any(bad_int(s, 0) for s in seeds) or len(set(seeds)) != len(seeds):
            raise ValueError(
                f"ComparisonConfig.seeds: need distinct integers >= 0, got {self.seeds!r}"
            )
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        for name, low in (("samples", 1), ("workers", 1), ("synthesis_seeds", 0)):
            if bad_int(getattr(self, name), low):
                raise ValueError(
                    f"ComparisonConfig.{name}: must be an integer >= {low}, got "
                    f"{getattr(self, name)!r}"
                )
        if self.synthesis_seeds > len(seeds):
            raise ValueError(
                f"ComparisonConfig.synthesis_seeds: {self.synthesis_seeds} > {len(seeds)} seeds"
            )
        for name in ("plan_time", "kinodynamic_time"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ComparisonConfig.{name}: must be a number > 0 s, got {value!r}")
        if self.synthesis_time is not None and not (
            math.isfinite(self.synthesis_time) and self.synthesis_time > 0
        ):
            raise ValueError(
                f"ComparisonConfig.synthesis_time: must be > 0 s or None, got "
                f"{self.synthesis_time!r}"
            )
        if self.synthesis_demos is not None and bad_int(self.synthesis_demos, 1):
            raise ValueError(
                f"ComparisonConfig.synthesis_demos: must be an integer >= 1 or None, got "
                f"{self.synthesis_demos!r}"
            )
        if self.executor not in EXECUTORS:
            raise ValueError(
                f"ComparisonConfig.executor: {self.executor!r} is not one of {EXECUTORS}"
            )

    @property
    def specs(self) -> tuple[DemonstratorSpec, ...]:
        """The demonstrator specifications, parsed."""
        return tuple(parse_demonstrator(d) for d in self.demonstrators)

    @property
    def synthesis(self) -> bool:
        """Whether there are synthesis runs (a budget and ``synthesis_seeds >= 1``)."""
        budget = self.synthesis_time is not None or self.synthesis_demos is not None
        return budget and self.synthesis_seeds >= 1

    def fixed_settings(self, scenario: Any) -> dict[str, Any]:
        """The settings a resumed comparison must share (``comparison.json``)."""
        return {
            "scenario": scenario.name,
            "scenario_fingerprint": scenario.fingerprint(),
            "plan_time": float(self.plan_time),
            "kinodynamic_time": float(self.kinodynamic_time),
            "per_link": bool(self.per_link),
            "synthesis_time": self.synthesis_time,
            "synthesis_demos": self.synthesis_demos,
        }


def bad_int(value: Any, low: int) -> bool:
    """Whether ``value`` is not an integer >= ``low`` (a bool is not an integer here)."""
    return isinstance(value, bool) or not isinstance(value, int | np.integer) or bool(value < low)
