"""Frozen modes and running complex modes (section 3.1) of the assembled linkage.

Frozen modes: crank locked, linkage at rest (theta' = theta'' = 0): ``K phi = omega^2 M phi``.

Running complex modes: the first-order form (eq. 20) ``A x' + B x = Q + D v_a``,
``v_s = S x`` with ``x = {q', q}``, ``A = [[0, M], [M, C]]``, ``B = [[-M, 0], [0, K]]``,
``Q = {0, P}``, ``D = -{0, D_a}``, ``S = [0, D_s]``. Right eigenvectors ``chi`` of
``(lambda A + B) chi = 0`` and left eigenvectors ``chi'`` of ``chi'^T (lambda A + B) = 0``.

Overdamped modes (real eigenvalues, e.g. high modes under stiffness-proportional damping)
are stored after all pairs, by |lambda|.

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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from native_model.assembly import LinkageModel, System, assemble
from native_model.errors import NumericalError

# A frozen omega^2 below this fraction of the largest is a singular stiffness (a rigid-body or
# mechanism mode) whatever its sign: eigh's round-off of a zero eigenvalue is ~eps * omega_max^2
# (measured 3e-16 on the unsupported paper linkage, either sign), and the smallest physical
# omega^2 falls with the mesh as omega_max^2 grows: 3.9e-6 of the largest on the paper mesh,
# 7e-11 on mesh 32, 1.3e-12 on mesh 32 without rotary inertia (the cross-check's finest,
# measured). 1e3 eps = 2.2e-13 lies between that and the round-off.
SINGULAR_RTOL = 1e3 * np.finfo(float).eps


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
        if w2[0] <= SINGULAR_RTOL * w2[-1]:
            raise NumericalError(f"frozen stiffness singular or not positive definite at {np.degrees(a):g} deg")
        k = slice(None) if count is None else slice(0, count)
        out.append(FrozenModes(float(a), np.sqrt(w2[k]) / (2 * np.pi), Phi[:, k]))
    return out


@dataclass(frozen=True)
class ComplexModes:
    """Complex modes of the first-order system at n crank angles (leading axis n).

    ``lam`` (n, 2N) eigenvalues; ``X`` (n, 2N, 2N) right eigenvectors (columns);
    ``Xl`` (n, 2N, 2N) left eigenvectors (columns, ``chi'``); ``a``, ``b`` (n, 2N) of
    eq. (21); ``Pi`` (n, 2N, n_a); ``w`` (n, 2N); ``H`` (n, n_s, 2N); ``A``, ``B`` the
    first-order matrices; ``n_pairs`` (n,) the number of underdamped pairs, stored first
    (entries ``0 .. 2 n_pairs - 1``); the real (overdamped) eigenvalues follow.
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
    n_pairs: np.ndarray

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


#: An eigenvalue whose imaginary part is below this fraction of its modulus is real (an
#: overdamped mode, e.g. high modes under stiffness-proportional damping).
REAL_TOL = 1e-9


def _normalise_columns(V: np.ndarray, N: int) -> np.ndarray:
    disp = V[N:, :]
    k = np.argmax(np.abs(disp), axis=0)
    ph = disp[k, np.arange(disp.shape[1])]
    return V / (ph / np.abs(ph)) / np.linalg.norm(disp, axis=0)


def state_space(sys_: System):
    """``x' = S x + f + G v_a`` of eq. (20) solved for ``x'``: ``(S, f, G)``, batched.

    With ``A = [[0, M], [M, C]]`` the inverse is ``[[-M^-1 C M^-1, M^-1], [M^-1, 0]]``, so
    ``S = -A^-1 B = [[-M^-1 C, -M^-1 K], [I, 0]]``, ``f = A^-1 Q = {M^-1 P, 0}`` and
    ``G = A^-1 D = {-M^-1 D_a, 0}``: one solve with M instead of three with A.
    """
    n, N = sys_.M.shape[:2]
    na = sys_.D_a.shape[2]
    rhs = np.concatenate([sys_.C, sys_.K, sys_.P[:, :, None], sys_.D_a], axis=2)
    X = np.linalg.solve(sys_.M, rhs)
    S = np.zeros((n, 2 * N, 2 * N))
    S[:, :N, :N], S[:, :N, N:] = -X[:, :, :N], -X[:, :, N:2 * N]
    S[:, N:, :N] = np.eye(N)
    f = np.concatenate([X[:, :, 2 * N], np.zeros((n, N))], axis=1)
    G = np.concatenate([-X[:, :, 2 * N + 1: 2 * N + 1 + na], np.zeros((n, N, na))], axis=1)
    return S, f, G


def _sort_and_normalise(lam: np.ndarray, X: np.ndarray, N: int):
    """Underdamped pairs by |lambda| (positive imaginary first), then real (overdamped)
    eigenvalues by |lambda|; vectors normalised as the module says. Returns
    ``(lam, X, n_pairs)``."""
    real = np.abs(lam.imag) <= REAL_TOL * np.abs(lam)
    pos = np.flatnonzero(~real & (lam.imag > 0))
    neg = np.flatnonzero(~real & (lam.imag < 0))
    if len(pos) != len(neg):
        raise NumericalError("complex eigenvalues do not come in conjugate pairs")
    pos = pos[np.argsort(np.abs(lam[pos]), kind="stable")]
    rl = np.flatnonzero(real)
    rl = rl[np.argsort(np.abs(lam[rl]), kind="stable")]
    npairs = len(pos)
    Xp = _normalise_columns(X[:, pos], N)
    out_lam = np.empty_like(lam)
    out_X = np.empty_like(X)
    out_lam[0:2 * npairs:2], out_lam[1:2 * npairs:2] = lam[pos], np.conj(lam[pos])
    out_X[:, 0:2 * npairs:2], out_X[:, 1:2 * npairs:2] = Xp, np.conj(Xp)
    out_lam[2 * npairs:] = lam[rl].real
    out_X[:, 2 * npairs:] = _normalise_columns(X[:, rl].real.astype(complex), N)
    return out_lam, out_X, npairs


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
    Ssys = state_space(sys_)[0]
    # the right and the left problem are independent: one thread each (LAPACK releases the
    # GIL; with single-threaded BLAS this uses both cores, measured 1.9x on the eig step)
    with ThreadPoolExecutor(max_workers=2) as pool:
        right = pool.submit(np.linalg.eig, Ssys)
        left = pool.submit(np.linalg.eig, np.ascontiguousarray(np.swapaxes(Ssys, 1, 2)))
        (lam_all, X_all), (lamL_all, Y_all) = right.result(), left.result()
    lams, Xs = np.empty((n, N2), complex), np.empty((n, N2, N2), complex)
    Ys = np.empty((n, N2, N2), complex)
    n_pairs = np.empty(n, int)
    prev = None
    for i in range(n):
        lam, X, npr = _sort_and_normalise(lam_all[i], X_all[i], N)
        if track and prev is not None:
            k = min(prev.shape[1], npr)
            m = mac(prev[:, :k], X[N:, 0:2 * npr:2])
            _, perm = linear_sum_assignment(-m)            # prev pair j -> current pair perm[j]
            order = list(perm) + [j for j in range(npr) if j not in set(perm)]
            idx = np.arange(N2)
            idx[0:2 * npr:2], idx[1:2 * npr:2] = 2 * np.array(order), 2 * np.array(order) + 1
            lam, X = lam[idx], X[:, idx]
        prev = X[N:, 0:2 * npr:2]
        # left eigenvectors of the positive pair members and the real modes, by eigenvalue
        own = np.r_[np.arange(0, 2 * npr, 2), np.arange(2 * npr, N2)]
        _, col = linear_sum_assignment(np.abs(lam[own, None] - lamL_all[i][None, :]))
        Yo = Y_all[i][:, col]
        Yo = Yo / np.einsum("jr,jr->r", Yo, X[:, own])      # y_r^T chi_r = 1 => a_r = 1
        Ys[i][:, own] = Yo
        Ys[i][:, 1:2 * npr:2] = np.conj(Yo[:, :npr])
        lams[i], Xs[i], n_pairs[i] = lam, X, npr
    Xl = np.linalg.solve(np.swapaxes(A, 1, 2), Ys)           # chi' = A^-T y (columns)
    XlT = np.swapaxes(Xl, 1, 2)
    a = np.einsum("nrj,njr->nr", XlT @ A, Xs)
    b = np.einsum("nrj,njr->nr", XlT @ B, Xs)
    W = np.swapaxes(Xl / a[:, None, :], 1, 2)  # rows chi'_r^T / a_r
    Pi = W @ D
    w = np.einsum("nrj,nj->nr", W, Q)
    H = S @ Xs
    return ComplexModes(sys_.crank_angle, lams, Xs, Xl, a, b, Pi, w, H, A, B, n_pairs)
