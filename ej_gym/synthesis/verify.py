"""Verification of a synthesised controller by simulation: covered initial states sampled inside
its balls (:func:`sample_covered_states`) and simulated in *plant mode* (RK4 on the nonlinear arm
under the linearizing feedback, fine steps; on the model, or for a controller that claims an
uncertainty and torque limits on plants of that box with the torque checked: the certificate's
setting) under the selected ball's signal, checking collisions at fine sub-samples
and the Goal at the ends of control periods, where the env checks it and where certificates
place their arrival (:func:`verify_controller`)."""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from ej_gym.certificates.controller import CertifiedController
from ej_gym.certificates.falsify import plant_outcomes
from ej_gym.coverage.registry import make_coverage
from ej_gym.model.params import ArmParameters

__all__ = ["VerificationResult", "plants_for", "sample_covered_states", "verify_controller"]


class VerificationResult(NamedTuple):
    """Outcome of :func:`verify_controller`.

    Attributes:
        n_samples: initial states simulated; ``n_succeeded``: how many were in the Goal at a
            period end by ``t_max`` without a collision (checked at every sub-sample) before.
        states: (M, 4N) the initial states; ``ball_indices``: (M,) the ball replayed for each.
        succeeded: (M,) bool; ``reasons``: per state, None or why it failed.
        wall_time: s.
        plants: per state, the plant's parameters it was simulated on (None: the controller's
            model); all None unless the controller claims an uncertainty.
        torque_limits: (N,) N m the commanded torque was checked against, or None.
    """

    n_samples: int
    n_succeeded: int
    states: np.ndarray
    ball_indices: np.ndarray
    succeeded: np.ndarray
    reasons: tuple[str | None, ...]
    wall_time: float
    plants: tuple[ArmParameters | None, ...] = ()
    torque_limits: np.ndarray | None = None

    @property
    def all_succeeded(self) -> bool:
        """Whether every sampled state succeeded."""
        return self.n_samples > 0 and self.n_succeeded == self.n_samples


