"""The certified-set protocol: one kind of set of initial states that a signal provably steers.

A :class:`~ej_gym.certificates.ball.CertifiedBall` is a demonstration (its start ``x0``, the
linear coordinates ``xi0 = xi(x0)``, the signal ``v`` and the control period) together with a
tuple of certified sets. Each set is described relative to ``xi0`` and the linear design; the
ball covers a state when one of its sets contains it. A kind of set is one subclass of
:class:`CertifiedSet`, registered under its :attr:`~CertifiedSet.kind` name with
:func:`register_set_kind` (the name is what controller files store), and implements:

- membership: :meth:`~CertifiedSet.contains_xi` (exact) and :meth:`~CertifiedSet.margin_xi`
  (a relative margin, ``>= 0`` inside);
- the set's slice by Init (Init points ``z = q`` or ``(q, dq)``, linear coordinates
  ``(z, 0)``): :meth:`~CertifiedSet.slice_boxes` (boxes of Init points each proven inside the
  set, which the coverage subtracts), :meth:`~CertifiedSet.slice_hull` (a box holding the slice,
  for pruning) and :meth:`~CertifiedSet.slice_volume`;
- files: :meth:`~CertifiedSet.to_fields` and :meth:`~CertifiedSet.from_fields` (plain JSON values,
  validated);
- membership of float states: :meth:`~CertifiedSet.contains_enclosure` (whether every state of
  a box of linear coordinates, the proven enclosure of ``xi(x)`` of a float state, lies in the
  set, decided with outward rounding);
- the proof: :meth:`~CertifiedSet.check` (the independent checker's verdict on the set's rows,
  :mod:`ej_gym.certificates.checker`), :meth:`~CertifiedSet.proven_by` (whether a freshly
  computed :class:`~ej_gym.certificates.rollout.Certificate` proves at least this set: the
  prover's own view) and :meth:`~CertifiedSet.assumptions` (the model the claim holds for);
  :class:`ProofRecord` is what a set stores for its check (the arrival period, the
  sub-samples per period, the margin ``epsilon``);
- drawing: :meth:`~CertifiedSet.margin_on_plane` (the margin on a plane of two linear
  coordinates, which the figures contour).

Whatever a consumer does with a ball (covering a state, counting coverage, saving, checking,
drawing) it does through these methods, so a new kind is one new module.
"""

from __future__ import annotations

import abc
import difflib
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from ej_gym.certificates.ball import CertifiedBall
    from ej_gym.certificates.checker import CheckContext
    from ej_gym.certificates.rollout import Certificate
    from ej_gym.model.linear import LinearDesign

__all__ = [
    "OFF_SLICE_TOLERANCE",
    "SET_KINDS",
    "CertifiedSet",
    "ProofRecord",
    "kind_code",
    "register_set_kind",
    "set_from_fields",
    "set_kind",
]

OFF_SLICE_TOLERANCE: float = 1e-9
"""The off-slice tolerance of Init-slice sets stored without one (files of version 3 and
older): such a set also holds the states within this of the slice in the coordinates Init fixes
(``|dq|`` at rest, ``|ddq|``, ``|dddq|``; rad/s, rad/s^2, rad/s^3). New certificates store the
tolerance of their scenario (:func:`ej_gym.certificates.enclosure.off_slice_tolerance`)."""


class ProofRecord(NamedTuple):
    """What a set stores so that the checker rebuilds exactly the rows that prove it.

    Attributes:
        arrival: the control period ``k >= 1`` at whose end (``t = k dt``) every state of the set
            is in the Goal, or None (not recorded: the checker tries every admissible period).
        samples_per_period: the geometry sub-samples per control period of the proof, or None
            (the default, 8).
        epsilon: the margin subtracted from every clearance and Goal margin, m (rad for a
            joint-box Goal), or None (0: the claim itself).
    """

    arrival: int | None = None
    samples_per_period: int | None = None
    epsilon: float | None = None

    def to_fields(self) -> dict[str, Any]:
        """The recorded entries as file fields (absent ones left out)."""
        return {k: v for k, v in self._asdict().items() if v is not None}

    @classmethod
    def from_fields(cls, data: Mapping[str, Any], owner: str) -> ProofRecord:
        """The entries of ``data`` (each optional), validated."""
        arrival = int_field(data, "arrival", owner) if "arrival" in data else None
        sub = int_field(data, "samples_per_period", owner) if "samples_per_period" in data else None
        eps = float_field(data, "epsilon", owner) if "epsilon" in data else None
        return cls(arrival, sub, eps)


PROOF_FIELDS = frozenset(ProofRecord._fields)
"""The file fields of a :class:`ProofRecord`."""

_KINDS: dict[str, type[CertifiedSet]] = {}
SET_KINDS: Mapping[str, type[CertifiedSet]] = MappingProxyType(_KINDS)
"""The registered kinds of certified sets, by name, in registration order."""


