"""Frozen modes and running complex modes (section 3.1) of the assembled linkage.

Frozen modes: crank locked, linkage at rest (theta' = theta'' = 0): ``K phi = omega^2 M phi``.

Running complex modes: the first-order form (eq. 20) ``A x' + B x = Q + D v_a``,
``v_s = S x`` with ``x = {q', q}``, ``A = [[0, M], [M, C]]``, ``B = [[-M, 0], [0, K]]``,
``Q = {0, P}``, ``D = -{0, D_a}``, ``S = [0, D_s]``. Right eigenvectors ``chi`` of
``(lambda A + B) chi = 0`` and left eigenvectors ``chi'`` of ``chi'^T (lambda A + B) = 0``.

Normalisation (the controller gains depend on it, see ERRATA): each right eigenvector is
scaled so that its displacement part has unit Euclidean norm and its largest displacement
component is real and positive; each left eigenvector so that ``a_r = chi'_r^T A chi_r = 1``
(then ``b_r = -lambda_r``). Conjugate partners are exact conjugates. Modes are sorted by
natural frequency ``|lambda|`` with the positive-imaginary member of each pair first:
``[lambda_1, conj(lambda_1), lambda_2, conj(lambda_2), ...]``.

Modal matrices (eq. 24-25): ``Lambda = diag(lambda)``, ``Pi = [chi'_r / a_r]^T D``,
``w = [chi'_r / a_r]^T Q``, ``H = S X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from native_model.assembly import LinkageModel, System, assemble
from native_model.errors import NumericalError


@dataclass(frozen=True)
class FrozenModes:
    """Frozen natural frequencies (Hz, ascending) and mass-normalised shapes (columns)."""

    crank_angle: float
    frequencies_hz: np.ndarray
    shapes: np.ndarray


def frozen_modes(model: LinkageModel, crank_angles, count: int | None = None) -> list[FrozenModes]:
    """Frozen modes at each crank angle (rad): crank locked, linkage at rest."""
    sys_ = assemble(model, crank_angles, 0.0, damping="none")
    out = []
    for i, a in enumerate(sys_.crank_angle):
        w2, Phi = scipy.linalg.eigh(sys_.K_structural[i], sys_.M[i])
        if w2[0] <= 0:
            raise NumericalError(f"frozen stiffness not positive definite at {np.degrees(a):g} deg")
        k = slice(None) if count is None else slice(0, count)
        out.append(FrozenModes(float(a), np.sqrt(w2[k]) / (2 * np.pi), Phi[:, k]))
    return out


@dataclass(frozen=True)
class ComplexModes:
    """Complex modes of the first-order system at n crank angles (leading axis n).

    ``lam`` (n, 2N) eigenvalues; ``X`` (n, 2N, 2N) right eigenvectors (columns);
    ``Xl`` (n, 2N, 2N) left eigenvectors (columns, ``chi'``); ``a``, ``b`` (n, 2N) of
    eq. (21); ``Pi`` (n, 2N, n_a); ``w`` (n, 2N); ``H`` (n, n_s, 2N); ``A``, ``B`` the
    first-order matrices.
    """

    crank_angle: np.ndarray
    lam: np.ndarray
    X: np.ndarray
    Xl: np.ndarray
    a: np.ndarray
    b: np.ndarray
    Pi: np.ndarray
    w: np.ndarray
    H: np.ndarray
    A: np.ndarray
    B: np.ndarray

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Natural frequencies ``|lambda| / 2 pi`` (Hz)."""
        return np.abs(self.lam) / (2 * np.pi)

    @property
    def damping_ratios(self) -> np.ndarray:
        """Damping ratios ``-Re(lambda) / |lambda|``."""
        return -self.lam.real / np.abs(self.lam)


def first_order(sys_: System):
    """``A, B, Q, D, S`` of eq. (20), batched over the crank angles of `sys_`."""
    n, N = sys_.M.shape[:2]
    Z = np.zeros_like(sys_.M)
    A = np.block([[Z, sys_.M], [sys_.M, sys_.C]])
    B = np.block([[-sys_.M, Z], [Z, sys_.K]])
    Q = np.concatenate([np.zeros((n, N)), sys_.P], axis=1)
    D = -np.concatenate([np.zeros_like(sys_.D_a), sys_.D_a], axis=1)
    S = np.concatenate([np.zeros_like(sys_.D_s), sys_.D_s], axis=2)
    return A, B, Q, D, S


def _sort_and_normalise(lam: np.ndarray, X: np.ndarray, N: int):
    """Order pairs by |lambda| (positive imaginary first); normalise as the module says."""
    order = np.lexsort((-lam.imag, np.round(np.abs(lam), 9)))
    lam, X = lam[order], X[:, order]
    pos = lam[0::2]
    if np.any(pos.imag <= 0) or not np.allclose(lam[1::2], np.conj(pos), rtol=1e-8, atol=1e-8):
        raise NumericalError("eigenvalues are not all complex-conjugate pairs (overdamped mode?)")
    Xp = X[:, 0::2]
    disp = Xp[N:, :]
    k = np.argmax(np.abs(disp), axis=0)
    ph = disp[k, np.arange(disp.shape[1])]
    Xp = Xp / (ph / np.abs(ph)) / np.linalg.norm(disp, axis=0)
    X = np.empty_like(X)
    X[:, 0::2], X[:, 1::2] = Xp, np.conj(Xp)
    lam = np.empty_like(lam)
    lam[0::2], lam[1::2] = pos, np.conj(pos)
    return lam, X


def mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Modal assurance criterion between the columns of `a` and `b` (complex allowed)."""
    num = np.abs(a.conj().T @ b) ** 2
    return num / np.outer(np.sum(np.abs(a) ** 2, 0), np.sum(np.abs(b) ** 2, 0))


def complex_modes(sys_: System, track: bool = True) -> ComplexModes:
    """Right/left complex modes and modal matrices of `sys_` at each of its crank angles.

    Right eigenvectors come from the eigenproblem of ``-A^-1 B`` and left ones, computed
    independently, from that of its transpose (``chi' = A^-T y``); they are paired by
    eigenvalue (optimal assignment), so bi-orthogonality (21) is a property of the result,
    not an identity of its construction. With ``track`` the pairs at each angle are
    re-ordered to match the previous angle's shapes (MAC of the displacement parts, optimal
    assignment), so mode r means the same mode all cycle long.
    """
    A, B, Q, D, S = first_order(sys_)
    n, N2 = A.shape[:2]
    N = N2 // 2
    Ssys = -np.linalg.solve(A, B)
    lam_all, X_all = np.linalg.eig(Ssys)
    lamL_all, Y_all = np.linalg.eig(np.swapaxes(Ssys, 1, 2))
    lams, Xs = np.empty((n, N2), complex), np.empty((n, N2, N2), complex)
    Ys = np.empty((n, N2, N2), complex)
    prev = None
    for i in range(n):
        lam, X = _sort_and_normalise(lam_all[i], X_all[i], N)
        if track and prev is not None:
            m = mac(prev, X[N:, 0::2])
            _, perm = linear_sum_assignment(-m)
            idx = np.empty(N2, int)
            idx[0::2], idx[1::2] = 2 * perm, 2 * perm + 1
            lam, X = lam[idx], X[:, idx]
        prev = X[N:, 0::2]
        # left eigenvectors of the positive members, matched by eigenvalue
        _, col = linear_sum_assignment(np.abs(lam[0::2, None] - lamL_all[i][None, :]))
        Yp = Y_all[i][:, col]
        Yp = Yp / np.einsum("jr,jr->r", Yp, X[:, 0::2])      # y_r^T chi_r = 1 => a_r = 1
        Ys[i, :, 0::2], Ys[i, :, 1::2] = Yp, np.conj(Yp)
        lams[i], Xs[i] = lam, X
    Xl = np.linalg.solve(np.swapaxes(A, 1, 2), Ys)           # chi' = A^-T y (columns)
    XlT = np.swapaxes(Xl, 1, 2)
    a = np.einsum("nrj,njr->nr", XlT @ A, Xs)
    b = np.einsum("nrj,njr->nr", XlT @ B, Xs)
    W = np.swapaxes(Xl / a[:, None, :], 1, 2)  # rows chi'_r^T / a_r
    Pi = W @ D
    w = np.einsum("nrj,nj->nr", W, Q)
    H = S @ Xs
    return ComplexModes(sys_.crank_angle, lams, Xs, Xl, a, b, Pi, w, H, A, B)
