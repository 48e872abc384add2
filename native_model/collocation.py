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
from scipy.linalg.lapack import dgesv as _dgesv

# scipy's compiled CSR kernel (what ``csr_matrix @ vector`` runs), called on the steps' shared
# pattern without building a matrix object per step (the object's checks cost 5-30 us a call)
from scipy.sparse._sparsetools import csr_matvec as _csr_matvec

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
#: ``(A^2)_ij``: the stage displacements' weights on the stage accelerations (``h^2`` times).
RADAU_A2 = RADAU_A @ RADAU_A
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
    the states at the first two stages (dense output). ``U`` (S, 3, 2N, 3, n_a): the stage
    states' maps of the inputs ``u_j`` at each stage j alone (``G = U.sum(axis=3)`` at the last
    stage), for :func:`closed_loop_maps`; ``maps`` (S, 3, 2N, 2N + 1 + 3 n_a) the stage states'
    maps of ``{x, 1, u_1, u_2, u_3}`` that the others are views of; None where not formed.
    """

    Phi: np.ndarray
    g: np.ndarray
    G: np.ndarray | None
    stage: np.ndarray
    stage_g: np.ndarray
    stage_G: np.ndarray | None
    U: np.ndarray | None = None
    maps: np.ndarray | None = None


#: Steps per batch of :func:`radau_maps` (keeps the temporaries small: fewer page faults).
MAPS_CHUNK = 32


def radau_maps(M, C, K, F, B, h: float) -> StepMaps:
    """Step maps from stage matrices (with the stage-input maps ``U``).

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
    n2 = 2 * N
    maps = np.empty((S, 3, n2, n2 + 1 + 3 * na))     # stage i state (P_i, Q_i) = maps[:, i] @ {x, 1, u}
    for s0 in range(0, S, MAPS_CHUNK):
        k = slice(s0, min(S, s0 + MAPS_CHUNK))
        _stage_maps(M[k], C[k], K[k], F[k], B[k], h, maps[k])
    return step_maps(maps, na)


def step_maps(maps: np.ndarray, na: int) -> StepMaps:
    """:class:`StepMaps` (views) of the stage states' maps ``maps`` (S, 3, 2N, 2N + 1 + 3 n_a)."""
    S, _, n2, _ = maps.shape
    U = maps[..., n2 + 1:].reshape(S, 3, n2, 3, na)
    G = U[..., 0, :] + U[..., 1, :] + U[..., 2, :]     # v held: the same input at every stage
    return StepMaps(maps[:, 2, :, :n2], maps[:, 2, :, n2], G[:, 2],
                    maps[:, :2, :, :n2], maps[:, :2, :, n2], G[:, :2], U, maps)


def _stage_maps(M, C, K, F, B, h: float, out: np.ndarray) -> None:
    """The stage-state maps of :func:`radau_maps` for a batch of steps, into `out` (S, 3, 2N, ncol).

    Each step's stage system ``J a = R`` (3N unknowns, ``ncol`` right-hand sides) is built
    transposed (``Jt = J^T``, ``Rt = R^T``, C order) and solved in place by
    :func:`solve_stage_systems`, so that nothing is copied into Fortran order.
    """
    S, _, N, _ = M.shape
    na = B.shape[-1]
    n3 = 3 * N
    ncol = 2 * N + 1 + 3 * na
    W = np.stack([np.eye(3), h * RADAU_A, h * h * RADAU_A2], axis=-1)   # J_ij = sum_t W_ijt {M, C, K}_i
    Jt = np.ascontiguousarray((W @ np.stack([M, C, K], axis=2).reshape(S, 3, 3, N * N))
                              .reshape(S, 3, 3, N, N).transpose(0, 2, 4, 1, 3))   # Jt[s, j, b, i, a]
    Rt = np.zeros((S, ncol, 3, N))                     # Rt[s, col, i, a] = R[s, (i, a), col]
    Rt[:, :N] = -(C + h * RADAU_C[None, :, None, None] * K).transpose(0, 3, 1, 2)
    Rt[:, N:2 * N] = -K.transpose(0, 3, 1, 2)
    Rt[:, 2 * N] = F
    for i in range(3):                                 # the input of each stage alone
        Rt[:, 2 * N + 1 + i * na: 2 * N + 1 + (i + 1) * na, i] = B[:, i].transpose(0, 2, 1)
    solve_stage_systems(Jt.reshape(S, n3, n3), Rt.reshape(S, ncol, n3))
    stage_state_maps(Rt.reshape(S, ncol, n3), h, out)


