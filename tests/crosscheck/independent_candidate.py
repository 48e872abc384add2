"""A candidate bundle from a second implementation path, for the verify tests.

It shares the element code and the rigid kinematics with flexlink and does everything else
its own way, as an outside implementation would:

* joint masses are not in the elements: they are added to the global mass matrix at the
  joint translations, with their rigid-acceleration load (a point mass in the fixed frame
  has no gyroscopic or stiffness part);
* its own DOF order (all X, then all Y, then all phi), stated in ``mesh.dof_names``;
* its own rotation matrices, scatter and modal damping;
* its complex eigenvalues from ``eig(-A^-1 B)``; its eigenvectors mass-normalised
  (``phi^H M phi = 1`` on the displacement part) unless told to use the bundle's stated
  normalisation before the controller design;
* the element stage given as terms (a global-mass code has no joint-mass term), no responses.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.linalg

from native_model.assembly import System, build_model, build_structure, element_inputs
from native_model.control import design
from native_model.element import EndMasses, element_constants_many, local_matrices
from native_model.modes import complex_modes
from native_model.parameters import Config
from native_model.terms import TERM_NAMES, element_terms, term_constants
from reference_bundle.files import quantity_entry
from reference_bundle.spec import SPECS


def own_order(names) -> np.ndarray:
    """This code's DOF order: all X, then all Y, then all phi (reference indices)."""
    kind = {"X": 0, "Y": 1, "phi": 2}
    return np.array(sorted(range(len(names)), key=lambda i: (kind[names[i].rsplit(".", 1)[1]], i)))


def _rotation(theta: float, dtheta: float, ddtheta: float):
    """The 6x6 element rotation and its first two time derivatives."""
    c, s = np.cos(theta), np.sin(theta)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 0.0]])
    r1 = np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])       # d r / d theta
    r2 = np.array([[-c, -s, 0.0], [s, -c, 0.0], [0.0, 0.0, 0.0]])       # d2 r / d theta2
    r[2, 2] = 1.0
    blk = lambda a: np.kron(np.eye(2), a)                               # noqa: E731
    return blk(r), blk(dtheta * r1), blk(ddtheta * r1 + dtheta**2 * r2)


def _modal_damping(M, K, zeta):
    w2, Phi = scipy.linalg.eigh(K, M)
    MP = M @ Phi
    return MP @ np.diag(2.0 * zeta * np.sqrt(w2)) @ MP.T


def without_joint_masses(cfg: Config):
    """flexlink's paper-mesh model with no joint mass in any element (this code's elements)."""
    model = build_model(cfg, "paper")
    inputs, _, _ = element_inputs(cfg, model.mesh)
    consts = element_constants_many([(L, s, EndMasses(), a, se) for L, s, _, a, se in inputs])
    return replace(model, constants=tuple(consts), structure=build_structure(
        model.mesh, consts, model.actuator_of, model.sensor_of, len(cfg.actuators),
        len(cfg.sensors)))


def assemble_global_masses(cfg: Config, angles, omega: float):
    """``M, C, K, P, D_a, D_s, K0`` (in this code's DOF order) at the crank angles, and the
    DOF names in that order."""
    model = without_joint_masses(cfg)
    consts, act_of, sen_of = model.constants, model.actuator_of, model.sensor_of
    names = model.dof_names
    order = own_order(names)
    where = np.empty(len(order) + 1, int)
    where[order], where[-1] = np.arange(len(order)), len(order)          # ref index -> own
    N, n_a, n_s = len(order), len(cfg.actuators), len(cfg.sensors)
    out = {k: [] for k in ("M", "C", "K", "P", "D_a", "D_s", "K0")}
    jm = cfg.joint_masses
    joints = (("A", jm.A_kg, "crank", cfg.links.crank.length),
              ("B", jm.B_kg, "coupler", cfg.links.coupler.length))
    for th1 in np.atleast_1d(angles):
        M, C, K, K0 = (np.zeros((N + 1, N + 1)) for _ in range(4))
        P, Da, Ds = np.zeros(N + 1), np.zeros((N + 1, n_a)), np.zeros((n_s, N + 1))
        for e, (el, const) in enumerate(zip(model.mesh.elements, consts)):
            fr = model.fourbar.frame(el.link, el.s0, np.array([th1]), omega)
            Mb, Cb, Kb, Pb = (a[0] for a in local_matrices(const, fr.theta, fr.dtheta, fr.ddtheta,
                                                            fr.ddX0, fr.ddY0))
            R, dR, ddR = _rotation(fr.theta[0], fr.dtheta[0], fr.ddtheta[0])
            d = where[model.mesh.element_dofs[e]]
            ix = np.ix_(d, d)
            M[ix] += R.T @ Mb @ R
            C[ix] += R.T @ Cb @ R + 2.0 * R.T @ Mb @ dR
            K[ix] += R.T @ Kb @ R + R.T @ Mb @ ddR + R.T @ Cb @ dR
            K0[ix] += R.T @ const.K @ R
            P[d] += R.T @ Pb
            Da[d[:, None], act_of[e][None, :]] += R.T @ const.d_a.T
            Ds[sen_of[e][:, None], d[None, :]] += const.d_s @ R
        for joint, m, link, s in joints:
            acc = model.fourbar.point(link, s, np.array([th1]), omega).acceleration[0]
            for k, comp in enumerate("XY"):
                i = where[names.index(f"{joint}.{comp}")]
                M[i, i] += m
                P[i] -= m * acc[k]
        cut = slice(0, N)
        M, K, K0 = M[cut, cut], K[cut, cut], K0[cut, cut]
        C = C[cut, cut] + _modal_damping(M, K0, cfg.model.damping_ratio)
        for k, v in zip(out, (M, C, K, P[cut], Da[cut], Ds[:, cut], K0)):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}, [names[i] for i in order]


