"""Radau IIA maps of whole pieces of a gain subinterval (several collocation steps per map).

The held-gain law (gains constant over each of the S control subintervals, the feedback
continuous; or a saturated voltage held) changes only at the subinterval boundaries. With ``m``
Radau steps per subinterval the march needs one affine map per *piece*, not per step: a
subinterval is cut into ``p`` pieces of ``q = m / p`` steps, ``p`` chosen so that every
response sample (default 1 degree) is a piece boundary, and a piece's maps are the products
of its steps' maps:

* open loop, input v held: ``x_{j+1} = Phi_j x_j + g_j + G_j v``;
* closed loop ``v = F_k x(t) + v2_k``: ``x_{j+1} = Phi^cl_j x_j + g^cl_j``, each step's closed
  loop from its open loop's stage-input maps (:func:`native_model.collocation.closed_loop_maps`:
  a 3 n_a system per step, no second solve of size 3N).

The steps are taken a batch of subintervals at a time (:data:`STEPS_PER_BATCH`), so the
memory is that of the piece maps (S p of them) however many steps a subinterval takes: the
march, the periodic solve and the saturated cycles then cost the same at any ``m``. Each
batch's stage systems are assembled straight from the model's linear combinations and solved
in place, transposed (:mod:`native_model.stage_systems`); the end-of-step maps, their closed
loop and their products stay transposed (``x_{k+1}^T = {x_k, 1, ...}^T Y_k``, one matrix
product per step and piece) until the pieces' maps are stored. The result is the Radau
solution at ``m`` steps per subinterval, sampled at the piece boundaries (the same numbers as
stepping, up to round-off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.assembly import LinkageModel
from native_model.collocation import RADAU_A, RADAU_A2, RADAU_C, solve_stage_systems, stage_states_transposed
from native_model.stage_systems import stage_system_columns, stage_systems

#: Radau steps per batch of stage systems (bounds the memory of the steps' systems and maps,
#: which stay in cache).
STEPS_PER_BATCH = 64


def subintervals_per_batch(m: int) -> int:
    """Gain subintervals per batch at `m` Radau steps each (whole subintervals, about
    :data:`STEPS_PER_BATCH` steps)."""
    return max(1, STEPS_PER_BATCH // m)


@dataclass(frozen=True)
class PieceMaps:
    """Maps of the ``S p`` pieces of one cycle (leading axis; ``p`` per gain subinterval).

    ``Phi`` (S p, 2N, 2N), ``g`` (S p, 2N), ``G`` (S p, 2N, n_a): the open loop with the input
    held; ``Phi_cl``, ``g_cl``: the closed loop (None without gains). ``h`` the length of a
    piece (s); ``steps_per_piece`` the Radau steps in each.
    """

    Phi: np.ndarray
    g: np.ndarray
    G: np.ndarray
    Phi_cl: np.ndarray | None
    g_cl: np.ndarray | None
    h: float
    pieces_per_subinterval: int
    steps_per_piece: int


def pieces_per_subinterval(S: int, m: int, samples_per_cycle: int) -> int | None:
    """Pieces ``p`` per subinterval whose boundaries are the `samples_per_cycle` samples of a
    cycle (``p = samples / S``, dividing the `m` steps), or None if the samples do not fall on
    step boundaries that way."""
    p, rest = divmod(samples_per_cycle, S)
    if rest or p < 1 or m % p:
        return None
    return p


def subinterval_maps(model: LinkageModel, S: int, m: int, p: int, omega: float,
                     Fy: np.ndarray | None = None, v2: np.ndarray | None = None, *,
                     damping: str, ratio: float | None) -> PieceMaps:
    """The piece maps of one cycle: `S` gain subintervals of `m` Radau steps, `p` pieces each.

    Parameters
    ----------
    omega : float
        Crank speed (rad/s).
    Fy, v2 : ndarray or None
        The held-gain law ``v = Fy[k] x + v2[k]`` of subinterval k, shapes (S, n_a, 2N) and
        (S, n_a); None: open loop only.
    damping, ratio : str, float or None
        Physical damping model and ratio (:func:`~native_model.assembly.assemble`).
    """
    q = m // p
    h = 2 * np.pi / omega / (S * m)
    N = model.n_dof
    n = 2 * N
    na = len(model.cfg.actuators)
    P = S * p
    Phi, c = np.empty((P, n, n)), np.empty((P, n, 1 + na))
    Phi_cl = g_cl = None
    if Fy is not None:
        Phi_cl, g_cl = np.empty((P, n, n)), np.empty((P, n))
    chunk = subintervals_per_batch(m)
    work = np.empty((chunk * m, 3 * N * (3 * N + stage_system_columns(N, na))))
    for k0 in range(0, S, chunk):
        k1 = min(S, k0 + chunk)
        steps = np.arange(k0 * m, k1 * m)
        Jt, Rt = stage_systems(model, omega * h * (steps[:, None] + RADAU_C[None, :]), omega, h,
                               damping, ratio, work)
        solve_stage_systems(Jt, Rt)
        Y = _end_maps(Rt, h)
        j = slice(k0 * p, k1 * p)
        held = np.concatenate([Y[:, :n + 1], _held_input(Y, n, na)], axis=1)
        Z = _composed(held.reshape((-1, q) + held.shape[1:]), n)
        Phi[j], c[j] = Z[:, :n].transpose(0, 2, 1), Z[:, n:].transpose(0, 2, 1)
        if Fy is not None:
            Z = _composed(_closed_end_maps(Rt, Y, Fy[k0:k1], v2[k0:k1], h, N).reshape((-1, q, n + 1, n)), n)
            Phi_cl[j], g_cl[j] = Z[:, :n].transpose(0, 2, 1), Z[:, n]
    return PieceMaps(Phi, c[..., 0], c[..., 1:], Phi_cl, g_cl, h * q, p, q)


def _end_maps(Xt: np.ndarray, h: float) -> np.ndarray:
    """The end-of-step state maps, transposed: ``Y`` (S, ncol, 2N) with ``x_{k+1}^T =
    {x_k, 1, u}^T Y_k`` (``u`` the stage inputs), from the solved stage systems ``Xt``
    (S, ncol, 3N): Radau IIA is stiffly accurate, the end state is the last stage's."""
    return stage_states_transposed(Xt, h, [2])[:, :, 0]


