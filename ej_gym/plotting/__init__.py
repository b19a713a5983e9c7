"""Figures (matplotlib, imported inside the functions only: importing this package is cheap).

- :func:`ej_gym.plotting.coverage_plot.plot_coverage`: a 2D slice of Init with the balls and the
  certified cells of a :class:`~ej_gym.coverage.base.Coverage`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["plot_coverage"]


def plot_coverage(*args: Any, **kwargs: Any) -> Any:
    """See :func:`ej_gym.plotting.coverage_plot.plot_coverage`."""
    from ej_gym.plotting.coverage_plot import plot_coverage as _plot

    return _plot(*args, **kwargs)
