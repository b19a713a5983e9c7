"""The settings of a synthesis run, in one frozen value: :class:`SynthesisConfig`, each setting
declared once.

Every option of :func:`~ej_gym.synthesis.synthesize` that is a plain value is a field of
:class:`SynthesisConfig`, and each field carries its description in its metadata (a
:class:`Setting`: what it means, its unit, the values it takes, what ``None`` means, the
command-line option that sets it and whether a resumed run must share it). Everything else is
generated from that one declaration: the checks at construction (the error names the field),
the keywords of :func:`~ej_gym.synthesis.synthesize`, the ``ej-gym synthesize`` options
(:mod:`ej_gym.cli.synthesize`), the settings a report records
(:func:`~ej_gym.synthesis.report.run_settings`), the settings a resumed run must share
(:data:`~ej_gym.synthesis.resume.RESUME_KEYS`) and the settings table of ``docs/cli.md``
(:func:`settings_markdown`). A new setting is one new field.

The objects a run works with (the scenario, the demonstrator, the executor, an empty coverage to
fill, the checkpoint callback, the run to resume) stay arguments of
:func:`~ej_gym.synthesis.synthesize`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ej_gym.synthesis.strategy import CELL_ORDERS, FLUSH, STRATEGIES

__all__ = [
    "AHEAD_SHARE",
    "AHEAD_WINDOW",
    "CONFIG_FIELDS",
    "RECOUNT_CHUNK",
    "REUSE_WINDOW",
    "Setting",
    "SynthesisConfig",
    "check_setting",
    "config_for",
    "range_text",
    "setting_of",
    "settings_markdown",
    "with_legacy",
]

_OWNER = "SynthesisConfig"

REUSE_WINDOW = 16
"""With ``reuse_paths``: how many of the latest certified planned demonstrations the offered
path is chosen from (the one with the largest radius)."""

RECOUNT_CHUNK = 256
"""With ``recount_share``: the final recounts made between two looks at the clock."""

FINAL_NODES = 3000
"""With ``recount_share``: the nodes of each deeper count made first
(:meth:`ej_gym.coverage.boxes.BoxCoverage.count_deeper`), ten times the deep counts' default."""

FINAL_SHARE = 1e-6
"""With ``recount_share``: the least slab share of each deeper count (the deep counts' is
``1e-4``)."""

FINAL_CHUNK = 64
"""With ``recount_share``: the deeper counts made between two looks at the clock."""

AHEAD_WINDOW = 32
"""With ``lookahead``: the latest records whose certified gain per demonstration decides whether
a round is proposed ahead (the loop's rounds in flight)."""

AHEAD_SHARE = 0.05
"""With ``lookahead``: a round is proposed ahead only while the demonstrations in flight are
expected to certify at most this share of what is left uncertified."""

SAME = "<same>"
"""The :attr:`Setting.cli_default` of a setting whose option has the field's default."""

KINDS = ("int", "float", "bool", "flag", "choice", "text")
"""The kinds of :class:`Setting`: an integer, a finite number, a bool (``bool`` or
``numpy.bool_`` only), a flag (any value, taken by its truth), one of fixed strings or a
non-empty string (text)."""


