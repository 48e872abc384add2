"""The reference bundle's format: its stages, its quantities and their tolerances.

This module says *what* a bundle holds and how closely a candidate must agree with the
reference, quantity by quantity (:data:`QUANTITIES`). It depends on nothing else: the model
that computes a bundle is :mod:`native_model.reference_export`, the reading and comparing
are :mod:`reference_bundle.files` and :mod:`reference_bundle.compare`.
"""

from __future__ import annotations

from dataclasses import dataclass

FORMAT_NAME = "flexlink-reference-bundle"
#: Bump when a quantity's meaning, shape or unit changes (verify refuses other versions).
FORMAT_VERSION = 1

STAGES = ("parameters", "element", "assembly", "frozen_modes", "complex_modes", "controller",
          "responses")

#: Relative tolerance on numeric parameters: they are inputs, written in JSON with 17
#: significant digits, so they round-trip exactly; 1e-12 only forgives a re-derived
#: unit conversion (mm -> m) in the candidate.
PARAMETER_RTOL = 1e-12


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
    channel_axis : tuple
        ``(axis, "actuator" | "sensor")`` when one axis is indexed by the actuators or the
        sensors (verify then tries a sign flip of one channel), else ``()``.
    part_of : str
        For a term (``element.Kbar[sensor_stiffening]``): the quantity it is a part of. Its
        error is measured on that quantity's scale, so a term that is small or zero in the
        reference is held to the same absolute accuracy as the whole.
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
    channel_axis: tuple = ()
    part_of: str = ""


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
               "Unbalanced double QZ on (-B, A) misses by up to 1.5e-6 (measured on the reference's "
               "matrices) and fails, rightly")
_GAIN_RTOL = 1e-6
_GAIN_REASON = ("measured: a 1e-12 perturbation of the matrices moves Fx by 6.8e-8, F (up to "
                "column scale) by 5.2e-8, v2 by 5.0e-9, the achieved damping by 2.9e-9 "
                "(eigenvector condition); 1e-6 leaves a factor >= 15")
_RESP_RTOL = 1e-6
_RESP_REASON = ("measured: a 1e-12 perturbation of the matrices moves the steady cycles by "
                "<= 3.2e-8 of each channel's peak and the Floquet moduli by <= 3.7e-9 "
                "((I - Phi)^-1 and 360 matrix exponentials); 1e-6 leaves a factor 30")

_E_Q = ((1, "q"), (2, "q"))
_SUMS = (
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
                 _MATRIX_RTOL, _MATRIX_REASON, (1, "actuator")),
    QuantitySpec("element.d_s", "element", "SI (V/m, V/rad by DOF kind)",
                 "(E, n_s, 6) sensor matrix d_s of eq. (15), one row per global sensor",
                 "array", (), (1, 2), _MATRIX_RTOL, _MATRIX_REASON, (1, "sensor")),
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
                 ((1, "q"),), (1, 2), _MATRIX_RTOL, _MATRIX_REASON, (2, "actuator")),
    QuantitySpec("assembly.D_s", "assembly", "SI (V/m, V/rad by DOF kind)",
                 "(n, n_s, N) sensor matrix: v_s = D_s q", "array", ((2, "q"),), (1, 2),
                 _MATRIX_RTOL, _MATRIX_REASON, (1, "sensor")),
    QuantitySpec("frozen_modes.frequencies_hz", "frozen_modes", "Hz",
                 "(n, 10) first frozen natural frequencies (crank locked, at rest), ascending",
                 "paired", (), (), _EIG_RTOL, _EIG_REASON),
    QuantitySpec("complex_modes.eigenvalues", "complex_modes", "rad/s",
                 "(n, n_r) running complex eigenvalues lambda (positive-imaginary member of the "
                 "first n_r pairs by |lambda|) of (lambda A + B) chi = 0 at speed", "paired", (), (),
                 _EIG_RTOL, _EIG_REASON),
    QuantitySpec("controller.Fx", "controller", "V/(m/s), V/(rad/s), V/m, V/rad by state kind",
                 "(n, n_a, 2N) physical-state gain: v_a = Fx x + v2, x = {q', q}", "array",
                 ((2, "x"),), (1, 2), _GAIN_RTOL, _GAIN_REASON, (1, "actuator")),
    QuantitySpec("controller.v2", "controller", "V",
                 "(n, n_a) feedforward voltages of eq. (32)", "array", (), (1,), _GAIN_RTOL,
                 _GAIN_REASON, (1, "actuator")),
    QuantitySpec("controller.achieved_damping", "controller", "1",
                 "(n, n_c) damping ratios of the eigenvalues of Lambda_c + Pi_c F, one per "
                 "conjugate pair (the 2 n_c eigenvalues come in pairs), ascending",
                 "array", (), (1,), _GAIN_RTOL, _GAIN_REASON),
    QuantitySpec("controller.F", "controller", "V per unit modal state",
                 "(n, n_a, 2 n_c) modal gain F (complex), for the stated eigenvector "
                 "normalisation; compared column by column up to one complex factor",
                 "column_scale", (), (1, 2), _GAIN_RTOL, _GAIN_REASON, (1, "actuator")),
    QuantitySpec("responses.time", "responses", "s",
                 "(S+1,) time of each subinterval boundary k T / S", "array", (), (0,),
                 _MATRIX_RTOL, "k T / S: round-off only"),
    QuantitySpec("responses.uncontrolled.coupler_mid", "responses", "m",
                 "(S+1, 2) elastic X, Y of the coupler midpoint over the steady uncontrolled cycle",
                 "array", (), (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.uncontrolled.sensor_voltages", "responses", "V",
                 "(S+1, n_s) sensor voltages D_s q, steady uncontrolled cycle", "array", (), (0,),
                 _RESP_RTOL, _RESP_REASON, (1, "sensor")),
    QuantitySpec("responses.uncontrolled.floquet_max_abs", "responses", "1",
                 "() largest Floquet multiplier modulus of the open loop", "array", (), (),
                 _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.coupler_mid", "responses", "m",
                 "(S+1, 2) coupler midpoint X, Y, steady unsaturated closed-loop cycle", "array",
                 (), (0,), _RESP_RTOL, _RESP_REASON),
    QuantitySpec("responses.controlled.sensor_voltages", "responses", "V",
                 "(S+1, n_s) sensor voltages, steady unsaturated closed-loop cycle", "array", (),
                 (0,), _RESP_RTOL, _RESP_REASON, (1, "sensor")),
    QuantitySpec("responses.controlled.actuator_voltages", "responses", "V",
                 "(S+1, n_a) actuator voltages Fx x + v2 at each boundary (unsaturated)", "array",
                 (), (0,), _RESP_RTOL, _RESP_REASON, (1, "actuator")),
    QuantitySpec("responses.controlled.floquet_max_abs", "responses", "1",
                 "() largest Floquet multiplier modulus of the closed loop", "array", (), (),
                 _RESP_RTOL, _RESP_REASON),
)

