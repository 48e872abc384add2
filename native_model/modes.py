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

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
from scipy.optimize import linear_sum_assignment

from native_model.assembly import LinkageModel, System, assemble
from native_model.errors import NumericalError

# A frozen omega^2 at or below this fraction of the largest is round-off of a zero eigenvalue
# (a rigid-body or mechanism mode: singular stiffness), whatever its sign. eigh's rounding
# level is eps times the norm of its symmetric problem L^-1 K L^-T, i.e. eps * omega_max^2:
# the five zero eigenvalues of the unsupported linkage come out within 0.4 eps * omega_max^2,
# either sign, at meshes paper, 8, 16, 32 and 64 with and without rotary inertia (N = 30 ..
# 612, not growing with N; measured). The smallest physical omega^2 falls with the mesh as
# omega_max^2 grows (nodes at the patch ends): 5.4e-6 of the largest on the paper mesh; without
# rotary inertia 1.3e-12 (5800 eps) on mesh 32, 4.1e-13 (1850 eps) on mesh 64, 3.7e-14 (167 eps)
# on mesh 128, whose first three frequencies are mesh 32's to 8.5e-5 (mesh 64's to 6e-8: the
# rounding grows with the conditioning, measured). 10 eps lies 25x above the round-off of a
# zero eigenvalue and 17x below mesh 128 (the former 1e3 eps refused mesh 128).
SINGULAR_RTOL = 10 * np.finfo(float).eps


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
    eq. (21); ``Pi`` (n, 2N, n_a); ``w`` (n, 2N); ``H`` (n, n_s, 2N); ``n_pairs`` (n,) the
    number of underdamped pairs, stored first (entries ``0 .. 2 n_pairs - 1``); the real
    (overdamped) eigenvalues follow; ``system`` the assembled system, whose first-order
    matrices ``A``, ``B`` are formed when first asked for (the controller needs only
    :meth:`left_rows`).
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
    n_pairs: np.ndarray
    system: System

    @cached_property
    def _first_order_AB(self):
        return first_order(self.system)[:2]

    @property
    def A(self) -> np.ndarray:
        """``A = [[0, M], [M, C]]`` of eq. (20), (n, 2N, 2N)."""
        return self._first_order_AB[0]

    @property
    def B(self) -> np.ndarray:
        """``B = [[-M, 0], [0, K]]`` of eq. (20), (n, 2N, 2N)."""
        return self._first_order_AB[1]

    def left_rows(self, cols) -> np.ndarray:
        """Rows ``chi'_r^T A / a_r`` of the modes `cols` (n, len, 2N): ``z_r`` of a state ``x``
        is their product with ``x``. From the N x N blocks:
        ``chi'^T A = [chi'_q^T M, chi'_v^T M + chi'_q^T C]`` for ``chi' = {chi'_v, chi'_q}``."""
        Y = np.swapaxes(self.Xl[:, :, cols] / self.a[:, None, cols], 1, 2)
        N = Y.shape[2] // 2
        M, C = self.system.M, self.system.C
        return np.concatenate([real_times(Y[..., N:], M), real_times(Y[..., :N], M) + real_times(Y[..., N:], C)],
                              axis=2)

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
    A, B = np.zeros((n, 2 * N, 2 * N)), np.zeros((n, 2 * N, 2 * N))
    A[:, :N, N:] = A[:, N:, :N] = sys_.M
    A[:, N:, N:] = sys_.C
    B[:, :N, :N] = -sys_.M
    B[:, N:, N:] = sys_.K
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


