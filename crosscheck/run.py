"""The main job: run every scenario, evaluate the checks, write the report."""

from __future__ import annotations

import platform
import sys
import time
from importlib import metadata

from crosscheck import checks as ck
from crosscheck import scenarios as sc
from crosscheck.report import write_report
from native_model.parameters import Config


def versions() -> dict:
    """Versions of the packages the results depend on."""
    out = {}
    for pkg in ("flexlink", "exudyn", "casadi", "numpy", "scipy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    out["python"] = platform.python_version()
    return out


def run_crosscheck(cfg: Config, settings: sc.Settings, out, progress=None, exudyn_cfg: Config | None = None):
    """Run the cross-check; return ``(results, paths)``. ``results["checks"]`` lists every check.

    ``exudyn_cfg`` replaces the configuration of the Exudyn side of the frequency scenario
    (a test uses it to show that a perturbed model fails).
    """
    say = progress or (lambda msg: print(f"[crosscheck] {msg}", file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    fr = sc.frozen_frequencies(cfg, settings, exudyn_cfg, say)
    paper_rpm = cfg.operation.crank_speed_rpm
    done = {}
    unc = sc.uncontrolled_response(cfg, settings, paper_rpm, say)
    done[paper_rpm] = unc
    sweep = sc.speed_sweep(cfg, settings, done, say)
    cl = sc.closed_loop(cfg, settings, say)
    checks = (ck.frequency_checks(fr) + ck.response_checks(unc, sweep, min(settings.sweep_rpm), paper_rpm)
              + ck.closed_loop_checks(cl))
    tn, te = unc["timing_s"]["native"], unc["timing_s"]["exudyn"]
    native_total = tn["precompute"] + tn["steady_state"]
    timing = {
        "native": native_total, "exudyn": te["total"],
        "ratio_native_to_exudyn": native_total / te["total"],
        "detail": {
            "native: model (mesh, element constants, structure)": tn["precompute"],
            "native: propagators and steady cycle": tn["steady_state"],
            "native: one more crank cycle (march)": tn["per_cycle"],
            f"Exudyn: {unc['exudyn_cycles']} cycles to steady state": te["total"],
            "Exudyn: per crank cycle": te["per_cycle"],
            "Exudyn closed loop: per crank cycle": cl["timing_s"]["exudyn_per_cycle"],
            "whole cross-check": time.perf_counter() - t0,
        },
    }
    results = {
        "settings": {"name": settings.name, **{k: v for k, v in settings.__dict__.items() if k != "name"}},
        "checks": checks,
        "frequencies": {k: fr[k] for k in ("angles_deg", "meshes", "count", "native", "native_no_rotary_inertia",
                                           "exudyn", "mac_min", "native_limit", "native_no_rotary_inertia_limit",
                                           "exudyn_limit")},
        "responses": {
            "uncontrolled": {k: unc[k] for k in ("rpm", "mesh", "nrmse", "peak_difference", "lag_s", "sensor_nrmse",
                                                 "native_peak_m", "exudyn_peak_m", "native_floquet_max_abs")},
            "speed_sweep": sweep,
            "closed_loop": {k: cl[k] for k in ("cycles", "reduction_of_last_cycle_peak", "native_peak_m", "exudyn_peak_m",
                                               "response_nrmse", "uncontrolled_response_nrmse", "voltage_nrmse", "max_abs_voltage_V",
                                               "saturated_fraction_native")},
        },
        "timing_s": timing,
        "versions": versions(),
    }
    paths = write_report(out, results, {"frequencies": fr, "uncontrolled": unc, "closed_loop": cl, "sweep": sweep}, cfg)
    return results, paths
