"""Robustness-optimised demonstrations: deform a demonstrated signal ``v(t)`` locally so that its
certified Init-slice box grows, keeping a change only when a fresh certificate proves more.

How a deformation (a bump or a shift) is built in closed form, how its direction and length are
found and which candidate is kept: ``docs/api/refine.md#how-a-demonstration-is-refined``. The
search is a heuristic; soundness rests wholly on the fresh certificate of the signal kept
(``docs/theory.md#refined-demonstrations``).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ej_gym.certificates.rollout import Certificate, certify_rollout
from ej_gym.task.scenario import Scenario

__all__ = ["RefinedDemonstration", "box_log_volume", "refine_demonstration"]

_FD_STEP = 1e-6  # rad, central differences of the exact geometry
_MIN_BUMP_TIME = 0.1  # s: a binding this early cannot be moved (the start state is fixed)


def box_log_volume(scenario: Scenario, certificate: Certificate) -> float:
    """Log-volume of the certificate's box relative to Init: ``sum_d log(box_d / half_d)`` over
    the dimensions Init does not fix (``half`` Init's half-widths, angles then speeds).

    ``-inf`` when the certificate is invalid, has no box, or a zero half-width in such a dimension.
    """
    if not certificate.valid or certificate.box is None:
        return -math.inf
    init = scenario.init
    half = np.asarray(init.half_widths, dtype=np.float64)
    if certificate.box.shape[0] == 2 * scenario.n_links:
        assert init.dq_low is not None and init.dq_high is not None  # a box with speed entries
        half = np.concatenate([half, 0.5 * (init.dq_high - init.dq_low)])
    free = half > 0
    box = np.asarray(certificate.box, dtype=np.float64)[free]
    if np.any(box <= 0):
        return -math.inf
    return float(np.sum(np.log(box / half[free])))


@dataclasses.dataclass(frozen=True, eq=False)
class RefinedDemonstration:
    """The result of :func:`refine_demonstration`.

    Attributes:
        v: (steps, N) the refined signal, rad/s^4 (the original when nothing was kept).
        certificate: the certificate of ``v`` from ``x0``, computed from scratch (the original's
            own when nothing was kept).
        original_log_volume: :func:`box_log_volume` of the original certificate.
        log_volume: that of :attr:`certificate`.
        candidates: deformed signals certified.
        accepted: candidates kept (each larger than the one before).
        time: wall time spent, s.
    """

    v: np.ndarray
    certificate: Certificate
    original_log_volume: float
    log_volume: float
    candidates: int
    accepted: int
    time: float

    @property
    def gain(self) -> float:
        """``log_volume - original_log_volume`` (>= 0; 0 when nothing was kept; a finite gain
        from a boxless original counts as 0 too)."""
        if self.accepted == 0 or not math.isfinite(self.original_log_volume):
            return 0.0
        return self.log_volume - self.original_log_volume

    @property
    def improved(self) -> bool:
        """Whether a deformed signal was kept."""
        return self.accepted > 0


class _Responses:
    """Per-joint impulse responses ``Phi_j^i Gamma_j`` (i = 0 .. steps) of the closed loop."""

    def __init__(self, scenario: Scenario, steps: int) -> None:
        design = scenario.design
        phi, gamma = design.discretize(scenario.control_period)  # (N, 4, 4), (N, 4)
        n = design.n_links
        out = np.empty((steps + 1, n, 4))
        out[0] = gamma
        for i in range(1, steps + 1):
            out[i] = np.einsum("jab,jb->ja", phi, out[i - 1])
        self.h = out  # h[i, j] = Phi_j^i Gamma_j
        self.k_q = np.asarray(design.K, dtype=np.float64)[:, 0]  # (N,) position gains

    def rows(self, k: int, lo: int, hi: int) -> np.ndarray:
        """(N, 4, hi - lo): the state at period ``k`` per unit ``dv_i``, ``lo <= i < hi <= k``."""
        idx = k - 1 - np.arange(lo, hi)
        return self.h[idx].transpose(1, 2, 0)


def _bump(resp: _Responses, steps: int, kb: int, width: int, d: np.ndarray) -> np.ndarray | None:
    """(steps, N) least-norm ``dv`` with ``Delta q(kb) = d`` and zero state at the window's end."""
    k0 = max(0, kb - width)
    k1 = min(steps, kb + width)
    if kb - k0 < 4 or k1 - kb < 4:
        return None
    n = d.shape[0]
    dv = np.zeros((steps, n))
    at_b = resp.rows(kb, k0, kb)[:, 0, :]  # (N, kb - k0)
    at_end = resp.rows(k1, k0, k1)  # (N, 4, k1 - k0)
    for j in range(n):
        m = np.zeros((5, k1 - k0))
        m[0, : kb - k0] = at_b[j]
        m[1:] = at_end[j]
        rhs = np.array([d[j], 0.0, 0.0, 0.0, 0.0])
        dv[k0:k1, j] = np.linalg.lstsq(m, rhs, rcond=None)[0]
    return dv


def _shift(resp: _Responses, steps: int, kb: int, width: int, d: np.ndarray) -> np.ndarray | None:
    """(steps, N) ``dv``: a least-norm ramp to ``Delta xi(kb) = (d, 0, 0, 0)``, then the hold."""
    k0 = max(0, kb - width)
    if kb - k0 < 4 or kb > steps:
        return None
    n = d.shape[0]
    dv = np.zeros((steps, n))
    at_b = resp.rows(kb, k0, kb)  # (N, 4, kb - k0)
    for j in range(n):
        rhs = np.array([d[j], 0.0, 0.0, 0.0])
        dv[k0:kb, j] = np.linalg.lstsq(at_b[j], rhs, rcond=None)[0]
        dv[kb:, j] = -resp.k_q[j] * d[j]
    return dv


def _gradient(f, q: np.ndarray) -> np.ndarray:
    """Central-difference gradient (N,) of a scalar function of the joint angles."""
    n = q.shape[0]
    pts = np.repeat(q[None, :], 2 * n, axis=0)
    idx = np.arange(n)
    pts[idx, idx] += _FD_STEP
    pts[n + idx, idx] -= _FD_STEP
    vals = np.asarray(f(pts), dtype=np.float64)
    return (vals[:n] - vals[n:]) / (2 * _FD_STEP)


def _proposals(
    scenario: Scenario, cert: Certificate, resp: _Responses, width: int
) -> list[tuple[str, np.ndarray, float]]:
    """``(kind, unit dv direction for amplitude 1 rad, first amplitude rad)`` from what binds."""
    steps = cert.v.shape[0]
    dt = scenario.control_period
    n = scenario.n_links
    s = cert.samples_per_period
    out: list[tuple[str, np.ndarray, float]] = []

    def q_at(t: float) -> np.ndarray:
        m = round(t / dt * s)
        return cert.nominal_xi[min(m, cert.nominal_xi.shape[0] - 1), :n]

    scale = 0.25 * float(np.mean(cert.box)) if cert.box is not None else 0.01
    # the Goal: push the arrival pose deeper into it (a shift from the arrival period on)
    t_arr = cert.box_arrival_time if cert.box_arrival_time is not None else cert.arrival_time
    if t_arr is not None:
        kb = min(steps, math.ceil(t_arr / dt))
        g = _gradient(scenario.goal_margin, q_at(kb * dt))
        norm = float(np.linalg.norm(g))
        if norm > 0:
            dv = _shift(resp, steps, kb, width, g / norm)
            if dv is not None:
                out.append(("goal", dv, scale))
    # an obstacle: push the binding link away from it at the binding time (a bump)
    box_time, nominal_time = cert.box_binding_time or 0.0, cert.binding_time or 0.0
    where = None
    if cert.box_binding == "unsafe" and box_time >= _MIN_BUMP_TIME:
        where = (box_time, cert.box_binding_link)
    elif cert.binding == "unsafe" and nominal_time >= _MIN_BUMP_TIME:
        where = (nominal_time, cert.binding_link)
    if where is not None and where[1] >= 0:
        t_b, link = where
        kb = round(t_b / dt)
        g = _gradient(lambda q: scenario.link_clearances(q)[:, link], q_at(kb * dt))
        norm = float(np.linalg.norm(g))
        if norm > 0:
            dv = _bump(resp, steps, kb, width, g / norm)
            if dv is not None:
                out.append(("unsafe", dv, scale))
    if cert.box_binding == "unsafe":
        out.reverse()  # what binds the box first
    return out


def refine_demonstration(
    scenario: Scenario,
    x0: np.ndarray,
    v: np.ndarray,
    *,
    certificate: Certificate | None = None,
    samples_per_period: int = 8,
    per_link: bool = False,
    budget: float = 1.0,
    max_candidates: int = 12,
    window: float = 0.5,
    screen_samples: int | None = 2,
    min_gain: float = 0.02,
) -> RefinedDemonstration:
    """Improve a demonstration locally for the size of its certified box (the method:
    ``docs/api/refine.md#how-a-demonstration-is-refined``).

    Args:
        scenario: the task; its design certifies every candidate.
        x0: (4N,) the demonstration's initial state (never changed).
        v: (steps, N) its signal, rad/s^4.
        certificate: ``certify_rollout(scenario, x0, v, samples_per_period=..., per_link=...)``
            when the caller has it (else computed here). Only its binding locations guide the
            search; the returned certificate is either this one (nothing kept) or a fresh one.
        samples_per_period, per_link: the certificate's options, for every candidate.
        budget: wall-time budget, s (checked before each candidate), >= 0 (``math.inf``: none;
            a finite budget makes the result depend on the machine's speed).
        max_candidates: most candidates certified, >= 0.
        window: half-width of a deformation's window (bump) or length of its ramp (shift), s.
        screen_samples: the search certifies candidates with this many sub-samples per period
            (fewer: cheaper, smaller but sound boxes that only rank the candidates); the signal
            it keeps is then certified with ``samples_per_period`` and returned only when that
            box is larger than the original's. None: the search uses ``samples_per_period``.
        min_gain: a step of the search is kept when it adds at least this to the box
            log-volume (>= 0).

    Returns:
        The :class:`RefinedDemonstration`; its ``certificate`` is valid whenever the original is.

    Raises:
        ValueError: a bad budget, candidate count or window (naming it), or what
            :func:`~ej_gym.certificates.rollout.certify_rollout` rejects.
    """
    if isinstance(budget, bool) or not isinstance(budget, int | float) or not budget >= 0:
        raise ValueError(f"refine_demonstration: budget must be a number >= 0, got {budget!r}")
    if (
        isinstance(max_candidates, bool)
        or not isinstance(max_candidates, int | np.integer)
        or max_candidates < 0
    ):
        raise ValueError(
            f"refine_demonstration: max_candidates must be an integer >= 0, got {max_candidates!r}"
        )
    if not (isinstance(window, int | float) and math.isfinite(window) and window > 0):
        raise ValueError(f"refine_demonstration: window must be a number > 0, got {window!r}")
    if screen_samples is not None and (
        isinstance(screen_samples, bool)
        or not isinstance(screen_samples, int | np.integer)
        or screen_samples < 1
    ):
        raise ValueError(
            f"refine_demonstration: screen_samples must be None or an integer >= 1, got "
            f"{screen_samples!r}"
        )
    if isinstance(min_gain, bool) or not isinstance(min_gain, int | float) or not min_gain >= 0:
        raise ValueError(f"refine_demonstration: min_gain must be a number >= 0, got {min_gain!r}")
    t0 = time.perf_counter()
    x0 = np.asarray(x0, dtype=np.float64)
    v = np.array(v, dtype=np.float64)

    def certify(signal: np.ndarray, samples: int = samples_per_period) -> Certificate:
        return certify_rollout(scenario, x0, signal, samples_per_period=samples, per_link=per_link)

    full = certify(v) if certificate is None else certificate
    original = box_log_volume(scenario, full)
    tried = kept = 0
    early = full.box_binding == "unsafe" and (full.box_binding_time or 0.0) < _MIN_BUMP_TIME
    if not math.isfinite(original) or full.box_binding == "cap" or early:
        # nothing to move: the box is at its cap, or bound by the fixed start pose
        return RefinedDemonstration(v, full, original, original, 0, 0, time.perf_counter() - t0)
    search_samples = samples_per_period if screen_samples is None else int(screen_samples)
    best = full if search_samples == samples_per_period else certify(v, search_samples)
    best_lv = box_log_volume(scenario, best)
    if not math.isfinite(best_lv):
        return RefinedDemonstration(v, full, original, original, 0, 0, time.perf_counter() - t0)
    scale = np.asarray(scenario.action_scale, dtype=np.float64)
    resp = _Responses(scenario, v.shape[0])
    width = max(4, round(window / scenario.control_period))
    best_v = v

    def out_of_time() -> bool:
        return tried >= max_candidates or time.perf_counter() - t0 >= budget

    def attempt(cand: np.ndarray) -> bool:
        """Certify ``cand`` from scratch; keep it when valid, in scale and larger by min_gain."""
        nonlocal best, best_v, best_lv, tried, kept
        if np.any(np.abs(cand) > scale):
            return False
        tried += 1
        cert = certify(cand, search_samples)
        lv = box_log_volume(scenario, cert)
        if lv > best_lv + min_gain:
            best, best_v, best_lv = cert, cand, lv
            kept += 1
            return True
        return False

    while not out_of_time():
        improved = False
        for _kind, direction, a0 in _proposals(scenario, best, resp, width):
            base = best_v
            amp = a0
            if attempt(base + amp * direction):
                improved = True
                while not out_of_time():  # grow the step while it pays
                    amp *= 2.0
                    if not attempt(base + amp * direction):
                        break
            elif not out_of_time():
                improved = attempt(base + 0.25 * amp * direction)
            if improved or out_of_time():
                break  # new bindings: propose again from the kept certificate
        if not improved:
            break
    if kept and search_samples != samples_per_period:
        # the search's certificates only ranked the candidates: the kept signal is certified
        # afresh with the caller's options, and kept only when that box is larger too
        best = certify(best_v)
        best_lv = box_log_volume(scenario, best)
        if not best_lv > original:
            best, best_v, best_lv, kept = full, v, original, 0
    if not kept:
        best, best_v, best_lv = full, v, original
    best_v = np.array(best_v)
    best_v.setflags(write=False)
    return RefinedDemonstration(
        best_v, best, original, best_lv, tried, kept, time.perf_counter() - t0
    )
