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

The step maps are formed a batch of subintervals at a time (:data:`SUBINTERVAL_CHUNK`), so the
memory is that of the piece maps (S p of them) however many steps a subinterval takes: the
march, the periodic solve and the saturated cycles then cost the same at any ``m``. The result
is the Radau solution at ``m`` steps per subinterval, sampled at the piece boundaries (the same
numbers as stepping, up to round-off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.assembly import LinkageModel, assemble
from native_model.collocation import RADAU_C, closed_loop_maps, compose_steps, radau_maps

#: Gain subintervals per batch of step maps (bounds the memory of the steps' maps).
SUBINTERVAL_CHUNK = 16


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
                     Fy: np.ndarray | None = None, v2: np.ndarray | None = None,
                     damping: str | None = None, ratio: float | None = None) -> PieceMaps:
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
    for k0 in range(0, S, SUBINTERVAL_CHUNK):
        k1 = min(S, k0 + SUBINTERVAL_CHUNK)
        steps = np.arange(k0 * m, k1 * m)
        st = assemble(model, (omega * h * (steps[:, None] + RADAU_C[None, :])).ravel(), omega, damping, ratio)
        shp = (len(steps), 3)
        op = radau_maps(*(getattr(st, a).reshape(shp + (N, N)) for a in ("M", "C", "K")),
                        st.P.reshape(shp + (N,)), -st.D_a.reshape(shp + (N, na)), h)
        j = slice(k0 * p, k1 * p)
        grouped = (-1, q, n)
        Phi[j], c[j] = compose_steps(op.Phi.reshape(grouped + (n,)),
                                     np.concatenate([op.g[..., None], op.G], axis=2).reshape(grouped + (1 + na,)))
        if Fy is not None:
            cl = closed_loop_maps(op, np.repeat(Fy[k0:k1], m, axis=0), np.repeat(v2[k0:k1], m, axis=0),
                                  stages=False)
            Phi_cl[j], gc = compose_steps(cl.Phi.reshape(grouped + (n,)), cl.g.reshape(grouped + (1,)))
            g_cl[j] = gc[..., 0]
    return PieceMaps(Phi, c[..., 0], c[..., 1:], Phi_cl, g_cl, h * q, p, q)