def sample_covered_states(
    controller: CertifiedController, n: int, rng: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` initial states of Init inside the controller's balls: the balls in turn (a random
    order), each sampled uniformly in its set on the Init slice (rejection from the set's
    bounding box clipped to the Init box).

    Returns:
        ``(states (n, 4N), points (n, D) in Init coordinates, ball (n,) the ball sampled)``.

    Raises:
        ValueError: no ball meets Init (nothing to sample).
    """
    gen = np.random.default_rng(rng)
    scen, design = controller.scenario, controller.design
    cov = make_coverage("boxes", scen, design)
    boxes: list[tuple[int, np.ndarray, np.ndarray]] = []
    for j, ball in enumerate(controller.balls):
        bb = ball.slice_hull(design, cov.dims)
        if bb is None:
            continue
        lo = np.maximum(bb[0], cov.low)
        hi = np.minimum(bb[1], cov.high)
        if np.all(lo <= hi):
            boxes.append((j, lo, hi))
    if not boxes:
        raise ValueError("sample_covered_states: no ball of the controller meets Init")
    order = gen.permutation(len(boxes))
    points = np.empty((int(n), cov.dims))
    which = np.empty(int(n), dtype=np.int64)
    filled = 0
    turn = 0
    dead: set[int] = set()
    while filled < n:
        if len(dead) == len(boxes):
            raise ValueError("sample_covered_states: could not sample inside any ball in Init")
        k = int(order[turn % len(boxes)])
        turn += 1
        if k in dead:
            continue
        j, lo, hi = boxes[k]
        for _ in range(50):
            cand = lo + (hi - lo) * gen.random((64, cov.dims))
            inside = controller.balls[j].contains_xi(cov.to_xi(cand), design)
            if inside.any():
                points[filled] = cand[int(np.argmax(inside))]
                which[filled] = j
                filled += 1
                break
        else:
            dead.add(k)
    states = (
        np.stack([cov.initial_state(z) for z in points]) if n else np.zeros((0, 4 * scen.n_links))
    )
    return states, points, which


def plants_for(
    controller: CertifiedController, n: int, rng: Any = None, distinct: int = 32
) -> list[ArmParameters | None]:
    """The plants ``n`` verification states are simulated on.

    For a controller that claims an uncertainty
    (:attr:`~ej_gym.certificates.controller.CertifiedController.uncertainty`): ``distinct``
    plants (at most), half of them corners of the parameter box (a seeded random subset of the
    corners when there are more than 1024, then a random choice among them) and half drawn
    uniformly inside it, handed to the states in turn (states of one plant are simulated as one
    batch). Otherwise the model (None) for every state.
    """
    unc = controller.uncertainty
    if unc is None or unc.is_exact:
        return [None] * int(n)
    gen = np.random.default_rng(rng)
    params = controller.scenario.arm
    k = max(1, min(int(distinct), int(n)))
    corners = list(unc.corners(params, limit=1024, rng=gen))
    picked = [corners[int(i)] for i in gen.permutation(len(corners))[: (k + 1) // 2]]
    pool: list[ArmParameters | None] = [*picked, *unc.sample(params, k - len(picked), rng=gen)]
    order = gen.permutation(len(pool))
    return [pool[int(order[i % len(pool)])] for i in range(int(n))]


def verify_controller(
    controller: CertifiedController,
    n_samples: int = 200,
    seed: int = 0,
    *,
    samples_per_period: int = 8,
    substeps: int = 2,
    plants: int = 32,
) -> VerificationResult:
    """Simulate covered initial states in plant mode under the controller's choice of ball.

    States come from :func:`sample_covered_states`; each is replayed with the signal of the ball
    :meth:`CertifiedController.select` picks (the sampled ball if rounding puts the state just
    outside every ball). The plant is RK4 on the nonlinear arm under the linearizing feedback
    (:class:`~ej_gym.model.simulate.PlantClosedLoop`, the controller's model), ``samples_per_period
    * substeps`` steps per control period. A state succeeds when at some period end ``t <=
    t_max`` the arm is in the Goal and no sub-sample up to ``t`` collides (the env's criterion).

    A controller whose balls claim an uncertainty and torque limits (robust sets) is checked on
    what it claims: each state on a plant of :func:`plants_for` (a corner or an interior point
    of the parameter box; at most ``plants`` distinct ones), and the commanded torque against the
    limits at every sub-sample.

    Raises:
        ValueError: an empty controller, or no ball meets Init.
    """
    t_start = time.perf_counter()
    if len(controller) == 0:
        raise ValueError("verify_controller: the controller has no balls")
    scen, design = controller.scenario, controller.design
    states, _, sampled = sample_covered_states(controller, int(n_samples), seed)
    chosen = np.asarray(controller.select(states), dtype=np.int64).reshape(-1)
    chosen = np.where(chosen < 0, sampled, chosen)
    drawn = plants_for(controller, states.shape[0], np.random.SeedSequence([int(seed), 1]), plants)
    limits = controller.torque_limits
    names: dict[int, int] = {}
    for p in drawn:
        if p is not None:
            names.setdefault(id(p), len(names))

    def on(b: int) -> str:
        return f"ball {int(chosen[b])}" + (
            "" if drawn[b] is None else f", plant {names[id(drawn[b])]}"
        )

    messages = {
        "collision": lambda b, t: f"collision at t = {t:.3f} s ({on(b)})",
        "signal": lambda b, t: f"never in the Goal during its signal ({on(b)})",
        "nonfinite": lambda b, t: f"the plant-mode integration failed (non-finite state; {on(b)})",
        "t_max": lambda b, t: f"never in the Goal by t_max = {scen.t_max} s ({on(b)})",
        "torque": lambda b, t: f"commanded torque beyond a limit at t = {t:.3f} s ({on(b)})",
    }
    succeeded, reasons = plant_outcomes(
        scen, design, states, [controller.balls[int(j)].v for j in chosen], messages,
        samples_per_period=samples_per_period, substeps=substeps, plants=drawn,
        torque_limits=limits,
    )  # fmt: skip
    return VerificationResult(
        n_samples=int(states.shape[0]),
        n_succeeded=int(succeeded.sum()),
        states=states,
        ball_indices=chosen,
        succeeded=succeeded,
        reasons=tuple(reasons),
        wall_time=time.perf_counter() - t_start,
        plants=tuple(drawn),
        torque_limits=limits,
    )
