"""Start-point strategies: what a synthesis run demonstrates from next, by name.

A strategy works on one coverage representation and holds a run's state about it. It is an object
of the :class:`StartPoints` protocol: :meth:`~StartPoints.propose` gives a round's start points
from the coverage as it is at the round's start; after each demonstration of the round, in index
order, :meth:`~StartPoints.credit` is called before its ball (if any) is added to the coverage and
:meth:`~StartPoints.settle` after (with the ball, or None when the demonstration failed), so the
strategy can split or give up what it proposed. A strategy may also propose a round *ahead*:
``propose_ahead(size, in_flight)`` (optional, read with :func:`propose_ahead`) gives a round's
start points while the proposals ``in_flight`` are still being demonstrated (their balls not yet
added), or None when it cannot give a full round of ``size`` points that way; synthesis then
hands the round to the workers before the coverage is updated with the rounds in flight.
Strategies are registered by name with an entry point (``"module:attr"``, imported when one is
made, or the factory itself) called as ``factory(coverage, settings)`` with the run's
:class:`StrategySettings`; the built-in ones are ``"boxes"``
(:mod:`~ej_gym.coverage.box_proposals`), ``"cells"`` (:mod:`~ej_gym.coverage.cell_proposals`)
and ``"balls"`` (:mod:`~ej_gym.coverage.ball_proposals`). A new strategy is one module registered by
:func:`register_strategy`; :func:`~ej_gym.synthesis.synthesize` takes its name.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from types import MappingProxyType
from typing import Any, NamedTuple, Protocol, overload, runtime_checkable

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.coverage.base import Coverage

__all__ = [
    "COVERAGE_METHODS",
    "FLUSH",
    "STRATEGIES",
    "STRATEGY_ENTRIES",
    "Proposal",
    "StartPoints",
    "StrategyEntry",
    "StrategySettings",
    "make_start_points",
    "propose_ahead",
    "register_strategy",
    "strategy_entry",
]


FLUSH = 0.85
"""The default :attr:`StrategySettings.flush`: the share of the recent certified boxes'
half-widths that a ``"boxes"`` start point is moved by
(:func:`~ej_gym.coverage.box_proposals.flush_start`)."""


class Proposal(NamedTuple):
    """One round's start points.

    Attributes:
        points: the Init points to demonstrate from, in index order.
        times: s spent proposing each (one more than ``points`` when the last probe found no
            uncovered point).
        keys: what each point was proposed for, the strategy's own (``"boxes"``: the box id;
            ``"cells"``: the cell row); may be empty.
    """

    points: list[np.ndarray]
    times: list[float]
    keys: list[int]


@runtime_checkable
class StartPoints(Protocol):
    """A run's start-point strategy (see the module docstring).

    Attributes:
        refine_partition: whether the coverage refines itself as balls are added
            (``coverage.add(ball, refine=...)``); False for a strategy that splits it itself.
        exhausted: the run's stop reason when a round finds no start point (one of
            :data:`~ej_gym.synthesis.report.STOP_REASONS`).
    """

    @property
    def refine_partition(self) -> bool:
        """Whether the coverage refines itself as balls are added."""
        ...

    @property
    def exhausted(self) -> str:
        """The stop reason when a round finds no start point."""
        ...

    def propose(self, size: int) -> Proposal:
        """Up to ``size`` start points from the coverage as it is at the round's start."""
        ...

    def credit(self, proposal: Proposal, j: int) -> None:
        """Before point ``j``'s ball is added to the coverage (only when it has one)."""
        ...

    def settle(self, proposal: Proposal, j: int, ball: CertifiedBall | None) -> None:
        """After point ``j``'s demonstration: its ball (added to the coverage), or None."""
        ...


def propose_ahead(starts: Any, size: int, in_flight: Sequence[Proposal]) -> Proposal | None:
    """A round of ``size`` start points proposed while the proposals ``in_flight`` are being
    demonstrated: ``starts.propose_ahead(size, in_flight)`` for a strategy that has it, else None
    (the caller waits for the rounds in flight and proposes afresh). A strategy's own method
    must depend only on the coverage and its own state (so runs stay deterministic), leave out
    what the rounds in flight were proposed for, and return None rather than fewer than
    ``size`` points."""
    own = getattr(starts, "propose_ahead", None)
    if not callable(own):
        return None
    proposal: Proposal | None = own(size, in_flight)
    if proposal is not None and len(proposal.points) < size:
        return None
    return proposal


