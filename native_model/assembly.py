"""Element to global (eqs. 16-18) and assembly (eq. 19) of the linkage at given crank angles.

``M q'' + C q' + K q = P - D_a v_a``,  ``v_s = D_s q``  (eq. 19), ``q`` the elastic
nodal displacements in the fixed frame (DOF names and order: :mod:`native_model.mesh`).

Per element, ``delta = R q^e`` with the block rotation ``R`` of eq. (16) at the link angle;
``M^e = R^T Mbar R``, ``C^e = R^T Cbar R + 2 R^T Mbar R'``,
``K^e = R^T Kbar R + R^T Mbar R'' + R^T Cbar R'``, ``P^e = R^T Pbar``,
``d_a^e = R^T d_a^T``, ``d_s^e = d_s R`` (eq. 17-18). Physical damping of the
``stiffness`` model (``Cbar_d = beta * K_structural``) is added to ``Cbar`` in the element
frame before transforming, so it transforms like ``Cbar``. The ``modal`` model adds
``M Phi diag(2 zeta omega) Phi^T M`` from the frozen modes at the same crank angle.

Everything but the rigid-motion factors is constant per element: the element constants
are evaluated once per model (:func:`build_model`), the scatter operator once per mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse

from native_model.element import (
    EndMasses, PiezoCoupling, Segment, element_constants_many, local_matrices,
)
from native_model.errors import InputError, NumericalError
from native_model.kinematics import FourBar
from native_model.mesh import Mesh, build_mesh
from native_model.parameters import Config, beam_section, layer_faces, patch_section


@dataclass(frozen=True)
class LinkageModel:
    """A meshed linkage with its motion-independent element constants.

    Attributes
    ----------
    cfg : Config
    mesh : Mesh
    fourbar : FourBar
    constants : tuple
        Element constants, one per mesh element.
    actuator_of : tuple of ndarray
        Per element, the global actuator index of each row of its ``d_a``.
    sensor_of : tuple of ndarray
        Per element, the global sensor index of each row of its ``d_s``.
    scatter : Scatter
        The scatter of element blocks into global arrays.
    """

    cfg: Config
    mesh: Mesh
    fourbar: FourBar
    constants: tuple
    actuator_of: tuple
    sensor_of: tuple
    scatter: "Scatter"

    @property
    def n_dof(self) -> int:
        """Number of free elastic DOF."""
        return self.mesh.n_dof

    @property
    def dof_names(self) -> tuple:
        """Names of the DOF of ``q``, in order."""
        return self.mesh.dof_names


@dataclass(frozen=True)
class System:
    """The assembled system (eq. 19) at ``n`` crank angles; arrays carry a leading axis n.

    ``M, C, K`` (n, N, N); ``P`` (n, N); ``D_a`` (n, N, n_a); ``D_s`` (n, n_s, N);
    ``K_structural`` the frozen elastic stiffness (no rigid-motion terms), ``damping``
    the name of the physical damping model included in ``C`` and ``K``.
    """

    crank_angle: np.ndarray
    omega: float
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    P: np.ndarray
    D_a: np.ndarray
    D_s: np.ndarray
    K_structural: np.ndarray
    damping: str
    dof_names: tuple


def _element_inputs(cfg: Config, el, actuators, sensors):
    """Segments, piezo couplings and end masses of one element."""
    link = el.link
    segs = [Segment(0.0, el.length, *_sec(beam_section(cfg, link)))]
    acts, act_ids, sens, sens_ids = [], [], [], []
    for p in cfg.patches_on(link):
        a, b = max(p.start, el.s0), min(p.end, el.s1)
        if b - a <= 1e-12:
            continue
        x1, x2 = a - el.s0, b - el.s0
        segs.append(Segment(x1, x2, *_sec(patch_section(cfg, p))))
        y1, y2 = layer_faces(cfg, p)
        mat = cfg.patch_material(p)
        common = dict(x1=x1, x2=x2, e31=cfg.e31(mat), area=2.0 * p.width * p.layer_thickness,
                      thickness=p.layer_thickness, y_inner=y1, y_outer=y2, poling=p.poling)
        if p.kind == "actuator":
            acts.append(PiezoCoupling(**common, patch_length=p.length,
                                      permittivity=cfg.permittivity(mat)))
            act_ids.append(actuators.index(p))
        else:
            sens.append(PiezoCoupling(**common, patch_length=p.length,
                                      permittivity=cfg.sensor_permittivity()))
            sens_ids.append(sensors.index(p))
    jm = cfg.joint_masses
    masses = EndMasses()
    last = el.s1 >= cfg.links[link].length - 1e-12
    if last and link == "crank":
        masses = EndMasses(m_right=jm.A_kg, I_right=jm.A_inertia_kg_m2)
    elif last and link == "coupler":
        masses = EndMasses(m_right=jm.B_kg, I_right=jm.B_inertia_kg_m2)
    return segs, masses, acts, np.array(act_ids, int), sens, np.array(sens_ids, int)


def _sec(s):
    return (s.rhoA, s.rhoI, s.EA, s.EI)


@dataclass(frozen=True)
class Scatter:
    """The one scatter of element blocks into global arrays, built once per mesh.

    ``element_dofs`` (n_e, 6) holds global DOF indices; index ``n_dof`` is the ground slot
    of constrained DOF, dropped from the result.
    """

    n_dof: int
    matrix_op: scipy.sparse.csr_matrix
    vector_op: scipy.sparse.csr_matrix

    @classmethod
    def from_dofs(cls, element_dofs: np.ndarray, n_dof: int) -> Scatter:
        n1 = n_dof + 1
        ed = np.asarray(element_dofs)
        ne = ed.shape[0]
        rows = (ed[:, :, None] * n1 + ed[:, None, :]).ravel()
        S = scipy.sparse.csr_matrix((np.ones(ne * 36), (rows, np.arange(ne * 36))),
                                    shape=(n1 * n1, ne * 36))
        Sv = scipy.sparse.csr_matrix((np.ones(ne * 6), (ed.ravel(), np.arange(ne * 6))),
                                     shape=(n1, ne * 6))
        return cls(n_dof, S, Sv)

    def matrix(self, blocks: np.ndarray) -> np.ndarray:
        """Sum element blocks (n, n_e, 6, 6) into global matrices (n, N, N)."""
        n, n1 = blocks.shape[0], self.n_dof + 1
        flat = np.asarray(self.matrix_op @ blocks.reshape(n, -1).T).T
        return flat.reshape(n, n1, n1)[:, :-1, :-1]

    def vector(self, vecs: np.ndarray) -> np.ndarray:
        """Sum element vectors (n, n_e, 6) into global vectors (n, N)."""
        n = vecs.shape[0]
        return np.asarray(self.vector_op @ vecs.reshape(n, -1).T).T[:, :-1]


def element_inputs(cfg: Config, mesh: Mesh):
    """Per element the arguments of :func:`element_constants_many` and the global indices
    of its actuator and sensor rows: ``(inputs, actuator_of, sensor_of)``."""
    acts, sens = list(cfg.actuators), list(cfg.sensors)
    inputs, a_of, s_of = [], [], []
    for el in mesh.elements:
        segs, masses, ea, ai, es, si = _element_inputs(cfg, el, acts, sens)
        inputs.append((el.length, segs, masses, ea, es))
        a_of.append(ai)
        s_of.append(si)
    return inputs, a_of, s_of


def build_model(cfg: Config, mesh="paper") -> LinkageModel:
    """Mesh the linkage and evaluate every element's motion-independent constants."""
    m = mesh if isinstance(mesh, Mesh) else build_mesh(cfg, mesh)
    inputs, a_of, s_of = element_inputs(cfg, m)
    consts = element_constants_many(inputs)
    return LinkageModel(cfg, m, FourBar.from_config(cfg), tuple(consts), tuple(a_of),
                        tuple(s_of), Scatter.from_dofs(m.element_dofs, m.n_dof))