def tracked_order(lam_prev: np.ndarray, phi_prev: np.ndarray, lam: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Which of the pairs ``(lam, phi)`` ((p,), (N, p): eigenvalues, displacement shapes as
    columns) continue the previous angle's pairs ``(lam_prev, phi_prev)`` ((r,), (N, r),
    r <= p): ``col`` with previous pair j -> current pair ``col[j]``.

    Optimal assignment by the MAC less the relative eigenvalue distance
    ``|lambda - lambda_prev| / |lambda_prev|``. The MAC of the displacement shapes alone can
    favour a far-apart mode: under stiffness damping at 6-degree spacing (S = 60) a 3.7 kHz
    pair of damping ratio 0.55 has MAC > 0.9 with modes 4/5 at 347 Hz, and a 5.5 kHz pair of
    ratio 0.81 MAC 0.97 with mode 2 (measured on the paper mesh)."""
    cost = np.abs(lam[None, :] - lam_prev[:, None]) / np.abs(lam_prev)[:, None] - mac(phi_prev, phi)
    return linear_sum_assignment(cost)[1]


@dataclass(frozen=True)
class _DensePairs:
    """Eigenvalues ``lam`` (n, 2N), right and left eigenvectors ``X``, ``Xl`` (n, 2N, 2N) and
    the number of pairs ``n_pairs`` (n,) as :class:`ComplexModes` orders them, without the
    modal matrices."""

    lam: np.ndarray
    X: np.ndarray
    Xl: np.ndarray
    n_pairs: np.ndarray


def _solve_real(G: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``G^-1 Z`` for real ``G`` and complex ``Z``, batched, in real arithmetic (one LU)."""
    k = Z.shape[-1]
    W = np.linalg.solve(G, np.concatenate([Z.real, Z.imag], axis=-1))
    return W[..., :k] + 1j * W[..., k:]


def _right_pairs(sys_: System) -> _DensePairs:
    """Eigenvalues and right eigenvectors of :func:`complex_modes` (untracked), without the
    left ones (``Xl`` None): one eigen-decomposition per angle."""
    n, N = sys_.M.shape[:2]
    lam_all, X_all = np.linalg.eig(state_space(sys_)[0])
    out = [_sort_and_normalise(lam_all[i], X_all[i], N) for i in range(n)]
    return _DensePairs(np.stack([o[0] for o in out]), np.stack([o[1] for o in out]), None,
                       np.array([o[2] for o in out]))


def _dense_pairs(sys_: System, A: np.ndarray, track: bool) -> _DensePairs:
    """The eigenpairs of :func:`complex_modes` (`A` of :func:`first_order`)."""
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
            k = min(len(prev[0]), npr)
            col = tracked_order(prev[0][:k], prev[1][:, :k], lam[0:2 * npr:2], X[N:, 0:2 * npr:2])
            order = list(col) + [j for j in range(npr) if j not in set(col)]
            idx = np.arange(N2)
            idx[0:2 * npr:2], idx[1:2 * npr:2] = 2 * np.array(order), 2 * np.array(order) + 1
            lam, X = lam[idx], X[:, idx]
        prev = lam[0:2 * npr:2], X[N:, 0:2 * npr:2]
        # left eigenvectors of the positive pair members and the real modes, by eigenvalue
        own = np.r_[np.arange(0, 2 * npr, 2), np.arange(2 * npr, N2)]
        _, col = linear_sum_assignment(np.abs(lam[own, None] - lamL_all[i][None, :]))
        Yo = Y_all[i][:, col]
        Yo = Yo / np.einsum("jr,jr->r", Yo, X[:, own])      # y_r^T chi_r = 1 => a_r = 1
        Ys[i][:, own] = Yo
        Ys[i][:, 1:2 * npr:2] = np.conj(Yo[:, :npr])
        lams[i], Xs[i], n_pairs[i] = lam, X, npr
    return _DensePairs(lams, Xs, _solve_real(np.swapaxes(A, 1, 2), Ys), n_pairs)   # chi' = A^-T y


def complex_modes(sys_: System, track: bool = True) -> ComplexModes:
    """Right/left complex modes and modal matrices of `sys_` at each of its crank angles.

    Right eigenvectors come from the eigenproblem of ``-A^-1 B`` and left ones, computed
    independently, from that of its transpose (``chi' = A^-T y``); they are paired by
    eigenvalue (optimal assignment), so bi-orthogonality (21) is a property of the result,
    not an identity of its construction. With ``track`` the pairs at each angle are
    re-ordered to continue the previous angle's (:func:`tracked_order`: MAC of the
    displacement shapes less the eigenvalue distance), so mode r means the same mode all
    cycle long.
    """
    fo = first_order(sys_)
    d = _dense_pairs(sys_, fo[0], track)
    return _with_modal_matrices(sys_, fo, d.lam, d.X, d.Xl, d.n_pairs)


