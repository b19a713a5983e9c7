"""The settings of a synthesis run, in one frozen value: :class:`SynthesisConfig`.

Every option of :func:`~ej_gym.synthesis.synthesize` that is a plain value lives here, checked
once, at construction (the error names the field). The objects a run works with (the scenario,
the demonstrator, the executor, an empty coverage to fill, the checkpoint callback, the run to
resume) stay arguments of :func:`~ej_gym.synthesis.synthesize`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ej_gym.synthesis.strategy import CELL_ORDERS, FLUSH, STRATEGIES

__all__ = ["CONFIG_FIELDS", "RECOUNT_CHUNK", "REUSE_WINDOW", "SynthesisConfig", "config_for"]

_OWNER = "SynthesisConfig"

REUSE_WINDOW = 16
"""With ``reuse_paths``: how many of the latest certified planned demonstrations the offered
path is chosen from (the one with the largest radius)."""

RECOUNT_CHUNK = 256
"""With ``recount_share``: the final recounts made between two looks at the clock (at 20 links
about a second on two cores late in a run)."""

FINAL_NODES = 3000
"""With ``recount_share``: the nodes of each deeper count made first
(:meth:`ej_gym.coverage.boxes.BoxCoverage.count_deeper`), ten times the deep counts' default."""

FINAL_SHARE = 1e-6
"""With ``recount_share``: the least slab share of each deeper count (the deep counts' is
``1e-4``)."""

FINAL_CHUNK = 64
"""With ``recount_share``: the deeper counts made between two looks at the clock (at 20 links
about a second on two cores late in a run)."""


def _is_int(value: Any) -> bool:
    """Whether ``value`` is an integer (numpy's too), not a bool."""
    return not isinstance(value, bool | np.bool_) and isinstance(value, int | np.integer)