@dataclasses.dataclass(frozen=True)
class Setting:
    """How one :class:`SynthesisConfig` field is described, checked and offered on the command
    line (its ``dataclasses.field`` metadata, key ``"setting"``).

    Attributes:
        help: what it does, in plain words (the command line's help and the docs' table).
        kind: one of :data:`KINDS`.
        unit: its unit (``"s"``), or ``""`` for a count, a share or a name.
        low, high: the range of a number (None: unbounded on that side).
        open_low, open_high: whether that bound is excluded.
        choices: the values of a ``"choice"``.
        none: what ``None`` means, or None when ``None`` is not a value of it.
        option: the ``ej-gym synthesize`` option that sets it (``--time-limit``), or None when
            the command line does not offer it.
        off_option: of a bool: the option that turns it off (``--no-refine``).
        cli_default: the option's default when it differs from the field's (the command line
            has a time limit by default); :data:`SAME` otherwise.
        cli_none: what the option's ``None`` (or 0 with ``zero_is_none``) means, when it
            differs from ``none``.
        zero_is_none: the option takes 0 for None (``--time-limit 0``: no limit).
        applies: the strategies it applies to (the report records None for the others); empty:
            all.
        replayed: a resumed run must share it (it shapes the records; the budgets and the
            target do not).
        recorded: the report records it among its settings.
        legacy: of a replayed setting added after runs were recorded without it: ``(value,)``,
            the value those runs had (a resumed run compares and continues with it,
            :func:`with_legacy`); ``()`` for a setting every recorded run has.
        details: more on it for the docs' table (markdown), or ``""``.
    """

    help: str
    kind: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()
    none: str | None = None
    option: str | None = None
    off_option: str | None = None
    cli_default: Any = SAME
    cli_none: str | None = None
    zero_is_none: bool = False
    applies: tuple[str, ...] = ()
    replayed: bool = False
    recorded: bool = True
    legacy: tuple[Any, ...] = ()
    details: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Setting: kind must be one of {KINDS}, got {self.kind!r}")
        if len(self.legacy) > 1 or (self.legacy and not self.replayed):
            raise ValueError("Setting: legacy is (value,) of a replayed setting, or ()")
        if not self.help.strip():
            raise ValueError("Setting: help must say what the setting does")

    @property
    def has_cli_default(self) -> bool:
        """Whether the option's default differs from the field's."""
        return not (isinstance(self.cli_default, str) and self.cli_default == SAME)


def _setting(default: Any, help: str, kind: str, **described: Any) -> Any:
    """A :class:`SynthesisConfig` field with its :class:`Setting` in the metadata."""
    return dataclasses.field(
        default=default, metadata={"setting": Setting(help=help, kind=kind, **described)}
    )


def with_legacy(recorded: dict[str, Any]) -> dict[str, Any]:
    """``recorded`` (a report's ``settings`` or a command's recorded options) with the value
    of each setting it lacks that runs recorded before the setting existed had
    (:attr:`Setting.legacy`), where the setting applies to the recorded strategy (default
    ``"boxes"``); what it has is kept."""
    out = dict(recorded)
    strategy = out.get("strategy", "boxes")
    for name in CONFIG_FIELDS:
        s = setting_of(name)
        if s.legacy and name not in out and (not s.applies or strategy in s.applies):
            out[name] = s.legacy[0]
    return out


