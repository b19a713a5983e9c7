"""Replaying a certified ball in the env: the actions that reproduce its signal (the env applies
``v = action_scale * clip(action, -1, 1)``; :func:`exact_actions` finds, per entry, the float64
action whose product is nearest ``v``), and :class:`ReplayPolicy`, which plays them open loop and
then holds the arm; :class:`ReplayResult` is what a replay in the env returned.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ej_gym.certificates.ball import CertifiedBall

__all__ = ["ReplayPolicy", "ReplayResult", "exact_actions"]


def exact_actions(v: np.ndarray, action_scale: np.ndarray) -> np.ndarray:
    """Normalised actions ``a`` with ``action_scale * a == v`` exactly where a float64 ``a``
    allows it (else the closest), shape of ``v``. ``v / action_scale`` is tried with its two
    neighbours in float64; the one whose product with the scale is closest to ``v`` wins."""
    v = np.asarray(v, dtype=np.float64)
    scale = np.asarray(action_scale, dtype=np.float64)
    a0 = v / scale
    cands = np.stack([a0, np.nextafter(a0, -np.inf), np.nextafter(a0, np.inf)])
    err = np.abs(cands * scale - v)
    best = np.argmin(err, axis=0)  # ties keep a0 (index 0)
    out = np.take_along_axis(cands, best[None], axis=0)[0]
    # never leave [-1, 1] because of the nudge (v itself is within the scale)
    return np.clip(out, -1.0, 1.0)


class ReplayResult(NamedTuple):
    """Outcome of :meth:`CertifiedController.run`."""

    reached_goal: bool
    """The episode ended with the end-effector in the Goal (``info["in_goal"]``)."""
    collided: bool
    """Some step reported a collision (``info["collision"]``)."""
    steps: int
    """Env steps taken."""
    total_reward: float
    """Sum of the rewards."""


class ReplayPolicy:
    """Open-loop replay of one ball's certified signal as normalised env actions.

    Step ``k < steps`` returns the action of ``v[k]`` (see the module docstring on exactness).
    After the recorded signal ends (``k >= steps``) it returns the *hold* action
    ``clip(-K_0 q_end / action_scale, -1, 1)``, ``K_0`` the design's position gains and ``q_end``
    the nominal's link angles at the signal's end: with that constant ``v`` the nominal closed
    loop has its equilibrium at rest at ``q_end`` and converges to it. The certificate covers only
    the recorded horizon (up to its arrival time), so the hold is a convenience, not a claim.

    Use either ``action(step)`` (stateless) or call the policy: ``policy(obs)`` returns the action
    of an internal step counter and advances it (``reset()`` rewinds it), ``policy(obs, step)``
    the action of ``step``. ``obs`` is ignored (open loop).

    Attributes:
        ball_index: index of the ball in its controller.
        ball: the :class:`~ej_gym.certificates.ball.CertifiedBall`.
        actions: (steps, N) normalised actions, float64, read-only.
        hold_action: (N,) the action after the signal ends.
    """

    def __init__(
        self, ball_index: int, ball: CertifiedBall, actions: np.ndarray, hold_action: np.ndarray
    ) -> None:
        self.ball_index = int(ball_index)
        self.ball = ball
        self.actions = np.array(actions, dtype=np.float64)
        self.actions.setflags(write=False)
        self.hold_action = np.array(hold_action, dtype=np.float64)
        self.hold_action.setflags(write=False)
        self._step = 0

    @property
    def steps(self) -> int:
        """Number of certified control periods (rows of the signal)."""
        return int(self.actions.shape[0])

    def action(self, step: int) -> np.ndarray:
        """The normalised action of control period ``step`` (0-based), (N,), a fresh array."""
        step = int(step)
        if step < 0:
            raise ValueError(f"ReplayPolicy.action: step must be >= 0, got {step}")
        if step < self.steps:
            return self.actions[step].copy()
        return self.hold_action.copy()

    def __call__(self, obs: Any = None, step: int | None = None) -> np.ndarray:
        """The input ``v`` (N,) for this control period, rad/s^4 (``step`` defaults to the call
        count)."""
        if step is None:
            step = self._step
            self._step += 1
        return self.action(step)

    def reset(self) -> None:
        """Rewind the internal step counter used by ``policy(obs)``."""
        self._step = 0

    def __repr__(self) -> str:
        return f"ReplayPolicy(ball_index={self.ball_index}, steps={self.steps})"