def _held_input(Y: np.ndarray, n: int, na: int) -> np.ndarray:
    """Rows of ``Y`` for an input held over the step (the same at every stage), (S, n_a, 2N)."""
    u = Y[:, n + 1:]
    return u[:, :na] + u[:, na:2 * na] + u[:, 2 * na:]


def _closed_end_maps(Xt, Y, Fy, v2, h: float, N: int) -> np.ndarray:
    """The end-of-step maps, transposed ((S, 2N + 1, 2N): ``x_{k+1}^T = {x_k, 1}^T Y^cl_k``),
    under ``v = Fy_k x(t) + v2_k`` at every stage (Woodbury, as
    :func:`native_model.collocation.closed_loop_maps`): the stage inputs ``u_i = Fy x_i + v2``
    with the stage states ``x_i = E_i {x, 1, u}`` solve ``(I - Fy U) u = Fy (E x + e) + v2``.
    ``Fy x_i`` is formed from the stage accelerations directly: ``Fy E_i = sum_j (h A_ij Fy_p +
    h^2 (A^2)_ij Fy_q) X_j`` plus the identity terms ``Fy_p + h c_i Fy_q`` (q' columns),
    ``Fy_q`` (q columns). `Fy` (k, n_a, 2N) and `v2` (k, n_a) are the gains of the k
    subintervals of the S steps (S / k steps each)."""
    S, ncol, _ = Xt.shape
    k, na = Fy.shape[:2]
    m, n = S // k, 2 * N
    Fp, Fq = np.swapaxes(Fy[:, :, :N], 1, 2), np.swapaxes(Fy[:, :, N:], 1, 2)      # (k, N, n_a)
    # (G^T)[(j, r), (i, a)] = h A_ij Fp[a, r] + h^2 (A^2)_ij Fq[a, r], per subinterval
    GT = (h * RADAU_A.T[None, :, None, :, None] * Fp[:, None, :, None, :]
          + h * h * RADAU_A2.T[None, :, None, :, None] * Fq[:, None, :, None, :]).reshape(k, 3 * N, 3 * na)
    ident = np.zeros((k, ncol, 3, na))
    ident[:, :N] = Fp[:, :, None, :] + h * RADAU_C[None, None, :, None] * Fq[:, :, None, :]
    ident[:, N:n] = Fq[:, :, None, :]
    FX = (Xt.reshape(k, m, ncol, 3 * N) @ GT[:, None]).reshape(S, ncol, 3 * na)   # Fy times each stage's maps
    FX += np.repeat(ident.reshape(k, ncol, 3 * na), m, axis=0)
    T = np.eye(3 * na) - np.swapaxes(FX[:, n + 1:], 1, 2)
    FE = np.swapaxes(FX[:, :n + 1], 1, 2).copy()       # (S, 3 n_a, 2N + 1)
    FE[:, :, n] += np.repeat(np.tile(v2, (1, 3)), m, axis=0)
    u = np.linalg.solve(T, FE)
    return Y[:, :n + 1] + np.swapaxes(u, 1, 2) @ Y[:, n + 1:]


def _composed(Y: np.ndarray, n: int) -> np.ndarray:
    """The transposed affine maps ``Y`` (P, q, n + k, n) of q consecutive steps (rows: the state,
    then k constant rows: load, held inputs) composed into one per group: (P, n + k, n), the
    first step applied first."""
    Z = Y[:, 0].copy()
    for k in range(1, Y.shape[1]):
        Z = Z @ Y[:, k, :n]
        Z[:, n:] += Y[:, k, n:]
    return Z
