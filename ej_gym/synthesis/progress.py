"""The progress bar of a synthesis run (tqdm, imported only when the bar is shown), and the
estimate of the time left that it shows (:func:`time_to_target`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["Progress", "time_to_target"]

_WINDOW = 8
"""Updates of the history :func:`time_to_target` fits the recent rate to."""


def time_to_target(
    history: Sequence[tuple[float, float]], target: float, window: int = _WINDOW
) -> float | None:
    """Seconds until the certified fraction reaches ``target``, extrapolated from ``history``
    (``(elapsed s, certified fraction)``, in time order), or None when it cannot be told (no
    progress in the window yet, or a target of 1).

    Coverage grows with diminishing returns: each demonstration certifies part of what is left,
    so the uncovered fraction ``u`` decays about exponentially. The decay time ``tau`` is fitted
    to the last ``window`` updates, ``tau = (t1 - t0) / ln(u0 / u1)``, and the time left is
    ``tau ln(u / (1 - target))`` (0 once the target is reached). A linear extrapolation of the
    percentage would promise the last percent in no time. An estimate, not a bound.
    """
    if not history:
        return None
    t1, c1 = history[-1]
    if c1 >= target:
        return 0.0
    left = 1.0 - float(target)
    if left <= 0.0:
        return None
    t0, c0 = history[max(0, len(history) - 1 - window)]
    u0, u1 = 1.0 - c0, 1.0 - c1
    if not (t1 > t0 and u0 > u1 > 0.0):
        return None
    tau = (t1 - t0) / math.log(u0 / u1)
    return tau * math.log(u1 / left)


def _clock(seconds: float) -> str:
    """``mm:ss``, or ``h:mm:ss`` from an hour on."""
    s = round(max(seconds, 0.0))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """tqdm bar of the certified coverage toward the target. The text shows the certified
    fraction itself (not capped at the target), the time left to the target
    (:func:`time_to_target`; ``?`` while it cannot be told) and to the deadline, the
    demonstrations, successes and demonstrations per second, and the estimated fraction.

    Args:
        enabled: show it (tqdm also turns it off when stderr is not a terminal).
        target: the target certified fraction, in (0, 1].
        label: the bar's description.
        time_limit: the run's deadline, s after its start, or None.
    """

    def __init__(
        self, enabled: bool, target: float, label: str, time_limit: float | None = None
    ) -> None:
        self._bar: Any = None
        self._shown = 0.0
        self.target = float(target)
        self.time_limit = time_limit
        self.history: list[tuple[float, float]] = []
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=round(100.0 * target, 6),
                desc=label,
                unit="%",
                disable=None,  # off when not a TTY
                dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix} [{elapsed}]",
            )

    def text(self, certified: float, done: int, ok: int, elapsed: float, est: float | None) -> str:
        """The bar's text after an update (see the class docstring)."""
        parts = [f"cert {100.0 * certified:.2f}% of {100.0 * self.target:g}%"]
        eta = time_to_target(self.history, self.target)
        if certified < self.target:
            parts.append(f"to target {'?' if eta is None else _clock(eta)}")
        if self.time_limit is not None:
            parts.append(f"deadline in {_clock(self.time_limit - elapsed)}")
        parts.append(f"demos {done}, ok {ok}, {done / max(elapsed, 1e-9):.2f}/s")
        if est is not None:
            parts.append(f"est {100.0 * est:.2f}%")
        return ", ".join(parts)

    def update(
        self, certified: float, done: int, ok: int, elapsed: float, est: float | None
    ) -> None:
        """Show the certified fraction, ``done`` demonstrations of which ``ok`` succeeded,
        ``elapsed`` s, and the estimated fraction ``est`` (None: not computed yet)."""
        self.history.append((float(elapsed), float(certified)))
        if self._bar is None:
            return
        value = min(100.0 * certified, self._bar.total)
        if value > self._shown:
            self._bar.update(value - self._shown)
            self._shown = value
        self._bar.set_postfix_str(self.text(certified, done, ok, elapsed, est), refresh=True)

    def close(self) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
