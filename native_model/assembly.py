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
are evaluated once per model (:func:`build_model`), and so is the :class:`Structure`: the
global matrices as linear combinations of constant sparse arrays with coefficients that are
functions of the crank angle through each link's angle, rate and acceleration
(:mod:`native_model.lincomb`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from native_model.element import EndMasses, PiezoCoupling, Segment, element_constants_many
from native_model.errors import InputError, NumericalError
from native_model.kinematics import FourBar
from native_model.lincomb import (
    ROTATION_PARTS,
    Lincomb,
    Pattern,
    RotatedBlock,
    RotatedSide,
    dense_lincomb,
    matrix_block_columns,
    matrix_lincomb,
    rotation_factors,
    side_block_columns,
)
from native_model.mesh import Mesh, build_mesh, parse_mesh_spec
from native_model.parameters import Config, beam_section, layer_faces, model_difference, patch_section

if TYPE_CHECKING:
    from native_model.output_operators import OutputOperators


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
    structure : Structure
        The system matrices as linear combinations of constant sparse matrices.
    outputs : OutputOperators
        The output operators (coupler midpoint, sensor voltages) of the mesh, kinematics and
        structure (:mod:`native_model.output_operators`), formed with the model (also with
        one derived from it by ``dataclasses.replace``).
    cache : dict
        Quantities derived from the model once and reused (e.g. :func:`modal_damping_series`).
    """

    cfg: Config
    mesh: Mesh
    fourbar: FourBar
    constants: tuple
    actuator_of: tuple
    sensor_of: tuple
    structure: "Structure"
    outputs: "OutputOperators" = field(init=False, compare=False, repr=False)
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        from native_model.output_operators import OutputOperators  # builds on this module
        object.__setattr__(self, "outputs", OutputOperators.of(self.mesh, self.fourbar, self.structure,
                                                               self.cfg.links.coupler.length))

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
    structure = build_structure(m, consts, a_of, s_of, len(cfg.actuators), len(cfg.sensors))
    model = LinkageModel(cfg, m, FourBar.from_config(cfg), tuple(consts), tuple(a_of),
                         tuple(s_of), structure)
    from native_model.geometric import with_setting  # geometric builds on this module
    return with_setting(model)


def check_model_of(model: LinkageModel, cfg: Config, mesh=None) -> None:
    """Refuse `model` as the model of `cfg` unless it was built from a configuration with the
    same model-defining part (:func:`~native_model.parameters.model_difference`: only the
    propagation settings may differ) and, if `mesh` is given, on that mesh.

    Raises
    ------
    InputError
        Naming the first differing key and both values (``model``), or the mesh (``mesh``).
    """
    diff = model_difference(model.cfg, cfg)
    if diff is not None:
        key, theirs, ours = diff
        raise InputError(f"built from another configuration: {key} differs ({theirs} in the model's, {ours} "
                         "in this one); pass the model of this configuration, or none", "model")
    if mesh is None:
        return
    other = mesh is not model.mesh if isinstance(mesh, Mesh) else str(parse_mesh_spec(mesh)) != model.mesh.spec
    if other:
        raise InputError(f"the model is on mesh {model.mesh.spec!r}, not {mesh!r}", "mesh")


def rotation(theta: np.ndarray, order: int = 0) -> np.ndarray:
    """R of eq. (16) (order 0) or its first/second derivative with respect to theta, (n, 6, 6)."""
    return np.einsum("ni,ijk->njk", rotation_factors(np.asarray(theta, float), order), ROTATION_PARTS)


def stiffness_damping_coefficient(model: LinkageModel, ratio: float) -> float:
    """beta of the ``stiffness`` model: ``beta = 2 zeta / omega_1``, omega_1 the first
    frozen natural frequency (rad/s) at crank angle 0 of the same mesh."""
    w1 = frozen_frequencies_rad(model, np.array([0.0]))[0, 0]
    return 2.0 * ratio / w1


#: Element-frame constants that rotate as matrices, one :class:`RotatedBlock` per link each.
MATRIX_BLOCKS = ("M", "M_spin", "G", "K")
#: Element-frame load vectors, one :class:`RotatedSide` per link each: ``P_x``, ``P_y``, and the
#: loads per unit ``dtheta^2`` and per unit ``-ddtheta`` with the frame-origin acceleration
#: of each element's first node (station ``s0``) folded in (``s0 P_x + P_cf``, ``s0 P_y + P_tan``).
LOAD_BLOCKS = ("P_x", "P_y", "P_cf", "P_tan")


@dataclass(frozen=True)
class StiffnessTerm:
    """An extra stiffness ``sum_e N_e(t) R^T KG_e R`` (per-element coefficient).

    Attributes
    ----------
    matrices : ndarray, shape (n_e, 6, 6)
        Constant element-frame matrices ``KG_e``, one per mesh element.
    coefficient : callable
        ``coefficient(motion) -> (n, n_e)``: each element's scalar at the angles of a
        :class:`RigidMotion`.
    """

    matrices: np.ndarray
    coefficient: object


@dataclass(frozen=True)
class RigidMotion:
    """The rigid motion at n crank angles that the coefficients depend on.

    ``crank_angle`` (n,), ``omega`` the crank speed (rad/s), ``links`` name -> LinkMotion,
    ``origin_acceleration`` name -> (n, 2) fixed-frame acceleration of the link's first node.
    """

    crank_angle: np.ndarray
    omega: float
    links: dict
    origin_acceleration: dict


@dataclass(frozen=True)
class Structure:
    """The system matrices of eq. (19) as linear combinations of constant sparse arrays.

    ``matrix`` holds the columns of every square term (blocks :data:`MATRIX_BLOCKS` per link,
    then the extra stiffness terms per element); ``load``, ``actuator`` and ``sensor_t``
    (``D_s^T``) the one-sided terms. Built once per mesh (:func:`build_structure`); the
    coefficients at any angles come from :meth:`coefficients`.
    """

    links: tuple
    matrix: Lincomb
    blocks: dict
    extra: tuple
    load: Lincomb
    load_blocks: dict
    actuator: Lincomb
    actuator_block: RotatedSide
    sensor_t: Lincomb
    sensor_block: RotatedSide
    element_links: tuple
    extra_terms: tuple

    def motion(self, fourbar: FourBar, crank_angle: np.ndarray, omega: float) -> RigidMotion:
        """The rigid motion of every link at `crank_angle` (rad) for crank speed `omega`."""
        th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
        links = fourbar.links(th1, omega)
        acc = {ln: fourbar.origin(ln, th1, omega).acceleration for ln in self.links}
        return RigidMotion(th1, float(omega), links, acc)

    def coefficients(self, mo: RigidMotion, beta: float = 0.0, stages_only: bool = False) -> dict:
        """Coefficients of ``M, C, K, K_structural`` (on :attr:`matrix`), ``P``, ``D_a``, ``D_s``
        (``stages_only``: of ``M, C, K, P, D_a``, what the time steps take).

        Per link (eq. 17, with ``R' = dtheta R_theta``, ``R'' = ddtheta R_theta +
        dtheta^2 R_theta_theta``): ``M = R^T M R``; ``C = R^T (2 dtheta G + beta K) R +
        2 R^T M R'``; ``K = R^T (K - dtheta^2 M_spin + ddtheta G) R + R^T M R'' +
        R^T (2 dtheta G + beta K) R'``; ``P = R^T Pbar`` with ``Pbar`` of
        :func:`native_model.element.local_matrices` (``a_x = a_x,o - s0 dtheta^2``,
        ``a_y = a_y,o + s0 ddtheta``: the frame origin of an element at station ``s0``).
        """
        n = mo.crank_angle.shape[0]
        th = np.stack([mo.links[ln].angle for ln in self.links], axis=1)
        w = np.stack([mo.links[ln].omega for ln in self.links], axis=1)
        al = np.stack([mo.links[ln].alpha for ln in self.links], axis=1)
        one = np.ones_like(th)
        b = self.blocks
        f = {}                                             # the rotation factors at th, shared
        out = {k: np.zeros((n, self.matrix.n_terms)) for k in ("M", "C", "K")}
        b["M"].coefficients(out["M"], one, th, known=f)
        b["G"].coefficients(out["C"], 2.0 * w, th, known=f)
        if beta != 0.0:                                    # (without stiffness damping: zero terms)
            b["K"].coefficients(out["C"], beta * one, th, known=f)
        b["M"].coefficients(out["C"], 2.0 * w, th, 0, 1, known=f)
        b["K"].coefficients(out["K"], one, th, known=f)
        b["M_spin"].coefficients(out["K"], -w * w, th, known=f)
        b["G"].coefficients(out["K"], al, th, known=f)
        b["M"].coefficients(out["K"], al, th, 0, 1, known=f)
        b["M"].coefficients(out["K"], w * w, th, 0, 2, known=f)
        b["G"].coefficients(out["K"], 2.0 * w * w, th, 0, 1, known=f)
        if beta != 0.0:
            b["K"].coefficients(out["K"], beta * w, th, 0, 1, known=f)
        if not stages_only:
            out["K_structural"] = np.zeros((n, self.matrix.n_terms))
            b["K"].coefficients(out["K_structural"], one, th, known=f)
        th_e = th[:, [self.links.index(ln) for ln in self.element_links]]
        for blk, term in zip(self.extra, self.extra_terms):
            blk.coefficients(out["K"], np.asarray(term.coefficient(mo), float), th_e)
        ao = np.stack([mo.origin_acceleration[ln] for ln in self.links], axis=1)   # (n, 3, 2)
        _, c, s = np.moveaxis(rotation_factors(th, 0, f), -1, 0)   # (1, cos, sin)
        ax_o = ao[..., 0] * c + ao[..., 1] * s
        ay_o = -ao[..., 0] * s + ao[..., 1] * c
        out["P"] = np.zeros((n, self.load.n_terms))
        lb = self.load_blocks
        lb["P_x"].coefficients(out["P"], -ax_o, th, known=f)
        lb["P_y"].coefficients(out["P"], -ay_o, th, known=f)
        lb["P_cf"].coefficients(out["P"], w * w, th, known=f)
        lb["P_tan"].coefficients(out["P"], -al, th, known=f)
        out["D_a"] = np.zeros((n, self.actuator.n_terms))
        self.actuator_block.coefficients(out["D_a"], one, th, known=f)
        if not stages_only:
            out["D_s"] = self.sensor_coefficients(th)
        return out

    def sensor_coefficients(self, theta: np.ndarray) -> np.ndarray:
        """Coefficients (n, n_terms) of ``D_s^T`` (on :attr:`sensor_t`) at the link angles
        `theta` (n, links): ``d_s R`` per element (eq. 18), no other motion enters."""
        out = np.zeros((theta.shape[0], self.sensor_t.n_terms))
        self.sensor_block.coefficients(out, np.ones_like(theta), theta)
        return out

    def sensor_matrices(self, mo: RigidMotion) -> np.ndarray:
        """``D_s`` (n, n_s, N) at the link angles of `mo`."""
        th = np.stack([mo.links[ln].angle for ln in self.links], axis=1)
        return self.sensor_dense(self.sensor_coefficients(th))

    def sensor_dense(self, coefficients: np.ndarray) -> np.ndarray:
        """``D_s`` (n, n_s, N) of the coefficients of :meth:`sensor_coefficients`."""
        return np.swapaxes(self.sensor_t.dense(coefficients), 1, 2)


def build_structure(mesh: Mesh, constants, actuator_of, sensor_of, n_actuators: int,
                    n_sensors: int, stiffness_terms: tuple = ()) -> Structure:
    """The constant arrays of every term of eq. (19) on `mesh` (see :class:`Structure`).

    Parameters
    ----------
    stiffness_terms : tuple of StiffnessTerm
        Extra stiffness terms ``sum_e N_e R^T KG_e R`` (e.g. geometric stiffness), added to
        ``K`` with one coefficient per element.
    """
    links = tuple(dict.fromkeys(el.link for el in mesh.elements))
    group = np.array([links.index(el.link) for el in mesh.elements])
    ed = mesh.element_dofs
    N, ne = mesh.n_dof, len(mesh.elements)
    pattern = Pattern.of_mesh(ed, N)
    trip, blocks, off = [], {}, 0
    for name in MATRIX_BLOCKS:
        mats = np.stack([getattr(c, name) for c in constants])
        blocks[name] = RotatedBlock(off, links)
        trip.append(matrix_block_columns(pattern, ed, mats, group, len(links), off))
        off += blocks[name].width
    extra = []
    for term in stiffness_terms:
        blk = RotatedBlock(off, tuple(el.link for el in mesh.elements))
        trip.append(matrix_block_columns(pattern, ed, np.asarray(term.matrices, float),
                                         np.arange(ne), ne, off))
        extra.append(blk)
        off += blk.width
    matrix = matrix_lincomb(pattern, trip, off)
    s0 = np.array([el.s0 for el in mesh.elements])
    vecs = {"P_x": [c.P_x for c in constants], "P_y": [c.P_y for c in constants],
            "P_cf": [s * c.P_x + c.P_cf for s, c in zip(s0, constants)],
            "P_tan": [s * c.P_y + c.P_tan for s, c in zip(s0, constants)]}
    trip, load_blocks, off = [], {}, 0
    zero = [np.zeros(1, int)] * ne
    for name in LOAD_BLOCKS:
        load_blocks[name] = RotatedSide(off, links)
        trip.append(side_block_columns(ed, vecs[name], zero, N, 1, group, off))
        off += load_blocks[name].width
    load = dense_lincomb((N, 1), trip, off)
    side = RotatedSide(0, links)
    act = dense_lincomb((N, n_actuators), [side_block_columns(
        ed, [c.d_a.T for c in constants], actuator_of, N, n_actuators, group, 0)], side.width)
    sens = dense_lincomb((N, n_sensors), [side_block_columns(
        ed, [c.d_s.T for c in constants], sensor_of, N, n_sensors, group, 0)], side.width)
    return Structure(links, matrix, blocks, tuple(extra), load, load_blocks, act, side, sens, side,
                     tuple(el.link for el in mesh.elements), tuple(stiffness_terms))


#: Physical damping models of :func:`assemble` (``model.damping``).
DAMPING_MODELS = ("none", "modal", "stiffness")


def check_damping(damping: str, ratio: float | None) -> None:
    """Refuse a damping model that is not one of :data:`DAMPING_MODELS`, or one without its
    ratio (every model but ``"none"`` needs one): :class:`InputError` naming it. The damping is
    a setting of each call, never taken from a model's configuration."""
    if damping not in DAMPING_MODELS:
        raise InputError(f"damping: expected none, modal or stiffness, got {damping!r}")
    if ratio is None and damping != "none":
        raise InputError(f"the {damping} damping model needs its damping ratio", "ratio")


def assemble(model: LinkageModel, crank_angle, omega: float, damping: str,
             ratio: float | None = None) -> System:
    """Assemble eq. (19) at crank angles (rad) for constant crank speed `omega` (rad/s).

    Evaluates the model's :class:`Structure` (a few sparse multiply-adds per angle). The speed,
    the damping model and its ratio are settings of the call, never the model's.

    Parameters
    ----------
    damping : {"none", "modal", "stiffness"}
        Physical damping model.
    ratio : float or None
        Its damping ratio (needed unless `damping` is ``"none"``).
    """
    check_damping(damping, ratio)
    st = model.structure
    beta = stiffness_damping_coefficient(model, ratio) if damping == "stiffness" else 0.0
    mo = st.motion(model.fourbar, crank_angle, omega)
    co = st.coefficients(mo, beta)
    M, C, K, Kst = (st.matrix.dense(co[k]) for k in ("M", "C", "K", "K_structural"))
    if damping == "modal":
        C = C + modal_damping_at(model, mo.crank_angle, co, ratio, M, Kst)
    sys_ = System(mo.crank_angle, float(omega), M, C, K, st.load.dense(co["P"])[..., 0],
                  st.actuator.dense(co["D_a"]), st.sensor_dense(co["D_s"]),
                  Kst, damping, model.dof_names)
    for name in ("M", "C", "K", "P"):
        if not np.all(np.isfinite(getattr(sys_, name))):
            raise NumericalError(f"assembled {name} has non-finite entries")
    return sys_


def modal_damping_at(model: LinkageModel, crank_angle: np.ndarray, co: dict, ratio: float,
                     M: np.ndarray | None = None, Kst: np.ndarray | None = None,
                     transposed: bool = False) -> np.ndarray:
    """The modal damping matrices (n, N, N) of `ratio` at `crank_angle`: from the model's
    Fourier series (:func:`modal_damping_series`), or where it has none by eigen-decomposition
    of ``M``, ``K_structural`` (formed from the coefficients `co` of
    :meth:`Structure.coefficients` unless given). ``transposed``: their transposes
    (``out[n, b, a] = C[n, a, b]``), from the series of the transposed coefficients."""
    series = modal_damping_series(model)
    if series is not None:
        if transposed:
            key = ("modal_damping_series_T", id(series))
            if key not in model.cache:
                model.cache[key] = (series, PeriodicSeries(
                    np.ascontiguousarray(np.swapaxes(series.coefficients, 1, 2)), series.error))
            series = model.cache[key][1]
        C = series(crank_angle)
        return C if ratio == 1.0 else ratio * C
    st = model.structure
    M = st.matrix.dense(co["M"]) if M is None else M
    Kst = st.matrix.dense(co["K_structural"]) if Kst is None else Kst
    C = modal_damping_matrix(M, Kst, ratio)
    return np.ascontiguousarray(np.swapaxes(C, 1, 2)) if transposed else C


def modal_damping_matrix(M: np.ndarray, K: np.ndarray, ratio: float) -> np.ndarray:
    """``M Phi diag(2 zeta omega_i) Phi^T M`` from the frozen modes (mass-normalised Phi).

    Gives every frozen mode the damping ratio `ratio` exactly (batched over axis 0). With
    ``M = L L^T`` and ``L^-1 K L^-T = U diag(omega^2) U^T``: ``M Phi = L U``.
    """
    L = np.linalg.cholesky(M)
    Linv = np.linalg.inv(L)
    A = Linv @ K @ np.swapaxes(Linv, 1, 2)
    w2, U = np.linalg.eigh(0.5 * (A + np.swapaxes(A, 1, 2)))
    w = np.sqrt(np.clip(w2, 0.0, None))
    LU = L @ U
    return (LU * (2.0 * ratio * w)[:, None, :]) @ np.swapaxes(LU, 1, 2)


#: Fourier harmonics of the first try of :func:`modal_damping_series` (doubled once if needed).
MODAL_DAMPING_HARMONICS = 48
#: Largest error of the modal damping series at the check angles (midway between samples),
#: relative to the largest entry: far below every time-discretisation error it enters
#: (>= 1e-6). Measured on the paper mesh: 4e-13 with 48 harmonics (1.3e-7 with 24).
MODAL_DAMPING_RTOL = 1e-10
#: Check angles of the series (midpoints of this many evenly spread sample intervals).
MODAL_DAMPING_CHECKS = 8


@dataclass(frozen=True)
class PeriodicSeries:
    """A real matrix function of the crank angle as a truncated Fourier series.

    ``coefficients`` (2H + 1, ...): ``f(theta) = a_0 + sum_h a_h cos(h theta) + b_h sin(h theta)``
    stacked as ``[a_0, a_1 .. a_H, b_1 .. b_H]``; ``error`` the measured largest error at the
    check angles relative to the largest entry.
    """

    coefficients: np.ndarray
    error: float

    @classmethod
    def interpolate(cls, samples: np.ndarray) -> tuple:
        """The trigonometric interpolant of ``samples`` (2H + 1, ...) at the angles
        ``2 pi j / (2H + 1)``: ``(coefficients, H)``."""
        n = samples.shape[0]
        c = np.fft.rfft(samples.reshape(n, -1), axis=0) / n       # (H + 1, m), odd n: no Nyquist term
        coef = np.concatenate([c[:1].real, 2.0 * c[1:].real, -2.0 * c[1:].imag], axis=0)
        return coef.reshape((n,) + samples.shape[1:]), (n - 1) // 2

    def __call__(self, theta) -> np.ndarray:
        """Values at the angles `theta` (rad), shape (n, ...)."""
        th = np.atleast_1d(np.asarray(theta, float))
        H = (self.coefficients.shape[0] - 1) // 2
        h = np.arange(1, H + 1)
        basis = np.concatenate([np.ones((th.size, 1)), np.cos(np.outer(th, h)), np.sin(np.outer(th, h))], axis=1)
        shape = self.coefficients.shape
        return (basis @ self.coefficients.reshape(shape[0], -1)).reshape((th.size,) + shape[1:])


def _modal_damping_at(model: LinkageModel, theta: np.ndarray) -> np.ndarray:
    """Modal damping matrix of unit ratio at `theta`, by eigen-decomposition (speed-independent)."""
    sys_ = assemble(model, theta, 0.0, damping="none")
    return modal_damping_matrix(sys_.M, sys_.K_structural, 1.0)


def modal_damping_series(model: LinkageModel) -> PeriodicSeries | None:
    """The modal damping matrix of unit ratio (:func:`modal_damping_matrix`; ``C`` is linear in
    the ratio) as a Fourier series in the crank angle, built once per model.

    ``M`` and ``K_structural`` are smooth periodic functions of the crank angle (they depend on
    the link angles only), and so is the matrix function ``2 M (M^-1 K)^(1/2)`` while ``K`` is
    positive definite: the series converges spectrally. It samples
    :data:`MODAL_DAMPING_HARMONICS` harmonics (2H + 1 eigen-decompositions), checks the series
    against the eigen-decomposition midway between samples and doubles ``H`` once if the error
    exceeds :data:`MODAL_DAMPING_RTOL`; returns None (direct eigen-decomposition at every angle)
    if it still does (e.g. a linkage with rigid-body modes, where the square root is not smooth).
    """
    # M and K_structural depend on the mesh, element constants and kinematics only (not on
    # extra stiffness terms such as the geometric stiffness): models that share them share it
    parts = (model.mesh, model.constants, model.fourbar)
    key = ("modal_damping_series",) + tuple(id(p) for p in parts)
    if key in model.cache:
        return model.cache[key][1]
    series = None
    for H in (MODAL_DAMPING_HARMONICS, 2 * MODAL_DAMPING_HARMONICS):
        n = 2 * H + 1
        coef, _ = PeriodicSeries.interpolate(_modal_damping_at(model, np.arange(n) * 2 * np.pi / n))
        check = (np.linspace(0, n, MODAL_DAMPING_CHECKS, endpoint=False).astype(int) + 0.5) * 2 * np.pi / n
        direct = _modal_damping_at(model, check)
        trial = PeriodicSeries(coef, 0.0)
        err = float(np.max(np.abs(trial(check) - direct)) / np.max(np.abs(direct)))
        if err <= MODAL_DAMPING_RTOL:
            series = PeriodicSeries(coef, err)
            break
    model.cache[key] = (parts, series)      # the parts are kept so that their ids stay unique
    return series


def frozen_frequencies_rad(model: LinkageModel, crank_angle) -> np.ndarray:
    """Frozen natural circular frequencies (rad/s), all modes, ascending, shape (n, N)."""
    sys_ = assemble(model, crank_angle, 0.0, damping="none")
    return np.stack([np.sqrt(np.clip(scipy.linalg.eigvalsh(K, M), 0, None))
                     for K, M in zip(sys_.K_structural, sys_.M)])