def stage_state_maps(Xt: np.ndarray, h: float, out: np.ndarray) -> None:
    """The stage states' maps ``out`` (S, 3, 2N, ncol) from the solved stage systems ``Xt``
    (S, ncol, 3N: the stage accelerations' maps, transposed, as :func:`solve_stage_systems`
    leaves them), :func:`stage_states_transposed` of all three stages."""
    out[:] = stage_states_transposed(Xt, h, [0, 1, 2]).transpose(0, 2, 3, 1)


def stage_states_transposed(Xt: np.ndarray, h: float, stages) -> np.ndarray:
    """The maps of the states ``{P_i, Q_i}`` at the stages i of `stages` (k of them),
    transposed: (S, ncol, k, 2N) with ``{P_i, Q_i}^T = {x, 1, u}^T out[:, :, i]``, from the
    solved stage systems ``Xt`` (S, ncol, 3N): ``P_i = p + h sum_j A_ij a_j``,
    ``Q_i = q + h c_i p + h^2 sum_j (A^2)_ij a_j``."""
    S, ncol, n3 = Xt.shape
    N = n3 // 3
    st = np.asarray(stages)
    W = np.stack([h * RADAU_A[st], h * h * RADAU_A2[st]], axis=1).reshape(2 * st.size, 3)   # rows (i, P/Q)
    Y = (W @ Xt.reshape(S, ncol, 3, N)).reshape(S, ncol, st.size, 2 * N)
    i = np.arange(N)
    Y[:, i, :, i] += 1.0
    Y[:, N + i, :, N + i] += 1.0
    Y[:, i, :, N + i] += h * RADAU_C[st]
    return Y