class CertifiedSet(abc.ABC):
    """One certified set of initial states, relative to its ball's ``xi0`` (see the module
    docstring). Instances are immutable values.

    Linear coordinates are flat, ``xi = [q, dq, ddq, dddq]`` (4N,); Init points are ``q`` (N,) or
    ``(q, dq)`` (2N,).
    """

    kind: ClassVar[str] = ""
    """The name files store and :data:`SET_KINDS` registers the class under."""

    # -- what it is ------------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def is_empty(self) -> bool:
        """True when the set certifies no state other than the ball's own start."""

    @abc.abstractmethod
    def check_shape(self, n_links: int, init_dims: int | None = None) -> None:
        """Raise ``ValueError`` (naming the field and the reason) when the set does not fit an arm
        of ``n_links`` links and (when given) an Init of ``init_dims`` coordinates."""

    @abc.abstractmethod
    def describe(self) -> str:
        """A short text for ``repr`` (e.g. ``delta=0.12``)."""

    def assumptions(self) -> dict[str, Any]:
        """The model the claim holds for, as plain values: ``{"model": "exact"}`` (the default)
        for a claim about the arm model alone."""
        return {"model": "exact"}

    # -- membership ------------------------------------------------------------------------------
    @abc.abstractmethod
    def contains_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        """Whether states with linear coordinates ``xi`` (..., 4N) lie in the set; bool (...)."""

    @abc.abstractmethod
    def margin_xi(self, xi: np.ndarray, xi0: np.ndarray, design: LinearDesign) -> np.ndarray:
        """How far inside (``> 0``) or outside (``< 0``) the set, relative to its size, (...);
        ``-inf`` where the set is not defined (off its slice). ``>= 0`` wherever
        :meth:`contains_xi` is True."""

    def margin_on_plane(
        self,
        xi0: np.ndarray,
        design: LinearDesign,
        xi_base: np.ndarray,
        i: int,
        j: int,
        xs: np.ndarray,
        ys: np.ndarray,
    ) -> np.ndarray:
        """:meth:`margin_xi` on the grid ``xi = xi_base`` with ``xi[i] = x`` (``xs``, (G,)) and
        ``xi[j] = y`` (``ys``, (H,)); (H, G). Kinds may compute it faster, to the same values
        up to rounding."""
        grid = np.broadcast_to(xi_base, (len(ys), len(xs), xi_base.shape[0])).copy()
        grid[..., i] = np.asarray(xs)[None, :]
        grid[..., j] = np.asarray(ys)[:, None]
        return self.margin_xi(grid, xi0, design)

    # -- the Init slice --------------------------------------------------------------------------
    @abc.abstractmethod
    def slice_boxes(
        self,
        xi0: np.ndarray,
        design: LinearDesign,
        low: np.ndarray,
        high: np.ndarray,
        *,
        cross: bool = True,
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Boxes ``(lo, hi)`` (D,) of Init points, each proven inside the set (bounds rounded
        inward), largest first; ``low``, ``high`` (D,) the Init box (dimensions with
        ``low == high`` fixed: a box must contain that value). ``cross``: kinds that can inscribe
        several boxes may add more (see the kind). Empty when none."""

    @abc.abstractmethod
    def slice_hull(
        self, xi0: np.ndarray, design: LinearDesign, dims: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """A box ``(lo, hi)`` (D,) holding the set's slice by Init (widened outward), or None
        when the slice is empty."""

    @abc.abstractmethod
    def slice_volume(self, xi0: np.ndarray, design: LinearDesign, dims: int) -> float:
        """The volume of the set's slice by Init in Init coordinates (rad^N, times (rad/s)^N
        with a velocity Init), not clipped to Init."""

    # -- files -----------------------------------------------------------------------------------
    @abc.abstractmethod
    def to_fields(self) -> dict[str, Any]:
        """The set as plain JSON values (without its kind)."""

    @classmethod
    @abc.abstractmethod
    def from_fields(cls, data: Mapping[str, Any]) -> CertifiedSet:
        """Inverse of :meth:`to_fields`; raises ``ValueError`` naming a missing, unknown or
        malformed field."""

    def contains_enclosure(
        self, lo: np.ndarray, hi: np.ndarray, xi0: np.ndarray, design: LinearDesign
    ) -> np.ndarray:
        """Whether every state with linear coordinates in the box ``[lo, hi]`` (..., 4N) lies in
        the set, decided with outward rounding (False when unsure); bool (...). This is how a
        controller covers a float state: ``[lo, hi]`` is the proven enclosure of its exact
        ``xi(x)`` (:func:`~ej_gym.certificates.enclosure.xi_enclosure`).

        Raises:
            NotImplementedError: a kind that does not implement it (it then covers no state).
        """
        raise NotImplementedError(
            f"certified-set kind {self.kind!r} does not implement contains_enclosure"
        )

    # -- the proof -------------------------------------------------------------------------------
    @property
    def proof(self) -> ProofRecord:
        """What the set stores for its check (:class:`ProofRecord`; empty by default)."""
        return ProofRecord()

    def check(self, ball: CertifiedBall, context: CheckContext) -> str | None:
        """The independent checker's verdict: why the set is not proven for ``ball``'s start and
        signal in ``context`` (the scenario, the design, the checked nominal), or None when every
        row that proves it holds with outward rounding (:mod:`ej_gym.certificates.checker`).

        The default recomputes the certificate with the prover and asks :meth:`proven_by` (a
        kind without rows of its own is then as certain as the prover); the built-in kinds check
        their rows (I1)-(I6) and (B1)-(B6) themselves.
        """
        return self.proven_by(context.certificate(ball, self))

    @abc.abstractmethod
    def proven_by(self, certificate: Certificate) -> str | None:
        """Why ``certificate`` (freshly computed for the same ``x0`` and ``v``) does not prove this
        set, or None when it proves the set or a larger one of the same kind."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return _fields_equal(self.to_fields(), other.to_fields())

    def __hash__(self) -> int:
        return hash((self.kind, repr(sorted(self.to_fields().items()))))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()})"