#: Per term: ``(label, what)`` for the diagnoses ("the <label> term: your model omits <what>")
#: and the description of its quantities. The terms and how they are computed:
#: :mod:`native_model.terms`.
TERM_TEXT = {
    "beam": ("bare-beam", "the bare link's mass and stiffness"),
    "actuator_layers": ("actuator-layer", "the actuator layers' mass and stiffness"),
    "sensor_layers": ("sensor-layer", "the sensor layers' mass and stiffness (without eq. 4c)"),
    "sensor_stiffening": ("sensor-stiffening", "eq. (4c), the sensor-stiffening modulus "
                          "e31^2/(xi33T - d31^2 E) of the sensor layers"),
    "rotary_inertia": ("rotary-inertia", "the rotary inertia rho I of the beam and the layers "
                       "(M2 and D3 of eq. 8, with their theta' and theta'' parts)"),
    "joint_mass": ("joint-mass", "the joint masses, which the reference keeps in the element "
                   "that ends at the joint (a code that adds them globally gives the element "
                   "terms without joint_mass)"),
    "G": ("G", "the G terms of the distributed mass (2 theta' G in Cbar, theta'' G in Kbar)"),
    "theta_dot2": ("theta'^2", "the theta'^2 terms of the distributed mass (-theta'^2 M_spin "
                   "in Kbar, theta'^2 P_cf in Pbar)"),
    "theta_ddot": ("theta''", "the theta'' load -theta'' P_tan of the distributed mass"),
    "frame_acceleration": ("frame-acceleration", "the frame-origin acceleration load "
                           "-a_x P_x - a_y P_y of the distributed mass"),
    "physical_damping": ("physical-damping", "the configured physical damping "
                         "(settings.damping_model)"),
}

#: Which terms each split quantity has: a term is listed where it is not zero by construction.
TERMS_OF = {
    "element.Mbar": ("beam", "actuator_layers", "sensor_layers", "rotary_inertia", "joint_mass"),
    "element.Cbar": ("joint_mass", "G"),
    "element.Kbar": ("beam", "actuator_layers", "sensor_layers", "sensor_stiffening",
                     "rotary_inertia", "joint_mass", "G", "theta_dot2"),
    "element.Pbar": ("rotary_inertia", "joint_mass", "theta_dot2", "theta_ddot",
                     "frame_acceleration"),
    "assembly.M": ("beam", "actuator_layers", "sensor_layers", "rotary_inertia", "joint_mass"),
    "assembly.C": ("beam", "actuator_layers", "sensor_layers", "rotary_inertia", "joint_mass",
                   "G", "physical_damping"),
    "assembly.K": ("beam", "actuator_layers", "sensor_layers", "sensor_stiffening",
                   "rotary_inertia", "joint_mass", "G", "theta_dot2", "physical_damping"),
    "assembly.P": ("rotary_inertia", "joint_mass", "theta_dot2", "theta_ddot",
                   "frame_acceleration"),
}
_TERM_REASON = ("a part of the quantity, measured on the whole quantity's scale: " + _MATRIX_REASON)


def term_name(quantity: str, term: str) -> str:
    """The name of one term of a split quantity: ``element.Kbar[sensor_stiffening]``."""
    return f"{quantity}[{term}]"


def _term_spec(whole: QuantitySpec, term: str) -> QuantitySpec:
    return QuantitySpec(term_name(whole.name, term), whole.stage, whole.unit,
                        f"{whole.description}: the {term} term alone ({TERM_TEXT[term][1]}); "
                        f"the terms of {whole.name} sum to it", whole.compare, whole.dof_axes,
                        whole.scale_axes, whole.rtol, _TERM_REASON, (), whole.name)


QUANTITIES = tuple(
    q for whole in _SUMS
    for q in (whole, *(_term_spec(whole, t) for t in TERMS_OF.get(whole.name, ())))
)
SPECS = {q.name: q for q in QUANTITIES}

#: How much the eigenvalues move per relative change of the assembled matrices: measured,
#: a 1e-12 perturbation moves them by 1.2e-8 (see the eigenvalue tolerance's reason).
EIG_AMPLIFICATION = 1.2e4