@dataclasses.dataclass(frozen=True)
class StrategySettings:
    """The settings of a run that the strategies read (each reads its own; the fields are those
    of :class:`~ej_gym.synthesis.SynthesisConfig` of the same names).

    Attributes:
        cell_order: ``"cells"``: which uncertified cells first (``"largest"`` or ``"fitted"``).
        max_splits: ``"cells"``: most halvings of one split.
        max_failed_splits: ``"boxes"``, ``"cells"``: failed generations in a row before a
            region is given up.
        flush: ``"boxes"``: the share of the recent certified half-widths a start point is moved
            by towards Init's centre, in ``[0, 1]`` (0: the region's centre).
        rng: ``"balls"``: the run's generator of probes (or a seed for ``default_rng``).

    Raises:
        ValueError: ``flush`` outside ``[0, 1]``.
    """

    cell_order: str = "largest"
    max_splits: int = 6
    max_failed_splits: int = 3
    flush: float = FLUSH
    rng: Any = None

    def __post_init__(self) -> None:
        flush = self.flush
        if not (isinstance(flush, float | int) and not isinstance(flush, bool) and 0 <= flush <= 1):
            raise ValueError(f"StartPoints: flush must be in [0, 1], got {flush!r}")


@dataclasses.dataclass(frozen=True)
class StrategyEntry:
    """One registered start-point strategy.

    Attributes:
        name: what :func:`~ej_gym.synthesis.synthesize` takes as ``strategy``.
        entry_point: ``"module:attr"`` or the factory, called as ``factory(coverage, settings)``.
        coverage: the coverage a run of this strategy gets by default (a registered name,
            :func:`~ej_gym.coverage.registry.make_coverage`).
        coverages: the coverages it works on (``method`` names); None: any.
        description: one line, for help texts.
    """

    name: str
    entry_point: str | Callable[[Coverage, StrategySettings], StartPoints]
    coverage: str
    coverages: tuple[str, ...] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or ":" in self.name:
            raise ValueError(
                f"register_strategy: name must be a non-empty string without ':', got {self.name!r}"
            )
        if isinstance(self.entry_point, str):
            module, sep, attr = self.entry_point.partition(":")
            if not (module and sep and attr):
                raise ValueError(
                    "register_strategy: entry_point must be 'module:attr', got "
                    f"{self.entry_point!r}"
                )
        elif not callable(self.entry_point):
            raise ValueError(
                f"register_strategy: entry_point must be 'module:attr' or a factory, got "
                f"{self.entry_point!r}"
            )
        if not isinstance(self.coverage, str) or not self.coverage:
            raise ValueError(f"register_strategy: coverage must be a name, got {self.coverage!r}")
        if self.coverages is not None and self.coverage not in self.coverages:
            raise ValueError(
                f"register_strategy: its default coverage {self.coverage!r} must be among "
                f"coverages {self.coverages}"
            )

    def takes(self, method: str) -> bool:
        """Whether the strategy works on a coverage of this ``method``."""
        return self.coverages is None or method in self.coverages

    def factory(self) -> Callable[[Coverage, StrategySettings], StartPoints]:
        """The factory, its module imported.

        Raises:
            ValueError: an entry point that does not import.
        """
        if not isinstance(self.entry_point, str):
            return self.entry_point
        module, _, attr = self.entry_point.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(
                f"strategy {self.name!r}: entry point {self.entry_point!r} does not import ({exc})"
            ) from exc


