"""Linear design of the feedback-linearized arm and its quadratic control autobisimulation function.

After exact feedback linearization (``docs/theory.md#feedback-linearization``) link ``i`` is a
chain of four integrators ``xi_i = (q_i, q_i', q_i'', q_i''')`` (rad, rad/s, rad/s^2, rad/s^3);
the feedback ``w_i = K_i xi_i + v_i`` (rad/s^4) closes the loop
``xi_i' = (A + B K_i) xi_i + B v_i``.
A :class:`LinearDesign` holds ``K_i`` and a ``P_i > 0`` with the decay LMI
``Acl_i^T P_i + P_i Acl_i <= -2 alpha P_i`` and ``P_i >= C^T C``, so that
``psi = sqrt(sum_i e_i^T P_i e_i)`` never increases between two trajectories under a common
input and bounds ``|Delta q_i| <= g_i psi_i`` (the CAF theorem and its proof:
``docs/theory.md#caf``).

Every design is verified in ``__post_init__``, whichever way it was made (LQR, pole placement or
an SDP with a bandwidth bound ``gain_bound``: ``docs/theory.md#design-recipes``); a design that
fails is never returned (``ValueError`` naming the field, the link and the reason). The checks,
each with a margin that proves the exact inequality for the stored floating-point ``K``, ``P``
and ``alpha``, are listed in ``docs/theory.md#design-verification``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import warnings
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
import scipy.linalg

__all__ = [
    "A_CHAIN",
    "B_CHAIN",
    "C_CHAIN",
    "DEFAULT_SDP_GAIN_BOUND",
    "LinearDesign",
    "lyapunov_repair",
]

A_CHAIN: np.ndarray = np.diag(np.ones(3), 1)
"""The 4x4 upper shift matrix ``A`` of one chain of four integrators."""
B_CHAIN: np.ndarray = np.eye(4)[:, 3].copy()
"""``B = e4`` of one chain, shape (4,)."""
C_CHAIN: np.ndarray = np.eye(4)[0].copy()
"""``C = e1^T`` of one chain, shape (4,)."""
for _arr in (A_CHAIN, B_CHAIN, C_CHAIN):
    _arr.setflags(write=False)

DEFAULT_SDP_GAIN_BOUND: float = 10.0
"""Default closed-loop pole radius bound ``r`` of :meth:`LinearDesign.sdp`, rad/s."""

# --- verification tolerances (docs/theory.md#design-verification: why they are sound) --------
SYM_RTOL: float = 1e-12
"""``||P - P^T|| <= SYM_RTOL ||P||`` (Frobenius) is accepted as symmetric (then symmetrised)."""
PD_RTOL: float = 1e-12
"""``lambda_min(P') >= PD_RTOL ||P'||``: positive definiteness with margin."""
LMI_RTOL: float = 1e-10
"""``lambda_max(M') <= -LMI_RTOL S'``: the strict decay-LMI margin."""
OUT_RTOL: float = 1e-12
"""``lambda_min(P' - t1^2 e1 e1^T) >= OUT_RTOL ||P'||``: ``P >= C^T C`` with margin."""

_METHODS = ("lqr", "place", "sdp", "robust", "custom")
# SCS's defaults (1e-4) leave LMI violations of order 1e-5, more than the strict margin.
_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200_000},
}
_SAFETY_FACTORS = (1e-9, 1e-8, 1e-7, 1e-6, 1e-5)
_GAIN_INFLATION = (0.0, 1e-12, 1e-11, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5)


# ----------------------------------------------------------------------------------------------
# helpers on one 4x4 block
# ----------------------------------------------------------------------------------------------
def _closed_loop(k_row: np.ndarray) -> np.ndarray:
    """``A + B K`` for one chain, K of shape (4,)."""
    acl = np.array(A_CHAIN)
    acl[3, :] += k_row
    return acl


def _equilibrator(p: np.ndarray) -> np.ndarray:
    """Powers of two ``t`` with ``t_k^2 P_kk`` in ``[1/2, 2]`` (requires ``P_kk > 0``)."""
    return np.exp2(-np.round(0.5 * np.log2(np.diag(p))))


def _sym_eigvals(m: np.ndarray) -> np.ndarray:
    """Eigenvalues of the symmetric part of ``m`` (ascending)."""
    return np.linalg.eigvalsh(0.5 * (m + m.T))


def _scale_to_output(p0: np.ndarray, safety: float) -> np.ndarray:
    """``(1 + safety) (P0^-1)_11 P0``: the least multiple of ``P0`` with ``P >= C^T C``, inflated.

    Schur complement: ``P - e1 e1^T >= 0`` iff ``(P^-1)_11 <= 1`` (for ``P > 0``); the multiple
    ``c P0`` has ``((c P0)^-1)_11 = (P0^-1)_11 / c``.
    """
    p0 = 0.5 * (p0 + p0.T)
    t = _equilibrator(p0)
    p0e = p0 * np.outer(t, t)
    inv11 = np.linalg.solve(p0e, np.eye(4)[:, 0])[0] * t[0] ** 2
    if not (np.isfinite(inv11) and inv11 > 0):
        raise ValueError(f"cannot scale P0 to P >= C^T C: (P0^-1)_11 = {inv11}")
    p = (1.0 + safety) * inv11 * p0
    return 0.5 * (p + p.T)


def _lyapunov_decay(acl: np.ndarray, alpha: float, rhs: np.ndarray) -> np.ndarray:
    """``P0`` solving ``(Acl + alpha I)^T P0 + P0 (Acl + alpha I) = -rhs``."""
    shifted = acl + alpha * np.eye(4)
    p0 = scipy.linalg.solve_continuous_lyapunov(shifted.T, -rhs)
    return 0.5 * (p0 + p0.T)


def lyapunov_repair(acl: np.ndarray, p_raw: np.ndarray, alpha: float) -> np.ndarray:
    """A certificate close to an approximate one: ``P0`` with a strict decay LMI for ``Acl``.

    Works in the equilibrated coordinates of ``p_raw`` (``P' = T P T``, ``Acl' = T^-1 Acl T``,
    ``T`` diagonal powers of two). With ``W`` the residual ``-(Acl'^T P' + P' Acl' + 2 alpha P')``,
    its eigenvalues clipped from below to ``1e-7 * 2 ||Acl'|| ||P'||``, ``P0'`` solves
    ``(Acl' + alpha I)^T P0' + P0' (Acl' + alpha I) = -W``. Then ``P0' - P'`` solves the same
    equation with a negative semidefinite right-hand side, so ``P0 >= p_raw`` (a small
    correction when ``p_raw`` nearly works) and ``Acl^T P0 + P0 Acl + 2 alpha P0 < 0`` with a
    margin 1000 times the one :class:`LinearDesign` demands.

    Args:
        acl: 4x4 closed loop, with every eigenvalue's real part ``< -alpha``.
        p_raw: 4x4 symmetric approximate certificate with a positive diagonal.
        alpha: decay rate, 1/s.

    Returns:
        ``P0``, 4x4 symmetric (still to be scaled to ``P >= C^T C`` and verified).
    """
    p_raw = 0.5 * (p_raw + p_raw.T)
    t = _equilibrator(p_raw)
    pe = p_raw * np.outer(t, t)
    acl_e = acl * np.outer(1.0 / t, t)
    resid = -(acl_e.T @ pe + pe @ acl_e + 2.0 * alpha * pe)
    resid = 0.5 * (resid + resid.T)
    w, v = np.linalg.eigh(resid)
    floor = 2e-7 * float(np.linalg.norm(pe)) * float(np.linalg.norm(acl_e))
    rhs = (v * np.maximum(w, floor)) @ v.T
    p0e = _lyapunov_decay(acl_e, alpha, 0.5 * (rhs + rhs.T))
    p0 = p0e * np.outer(1.0 / t, 1.0 / t)
    return 0.5 * (p0 + p0.T)


def _as_block_q(q: Any, name: str) -> np.ndarray:
    """A 4x4 symmetric PSD weight from ``None`` (identity), a length-4 diagonal or a 4x4 array."""
    if q is None:
        return np.eye(4)
    arr = np.array(q, dtype=np.float64)
    if arr.shape == (4,):
        arr = np.diag(arr)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be None, 4 finite diagonal entries or a finite 4x4 array")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
        raise ValueError(f"{name}: must be symmetric")
    return 0.5 * (arr + arr.T)


def _check_n_links(n_links: Any, owner: str) -> int:
    if isinstance(n_links, bool) or int(n_links) != n_links or n_links < 1:
        raise ValueError(f"{owner}: n_links must be a positive integer, got {n_links!r}")
    return int(n_links)


def _check_alpha(alpha: Any, owner: str) -> float:
    try:
        a = float(alpha)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: alpha must be a number, got {alpha!r}") from None
    if not (math.isfinite(a) and a >= 0.0):
        raise ValueError(f"{owner}: alpha must be finite and >= 0 (1/s), got {alpha!r}")
    return a


# ----------------------------------------------------------------------------------------------
# the design
# ----------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class LinearDesign:
    """Per-link linear feedback ``w_i = K_i xi_i + v_i`` and its verified quadratic CAF.

    The flat state layout is ``xi = [q (N), dq (N), ddq (N), dddq (N)]``:
    ``xi.reshape(..., 4, N)[..., k, i]`` is the k-th time derivative of ``q_i``.

    Attributes:
        K: shape (N, 4); row ``i`` is ``K_i`` (units rad/s^4 per unit of each xi component:
            1/s^4, 1/s^3, 1/s^2, 1/s).
        P: shape (N, 4, 4); the diagonal blocks ``P_i`` of ``P`` (symmetric positive definite,
            units chosen so ``e^T P_i e`` is in rad^2).
        alpha: verified decay rate of ``psi``, 1/s, ``>= 0``.
        method: how it was made: ``"lqr"``, ``"place"``, ``"sdp"`` or ``"custom"``.

    Raises:
        ValueError: at construction, naming the field, the link and the reason, when a shape is
            wrong, a value is not finite, ``P_i`` is not symmetric positive definite, ``A + B K_i``
            is not Hurwitz, the decay LMI fails (with the strict margin) or ``P_i >= C^T C``
            fails. The tolerances: ``docs/theory.md#design-verification``.
    """

    K: np.ndarray
    P: np.ndarray
    alpha: float = 0.0
    method: str = "custom"

    METHODS: ClassVar[tuple[str, ...]] = _METHODS

    # -- construction and verification ---------------------------------------------------------
    def __post_init__(self) -> None:
        k = self._as_array(self.K, "K")
        p = self._as_array(self.P, "P")
        if k.ndim != 2 or k.shape[1] != 4 or k.shape[0] < 1:
            raise ValueError(f"LinearDesign.K: must have shape (N, 4) with N >= 1, got {k.shape}")
        n = k.shape[0]
        if p.shape != (n, 4, 4):
            raise ValueError(
                f"LinearDesign.P: must have shape (N, 4, 4) = {(n, 4, 4)}, got {p.shape}"
            )
        for name, arr in (("K", k), ("P", p)):
            bad = ~np.isfinite(arr.reshape(n, -1)).all(axis=1)
            if bad.any():
                raise ValueError(
                    f"LinearDesign.{name}[{int(np.argmax(bad))}]: every entry must be finite"
                )
        alpha = _check_alpha(self.alpha, "LinearDesign.alpha")
        if self.method not in _METHODS:
            raise ValueError(f"LinearDesign.method: must be one of {_METHODS}, got {self.method!r}")

        p_sym = np.empty_like(p)
        gains = np.empty(n)
        for i in range(n):
            p_sym[i], gains[i] = self._verify_block(i, k[i], p[i], alpha)

        k.setflags(write=False)
        p_sym.setflags(write=False)
        gains.setflags(write=False)
        object.__setattr__(self, "K", k)
        object.__setattr__(self, "P", p_sym)
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "_gain", gains)

    @staticmethod
    def _as_array(raw: Any, name: str) -> np.ndarray:
        try:
            return np.array(raw, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"LinearDesign.{name}: not a numeric array ({exc})") from None

    @staticmethod
    def _verify_block(
        i: int, k_row: np.ndarray, p: np.ndarray, alpha: float
    ) -> tuple[np.ndarray, float]:
        """Check one link's block; return the symmetrised ``P_i`` and its certified gain ``g_i``."""
        where = f"LinearDesign.P[{i}]"
        pnorm = float(np.linalg.norm(p))
        asym = float(np.linalg.norm(p - p.T))
        if not (pnorm > 0.0) or asym > SYM_RTOL * pnorm:
            raise ValueError(
                f"{where}: not symmetric (||P - P^T|| = {asym:.3e}, ||P|| = {pnorm:.3e})"
            )
        p = 0.5 * (p + p.T)
        if np.any(np.diag(p) <= 0.0):
            raise ValueError(f"{where}: not positive definite (diagonal {np.diag(p)})")
        t = _equilibrator(p)
        pe = p * np.outer(t, t)
        pe_norm = float(np.linalg.norm(pe))
        lam_min = float(_sym_eigvals(pe)[0])
        if lam_min < PD_RTOL * pe_norm:
            raise ValueError(
                f"{where}: not positive definite with margin (equilibrated lambda_min = "
                f"{lam_min:.3e} < {PD_RTOL:g} * {pe_norm:.3e})"
            )
        acl = _closed_loop(k_row)
        re_max = float(np.max(np.linalg.eigvals(acl).real))
        if not re_max < 0.0:
            raise ValueError(
                f"LinearDesign.K[{i}]: A + B K is not Hurwitz (max real part of its eigenvalues "
                f"{re_max:.6g} >= 0)"
            )
        acl_e = acl * np.outer(1.0 / t, t)  # T^-1 Acl T
        m = acl_e.T @ pe + pe @ acl_e + 2.0 * alpha * pe
        scale = 2.0 * float(np.linalg.norm(acl_e)) * pe_norm + 2.0 * alpha * pe_norm
        lmi = float(_sym_eigvals(m)[-1])
        if lmi > -LMI_RTOL * scale:
            raise ValueError(
                f"{where}: decay LMI (A+BK)^T P + P (A+BK) + 2 alpha P < 0 fails for alpha = "
                f"{alpha:g}: equilibrated lambda_max = {lmi:.3e} > -{LMI_RTOL:g} * {scale:.3e}"
            )
        e1e1 = np.zeros((4, 4))
        e1e1[0, 0] = t[0] ** 2
        out = float(_sym_eigvals(pe - e1e1)[0])
        if out < OUT_RTOL * pe_norm:
            raise ValueError(
                f"{where}: P >= C^T C fails (equilibrated lambda_min(P - C^T C) = {out:.3e} < "
                f"{OUT_RTOL:g} * {pe_norm:.3e})"
            )
        # certified joint deviation gain: smallest tried g >= computed sqrt((P^-1)_11), g <= 1,
        # with P >= e1 e1^T / g^2 proven by the same eigenvalue test.
        inv11 = float(np.linalg.solve(pe, np.eye(4)[:, 0])[0]) * t[0] ** 2
        g_hat = math.sqrt(max(inv11, 0.0))
        for infl in _GAIN_INFLATION:
            g = min(1.0, g_hat * (1.0 + infl))
            if g >= 1.0:
                return p, 1.0  # proven by the P >= C^T C test above
            if g > 0.0:
                m_g = pe.copy()
                m_g[0, 0] -= t[0] ** 2 / (g * g)
                if float(_sym_eigvals(m_g)[0]) >= OUT_RTOL * pe_norm:
                    return p, g
        return p, 1.0

    # -- constructors --------------------------------------------------------------------------
    @classmethod
    def from_blocks(
        cls,
        K: Any,
        P: Any,
        alpha: float = 0.0,
        *,
        n_links: int | None = None,
        method: str = "custom",
    ) -> LinearDesign:
        """A design from given gains and CAF blocks (verified like every design).

        Args:
            K: shape (N, 4) (one row per link) or (4,) (one block).
            P: shape (N, 4, 4) or (4, 4) (one block).
            alpha: claimed decay rate, 1/s (verified).
            n_links: if given and ``K``/``P`` are single blocks, repeat them for ``n_links`` links.
            method: label stored with the design (default ``"custom"``).

        Raises:
            ValueError: if the design fails verification (see :class:`LinearDesign`).
        """
        k = LinearDesign._as_array(K, "K")
        p = LinearDesign._as_array(P, "P")
        if k.ndim == 1:
            k = k[None, :]
        if p.ndim == 2:
            p = p[None, :, :]
        if n_links is not None:
            n = _check_n_links(n_links, "LinearDesign.from_blocks")
            if k.shape[0] == 1:
                k = np.repeat(k, n, axis=0)
            if p.shape[0] == 1:
                p = np.repeat(p, n, axis=0)
        return cls(K=k, P=p, alpha=alpha, method=method)

    @classmethod
    def _from_block_lyapunov(
        cls, n_links: int, k_row: np.ndarray, p0: np.ndarray, alpha: float, method: str
    ) -> LinearDesign:
        """Scale ``P0`` to ``P >= C^T C`` (smallest safety factor that verifies) and repeat."""
        last: ValueError | None = None
        for safety in _SAFETY_FACTORS:
            try:
                p = _scale_to_output(p0, safety)
                return cls.from_blocks(k_row, p, alpha, n_links=n_links, method=method)
            except ValueError as exc:
                last = exc
                if "C^T C" not in str(exc):
                    break  # not a scaling problem: more safety cannot help
        assert last is not None
        raise last

    @classmethod
    def lqr(
        cls,
        n_links: int,
        *,
        Q: Any = None,
        R: float = 1.0,
        alpha: float = 0.0,
        lyap_Q: Any = None,
    ) -> LinearDesign:
        """LQR gain of the shifted chain ``(A + alpha I, B)``, with its Lyapunov CAF.

        ``control.lqr`` on ``A + alpha I`` places every closed-loop pole of ``A + B K`` left of
        ``-alpha`` (prescribed degree of stability). ``P0`` solves
        ``(Acl + alpha I)^T P0 + P0 (Acl + alpha I) = -lyap_Q`` so that
        ``Acl^T P0 + P0 Acl + 2 alpha P0 = -lyap_Q < 0``, and ``P = (1 + s) (P0^-1)_11 P0`` with the
        smallest tried safety factor ``s`` in 1e-9 ... 1e-5 that verifies.

        Args:
            n_links: N >= 1.
            Q: state weight, 4x4 PSD or 4 diagonal entries (default identity).
            R: input weight, > 0.
            alpha: decay rate, 1/s, >= 0.
            lyap_Q: right-hand side of the Lyapunov equation, 4x4 positive definite
                (default identity; the Riccati solution corresponds to ``Q + K^T R K``).
        """
        import control

        n = _check_n_links(n_links, "LinearDesign.lqr")
        alpha = _check_alpha(alpha, "LinearDesign.lqr")
        q = _as_block_q(Q, "LinearDesign.lqr: Q")
        rhs = _as_block_q(lyap_Q, "LinearDesign.lqr: lyap_Q")
        r = float(R)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"LinearDesign.lqr: R must be finite and > 0, got {R!r}")
        gain, _, _ = control.lqr(A_CHAIN + alpha * np.eye(4), B_CHAIN[:, None], q, r)
        k_row = -np.asarray(gain, dtype=np.float64).reshape(4)
        p0 = _lyapunov_decay(_closed_loop(k_row), alpha, rhs)
        return cls._from_block_lyapunov(n, k_row, p0, alpha, "lqr")

    @classmethod
    def place(
        cls,
        n_links: int,
        poles: Sequence[complex],
        *,
        alpha: float = 0.0,
        lyap_Q: Any = None,
    ) -> LinearDesign:
        """Pole placement (``control.place``), with the Lyapunov CAF as in :meth:`lqr`.

        Args:
            n_links: N >= 1.
            poles: 4 closed-loop poles, 1/s, complex ones in conjugate pairs, each with real part
                ``< -alpha``. Repeated poles (which ``control.place`` refuses for a single input)
                are placed exactly from the characteristic polynomial of the companion form.
            alpha: decay rate, 1/s, >= 0.
            lyap_Q: right-hand side of the Lyapunov equation (default identity).
        """
        import control

        n = _check_n_links(n_links, "LinearDesign.place")
        alpha = _check_alpha(alpha, "LinearDesign.place")
        rhs = _as_block_q(lyap_Q, "LinearDesign.place: lyap_Q")
        pl = np.asarray(poles, dtype=np.complex128).reshape(-1)
        if pl.shape != (4,) or not np.all(np.isfinite(pl)):
            raise ValueError(f"LinearDesign.place: need 4 finite poles, got {poles!r}")
        if np.any(pl.real >= -alpha):
            raise ValueError(
                f"LinearDesign.place: every pole needs real part < -alpha = {-alpha:g}, got {pl}"
            )
        if not np.allclose(np.sort_complex(pl), np.sort_complex(pl.conj()), rtol=1e-12, atol=0):
            raise ValueError(
                f"LinearDesign.place: complex poles must come in conjugate pairs: {pl}"
            )
        try:
            gain = control.place(A_CHAIN, B_CHAIN[:, None], pl)
            k_row = -np.asarray(gain, dtype=np.float64).reshape(4)
        except ValueError:
            # companion form: char poly of A + B K is s^4 - K3 s^3 - K2 s^2 - K1 s - K0
            coeffs = np.real(np.poly(pl))  # [1, c3, c2, c1, c0]
            k_row = -coeffs[:0:-1].astype(np.float64)
        p0 = _lyapunov_decay(_closed_loop(k_row), alpha, rhs)
        return cls._from_block_lyapunov(n, k_row, p0, alpha, "place")

    @classmethod
    def sdp(
        cls,
        n_links: int,
        *,
        alpha: float = 0.5,
        solver: str = "CLARABEL",
        gain_bound: float | None = DEFAULT_SDP_GAIN_BOUND,
        margin: float = 1e-7,
    ) -> LinearDesign:
        """Minimise the overshoot factor ``P_11`` by an SDP in ``Qm = P^-1``, ``Y = K Qm``.

        Solved in normalised time ``tau = r t`` (``r = gain_bound``), where the problem reads,
        with ``a = alpha / r``::

            minimise t  subject to
              A Qm + Qm A^T + B Y + Y^T B^T + 2 a Qm <= -margin I     (decay LMI, strict)
              Qm_11 <= 1                                             (P >= C^T C)
              Qm >= margin I
              [[t, e1^T], [e1, Qm]] >= 0                             (t >= P_11)
              [[-Qm, A Qm + B Y], [(A Qm + B Y)^T, -Qm]] <= 0        (poles in |s| <= 1)

        and is mapped back by ``K_k = r^(4-k) K~_k``, ``P = D^-1 P~ D^-1``, ``D = diag(1, r, r^2,
        r^3)`` (``P_11`` is unchanged). Without the pole-disc constraint the problem is unbounded
        in the gains (``docs/theory.md#design-recipes``), hence ``gain_bound``: it bounds the
        closed-loop pole moduli by ``r`` and so every gain, ``|K_k| <= binom(4, k) r^(4-k)``.

        The pole disc is a design restriction, met up to the solver's tolerance, not a verified
        claim. The solver output is approximate: it is re-verified, and if the raw
        ``P = Qm^-1`` fails it is repaired soundly by :func:`lyapunov_repair` (the solver's ``K``
        kept, ``P`` recomputed by a Lyapunov solve as ``Qm^-1`` plus a small positive
        semidefinite correction), then rescaled to ``P >= C^T C``. Whatever comes out passes
        ``__post_init__`` or is not returned.

        Args:
            n_links: N >= 1.
            alpha: decay rate, 1/s, > 0 (at ``alpha = 0`` the optimum degenerates, ``Qm -> e1
                e1^T``, ``P`` unbounded in the derivative directions; use LQR or place there).
            solver: cvxpy solver name; on failure SCS is tried.
            gain_bound: closed-loop pole radius ``r``, rad/s, ``> alpha`` (default 10). ``None``
                is refused: the unbounded problem has no minimiser.
            margin: strictness of the LMIs in normalised units.

        Raises:
            ValueError: bad arguments, or a design that cannot be verified even after repair.
            RuntimeError: if no solver returns a solution.
        """
        import cvxpy as cp

        n = _check_n_links(n_links, "LinearDesign.sdp")
        alpha = _check_alpha(alpha, "LinearDesign.sdp")
        if alpha <= 0.0:
            raise ValueError(
                "LinearDesign.sdp: alpha must be > 0 (at alpha = 0 the minimiser degenerates); "
                "use LinearDesign.lqr or LinearDesign.place for alpha = 0"
            )
        if gain_bound is None:
            raise ValueError(
                "LinearDesign.sdp: gain_bound=None is refused: without a bound the SDP has no "
                "minimiser (P_11 -> 1 only as the gains grow without limit); give a closed-loop "
                f"pole radius in rad/s, e.g. {DEFAULT_SDP_GAIN_BOUND}"
            )
        if not (math.isfinite(margin) and 0.0 < margin <= 1e-3):
            raise ValueError(f"LinearDesign.sdp: margin must be in (0, 1e-3], got {margin!r}")
        r = float(gain_bound)
        if not (math.isfinite(r) and r > alpha):
            raise ValueError(
                f"LinearDesign.sdp: gain_bound must be finite and > alpha = {alpha:g}, got "
                f"{gain_bound!r}"
            )
        a = alpha / r
        a_mat = np.asarray(A_CHAIN)
        b_col = B_CHAIN[:, None]
        e1 = np.eye(4)[:, :1]

        qm = cp.Variable((4, 4), symmetric=True)
        y = cp.Variable((1, 4))
        t = cp.Variable((1, 1))
        aq = a_mat @ qm + b_col @ y
        constraints = [
            aq + aq.T + 2.0 * a * qm << -margin * np.eye(4),
            qm[0, 0] <= 1.0,
            qm >> margin * np.eye(4),
            cp.bmat([[t, e1.T], [e1, qm]]) >> 0,
            cp.bmat([[-qm, aq], [aq.T, -qm]]) << 0,
        ]
        problem = cp.Problem(cp.Minimize(t[0, 0]), constraints)
        solved = None
        errors: list[str] = []
        for name in dict.fromkeys([solver, "SCS"]):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    problem.solve(solver=name, **_SOLVER_OPTIONS.get(name, {}))
            except (cp.error.SolverError, ValueError) as exc:
                errors.append(f"{name}: {exc}")
                continue
            if problem.status in ("optimal", "optimal_inaccurate") and qm.value is not None:
                solved = (np.array(qm.value, dtype=np.float64), np.array(y.value, dtype=np.float64))
                break
            errors.append(f"{name}: status {problem.status}")
        if solved is None:
            raise RuntimeError(f"LinearDesign.sdp: no solver solved the SDP ({'; '.join(errors)})")
        qm_v, y_v = solved
        qm_v = 0.5 * (qm_v + qm_v.T)
        k_norm = np.linalg.solve(qm_v, y_v.reshape(4))  # Qm symmetric: K = Y Qm^-1
        p_norm = np.linalg.inv(qm_v)
        p_norm = 0.5 * (p_norm + p_norm.T)

        powers = np.arange(4, dtype=np.float64)
        k_row = k_norm * r ** (4.0 - powers)
        d_inv = r**-powers

        def to_physical(p_tilde: np.ndarray) -> np.ndarray:
            return p_tilde * np.outer(d_inv, d_inv)

        try:
            return cls._from_block_lyapunov(n, k_row, to_physical(p_norm), alpha, "sdp")
        except ValueError as raw_error:
            acl_n = _closed_loop(k_norm)
            if not np.max(np.linalg.eigvals(acl_n).real) < -a:
                raise ValueError(
                    f"LinearDesign.sdp: the solver's gain fails verification and cannot be "
                    f"repaired (A + B K is not faster than alpha): {raw_error}"
                ) from None
            p0 = lyapunov_repair(acl_n, p_norm, a)
            return cls._from_block_lyapunov(n, k_row, to_physical(p0), alpha, "sdp")

    @classmethod
    def robust(
        cls,
        n_links: int,
        *,
        alpha: float = 0.5,
        gain_bound: float = DEFAULT_SDP_GAIN_BOUND,
        spread: float = 0.05,
    ) -> LinearDesign:
        """The design that absorbs model error best within the pole disc ``|s| <= gain_bound``:
        real poles ``-r (1, 1 - spread, 1 - 2 spread, 1 - 3 spread)``, ``r = gain_bound``.

        The model error enters each chain's rows 2-4 and mostly row 4, scaled by the joints'
        stiffness over their inertia (docs/theory.md#model-error); the joint deviation it causes
        is at most ``int_0^t |Phi_14| |Delta_4|`` plus the smaller rows' terms, and for real
        poles ``int_0^inf |Phi_14| = 1 / prod |p_i|``, the smallest at the largest modulus the
        bound allows (complex poles of the same modulus oscillate and integrate to more). The
        CAF is the Lyapunov one of :meth:`place`, solved in the time-scaled coordinates
        ``diag(1, r, r^2, r^3)^-1 xi`` (where the chain's matrix has entries of order 1) and
        mapped back, which keeps the verification margins for fast poles.

        Args:
            n_links: N >= 1.
            alpha: decay rate, 1/s, ``0 <= alpha < (1 - 3 spread) gain_bound``.
            gain_bound: the pole radius ``r``, rad/s, > 0.
            spread: the poles' relative spacing (distinct poles), in ``(0, 0.3)``.

        Raises:
            ValueError: bad arguments or a design that cannot be verified.
        """
        n = _check_n_links(n_links, "LinearDesign.robust")
        alpha = _check_alpha(alpha, "LinearDesign.robust")
        r = float(gain_bound)
        sp = float(spread)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"LinearDesign.robust: gain_bound must be > 0, got {gain_bound!r}")
        if not 0.0 < sp < 0.3:
            raise ValueError(f"LinearDesign.robust: spread must be in (0, 0.3), got {spread!r}")
        poles = -(1.0 - sp * np.arange(4.0))  # normalised: radius 1
        if not alpha < (1.0 - 3.0 * sp) * r:
            raise ValueError(
                f"LinearDesign.robust: alpha must be < {(1.0 - 3.0 * sp) * r:g} (the slowest "
                f"pole), got {alpha:g}"
            )
        coeffs = np.real(np.poly(poles))  # [1, c3, c2, c1, c0]
        k_norm = -coeffs[:0:-1].astype(np.float64)
        p_norm = _lyapunov_decay(_closed_loop(k_norm), alpha / r, np.eye(4))
        powers = np.arange(4, dtype=np.float64)
        k_row = k_norm * r ** (4.0 - powers)
        d_inv = r**-powers
        p0 = p_norm * np.outer(d_inv, d_inv)
        return cls._from_block_lyapunov(n, k_row, p0, alpha, "robust")

    # -- derived quantities --------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """Number of links N."""
        return int(self.K.shape[0])

    @property
    def closed_loop_matrices(self) -> np.ndarray:
        """``A + B K_i``, shape (N, 4, 4), 1/s (read-only copy)."""
        acl = np.broadcast_to(A_CHAIN, (self.n_links, 4, 4)).copy()
        acl[:, 3, :] += self.K
        acl.setflags(write=False)
        return acl

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of ``A + B K_i``, shape (N, 4), complex, 1/s."""
        return np.linalg.eigvals(self.closed_loop_matrices)

    @property
    def overshoot_factor(self) -> np.ndarray:
        """``(P_i)_11``, shape (N,), dimensionless.

        A pure joint offset ``e = (Delta q, 0, 0, 0)`` (e.g. between two rest states) has
        ``psi_i = sqrt(P_11) |Delta q|``: the certified ball reaches ``|Delta q| <= delta /
        sqrt(P_11)`` along the rest slice, so smaller is better (``>= 1`` always, from
        ``P >= C^T C``).
        """
        out = self.P[:, 0, 0].copy()
        out.setflags(write=False)
        return out

    @property
    def joint_deviation_gain(self) -> np.ndarray:
        """Certified ``g_i``, shape (N,), with ``sqrt((P_i^-1)_11) <= g_i <= 1``.

        The proven bound is ``|Delta q_i| <= g_i psi_i`` (rad), since
        ``max {|e_1| : e^T P_i e <= r^2} = r sqrt((P_i^-1)_11)``; ``g_i`` is the computed
        ``sqrt((P_i^-1)_11)`` inflated by at most a relative 1e-5 (typically 1e-10) until
        ``P_i >= e1 e1^T / g_i^2`` passes the eigenvalue test, so the bound holds for the exact
        ``P_i``.
        """
        return self._gain  # type: ignore[attr-defined]

    @property
    def K_full(self) -> np.ndarray:
        """Gain in the flat layout, shape (N, 4N): ``w = K_full @ xi + v``."""
        n = self.n_links
        out = np.zeros((n, 4 * n))
        idx = np.arange(n)
        for k in range(4):
            out[idx, k * n + idx] = self.K[:, k]
        out.setflags(write=False)
        return out

    @property
    def P_full(self) -> np.ndarray:
        """``P`` in the flat layout, shape (4N, 4N): ``psi^2 = e^T P_full e``."""
        n = self.n_links
        out = np.zeros((4 * n, 4 * n))
        idx = np.arange(n)
        for k in range(4):
            for j in range(4):
                out[k * n + idx, j * n + idx] = self.P[:, k, j]
        out.setflags(write=False)
        return out

    # -- evaluation ----------------------------------------------------------------------------
    def _blocks(self, xi: np.ndarray, name: str) -> np.ndarray:
        arr = np.asarray(xi, dtype=np.float64)
        if arr.ndim < 1 or arr.shape[-1] != 4 * self.n_links:
            raise ValueError(
                f"LinearDesign.{name}: last axis must have 4N = {4 * self.n_links} entries, "
                f"got shape {arr.shape}"
            )
        return arr.reshape(*arr.shape[:-1], 4, self.n_links)

    def psi_links(self, xi_a: np.ndarray, xi_b: np.ndarray) -> np.ndarray:
        """Per-link CAF ``psi_i = sqrt(e_i^T P_i e_i)``, shape (..., N), rad.

        Args:
            xi_a: shape (..., 4N), flat layout; broadcast against ``xi_b``.
            xi_b: shape (..., 4N).
        """
        e = self._blocks(xi_a, "psi_links") - self._blocks(xi_b, "psi_links")
        sq = np.einsum("...ki,ikl,...li->...i", e, self.P, e)
        return np.sqrt(np.maximum(sq, 0.0))

    def psi(self, xi_a: np.ndarray, xi_b: np.ndarray) -> np.ndarray:
        """The CAF ``psi = sqrt(sum_i e_i^T P_i e_i)``, shape (...), rad (broadcast leading axes).

        Non-increasing along any two closed-loop trajectories under the same ``v(t)``, and
        ``psi(t) <= exp(-alpha t) psi(0)``.
        """
        e = self._blocks(xi_a, "psi") - self._blocks(xi_b, "psi")
        sq = np.einsum("...ki,ikl,...li->...", e, self.P, e)
        return np.sqrt(np.maximum(sq, 0.0))

    def feedback(self, xi: np.ndarray, v: np.ndarray | float = 0.0) -> np.ndarray:
        """``w_i = K_i xi_i + v_i``, shape (..., N), rad/s^4."""
        blocks = self._blocks(xi, "feedback")
        return np.einsum("ik,...ki->...i", self.K, blocks) + np.asarray(v, dtype=np.float64)

    def discretize(self, dt: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation of ``xi_i' = (A + B K_i) xi_i + B v_i`` over ``dt``.

        ``xi_i(t + dt) = Phi_i xi_i(t) + Gamma_i v_i`` for ``v_i`` constant on ``[t, t + dt]``,
        from ``expm(dt [[Acl, B], [0, 0]]) = [[Phi, Gamma], [0, 1]]``.

        Args:
            dt: time step(s), s, finite and >= 0: a scalar or an array of any shape ``S``.

        Returns:
            ``(Phi, Gamma)`` of shapes ``(*S, N, 4, 4)`` and ``(*S, N, 4)``.
        """
        dts = np.asarray(dt, dtype=np.float64)
        if not np.all(np.isfinite(dts)) or np.any(dts < 0):
            raise ValueError(f"LinearDesign.discretize: dt must be finite and >= 0, got {dt!r}")
        uniq, inverse = np.unique(self.K, axis=0, return_inverse=True)
        aug = np.zeros((uniq.shape[0], 5, 5))
        aug[:, :4, :4] = A_CHAIN
        aug[:, 3, :4] += uniq
        aug[:, 3, 4] = 1.0
        mats = scipy.linalg.expm(dts[..., None, None, None] * aug)  # (*S, U, 5, 5)
        mats = mats[..., inverse.reshape(-1), :, :]
        phi = np.ascontiguousarray(mats[..., :4, :4])
        gamma = np.ascontiguousarray(mats[..., :4, 4])
        return phi, gamma

    def discretize_full(self, dt: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`discretize` in the flat layout: ``Phi`` (*S, 4N, 4N), ``Gamma`` (*S, 4N, N)."""
        phi, gamma = self.discretize(dt)
        n = self.n_links
        lead = phi.shape[:-3]
        phi_f = np.zeros((*lead, 4 * n, 4 * n))
        gamma_f = np.zeros((*lead, 4 * n, n))
        idx = np.arange(n)
        for k in range(4):
            gamma_f[..., k * n + idx, idx] = gamma[..., :, k]
            for j in range(4):
                phi_f[..., k * n + idx, j * n + idx] = phi[..., :, k, j]
        return phi_f, gamma_f

    # -- identity and serialisation ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain lists and floats (JSON-friendly); :meth:`from_dict` round-trips it exactly."""
        return {
            "K": self.K.tolist(),
            "P": self.P.tolist(),
            "alpha": float(self.alpha),
            "method": self.method,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LinearDesign:
        """Inverse of :meth:`to_dict`; the design is re-verified. Unknown keys are an error."""
        known = {"K", "P", "alpha", "method"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"LinearDesign: unknown field(s) {unknown}; known: {sorted(known)}")
        missing = sorted({"K", "P", "alpha"} - set(data))
        if missing:
            raise ValueError(f"LinearDesign: missing field(s) {missing}")
        return cls(
            K=data["K"], P=data["P"], alpha=data["alpha"], method=data.get("method", "custom")
        )

    def fingerprint(self) -> str:
        """Short stable hex digest (16 hex digits, SHA-256) of ``K``, ``P`` and ``alpha``."""
        h = hashlib.sha256(b"ej_gym.LinearDesign.v1")
        h.update(np.int64(self.n_links).astype("<i8").tobytes())
        for arr in (self.K, self.P, np.array([self.alpha])):
            h.update((np.ascontiguousarray(arr, dtype="<f8") + 0.0).tobytes())  # -0.0 -> 0.0
        return h.hexdigest()[:16]

    def __eq__(self, other: object) -> bool:
        """Equal when ``K``, ``P`` and ``alpha`` are equal (``method`` is only a label)."""
        if not isinstance(other, LinearDesign):
            return NotImplemented
        return (
            self.alpha == other.alpha
            and self.K.shape == other.K.shape
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.P, other.P)
        )

    def __hash__(self) -> int:
        return hash(self.fingerprint())
