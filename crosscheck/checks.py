"""Pass/fail checks of the cross-check, each with its tolerance and the reason for it.

A check is ``{"name", "scenario", "value", "tolerance", "passed", "why"}``. Tolerances are
either computed in the run from the measured discretisation error of both solvers (the
frequency checks) or fixed here from measurements stated in the reason. A failed check is
reported, never dropped.
"""

from __future__ import annotations

import numpy as np

#: Round-off floor of the frozen-frequency comparison: eigen-solvers of both sides on the
#: finest meshes agree to ~1e-7 relative on identical problems (single-beam tests).
FREQ_ROUNDOFF = 1e-6
#: Safety factor on the Richardson error estimates (the estimate assumes the asymptotic
#: h^4 regime, measured rate 3.7-4.0; a factor 3 covers the spread of the rate).
RICHARDSON_SAFETY = 3.0
#: MAC a pair of the same physical mode must reach on the common (paper-mesh) nodes.
MAC_MIN = 0.99
#: 100 rpm: inertia loads are (398/100)^2 = 16x smaller than at the paper's speed, so the
#: KED model's missing geometric stiffening is negligible there. Remaining differences:
#: native subinterval error (S = 720 -> 1440 changes this cycle by < 0.2 %), Exudyn time
#: step (T/2000, generalized-alpha, < 0.1 %), and the ANCF cable's lack of rotary inertia
#: (3e-5 in frequency). Measured NRMSE 0.4-0.7 % (mesh 4) - 2 % leaves a 3x margin.
LOW_SPEED_NRMSE = 0.02
#: Phase: the Exudyn cycle may lag the native one by at most 0.5 % of a period at the
#: paper's speed (measured 1.1 steps of 2000 = 0.06 %); the KED gap is one of amplitude.
LAG_FRACTION = 0.005


def check(name, scenario, value, tolerance, passed, why) -> dict:
    """One check record."""
    return {"name": name, "scenario": scenario, "value": float(value), "tolerance": float(tolerance),
            "passed": bool(passed), "why": why}


def frequency_checks(fr: dict) -> list:
    """Frozen-frequency checks on the finest mesh and on the converged limits."""
    fine = fr["meshes"][-1]
    nat, nr, exu = fr["native"][fine], fr["native_no_rotary_inertia"][fine], fr["exudyn"][fine]
    est = RICHARDSON_SAFETY * (fr["native_no_rotary_inertia_error_estimate"] + fr["exudyn_error_estimate"]) + FREQ_ROUNDOFF
    tol = float(np.max(est))
    same = np.abs(exu - nr) / nr
    gap_explained = np.abs((exu - nat) - (nr - nat)) / nat
    lim = np.abs(fr["exudyn_limit"] - fr["native_no_rotary_inertia_limit"]) / fr["native_no_rotary_inertia_limit"]
    why_tol = (f"{RICHARDSON_SAFETY:g} x (Richardson error estimates of both solvers at mesh {fine}, "
               f"max {np.max(fr['native_no_rotary_inertia_error_estimate']):.1e} native, "
               f"{np.max(fr['exudyn_error_estimate']):.1e} Exudyn) + {FREQ_ROUNDOFF:g} round-off")
    return [
        check("frozen_frequencies_same_physics", "frozen frequencies", same.max(), tol, same.max() <= tol,
              f"native without rotary inertia vs Exudyn (the ANCF cable has none), mesh {fine}, "
              f"{len(fr['angles_deg'])} angles x {fr['count']} modes paired by MAC; tolerance {why_tol}"),
        check("frozen_frequencies_rotary_inertia_gap_explained", "frozen frequencies", gap_explained.max(), tol,
              gap_explained.max() <= tol,
              f"native (with rho*I) vs Exudyn differ by up to {np.max(np.abs(exu - nat) / nat):.1e}; "
              "that difference minus the native model's own rotary-inertia effect must vanish to the "
              "same tolerance"),
        check("frozen_frequencies_common_limit", "frozen frequencies", lim.max(), tol, lim.max() <= tol,
              "Richardson limits (h^4, two finest meshes) of both sequences agree"),
        check("frozen_mode_pairing_mac", "frozen frequencies", min(fr["mac_min"][m] for m in fr["meshes"][1:]),
              MAC_MIN, min(fr["mac_min"][m] for m in fr["meshes"][1:]) >= MAC_MIN,
              "every mode paired by shape has MAC >= 0.99 on the translations of the paper-mesh nodes "
              "(refined meshes; value = smallest MAC)"),
    ]


