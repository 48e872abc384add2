"""The Radau stage systems of a batch of steps assembled straight from the model's linear
combinations (:mod:`native_model.lincomb`), transposed as LAPACK takes them.

A step's stage system ``J a = R`` (:mod:`native_model.collocation`) has the blocks
``J_ij = delta_ij M_i + h A_ij C_i + h^2 (A^2)_ij K_i`` and the right-hand-side columns
``-(C_i + h c_i K_i)`` (of ``q'``), ``-K_i`` (of ``q``), ``F_i`` and the stage inputs ``B_i``.
``M``, ``C``, ``K`` are linear combinations of constant sparse arrays with angle-dependent
coefficients: their values on the sparse pattern at every stage come from one matrix product
with the constant arrays, the 15 sparse blocks of a step are combinations of them, and one
scatter per step puts them into ``J^T`` and ``R^T`` (C order: ``J``, ``R`` in Fortran order),
with no dense ``M``, ``C``, ``K`` formed. The dense modal damping (a Fourier series in the
angle, of the transposed matrices) is written over its blocks first. The numbers are those of
assembling ``M``, ``C``, ``K`` (:func:`native_model.assembly.assemble`) and forming the blocks
from them, up to round-off (the tests compare).
"""

from __future__ import annotations

import numpy as np

from native_model.assembly import (
    LinkageModel,
    check_damping,
    modal_damping_at,
    modal_damping_series,
    stiffness_damping_coefficient,
)
from native_model.collocation import (
    MAPS_CHUNK,
    RADAU_C,
    StepMaps,
    solve_stage_systems,
    stage_blocks,
    stage_state_maps,
    step_maps,
)
from native_model.errors import NumericalError


def stage_system_columns(N: int, n_a: int) -> int:
    """Right-hand-side columns of a stage system: ``x = {q', q}``, the load, the stage inputs."""
    return 2 * N + 1 + 3 * n_a


def _layout(model: LinkageModel) -> tuple:
    """``(basis, positions)``, formed once per structure: the constant arrays' pattern values as
    a dense (n_terms, nnz) matrix (one matrix product gives every block's values: the sparse
    product costs more per step at this size), and the flat positions (15 nnz,) in a step's
    ``[J^T | R^T]`` buffer of the pattern entries of the nine ``J`` blocks (i, j) and the six
    sparse right-hand-side blocks (q' and q columns of each stage)."""
    lc = model.structure.matrix
    key = ("stage_system_layout", id(lc))
    if key not in model.cache:
        N = model.n_dof
        n3 = 3 * N
        r = np.repeat(np.arange(N), np.diff(lc.indptr))    # entry (r, c) of an N x N block
        c = np.asarray(lc.indices)
        J = [(j * N + c) * n3 + i * N + r for i in range(3) for j in range(3)]      # Jt[(j, c), (i, r)]
        R = [n3 * n3 + (part * N + c) * n3 + i * N + r for part in (0, 1) for i in range(3)]   # Rt[col, (i, r)]
        model.cache[key] = (lc, (np.ascontiguousarray(lc.basis.toarray().T), np.concatenate(J + R)))
    return model.cache[key][1]                              # the lincomb is kept so that its id stays unique


def _block_weights(h: float) -> np.ndarray:
    """``W`` (15, 3, 3): the 15 sparse blocks of a step (the nine ``J_ij``, then the q' and q
    columns of each stage) as combinations ``sum_(i, t) W[b, i, t] {M, C, K}_i[t]`` of the
    stage matrices: :func:`~native_model.collocation.stage_blocks` of unit inputs."""
    unit = np.eye(9).reshape(9, 3, 3)                      # input k = (stage i, matrix t)
    J, L = stage_blocks(unit[:, :, 0][None].transpose(0, 2, 1), unit[:, :, 1][None].transpose(0, 2, 1),
                        unit[:, :, 2][None].transpose(0, 2, 1), h)
    return np.concatenate([J.reshape(9, 9), L.transpose(0, 2, 1, 3).reshape(6, 9)]).reshape(15, 3, 3)


