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
    unc = sc.uncontrolled_response(cfg, settings, paper_rpm, say, variants=sc.VARIANTS)
    done[paper_rpm] = unc
    sweep = sc.speed_sweep(cfg, settings, done, say)
    cl = sc.closed_loop(cfg, settings, say)
    size = "quick" if settings.name == "quick" else "full"
    checks = (ck.frequency_checks(fr) + ck.response_checks(unc, sweep, min(settings.sweep_rpm), paper_rpm, size)
              + ck.closed_loop_checks(cl, size))
    tn, te = unc["timing_s"]["native"], unc["timing_s"]["exudyn"]
    timing = {
        "native": tn["none"], "exudyn": te["total"],
        "ratio_native_to_exudyn": tn["none"] / te["total"],
        "detail": {
            **{f"native steady cycle at {paper_rpm:g} rpm, geometric stiffness {v}": t for v, t in tn.items()},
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
            "uncontrolled": {"rpm": unc["rpm"], "mesh": unc["mesh"], "matched_variant": sc.MATCHED,
                             "native": {v: {k: c[k] for k in sc.COMPARISON_KEYS} for v, c in unc["native"].items()},
                             **({"discretisation": unc["discretisation"]} if "discretisation" in unc else {})},
            "speed_sweep": sweep,
            "closed_loop": {**{k: cl[k] for k in ("cycles", "subintervals", "plant_subintervals", "exudyn_peak_m",
                                                  "exudyn_reduction_of_last_cycle_peak", "exudyn_max_abs_voltage_V")},
                            "native": {v: {k: x for k, x in n.items() if k not in ("mid", "voltages")}
                                       for v, n in cl["native"].items()}},
        },
        "timing_s": timing,
        "versions": versions(),
    }
    paths = write_report(out, results, {"frequencies": fr, "uncontrolled": unc, "closed_loop": cl, "sweep": sweep}, cfg)
    return results, paths