def _is_int(value: Any) -> bool:
    """Whether ``value`` is an integer (numpy's too), not a bool."""
    return not isinstance(value, bool | np.bool_) and isinstance(value, int | np.integer)


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (numpy's too), not a bool."""
    return not isinstance(value, bool | np.bool_) and isinstance(
        value, int | float | np.integer | np.floating
    )


def _fmt(bound: float) -> str:
    return f"{bound:g}"


def range_text(s: Setting) -> str:
    """The values a setting takes, in words: ``"a number in (0, 1]"``, ``"an integer >= 1"``,
    ``"one of 'boxes', 'cells', 'balls'"``, ``"a bool"``."""
    if s.kind in ("bool", "flag"):
        return "a bool"
    if s.kind == "text":
        return "a non-empty string"
    if s.kind == "choice":
        return "one of " + ", ".join(repr(c) for c in s.choices)
    noun = "an integer" if s.kind == "int" else "a finite number"
    if s.low is not None and s.high is not None:
        left = "(" if s.open_low else "["
        right = ")" if s.open_high else "]"
        noun = "an integer" if s.kind == "int" else "a number"
        return f"{noun} in {left}{_fmt(s.low)}, {_fmt(s.high)}{right}"
    if s.low is not None:
        return f"{noun} {'>' if s.open_low else '>='} {_fmt(s.low)}"
    if s.high is not None:
        return f"{noun} {'<' if s.open_high else '<='} {_fmt(s.high)}"
    return noun


def _in_range(s: Setting, value: float) -> bool:
    if not math.isfinite(value):
        return False
    if s.low is not None and (value < s.low or (s.open_low and value == s.low)):
        return False
    return not (s.high is not None and (value > s.high or (s.open_high and value == s.high)))


def check_setting(name: str, s: Setting, value: Any) -> Any:
    """``value`` checked against ``s`` and normalised: integers as ``int``, numbers as
    ``float``, bools and flags as ``bool``, text without surrounding blanks.

    Raises:
        ValueError: ``"<name> must be <range_text>, got <value>"`` (``(or None)`` added when
            None is a value of it).
    """
    if value is None and s.none is not None:
        return None
    ok = False
    if s.kind == "int":
        ok = _is_int(value) and _in_range(s, float(value))
        result: Any = int(value) if ok else None
    elif s.kind == "float":
        ok = _is_number(value) and _in_range(s, float(value))
        result = float(value) if ok else None
    elif s.kind == "bool":
        ok = isinstance(value, bool | np.bool_)
        result = bool(value) if ok else None
    elif s.kind == "flag":
        ok, result = True, bool(value)
    elif s.kind == "text":
        ok = isinstance(value, str) and bool(value.strip())
        result = value.strip() if ok else None
    else:
        ok = isinstance(value, str) and value in s.choices
        result = value
    if not ok:
        also = " (or None)" if s.none is not None else ""
        raise ValueError(f"{name} must be {range_text(s)}{also}, got {value!r}")
    return result


@dataclasses.dataclass(frozen=True)
class SynthesisConfig:
    """The settings of a :func:`~ej_gym.synthesis.synthesize` run (frozen; checked at
    construction, the error naming the field; :meth:`replace` makes a checked copy).

    Each field is described once, in its metadata (:func:`setting_of`: its meaning, unit,
    range, what None means and its command-line option); the settings table of ``docs/cli.md``
    is generated from it (:func:`settings_markdown`). Integers given as numpy integers are
    stored as ``int``, numbers as ``float`` and bools as ``bool``.

    Raises:
        ValueError: a field out of its range or of the wrong type (the message names it), or
            neither ``max_demonstrations`` nor ``time_limit`` set.
    """

    target_coverage: float = _setting(
        0.99, "stop once the certified fraction of Init (a proven lower bound) reaches this",
        "float", low=0.0, high=1.0, open_low=True, option="--target",
    )  # fmt: skip
    max_demonstrations: int | None = _setting(
        100, "stop after this many demonstrations", "int", low=0, none="no limit",
        option="--max-demos", cli_default=None, zero_is_none=True,
        details="At least one of `max_demonstrations` and `time_limit` must be set.",
    )  # fmt: skip
    time_limit: float | None = _setting(
        None, "the deadline of the run: no demonstration starts after it, those in flight "
        "finish, then the run stops and writes what it did", "float", unit="s", low=0.0,
        none="no limit", option="--time-limit", cli_default=120.0, zero_is_none=True,
        details="A round started before the deadline ends within one demonstration's time: "
        "its demonstrations not yet started when the deadline passes are not started (and not "
        "recorded). The final estimate, the files and the figures come after it.",
    )  # fmt: skip
    seed: int = _setting(
        0, "seeds the start points and each demonstration", "int", low=0, option="--seed",
        replayed=True,
        details="The proposals use `default_rng(seed)`, demonstration `i` uses "
        "`default_rng([seed, i])`.",
    )  # fmt: skip
    workers: int | None = _setting(
        None, "start points per round, demonstrated in parallel", "int", low=1,
        none="the executor's workers: 1 for local, one per CPU for the others",
        cli_none="one per CPU", option="--workers", replayed=True,
        details="The same `seed` and `workers` give the same controller whatever the executor.",
    )  # fmt: skip
    per_link: bool = _setting(
        False, "certify per-link radii too (the box certificate usually holds far more, and the "
        "per-link program costs a convex solve per demonstration)", "flag",
        option="--per-link", off_option="--single-ball", replayed=True,
    )  # fmt: skip
    samples_per_period: int = _setting(
        8, "the certificate's geometry sub-samples per control period", "int", low=1,
        option="--samples-per-period", replayed=True,
    )  # fmt: skip
    estimate_samples: int = _setting(
        2000, "Monte Carlo samples of the coverage estimate recorded after the demonstrations "
        "(the same points every time, so it never decreases)", "int", low=1,
        option="--estimate-samples", replayed=True,
    )  # fmt: skip
    estimate_every: int = _setting(
        1, "estimate the coverage after every k-th demonstration (and the last)", "int", low=1,
        option="--estimate-every", replayed=True,
    )  # fmt: skip
    final_estimate_samples: int = _setting(
        20_000, "Monte Carlo samples of the final coverage estimate in the report", "int",
        low=1, option="--final-estimate-samples",
    )  # fmt: skip
    progress: bool = _setting(
        False, "show a progress bar (on a terminal only)", "flag", recorded=False,
        details="The command line draws one when stderr is a terminal (`--no-progress`: none).",
    )  # fmt: skip
    strategy: str = _setting(
        "boxes", "where the demonstrations start: boxes, the uncovered box of the exact box "
        "coverage with the most uncredited volume (a box left whole is split in two); cells, "
        "the centre of the largest uncertified dyadic cell (split to each ball's size); balls, "
        "the uncovered point farthest from every ball", "choice", choices=STRATEGIES,
        option="--strategy", replayed=True,
    )  # fmt: skip
    cell_order: str = _setting(
        "largest", "cells strategy: largest uncertified cells first (the fewest demonstrations "
        "to a high target) or fitted, the cells already split to their ball's size first "
        "(certified progress early, more demonstrations in all)", "choice",
        choices=CELL_ORDERS, option="--cell-order", applies=("cells",), replayed=True,
    )  # fmt: skip
    max_splits: int = _setting(
        6, "cells strategy: most halvings of one split of a cell", "int", low=1,
        option="--max-splits", applies=("cells",), replayed=True,
    )  # fmt: skip
    max_failed_splits: int = _setting(
        3, "boxes and cells strategies: a region whose demonstrations fail this many "
        "generations in a row is given up (left uncovered)", "int", low=1,
        option="--max-failed-splits", applies=("boxes", "cells"), replayed=True,
        details="A failed demonstration halves its box (cell); the report counts the regions "
        "given up in `settings[\"boxes_given_up\"]` / `[\"cells_given_up\"]`.",
    )  # fmt: skip
    flush: float = _setting(
        FLUSH, "boxes strategy: move each start point from its region's centre towards Init's "
        "centre while a box of this share of the recent certified half-widths still holds the "
        "region (0: the region's centre)", "float", low=0.0, high=1.0, option="--flush",
        applies=("boxes",), replayed=True, legacy=(0.0,),
    )  # fmt: skip
    checkpoint_every: float = _setting(
        10.0, "the least time between two checkpoints of the run (nine times the last one's "
        "duration, if longer; 0: after every round)", "float", unit="s", low=0.0,
        option="--checkpoint-every", recorded=False,
    )  # fmt: skip
    handle_signals: bool = _setting(
        True, "SIGINT and SIGTERM end the run after the round being demonstrated instead of "
        "raising (in the main thread only)", "flag", recorded=False,
        details="The command line always handles them: Ctrl-C keeps what was done. Rounds "
        "proposed ahead of it (`lookahead`) are given up; a resumed run proposes them again.",
    )  # fmt: skip
    refine: bool = _setting(
        False, "refine every certified demonstration for a larger certified box (local "
        "deformations of its signal, each certified from scratch)", "bool",
        option="--refine", off_option="--no-refine", replayed=True,
        details="The gain is recorded per demonstration (`refine_gain`) and the time as the "
        "`refine` stage.",
    )  # fmt: skip
    refine_candidates: int = _setting(
        4, "with refine: most deformed signals certified per demonstration", "int", low=1,
        option="--refine-candidates", replayed=True, recorded=False,
        details="A count, not a time, so the run stays deterministic; recorded in the "
        "report as `settings[\"refine\"][\"max_candidates\"]`.",
    )  # fmt: skip
    reuse_paths: bool = _setting(
        False, "try an earlier demonstration's path (of the latest certified planned ones, the "
        "one with the largest radius) from every other new start before planning (OMPL "
        "geometric planners only)", "bool", option="--reuse-paths",
        off_option="--no-reuse-paths", replayed=True, legacy=(False,),
        details=f"The path is chosen among the latest {REUSE_WINDOW} certified planned "
        "demonstrations; it depends on the records alone, so runs stay deterministic and "
        "resumable. Other demonstrators ignore it.",
    )  # fmt: skip
    recount_share: float = _setting(
        0.0, "with a time limit: the share of it kept at the end for counting again, deeper, "
        "the boxes with the most volume not proven covered (boxes strategy with deep counts, "
        "beyond 12 Init dimensions; 0: none)", "float", low=0.0, high=1.0, open_high=True,
        option="--recount-share",
        details="Once `(1 - recount_share) x time_limit` has passed no round starts: the "
        "boxes are counted deeper, then the deep-counted boxes that certified boxes met since "
        "their last count are recounted, until the target, the time limit, a signal, or none "
        "is left; then the run ends (`SynthesisReport.final_recounts`).",
    )  # fmt: skip

    lookahead: int = _setting(
        1, "rounds proposed ahead of the coverage: a round's start points are "
        "chosen, and its demonstrations handed to the workers, before the balls of the "
        "lookahead rounds before it are added (their boxes are left out of it), so the workers "
        "demonstrate while the coverage is updated (0: each round waits for the balls of the "
        "one before)", "int", low=0, high=8, option="--lookahead", applies=("boxes",),
        replayed=True, legacy=(0,),
        details=f"Rounds are proposed ahead only once the run has {AHEAD_WINDOW} records and "
        "the demonstrations in flight, at the certified gain per demonstration of the latest "
        f"ones, would take at most {100 * AHEAD_SHARE:g} % of what is left uncertified, and "
        "only as full rounds (early in a run each round waits for the one before). Every ball "
        "is certified from its own demonstration as without it. The proposals depend on the "
        "records alone, so a run stays deterministic for a `seed` and `workers` and resumes "
        "exactly.",
    )  # fmt: skip
    adaptive_counts: bool = _setting(
        True, "with deep counts (beyond 12 Init dimensions): between rounds, spend the run's time "
        "on recounts, deeper counts or demonstrations by the certified fraction each gained per "
        "second lately", "bool", option="--adaptive-counts",
        off_option="--no-adaptive-counts", applies=("boxes",),
        details="Each chunk of counts made is recorded (`SynthesisReport.schedule`), and a "
        "resumed run makes the recorded ones again at the same points whatever this setting, "
        "so it replays what was demonstrated. The counts are proven lower bounds like every "
        "deep count (`docs/theory.md#deep-counts`).",
    )  # fmt: skip
    ray_address: str | None = _setting(
        None, "the Ray cluster the 'ray' executor joins (ray.init(address=...)): 'auto', "
        "'HEAD:6379' or 'ray://HEAD:10001'", "text",
        none="a local Ray started by the executor (or the one this process runs)",
        option="--ray-address", recorded=False,
        details="Only with the `ray` executor (the command line's `--executor auto` picks it "
        "when this is given). Every node needs ej-gym installed; `workers` sets the start "
        "points per round.",
    )  # fmt: skip

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            try:
                value = check_setting(f.name, setting_of(f.name), getattr(self, f.name))
            except ValueError as exc:
                raise ValueError(f"{_OWNER}: {exc}") from None
            object.__setattr__(self, f.name, value)
        if self.max_demonstrations is None and self.time_limit is None:
            raise ValueError(
                f"{_OWNER}: give max_demonstrations or time_limit (the run is unbounded)"
            )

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

_SETTINGS: dict[str, Setting] = {
    f.name: f.metadata["setting"] for f in dataclasses.fields(SynthesisConfig)
}
_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(SynthesisConfig)}