def _with_modal_matrices(sys_: System, fo, lam, X, Xl, n_pairs) -> ComplexModes:
    """:class:`ComplexModes` of the eigenvectors `X`, `Xl` (columns) with ``a``, ``b`` of (21)
    and the modal matrices of (24)-(25); `fo` is :func:`first_order` of `sys_`."""
    A, B, Q, D, S = fo
    XlT = np.swapaxes(Xl, 1, 2)
    a = np.einsum("nrj,njr->nr", real_times(XlT, A), X)
    b = np.einsum("nrj,njr->nr", real_times(XlT, B), X)
    W = np.swapaxes(Xl / a[:, None, :], 1, 2)  # rows chi'_r^T / a_r
    return ComplexModes(sys_.crank_angle, lam, X, Xl, a, b, real_times(W, D), np.einsum("nrj,nj->nr", W, Q),
                        np.swapaxes(real_times(np.swapaxes(X, 1, 2), np.swapaxes(S, 1, 2)), 1, 2), n_pairs, sys_)


def real_times(Z: np.ndarray, G: np.ndarray) -> np.ndarray:
    """``Z @ G`` for complex `Z` and real `G` in real arithmetic (no complex copy of `G`; one
    product of the real and imaginary parts stacked)."""
    k = Z.shape[-2]
    W = np.concatenate([Z.real, Z.imag], axis=-2) @ G
    out = np.empty(W.shape[:-2] + (k, W.shape[-1]), complex)
    out.real, out.imag = W[..., :k, :], W[..., k:, :]
    return out


#: Angles between two dense anchors of :func:`continued_modes`: each anchor starts a chain of
#: continuation steps and checks the chain arriving there.
ANCHOR_EVERY = 30
#: Two-sided Rayleigh-quotient iterations per angle at most (cubically convergent: from the
#: extrapolated start one suffices at 79 % of the modes and angles of the paper's example, the
#: first step of a chain, with no history, takes three).
RQI_MAX_ITER = 4
#: Backward error of a continued pair (:func:`_backward_error_at`, right and left) at which the
#: iteration stops. On the paper mesh (S = 360) a converged pair's is 6e-17 .. 6e-16 (median by
#: mode); 3e-13 leaves the vectors 3e-13 off 40-digit arithmetic at the angle where they differ
#: most from the dense ones (which are 1.9e-10 off there), at 1.29 LU factorisations per mode
#: and angle; 3e-12 left them 6e-10 off, at 1.25.
RQI_TOL = 3e-13
#: ... or when an iteration no longer reduces it by this factor (the floor reached).
RQI_STALL = 0.1
#: Backward error above which a continued pair is not accepted (the step is lost).
RQI_ACCEPT = 1e-10
#: MAC between a continued shape and the previous angle's below which the step is lost (a
#: mode swap gives MAC ~ 0; the dense tracking keeps > 0.9 at 1-degree spacing).
TRACK_MAC_MIN = 0.9
#: Relative distance below which two continued eigenvalues are the same (two modes
#: converged to one pair).
DISTINCT_RTOL = 1e-8
#: Agreement of a chain's arriving pairs with the dense pairs at the next anchor: eigenvalues
#: (relative) and shapes (1 - MAC). Both are solved to round-off, so these hold with margin.
JUNCTION_RTOL = 1e-9


#: Continuation pays for up to ``N / CONTINUE_FRACTION`` retained pairs; beyond, the dense
#: eigen-decomposition (which returns all pairs at once) is cheaper and is used.
CONTINUE_FRACTION = 4


#: Order of the polynomial extrapolation that starts each continuation step from the last
#: ``PREDICT_ORDER + 1`` angles (fewer at the start of a chain).
PREDICT_ORDER = 3


def _predicted(history):
    """Start of the next continuation step, ``(lam, phi, psi)``: polynomial extrapolation
    (order up to :data:`PREDICT_ORDER`) of the pairs of the last angles `history` (oldest
    first; vectors phase-aligned to the last angle's first)."""
    p = min(len(history) - 1, PREDICT_ORDER)
    w = [(-1) ** k * math.comb(p + 1, k + 1) for k in range(p + 1)]    # newest first
    past = history[::-1][:p + 1]
    out = [sum(wk * h[0] for wk, h in zip(w, past))]
    for j in (1, 2):
        last = past[0][j]
        acc = w[0] * last
        for wk, h in zip(w[1:], past[1:]):
            ph = np.einsum("...i,...i->...", np.conj(h[j]), last)
            acc = acc + wk * h[j] * (ph / np.abs(ph))[..., None]
        out.append(acc)
    return tuple(out)