def solve_stage_systems(Jt: np.ndarray, Rt: np.ndarray) -> None:
    """Solve the stage systems ``J_s X_s = R_s`` of a batch of steps in place: ``Jt`` (S, 3N, 3N)
    and ``Rt`` (S, ncol, 3N) hold ``J_s^T`` and ``R_s^T`` in C order (``J``, ``R`` in Fortran
    order, as LAPACK takes them); on return ``Rt`` holds ``X_s^T`` and ``Jt`` the LU factors.
    ``dgesv`` pivots by rows of ``J`` (as a solve of ``J`` would).

    Raises
    ------
    NumericalError
        If a stage matrix is singular.
    """
    for s in range(Jt.shape[0]):
        _, _, x, info = _dgesv(Jt[s].T, Rt[s].T, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise NumericalError(f"Radau stage matrix singular at step {s} of a batch")
        if not np.shares_memory(x, Rt):
            Rt[s] = x.T


def closed_loop_maps(op: StepMaps, Fy: np.ndarray, v2: np.ndarray) -> StepMaps:
    """The step maps of `op` under the feedback ``v = Fy_k x(t) + v2_k`` at every stage (gains
    held over the step, feedback continuous), from the open loop's stage-input maps ``U``.

    The stage inputs ``u_i = Fy x_i + v2`` with stage states ``x_i = E_i x + e_i + U_i u``
    (``E_i``, ``e_i`` the open loop's stage maps) give ``(I - Fy U) u = Fy (E x + e) + v2``, a
    3 n_a system per step: the collocation equations with ``C - B F_p`` and ``K - B F_q`` in
    the stage matrices (a rank-3 n_a update of the stage matrix, Woodbury), without a second
    solve of size 3N.

    Parameters
    ----------
    op : StepMaps
        Open-loop maps with ``U`` and ``maps``.
    Fy : ndarray, shape (S, n_a, 2N)
    v2 : ndarray, shape (S, n_a)
    """
    S, _, n, _, na = op.U.shape
    FX = Fy[:, None] @ op.maps                       # (S, 3, n_a, 2N + 1 + 3 n_a): Fy times each stage's maps
    T = np.eye(3 * na) - FX[..., n + 1:].reshape(S, 3 * na, 3 * na)
    FE = FX[..., :n + 1]
    FE[..., n] += v2[:, None]
    u = np.linalg.solve(T, FE.reshape(S, 3 * na, n + 1))          # (S, 3 n_a, 2N + 1)
    U = op.maps[..., n + 1:]                                       # (S, 3, 2N, 3 n_a)
    Phi = op.Phi + U[:, 2] @ u[..., :n]
    g = op.g + (U[:, 2] @ u[..., n:])[..., 0]
    stage = op.stage + U[:, :2] @ u[:, None, :, :n]
    stage_g = op.stage_g + (U[:, :2] @ u[:, None, :, n:])[..., 0]
    return StepMaps(Phi, g, None, stage, stage_g, None)


@dataclass(frozen=True)
class StateFeedback:
    """A state feedback held over each step of :class:`FactoredSteps`, in Woodbury form.

    With ``v_i = Fx x_i + v2`` at every stage i the stage equations ``J a = r + U u`` (``U``
    the stage input matrices, block diagonal over the stages; ``u = E x + v2 + G a`` from the
    stage states of the module docstring) give ``(J - U G) a = r + U (E x + v2)``, solved as
    ``a0 = J^-1 (...)``, ``a = a0 + Z (I - G Z)^-1 G a0`` with ``Z = J^-1 U``: one banded
    solve and products with ``3 n_a`` columns per step.

    Attributes (leading axis S, stage vectors in the banded order)
    ----------
    U : ndarray, shape (S, 3N, 3 n_a)
    E : ndarray, shape (S, 3 n_a, 2N)
    v2 : ndarray, shape (S, 3 n_a)
    G : ndarray, shape (S, 3 n_a, 3N)
    ZC : ndarray, shape (S, 3N, 3 n_a)
        ``Z (I - G Z)^-1``.
    """

    U: np.ndarray
    E: np.ndarray
    v2: np.ndarray
    G: np.ndarray
    ZC: np.ndarray


def _block_entries(rows: np.ndarray, cols: np.ndarray, N: int, blocks: list):
    """Row and column indices of the stacked entries of a block matrix whose nonzero blocks
    ``(I, J)`` share the pattern ``(rows, cols)`` of an N x N matrix."""
    R = np.concatenate([I * N + rows for I, J in blocks])
    Cc = np.concatenate([J * N + cols for I, J in blocks])
    return R, Cc


def stage_blocks(M, C, K, h: float) -> tuple:
    """The blocks of a Radau step's stage system as combinations of the stage matrices
    ``M_i, C_i, K_i`` (S, 3, k: coefficients on a lincomb's terms or pattern values alike, the
    relation is linear): ``J_ij = delta_ij M_i + h A_ij C_i + h^2 (A^2)_ij K_i`` (S, 3, 3, k) and
    the negated state blocks ``-L_i0 = -(C_i + h c_i K_i)``, ``-L_i1 = -K_i`` (S, 3, 2, k)."""
    J = (h * RADAU_A)[None, :, :, None] * C[:, :, None] + (h * h * RADAU_A2)[None, :, :, None] * K[:, :, None]
    J[:, np.arange(3), np.arange(3)] += M
    L = np.empty(C.shape[:2] + (2,) + C.shape[2:])
    np.negative(C + h * RADAU_C[None, :, None] * K, out=L[:, :, 0])
    np.negative(K, out=L[:, :, 1])
    return J, L


#: Steps per batch of :meth:`FactoredSteps.build` (values, band storage and factors of a batch
#: while they are in cache).
FACTOR_CHUNK = 8


@dataclass(frozen=True)
class FactoredSteps:
    """Radau IIA steps of one cycle kept as banded LU factors (no dense step maps).

    For large meshes with sparse damping: the stage unknowns are ordered node by node
    (reverse Cuthill-McKee on the mesh pattern, the three stages of a DOF together), so each
    stage matrix ``J_k`` is banded with half-bandwidth ``3 b + 2`` (``b`` the mesh pattern's)
    and a step costs one banded solve of size 3N: cost linear in N. The open loop with an
    input held over each step, or closed by a :class:`StateFeedback` (Woodbury form).

    A step is four compiled calls: ``r = F_k - L_k x`` (CSR kernel), ``a = J_k^-1 r`` (LAPACK
    ``gbtrs``), and the stage states ``(P_i, Q_i) = T x + W a`` (one CSR kernel on ``{x, a}``,
    the stage relations of the module docstring as a constant sparse matrix).

    Attributes
    ----------
    h : float
    kl : int
        Half-bandwidth of ``J_k`` in the banded order.
    order : ndarray
        ``r_banded = r[order]`` for stage vectors ``r`` (stage-major, length 3N).
    factors : tuple
        Per step, ``(lu, piv)`` of LAPACK ``gbtrf``.
    L_indptr, L_indices : ndarray
        CSR pattern of the matrices ``L_k`` (3N, 2N) of the module docstring, rows in the
        banded order (as ``F``, ``B``), the same for all steps.
    L_data : ndarray, shape (S, nnz)
        Their values per step, negated (``-L_k``: the kernel accumulates ``r += (-L_k) x``).
    F : ndarray, shape (S, 3N)
    B : ndarray, shape (S, 3N, n_a)
    unorder : ndarray
        ``a = a_banded[unorder]`` back to the stage-major order: the stage-i state is
        ``P_i = p + h sum_j A_ij a_j``, ``Q_i = q + h c_i p + h^2 sum_j (A^2)_ij a_j``.
    stage_map : tuple
        ``(indptr, indices, data)`` of that relation, the CSR matrix (3 x 2N, 2N + 3N) taking
        ``{x, a_banded}`` to the three stage states ``{P_i, Q_i}`` (stage-major rows).
    """

    h: float
    kl: int
    order: np.ndarray
    factors: tuple
    L_indptr: np.ndarray
    L_indices: np.ndarray
    L_data: np.ndarray
    F: np.ndarray
    B: np.ndarray
    unorder: np.ndarray
    stage_map: tuple

    @classmethod
    def build(cls, matrix, M, C, K, F, B, h: float) -> FactoredSteps:
        """From the coefficients ``M, C, K`` (S, 3, n_terms) of the stage matrices on the
        :class:`~native_model.lincomb.Lincomb` `matrix` (N x N pattern), loads ``F`` (S, 3, N)
        and input matrices ``B`` (S, 3, N, n_a).

        The nine blocks of every ``J_k`` and the six of every ``L_k`` are linear in the stage
        matrices, so their coefficients are combined first and all their pattern values come
        from one product with the lincomb's basis, written straight into the band storage,
        which LAPACK factorises in place."""
        import scipy.sparse
        from scipy.linalg.lapack import dgbtrf
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        S, _, nt = M.shape
        N = F.shape[2]
        n = 3 * N
        rows = np.repeat(np.arange(N), np.diff(matrix.indptr))
        cols = np.asarray(matrix.indices)
        nnz = cols.shape[0]
        pat = scipy.sparse.csr_matrix((np.ones(nnz), (rows, cols)), shape=(N, N))
        rank = np.empty(N, int)
        rank[reverse_cuthill_mckee(pat, symmetric_mode=True)] = np.arange(N)
        new = (3 * rank[None, :] + np.arange(3)[:, None]).ravel()      # stage-major -> banded
        order = np.argsort(new)
        kl = int(3 * np.max(np.abs(rank[rows] - rank[cols])) + 2)
        coJ, coL = stage_blocks(M, C, K, h)              # the blocks' coefficients on the lincomb's terms
        # what each entry of a batch of m steps reads from the products' entries (e, 9 s +
        # block) and (e, 6 s + block): the band storage of each step, column-major (3 kl + 1, n)
        # (LAPACK's, ku = kl for the fill), zero off the pattern (a trailing zero entry); the
        # values of the L_k's CSR (rows in the banded order)
        R, Cc = _block_entries(rows, cols, N, [(i, j) for i in range(3) for j in range(3)])
        R, Cc = new[R], new[Cc]
        nb, m = n * (3 * kl + 1), FACTOR_CHUNK
        band = (Cc * (3 * kl + 1) + 2 * kl + R - Cc).reshape(9, nnz)
        J_from = np.full(m * nb, 9 * m * nnz)
        J_from[(np.arange(m)[None, :, None] * nb + band.T[:, None, :]).ravel()] = np.arange(9 * m * nnz)
        LR, LC = _block_entries(rows, cols, N, [(i, j) for i in range(3) for j in range(2)])
        LR = new[LR]
        lorder = np.lexsort((LC, LR))
        lpos = np.empty_like(lorder)
        lpos[lorder] = np.arange(lorder.size)
        L_from = np.empty(6 * m * nnz, int)
        L_from[(np.arange(m)[None, :, None] * 6 * nnz + lpos.reshape(6, nnz).T[:, None, :]).ravel()] = \
            np.arange(6 * m * nnz)
        lptr = np.concatenate([[0], np.cumsum(np.bincount(LR, minlength=n))]).astype(np.int32)
        pad = -S % m                                      # whole batches: zero coefficients after S
        coJ = np.concatenate([coJ, np.zeros((pad,) + coJ.shape[1:])]).reshape(-1, 9 * m, nt)
        coL = np.concatenate([coL, np.zeros((pad,) + coL.shape[1:])]).reshape(-1, 6 * m, nt)
        ab = np.empty((S, n, 3 * kl + 1))
        L = np.empty((S, 6 * nnz))
        Jv = np.zeros(9 * m * nnz + 1)
        factors = []
        for b, s0 in enumerate(range(0, S, m)):           # a few steps at a time: all in cache
            k = slice(s0, min(S, s0 + m))
            c = k.stop - s0
            Jv[:-1] = (matrix.basis @ coJ[b].T).ravel()
            ab[k].reshape(-1)[:] = Jv[J_from[:c * nb]]
            L[k].reshape(-1)[:] = (matrix.basis @ coL[b].T).ravel()[L_from[:6 * c * nnz]]
            for j in range(s0, k.stop):
                lu, piv, info = dgbtrf(ab[j].T, kl, kl, overwrite_ab=1)
                if info != 0:
                    raise NumericalError(f"Radau stage matrix singular at step {j}")
                factors.append((lu, piv))
        return cls(h, kl, order, tuple(factors), lptr, LC[lorder].astype(np.int32), L,
                   F.reshape(S, -1)[:, order], B.reshape(S, n, -1)[:, order], new, _stage_map(N, h, new))

    def feedback(self, Fx: np.ndarray, v2: np.ndarray) -> StateFeedback:
        """The Woodbury terms of the state feedback ``v = Fx[k] x(t) + v2[k]`` over step k
        (gains ``Fx`` (S, n_a, 2N) held, feedback continuous: :class:`StateFeedback`)."""
        from scipy.linalg.lapack import dgbtrs

        S, na, n2 = Fx.shape
        N = n2 // 2
        n = 3 * N
        Fp, Fq = Fx[:, :, :N], Fx[:, :, N:]
        Bs = self.B[:, self.unorder].reshape(S, 3, N, na)                  # stage-major rows
        U = np.zeros((S, 3, N, 3, na))
        E = np.empty((S, 3, na, n2))
        G = np.empty((S, 3, na, 3, N))
        for i in range(3):
            U[:, i, :, i, :] = Bs[:, i]
            E[:, i, :, :N] = Fp + self.h * RADAU_C[i] * Fq
            E[:, i, :, N:] = Fq
            for j in range(3):
                G[:, i, :, j, :] = self.h * RADAU_A[i, j] * Fp + self.h * self.h * RADAU_A2[i, j] * Fq
        U = U.reshape(S, n, 3 * na)[:, self.order]                          # rows in the banded order
        G = G.reshape(S, 3 * na, n)[:, :, self.order]                       # acting on banded a
        Z = np.empty_like(U)
        for k in range(S):
            lu, piv = self.factors[k]
            Z[k], info = dgbtrs(lu, self.kl, self.kl, U[k], piv)
            if info != 0:
                raise NumericalError(f"Radau stage solve failed at step {k}")
        cap = np.linalg.inv(np.eye(3 * na) - G @ Z)
        return StateFeedback(U, E.reshape(S, 3 * na, n2), np.tile(v2, (1, 3)), G, Z @ cap)

    def cycle(self, x: np.ndarray, homogeneous: bool = False) -> np.ndarray:
        """The state after all S steps from ``x = {q', q}``, open loop without input
        (``homogeneous``: without the load): the steps of :meth:`advance` without their inner
        stages, in two buffers ``{x, a}`` (the banded solve in place into the ``a`` part)."""
        n2 = x.shape[0]
        n = self.F.shape[1]
        ptr, idx, val = self.stage_map
        end = ptr[2 * n2:]                                # the last stage's rows
        z, z_next = np.empty(n2 + n), np.empty(n2 + n)
        z[:n2] = x
        for k, (lu, piv) in enumerate(self.factors):
            r = z[n2:]
            r[:] = 0.0 if homogeneous else self.F[k]
            _csr_matvec(n, n2, self.L_indptr, self.L_indices, self.L_data[k], z, r)   # r -= L_k x
            a, _ = _dgbtrs(lu, self.kl, self.kl, r, piv, overwrite_b=1)
            if a is not r:                                # not solved in place
                r[:] = a
            z_next[:n2] = 0.0
            _csr_matvec(n2, n2 + n, end, idx, val, z, z_next)
            z, z_next = z_next, z
        return z[:n2].copy()

    def advance(self, k: int, x: np.ndarray, v: np.ndarray | None = None,
                homogeneous: bool = False, stages: bool = True, feedback: StateFeedback | None = None,
                load: np.ndarray | None = None):
        """One step from ``x = {q', q}``: ``(x_{k+1}, stage states (2, 2N) or None)``.

        `v` is an input held over the step; `feedback` closes the loop over the step instead
        (``v(t) = Fx[k] x(t) + v2[k]`` at every stage); `load` (3N, stage-major) is an extra
        force at the three stages."""
        n2 = x.shape[0]
        r = np.zeros(self.F.shape[1]) if homogeneous else self.F[k].copy()
        if load is not None:
            r += load[self.order]
        if v is not None:
            r += self.B[k] @ v
        _csr_matvec(r.shape[0], n2, self.L_indptr, self.L_indices, self.L_data[k], x, r)   # r -= L_k x
        if feedback is not None:
            u = feedback.E[k] @ x
            if not homogeneous:
                u += feedback.v2[k]
            r += feedback.U[k] @ u
        lu, piv = self.factors[k]
        a, _ = _dgbtrs(lu, self.kl, self.kl, r, piv, overwrite_b=1)
        if feedback is not None:
            a += feedback.ZC[k] @ (feedback.G[k] @ a)
        ptr, idx, val = self.stage_map
        z = np.concatenate((x, a))
        if not stages:                                    # the last stage's rows only
            out = np.zeros(n2)
            _csr_matvec(n2, z.shape[0], ptr[2 * n2:], idx, val, z, out)
            return out, None
        out = np.zeros(3 * n2)
        _csr_matvec(3 * n2, z.shape[0], ptr, idx, val, z, out)
        out = out.reshape(3, n2)
        return out[2], out[:2]


def _stage_map(N: int, h: float, new: np.ndarray) -> tuple:
    """CSR ``(indptr, indices, data)`` of the map ``{x, a_banded} -> {P_i, Q_i}`` (i = 1..3) of
    :class:`FactoredSteps` (``a_j[d] = a_banded[new[j N + d]]``)."""
    import scipy.sparse

    d = np.arange(N)
    r, c, v = [], [], []
    for i in range(3):
        P, Q = 2 * N * i + d, 2 * N * i + N + d
        r += [P, Q, Q]
        c += [d, N + d, d]
        v += [np.ones(N), np.ones(N), np.full(N, h * RADAU_C[i])]
        for j in range(3):
            a = 2 * N + new[j * N + d]
            r += [P, Q]
            c += [a, a]
            v += [np.full(N, h * RADAU_A[i, j]), np.full(N, h * h * RADAU_A2[i, j])]
    m = scipy.sparse.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(6 * N, 5 * N))
    m.sort_indices()
    return m.indptr.astype(np.int32), m.indices.astype(np.int32), m.data