def stage_systems(model: LinkageModel, angles: np.ndarray, omega: float, h: float,
                  damping: str, ratio: float | None, work: np.ndarray | None = None) -> tuple:
    """``(Jt, Rt)``: the transposed stage matrices (S, 3N, 3N) and right-hand sides
    (S, ncol, 3N) of the steps whose stage crank angles are `angles` (S, 3), step `h`.

    Parameters
    ----------
    omega : float
        Crank speed (rad/s).
    damping, ratio : str, float or None
        Physical damping model and ratio (:func:`~native_model.assembly.assemble`: settings of
        the call; the ratio may be None only without damping).
    work : ndarray or None
        A buffer of at least (S, 3N (3N + ncol)) to build them in (reused from batch to batch:
        fresh memory costs a page fault per page written).
    """
    check_damping(damping, ratio)
    st = model.structure
    S = angles.shape[0]
    N = model.n_dof
    n3 = 3 * N
    na = st.actuator.shape[1]
    ncol = stage_system_columns(N, na)
    beta = stiffness_damping_coefficient(model, ratio) if damping == "stiffness" else 0.0
    mo = st.motion(model.fourbar, angles.ravel(), omega)
    # (the modal damping without a series is formed from M and K_structural)
    co = st.coefficients(mo, beta, stages_only=damping != "modal" or modal_damping_series(model) is not None)
    nt = st.matrix.n_terms
    if not all(np.all(np.isfinite(co[k])) for k in ("M", "C", "K", "P", "D_a")):
        raise NumericalError("assembled stage matrices have non-finite entries")
    # pattern values of M, C, K at every stage (one product with the constant arrays, rows
    # (stage i, matrix t, step)), then of the 15 sparse blocks (one product with their weights)
    basis, pos = _layout(model)
    W = _block_weights(h)
    mck = np.stack([co["M"], co["C"], co["K"]], axis=0).reshape(3, S, 3, nt).transpose(2, 0, 1, 3)
    vals = (W.reshape(15, 9) @ (mck.reshape(9 * S, nt) @ basis).reshape(9, -1)).reshape(15, S, -1)
    buf = np.empty((S, n3 * (n3 + ncol))) if work is None else work[:S]
    Jt = buf[:, :n3 * n3].reshape(S, n3, n3)
    Rt = buf[:, n3 * n3:].reshape(S, ncol, n3)
    R5 = Rt.reshape(S, ncol, 3, N)                            # R5[s, col, i, a] = R[s, (i, a), col]
    if damping == "modal":                                    # dense: written over all of J and the q' columns
        CmT = modal_damping_at(model, mo.crank_angle, co, 1.0, transposed=True).reshape(S, 3, N, N)
        wc = ratio * W[:, :, 1]                               # the weights of C_i (ratio 1 above)
        i = np.arange(3)
        fJ = wc[:9].reshape(3, 3, 3)[i, :, i].T               # fJ[j, i]: of C_i in J_ij
        CbT = CmT.transpose(0, 2, 1, 3)                       # CbT[s, b, i, a] = C_i[s, a, b]
        np.multiply(CbT[:, None], fJ[None, :, None, :, None], out=Jt.reshape(S, 3, N, 3, N))
        np.multiply(CbT, wc[9 + i, i][None, None, :, None], out=R5[:, :N])
        R5[:, N:] = 0.0
        for s in range(S):                                    # (a flat index per step: the fastest scatter)
            row = buf[s]
            row[pos] += vals[:, s].ravel()
    else:
        buf.fill(0.0)
        for s in range(S):
            buf[s, pos] = vals[:, s].ravel()
    R5[:, 2 * N] = st.load.dense(co["P"])[..., 0].reshape(S, 3, N)
    Ba = st.actuator.dense(co["D_a"]).reshape(S, 3, N, na)
    for i in range(3):                                        # the input of each stage alone: B = -D_a
        R5[:, 2 * N + 1 + i * na: 2 * N + 1 + (i + 1) * na, i] = -Ba[:, i].transpose(0, 2, 1)
    return Jt, Rt


def model_step_maps(model: LinkageModel, n_steps: int, omega: float, damping: str,
                    ratio: float | None) -> StepMaps:
    """The Radau step maps (:func:`native_model.collocation.radau_maps`, with the stage maps and
    the stage-input maps) of `n_steps` equal steps over one crank cycle at crank speed `omega`
    and the damping model `damping` of `ratio`, from the stage systems assembled straight from
    the model, a batch of steps at a time."""
    h = 2 * np.pi / omega / n_steps
    N = model.n_dof
    na = model.structure.actuator.shape[1]
    ncol = stage_system_columns(N, na)
    maps = np.empty((n_steps, 3, 2 * N, ncol))
    work = np.empty((min(n_steps, MAPS_CHUNK), 3 * N * (3 * N + ncol)))
    for s0 in range(0, n_steps, MAPS_CHUNK):
        steps = np.arange(s0, min(n_steps, s0 + MAPS_CHUNK))
        Jt, Rt = stage_systems(model, omega * h * (steps[:, None] + RADAU_C[None, :]), omega, h,
                               damping, ratio, work)
        solve_stage_systems(Jt, Rt)
        stage_state_maps(Rt, h, maps[s0:s0 + len(steps)])
    return step_maps(maps, na)