def _pencils(G, lam, out):
    """``Q(lambda) = lambda^2 M + lambda C + K`` at the shifts `lam` (m, r) of each entry of
    ``G = [M, C, K]`` stacked on the last axis, (m, N N, 3), in one real product into `out`
    (m, r, N N, 2): the real and imaginary parts. Returns `out` as (m r, N, N) complex."""
    coef = np.stack([lam * lam, lam, np.ones_like(lam)], axis=-1)
    np.matmul(G[:, None], np.stack([coef.real, coef.imag], axis=-1), out=out)
    N = int(round(np.sqrt(G.shape[1])))
    return out.view(complex).reshape(-1, N, N)


def _functional_shift(y, Mx, Cx, Qx, sg):
    """The root ``d`` nearest 0 of the Rayleigh functional ``y^T Q(sigma + d) x = a d^2 + b d + c``,
    from ``M x``, ``C x`` and ``Q(sigma) x`` (rows); in the form free of cancellation."""
    a = np.einsum("mi,mi->m", y, Mx)
    b = np.einsum("mi,mi->m", y, 2.0 * sg[:, None] * Mx + Cx)
    c = np.einsum("mi,mi->m", y, Qx)
    disc = np.sqrt(b * b - 4.0 * a * c)
    return -2.0 * c / np.where(np.abs(b + disc) >= np.abs(b - disc), b + disc, b - disc)


def _backward_error_at(mu, sg, Mx, Cx, Qx):
    """Backward error of ``(mu, x)`` from ``M x``, ``C x`` and ``Q(sigma) x`` (rows):
    ``||Q(mu) x|| / (|mu|^2 ||M x|| + |mu| ||C x|| + ||K x||)``, the residual on the scale of
    the mode's own inertia, damping and stiffness forces (a scale of the matrix norms would be
    the axial modes', 1e5 times a low mode's, and blind to its error). With
    ``K x = Q(sigma) x - sigma^2 M x - sigma C x``,
    ``Q(mu) x = Q(sigma) x + (mu - sigma) ((mu + sigma) M x + C x)``: no product with ``K``."""
    m, s = mu[:, None], sg[:, None]
    Kx = Qx - s * s * Mx - s * Cx
    res = Qx + (m - s) * ((m + s) * Mx + Cx)
    a = np.abs(mu)
    return np.linalg.norm(res, axis=1) / (a**2 * np.linalg.norm(Mx, axis=1) + a * np.linalg.norm(Cx, axis=1)
                                          + np.linalg.norm(Kx, axis=1))


_getrf, _getrs = scipy.linalg.lapack.zgetrf, scipy.linalg.lapack.zgetrs


def _inverse_steps(Q, k, bx, by):
    """One shift-invert step on the right and the left vector of each entry ``k`` with one LU
    factorisation of its ``Q(sigma)`` (``Q[k]``, N x N; overwritten): ``x = Q^-1 b_x``,
    ``y = Q^-T b_y`` for the right-hand sides ``b_x = Q'(sigma) phi``, ``b_y = Q'(sigma)^T psi``
    (len(k), N). Returns ``x``, ``y`` and which entries were solved (not those whose ``Q`` is
    exactly singular, a shift on an eigenvalue: their ``x``, ``y`` are the right-hand sides)."""
    x, y = bx.copy(), by.copy()
    ok = np.ones(len(bx), bool)
    Qt = np.swapaxes(Q, 1, 2)                # each Q^T in Fortran order: factorised in place
    for i, kk in enumerate(k.tolist()):
        lu, piv, info = _getrf(Qt[kk], overwrite_a=True)
        if info:
            ok[i] = False
        else:                                # solved in place in the rows of x and y
            _getrs(lu, piv, x[i], trans=1, overwrite_b=True)
            _getrs(lu, piv, y[i], overwrite_b=True)
    return x, y, ok


