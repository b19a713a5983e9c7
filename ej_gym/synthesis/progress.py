"""The progress bar of a synthesis run (tqdm, imported only when the bar is shown)."""

from __future__ import annotations

from typing import Any

__all__ = ["Progress"]


class Progress:
    """tqdm bar of the certified coverage (percent) toward the target: its rate and ETA are those
    of the coverage; the postfix shows demonstrations, successes and demonstrations per second.

    Args:
        enabled: show it (tqdm also turns it off when stderr is not a terminal).
        target: the target certified fraction, in (0, 1].
        label: the bar's description.
    """

    def __init__(self, enabled: bool, target: float, label: str) -> None:
        self._bar: Any = None
        self._shown = 0.0
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=round(100.0 * target, 6),
                desc=label,
                unit="%",
                disable=None,  # off when not a TTY
                dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| cert {n:.3f}/{total:.3g}% "
                "[{elapsed}<{remaining}{postfix}]",
            )

    def update(
        self, certified: float, done: int, ok: int, elapsed: float, est: float | None
    ) -> None:
        """Show the certified fraction, ``done`` demonstrations of which ``ok`` succeeded,
        ``elapsed`` s, and the estimated fraction ``est`` (None: not computed yet)."""
        if self._bar is None:
            return
        value = min(100.0 * certified, self._bar.total)
        if value > self._shown:
            self._bar.update(value - self._shown)
            self._shown = value
        post = {"demos": done, "ok": ok, "demos/s": f"{done / max(elapsed, 1e-9):.2f}"}
        if est is not None:
            post["est"] = f"{100.0 * est:.2f}%"
        self._bar.set_postfix(post, refresh=True)

    def close(self) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
