"""The main job: run every scenario, evaluate the checks, write the report."""

from __future__ import annotations

import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from crosscheck import checks as ck
from crosscheck import scenarios as sc
from crosscheck.outputs import write_atomic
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


def benchmarks(bench: dict | None, make_run_s: float, quick: bool = False) -> dict:
    """The benchmark section of the results: the targets of a ``flexlink bench`` result
    `bench` (None: not given) with this cross-check's own wall time as the make run target
    (`quick`: a quick cross-check's, shown but not judged)."""
    from crosscheck.commands.bench import MAKE_RUN_LABEL, TARGETS, target_rows

    if bench is None:
        goal = TARGETS["make_run_s"][0]
        return {"targets": [[MAKE_RUN_LABEL[quick], make_run_s, f"<= {goal:g}", None if quick else make_run_s <= goal]]}
    return {"targets": target_rows(bench, make_run_s, quick), "cost_vs_dof": bench["steady_cost_vs_dof"],
            "steady_uncontrolled_mesh4": bench["steady_uncontrolled_mesh4"],
            "load_average": [bench.get("load_average_start"), bench.get("load_average_end")]}


def run_crosscheck(cfg: Config, settings: sc.Settings, out, progress=None, exudyn_cfg: Config | None = None,
                   jobs: int = 1, bench: dict | None = None, bench_figure: Path | None = None):
    """Run the cross-check; return ``(results, paths)``. ``results["checks"]`` lists every check.

    ``exudyn_cfg`` replaces the configuration of the Exudyn side of the frequency scenario
    (a test uses it to show that a perturbed model fails). `jobs` worker processes run the
    independent solver runs (:func:`crosscheck.scenarios.run_tasks`; the results do not
    depend on it). `bench`: the results of ``flexlink bench`` to show in the report, with
    its cost-against-DOF plot `bench_figure` (copied next to the report).
    """
    say = progress or (lambda msg: print(f"[crosscheck] {msg}", file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    paper_rpm = cfg.operation.crank_speed_rpm
    say("closed loop: native controller design; then every solver run "
        f"({jobs} worker process{'es' if jobs > 1 else ''})")
    cl_tasks = sc.closed_loop_tasks(cfg, settings)
    speeds = sorted(set(settings.sweep_rpm) | {paper_rpm}, reverse=True)
    unc_tasks = {}
    for rpm in speeds:
        unc_tasks.update(sc._uncontrolled_tasks(cfg, settings, rpm, None, sc.VARIANTS))
    tasks = {("frozen frequencies",): (sc.frozen_frequencies, (cfg, settings, exudyn_cfg, sc._silent)),
             **cl_tasks, **unc_tasks}
    done = sc.run_tasks(sc.longest_first(tasks), jobs, say)
    fr = done[("frozen frequencies",)]
    by_rpm = {rpm: sc._uncontrolled_result(cfg, settings, rpm, sc.VARIANTS, done) for rpm in speeds}
    unc = by_rpm[paper_rpm]
    sweep = sc.speed_sweep(cfg, settings, by_rpm, say)
    cl = sc.closed_loop_result(cfg, settings, done)
    size = "quick" if settings.name == "quick" else "full"
    checks = (ck.frequency_checks(fr) + ck.response_checks(unc, sweep, min(settings.sweep_rpm), paper_rpm, size)
              + ck.closed_loop_checks(cl, size))
    tn, te = unc["timing_s"]["native"], unc["timing_s"]["exudyn"]
    timing = {
        "native": tn["none"], "exudyn": te["total_cpu"],
        "ratio_native_to_exudyn": tn["none"] / te["total_cpu"],
        "detail": {
            **{f"native steady cycle at {paper_rpm:g} rpm, geometric stiffness {v} (CPU)": t for v, t in tn.items()},
            f"Exudyn: {unc['exudyn_cycles']} cycles to steady state (CPU)": te["total_cpu"],
            "Exudyn: per crank cycle": te["per_cycle"],
            **{f"native closed loop, {cl['cycles']} cycles x 2 runs, plant {v} (CPU)": t
               for v, t in cl["timing_s"]["native_cpu"].items()},
            f"Exudyn closed loop, {cl['cycles']} cycles (CPU)": cl["timing_s"]["exudyn_cpu"],
            "Exudyn closed loop: per crank cycle": cl["timing_s"]["exudyn_per_cycle"],
            "whole cross-check (wall)": time.perf_counter() - t0,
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
        "benchmarks": benchmarks(bench, timing["detail"]["whole cross-check (wall)"], settings.name == "quick"),
        "versions": versions(),
    }
    extra = []
    if bench_figure is not None and Path(bench_figure).is_file():
        extra.append(write_atomic(Path(out) / "cost_vs_dof.png", Path(bench_figure).read_bytes()))
        results["benchmarks"]["figure"] = "cost_vs_dof.png"
    paths = write_report(out, results, {"frequencies": fr, "uncontrolled": unc, "closed_loop": cl, "sweep": sweep}, cfg)
    return results, paths + extra
