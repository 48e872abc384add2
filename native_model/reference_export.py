"""The paper example's reference bundle, computed by this model (``flexlink export-reference``).

Every stage of the model at stated states (:data:`reference_bundle.spec.STAGES`):
:func:`compute_bundle` returns the bundle's JSON document and its arrays, and
:func:`reference_bundle.files.bundle_files` turns them into the two files. The format and
its tolerances are :mod:`reference_bundle.spec`; the layout for implementers is
``docs/reference_bundle.md``.
"""

from __future__ import annotations

import importlib.metadata

import numpy as np

from native_model import assembly as _assembly
from native_model import control as _control
from native_model import element as _element
from native_model import kinematics as _kinematics
from native_model import mesh as _mesh
from native_model import modes as _modes
from native_model import simulation as _simulation
from native_model.assembly import LinkageModel, assemble, build_model
from native_model.control import design
from native_model.element import PiezoCoupling, local_matrices
from native_model.errors import InputError
from native_model.modes import complex_modes, frozen_modes
from native_model.parameters import Config
from native_model.simulation import (
    Propagation,
    precompute,
    steady_state,
)
from native_model.terms import assembled_terms, element_terms, term_constants
from reference_bundle.files import quantity_entry
from reference_bundle.spec import FORMAT_NAME, FORMAT_VERSION, QUANTITIES, TERMS_OF, term_name

#: Crank angles of the assembly, mode and controller stages: every 30 deg samples the
#: whole cycle (the first mode moves by ~25% over it) while keeping the bundle small.
REFERENCE_ANGLES_DEG = tuple(float(a) for a in range(0, 360, 30))
#: Crank angle of the element stage's motion state: away from 0 so that every rigid-motion
#: term (link angles, speeds, accelerations) is non-zero and of generic sign.
ELEMENT_STATE_ANGLE_DEG = 30.0
#: Frozen natural frequencies per angle: the first 10 reach beyond the retained modes.
FROZEN_COUNT = 10
#: Subintervals per cycle of the response stage (the paper's and the parameter file's).
RESPONSE_SUBINTERVALS = 360

#: Response conventions (no module docstring says them all in one place).
RESPONSE_CONVENTION = (
    "The cycle T = 2 pi / omega is cut into S subintervals; subinterval k spans boundaries k..k+1 "
    "(crank angles k 2 pi / S) and has constant matrices evaluated at its mid-angle "
    "(k + 1/2) 2 pi / S. The piecewise-constant system A x' + B x = Q + D v_a is propagated "
    "exactly (matrix exponential), full physical state x = {q', q}, no modal truncation. "
    "Steady state: x0 = (I - Phi)^-1 x_p from the one-cycle monodromy Phi. Controlled: "
    "v_a = Fx_k x + v2_k applied continuously on subinterval k (gains designed at the "
    "mid-angles, modes tracked by MAC from the first subinterval), unsaturated (the "
    "actuator limit is not applied). Outputs at the S+1 boundaries (last = first): coupler "
    "midpoint by the element's Hermite interpolation rotated by the rigid coupler angle at "
    "the boundary; sensor voltages D_s(boundary angle) q; actuator voltages Fx_k x_k + v2_k "
    "(boundary S uses subinterval 0's gains).")

CONTROLLER_CONVENTION = (
    "At each reference angle: complex modes ordered by |lambda| (positive-imaginary member "
    "of each pair first), the first n_c pairs controlled. Eigenvector normalisation: each "
    "right eigenvector's displacement part (the last N entries of chi) has unit Euclidean "
    "norm and its largest-modulus displacement entry is real positive; left eigenvectors "
    "scaled so a_r = chi'_r^T A chi_r = 1. Fx = F W_c (W_c rows chi'_r^T A / a_r, real), v2 "
    "and the achieved damping do not depend on each eigenvector's phase, but they do depend "
    "on the eigenvectors' relative scale, because the least-squares pole shift and "
    "feedforward weight the modes by it: with mass-normalised eigenvectors Fx moves by 0.25 "
    "of its norm. F (modal, complex) depends on both; verify compares it per column up to "
    "one complex factor. Achieved damping: one ratio per controlled conjugate pair (the "
    "2 n_c eigenvalues of Lambda_c + Pi_c F come in pairs), ascending.")

UNITS_CONVENTION = (
    "SI throughout: m, rad, s, kg, N, V, Hz for frozen frequencies, rad/s for eigenvalues. "
    "Matrix units depend on the DOF kind of row and column (X, Y in m; phi in rad). "
    "Parameters are the parameter file's values with the unit in the key name (mm = millimetres).")


