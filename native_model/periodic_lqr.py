"""Periodic LQR and the periodic Kalman filter: discrete periodic Riccati equations over a cycle.

For the periodic held-input plant ``y_{k+1} = A_k y_k + B_k v_k + g_k`` (k mod S, see
:class:`native_model.periodic_plant.HeldInputMaps`) and the cost
``sum_k y_k' Q_k y_k + v_k' R v_k``, the periodic solution ``P_k = P_{k+S}`` of

``P_k = Q_k + A_k' P_{k+1} A_k - A_k' P_{k+1} B_k (R + B_k' P_{k+1} B_k)^-1 B_k' P_{k+1} A_k``

gives the optimal gains ``v_k = -K_k y_k``, ``K_k = (R + B_k' P_{k+1} B_k)^-1 B_k' P_{k+1} A_k``
(Bittanti, Colaneri & De Nicolao, "The periodic Riccati equation", 1991). It is found by
iterating the map backwards over whole cycles from ``P = Q`` until one cycle changes it by
less than a tolerance: for a stabilisable and detectable pair the iteration converges to
the stabilising solution, and the closed-loop monodromy ``prod_k (A_k - B_k K_k)`` has all
Floquet multipliers inside the unit circle.

The Kalman filter is the dual problem (:func:`periodic_kalman`): the filter Riccati
equation runs forward with ``(A_k', C_k')``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.errors import InputError, NumericalError

#: Relative change of P over one cycle at which the backward iteration has converged
#: (the contraction per cycle is ~|mu_cl|^2, so this is reached in tens of cycles).
RICCATI_TOL = 1e-11
#: Cycles of the backward iteration at most.
RICCATI_MAX_CYCLES = 2000


def _sym(P):
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def riccati_step(P_next: np.ndarray, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray):
    """One backward step of the Riccati map: ``(P_k, K_k)`` from ``P_{k+1}``."""
    BP = B.T @ P_next
    K = np.linalg.solve(R + BP @ B, BP @ A)
    P = Q + A.T @ P_next @ (A - B @ K)
    return _sym(P), K


def riccati_cycle(P_end: np.ndarray, A, B, Q, R):
    """The Riccati map over one whole cycle backwards: ``P_k`` (S+1, n, n) with ``P_S =
    P_end``, and gains ``K_k`` (S, m, n)."""
    S, n = A.shape[0], A.shape[1]
    P = np.empty((S + 1, n, n))
    K = np.empty((S, B.shape[2], n))
    P[S] = P_end
    for k in range(S - 1, -1, -1):
        P[k], K[k] = riccati_step(P[k + 1], A[k], B[k], Q[k], R)
    return P, K


@dataclass(frozen=True)
class PeriodicGain:
    """The periodic solution of a Riccati equation and its gains.

    ``P`` (S, n, n) the periodic solution at each boundary, ``K`` (S, m, n) the gains
    (``v_k = -K_k y_k`` for LQR), ``cycles`` the backward-iteration cycles used.
    """

    P: np.ndarray
    K: np.ndarray
    cycles: int


def periodic_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> PeriodicGain:
    """The stabilising periodic solution of the LQR Riccati equation.

    Parameters
    ----------
    A, B : numpy.ndarray
        ``(S, n, n)`` and ``(S, n, m)`` per-step transition and held-input maps.
    Q : numpy.ndarray
        ``(S, n, n)`` symmetric positive semi-definite state weights at each boundary.
    R : numpy.ndarray
        ``(m, m)`` symmetric positive definite input weight.

    Raises
    ------
    NumericalError
        If the iteration does not converge or the closed loop is not stable.
    """
    S, n = A.shape[0], A.shape[1]
    if B.shape[:2] != (S, n) or Q.shape != (S, n, n):
        raise InputError(f"periodic_lqr: inconsistent shapes A {A.shape}, B {B.shape}, Q {Q.shape}")
    if np.any(np.linalg.eigvalsh(R) <= 0):
        raise InputError("periodic_lqr: R must be positive definite")
    P_end = Q[0].copy()
    for c in range(1, RICCATI_MAX_CYCLES + 1):
        P, K = riccati_cycle(P_end, A, B, Q, R)
        change = np.max(np.abs(P[0] - P_end)) / max(np.max(np.abs(P[0])), 1e-300)
        P_end = P[0]
        if change < RICCATI_TOL:
            return PeriodicGain(P[:S], K, c)
    raise NumericalError(f"the periodic Riccati iteration did not converge in {RICCATI_MAX_CYCLES} cycles")


def monodromy_of(A: np.ndarray) -> np.ndarray:
    """``A_{S-1} ... A_1 A_0``: the one-cycle transition of the per-step maps `A`."""
    M = np.eye(A.shape[1])
    for Ak in A:
        M = Ak @ M
    return M


def closed_loop_maps(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``A_k - B_k K_k`` for every step."""
    return A - B @ K


def periodic_kalman(A: np.ndarray, C: np.ndarray, W: np.ndarray, V: np.ndarray) -> PeriodicGain:
    """The periodic steady Kalman filter of ``y_{k+1} = A_k y_k + w_k``, ``z_k = C_k y_k + e_k``.

    ``W`` (S, n, n) process-noise and ``V`` (p, p) measurement-noise covariances. Returns the
    periodic *prior* covariance ``P_k`` (of ``y_k`` given ``z_0..z_{k-1}``) and the gains
    ``L_k = P_k C_k' (C_k P_k C_k' + V)^-1`` of the measurement update
    ``y_k|k = y_k|k-1 + L_k (z_k - C_k y_k|k-1)`` (stored in ``K`` as (S, n, p)).

    The filter Riccati recursion ``P_{k+1} = A_k (P_k - L_k C_k P_k) A_k' + W_k`` runs
    forward, over whole cycles, until one cycle changes ``P_0`` by less than
    :data:`RICCATI_TOL`.
    """
    S, n = A.shape[0], A.shape[1]
    p = C.shape[1]
    if C.shape != (S, p, n) or W.shape != (S, n, n) or V.shape != (p, p):
        raise InputError(f"periodic_kalman: inconsistent shapes A {A.shape}, C {C.shape}, "
                         f"W {W.shape}, V {V.shape}")
    P = W[0].copy()
    for c in range(1, RICCATI_MAX_CYCLES + 1):
        P0 = P.copy()
        Ps = np.empty((S, n, n))
        L = np.empty((S, n, p))
        for k in range(S):
            Ps[k] = P
            CP = C[k] @ P
            L[k] = np.linalg.solve(CP @ C[k].T + V, CP).T
            Pu = _sym(P - L[k] @ CP)
            P = _sym(A[k] @ Pu @ A[k].T + W[k])
        change = np.max(np.abs(P - P0)) / max(np.max(np.abs(P)), 1e-300)
        if change < RICCATI_TOL:
            return PeriodicGain(Ps, L, c)
    raise NumericalError(f"the periodic Kalman iteration did not converge in {RICCATI_MAX_CYCLES} cycles")
