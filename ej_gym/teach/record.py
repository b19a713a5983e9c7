"""Recorded hand demonstrations: the waypoint file and :class:`TeachDemonstrator`, which replays it.

The file (``ej-gym teach`` writes it as ``waypoints.json``; format ``ej-gym-teach-waypoints``,
version 1; its fields and an example: ``docs/teach.md#files``) names the scenario (name and
:meth:`Scenario.fingerprint`) and holds, per demonstration, the rest configuration it starts from
and the waypoints visited after it (the arm's relative link angles, rad), with an informative
certificate summary. A demonstration is replayed exactly like
:class:`~ej_gym.demonstrators.protocol.WaypointDemonstrator` does it: rest-to-rest through the
waypoints at the scenario's joint speed and acceleration limits
(:func:`ej_gym.demonstrators.waypoints.waypoint_demonstration`), ``v = q_des'''' - K xi_des``. The
stored certificate summary is never trusted: a replay is certified again by whoever uses it.

:func:`load_waypoint_file` rejects, with a ``ValueError("<source>: <field>: <reason>")``, a file
that is not JSON, not an object, has another ``format`` or ``version``, lacks a field, has a
malformed ``scenario``, ``n_links`` or demonstration, an unknown field (at the top level, in
``scenario`` or in a demonstration), a row with another number of joints, a non-finite angle,
or (when a scenario is given) was recorded for another scenario (name or fingerprint).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ej_gym.demonstrators.protocol import Demonstration
from ej_gym.task.scenario import Scenario

__all__ = [
    "WAYPOINT_FORMAT",
    "WAYPOINT_VERSION",
    "TaughtDemonstration",
    "TeachDemonstrator",
    "WaypointRecording",
    "load_waypoint_file",
    "save_waypoint_file",
    "teach_demonstrator",
]

WAYPOINT_FORMAT = "ej-gym-teach-waypoints"
"""The ``format`` field of a waypoint file."""
WAYPOINT_VERSION = 1
"""The waypoint file version written by :func:`save_waypoint_file` (and the only one read)."""

_TOP_KEYS = ("format", "version", "scenario", "n_links", "demonstrations")


@dataclasses.dataclass(frozen=True, eq=False)
class TaughtDemonstration:
    """One hand demonstration: a start configuration and the waypoints visited after it.

    Attributes:
        start: (N,) rest configuration the demonstration starts from, rad.
        waypoints: (W, N) configurations visited after ``start``, rad, ``W >= 1``.
        certificate: the certificate summary recorded with it (plain Python values, e.g.
            ``valid``, ``delta``), or None. Informative only: replays are certified again.
    """

    start: np.ndarray
    waypoints: np.ndarray
    certificate: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        start = np.array(self.start, dtype=np.float64)
        wp = np.array(self.waypoints, dtype=np.float64)
        if start.ndim != 1 or start.shape[0] < 1:
            raise ValueError(f"TaughtDemonstration.start: must be (N,), got shape {start.shape}")
        if wp.ndim != 2 or wp.shape[0] < 1 or wp.shape[1] != start.shape[0]:
            raise ValueError(
                f"TaughtDemonstration.waypoints: must be (W >= 1, {start.shape[0]}), got shape "
                f"{wp.shape}"
            )
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(wp))):
            raise ValueError("TaughtDemonstration: start and waypoints must be finite")
        if self.certificate is not None and not isinstance(self.certificate, dict):
            raise ValueError("TaughtDemonstration.certificate: must be a dict or None")
        start.setflags(write=False)
        wp.setflags(write=False)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "waypoints", wp)

    @property
    def path(self) -> np.ndarray:
        """(W + 1, N) the start followed by the waypoints, rad."""
        return np.vstack([self.start, self.waypoints])

    @property
    def recorded_valid(self) -> bool:
        """Whether the recorded certificate summary says valid (False when none was recorded)."""
        return bool(self.certificate is not None and self.certificate.get("valid") is True)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats, strings)."""
        return {
            "start": self.start.tolist(),
            "waypoints": self.waypoints.tolist(),
            "certificate": None if self.certificate is None else _plain(self.certificate),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class WaypointRecording:
    """The content of a waypoint file.

    Attributes:
        scenario_name: the scenario's name.
        scenario_fingerprint: its :meth:`Scenario.fingerprint`.
        n_links: N.
        demonstrations: the demonstrations, in the order they were made (at least one).
    """

    scenario_name: str
    scenario_fingerprint: str
    n_links: int
    demonstrations: tuple[TaughtDemonstration, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "demonstrations", tuple(self.demonstrations))
        if not self.demonstrations:
            raise ValueError("WaypointRecording.demonstrations: needs at least one")
        for i, demo in enumerate(self.demonstrations):
            if demo.start.shape[0] != self.n_links:
                raise ValueError(
                    f"WaypointRecording.demonstrations[{i}]: has {demo.start.shape[0]} joints, "
                    f"n_links is {self.n_links}"
                )

    @classmethod
    def for_scenario(
        cls, scenario: Scenario, demonstrations: Sequence[TaughtDemonstration]
    ) -> WaypointRecording:
        """A recording of ``demonstrations`` tagged with ``scenario``'s name and fingerprint."""
        return cls(scenario.name, scenario.fingerprint(), scenario.n_links, tuple(demonstrations))

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats, strings)."""
        return {
            "format": WAYPOINT_FORMAT,
            "version": WAYPOINT_VERSION,
            "scenario": {"name": self.scenario_name, "fingerprint": self.scenario_fingerprint},
            "n_links": self.n_links,
            "demonstrations": [d.to_dict() for d in self.demonstrations],
        }

    def check_scenario(self, scenario: Scenario, source: str = "WaypointRecording") -> None:
        """Raise ``ValueError`` naming ``scenario`` when the recording is for another scenario."""
        if scenario.n_links != self.n_links:
            raise ValueError(
                f"{source}: n_links: the recording has {self.n_links} joints, scenario "
                f"{scenario.name!r} has {scenario.n_links}"
            )
        fp = scenario.fingerprint()
        if self.scenario_name != scenario.name or self.scenario_fingerprint != fp:
            raise ValueError(
                f"{source}: scenario: recorded for {self.scenario_name!r} (fingerprint "
                f"{self.scenario_fingerprint}), not {scenario.name!r} (fingerprint {fp})"
            )


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into Python values (for JSON)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def save_waypoint_file(path: str | os.PathLike[str], recording: WaypointRecording) -> Path:
    """Write ``recording`` as JSON (the format: ``docs/teach.md#files``); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_dumps(recording.to_dict()))
    return out


def _dumps(data: dict[str, Any]) -> str:
    """JSON of a recording's dict, one configuration per line (floats round-trip exactly)."""
    head = {k: data[k] for k in ("format", "version", "scenario", "n_links")}
    lines = ["{"] + [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    lines.append(' "demonstrations": [')
    demos = data["demonstrations"]
    for i, d in enumerate(demos):
        rows = ",\n".join(f"    {json.dumps(row)}" for row in d["waypoints"])
        lines += [
            "  {",
            f'   "start": {json.dumps(d["start"])},',
            f'   "waypoints": [\n{rows}\n   ],',
            f'   "certificate": {json.dumps(d["certificate"])}',
            "  }" + ("," if i + 1 < len(demos) else ""),
        ]
    lines += [" ]", "}"]
    return "\n".join(lines) + "\n"


def _angles(value: Any, n: int, source: str, field: str) -> np.ndarray:
    if not isinstance(value, list):
        raise ValueError(f"{source}: {field}: must be a list of {n} angles (rad)")
    if len(value) != n:
        raise ValueError(f"{source}: {field}: has {len(value)} joints, expected n_links = {n}")
    if not all(isinstance(a, int | float) and not isinstance(a, bool) for a in value):
        raise ValueError(f"{source}: {field}: every angle must be a number (rad)")
    arr = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{source}: {field}: every angle must be finite")
    return arr


def parse_recording(data: Any, source: str = "waypoint file") -> WaypointRecording:
    """Validate the decoded JSON of a waypoint file and build the :class:`WaypointRecording`.

    Raises:
        ValueError: ``"<source>: <field>: <reason>"``.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{source}: must hold a JSON object, got {type(data).__name__}")
    if data.get("format") != WAYPOINT_FORMAT:
        raise ValueError(
            f"{source}: format: {data.get('format')!r}, expected {WAYPOINT_FORMAT!r} (not an "
            "ej-gym teach waypoint file)"
        )
    version = data.get("version")
    if version != WAYPOINT_VERSION or isinstance(version, bool):
        raise ValueError(
            f"{source}: version: unsupported waypoint file version {version!r} (this ej_gym "
            f"reads version {WAYPOINT_VERSION})"
        )
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise ValueError(f"{source}: {unknown[0]}: unknown field; known: {', '.join(_TOP_KEYS)}")
    missing = [k for k in _TOP_KEYS if k not in data]
    if missing:
        raise ValueError(f"{source}: {missing[0]}: missing (required fields: {list(_TOP_KEYS)})")
    sc = data["scenario"]
    if not (
        isinstance(sc, dict)
        and isinstance(sc.get("name"), str)
        and sc["name"]
        and isinstance(sc.get("fingerprint"), str)
        and sc["fingerprint"]
    ):
        raise ValueError(
            f"{source}: scenario: must be an object with a non-empty 'name' and 'fingerprint'"
        )
    for key in sc:
        if key not in ("name", "fingerprint"):
            raise ValueError(f"{source}: scenario.{key}: unknown field; known: fingerprint, name")
    n = data["n_links"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"{source}: n_links: must be an integer >= 1, got {n!r}")
    demos = data["demonstrations"]
    if not isinstance(demos, list) or not demos:
        raise ValueError(f"{source}: demonstrations: must be a non-empty list")
    out = []
    for i, d in enumerate(demos):
        field = f"demonstrations[{i}]"
        if not isinstance(d, dict):
            raise ValueError(f"{source}: {field}: must be an object")
        for key in d:
            if key not in ("start", "waypoints", "certificate"):
                raise ValueError(
                    f"{source}: {field}.{key}: unknown field; known: certificate, start, waypoints"
                )
        for key in ("start", "waypoints"):
            if key not in d:
                raise ValueError(f"{source}: {field}.{key}: missing")
        start = _angles(d["start"], n, source, f"{field}.start")
        rows = d["waypoints"]
        if not isinstance(rows, list) or not rows:
            raise ValueError(
                f"{source}: {field}.waypoints: must be a non-empty list of configurations"
            )
        wp = np.array(
            [_angles(r, n, source, f"{field}.waypoints[{j}]") for j, r in enumerate(rows)]
        )
        cert = d.get("certificate")
        if cert is not None and not isinstance(cert, dict):
            raise ValueError(f"{source}: {field}.certificate: must be an object or null")
        out.append(TaughtDemonstration(start, wp, cert))
    return WaypointRecording(sc["name"], sc["fingerprint"], n, tuple(out))


def load_waypoint_file(
    path: str | os.PathLike[str], scenario: Scenario | None = None
) -> WaypointRecording:
    """Read and validate a waypoint file (see the module docstring).

    Args:
        path: the JSON file.
        scenario: when given, the file must have been recorded for it (name and fingerprint).

    Raises:
        FileNotFoundError: no such file.
        ValueError: ``"<path>: <field>: <reason>"`` for a corrupt or mismatched file.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such waypoint file")
    try:
        data = json.loads(p.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not a JSON waypoint file: {exc}") from None
    rec = parse_recording(data, str(p))
    if scenario is not None:
        rec.check_scenario(scenario, str(p))
    return rec


class TeachDemonstrator:
    """Replays recorded hand demonstrations (a
    :class:`~ej_gym.demonstrators.protocol.Demonstrator`).

    From a rest state ``x0`` it moves rest-to-rest from ``x0``'s configuration through one
    recorded demonstration's waypoints at the scenario's limits (exactly as
    :class:`~ej_gym.demonstrators.protocol.WaypointDemonstrator`; the recorded start is not
    visited). Which demonstration: ``index`` when given, otherwise the one whose recorded start is
    nearest to ``x0``'s configuration (Euclidean, rad) among those recorded valid (all of them
    when none was). Deterministic: ``rng`` is not used. Picklable (plain arrays and the
    scenario), so it runs in a process pool.

    Args:
        scenario: the task; the recording must be for it (name and fingerprint).
        recording: a :class:`WaypointRecording` or the path of a waypoint file.
        index: replay only this demonstration (0-based), or None for the nearest start.

    Attributes:
        last_failure: why the last :meth:`demonstrate` returned None, else None.
        source: the file path, or ``"<recording>"``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a corrupt file, a recording for another scenario, an ``index`` out of range.
    """

    def __init__(
        self,
        scenario: Scenario,
        recording: WaypointRecording | str | os.PathLike[str],
        *,
        index: int | None = None,
    ) -> None:
        if isinstance(recording, WaypointRecording):
            rec, source = recording, "<recording>"
            rec.check_scenario(scenario, "TeachDemonstrator")
        else:
            source = str(recording)
            rec = load_waypoint_file(recording, scenario)
        n_demos = len(rec.demonstrations)
        if index is not None and (
            isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n_demos
        ):
            raise ValueError(
                f"TeachDemonstrator: index: must be in [0, {n_demos}) for {source}, got {index!r}"
            )
        self.scenario = scenario
        self.recording = rec
        self.source = source
        self.index = index
        self.last_failure: str | None = None
        valid = [i for i, d in enumerate(rec.demonstrations) if d.recorded_valid]
        self._candidates = np.array(valid or list(range(n_demos)), dtype=np.int64)
        self._starts = np.array([d.start for d in rec.demonstrations])

    @property
    def description(self) -> str:
        """One line: where the demonstrations come from and how many."""
        n_demos = len(self.recording.demonstrations)
        return f"hand demonstrations from {self.source} ({n_demos}, ej-gym teach)"

    def choose(self, q0: np.ndarray) -> int:
        """Index of the demonstration replayed from configuration ``q0`` (N,), rad."""
        if self.index is not None:
            return self.index
        d = np.linalg.norm(self._starts[self._candidates] - np.asarray(q0)[None, :], axis=1)
        return int(self._candidates[int(np.argmin(d))])

    def demonstrate(self, x0: np.ndarray, rng: np.random.Generator) -> Demonstration | None:
        """Replay the chosen demonstration from ``x0`` (4N,); None (see ``last_failure``) when
        its waypoints do not fit in ``t_max`` at the limits."""
        from ej_gym.demonstrators.waypoints import waypoint_demonstration
        from ej_gym.model.reference import segment_durations

        sc = self.scenario
        x0 = np.asarray(x0, dtype=np.float64)
        if x0.shape != (4 * sc.n_links,) or not np.all(np.isfinite(x0)):
            raise ValueError(
                f"TeachDemonstrator.demonstrate: x0 must be a finite ({4 * sc.n_links},) state"
            )
        q0 = x0[: sc.n_links]
        j = self.choose(q0)
        path = np.vstack([q0, self.recording.demonstrations[j].waypoints])
        try:
            _, v = waypoint_demonstration(sc, path)
        except ValueError as exc:
            self.last_failure = f"demonstration {j} of {self.source}: {exc}"
            return None
        self.last_failure = None
        duration = float(
            segment_durations(path, sc.max_joint_speed, sc.max_joint_acceleration).sum()
        )
        stats = {
            "planner": "teach",
            "source": self.source,
            "demonstration": j,
            "n_waypoints": int(path.shape[0] - 1),
            "duration": duration,
        }
        return Demonstration(x0, v, stats=stats)

    def __repr__(self) -> str:
        return (
            f"TeachDemonstrator(scenario={self.scenario.name!r}, source={self.source!r}, "
            f"demonstrations={len(self.recording.demonstrations)}, index={self.index})"
        )


def teach_demonstrator(
    scenario: Scenario, path: str | os.PathLike[str], *, index: int | None = None
) -> TeachDemonstrator:
    """A :class:`TeachDemonstrator` of a waypoint file (registered as ``teach:FILE``).

    Raises:
        ValueError: no such file (and every error of :class:`TeachDemonstrator`).
    """
    try:
        return TeachDemonstrator(scenario, path, index=index)
    except FileNotFoundError as exc:
        raise ValueError(f"demonstrator teach:{path}: {exc}") from None
