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


#: Matched-physics steady NRMSE (native ``dynamic`` vs Exudyn, max of X and Y) allowed at each
#: speed, per cross-check size, with the measurement it comes from. Full: mesh 4, native
#: Radau 180 steps per cycle, Exudyn T/2000 run until a cycle changes by <= 1e-4 (5, 7, 11, 15
#: cycles at 100, 200, 398, 600 rpm); Exudyn's own discretisation error by refinement at 398 /
#: 600 rpm: T/4000 changes its cycle by 0.09 % / 0.21 %, mesh 8 by 0.03 % / 0.27 %; the native
#: mesh 8 changes the 398 rpm NRMSE from 2.12 % to 2.09 %. (Until 2026-12 the native side ran
#: the paper scheme at S = 1440, itself 0.3-0.7 % of the peak off the converged cycle; the
#: NRMSE values moved by < 0.1 % with the converged Radau cycle.) Quick: mesh 2, 120 Radau steps.
MATCHED_STEADY_NRMSE = {
    "full": {
        100.0: (0.01, "the goal 1 %; measured 0.02 % X / 0.04 % Y, below the discretisation errors of both "
                      "solvers (0.1-0.3 %)"),
        200.0: (0.01, "the goal 1 %; measured 0.07 % X / 0.14 % Y, of the order of the discretisation errors"),
        398.0: (0.03, "measured 2.05 % X / 2.01 % Y, 10x the discretisation errors of both solvers: physics "
                      "the linear dynamic-geometric-stiffness model does not have: its running frequencies "
                      "differ from Exudyn's tangent about the steady cycle by 0.27 % RMS (running_eigenvalues_"
                      "steady_cycle), and a 0.27 % frequency shift alone moves the native cycle by 1.85 % / "
                      "1.47 % (docs/verification.md); 3 % is 1.4x the measured value; the goal 1 % is not "
                      "reached; KED (none) is at 13 %"),
        600.0: (0.30, "measured 17.6 % X / 21.9 % Y (KED: 119 %), far above the discretisation errors: the "
                      "remaining physics is large at 600 rpm (harmonics next to the first frozen mode); "
                      "0.30 is 1.4x the measured value; the goal 3 % is not reached"),
    },
    "quick": {
        100.0: (0.01, "the goal 1 %; measured 0.04 % (mesh 2; 0.28 % with 8 fixed Exudyn cycles)"),
        398.0: (0.06, "measured 4.1 % at the quick sizes with 8 fixed Exudyn cycles and the paper scheme at "
                      "S = 720 (2.06 % with Exudyn to its steady state and 120 Radau steps; 2.05 % at the "
                      "full sizes); KED (none) is at 13.5 %"),
    },
}


def matched_steady_check(s: dict, variant: str = "dynamic", size: str = "quick") -> dict:
    """The steady-cycle NRMSE check of one sweep entry for the native `variant` (the matched
    one by default; a test runs it on ``none`` to show that the paper's KED fails it) with
    the tolerances of the cross-check `size` (``"full"`` or ``"quick"``)."""
    rpm = s["rpm"]
    tol, why = MATCHED_STEADY_NRMSE[size][rpm]
    value = max(s["native"][variant]["nrmse"].values())
    return check(f"uncontrolled_matched_nrmse_{rpm:g}rpm", "speed sweep", value, tol, value <= tol,
                 f"steady coupler midpoint X, Y at {rpm:g} rpm, native geometric stiffness {variant} vs "
                 f"Exudyn; {why}")


def response_checks(unc: dict, sweep: list, low_rpm: float, paper_rpm: float, size: str = "full") -> list:
    """Checks on the uncontrolled responses: the matched NRMSE at every speed of the sweep
    that has a tolerance, the low-speed sensor voltages and the phase at the paper's speed."""
    from crosscheck.scenarios import MATCHED

    by = {s["rpm"]: s for s in sweep}
    low = by[low_rpm]["native"][MATCHED]
    period = 60.0 / paper_rpm
    m = unc["native"][MATCHED]
    lag = max(abs(m["lag_s"]["x"]), abs(m["lag_s"]["y"])) / period
    out = [matched_steady_check(s, MATCHED, size) for s in sweep if s["rpm"] in MATCHED_STEADY_NRMSE[size]]
    return out + [
        check("uncontrolled_low_speed_sensor_nrmse", "speed sweep", max(low["sensor_nrmse"]), LOW_SPEED_SENSOR_NRMSE,
              max(low["sensor_nrmse"]) <= LOW_SPEED_SENSOR_NRMSE,
              f"sensor voltages at {low_rpm:g} rpm (matched variant): slope differences across each patch, one "
              "derivative more sensitive than displacements; " + LOW_SPEED_SENSOR_WHY),
        check("uncontrolled_paper_speed_lag", "uncontrolled response", lag, LAG_FRACTION, lag <= LAG_FRACTION,
              "phase of the steady cycle at the paper's speed (matched variant) by cross-correlation, "
              "fraction of a period"),
    ]