def rayleigh_quotient_iteration(M, C, K, lam, phi, psi, max_iter: int = RQI_MAX_ITER,
                                tol: float = RQI_TOL):
    """Two-sided Rayleigh-quotient iteration on ``Q(lambda) = lambda^2 M + lambda C + K``.

    The right pair of the pencil ``(lambda A + B) chi = 0`` is ``chi = {lambda phi, phi}`` with
    ``Q(lambda) phi = 0`` and the left one ``chi' = {lambda psi, psi}`` with
    ``psi^T Q(lambda) = 0``: a shift-invert step on the pencil is one N x N solve with
    ``Q(sigma)`` for the right vector and one with its transpose for the left, both from one LU
    factorisation. The eigenvalue is the root of the Rayleigh functional ``psi^T Q(mu) phi = 0``
    nearest the shift; the first shift is that root at the start vectors nearest `lam` (its
    error is the product of the two vectors' errors). Each pair iterates until the backward
    error of the new eigenvalue with the new vectors (:func:`_backward_error_at`, right and
    left) is below `tol` or stops decreasing (:data:`RQI_STALL`).

    Parameters
    ----------
    M, C, K : ndarray, shape (m, N, N)
        The (real) matrices of each of m entries (crank angles).
    lam : ndarray, shape (m, r)
        Start eigenvalues (complex), r modes per entry.
    phi, psi : ndarray, shape (m, r, N)
        Start vectors (right, left displacement parts).

    Returns
    -------
    lam, phi, psi : ndarray
        Eigenvalues and unit vectors.
    eta : ndarray, shape (m, r)
        Backward error of each pair (the larger of right and left; inf where a shift fell
        exactly on an eigenvalue).
    """
    lam, phi, psi = (np.array(x, complex) for x in (lam, phi, psi))
    m, r, N = phi.shape
    G = np.stack([M, C, K], axis=-1).reshape(m, N * N, 3)
    right = np.concatenate([np.swapaxes(M, 1, 2), np.swapaxes(C, 1, 2)], axis=2)
    left = np.concatenate([M, C], axis=2)
    # M phi, C phi and M^T psi, C^T psi of the current vectors, kept up to date
    P = real_times(phi, np.concatenate([right, np.swapaxes(K, 1, 2)], axis=2))
    L = real_times(psi, left)
    s = lam[..., None]
    Qp = s * s * P[..., :N] + s * P[..., N:2 * N] + P[..., 2 * N:]
    lam = lam + _functional_shift(psi.reshape(-1, N), P[..., :N].reshape(-1, N), P[..., N:2 * N].reshape(-1, N),
                                  Qp.reshape(-1, N), lam.ravel()).reshape(m, r)
    work = np.empty((m, r, N * N, 2))
    eta = np.full(lam.shape, np.inf)
    act = np.ones(lam.shape, bool)
    for _ in range(max_iter):
        sg, k = lam[act], np.flatnonzero(act)
        s = sg[:, None]
        Pa, La = P[act], L[act]
        bx, by = 2.0 * s * Pa[:, :N] + Pa[:, N:2 * N], 2.0 * s * La[:, :N] + La[:, N:]
        x, y, ok = _inverse_steps(_pencils(G, lam, work), k, bx, by)
        nx, ny = np.linalg.norm(x, axis=1)[:, None], np.linalg.norm(y, axis=1)[:, None]
        phi[act], psi[act] = np.where(ok[:, None], x / nx, phi[act]), np.where(ok[:, None], y / ny, psi[act])
        P[:, :, :2 * N], L[:] = real_times(phi, right), real_times(psi, left)
        Pa, La = P[act], L[act]
        Mx, Cx, My, Cy = Pa[:, :N], Pa[:, N:2 * N], La[:, :N], La[:, N:]
        Qx, Qy = bx / nx, by / ny              # Q(sigma) x = Q'(sigma) phi / |x| exactly
        mu = np.where(ok, sg + _functional_shift(psi[act], Mx, Cx, Qx, sg), sg)
        e = np.where(ok, np.maximum(_backward_error_at(mu, sg, Mx, Cx, Qx), _backward_error_at(mu, sg, My, Cy, Qy)),
                     np.inf)
        going = (e > tol) & (e < RQI_STALL * eta[act])                   # not converged, converging
        lam[act], eta[act] = mu, e
        act[act] = going
        if not act.any():
            break
    return lam, phi, psi, eta


@dataclass(frozen=True)
class Continuation:
    """How :func:`continued_modes` obtained the modes: ``anchors`` (angle indices solved
    densely), ``anchor_eigenvalues`` (their full spectra, (n_anchors, 2N)), ``fallbacks``
    (angle indices solved densely because a continuation step was lost), ``restarted``
    (chains re-run because their start disagreed with the arriving chain), ``dense`` (True
    when the whole problem went to :func:`complex_modes`)."""

    anchors: np.ndarray
    anchor_eigenvalues: np.ndarray
    fallbacks: tuple
    restarted: tuple
    dense: bool = False