def conventions() -> dict:
    """Units, directions, DOF order and sign conventions, copied from the module docstrings."""
    notes = PiezoCoupling.__doc__.split("Notes\n    -----\n", 1)[-1]
    return {
        "units": UNITS_CONVENTION,
        "kinematics": _kinematics.__doc__.strip(),
        "mesh_and_dof_order": _mesh.__doc__.strip(),
        "element": _element.__doc__.strip(),
        "piezo_signs": " ".join(notes.split()),
        "assembly": _assembly.__doc__.strip(),
        "modes": _modes.__doc__.strip(),
        "control": _control.__doc__.strip(),
        "controller_gains": CONTROLLER_CONVENTION,
        "simulation": _simulation.__doc__.strip(),
        "responses": RESPONSE_CONVENTION,
    }


def reference_elements(model: LinkageModel) -> list:
    """Index of the elements holding each link's actuator and sensor centre (links in order)."""
    out = []
    for link in ("crank", "coupler", "follower"):
        for kind in ("actuator", "sensor"):
            for p in model.cfg.patches_on(link, kind):
                el, _ = model.mesh.element_at(link, 0.5 * (p.start + p.end))
                e = model.mesh.elements.index(el)
                if e not in out:
                    out.append(e)
    return out


def split_arrays(stage: str, names: tuple, parts: dict) -> dict:
    """The term quantities of `stage`: ``{stage.X[term]: array}`` for the matrices `names`
    (in the order of each term's tuple in `parts`) and the terms :data:`TERMS_OF` lists."""
    return {term_name(f"{stage}.{X}", t): parts[t][k]
            for k, X in enumerate(names) for t in TERMS_OF[f"{stage}.{X}"]}


def element_stage(model: LinkageModel, crank_angle: float, omega: float) -> tuple[list, dict]:
    """Local matrices of the reference elements at the rigid motion of `crank_angle` (rad),
    whole and split into their terms (:mod:`native_model.terms`)."""
    n_a, n_s = len(model.cfg.actuators), len(model.cfg.sensors)
    consts = term_constants(model)
    info, rows = [], {k: [] for k in ("motion_state", "Mbar", "Cbar", "Kbar", "Pbar", "d_a", "d_s")}
    split = []
    for e in reference_elements(model):
        el, const = model.mesh.elements[e], model.constants[e]
        fr = model.fourbar.frame(el.link, el.s0, np.array([crank_angle]), omega)
        state = (fr.theta, fr.dtheta, fr.ddtheta, fr.ddX0, fr.ddY0)
        Mb, Cb, Kb, Pb = local_matrices(const, *state)
        da, ds = np.zeros((n_a, 6)), np.zeros((n_s, 6))
        da[model.actuator_of[e]] = const.d_a
        ds[model.sensor_of[e]] = const.d_s
        for k, v in zip(rows, (np.concatenate(state), Mb[0], Cb[0], Kb[0], Pb[0], da, ds)):
            rows[k].append(v)
        split.append(split_arrays("element", ("Mbar", "Cbar", "Kbar", "Pbar"),
                                  element_terms(consts, e, state)))
        info.append({"link": el.link, "index": el.index, "s0_m": el.s0, "s1_m": el.s1,
                     "global_index": e})
    out = {f"element.{k}": np.array(v) for k, v in rows.items()}
    out.update({k: np.concatenate([s[k] for s in split]) for k in split[0]})
    return info, out


def angle_stages(model: LinkageModel, settings: Propagation, angles: np.ndarray) -> dict:
    """Assembly, frozen modes, complex modes and controller at the reference angles, with the
    crank speed, damping, retained modes and designed controller of `settings`."""
    w, law = settings.crank_speed, settings.control
    sys_ = assemble(model, angles, w, damping=settings.damping, ratio=settings.damping_ratio)
    fm = frozen_modes(model, angles, min(FROZEN_COUNT, model.n_dof))
    cm = complex_modes(sys_, track=False)
    ctrl = design(cm, law.controlled_modes, law.target_damping_ratio, law.reference_fraction)
    out = {f"assembly.{k}": getattr(sys_, k) for k in ("M", "C", "K", "P", "D_a", "D_s")}
    out.update(split_arrays("assembly", ("M", "C", "K", "P"),
                            assembled_terms(model, term_constants(model), angles, w, settings.damping,
                                            settings.damping_ratio)))
    out["frozen_modes.frequencies_hz"] = np.array([f.frequencies_hz for f in fm])
    out["complex_modes.eigenvalues"] = cm.lam[:, 0:2 * settings.retained:2]
    out["controller.F"] = ctrl.F
    out["controller.Fx"] = ctrl.Fx
    out["controller.v2"] = ctrl.v2
    out["controller.achieved_damping"] = ctrl.achieved_damping
    return out