def rotation(theta: np.ndarray, order: int = 0) -> np.ndarray:
    """R of eq. (16) (order 0) or its first/second derivative with respect to theta."""
    c, s = np.cos(theta), np.sin(theta)
    n = theta.shape[0]
    R = np.zeros((n, 6, 6))
    blk = {0: ((c, s), (-s, c)), 1: ((-s, c), (-c, -s)), 2: ((-c, -s), (s, -c))}[order]
    for o in (0, 3):
        R[:, o, o], R[:, o, o + 1] = blk[0]
        R[:, o + 1, o], R[:, o + 1, o + 1] = blk[1]
        if order == 0:
            R[:, o + 2, o + 2] = 1.0
    return R


def stiffness_damping_coefficient(model: LinkageModel, ratio: float) -> float:
    """beta of the ``stiffness`` model: ``beta = 2 zeta / omega_1``, omega_1 the first
    frozen natural frequency (rad/s) at crank angle 0 of the same mesh."""
    w1 = frozen_frequencies_rad(model, np.array([0.0]))[0, 0]
    return 2.0 * ratio / w1


@dataclass(frozen=True)
class ElementBlocks:
    """Element matrices in the fixed frame (eq. 17-18), (n, n_e, 6, 6) and (n, n_e, 6);
    ``d_a``/``d_s`` per element, lists of (n, 6, n_a_local) / (n, n_s_local, 6)."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    K_structural: np.ndarray
    P: np.ndarray
    d_a: list
    d_s: list


def element_blocks(model: LinkageModel, crank_angle: np.ndarray, omega: float,
                   beta: float = 0.0) -> ElementBlocks:
    """The one element loop: local matrices at the rigid motion, transformed by eq. (17)-(18).

    ``beta`` adds stiffness-proportional damping ``beta * K`` to ``Cbar`` in the element
    frame (so it transforms like ``Cbar``).
    """
    th1 = crank_angle
    n, ne = th1.shape[0], len(model.mesh.elements)
    Me, Ce, Ke, Ks = (np.empty((n, ne, 6, 6)) for _ in range(4))
    Pe = np.empty((n, ne, 6))
    da, ds = [], []
    rot = {}
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        fr = model.fourbar.frame(el.link, el.s0, th1, omega)
        Mb, Cb, Kb, Pb = local_matrices(const, fr.theta, fr.dtheta, fr.ddtheta, fr.ddX0, fr.ddY0)
        if beta:
            Cb = Cb + beta * const.K
        if el.link not in rot:  # R depends only on the link angle: once per link
            d1 = rotation(fr.theta, 1)
            rot[el.link] = (rotation(fr.theta), d1 * fr.dtheta[:, None, None],
                            d1 * fr.ddtheta[:, None, None]
                            + rotation(fr.theta, 2) * (fr.dtheta**2)[:, None, None])
        R, dR, ddR = rot[el.link]
        Rt = np.swapaxes(R, 1, 2)
        Me[:, e] = Rt @ Mb @ R
        Ce[:, e] = Rt @ Cb @ R + 2.0 * Rt @ Mb @ dR
        Ke[:, e] = Rt @ Kb @ R + Rt @ Mb @ ddR + Rt @ Cb @ dR
        Ks[:, e] = Rt @ const.K @ R
        Pe[:, e] = np.einsum("nji,nj->ni", R, Pb)
        da.append(Rt @ const.d_a.T)
        ds.append(const.d_s @ R)
    return ElementBlocks(Me, Ce, Ke, Ks, Pe, da, ds)


def assemble(model: LinkageModel, crank_angle, omega: float, damping: str | None = None,
             ratio: float | None = None) -> System:
    """Assemble eq. (19) at crank angles (rad) for constant crank speed `omega` (rad/s).

    Parameters
    ----------
    damping : {"none", "modal", "stiffness"} or None
        Physical damping model; None takes ``cfg.model.damping``.
    ratio : float or None
        Damping ratio; None takes ``cfg.model.damping_ratio``.
    """
    cfg = model.cfg
    damping = cfg.model.damping if damping is None else damping
    ratio = cfg.model.damping_ratio if ratio is None else ratio
    if damping not in ("none", "modal", "stiffness"):
        raise InputError(f"damping: expected none, modal or stiffness, got {damping!r}")
    th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
    n, N = th1.shape[0], model.n_dof
    beta = stiffness_damping_coefficient(model, ratio) if damping == "stiffness" else 0.0
    eb = element_blocks(model, th1, omega, beta)
    Da = np.zeros((n, N + 1, len(cfg.actuators)))
    Ds = np.zeros((n, len(cfg.sensors), N + 1))
    for e, dofs in enumerate(model.mesh.element_dofs):
        if eb.d_a[e].shape[2]:
            Da[:, dofs[:, None], model.actuator_of[e][None, :]] += eb.d_a[e]
        if eb.d_s[e].shape[1]:
            Ds[:, model.sensor_of[e][:, None], dofs[None, :]] += eb.d_s[e]
    M, Kst = model.scatter.matrix(eb.M), model.scatter.matrix(eb.K_structural)
    C, K = model.scatter.matrix(eb.C), model.scatter.matrix(eb.K)
    if damping == "modal":
        C = C + modal_damping_matrix(M, Kst, ratio)
    sys_ = System(th1, float(omega), M, C, K, model.scatter.vector(eb.P), Da[:, :-1, :],
                  Ds[:, :, :-1], Kst, damping, model.dof_names)
    for name in ("M", "C", "K", "P"):
        if not np.all(np.isfinite(getattr(sys_, name))):
            raise NumericalError(f"assembled {name} has non-finite entries")
    return sys_


def modal_damping_matrix(M: np.ndarray, K: np.ndarray, ratio: float) -> np.ndarray:
    """``M Phi diag(2 zeta omega_i) Phi^T M`` from the frozen modes (mass-normalised Phi).

    Gives every frozen mode the damping ratio `ratio` exactly (batched over axis 0).
    """
    out = np.empty_like(M)
    for i in range(M.shape[0]):
        w2, Phi = scipy.linalg.eigh(K[i], M[i])
        w = np.sqrt(np.clip(w2, 0.0, None))
        MPhi = M[i] @ Phi
        out[i] = (MPhi * (2.0 * ratio * w)) @ MPhi.T
    return out


def frozen_frequencies_rad(model: LinkageModel, crank_angle) -> np.ndarray:
    """Frozen natural circular frequencies (rad/s), all modes, ascending, shape (n, N)."""
    sys_ = assemble(model, crank_angle, 0.0, damping="none")
    return np.stack([np.sqrt(np.clip(scipy.linalg.eigvalsh(K, M), 0, None))
                     for K, M in zip(sys_.K_structural, sys_.M)])


def point_displacement(model: LinkageModel, q: np.ndarray, link: str, s: float,
                       crank_angle) -> np.ndarray:
    """Elastic displacement (X, Y) of the point at station `s` of `link` (Hermite interpolation).

    ``q`` has shape (n, N) or (N,) for the same number n of crank angles (rigid link angle
    needed to rotate into the element frame). Returns shape (n, 2).
    """
    q = np.atleast_2d(q)
    th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
    el, x = model.mesh.element_at(link, s)
    e = model.mesh.elements.index(el)
    dofs = model.mesh.element_dofs[e]
    qe = np.concatenate([q, np.zeros((q.shape[0], 1))], axis=1)[:, dofs]
    theta = model.fourbar.links(th1, 0.0)[link].angle
    R = rotation(theta)
    d = np.einsum("nij,nj->ni", R, qe)
    xi, L = x / el.length, el.length
    U = (1 - xi) * d[:, 0] + xi * d[:, 3]
    h1, h2 = 1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3)
    h3, h4 = 3 * xi**2 - 2 * xi**3, L * (-xi**2 + xi**3)
    V = h1 * d[:, 1] + h2 * d[:, 2] + h3 * d[:, 4] + h4 * d[:, 5]
    c, sn = np.cos(theta), np.sin(theta)
    return np.stack([c * U - sn * V, sn * U + c * V], axis=1)