def _take(sys_: System, idx) -> System:
    """`sys_` at the crank angles `idx` (indices)."""
    idx = np.asarray(idx)
    return replace(sys_, **{k: getattr(sys_, k)[idx] for k in
                            ("crank_angle", "M", "C", "K", "P", "D_a", "D_s", "K_structural")})


def _pairs_matching(cm, i: int, lam_prev: np.ndarray, phi_prev: np.ndarray):
    """The pairs of the dense modes `cm` (:class:`_DensePairs`) at angle `i` that continue the
    pairs ``(lam_prev, phi_prev)`` ((r,), (r, N)) by :func:`tracked_order` over all pairs:
    ``(lam, phi)`` of the positive members and their columns in `cm`."""
    N = phi_prev.shape[1]
    npr = int(cm.n_pairs[i])
    pos = 2 * tracked_order(lam_prev, phi_prev.T, cm.lam[i, 0:2 * npr:2], cm.X[i, N:, 0:2 * npr:2])
    return cm.lam[i, pos], cm.X[i, N:, pos], pos


def _with_left_vectors(sys_: System, idx, lam: np.ndarray, phi: np.ndarray):
    """Dense right pairs ``(lam, phi)`` ((m, r), (m, r, N)) at the angles `idx` with their left
    vectors, by the Rayleigh-quotient iteration from ``psi = phi``: the functional's first root
    is the eigenvalue whatever ``psi`` (``Q(lambda) phi = 0``), so the left vector converges
    from it. ``(lam, phi, psi)`` refined, or None if a pair did not converge back to its
    dense right pair (:data:`RQI_ACCEPT`, :data:`JUNCTION_RTOL`)."""
    idx = np.asarray(idx)
    out = rayleigh_quotient_iteration(sys_.M[idx], sys_.C[idx], sys_.K[idx], lam, phi, phi)
    same = (np.abs(out[0] - lam) <= JUNCTION_RTOL * np.abs(lam)) & (
        np.abs(np.einsum("...i,...i->...", np.conj(phi), out[1])) ** 2 >= 1.0 - JUNCTION_RTOL)
    return out[:3] if np.all(same & (out[3] <= RQI_ACCEPT)) else None


def _unit(v: np.ndarray) -> np.ndarray:
    """`v` scaled to unit norm along its last axis (the continuation's vectors)."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _lost(lam, phi, phi_prev, eta) -> np.ndarray:
    """Per chain (leading axis): is the continuation step lost? Not converged, a shape that
    is not the previous one's (MAC), or two modes on one eigenvalue."""
    m = np.abs(np.einsum("...i,...i->...", np.conj(phi_prev), phi)) ** 2  # unit vectors
    d = np.abs(lam[..., :, None] - lam[..., None, :])
    r = lam.shape[-1]
    d[..., np.arange(r), np.arange(r)] = np.inf
    close = np.any(d < DISTINCT_RTOL * np.abs(lam)[..., :, None], axis=(-2, -1))
    return np.any(~(eta <= RQI_ACCEPT) | (m < TRACK_MAC_MIN), axis=-1) | close


def _dense_tracked(sys_: System, idx, lam0: np.ndarray, phi0: np.ndarray):
    """Dense pairs at the angles `idx`, each matched to the previous angle's from the pairs
    ``(lam0, phi0)`` (:func:`_pairs_matching`): ``(lam, phi, psi)``, leading axis ``len(idx)``."""
    sub = _take(sys_, idx)
    cm = _dense_pairs(sub, first_order(sub)[0], track=False)
    out, prev = [], (lam0, phi0)
    N = phi0.shape[1]
    for k in range(len(idx)):
        lam, phi, pos = _pairs_matching(cm, k, *prev)
        out.append((lam, phi, _unit(cm.Xl[k, N:, pos])))
        prev = lam, phi
    return tuple(np.stack(x) for x in zip(*out))


def _agrees(arriving, lam, phi) -> np.ndarray | None:
    """The permutation putting the pairs ``(lam, phi)`` in the order of the `arriving` ones,
    or None when they are not the same pairs (:data:`JUNCTION_RTOL`)."""
    m = mac(arriving[1].T, phi.T)
    _, perm = linear_sum_assignment(-m)
    r = len(perm)
    ok = (np.all(np.abs(lam[perm] - arriving[0]) <= JUNCTION_RTOL * np.abs(arriving[0]))
          and np.all(m[np.arange(r), perm] >= 1.0 - JUNCTION_RTOL))
    return perm if ok else None


