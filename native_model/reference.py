"""The reference bundle: every stage of the model at stated states, for other implementations.

A bundle is one JSON document (format, versions, parameters, conventions, settings, an index
of quantities with shape, dtype and unit) plus an ``.npz`` archive beside it holding the
arrays (float64 / complex128, read with ``allow_pickle=False``). The stages, in the order a
check walks them (:data:`STAGES`):

``parameters`` -> ``element`` -> ``assembly`` -> ``frozen_modes`` -> ``complex_modes``
-> ``controller`` -> ``responses``.

:func:`compute_bundle` builds the paper example's bundle (``flexlink export-reference``),
:func:`load_bundle` reads and validates one (schema ``data/reference_schema.json``),
:func:`compare` checks a candidate against a reference quantity by quantity with the
tolerances of :data:`QUANTITIES` (``flexlink verify``). The layout for implementers is
``docs/reference_bundle.md``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import io
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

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
from native_model.simulation import coupler_midpoint_operator, precompute, steady_state

FORMAT_NAME = "flexlink-reference-bundle"
#: Bump when a quantity's meaning, shape or unit changes (verify refuses other versions).
FORMAT_VERSION = 1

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

STAGES = ("parameters", "element", "assembly", "frozen_modes", "complex_modes", "controller",
          "responses")

#: Relative tolerance on numeric parameters: they are inputs, written in JSON with 17
#: significant digits, so they round-trip exactly; 1e-12 only forgives a re-derived
#: unit conversion (mm -> m) in the candidate.
PARAMETER_RTOL = 1e-12

_REPO_DATA = Path(__file__).resolve().parents[1] / "data"
SCHEMA_PATH = _REPO_DATA / "reference_schema.json"
DEFAULT_REFERENCE = _REPO_DATA / "reference" / "paper_fourbar.json"


@dataclass(frozen=True)
class QuantitySpec:
    """One compared quantity of the bundle.

    Attributes
    ----------
    name : str
        Key in the JSON index and in the npz archive (``stage.name``).
    stage : str
        One of :data:`STAGES`.
    unit : str
        Unit text; a candidate must state the same.
    description : str
        What it is, with its axes.
    compare : {"array", "paired", "column_scale"}
        ``array``: entry-wise after DOF reordering; ``paired``: eigenvalues matched per
        angle by optimal assignment; ``column_scale``: each column up to one complex factor
        (eigenvector scale and phase).
    dof_axes : tuple
        ``(axis, kind)`` pairs: axis indexed by the DOF (``"q"``, length N) or by the
        first-order state ``x = {q', q}`` (``"x"``, length 2N); reordered by ``dof_names``.
    scale_axes : tuple of int
        Axes over which the reference's max-abs is taken as the error scale (the "norm").
    rtol : float
        Largest accepted ``max|candidate - reference| / scale``.
    reason : str
        Why this tolerance.
    """

    name: str
    stage: str
    unit: str
    description: str
    compare: str
    dof_axes: tuple
    scale_axes: tuple
    rtol: float
    reason: str


#: Error of the assembled matrices (relative to their norm) that two sound double-precision
#: implementations show: round-off, ~1e-14 to 1e-13. The downstream tolerances below assume
#: it; the low modes amplify it ~1e4 (||K|| / omega_1^2), measured by perturbing every
#: entry of M, C, K, P, D_a by 1e-12 relative at the reference angles.
ASSEMBLY_ROUNDOFF = 1e-12

_MATRIX_RTOL = 1e-9
_MATRIX_REASON = ("round-off of the matrix relative to its norm is ~1e-14; 1e-9 forgives "
                  "a different but exact formulation (quadrature, symbolic, summation order, "
                  "the near-cancelling K - theta'^2 M_spin) and still catches any modelling "
                  "change, which is >= 1e-6 of the norm")
_EIG_RTOL = 1e-7
_EIG_REASON = ("measured: a 1e-12 relative perturbation of the matrices moves the running "
               "eigenvalues by 1.2e-8 and the frozen frequencies by 1.1e-8 relative (badly scaled "
               "pencil: m vs rad, ||K|| / omega_1^2 ~ 1e4); the reference agrees with 40-digit "
               "arithmetic to 7e-12 (tests/native_model/test_modes.py). 1e-7 leaves a factor 8. "
               "Unbalanced double QZ on (B, A) misses by up to 7e-7 and fails, rightly")
_GAIN_RTOL = 1e-6
_GAIN_REASON = ("measured: a 1e-12 perturbation of the matrices moves Fx by 6.8e-8, F (up to "
                "column scale) by 5.2e-8, v2 by 5.0e-9, the achieved damping by 2.9e-9 "
                "(eigenvector condition); 1e-6 leaves a factor >= 15")
_RESP_RTOL = 1e-6
_RESP_REASON = ("measured: a 1e-12 perturbation of the matrices moves the steady cycles by "
                "<= 3.2e-8 of each channel's peak and the Floquet moduli by <= 3.7e-9 "
                "((I - Phi)^-1 and 360 matrix exponentials); 1e-6 leaves a factor 30")

_E_Q = ((1, "q"), (2, "q"))
QUANTITIES = (
    QuantitySpec("element.motion_state", "element", "rad, rad/s, rad/s^2, m/s^2, m/s^2",
                 "per reference element (E, 5): theta, theta', theta'', X0'', Y0'' of the rigid "
                 "element frame at the stated crank angle and speed", "array", (), (0,),
                 _MATRIX_RTOL, "rigid kinematics in closed form: round-off only; " + _MATRIX_REASON),
    QuantitySpec("element.Mbar", "element", "SI (kg, kg m, kg m^2 by DOF kind)",
                 "(E, 6, 6) local mass matrix, eq. (13)", "array", (), (1, 2), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("element.Cbar", "element", "SI (kg/s, kg m/s, kg m^2/s by DOF kind)",
                 "(E, 6, 6) local gyroscopic matrix 2 theta' G (no physical damping)", "array", (),
                 (1, 2), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("element.Kbar", "element", "SI (N/m, N, N m by DOF kind)",
                 "(E, 6, 6) local stiffness K - theta'^2 M_spin + theta'' G", "array", (), (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("element.Pbar", "element", "SI (N, N m by DOF kind)",
                 "(E, 6) local rigid-motion load vector", "array", (), (1,), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("element.d_a", "element", "SI (N/V, N m/V by DOF kind)",
                 "(E, n_a, 6) actuator matrix d_a of eq. (13), one row per global actuator "
                 "(zero rows for actuators not on the element)", "array", (), (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("element.d_s", "element", "SI (V/m, V/rad by DOF kind)",
                 "(E, n_s, 6) sensor matrix d_s of eq. (15), one row per global sensor",
                 "array", (), (1, 2), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.M", "assembly", "SI (kg, kg m, kg m^2 by DOF kind)",
                 "(n, N, N) global mass matrix at each reference angle", "array", _E_Q, (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.C", "assembly", "SI (kg/s, kg m/s, kg m^2/s by DOF kind)",
                 "(n, N, N) global damping + gyroscopic matrix (config damping included)", "array",
                 _E_Q, (1, 2), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.K", "assembly", "SI (N/m, N, N m by DOF kind)",
                 "(n, N, N) global stiffness incl. rigid-motion terms", "array", _E_Q, (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.P", "assembly", "SI (N, N m by DOF kind)",
                 "(n, N) global rigid-motion load", "array", ((1, "q"),), (1,), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.D_a", "assembly", "SI (N/V, N m/V by DOF kind)",
                 "(n, N, n_a) actuator matrix: M q'' + C q' + K q = P - D_a v_a", "array",
                 ((1, "q"),), (1, 2), _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("assembly.D_s", "assembly", "SI (V/m, V/rad by DOF kind)",
                 "(n, n_s, N) sensor matrix: v_s = D_s q", "array", ((2, "q"),), (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON),
    QuantitySpec("frozen_modes.frequencies_hz", "frozen_modes", "Hz",
                 "(n, 10) first frozen natural frequencies (crank locked, at rest), ascending",
                 "paired", (), (), _EIG_RTOL, _EIG_REASON),
    QuantitySpec("complex_modes.eigenvalues", "complex_modes", "rad/s",
                 "(n, n_r) running complex eigenvalues lambda (positive-imaginary member of the "
                 "first n_r pairs by |lambda|) of (lambda A + B) chi = 0 at speed", "paired", (), (),
                 _EIG_RTOL, _EIG_REASON),
    QuantitySpec("controller.Fx", "controller", "V/(m/s), V/(rad/s), V/m, V/rad by state kind",
                 "(n, n_a, 2N) physical-state gain: v_a = Fx x + v2, x = {q', q}", "array",
                 ((2, "x"),), (1, 2), _GAIN_RTOL, _GAIN_REASON),
    QuantitySpec("controller.v2", "controller", "V",
                 "(n, n_a) feedforward voltages of eq. (32)", "array", (), (1,), _GAIN_RTOL, _GAIN_REASON),
    QuantitySpec("controller.achieved_damping", "controller", "1",
                 "(n, n_c) damping ratios of the eigenvalues of Lambda_c + Pi_c F, ascending",
                 "array", (), (1,), _GAIN_RTOL, _GAIN_REASON),
    QuantitySpec("controller.F", "controller", "V per unit modal state",
                 "(n, n_a, 2 n_c) modal gain F (complex), for the stated eigenvector "
                 "normalisation; compared column by column up to one complex factor",
                 "column_scale", (), (1, 2), _GAIN_RTOL, _GAIN_REASON),
    QuantitySpec("responses.time", "responses", "s",
                 "(S+1,) time of each subinterval boundary k T / S", "array", (), (0,),
                 _MATRIX_RTOL, "k T / S: round-off only"),
    QuantitySpec("responses.uncontrolled.coupler_mid", "responses", "m",
                 "(S+1, 2) elastic X, Y of the coupler midpoint over the steady uncontrolled cycle",
                 "array", (), (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.uncontrolled.sensor_voltages", "responses", "V",
                 "(S+1, n_s) sensor voltages D_s q, steady uncontrolled cycle", "array", (), (0,),
                 _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.uncontrolled.floquet_max_abs", "responses", "1",
                 "() largest Floquet multiplier modulus of the open loop", "array", (), (),
                 _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.coupler_mid", "responses", "m",
                 "(S+1, 2) coupler midpoint X, Y, steady unsaturated closed-loop cycle", "array",
                 (), (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.sensor_voltages", "responses", "V",
                 "(S+1, n_s) sensor voltages, steady unsaturated closed-loop cycle", "array", (),
                 (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.actuator_voltages", "responses", "V",
                 "(S+1, n_a) actuator voltages Fx x + v2 at each boundary (unsaturated)", "array",
                 (), (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.floquet_max_abs", "responses", "1",
                 "() largest Floquet multiplier modulus of the closed loop", "array", (), (),
                 _RESP_RTOL, _RESP_REASON),
)
SPECS = {q.name: q for q in QUANTITIES}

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
    "scaled so a_r = chi'_r^T A chi_r = 1. F (modal, complex) depends on this normalisation "
    "(verify compares it per column up to one complex factor); Fx = F W_c with W_c rows "
    "chi'_r^T A / a_r is real and independent of it, as are v2 and the achieved damping.")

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


def element_stage(model: LinkageModel, crank_angle: float, omega: float) -> tuple[list, dict]:
    """Local matrices of the reference elements at the rigid motion of `crank_angle` (rad)."""
    n_a, n_s = len(model.cfg.actuators), len(model.cfg.sensors)
    info, rows = [], {k: [] for k in ("motion_state", "Mbar", "Cbar", "Kbar", "Pbar", "d_a", "d_s")}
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
        info.append({"link": el.link, "index": el.index, "s0_m": el.s0, "s1_m": el.s1,
                     "global_index": e})
    return info, {f"element.{k}": np.array(v) for k, v in rows.items()}


def angle_stages(model: LinkageModel, angles: np.ndarray) -> dict:
    """Assembly, frozen modes, complex modes and controller at the reference angles."""
    cfg = model.cfg
    sys_ = assemble(model, angles, cfg.operation.crank_speed)
    fm = frozen_modes(model, angles, min(FROZEN_COUNT, model.n_dof))
    cm = complex_modes(sys_, track=False)
    ctrl = design(cm, cfg.control.controlled_modes, cfg.control.target_damping_ratio,
                  cfg.control.reference_fraction)
    out = {f"assembly.{k}": getattr(sys_, k) for k in ("M", "C", "K", "P", "D_a", "D_s")}
    out["frozen_modes.frequencies_hz"] = np.array([f.frequencies_hz for f in fm])
    out["complex_modes.eigenvalues"] = cm.lam[:, 0:2 * cfg.control.retained_modes:2]
    out["controller.F"] = ctrl.F
    out["controller.Fx"] = ctrl.Fx
    out["controller.v2"] = ctrl.v2
    out["controller.achieved_damping"] = ctrl.achieved_damping
    return out


def response_stage(model: LinkageModel, S: int) -> dict:
    """Steady uncontrolled and controlled (unsaturated, monodromy) cycles, S+1 boundaries."""
    prop = precompute(model, S, control=True, path="full")
    bnd = np.arange(S + 1) * 2 * np.pi / S
    Cmid = coupler_midpoint_operator(model, bnd)
    Ds = assemble(model, bnd, model.cfg.operation.crank_speed, damping="none").D_s
    out = {"responses.time": np.arange(S + 1) * prop.dt}
    for name, on in (("uncontrolled", False), ("controlled", True)):
        ss = steady_state(prop, controlled=on)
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
    """
    model = build_model(cfg, "paper")
    omega = cfg.operation.crank_speed
    angles = np.radians(REFERENCE_ANGLES_DEG)
    info, arrays = element_stage(model, np.radians(ELEMENT_STATE_ANGLE_DEG), omega)
    arrays.update(angle_stages(model, angles))
    arrays.update(response_stage(model, RESPONSE_SUBINTERVALS))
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


def quantity_entry(spec: QuantitySpec, value: np.ndarray) -> dict:
    """The JSON index entry of one quantity."""
    return {"stage": spec.stage, "shape": list(value.shape),
            "dtype": "complex128" if np.iscomplexobj(value) else "float64",
            "unit": spec.unit, "description": spec.description}


def bundle_files(meta: dict, arrays: dict) -> tuple[str, bytes]:
    """The JSON text and the compressed npz bytes of a bundle (the JSON records the npz hash)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    data = buf.getvalue()
    doc = dict(meta, arrays_sha256=hashlib.sha256(data).hexdigest())
    return json.dumps(doc, indent=1, allow_nan=False) + "\n", data


# ----------------------------------------------------------------------------- loading


@dataclass(frozen=True)
class Bundle:
    """A loaded, structurally valid bundle: its JSON document and its arrays."""

    path: Path
    meta: dict
    arrays: dict


def _reject_constant(token: str):
    raise ValueError(f"{token} is not valid JSON (write finite numbers only)")


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON (truncated?) at line {exc.lineno} column "
                         f"{exc.colno}: {exc.msg}") from None
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object at the top level")
    return doc


def _field(path_parts) -> str:
    return ".".join(str(p) for p in path_parts) or "(top level)"


def validate_schema(doc: dict, where: Path) -> None:
    """Validate the JSON document against ``data/reference_schema.json`` (one-line error)."""
    import jsonschema

    schema = json.loads(SCHEMA_PATH.read_text())
    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(doc))
    if err is not None:
        raise InputError(f"{where}: field {_field(err.absolute_path)}: {err.message}")


def _read_arrays(path: Path, doc: dict) -> dict:
    npz = path.parent / doc["arrays_file"]
    if not npz.is_file():
        raise InputError(f"{path}: field arrays_file: {npz.name} not found beside the JSON file")
    data = npz.read_bytes()
    want = doc.get("arrays_sha256")
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise InputError(f"{path}: field arrays_sha256: {npz.name} does not match its recorded hash "
                         f"(stale or edited archive)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path}: field arrays_file: {npz.name} is not a readable npz archive "
                         f"without pickle ({exc})") from None


def _check_array(name: str, entry: dict, arr: np.ndarray | None, where: Path) -> np.ndarray:
    if arr is None:
        raise InputError(f"{where}: quantity {name}: array missing from {where.stem}'s npz archive")
    if arr.dtype.kind not in "fc" and arr.dtype.kind not in "iu":
        raise InputError(f"{where}: quantity {name}: expected numbers, got dtype {arr.dtype} "
                         f"(strings or objects are not numbers)")
    if list(arr.shape) != list(entry["shape"]):
        raise InputError(f"{where}: quantity {name}: array shape {list(arr.shape)} differs from "
                         f"its declared shape {entry['shape']}")
    if entry["dtype"] == "float64" and arr.dtype.kind == "c":
        raise InputError(f"{where}: quantity {name}: declared float64 but the array is complex")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: quantity {name}: contains NaN or infinite entries")
    return arr.astype(complex if entry["dtype"] == "complex128" else float)


def load_bundle(path) -> Bundle:
    """Read and structurally validate a bundle (JSON + npz); InputError names what is wrong."""
    path = Path(path)
    doc = _read_json(path)
    validate_schema(doc, path)
    fmt = doc["format"]
    if fmt["name"] != FORMAT_NAME or fmt["version"] != FORMAT_VERSION:
        raise InputError(f"{path}: field format: expected {FORMAT_NAME} version {FORMAT_VERSION}, "
                         f"got {fmt['name']} version {fmt['version']}")
    raw = _read_arrays(path, doc)
    arrays = {name: _check_array(name, entry, raw.get(name), path)
              for name, entry in doc["quantities"].items()}
    return Bundle(path, doc, arrays)


# ----------------------------------------------------------------------------- comparing


@dataclass(frozen=True)
class Check:
    """The outcome of one compared quantity."""

    stage: str
    quantity: str
    error: float
    tolerance: float
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the error is within the tolerance."""
        return bool(self.error <= self.tolerance)


def _flatten(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flatten(v, f"{prefix}{k}.")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _flatten(v, f"{prefix}{i}.")
    else:
        yield prefix[:-1], obj


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def compare_parameters(ref: dict, cand: dict, where: Path) -> Check:
    """Every parameter leaf of the reference, in the candidate: numbers to PARAMETER_RTOL."""
    got = dict(_flatten(cand))
    worst, detail = 0.0, ""
    for key, r in _flatten(ref):
        if key not in got:
            err, why = math.inf, f"{key} missing"
        else:
            c = got[key]
            if _is_number(r) and isinstance(c, str):
                raise InputError(f"{where}: field parameters.{key}: expected a number, got the "
                                 f"string {c!r}")
            if _is_number(r) and _is_number(c):
                err = abs(c - r) / abs(r) if r else abs(c)
                why = f"{key} = {c!r}, reference {r!r}"
            else:
                err, why = (0.0 if c == r else math.inf), f"{key} = {c!r}, reference {r!r}"
        if err > worst:
            worst, detail = err, why
    return Check("parameters", "parameters", worst, PARAMETER_RTOL, detail if worst > PARAMETER_RTOL else "")


def _check_names(ref: Bundle, cand: Bundle) -> np.ndarray:
    rm, cm = ref.meta["mesh"], cand.meta["mesh"]
    rn, cn = rm["dof_names"], cm["dof_names"]
    if sorted(rn) != sorted(cn) or len(set(cn)) != len(cn):
        missing = sorted(set(rn) - set(cn))[:3]
        extra = sorted(set(cn) - set(rn))[:3]
        raise InputError(f"{cand.path}: field mesh.dof_names: not a permutation of the reference's "
                         f"{len(rn)} names (missing {missing}, unexpected {extra}, or duplicates)")
    for key in ("actuator_names", "sensor_names"):
        if cm[key] != rm[key]:
            raise InputError(f"{cand.path}: field mesh.{key}: expected {rm[key]}, got {cm[key]}")
    return np.array([cn.index(n) for n in rn])


def _check_entry(name: str, ref: Bundle, cand: Bundle) -> None:
    re_ = ref.meta["quantities"][name]
    ce = cand.meta["quantities"].get(name)
    if ce is None:
        raise InputError(f"{cand.path}: field quantities.{name}: missing")
    if ce["shape"] != re_["shape"]:
        raise InputError(f"{cand.path}: field quantities.{name}.shape: expected {re_['shape']}, "
                         f"got {ce['shape']}")
    if ce["unit"] != re_["unit"]:
        raise InputError(f"{cand.path}: field quantities.{name}.unit: expected {re_['unit']!r}, "
                         f"got {ce['unit']!r}")
    if ce["dtype"] != re_["dtype"]:
        raise InputError(f"{cand.path}: field quantities.{name}.dtype: expected {re_['dtype']}, "
                         f"got {ce['dtype']}")


def reorder(spec: QuantitySpec, arr: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """The candidate's array with its DOF axes in the reference's DOF order."""
    N = perm.shape[0]
    for axis, kind in spec.dof_axes:
        idx = perm if kind == "q" else np.concatenate([perm, perm + N])
        arr = np.take(arr, idx, axis=axis)
    return arr


def _scaled_error(diff: np.ndarray, ref: np.ndarray, scale_axes: tuple) -> float:
    """``max |diff| / scale`` with the reference's max-abs over `scale_axes` as the scale."""
    if diff.size == 0:
        return 0.0
    ax = tuple(scale_axes)
    scale = np.max(np.abs(ref), axis=ax, keepdims=True) if ax else np.abs(ref)
    num = np.max(np.abs(diff), axis=ax, keepdims=True) if ax else np.abs(diff)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(num == 0, 0.0, num / scale)
    return float(np.max(rel))


def _paired_error(c: np.ndarray, r: np.ndarray) -> float:
    worst = 0.0
    for ci, ri in zip(c, r):
        d = np.abs(ri[:, None] - ci[None, :])
        rows, cols = linear_sum_assignment(d)
        worst = max(worst, float(np.max(d[rows, cols] / np.abs(ri[rows]))))
    return worst


def _column_scale_error(c: np.ndarray, r: np.ndarray) -> float:
    """Each column of c (n, m, k) fitted to r by one complex factor, error over the norm."""
    num = np.einsum("nmk,nmk->nk", np.conj(c), r)
    den = np.einsum("nmk,nmk->nk", np.conj(c), c)
    with np.errstate(divide="ignore", invalid="ignore"):
        fac = np.where(den == 0, 0.0, num / den)
    return _scaled_error(c * fac[:, None, :] - r, r, (1, 2))


def _worst_entry(diff: np.ndarray) -> str:
    """Where the largest absolute difference sits (reference index order)."""
    if diff.ndim == 0:
        return ""
    return f"largest difference at index {[int(i) for i in np.unravel_index(np.argmax(np.abs(diff)), diff.shape)]}"


def compare_quantity(spec: QuantitySpec, ref: np.ndarray, cand: np.ndarray) -> Check:
    """One quantity's check (candidate already in the reference's DOF order)."""
    detail = ""
    if spec.compare == "paired":
        err = _paired_error(cand, ref)
    elif spec.compare == "column_scale":
        err = _column_scale_error(cand, ref)
    else:
        err = _scaled_error(cand - ref, ref, spec.scale_axes)
        detail = _worst_entry(cand - ref) if err > spec.rtol else ""
    return Check(spec.stage, spec.name, err, spec.rtol, detail)


def compare(ref: Bundle, cand: Bundle) -> list[Check]:
    """All checks in stage order; InputError when the candidate is structurally unusable."""
    perm = _check_names(ref, cand)
    checks = [compare_parameters(ref.meta["parameters"], cand.meta["parameters"], cand.path)]
    for stage in STAGES[1:]:
        for spec in QUANTITIES:
            if spec.stage != stage or spec.name not in ref.arrays:
                continue
            _check_entry(spec.name, ref, cand)
            c = reorder(spec, cand.arrays[spec.name], perm)
            checks.append(compare_quantity(spec, ref.arrays[spec.name], c))
    return checks


def conditioning_note(checks: list[Check]) -> str:
    """A hint when a stage after the assembly fails although the assembly agrees loosely."""
    first = first_failing_stage(checks)
    if first is None or STAGES.index(first) <= STAGES.index("assembly"):
        return ""
    worst = max((c.error for c in checks if c.stage == "assembly"), default=0.0)
    if worst <= ASSEMBLY_ROUNDOFF:
        return ""
    return (f"note: the assembled matrices differ by up to {worst:.1e} of their norm (more than "
            f"round-off, {ASSEMBLY_ROUNDOFF:.0e}); the modes, gains and responses amplify that "
            f"~1e4-1e5 times, so look at the assembly first")


def first_failing_stage(checks: list[Check]) -> str | None:
    """The first stage (in :data:`STAGES` order) with a disagreeing quantity, or None."""
    for stage in STAGES:
        if any(not c.ok for c in checks if c.stage == stage):
            return stage
    return None