def setting_of(name: str) -> Setting:
    """The :class:`Setting` of a :class:`SynthesisConfig` field.

    Raises:
        KeyError: no such field.
    """
    return _SETTINGS[name]


def config_for(owner: str, **settings: Any) -> SynthesisConfig:
    """``SynthesisConfig(**settings)``, a bad value's error prefixed by ``owner`` (the public
    function the settings were given to) instead of the class name.

    Raises:
        TypeError: an unknown setting (the closest name suggested).
        ValueError: a bad value (the message names the setting).
    """
    unknown = [k for k in settings if k not in _SETTINGS]
    if unknown:
        import difflib

        hints = []
        for name in unknown:
            close = difflib.get_close_matches(name, CONFIG_FIELDS, n=1)
            hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise TypeError(f"{owner}: unknown setting {', '.join(hints)}")
    try:
        return SynthesisConfig(**settings)
    except ValueError as exc:
        text = str(exc).removeprefix(f"{_OWNER}: ")
        raise ValueError(f"{owner}: {text}") from None


def _default_text(value: Any, none: str | None) -> str:
    if value is None:
        return none or "None"
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, str):
        return f"`{value}`"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _cell(text: str) -> str:
    return " ".join(text.replace("|", "/").split())


def settings_markdown() -> str:
    """The settings table of ``docs/cli.md``, generated from the :class:`SynthesisConfig`
    metadata: one row per field with its ``ej-gym synthesize`` option, its defaults in
    :func:`~ej_gym.synthesis.synthesize` and on the command line, its unit, its range and what
    it does (a trailing newline included)."""
    lines = [
        "| setting | option | default | command-line default | unit | values | what it does |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in CONFIG_FIELDS:
        s = _SETTINGS[name]
        default = _DEFAULTS[name]
        if s.option is None:
            option, cli = "-", "-"
        elif s.kind in ("bool", "flag"):
            option = f"`{s.option}`" + (f" / `{s.off_option}`" if s.off_option else "")
            cli = _default_text(s.cli_default if s.has_cli_default else default, None)
        else:
            option = f"`{s.option}`"
            cli_value = s.cli_default if s.has_cli_default else default
            cli = _default_text(cli_value, s.cli_none or s.none)
            if s.zero_is_none and cli_value is not None:
                cli += " (0: " + (s.cli_none or s.none or "none") + ")"
        values = range_text(s) + (f", or None ({s.none})" if s.none is not None else "")
        what = s.help[0].upper() + s.help[1:] + "."
        if s.applies:
            what += f" Applies to the {' and '.join(s.applies)} strateg" + (
                "ies." if len(s.applies) > 1 else "y."
            )
        if s.replayed:
            what += " A resumed run keeps it."
        if s.legacy:
            what += (
                f" A run recorded before the setting existed resumes with "
                f"{_default_text(s.legacy[0], s.none)}."
            )
        if s.details:
            what += " " + s.details
        row = [
            f"`{name}`", option, _default_text(default, s.none), cli, s.unit or "-",
            values, what,
        ]  # fmt: skip
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    return "\n".join(lines) + "\n"