def response_checks(unc: dict, sweep: list, low_rpm: float, paper_rpm: float) -> list:
    """Checks on the uncontrolled responses and the speed sweep."""
    by = {s["rpm"]: s for s in sweep}
    low = by[low_rpm]
    period = 60.0 / paper_rpm
    lag = max(abs(unc["lag_s"]["x"]), abs(unc["lag_s"]["y"])) / period
    nr = [max(s["nrmse"].values()) for s in sweep]
    return [
        check("uncontrolled_low_speed_nrmse", "speed sweep", max(low["nrmse"].values()), LOW_SPEED_NRMSE,
              max(low["nrmse"].values()) <= LOW_SPEED_NRMSE,
              f"coupler midpoint X, Y at {low_rpm:g} rpm, steady cycle, NRMSE vs native; " + LOW_SPEED_NRMSE_WHY),
        check("uncontrolled_low_speed_sensor_nrmse", "speed sweep", max(low["sensor_nrmse"]), 1.5 * LOW_SPEED_NRMSE,
              max(low["sensor_nrmse"]) <= 1.5 * LOW_SPEED_NRMSE,
              "sensor voltages at the low speed: slope differences across each patch, one derivative "
              "more sensitive than displacements (1.5x the displacement tolerance)"),
        check("uncontrolled_paper_speed_lag", "uncontrolled response", lag, LAG_FRACTION, lag <= LAG_FRACTION,
              "phase of the steady cycle at the paper's speed by cross-correlation, fraction of a period; "
              "the KED gap at this speed is in amplitude, not timing"),
        check("speed_sweep_gap_grows_with_speed", "speed sweep", float(np.min(np.diff(nr))), 0.0,
              bool(np.all(np.diff(nr) > 0)),
              "the native-vs-Exudyn NRMSE must grow with crank speed (value: smallest increase): the "
              "difference is the KED model's missing geometric stiffening by axial inertia forces, "
              "which scale with speed^2"),
    ]


LOW_SPEED_NRMSE_WHY = (
    "inertia loads 16x smaller than at 398 rpm make the missing geometric stiffening negligible; "
    "native S-doubling < 0.2 %, Exudyn step < 0.1 %, measured 0.4-0.7 %; 2 % = 3x margin")


def closed_loop_checks(cl: dict) -> list:
    """Checks on the closed loop: stable and bounded on the Exudyn plant, effective on both."""
    lim = cl["actuator_limit_V"]
    red_n = min(cl["reduction_of_last_cycle_peak"]["native"].values())
    red_e = min(cl["reduction_of_last_cycle_peak"]["exudyn"].values())
    return [
        check("closed_loop_exudyn_bounded", "closed loop", cl["max_abs_voltage_V"]["exudyn"], lim,
              cl["exudyn_finite"] and cl["max_abs_voltage_V"]["exudyn"] <= lim * (1 + 1e-12),
              "the native controller on the Exudyn plant stays finite with voltages within the limit"),
        check("closed_loop_reduces_native", "closed loop", red_n, 0.0, red_n > 0,
              "last-cycle peak of the coupler midpoint, controlled vs uncontrolled, native plant (min over X, Y)"),
        check("closed_loop_reduces_exudyn", "closed loop", red_e, 0.0, red_e > 0,
              "the same reduction on the Exudyn plant: the controller designed on the native model "
              "works on the independent model"),
    ]
