"""Radau IIA collocation (3 stages, order 5, L-stable) on the second-order form, as step maps.

For ``M(t) q'' + C(t) q' + K(t) q = F(t) + B(t) v`` (here ``F = P``, ``B = -D_a``) a step of
length ``h`` from ``(q_n, p_n)``, ``p = q'``, takes the stage accelerations ``a_i = q''(t_n + c_i h)``
as unknowns:

    P_i = p_n + h sum_j A_ij a_j,   Q_i = q_n + h c_i p_n + h^2 sum_j (A^2)_ij a_j,
    M_i a_i + C_i P_i + K_i Q_i = F_i + B_i v          (i = 1, 2, 3; matrices at t_n + c_i h)

a linear system ``J a = f + B v - L x`` of size 3N with blocks ``delta_ij M_i + h A_ij C_i +
h^2 (A^2)_ij K_i``. Radau IIA is stiffly accurate (``c_3 = 1``): ``x_{n+1} = (P_3, Q_3)``. The
system is linear, so each step is an affine map of the state ``x = {q', q}`` (the order of
:mod:`native_model.modes`): ``x_{n+1} = Phi x_n + g + G v``. A state feedback ``v = Fx x(t) + v_2``
held over the step (gains constant, feedback continuous) enters the stage equations as
``C_i - B_i F_p`` and ``K_i - B_i F_q``.

Dense output: the collocation polynomial of degree 3 through the step start and the three
stages (nodes ``0, c_1, c_2, 1``), evaluated with Lagrange weights.

The highest frozen frequencies (axial modes, ~1e5 Hz) make ``h`` times them ~1e2 at useful
steps; L-stability damps them instead of amplifying them (an explicit scheme would need
``h < 2 / omega_max``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgbtrs as _dgbtrs

from native_model.errors import NumericalError

_S6 = np.sqrt(6.0)
#: Radau IIA nodes and coefficients (Hairer & Wanner, Solving ODEs II, Table IV.5.6).
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
RADAU_A = np.array([
    [(88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, (-2.0 + 3.0 * _S6) / 225.0],
    [(296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, (-2.0 - 3.0 * _S6) / 225.0],
    [(16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0],
])
#: Classical order of the scheme (the fitted order is asserted in the tests).
RADAU_ORDER = 5
_A2 = RADAU_A @ RADAU_A
_NODES = np.array([0.0, RADAU_C[0], RADAU_C[1], 1.0])


def lagrange_weights(tau: np.ndarray) -> np.ndarray:
    """Weights (n, 4) of the nodes ``0, c_1, c_2, 1`` for the cubic interpolant at `tau` in [0, 1]."""
    tau = np.asarray(tau, float)[:, None]
    w = np.ones((tau.shape[0], 4))
    for m in range(4):
        for j in range(4):
            if j != m:
                w[:, m] *= (tau[:, 0] - _NODES[j]) / (_NODES[m] - _NODES[j])
    return w


@dataclass(frozen=True)
class StepMaps:
    """Affine maps of S steps (leading axis S), state ``x = {q', q}`` of size 2N.

    ``Phi`` (S, 2N, 2N), ``g`` (S, 2N), ``G`` (S, 2N, n_a): ``x_{k+1} = Phi_k x_k + g_k + G_k v``.
    ``stage`` (S, 2, 2N, 2N), ``stage_g`` (S, 2, 2N), ``stage_G`` (S, 2, 2N, n_a): the same for
    the states at the first two stages (dense output).
    """

    Phi: np.ndarray
    g: np.ndarray
    G: np.ndarray
    stage: np.ndarray
    stage_g: np.ndarray
    stage_G: np.ndarray


def radau_maps(M, C, K, F, B, h: float) -> StepMaps:
    """Step maps from stage matrices.

    Parameters
    ----------
    M, C, K : ndarray, shape (S, 3, N, N)
        At the three stage times of each step.
    F : ndarray, shape (S, 3, N)
    B : ndarray, shape (S, 3, N, n_a)
    h : float
        Step length (s).
    """
    S, _, N, _ = M.shape
    na = B.shape[-1]
    J = np.empty((S, 3, N, 3, N))
    for i in range(3):
        for j in range(3):
            J[:, i, :, j, :] = h * RADAU_A[i, j] * C[:, i] + h * h * _A2[i, j] * K[:, i]
        J[:, i, :, i, :] += M[:, i]
    L = np.concatenate([C + h * RADAU_C[None, :, None, None] * K, K], axis=3)    # (S, 3, N, 2N)
    rhs = np.concatenate([-L, F[..., None], B], axis=3).reshape(S, 3 * N, 2 * N + 1 + na)
    X = np.linalg.solve(J.reshape(S, 3 * N, 3 * N), rhs).reshape(S, 3, -1)
    # a = X[..., :2N] x + X[..., 2N] + X[..., 2N+1:] v.  Stage i state (P_i, Q_i) = E_i x + ...
    ncol = 2 * N + 1 + na
    P = (h * RADAU_A @ X).reshape(S, 3, N, ncol)
    Q = (h * h * _A2 @ X).reshape(S, 3, N, ncol)
    eye = np.eye(N)
    P[..., :N] += eye
    Q[..., N:2 * N] += eye
    Q[..., :N] += h * RADAU_C[None, :, None, None] * eye
    maps = np.concatenate([P, Q], axis=2)                    # (S, 3, 2N, ncol)
    return StepMaps(maps[:, 2, :, :2 * N], maps[:, 2, :, 2 * N], maps[:, 2, :, 2 * N + 1:],
                    maps[:, :2, :, :2 * N], maps[:, :2, :, 2 * N], maps[:, :2, :, 2 * N + 1:])


def _block_entries(rows: np.ndarray, cols: np.ndarray, N: int, blocks: list):
    """Row and column indices of the stacked entries of a block matrix whose nonzero blocks
    ``(I, J)`` share the pattern ``(rows, cols)`` of an N x N matrix."""
    R = np.concatenate([I * N + rows for I, J in blocks])
    Cc = np.concatenate([J * N + cols for I, J in blocks])
    return R, Cc


@dataclass(frozen=True)
class FactoredSteps:
    """Radau IIA steps of one cycle kept as banded LU factors (no dense step maps).

    For large meshes with sparse damping: the stage unknowns are ordered node by node
    (reverse Cuthill-McKee on the mesh pattern, the three stages of a DOF together), so each
    stage matrix ``J_k`` is banded with half-bandwidth ``3 b + 2`` (``b`` the mesh pattern's)
    and a step costs one banded solve of size 3N: cost linear in N. The open loop with an
    input held over each step (a closed loop uses :func:`radau_maps`).

    Attributes
    ----------
    h : float
    kl : int
        Half-bandwidth of ``J_k`` in the banded order.
    order : ndarray
        ``r_banded = r[order]`` for stage vectors ``r`` (stage-major, length 3N).
    factors : tuple
        Per step, ``(lu, piv)`` of LAPACK ``gbtrf``.
    L : tuple
        Per step, the CSR matrix ``L_k`` (3N, 2N) of the module docstring, rows in the
        banded order (as ``F``, ``B``).
    F : ndarray, shape (S, 3N)
    B : ndarray, shape (S, 3N, n_a)
    W : tuple
        CSR (2N, 3N): the stage-i state is ``E_i x + W_i a`` (``a`` in the banded order).
    """

    h: float
    kl: int
    order: np.ndarray
    factors: tuple
    L: tuple
    F: np.ndarray
    B: np.ndarray
    W: tuple

    @classmethod
    def build(cls, rows, cols, M, C, K, F, B, h: float) -> FactoredSteps:
        """From pattern values ``M, C, K`` (S, 3, nnz) on the N x N pattern ``(rows, cols)``,
        loads ``F`` (S, 3, N) and input matrices ``B`` (S, 3, N, n_a)."""
        import scipy.sparse
        from scipy.linalg.lapack import dgbtrf
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        S, _, nnz = M.shape
        N = F.shape[2]
        n = 3 * N
        pat = scipy.sparse.csr_matrix((np.ones(nnz), (rows, cols)), shape=(N, N))
        rank = np.empty(N, int)
        rank[reverse_cuthill_mckee(pat, symmetric_mode=True)] = np.arange(N)
        new = (3 * rank[None, :] + np.arange(3)[:, None]).ravel()      # stage-major -> banded
        order = np.argsort(new)
        kl = int(3 * np.max(np.abs(rank[rows] - rank[cols])) + 2)
        jb = [(i, j) for i in range(3) for j in range(3)]
        R, Cc = _block_entries(rows, cols, N, jb)
        R, Cc = new[R], new[Cc]
        flat = (2 * kl + R - Cc) * n + Cc                 # LAPACK band storage, ku = kl
        Jv = np.empty((S, 9, nnz))
        for b, (i, j) in enumerate(jb):
            Jv[:, b] = h * RADAU_A[i, j] * C[:, i] + h * h * _A2[i, j] * K[:, i] + (i == j) * M[:, i]
        ab = np.zeros((S, (3 * kl + 1) * n))
        ab[:, flat] = Jv.reshape(S, -1)
        lb = [(i, j) for i in range(3) for j in range(2)]
        LR, LC = _block_entries(rows, cols, N, lb)
        lorder = np.lexsort((LC, LR))
        lptr = np.concatenate([[0], np.cumsum(np.bincount(LR, minlength=n))])
        Lv = np.empty((S, 6, nnz))
        for b, (i, j) in enumerate(lb):
            Lv[:, b] = C[:, i] + h * RADAU_C[i] * K[:, i] if j == 0 else K[:, i]
        factors, Ls = [], []
        for k in range(S):
            lu, piv, info = dgbtrf(ab[k].reshape(3 * kl + 1, n), kl, kl)
            if info != 0:
                raise NumericalError(f"Radau stage matrix singular at step {k}")
            factors.append((lu, piv))
            Lk = scipy.sparse.csr_matrix((Lv[k].ravel()[lorder], LC[lorder], lptr), shape=(n, 2 * N))
            Ls.append(Lk[order])                          # rows in the banded order
        # stage states from a (banded order): x_i = E_i x + W_i a
        W = []
        eye = scipy.sparse.identity(N, format="csr")
        for i in range(3):
            Wi = scipy.sparse.bmat([[h * RADAU_A[i, j] * eye for j in range(3)],
                                    [h * h * _A2[i, j] * eye for j in range(3)]], format="csc")
            W.append(Wi[:, order].tocsr())
        return cls(h, kl, order, tuple(factors), tuple(Ls), F.reshape(S, -1)[:, order],
                   B.reshape(S, n, -1)[:, order], tuple(W))

    def advance(self, k: int, x: np.ndarray, v: np.ndarray | None = None,
                homogeneous: bool = False, stages: bool = True):
        """One step from ``x = {q', q}``: ``(x_{k+1}, stage states (2, 2N) or None)``."""
        N = x.shape[0] // 2
        r = -(self.L[k] @ x)
        if not homogeneous:
            r += self.F[k]
        if v is not None:
            r += self.B[k] @ v
        lu, piv = self.factors[k]
        a, _ = _dgbtrs(lu, self.kl, self.kl, r, piv)
        p = x[:N]
        out = []
        for i in (range(3) if stages else (2,)):
            xi = self.W[i] @ a
            xi[:N] += p
            xi[N:] += x[N:] + self.h * RADAU_C[i] * p
            out.append(xi)
        return out[-1], (np.stack(out[:2]) if stages else None)