@dataclasses.dataclass(frozen=True)
class SynthesisConfig:
    """The settings of a :func:`~ej_gym.synthesis.synthesize` run (frozen; checked at
    construction, the error naming the field; :meth:`replace` makes a checked copy).

    Integers given as numpy integers are stored as ``int``, ``target_coverage`` and
    ``checkpoint_every`` as ``float`` and the flags ``per_link``, ``progress``,
    ``handle_signals``, ``refine`` and ``reuse_paths`` as ``bool``.

    Attributes:
        target_coverage: stop once the certified fraction of Init is at least this, in (0, 1].
        max_demonstrations: stop after this many demonstrations, an integer >= 0 (None: no
            limit).
        time_limit: stop after this many seconds, a finite number >= 0 (checked between
            rounds; None: no limit). At least one of ``max_demonstrations`` and ``time_limit``
            must be set.
        seed: seeds the proposals (``default_rng(seed)``) and each demonstration
            (``default_rng([seed, index])``); an integer >= 0.
        workers: start points per round, an integer >= 1 (None: the executor's ``workers``: 1
            for ``"local"``, ``os.cpu_count()`` for the others). The same ``seed`` and
            ``workers`` give the same controller whatever the executor.
        per_link: certify per-link radii too (off by default: the box holds far more, and the
            per-link program costs a convex solve per demonstration).
        samples_per_period: the certificate's geometry sub-samples per control period, >= 1.
        estimate_samples: Monte Carlo samples of the estimated coverage recorded after the
            demonstrations (the same points every time, so the estimate never decreases), >= 1.
        estimate_every: compute it after every k-th demonstration (and the last; unchanged
            coverage copies the previous value; otherwise None), >= 1.
        final_estimate_samples: samples of the final estimate in the report, >= 1.
        progress: show a progress bar (tqdm; also off when stderr is not a terminal).
        strategy: how start points are chosen, one of :data:`~ej_gym.synthesis.STRATEGIES`:
            ``"boxes"`` (default: demonstrate from the uncovered box of the exact box coverage
            with the most uncredited volume; a box left whole is split in two), ``"cells"``
            (the centre of the largest uncertified cell of the dyadic partition; a cell its own
            ball does not contain is split to the ball's size) or ``"balls"`` (the uncovered
            point farthest from every ball, :meth:`Coverage.next_uncovered`, with the
            coverage's own adaptive refinement).
        cell_order: ``"cells"``: which uncertified cells go first, one of
            :data:`~ej_gym.synthesis.CELL_ORDERS`: ``"largest"`` (default, breadth first: later
            cells are often certified by earlier balls without a demonstration of their own,
            the fewest demonstrations to a high target) or ``"fitted"`` (first the cells
            already split to their parent ball's size: certified coverage grows from the start
            even when balls are small, at the price of more demonstrations in all; for budgets
            that will not reach the target).
        max_splits: ``"cells"``: most halvings of one split (at most ``2^max_splits``
            children), >= 1.
        max_failed_splits: ``"boxes"`` and ``"cells"``: a box (cell) whose demonstration fails
            is halved; after this many failed generations in a row its region is given up (left
            uncovered, counted in ``settings["boxes_given_up"]`` / ``["cells_given_up"]``), >= 1.
        flush: ``"boxes"``: how far each start point is moved from its proposed region's
            centre towards Init's centre, as the share of the recent certified boxes'
            half-widths that must still hold the region
            (:func:`~ej_gym.coverage.box_proposals.flush_start`), in ``[0, 1]``; 0: the region's
            centre (the behaviour before this setting existed).
        checkpoint_every: s, the least time between two calls of the run's ``checkpoint``
            (nine times the last call's duration, if longer; 0: after every round), a finite
            number >= 0.
        handle_signals: SIGINT and SIGTERM end the run after its round instead of raising (in
            the main thread only).
        refine: refine every certified demonstration for a larger box
            (:func:`ej_gym.synthesis.refine.refine_demonstration`: local deformations of its signal,
            each certified from scratch, the largest valid box kept); the gain is recorded per
            demonstration (``refine_gain``) and the time as the ``"refine"`` stage. A bool.
        refine_candidates: with ``refine``: most deformed signals certified per demonstration
            (a count, not a time, so the run stays deterministic), an integer >= 1.
        reuse_paths: offer the demonstrations of odd index the path of an earlier one (of the
            latest :data:`REUSE_WINDOW` certified demonstrations that were planned, the one with
            the largest radius), for a demonstrator that takes a path hint (the OMPL geometric
            planners: :meth:`planners.ompl_geometric.OMPLDemonstrator.demonstrate`): the path
            from the new start is tried before planning, and planned only when it collides or
            fails a check; the even ones always plan. Every demonstration is certified from
            scratch all the same. The path offered depends on the records alone, so runs stay
            deterministic and resumable. A bool; other demonstrators ignore it.
        recount_share: with ``time_limit`` and a box coverage with deep counts: the share of
            the time limit kept for recounting at the end, in ``[0, 1)``. Once
            ``(1 - recount_share) x time_limit`` has passed, no round starts: the boxes with the
            most volume not proven covered are counted again deeper
            (:meth:`ej_gym.coverage.boxes.BoxCoverage.count_deeper`, :data:`FINAL_NODES` nodes,
            slabs down to :data:`FINAL_SHARE`), then the deep-counted boxes that certified boxes
            met since their last count are recounted, the most promising first
            (:meth:`ej_gym.coverage.boxes.BoxCoverage.recount`), until the target (the run then
            stops as having reached it), the time limit, a signal (the run then stops as
            interrupted), or none is left; then the run ends
            (``SynthesisReport.final_recounts``; demonstrations after them would start from a
            coverage that the replay of a resumed run cannot rebuild). 0: none.
            A run stopped by its target or another budget before then makes no final recounts,
            and a coverage without deep counts (up to 12 Init dimensions by default) keeps no
            share.

    Raises:
        ValueError: a field out of its range or of the wrong type (the message names it), or
            neither ``max_demonstrations`` nor ``time_limit`` set.
    """

    target_coverage: float = 0.99
    max_demonstrations: int | None = 100
    time_limit: float | None = None
    seed: int = 0
    workers: int | None = None
    per_link: bool = False
    samples_per_period: int = 8
    estimate_samples: int = 2000
    estimate_every: int = 1
    final_estimate_samples: int = 20_000
    progress: bool = False
    strategy: str = "boxes"
    cell_order: str = "largest"
    max_splits: int = 6
    max_failed_splits: int = 3
    flush: float = FLUSH
    checkpoint_every: float = 10.0
    handle_signals: bool = True
    refine: bool = False
    refine_candidates: int = 4
    reuse_paths: bool = False
    recount_share: float = 0.0

    def __post_init__(self) -> None:
        def fail(text: str) -> ValueError:
            return ValueError(f"{_OWNER}: {text}")

        def store(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        try:
            target = float(self.target_coverage)
        except (TypeError, ValueError):
            target = math.nan
        if not 0.0 < target <= 1.0:
            raise fail(f"target_coverage must be in (0, 1], got {self.target_coverage}")
        store("target_coverage", target)
        demos = self.max_demonstrations
        if demos is not None and not (_is_int(demos) and demos >= 0):
            raise fail(f"max_demonstrations must be an integer >= 0, got {demos!r}")
        store("max_demonstrations", None if demos is None else int(demos))
        limit = self.time_limit
        if limit is not None and not (
            isinstance(limit, int | float | np.integer | np.floating)
            and math.isfinite(limit)
            and limit >= 0
        ):
            raise fail(f"time_limit must be a finite number >= 0, got {limit}")
        if demos is None and limit is None:
            raise fail("give max_demonstrations or time_limit (the run is unbounded)")
        if not (_is_int(self.seed) and self.seed >= 0):
            raise fail(f"seed must be an integer >= 0, got {self.seed!r}")
        store("seed", int(self.seed))
        if self.workers is not None:
            if not (_is_int(self.workers) and self.workers >= 1):
                raise fail(f"workers must be an integer >= 1 (or None), got {self.workers!r}")
            store("workers", int(self.workers))
        for name in (
            "samples_per_period", "estimate_samples", "estimate_every",
            "final_estimate_samples", "max_splits", "max_failed_splits", "refine_candidates",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (_is_int(value) and value >= 1):
                raise fail(f"{name} must be an integer >= 1, got {value!r}")
            store(name, int(value))
        if self.strategy not in STRATEGIES:
            raise fail(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.cell_order not in CELL_ORDERS:
            raise fail(f"cell_order must be one of {CELL_ORDERS}, got {self.cell_order!r}")
        flush = self.flush
        if isinstance(flush, bool | np.bool_) or not (
            isinstance(flush, int | float | np.integer | np.floating)
            and math.isfinite(flush)
            and 0.0 <= flush <= 1.0
        ):
            raise fail(f"flush must be a number in [0, 1], got {flush!r}")
        store("flush", float(flush))
        if not isinstance(self.refine, bool | np.bool_):
            raise fail(f"refine must be a bool, got {self.refine!r}")
        store("refine", bool(self.refine))
        if not isinstance(self.reuse_paths, bool | np.bool_):
            raise fail(f"reuse_paths must be a bool, got {self.reuse_paths!r}")
        store("reuse_paths", bool(self.reuse_paths))
        share = self.recount_share
        if isinstance(share, bool | np.bool_) or not (
            isinstance(share, int | float | np.integer | np.floating)
            and math.isfinite(share)
            and 0.0 <= share < 1.0
        ):
            raise fail(f"recount_share must be a number in [0, 1), got {share!r}")
        store("recount_share", float(share))
        try:
            every = float(self.checkpoint_every)
        except (TypeError, ValueError):
            every = math.nan
        if not (math.isfinite(every) and every >= 0):
            raise fail(f"checkpoint_every must be a finite number >= 0, s, got "
                       f"{self.checkpoint_every!r}")  # fmt: skip
        store("checkpoint_every", every)
        for name in ("per_link", "progress", "handle_signals"):
            store(name, bool(getattr(self, name)))

    def replace(self, **changes: Any) -> SynthesisConfig:
        """A copy with ``changes`` (field names), checked like a new one.

        Raises:
            TypeError: an unknown field.
            ValueError: a bad value (the message names the field).
        """
        return dataclasses.replace(self, **changes)


CONFIG_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SynthesisConfig))
"""The names of the :class:`SynthesisConfig` fields (also keywords of
:func:`~ej_gym.synthesis.synthesize`)."""


def config_for(owner: str, **settings: Any) -> SynthesisConfig:
    """``SynthesisConfig(**settings)``, a bad value's error prefixed by ``owner`` (the public
    function the settings were given to) instead of the class name."""
    try:
        return SynthesisConfig(**settings)
    except ValueError as exc:
        text = str(exc).removeprefix(f"{_OWNER}: ")
        raise ValueError(f"{owner}: {text}") from None