def _mass_normalised(cm, M):
    """``cm`` with every right eigenvector scaled to ``phi^H M phi = 1`` (left ones so that
    ``a_r = 1`` still holds)."""
    N = M.shape[1]
    phi = cm.X[:, N:, :]
    s = 1.0 / np.sqrt(np.einsum("njr,njk,nkr->nr", np.conj(phi), M, phi).real)
    return replace(cm, X=cm.X * s[:, None, :], Xl=cm.Xl / s[:, None, :], Pi=cm.Pi / s[:, :, None],
                   w=cm.w / s, H=cm.H * s[:, None, :])


def independent_candidate(cfg: Config, ref_meta: dict, mass_normalised: bool = True,
                          element_terms_given=None) -> tuple[dict, dict]:
    """The candidate's JSON document and arrays for model `cfg`, stating ``ref_meta``'s
    parameters and settings.

    Parameters
    ----------
    cfg : Config
        The physics this code implements (may differ from the reference's parameters).
    ref_meta : dict
        The reference bundle's document (parameters, settings, quantity entries).
    mass_normalised : bool
        Design the controller on mass-normalised eigenvectors (this code's own choice)
        instead of the bundle's stated normalisation.
    element_terms_given : sequence of str or None
        The element terms this code exports; default every term but ``joint_mass``.
    """
    st = ref_meta["settings"]
    angles, omega = np.radians(st["crank_angles_deg"]), st["crank_speed_rad_s"]
    mats, names = assemble_global_masses(cfg, angles, omega)
    arrays = {f"assembly.{k}": mats[k] for k in ("M", "C", "K", "P", "D_a", "D_s")}
    w2 = np.array([scipy.linalg.eigvalsh(k0, m) for k0, m in zip(mats["K0"], mats["M"])])
    arrays["frozen_modes.frequencies_hz"] = np.sqrt(w2[:, :st["frozen_count"]]) / (2 * np.pi)
    sys_ = System(angles, omega, mats["M"], mats["C"], mats["K"], mats["P"], mats["D_a"],
                  mats["D_s"], mats["K0"], cfg.model.damping, tuple(names))
    cm = complex_modes(sys_, track=False)
    lam = np.linalg.eigvals(np.linalg.solve(cm.A, -cm.B))
    upper = [x[x.imag > 0] for x in lam]
    arrays["complex_modes.eigenvalues"] = np.array([x[np.argsort(np.abs(x))][: st["complex_pairs"]]
                                                    for x in upper])
    ctrl = design(_mass_normalised(cm, mats["M"]) if mass_normalised else cm,
                  st["controlled_modes"], st["target_damping_ratio"], st["reference_fraction"])
    arrays.update({"controller.F": ctrl.F, "controller.Fx": ctrl.Fx, "controller.v2": ctrl.v2,
                   "controller.achieved_damping": ctrl.achieved_damping})
    arrays.update(_element_stage(cfg, ref_meta, element_terms_given))
    meta = dict(ref_meta, flexlink_version="independent test implementation",
                mesh=dict(ref_meta["mesh"], dof_names=names),
                quantities={k: quantity_entry(SPECS[k], v) for k, v in arrays.items()})
    meta.pop("arrays_sha256", None)
    return meta, arrays


def _element_stage(cfg: Config, ref_meta: dict, given) -> dict:
    """The element terms of the reference elements at the stated motion state."""
    given = [t for t in TERM_NAMES if t != "joint_mass"] if given is None else list(given)
    model = build_model(cfg, "paper")
    consts = term_constants(model)
    es = ref_meta["settings"]["element_state"]
    rows = {}
    n_a, n_s = len(cfg.actuators), len(cfg.sensors)
    for info in es["elements"]:
        e = info["global_index"]
        el = model.mesh.elements[e]
        fr = model.fourbar.frame(el.link, el.s0, np.radians([es["crank_angle_deg"]]),
                                 es["crank_speed_rad_s"])
        state = (fr.theta, fr.dtheta, fr.ddtheta, fr.ddX0, fr.ddY0)
        da, ds = np.zeros((n_a, 6)), np.zeros((n_s, 6))
        da[model.actuator_of[e]] = model.constants[e].d_a
        ds[model.sensor_of[e]] = model.constants[e].d_s
        for k, v in (("motion_state", np.concatenate(state)), ("d_a", da), ("d_s", ds)):
            rows.setdefault(f"element.{k}", []).append(v)
        parts = element_terms(consts, e, state)
        for t in given:
            for k, mat in enumerate(("Mbar", "Cbar", "Kbar", "Pbar")):
                name = f"element.{mat}[{t}]"
                if name in SPECS:
                    rows.setdefault(name, []).append(parts[t][k][0])
    return {k: np.array(v) for k, v in rows.items()}
