"""Angle-dependent sparse operators as linear combinations of constant ones (``LincombOperator``).

An element-frame quantity ``A_e`` enters the fixed frame as ``R^(a)T A_e R^(b)`` with the block
rotation ``R`` of eq. (16) at the link angle ``theta`` (or one of its theta-derivatives,
order ``a``, ``b`` = 0, 1, 2). ``R`` is affine in ``(cos theta, sin theta)``:

    R^(a)(theta) = sum_i f^(a)_i(theta) R_i,    R_0 = rotation DOF, R_c, R_s constant,
    f^(0) = (1, cos, sin),  f^(1) = (0, -sin, cos),  f^(2) = (0, -cos, -sin),

so ``R^(a)T A_e R^(b) = sum_ij f^(a)_i f^(b)_j (R_i^T A_e R_j)``: nine constant matrices per
element, weighted by products of ``1, cos, sin`` (i.e. the ``cos^2``, ``sin^2``,
``sin cos`` terms of a rotated matrix). Summed over a *group* of elements that share the same
scalar coefficient (a link, or one element), and scattered into the global pattern, these are
the constant columns of a :class:`Lincomb`. A term ``g(t) R^(a)T A R^(b)`` of the model then
contributes the coefficients ``g f^(a)_i f^(b)_j`` on its block's columns: assembly at any set
of angles is one sparse-times-dense product.

Vectors and rectangular arrays (load, actuator and sensor matrices) rotate from one side only:
``R^(a)T X_e = sum_i f^(a)_i R_i^T X_e``, three constant columns per group.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

#: ``R_0, R_c, R_s`` with ``R(theta) = R_0 + cos(theta) R_c + sin(theta) R_s`` (eq. 16).
ROTATION_PARTS = np.zeros((3, 6, 6))
ROTATION_PARTS[0, 2, 2] = ROTATION_PARTS[0, 5, 5] = 1.0
for _o in (0, 3):
    ROTATION_PARTS[1, _o, _o] = ROTATION_PARTS[1, _o + 1, _o + 1] = 1.0
    ROTATION_PARTS[2, _o, _o + 1], ROTATION_PARTS[2, _o + 1, _o] = 1.0, -1.0


def rotation_factors(theta: np.ndarray, order: int, known: dict | None = None) -> np.ndarray:
    """``f^(order)(theta)`` of the module docstring, shape ``theta.shape + (3,)``; `known`
    (order -> factors) keeps those already formed at the same `theta` (the terms of one
    assembly share them)."""
    if known is not None and order in known:
        return known[order]
    c, s = np.cos(theta), np.sin(theta)
    one, zero = np.ones_like(c), np.zeros_like(c)
    parts = {0: (one, c, s), 1: (zero, -s, c), 2: (zero, -c, -s)}[order]
    f = np.stack(parts, axis=-1)
    if known is not None:
        known[order] = f
    return f


@dataclass(frozen=True)
class Lincomb:
    """``A(mu) = sum_j c_j(mu) A_j``: constant sparse arrays on one CSR pattern.

    Attributes
    ----------
    shape : tuple
        Shape of each ``A_j``.
    indptr, indices : ndarray
        The common CSR pattern (rows sorted, columns sorted within a row).
    basis : scipy.sparse.csr_matrix, shape (nnz, n_terms)
        Column j holds the pattern values of ``A_j``.
    """

    shape: tuple
    indptr: np.ndarray
    indices: np.ndarray
    basis: scipy.sparse.csr_matrix

    @property
    def n_terms(self) -> int:
        """Number of constant arrays ``A_j``."""
        return self.basis.shape[1]

    def values(self, coeffs: np.ndarray) -> np.ndarray:
        """Pattern values ``(n, nnz)`` for coefficients ``(n, n_terms)``."""
        return np.asarray(self.basis @ np.asarray(coeffs).T).T

    def dense(self, coeffs: np.ndarray) -> np.ndarray:
        """Dense arrays ``(n,) + shape`` for coefficients ``(n, n_terms)``."""
        vals = self.values(coeffs)
        n = vals.shape[0]
        out = np.zeros((n, self.shape[0] * self.shape[1]))
        rows = np.repeat(np.arange(self.shape[0]), np.diff(self.indptr))
        out[:, rows * self.shape[1] + self.indices] = vals
        return out.reshape((n,) + tuple(self.shape))


@dataclass(frozen=True)
class Pattern:
    """The global sparsity pattern of a mesh's element blocks (free DOF only)."""

    n_dof: int
    keys: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray

    @classmethod
    def of_mesh(cls, element_dofs: np.ndarray, n_dof: int) -> Pattern:
        """All ``(i, j)`` pairs of DOF sharing an element; index ``n_dof`` is the ground slot."""
        ed = np.asarray(element_dofs)
        r = np.repeat(ed, 6, axis=1).ravel()
        c = np.tile(ed, (1, 6)).ravel()
        free = (r < n_dof) & (c < n_dof)
        keys = np.unique(r[free] * n_dof + c[free])
        rows, cols = keys // n_dof, keys % n_dof
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_dof))])
        return cls(n_dof, keys, indptr, cols)

    def position(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Pattern position of global entries ``(rows, cols)`` (all free)."""
        return np.searchsorted(self.keys, rows * self.n_dof + cols)


@dataclass(frozen=True)
class RotatedBlock:
    """The constant columns ``G[g, i, j] = sum_{e in g} scatter(R_i^T A_e R_j)`` of a matrix term.

    Column ``offset + 9 g + 3 i + j`` of the owning :class:`Lincomb`. ``link_of_group`` names
    the link whose angle rotates group g.
    """

    offset: int
    link_of_group: tuple

    @property
    def width(self) -> int:
        """Number of basis columns."""
        return 9 * len(self.link_of_group)

    def coefficients(self, out: np.ndarray, scalar: np.ndarray, theta: np.ndarray,
                     a: int = 0, b: int = 0, known: dict | None = None) -> None:
        """Add the coefficients of ``sum_g scalar_g R^(a)T A_g R^(b)`` into `out` (n, n_terms).

        ``scalar`` and ``theta`` (n, n_groups): each group's scalar and its link angle;
        `known`: the rotation factors at `theta` already formed (:func:`rotation_factors`).
        """
        fa, fb = rotation_factors(theta, a, known), rotation_factors(theta, b, known)
        c = scalar[:, :, None, None] * fa[:, :, :, None] * fb[:, :, None, :]
        out[:, self.offset:self.offset + self.width] += c.reshape(c.shape[0], -1)


@dataclass(frozen=True)
class RotatedSide:
    """Constant columns ``sum_{e in g} scatter(R_i^T X_e)`` of a one-sided (vector) term,
    column ``offset + 3 g + i``."""

    offset: int
    link_of_group: tuple

    @property
    def width(self) -> int:
        """Number of basis columns."""
        return 3 * len(self.link_of_group)

    def coefficients(self, out: np.ndarray, scalar: np.ndarray, theta: np.ndarray,
                     a: int = 0, known: dict | None = None) -> None:
        """Add the coefficients of ``sum_g scalar_g R^(a)T X_g`` into `out` (n, n_terms)
        (`known` as :meth:`RotatedBlock.coefficients`)."""
        c = scalar[:, :, None] * rotation_factors(theta, a, known)
        out[:, self.offset:self.offset + self.width] += c.reshape(c.shape[0], -1)


def matrix_block_columns(pattern: Pattern, element_dofs: np.ndarray, mats: np.ndarray,
                         group: np.ndarray, n_groups: int, offset: int):
    """COO triplets ``(pattern position, column, value)`` of a :class:`RotatedBlock`.

    ``mats`` (n_e, 6, 6) element-frame matrices; ``group`` (n_e,) the group of each element.
    """
    P = ROTATION_PARTS
    # R_i^T A_e R_j by two products (each R_i a signed partial permutation: exact)
    blocks = (P.transpose(0, 2, 1)[None, :, None] @ np.asarray(mats, float)[:, None, None]) @ P[None, None]
    ed = np.asarray(element_dofs)
    r = np.broadcast_to(ed[:, None, None, :, None], blocks.shape)
    c = np.broadcast_to(ed[:, None, None, None, :], blocks.shape)
    col = offset + 9 * np.asarray(group)[:, None, None, None, None] + \
        3 * np.arange(3)[None, :, None, None, None] + np.arange(3)[None, None, :, None, None]
    col = np.broadcast_to(col, blocks.shape)
    keep = (r < pattern.n_dof) & (c < pattern.n_dof) & (blocks != 0.0)
    return pattern.position(r[keep], c[keep]), col[keep], blocks[keep]


def side_block_columns(element_dofs: np.ndarray, arrays: list, targets: list, n_rows: int,
                       n_cols: int, group: np.ndarray, offset: int):
    """COO triplets ``(flat index row * n_cols + col, column, value)`` of a :class:`RotatedSide`.

    ``arrays[e]`` (6, m_e) element-frame arrays, ``targets[e]`` (m_e,) their global columns.
    """
    widths = [np.asarray(X).size // 6 for X in arrays]
    m = max(widths, default=0)
    ne = len(widths)
    X = np.zeros((ne, 6, m))                                  # the arrays padded to m columns
    tgt = np.zeros((ne, m), int)
    for e, (A, t) in enumerate(zip(arrays, targets)):
        X[e, :, :widths[e]] = np.asarray(A, float).reshape(6, -1)
        tgt[e, :widths[e]] = t
    B = np.einsum("iba,ebm->eiam", ROTATION_PARTS, X)         # R_i^T X_e  (n_e, 3, 6, m)
    r = np.broadcast_to(np.asarray(element_dofs)[:ne, None, :, None], B.shape)
    t = np.broadcast_to(tgt[:, None, None, :], B.shape)
    j = np.broadcast_to(offset + 3 * np.asarray(group)[:ne, None, None, None]
                        + np.arange(3)[None, :, None, None], B.shape)
    keep = (r < n_rows) & (B != 0.0) & (np.arange(m) < np.array(widths)[:, None])[:, None, None, :]
    return r[keep] * n_cols + t[keep], j[keep], B[keep]


def matrix_lincomb(pattern: Pattern, triplets: list, n_terms: int) -> Lincomb:
    """A square :class:`Lincomb` on `pattern` from COO triplets of its blocks."""
    p = np.concatenate([t[0] for t in triplets])
    c = np.concatenate([t[1] for t in triplets])
    v = np.concatenate([t[2] for t in triplets])
    basis = scipy.sparse.csr_matrix((v, (p, c)), shape=(len(pattern.keys), n_terms))
    N = pattern.n_dof
    return Lincomb((N, N), pattern.indptr, pattern.indices, basis)


def dense_lincomb(shape: tuple, triplets: list, n_terms: int) -> Lincomb:
    """A :class:`Lincomb` with a full pattern (small rectangular arrays: loads, actuators)."""
    n_rows, n_cols = shape
    p = np.concatenate([t[0] for t in triplets])
    c = np.concatenate([t[1] for t in triplets])
    v = np.concatenate([t[2] for t in triplets])
    basis = scipy.sparse.csr_matrix((v, (p, c)), shape=(n_rows * n_cols, n_terms))
    indptr = np.arange(n_rows + 1) * n_cols
    indices = np.tile(np.arange(n_cols), n_rows)
    return Lincomb((n_rows, n_cols), indptr, indices, basis)