_ENTRIES: dict[str, StrategyEntry] = {
    entry.name: entry
    for entry in (
        StrategyEntry(
            "boxes", "ej_gym.coverage.box_proposals:BoxStartPoints", "boxes", ("boxes",),
            "in the uncovered boxes of the exact box coverage with the most uncredited volume",
        ),
        StrategyEntry(
            "cells", "ej_gym.coverage.cell_proposals:CellStartPoints", "dyadic", ("dyadic",),
            "centres of the largest uncertified dyadic cells, split to each ball's size",
        ),
        StrategyEntry(
            "balls", "ej_gym.coverage.ball_proposals:BallStartPoints", "boxes", None,
            "the uncovered point farthest from every ball",
        ),
    )
}  # fmt: skip
STRATEGY_ENTRIES: Mapping[str, StrategyEntry] = MappingProxyType(_ENTRIES)
"""The registered strategies by name, in registration order (the first is the default)."""


def register_strategy(
    name: str,
    entry_point: str | Callable[[Coverage, StrategySettings], StartPoints],
    *,
    coverage: str,
    coverages: Sequence[str] | None = None,
    description: str = "",
    replace: bool = False,
) -> StrategyEntry:
    """Register a start-point strategy under ``name`` (see :class:`StrategyEntry`).

    Returns:
        The entry registered.

    Raises:
        ValueError: a bad entry, or a name registered already (without ``replace``).
    """
    entry = StrategyEntry(
        name, entry_point, coverage, None if coverages is None else tuple(coverages), description
    )
    have = _ENTRIES.get(name)
    if have is not None and have != entry and not replace:
        raise ValueError(f"register_strategy: {name!r} is registered already")
    _ENTRIES[name] = entry
    return entry


def strategy_entry(name: str) -> StrategyEntry:
    """The entry registered under ``name``.

    Raises:
        ValueError: an unknown name, naming the closest registered one.
    """
    try:
        return _ENTRIES[name]
    except (KeyError, TypeError):
        close = difflib.get_close_matches(str(name), list(_ENTRIES), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown start-point strategy {name!r}{hint}; registered: {tuple(_ENTRIES)}"
        ) from None


def make_start_points(name: str, coverage: Coverage, settings: StrategySettings) -> StartPoints:
    """The strategy registered under ``name`` for a run on ``coverage``.

    Raises:
        ValueError: an unknown name, or a coverage of a method the strategy does not take.
        TypeError: a factory that does not give a :class:`StartPoints`.
    """
    entry = strategy_entry(name)
    if not entry.takes(coverage.method):
        raise ValueError(
            f"strategy {name!r} needs a Coverage with method={entry.coverage!r}, got "
            f"method={coverage.method!r}"
        )
    starts = entry.factory()(coverage, settings)
    if not isinstance(starts, StartPoints):
        raise TypeError(
            f"strategy {name!r}: its factory gave a {type(starts).__name__}, not StartPoints "
            "(propose, credit, settle, refine_partition, exhausted)"
        )
    return starts


class _Names(Sequence[str]):
    """The registered strategy names, read live from the registry (a read-only sequence; ``in``,
    indexing and iteration see strategies registered later)."""

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[str, ...]: ...
    def __getitem__(self, i: int | slice) -> str | tuple[str, ...]:
        return tuple(_ENTRIES)[i]

    def __len__(self) -> int:
        return len(_ENTRIES)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in _ENTRIES

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_ENTRIES))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Sequence) and not isinstance(other, str):
            return tuple(self) == tuple(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return repr(tuple(_ENTRIES))


class _CoverageOf(Mapping[str, str]):
    """Strategy name -> the coverage it gets by default, read live from the registry."""

    def __getitem__(self, name: str) -> str:
        try:
            return _ENTRIES[name].coverage
        except (KeyError, TypeError):
            raise KeyError(name) from None

    def __len__(self) -> int:
        return len(_ENTRIES)

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_ENTRIES))

    def __repr__(self) -> str:
        return repr(dict(self))


STRATEGIES: Sequence[str] = _Names()
"""The registered start-point strategies' names (a live view of the registry; the first,
``"boxes"``, is the default): ``("boxes", "cells", "balls")`` and any registered since."""

COVERAGE_METHODS: Mapping[str, str] = _CoverageOf()
"""Strategy name -> the coverage (``method``) a run of it gets by default (a live view):
``"boxes"`` and ``"balls"`` get ``"boxes"``, ``"cells"`` ``"dyadic"`` (``"balls"`` takes any)."""