def continued_modes(sys_: System, count: int, anchor_every: int = ANCHOR_EVERY):
    """The first `count` complex mode pairs at every crank angle of `sys_`, by continuation.

    Same modes, order and normalisation as :func:`complex_modes` (tracked), but only the
    retained pairs (``2 count`` columns) and without the full eigen-decomposition at every
    angle: dense at the anchors (every `anchor_every`-th angle, and the last: eigenvalues and
    right vectors; the retained pairs' left vectors by iteration from the right ones,
    :func:`_with_left_vectors`), and from each anchor a chain of continuation steps to the next
    (the chains batched), each step a two-sided Rayleigh-quotient iteration
    (:func:`rayleigh_quotient_iteration`) from the last angles' pairs, extrapolated
    (:func:`_predicted`).

    Checks: a step that does not converge (:data:`RQI_ACCEPT`), whose shapes are not the
    previous angle's (MAC below :data:`TRACK_MAC_MIN`) or that puts two modes on one eigenvalue
    is redone densely (matched by MAC). Each chain's pairs arriving at the next anchor must be
    dense pairs there (the dense check); if not, the chain is redone densely. The next chain's
    modes are ordered to match; if its start set differs (an arriving mode is not among the
    anchor's first `count`, e.g. after a crossing with an untracked mode) it is re-run from the
    matching dense pairs. With an overdamped mode among the first `count` at an anchor, or more
    than ``N // CONTINUE_FRACTION`` pairs asked for, the whole problem goes to
    :func:`complex_modes`.

    Returns
    -------
    ComplexModes
    Continuation
    """
    n, N = sys_.M.shape[:2]
    r = int(count)
    anchors = np.arange(0, n, max(1, int(anchor_every)))
    ends = np.append(anchors[1:], n - 1)                  # the check angle of each chain
    checks = np.append(anchors, n - 1)
    dense = _right_pairs(_take(sys_, checks))
    if np.any(dense.n_pairs < r) or r > N // CONTINUE_FRACTION:
        return complex_modes(sys_), Continuation(anchors, dense.lam, (), (), dense=True)
    M, C, K = sys_.M, sys_.C, sys_.K
    lam = np.empty((n, r), complex)
    phi, psi = np.empty((n, r, N), complex), np.empty((n, r, N), complex)
    lam[anchors] = dense.lam[:-1, 0:2 * r:2]
    phi[anchors] = np.swapaxes(dense.X[:-1, N:, 0:2 * r:2], 1, 2)
    got = _with_left_vectors(sys_, anchors, lam[anchors], phi[anchors])
    if got is None:     # a left vector not found by iteration: from the dense left problem
        sub = _take(sys_, anchors)
        d = _dense_pairs(sub, first_order(sub)[0], track=False)
        got = lam[anchors], phi[anchors], _unit(np.swapaxes(d.Xl[:, N:, 0:2 * r:2], 1, 2))
    lam[anchors], phi[anchors], psi[anchors] = got
    fallbacks, restarted = [], []

    def run(chains):
        """Continue `chains` from their anchors to their ends; returns the arriving pairs."""
        cur = (lam[anchors[chains]], phi[anchors[chains]], psi[anchors[chains]])
        history = [cur]
        length = ends[chains] - anchors[chains]
        arriving = [np.empty_like(x) for x in cur]
        for s in range(1, int(length.max()) + 1):
            idx = np.minimum(anchors[chains] + s, n - 1)
            p = _predicted(history)
            out = rayleigh_quotient_iteration(M[idx], C[idx], K[idx], *p)
            new = list(out[:3])
            lost = _lost(new[0], new[1], cur[1], out[3])
            for c in np.flatnonzero(lost & (s <= length)):
                fallbacks.append(int(idx[c]))
                for k, v in enumerate(_dense_tracked(sys_, [idx[c]], cur[0][c], cur[1][c])):
                    new[k][c] = v[0]
            cur = tuple(new)
            history = history[-PREDICT_ORDER:] + [cur]
            inner, last = s < length, s == length
            lam[idx[inner]], phi[idx[inner]], psi[idx[inner]] = (x[inner] for x in cur)
            for k in range(3):
                arriving[k][last] = cur[k][last]
        return arriving

    every = np.arange(len(anchors))
    arriving = run(every)
    for c in every:
        j = ends[c]
        arr = tuple(x[c] for x in arriving)
        if j == anchors[c]:
            break                                             # the last angle is an anchor
        if _agrees(arr, *_pairs_matching(dense, c + 1, arr[0], arr[1])[:2]) is None:
            # the chain lost its modes: redo it densely, tracked from its anchor
            restarted.append(int(c))
            seg = np.arange(anchors[c] + 1, j + 1)
            got = _dense_tracked(sys_, seg, lam[anchors[c]], phi[anchors[c]])
            lam[seg[:-1]], phi[seg[:-1]], psi[seg[:-1]] = (x[:-1] for x in got)
            arr = tuple(x[-1] for x in got)
        if c + 1 == len(anchors):
            lam[j], phi[j], psi[j] = arr                      # the last angle: its check passed
            break
        start = (lam[j], phi[j], psi[j])
        perm = _agrees(arr, start[0], start[1])
        if perm is not None:
            seg = slice(j, ends[c + 1])
            lam[seg], phi[seg], psi[seg] = lam[seg][:, perm], phi[seg][:, perm], psi[seg][:, perm]
            for x in arriving:
                x[c + 1] = x[c + 1][perm]
        else:                                                 # another set of modes: re-run
            restarted.append(int(c + 1))
            lam[j], phi[j], psi[j] = (x[0] for x in _dense_tracked(sys_, [j], arr[0], arr[1]))
            for x, y in zip(arriving, run(np.array([c + 1]))):
                x[c + 1] = y[0]
    return _assembled(sys_, lam, phi, psi), Continuation(anchors, dense.lam, tuple(fallbacks), tuple(restarted))