def response_stage(model: LinkageModel, settings: Propagation) -> dict:
    """Steady uncontrolled and controlled (unsaturated, monodromy) cycles with `settings` (the
    paper scheme: outputs at the S + 1 boundaries)."""
    prop = precompute(model, settings)
    S = settings.subintervals
    bnd = np.arange(S + 1) * 2 * np.pi / S
    Cmid = model.outputs.coupler_midpoint.at(bnd)
    Ds = model.outputs.sensor_voltages.at(bnd)
    out = {"responses.time": np.arange(S + 1) * prop.dt}
    for name, on in (("uncontrolled", False), ("controlled", True)):
        ss = steady_state(prop if on else prop.open_loop)
        q = ss.response.q
        out[f"responses.{name}.coupler_mid"] = np.einsum("nij,nj->ni", Cmid, q)
        out[f"responses.{name}.sensor_voltages"] = np.einsum("nij,nj->ni", Ds, q)
        out[f"responses.{name}.floquet_max_abs"] = np.array(ss.floquet_max_abs)
        if on:
            out[f"responses.{name}.actuator_voltages"] = ss.response.voltages
    return out


def patch_names(cfg: Config, kind: str) -> list:
    """Names of the actuators or sensors in their global order (``link.kind``)."""
    patches = cfg.actuators if kind == "actuator" else cfg.sensors
    return [f"{p.link}.{p.kind}" for p in patches]


def compute_bundle(cfg: Config, arrays_file: str) -> tuple[dict, dict]:
    """The bundle's JSON document and its arrays for configuration `cfg` on the paper mesh.

    Parameters
    ----------
    cfg : Config
    arrays_file : str
        File name of the npz archive, recorded in the document (beside the JSON file).

    Returns
    -------
    meta : dict
        The JSON document (without ``arrays_sha256``, added by :func:`bundle_files`).
    arrays : dict
        Quantity name -> ndarray.

    Raises
    ------
    InputError
        If `cfg` asks for geometric stiffness: the bundle is the paper's KED model, and its
        split of the assembled matrices into terms has no geometric-stiffness term (a
        ``quasi_static`` ``assembly.K`` would not be the sum of its terms; ``dynamic``
        iterates a response that the bundle does not describe).
    """
    if cfg.model.geometric_stiffness != "none":
        raise InputError(f"the reference bundle is the paper's KED model (its assembled terms have no "
                         f"geometric-stiffness term); got {cfg.model.geometric_stiffness!r}, export with 'none'",
                         "model.geometric_stiffness")
    model = build_model(cfg, "paper")
    omega = cfg.operation.crank_speed
    angles = np.radians(REFERENCE_ANGLES_DEG)
    info, arrays = element_stage(model, np.radians(ELEMENT_STATE_ANGLE_DEG), omega)
    settings = Propagation.of(cfg, RESPONSE_SUBINTERVALS, control=True, scheme="paper")
    arrays.update(angle_stages(model, settings, angles))
    arrays.update(response_stage(model, settings))
    meta = {
        "format": {"name": FORMAT_NAME, "version": FORMAT_VERSION},
        "flexlink_version": importlib.metadata.version("flexlink"),
        "parameters": cfg.model_dump(mode="json"),
        "conventions": conventions(),
        "mesh": {"spec": "paper", "n_dof": model.n_dof, "dof_names": list(model.dof_names),
                 "actuator_names": patch_names(cfg, "actuator"),
                 "sensor_names": patch_names(cfg, "sensor")},
        "settings": {
            "crank_angles_deg": list(REFERENCE_ANGLES_DEG),
            "crank_speed_rad_s": omega,
            "damping_model": cfg.model.damping,
            "damping_ratio": cfg.model.damping_ratio,
            "element_state": {"crank_angle_deg": ELEMENT_STATE_ANGLE_DEG, "crank_speed_rad_s": omega,
                              "local_dof_order": ["u1", "v1", "phi1", "u2", "v2", "phi2"],
                              "elements": info},
            "frozen_count": int(arrays["frozen_modes.frequencies_hz"].shape[1]),
            "complex_pairs": cfg.control.retained_modes,
            "controlled_modes": cfg.control.controlled_modes,
            "target_damping_ratio": cfg.control.target_damping_ratio,
            "reference_fraction": cfg.control.reference_fraction,
            "subintervals": RESPONSE_SUBINTERVALS,
            "period_s": cfg.operation.period,
        },
        "arrays_file": arrays_file,
        "quantities": {q.name: quantity_entry(q, arrays[q.name]) for q in QUANTITIES},
    }
    return meta, arrays

