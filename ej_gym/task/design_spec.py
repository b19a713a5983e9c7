"""The linear design of a scenario: :class:`DesignSpec`, the method (``sdp``, ``lqr``,
``place``) and its options, checked at load and built into a
:class:`~ej_gym.model.linear.LinearDesign` on first use."""

from __future__ import annotations

import dataclasses
import functools
import types
from collections.abc import Mapping
from typing import Any

import numpy as np

from ej_gym.model.linear import LinearDesign
from ej_gym.task.geometry.registry import closest_name
from ej_gym.task.scenario_errors import ScenarioError
from ej_gym.task.scenario_values import number

__all__ = ["DESIGN_OPTIONS", "DesignSpec", "installed_solvers"]

DESIGN_OPTIONS: dict[str, tuple[str, ...]] = {
    "sdp": ("gain_bound", "margin", "solver"),
    "lqr": ("Q", "R", "lyap_Q"),
    "place": ("lyap_Q", "poles"),
    "robust": ("gain_bound", "spread"),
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


def installed_solvers() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(installed, known)``: the cvxpy solvers installed here and every one cvxpy names
    (cvxpy is imported on the first call)."""
    import cvxpy

    known = tuple(getattr(cvxpy.settings, "SOLVERS", ()))
    return tuple(cvxpy.installed_solvers()), known


def _solver_option(value: Any, source: str, field: str) -> None:
    if not isinstance(value, str):
        raise ScenarioError(source, field, f"must be a solver name, got {value!r}")
    installed, known = installed_solvers()
    if value in installed:
        return
    listed = ", ".join(installed)
    if value in known:
        raise ScenarioError(
            source, field, f"solver {value!r} is not installed here; installed: {listed}"
        )
    hint = closest_name(value, [*installed, *known]) or closest_name(
        value.upper(), [*installed, *known]
    )
    near = f" (did you mean {hint!r}?)" if hint else ""
    raise ScenarioError(source, field, f"unknown solver {value!r}{near}; installed: {listed}")


def _weight_option(value: Any, source: str, field: str, *, definite: bool) -> None:
    """A 4x4 symmetric weight, positive semidefinite (``Q``) or definite (``lyap_Q``), given
    as 4 diagonal entries or the matrix."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(
            source, field, "must be 4 diagonal entries or a 4x4 array of numbers"
        ) from None
    if arr.shape not in ((4,), (4, 4)) or not np.all(np.isfinite(arr)):
        raise ScenarioError(
            source, field, f"must be 4 finite diagonal entries or a finite 4x4 array, got {value!r}"
        )
    matrix = np.diag(arr) if arr.ndim == 1 else arr
    if not np.allclose(matrix, matrix.T, rtol=1e-12, atol=0.0):
        raise ScenarioError(source, field, "must be symmetric")
    smallest = float(np.linalg.eigvalsh(0.5 * (matrix + matrix.T)).min())
    if definite and not smallest > 0.0:
        raise ScenarioError(
            source, field, f"must be positive definite (smallest eigenvalue {smallest:.6g})"
        )
    if not definite and smallest < -1e-12 * float(np.abs(matrix).max()):
        raise ScenarioError(
            source, field, f"must be positive semidefinite (smallest eigenvalue {smallest:.6g})"
        )


def _poles(value: Any, source: str, field: str) -> list[complex]:
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise ScenarioError(source, field, f"must be 4 poles, got {value!r}")
    out = []
    for p in value:
        if isinstance(p, list | tuple) and len(p) == 2:
            re_, im = (number(x, source, field) for x in p)
            out.append(complex(re_, im))
        else:
            out.append(complex(number(p, source, field), 0.0))
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class DesignSpec:
    """How to build the :class:`~ej_gym.model.linear.LinearDesign` (identical for every link).

    Attributes:
        method: ``"sdp"`` (:meth:`LinearDesign.sdp`), ``"lqr"`` or ``"place"``.
        alpha: decay rate of the CAF, 1/s, ``>= 0`` (``> 0`` for ``"sdp"``).
        options: the method's keyword arguments: ``sdp``: ``gain_bound`` (rad/s), ``solver`` (a
            cvxpy solver installed here), ``margin``; ``lqr``: ``Q`` (4 diagonal entries or 4x4,
            symmetric positive semidefinite), ``R`` (``> 0``), ``lyap_Q`` (likewise, positive
            definite); ``place``: ``poles`` (required; 4 numbers or ``[re, im]`` pairs, 1/s),
            ``lyap_Q``. An unknown option is an error.

    Cheap checks (names, types, signs, definiteness, the solver's presence) run at
    construction; the design itself is built (and verified by :class:`LinearDesign`) on
    :meth:`build`, cached per ``(spec, n_links)``.

    Raises:
        ScenarioError: naming the option and the reason.
    """

    method: str = "sdp"
    alpha: float = 0.5
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        src = "DesignSpec"
        if self.method not in DESIGN_OPTIONS:
            hint = (
                closest_name(self.method, DESIGN_OPTIONS) if isinstance(self.method, str) else None
            )
            near = f" (did you mean {hint!r}?)" if hint else ""
            raise ScenarioError(
                src,
                "method",
                f"must be one of {', '.join(DESIGN_OPTIONS)}, got {self.method!r}{near}",
            )
        alpha = number(self.alpha, src, "alpha")
        if alpha < 0 or (self.method == "sdp" and alpha == 0):
            need = "> 0 for method 'sdp'" if self.method == "sdp" else ">= 0"
            raise ScenarioError(src, "alpha", f"must be {need} (1/s), got {alpha}")
        if not isinstance(self.options, Mapping):
            raise ScenarioError(src, "options", f"must be a mapping, got {self.options!r}")
        known = DESIGN_OPTIONS[self.method]
        for key in self.options:
            if key not in known:
                others = [m for m, opts in DESIGN_OPTIONS.items() if key in opts]
                where = f" (an option of {', '.join(others)})" if others else ""
                hint = closest_name(str(key), known)
                near = f" (did you mean {hint!r}?)" if hint and not others else ""
                raise ScenarioError(
                    src,
                    str(key),
                    f"unknown option for method {self.method!r}{where}{near}; known: "
                    f"{', '.join(known)}",
                )
        opts = {k: _freeze(self.options[k]) for k in sorted(self.options)}
        if "gain_bound" in opts:
            gb = number(opts["gain_bound"], src, "gain_bound")
            if gb <= alpha:
                raise ScenarioError(src, "gain_bound", f"must be > alpha = {alpha}, got {gb}")
        if "margin" in opts and not 0 < number(opts["margin"], src, "margin") <= 1e-3:
            raise ScenarioError(src, "margin", f"must be in (0, 1e-3], got {opts['margin']}")
        if "solver" in opts:
            _solver_option(opts["solver"], src, "solver")
        if "R" in opts and number(opts["R"], src, "R") <= 0:
            raise ScenarioError(src, "R", f"must be > 0, got {opts['R']}")
        if "Q" in opts:
            _weight_option(opts["Q"], src, "Q", definite=False)
        if "lyap_Q" in opts:
            _weight_option(opts["lyap_Q"], src, "lyap_Q", definite=True)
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
        """Inverse of :meth:`to_dict`; ``method`` defaults to ``"sdp"``, ``alpha`` to 0.5.

        Raises:
            ScenarioError: not a table, or an invalid method or option.
        """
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
    if spec.method == "robust":
        return LinearDesign.robust(n_links, alpha=spec.alpha, **opts)
    opts["poles"] = _poles(opts["poles"], "DesignSpec", "poles")
    return LinearDesign.place(n_links, alpha=spec.alpha, **opts)