#: Closed-loop checks (native ``dynamic`` plant vs Exudyn plant, from the paper's start), per
#: cross-check size: ``(tolerance, reason)`` for the coupler-midpoint NRMSE (max of X, Y), the
#: actuator-voltage NRMSE (max over the actuators) and the difference of the last-cycle peak
#: reductions (absolute, max of X, Y). Full: 3 cycles, plant S = 1440; quick: 1 cycle, S = 720.
CLOSED_LOOP = {
    "full": {
        "response": (0.07, "measured 4.9 % X / 4.8 % Y (KED: 38 % / 43 %, quasi-static 12 %), 1.4x; the "
                           "start-up transient carries more of the remaining physics than the steady cycle "
                           "(2.1 %); the goal 3 % is not reached"),
        "voltage": (0.025, "measured 1.6 % (the saturating voltages are +-500 V on both plants most of the "
                           "time), 1.4x"),
        "reduction": (0.02, "measured 0.4 % X / 0.1 % Y (Exudyn 24.5 % / 7.0 %, native 24.9 % / 6.9 %); 2 % "
                            "is 5x, the peak of one cycle being one sample of a transient"),
    },
    "quick": {
        "response": (0.25, "measured 14 % X / 17 % Y over the first cycle alone (start-up dominated; KED "
                           "45 %), 1.5x"),
        "voltage": (0.035, "measured 2.3 %, 1.5x"),
        "reduction": (0.25, "measured 0.2 % X / 16.8 % Y: the first cycle's peak is the start-up transient's, "
                            "so the reduction agrees only loosely there (full: 3 cycles, 0.4 %)"),
    },
}


def closed_loop_checks(cl: dict, size: str = "full") -> list:
    """Checks on the closed loop from the start, matched native plant vs Exudyn plant, with
    the tolerances of the cross-check `size`."""
    from crosscheck.scenarios import MATCHED

    n = cl["native"][MATCHED]
    resp = max(n["response_nrmse"].values())
    volt = max(n["voltage_nrmse"])
    red = max(abs(cl["exudyn_reduction_of_last_cycle_peak"][ax] - n["reduction_of_last_cycle_peak"][ax]) for ax in "xy")
    tols = CLOSED_LOOP[size]
    (t_r, w_r), (t_v, w_v), (t_d, w_d) = tols["response"], tols["voltage"], tols["reduction"]
    return [
        check("closed_loop_response_nrmse", "closed loop", resp, t_r, resp <= t_r,
              f"coupler midpoint X, Y over the {cl['cycles']} controlled cycle(s) from the start, native "
              f"{MATCHED} plant vs Exudyn plant; {w_r}"),
        check("closed_loop_voltage_nrmse", "closed loop", volt, t_v, volt <= t_v,
              f"actuator voltages over the same run (max over the actuators); {w_v}"),
        check("closed_loop_reduction_agrees", "closed loop", red, t_d, red <= t_d,
              "last-cycle peak reduction by the controller on the Exudyn plant minus that on the native "
              f"{MATCHED} plant (absolute, max over X, Y); {w_d}"),
    ]


#: Sensor voltages at the low speed: 1.5x the former low-speed displacement tolerance 2 %
#: (a sensor reads a slope difference across its patch, one derivative more sensitive).
LOW_SPEED_SENSOR_NRMSE = 1.5 * 0.02
LOW_SPEED_SENSOR_WHY = "tolerance 1.5 x 2 %; the displacements agree to 0.1 % there"


#: Running eigenvalues at the paper's speed (:mod:`crosscheck.tangent`, mesh 4, 8 crank angles,
#: modes 1-3; tolerances on the relative frequency difference): ``(tolerance, reason)``.
#: Measured at 398 rpm: about the rigid motion native KED vs Exudyn's tangent 5.2e-5 largest
#: (3.9e-5 RMS; damping ratios within 3.7e-5); about the steady cycle Exudyn's tangent moves
#: the modes by up to 3.6 % from the rigid-motion ones (mesh 8: the same to 2e-4), and the
#: native variants differ from it by RMS 1.23 % (none), 0.26 % (quasi_static), 0.27 %
#: (dynamic), largest 3.4 %, 0.70 %, 0.80 %.
RUNNING_EIGENVALUES = {
    "rigid": (2e-4, "both linearise the same undeformed linkage: measured 5.2e-5 (mesh 4; the two "
                    "discretisations' frequency errors are ~1e-4 at mesh 4, Exudyn mesh 8 against native "
                    "mesh 4: 2.0e-4 largest), 4x; a 2 % stiffer coupler moves the coupler-dominated modes ~1e-2"),
    "steady": (0.004, "RMS over angles and modes; measured 0.27 % for the matched (dynamic) native model, "
                      "1.5x; the paper's KED (none) is at 1.23 %: without geometric stiffness the running "
                      "frequencies miss the axial forces' shift of up to 3.6 %; the remaining 0.27 % (0.8 % "
                      "largest, mode 1 at 45 deg) is what the native linear periodic system lacks of the "
                      "nonlinear tangent"),
}


def running_eigenvalue_checks(r: dict, variant: str = "dynamic") -> list:
    """Checks on a :func:`crosscheck.tangent.running_eigenvalue_comparison`: native KED against
    Exudyn's tangent about the rigid motion (largest relative frequency difference) and the
    native `variant` against Exudyn's tangent about its steady cycle (RMS)."""
    (t_r, w_r), (t_s, w_s) = RUNNING_EIGENVALUES["rigid"], RUNNING_EIGENVALUES["steady"]
    rigid, steady = r["rigid"]["max_abs"], r["steady"][variant]["rms"]
    where = f"{r['rpm']:g} rpm, {len(r['angles_deg'])} crank angles, modes 1-{r['modes']}, mesh {r['mesh']}"
    return [
        check("running_eigenvalues_rigid_motion", "running eigenvalues", rigid, t_r, rigid <= t_r,
              f"native KED vs the Exudyn tangent about the rigid motion, {where}; {w_r}"),
        check("running_eigenvalues_steady_cycle", "running eigenvalues", steady, t_s, steady <= t_s,
              f"native geometric stiffness {variant} vs the Exudyn tangent about its steady cycle, {where}; {w_s}"),
    ]