def _fields_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_fields_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_fields_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def register_set_kind(cls: type[CertifiedSet]) -> type[CertifiedSet]:
    """Register a :class:`CertifiedSet` subclass under its ``kind`` (usable as a decorator).

    Raises:
        ValueError: an empty kind, or a kind registered for another class.
    """
    if not (isinstance(cls, type) and issubclass(cls, CertifiedSet)):
        raise ValueError(f"register_set_kind: {cls!r} is not a CertifiedSet subclass")
    kind = cls.kind
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"register_set_kind: {cls.__name__}.kind must be a non-empty string")
    have = _KINDS.get(kind)
    if have is not None and have is not cls:
        raise ValueError(f"register_set_kind: kind {kind!r} is already {have.__name__}")
    _KINDS[kind] = cls
    return cls


def set_kind(name: str) -> type[CertifiedSet]:
    """The class registered under ``name``.

    Raises:
        ValueError: an unknown kind, naming the closest registered one.
    """
    try:
        return _KINDS[name]
    except (KeyError, TypeError):
        close = difflib.get_close_matches(str(name), list(_KINDS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown certified-set kind {name!r}{hint}; known: {sorted(_KINDS)}"
        ) from None


def kind_code(kind: str) -> int:
    """A small integer naming a registered kind within this process (its registration index), for
    arrays that record which kind of set certified something."""
    for code, name in enumerate(_KINDS):
        if name == kind:
            return code
    raise ValueError(f"unknown certified-set kind {kind!r}; known: {sorted(_KINDS)}")


def set_from_fields(data: Mapping[str, Any]) -> CertifiedSet:
    """A set from its file form ``{"kind": ..., **fields}``.

    Raises:
        ValueError: not a mapping, no or an unknown ``kind``, or malformed fields.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"a certified set must be a JSON object, got {type(data).__name__}")
    fields = dict(data)
    kind = fields.pop("kind", None)
    if kind is None:
        raise ValueError("a certified set lacks its 'kind'")
    return set_kind(kind).from_fields(fields)


def float_field(data: Mapping[str, Any], name: str, owner: str) -> float:
    """``data[name]`` as a finite float >= 0 (a bool or a string is refused)."""
    if name not in data:
        raise ValueError(f"{owner}: missing field {name!r}")
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{owner}.{name}: must be a number, got {type(value).__name__}")
    out = float(value)
    if not (np.isfinite(out) and out >= 0.0):
        raise ValueError(f"{owner}.{name}: must be finite and >= 0, got {value!r}")
    return out


def int_field(data: Mapping[str, Any], name: str, owner: str) -> int:
    """``data[name]`` as an integer >= 1 (a bool, a float or a string is refused)."""
    if name not in data:
        raise ValueError(f"{owner}: missing field {name!r}")
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{owner}.{name}: must be an integer, got {value!r}")
    if not 1 <= int(value) <= 2**53:
        raise ValueError(f"{owner}.{name}: must be >= 1, got {value!r}")
    return int(value)


def vector_field(data: Mapping[str, Any], name: str, owner: str) -> np.ndarray:
    """``data[name]`` as a read-only 1-D float array, finite and >= 0."""
    if name not in data:
        raise ValueError(f"{owner}: missing field {name!r}")
    value = data[name]
    if not isinstance(value, list | tuple | np.ndarray) or any(
        isinstance(x, bool) or not isinstance(x, int | float | np.floating | np.integer)
        for x in np.ravel(np.asarray(value, dtype=object))
    ):
        raise ValueError(f"{owner}.{name}: must be a list of numbers")
    arr = np.array(value, dtype=np.float64)
    if arr.ndim != 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{owner}.{name}: must be a 1-D list of finite numbers >= 0")
    arr.setflags(write=False)
    return arr


def check_unknown(data: Mapping[str, Any], known: set[str], owner: str) -> None:
    """Raise ``ValueError`` naming the fields of ``data`` not in ``known``."""
    extra = sorted(set(data) - known)
    if extra:
        raise ValueError(f"{owner}: unknown field(s) {extra}; known: {sorted(known)}")