def _with_partners(x: np.ndarray) -> np.ndarray:
    """`x` with each entry along its last axis followed by its conjugate (the pair's partner)."""
    out = np.empty(x.shape[:-1] + (2 * x.shape[-1],), complex)
    out[..., 0::2], out[..., 1::2] = x, np.conj(x)
    return out


def _assembled(sys_: System, lam, phi, psi) -> ComplexModes:
    """:class:`ComplexModes` of the retained pairs ``(lam, phi, psi)`` (n, r[, N]): right
    vectors ``chi = {lambda phi, phi}`` normalised as the module says, left
    ``chi' = {lambda psi, psi}`` scaled to ``a_r = 1``, conjugate partners interleaved.

    The modal matrices from the N x N blocks (no product with the first-order matrices):
    ``a_r = psi^T (2 lambda M + C) phi``, ``b_r = psi^T (K - lambda^2 M) phi``,
    ``Pi_r = -psi^T D_a / a_r``, ``w_r = psi^T P / a_r``, ``H = D_s phi``."""
    n, r, N = phi.shape
    k = np.argmax(np.abs(phi), axis=2)
    ph = np.take_along_axis(phi, k[..., None], axis=2)
    phi = phi / (ph / np.abs(ph)) / np.linalg.norm(phi, axis=2, keepdims=True)
    l2 = lam[..., None]
    MCK = real_times(phi, np.swapaxes(np.concatenate([sys_.M, sys_.C, sys_.K], axis=1), 1, 2))
    Mp, Cp, Kp = MCK[..., :N], MCK[..., N:2 * N], MCK[..., 2 * N:]
    psi = psi / np.einsum("nri,nri->nr", psi, 2.0 * l2 * Mp + Cp)[..., None]
    a = np.einsum("nri,nri->nr", psi, 2.0 * l2 * Mp + Cp)
    b = np.einsum("nri,nri->nr", psi, Kp - l2 * l2 * Mp)
    W = psi / a[..., None]
    Pi = -real_times(W, sys_.D_a)
    w = np.einsum("nri,ni->nr", W, sys_.P)
    H = real_times(phi, np.swapaxes(sys_.D_s, 1, 2))
    X, Xl = (np.empty((n, 2 * N, 2 * r), complex) for _ in range(2))
    for out, v in ((X, phi), (Xl, psi)):
        vt = np.swapaxes(v, 1, 2)
        out[:, :N, 0::2], out[:, N:, 0::2] = l2.swapaxes(1, 2) * vt, vt
        out[..., 1::2] = np.conj(out[..., 0::2])
    return ComplexModes(sys_.crank_angle, _with_partners(lam), X, Xl, _with_partners(a), _with_partners(b),
                        np.swapaxes(_with_partners(np.swapaxes(Pi, 1, 2)), 1, 2), _with_partners(w),
                        _with_partners(np.swapaxes(H, 1, 2)), np.full(n, r), sys_)
