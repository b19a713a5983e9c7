"""Trying to break certificates: sampling and adversarial search over a certified ball or box.

A certificate claims that every initial state with ``psi(xi0', xi0) <= delta`` reaches the Goal
at the arrival time without collision under the same ``v``. These tools look for a
counterexample by simulation (the exact closed loop, sampled at ``samples_per_period`` per period),
and, searched at radii above ``delta``, give an upper bound on the true radius: how much the
certificate wastes. For the Init-slice box (:attr:`Certificate.box`) the same is done over the
box's faces and along its corner directions (:func:`box_adversarial_search`, :func:`box_tightness`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ej_gym.certificates.ball import CertifiedBall
from ej_gym.certificates.rollout import Certificate
from ej_gym.model.linear import LinearDesign
from ej_gym.model.params import ArmParameters
from ej_gym.model.simulate import closed_loop
from ej_gym.task.scenario import Scenario

__all__ = [
    "BoxBoundaryCheck",
    "adversarial_search",
    "box_adversarial_search",
    "box_boundary_check",
    "box_margins",
    "box_tightness",
    "plant_outcomes",
    "psi_sphere",
    "tightness",
]


def psi_sphere(
    design: LinearDesign, rng: np.random.Generator, k: int, radius: float, rest: bool = False
) -> np.ndarray:
    """``k`` deviations ``e`` (k, 4N) with ``psi(e) = radius``: random directions in the P metric
    over all four derivatives, or on the rest slice (``dq = ddq = dddq = 0``)."""
    n = design.n_links
    if rest:
        e = np.zeros((k, 4 * n))
        e[:, :n] = rng.normal(size=(k, n)) / np.sqrt(design.P[:, 0, 0])
    else:
        z = rng.normal(size=(k, n, 4))
        blocks = np.stack(
            [np.linalg.solve(np.linalg.cholesky(design.P[i]).T, z[:, i].T).T for i in range(n)],
            axis=1,
        )  # (k, n, 4)
        e = np.transpose(blocks, (0, 2, 1)).reshape(k, 4 * n)
    return e * (radius / design.psi(e, np.zeros(4 * n)))[:, None]


def adversarial_search(
    scenario: Scenario,
    cert: Certificate,
    radius: float,
    rng: np.random.Generator,
    *,
    rounds: int = 12,
    batch: int = 96,
    samples_per_period: int = 8,
) -> tuple[float, np.ndarray]:
    """Search deviations ``e`` with ``psi(e) = radius`` minimising the worst of (link clearance up
    to the arrival time, goal margin at the arrival time), by batched random local search on the
    P-sphere (the deviation evolves exactly as ``e(t) = Phi(t) e``).

    Returns:
        ``(worst value, the deviation attaining it)``; a value <= 0 is a counterexample at that
        radius (m; rad for a joint-box goal).
    """
    if not cert.valid:
        raise ValueError("adversarial_search: the certificate is not valid")
    if cert.arrival_time is None:
        raise ValueError("adversarial_search: arrival_time is None (a box-only certificate)")
    design = cert.design
    n = scenario.n_links
    loop = closed_loop(design, cert.dt, samples_per_period)
    nominal = loop.rollout(cert.xi0, cert.v)
    times = cert.dt * np.arange(nominal.shape[0]) / samples_per_period
    upto = times <= cert.arrival_time + 1e-12
    idx = int(np.argmin(np.abs(times - cert.arrival_time)))
    zeros = np.zeros((cert.v.shape[0], 1, n))

    def objective(e: np.ndarray) -> np.ndarray:
        dev = loop.rollout(e, np.broadcast_to(zeros, (cert.v.shape[0], e.shape[0], n)))
        q = (nominal[:, None, :] + dev)[:, :, :n]
        clear = scenario.link_clearances(q[upto]).min(axis=(0, 2))
        return np.minimum(clear, scenario.goal_margin(q[idx]))

    def project(e: np.ndarray) -> np.ndarray:
        return e * (radius / design.psi(e, np.zeros(4 * n)))[:, None]

    pool = np.concatenate(
        [psi_sphere(design, rng, batch, radius), psi_sphere(design, rng, batch, radius, rest=True)]
    )
    values = objective(pool)
    best_e, best_v = pool[np.argmin(values)], float(values.min())
    step = 0.5
    for _ in range(rounds):
        cand = project(best_e + step * psi_sphere(design, rng, batch, radius))
        vals = objective(cand)
        if vals.min() < best_v:
            best_e, best_v = cand[np.argmin(vals)], float(vals.min())
        else:
            step *= 0.6
    return best_v, best_e


def tightness(
    scenario: Scenario,
    cert: Certificate,
    rng: np.random.Generator,
    *,
    growth: float = 1.5,
    max_growths: int = 8,
    bisections: int = 5,
    rounds: int = 8,
) -> float | None:
    """The smallest radius (psi units) at which :func:`adversarial_search` finds a failing
    initial state: an upper bound on the true certifiable radius (None if none was found up to
    ``delta * growth**max_growths``). ``cert.delta / tightness`` near 1 means little waste."""
    lo, radius, hi = cert.delta, cert.delta, None
    for _ in range(max_growths):
        radius *= growth
        if adversarial_search(scenario, cert, radius, rng, rounds=rounds)[0] <= 0:
            hi = radius
            break
        lo = radius
    if hi is None:
        return None
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if adversarial_search(scenario, cert, mid, rng, rounds=rounds)[0] <= 0:
            hi = mid
        else:
            lo = mid
    return hi


# -- boxes -----------------------------------------------------------------------------------------


def box_margins(
    scenario: Scenario,
    cert: Certificate,
    offsets: np.ndarray,
    *,
    samples_per_period: int = 16,
    criterion: str = "claim",
) -> np.ndarray:
    """Exact rollouts from Init-slice states ``box centre + offsets`` under the certificate's
    signal: the worst of the link clearances and the goal margin, per state (m; <= 0 fails).

    Args:
        scenario: the task.
        cert: a certificate with a box.
        offsets: (B, D) offsets from the box centre in Init coordinates (``q``, or ``(q, dq)``).
        samples_per_period: sub-samples per period at which the rollouts are checked.
        criterion: ``"claim"``: what the certificate states (no collision up to the box's arrival
            time, in the Goal at it); ``"task"``: the task itself, as the env judges it (some
            period end up to ``t_max`` and the signal's end is in the Goal with no collision at
            any sub-sample before it; the value is then the best over those period ends of
            min(clearance so far, goal margin)).
    """
    if cert.box is None:
        raise ValueError("box_margins: the certificate has no box")
    n = scenario.n_links
    off = np.atleast_2d(np.asarray(offsets, dtype=np.float64))
    d = cert.box.shape[0]
    xi = np.zeros((off.shape[0], 4 * n))
    xi[:, :d] = cert.xi0[:d] + off
    s = int(samples_per_period)
    traj = closed_loop(cert.design, cert.dt, s).rollout(xi, cert.v)  # (M, B, 4N)
    times = cert.dt * np.arange(traj.shape[0]) / s
    q = traj[..., :n]
    if criterion == "claim":
        assert cert.box_arrival_time is not None  # a certificate with a box has its arrival time
        upto = times <= cert.box_arrival_time + 1e-12
        clear = scenario.link_clearances(q[upto]).min(axis=(0, 2))
        idx = int(np.argmin(np.abs(times - cert.box_arrival_time)))
        return np.minimum(clear, scenario.goal_margin(q[idx]))
    if criterion != "task":
        raise ValueError(f"box_margins: criterion must be 'claim' or 'task', got {criterion!r}")
    upto = np.arange(times.shape[0]) <= s * scenario.max_steps
    clear = np.minimum.accumulate(scenario.link_clearances(q[upto]).min(axis=2), axis=0)
    ends = np.arange(s, clear.shape[0], s)  # the period ends, where the env checks the Goal
    if ends.size == 0:
        return np.full(off.shape[0], -np.inf)
    margin = scenario.goal_margin(q[ends])
    return np.max(np.minimum(clear[ends], margin), axis=0)


def _to_faces(u: np.ndarray) -> np.ndarray:
    """Project points of the cube [-1, 1]^D (rows) onto its boundary (the largest coordinate)."""
    u = np.clip(u, -1.0, 1.0)
    j = np.argmax(np.abs(u), axis=1)
    rows = np.arange(u.shape[0])
    u[rows, j] = np.where(u[rows, j] >= 0, 1.0, -1.0)
    return u


def box_adversarial_search(
    scenario: Scenario,
    cert: Certificate,
    scale: float,
    rng: np.random.Generator,
    *,
    rounds: int = 8,
    batch: int = 64,
    samples_per_period: int = 16,
) -> tuple[float, np.ndarray]:
    """Search the faces of ``scale`` times the certified box for the state whose rollout comes
    closest to failing the certificate's claim (random corners and face points, then batched
    local search projected back onto the faces).

    Returns:
        ``(worst value, the offset attaining it)``; a value <= 0 is a counterexample at that scale.
    """
    if cert.box is None:
        raise ValueError("box_adversarial_search: the certificate has no box")
    half = scale * cert.box
    d = half.shape[0]
    corners = rng.choice([-1.0, 1.0], size=(batch, d))
    faces = _to_faces(rng.uniform(-1.0, 1.0, size=(batch, d)))
    pool = np.concatenate([corners, faces])

    def value(u: np.ndarray) -> np.ndarray:
        return box_margins(scenario, cert, u * half, samples_per_period=samples_per_period)

    vals = value(pool)
    best_u, best_v = pool[int(np.argmin(vals))], float(vals.min())
    step = 0.5
    for _ in range(rounds):
        cand = _to_faces(best_u + step * rng.normal(size=(batch, d)))
        vals = value(cand)
        if vals.min() < best_v:
            best_u, best_v = cand[int(np.argmin(vals))], float(vals.min())
        else:
            step *= 0.6
    return best_v, best_u * half


def box_tightness(
    scenario: Scenario,
    cert: Certificate,
    rng: np.random.Generator,
    *,
    corners: int = 32,
    criterion: str = "task",
    max_scale: float = 8.0,
    bisections: int = 10,
    samples_per_period: int = 16,
) -> float | None:
    """Certified half-width over the smallest failing scale along the box's corner directions.

    Along each corner direction ``sigma`` (all ``2^D`` when ``D <= log2(corners)``, else
    ``corners`` random ones) the smallest ``lambda >= 1`` whose start ``centre + lambda sigma
    box`` fails (:func:`box_margins` with ``criterion``) is bracketed by doubling and bisected
    (``bisections`` steps); the result is ``1 / min lambda`` (1: the box is as large as what
    holds along some corner). None when nothing fails up to ``max_scale``.
    """
    if cert.box is None:
        raise ValueError("box_tightness: the certificate has no box")
    d = cert.box.shape[0]
    if 2**d <= corners:
        sig = ((np.arange(2**d)[:, None] >> np.arange(d)[None, :]) & 1) * 2.0 - 1.0
    else:
        sig = rng.choice([-1.0, 1.0], size=(corners, d))
    sig = sig * (cert.box > 0)

    def fails(lam: np.ndarray, directions: np.ndarray) -> np.ndarray:
        off = lam[:, None] * directions * cert.box
        vals = box_margins(
            scenario, cert, off, samples_per_period=samples_per_period, criterion=criterion
        )
        return vals <= 0

    lo = np.ones(sig.shape[0])
    hi = np.full(sig.shape[0], np.nan)
    lam = np.ones(sig.shape[0])
    while True:
        lam = np.where(np.isnan(hi), lam * 1.25, lam)
        open_ = np.isnan(hi) & (lam <= max_scale)
        if not open_.any():
            break
        f = fails(lam[open_], sig[open_])
        idx = np.flatnonzero(open_)
        hi[idx[f]] = lam[idx[f]]
        lo[idx[~f]] = lam[idx[~f]]
    found = ~np.isnan(hi)
    if not found.any():
        return None
    lo, hi = lo[found], hi[found]
    sig = sig[found]
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        f = fails(mid, sig)
        hi = np.where(f, mid, hi)
        lo = np.where(f, lo, mid)
    return float(1.0 / hi.min())


class BoxBoundaryCheck(NamedTuple):
    """What :func:`box_boundary_check` found.

    Attributes:
        n_states: states simulated; ``n_boxes``: boxes they were drawn from.
        failures: ``(ball index, reason)`` per failed state.
    """

    n_states: int
    n_boxes: int
    failures: list[tuple[int, str]]


def plant_outcomes(
    scenario: Scenario,
    design: LinearDesign,
    states: np.ndarray,
    signals: list[np.ndarray],
    messages: dict[str, Callable[[int, float], str]],
    *,
    samples_per_period: int = 8,
    substeps: int = 2,
    within_t_max: bool = False,
    plants: Sequence[ArmParameters | None] | None = None,
    torque_limits: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str | None]]:
    """Plant-mode rollouts of many start states at once, each with its own signal: RK4 on the
    nonlinear arm under the linearizing torque (:class:`~ej_gym.model.simulate.PlantClosedLoop`,
    ``samples_per_period * substeps`` steps per control period), for at most ``min(longest
    signal, max_steps)`` periods. A state succeeds at the first end of a control period where it
    is in the Goal (where the env checks the Goal) with no collision at any sub-sample before
    (the start included); it fails at a collision, a commanded torque beyond a limit at a
    sub-sample, a non-finite step, the end of its own signal, or when the periods run out.

    Args:
        scenario: the task.
        design: the linear design the signals were made for.
        states: (B, 4N) start states.
        signals: B signals (T_b, N), each held at its last value past its end.
        messages: the failure reasons, ``messages[kind](b, t)`` for ``kind`` in
            ``"collision"``, ``"signal"`` (its signal ended first), ``"nonfinite"``, ``"t_max"``
            (undecided at the end) and, with ``torque_limits``, ``"torque"``.
        samples_per_period: checking sub-samples per control period.
        substeps: RK4 steps per sub-sample.
        within_t_max: check only up to ``max_steps`` periods (``t <= t_max``).
        plants: B plant parameters (None: the controller's model) the states are simulated on;
            the controller keeps the scenario's model. Default: the model for every state.
        torque_limits: (N,) N m or None: the commanded torque (the controller's model, never
            clipped) is checked against them at every sub-sample.

    Returns:
        ``(succeeded (B,), reasons)``: reasons None for the states that succeeded.
    """
    from ej_gym.model.simulate import PlantClosedLoop

    n = scenario.n_links
    s = int(samples_per_period)
    dt = scenario.control_period
    count = states.shape[0]
    lengths = np.array([v.shape[0] for v in signals])
    periods = min(int(lengths.max()), scenario.max_steps)
    vs = np.stack([np.concatenate([v, np.repeat(v[-1:], periods, 0)])[:periods] for v in signals])
    succeeded = np.zeros(count, dtype=bool)
    failed = np.zeros(count, dtype=bool)
    reasons: list[str | None] = [None] * count
    arm = scenario.dynamics
    limits = None if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)

    def fail(mask: np.ndarray, kind: str, t: float) -> None:
        for b in np.flatnonzero(mask):
            reasons[b] = messages[kind](int(b), t)
        failed[mask] = True

    groups: dict[int, tuple[ArmParameters | None, list[int]]] = {}
    for b, plant in enumerate(plants if plants is not None else [None] * count):
        groups.setdefault(id(plant), (plant, []))[1].append(b)
    for plant, members in groups.values():
        idx = np.asarray(members)
        loop = PlantClosedLoop(arm, design, dt / s, substeps=int(substeps), plant=plant)

        def check(q: np.ndarray, t: float, period_end: bool, idx: np.ndarray = idx) -> None:
            """Decide the group's undecided states at one sub-sample: a collision fails; at a
            period end the Goal succeeds."""
            open_ = np.zeros(count, dtype=bool)
            open_[idx] = True
            open_ &= ~(succeeded | failed)
            hit = np.zeros(count, dtype=bool)
            hit[idx] = scenario.in_collision(q)
            hit &= open_
            fail(hit, "collision", t)
            if period_end:
                arrived = np.zeros(count, dtype=bool)
                arrived[idx] = scenario.in_goal(q)
                succeeded[open_ & ~hit & arrived] = True

        def over(x: np.ndarray, vk: np.ndarray, t: float, idx: np.ndarray = idx) -> None:
            """Fail the group's undecided states whose commanded torque breaks a limit."""
            if limits is None:
                return
            u = arm.linearizing_torque(x, design.feedback(arm.xi(x), vk))
            bad = np.zeros(count, dtype=bool)
            bad[idx] = np.any(np.abs(u) > limits, axis=1)
            fail(bad & ~(succeeded | failed), "torque", t)

        x = states[idx].copy()
        check(x[:, :n], 0.0, False)
        for k in range(periods):
            fail(~(succeeded | failed) & np.isin(np.arange(count), idx) & (lengths <= k),
                 "signal", dt * k)  # fmt: skip
            if np.all((succeeded | failed)[idx]):
                break
            vk = np.ascontiguousarray(vs[idx, k])
            for sub in range(s):
                if limits is not None:
                    over(x, vk, dt * (k + sub / s))
                res = loop.step(x, vk)
                ok = np.asarray(res.ok)  # (b,): a batch step
                t = dt * (k + (sub + 1) / s)
                bad = np.zeros(count, dtype=bool)
                bad[idx] = ~ok
                fail(bad & ~(succeeded | failed), "nonfinite", t)
                x = np.where(ok[:, None], res.x, x)
                if not within_t_max or k < scenario.max_steps:
                    check(x[:, :n], t, sub == s - 1)
    fail(~(succeeded | failed), "t_max", dt * periods)
    return succeeded, reasons


def box_boundary_check(
    scenario: Scenario,
    design: LinearDesign,
    balls: list[CertifiedBall],
    n_states: int,
    rng: np.random.Generator,
    *,
    samples_per_period: int = 8,
    substeps: int = 2,
) -> BoxBoundaryCheck:
    """Plant-mode rollouts from the corners and faces of the balls' boxes, where a box is most
    likely to fail. The boxes take turns (a random order); each turn draws a random corner or a
    random point on a random face (alternately), at ``1 - 1e-12`` of the half-widths against
    rounding. Each state is the Init-slice state with those linear coordinates, simulated by RK4
    on the nonlinear arm under the linearizing torque
    (:class:`~ej_gym.model.simulate.PlantClosedLoop`, ``samples_per_period * substeps`` steps per
    period) with its ball's signal; it succeeds when at some period end up to ``t_max`` and the
    signal's end it is in the Goal with no collision at any sub-sample before.

    Args:
        scenario: the task.
        design: the linear design of the balls.
        balls: the balls; those without a box are skipped.
        n_states: states to simulate in all (0 when no ball has a box).
        rng: random generator.
        samples_per_period: checking sub-samples per control period.
        substeps: RK4 steps per sub-sample.
    """
    if int(n_states) < 0:
        raise ValueError(f"box_boundary_check: n_states must be >= 0, got {n_states}")
    n = scenario.n_links
    boxed = [j for j, b in enumerate(balls) if b.box is not None and np.any(b.box > 0)]
    if not boxed or int(n_states) == 0:
        return BoxBoundaryCheck(0, len(boxed), [])
    order = rng.permutation(len(boxed))
    count = int(n_states)
    which = np.array([boxed[order[i % len(boxed)]] for i in range(count)], dtype=np.int64)
    xi = np.zeros((count, 4 * n))
    for i, j in enumerate(which):
        box = balls[j].box
        d = box.shape[0]
        u = rng.choice([-1.0, 1.0], size=d)
        if (i // len(boxed)) % 2 == 1:  # a face: one coordinate on the boundary
            u = rng.uniform(-1.0, 1.0, size=d)
            face = rng.integers(d)
            u[face] = rng.choice([-1.0, 1.0])
        xi[i, :d] = balls[j].xi0[:d] + u * box * (1.0 - 1e-12)
    states = scenario.dynamics.state_from_xi(xi)
    messages = {
        "collision": lambda b, t: f"box state collides at t = {t:.3f} s",
        "signal": lambda b, t: "box state never in the Goal during its signal",
        "nonfinite": lambda b, t: "box state's rollout became non-finite",
        "t_max": lambda b, t: "box state never in the Goal up to t_max",
    }
    _, reasons = plant_outcomes(
        scenario, design, states, [balls[j].v for j in which], messages,
        samples_per_period=samples_per_period, substeps=substeps, within_t_max=True,
    )  # fmt: skip
    return BoxBoundaryCheck(
        count, len(boxed), [(int(which[b]), r) for b, r in enumerate(reasons) if r is not None]
    )
