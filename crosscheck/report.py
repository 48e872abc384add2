"""The cross-check report: Markdown with tables, PNG figures, and results.json."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from crosscheck import figures as figs
from crosscheck.outputs import json_text, write_atomic
from crosscheck.scenarios import MATCHED


def _fig_frequencies(fr: dict, out: Path) -> Path:
    plt = figs.plt
    fine = fr["meshes"][-1]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    a = np.asarray(fr["angles_deg"])
    for j in range(fr["count"]):
        axes[0].plot(a, fr["native"][fine][:, j], "k-o", ms=3, lw=0.8, label="native" if j == 0 else None)
        axes[0].plot(a, fr["exudyn"][fine][:, j], "r--x", ms=4, lw=0.8, label="Exudyn" if j == 0 else None)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("crank angle (deg)")
    axes[0].set_ylabel("frozen natural frequency (Hz)")
    axes[0].set_title(f"first {fr['count']} modes, mesh {fine}", fontsize=10)
    axes[0].legend(fontsize=8)
    d = np.abs(fr["exudyn"][fine] - fr["native"][fine]) / fr["native"][fine]
    dn = np.abs(fr["exudyn"][fine] - fr["native_no_rotary_inertia"][fine]) / fr["native_no_rotary_inertia"][fine]
    for j in range(fr["count"]):
        axes[1].semilogy(a, d[:, j], "-o", ms=3, lw=0.8, label=f"mode {j + 1}")
        axes[1].semilogy(a, dn[:, j], ":x", ms=3, lw=0.8, color=axes[1].lines[-1].get_color())
    axes[1].set_xlabel("crank angle (deg)")
    axes[1].set_ylabel("relative difference")
    axes[1].set_title("solid: native vs Exudyn; dotted: native without rho*I", fontsize=9)
    axes[1].legend(fontsize=7, ncol=2)
    return figs.save(fig, out / "frequencies.png")


def _fig_convergence(fr: dict, out: Path) -> Path:
    plt = figs.plt
    fig, ax = plt.subplots(figsize=(6, 4))
    meshes = [m for m in fr["meshes"] if m != "paper"]
    n = np.array([int(m) for m in meshes])
    lim = 0.5 * (fr["native_no_rotary_inertia_limit"] + fr["exudyn_limit"])
    for side, style in (("native_no_rotary_inertia", "k-o"), ("exudyn", "r--x")):
        err = [np.max(np.abs(fr[side][m] - lim) / lim) for m in meshes]
        ax.loglog(n, err, style, label=side.replace("_", " "))
    ax.loglog(n, np.max([np.max(np.abs(fr["native_no_rotary_inertia"][meshes[0]] - lim) / lim), 1e-12])
              * (n / n[0]) ** -4.0, "b:", label="slope -4")
    ax.set_xlabel("elements per link (+ patch-end nodes)")
    ax.set_ylabel("max rel. distance to the common limit")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return figs.save(fig, out / "convergence.png")


#: Line styles of the native variants in the figures.
VARIANT_STYLE = {"none": ("b-", "native KED (no geometric stiffness)"),
                 "quasi_static": ("g-.", "native, quasi-static geometric stiffness"),
                 "dynamic": ("k-", "native, dynamic geometric stiffness (matched)")}


def _fig_response(unc: dict, out: Path) -> Path:
    plt = figs.plt
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for j, ax in enumerate(axes):
        for v, cmp_ in unc["native"].items():
            style, label = VARIANT_STYLE[v]
            ax.plot(cmp_["time"], cmp_["native_mid"][:, j] * 1e3, style, lw=0.9, label=label)
        ax.plot(unc["time"], unc["exudyn_mid"][:, j] * 1e3, "r--", lw=1.0, label="Exudyn ANCF")
        ax.set_ylabel(f"{'XY'[j]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[0].set_title(f"steady uncontrolled cycle, coupler midpoint, {unc['rpm']:g} rpm", fontsize=10)
    axes[-1].set_xlabel("time in the cycle (s)")
    return figs.save(fig, out / "response_uncontrolled.png")


def _fig_closed_loop(cl: dict, links, out: Path) -> list:
    plt = figs.plt
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(cl["time"], cl["exudyn_uncontrolled_mid"][:, j] * 1e3, "r:", lw=1.0, label="Exudyn uncontrolled")
        for v, nat in cl["native"].items():
            style, label = VARIANT_STYLE[v]
            ax.plot(cl["time"], nat["mid"][:, j] * 1e3, style, lw=0.9, label=label + ", controlled")
        ax.plot(cl["time"], cl["exudyn_mid"][:, j] * 1e3, "r--", lw=1.0, label="Exudyn controlled")
        ax.set_ylabel(f"{'XY'[j]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    axes[-1].set_xlabel("time (s)")
    p1 = figs.save(fig, out / "response_closed_loop.png")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    nat = cl["native"][MATCHED] if MATCHED in cl["native"] else next(iter(cl["native"].values()))
    for i, link in enumerate(links):
        ax.plot(cl["time"], nat["voltages"][:, i], "-", lw=0.9, label=f"native {link}")
        ax.plot(cl["time"], cl["exudyn_voltages"][:, i], "--", lw=0.9, label=f"Exudyn {link}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"actuator voltage (V), native: {nat['geometric_stiffness']}")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    return [p1, figs.save(fig, out / "voltages_closed_loop.png")]


def _fig_sweep(sweep: list, out: Path) -> Path:
    plt = figs.plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    rpm = np.array([s["rpm"] for s in sweep])
    for v in sweep[0]["native"]:
        style, label = VARIANT_STYLE[v]
        nr = [max(s["native"][v]["nrmse"].values()) for s in sweep]
        pk = [max(abs(d) for d in s["native"][v]["peak_difference"].values()) for s in sweep]
        axes[0].semilogy(rpm, nr, style + "o", ms=4, label=label)
        axes[1].semilogy(rpm, pk, style + "o", ms=4, label=label)
    if any("discretisation" in s for s in sweep):
        rd = [s["rpm"] for s in sweep if "discretisation" in s]
        ed = [max(s["discretisation"]["estimate"].values()) for s in sweep if "discretisation" in s]
        axes[0].semilogy(rd, ed, "mx", ms=8, label="estimated discretisation error")
    axes[0].set_ylabel("NRMSE vs Exudyn, steady cycle (max of X, Y)")
    axes[1].set_ylabel("|peak difference| vs Exudyn (max of X, Y)")
    for ax in axes:
        ax.set_xlabel("crank speed (rpm)")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    return figs.save(fig, out / "speed_sweep.png")


def _fixed(fp) -> str:
    if not fp:
        return ""
    return f"{fp['iterations']} it., change {fp['strain_change']:.1e}"


def _estimate(s) -> str:
    if "discretisation" not in s:
        return "not estimated at this speed"
    e = s["discretisation"]["estimate"]
    return f"{e['x']:.4f} / {e['y']:.4f}"


def _discretisation_lines(unc) -> list:
    if "discretisation" not in unc:
        return []
    d = unc["discretisation"]
    rows = [[k.replace("_", " "), f"{d[k]['x']:.4f}", f"{d[k]['y']:.4f}"]
            for k in ("native_time", "native_mesh", "exudyn_time", "exudyn_mesh")]
    rows.append(["estimated error of the compared pair", f"{d['estimate']['x']:.4f}", f"{d['estimate']['y']:.4f}"])
    return [f"Solution verification at {unc['rpm']:g} rpm (native variant {d['geometric_stiffness']}): "
            + d["how"] + ".", "", _table(rows, ["refinement", "NRMSE X", "NRMSE Y"]), ""]


def _tol(x) -> str:
    return "not set" if x is None else f"{x:.1e}"


def _table(rows, head) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(out: Path, results: dict, data: dict, cfg) -> list:
    """Write report.md, the figures and results.json into `out`; return the paths."""
    out.mkdir(parents=True, exist_ok=True)
    fr, unc, cl, sweep = data["frequencies"], data["uncontrolled"], data["closed_loop"], data["sweep"]
    figures = [_fig_frequencies(fr, out), _fig_convergence(fr, out), _fig_response(unc, out),
               *_fig_closed_loop(cl, [p.link for p in cfg.actuators], out), _fig_sweep(sweep, out)]
    checks = results["checks"]
    n_fail = sum(not c["passed"] for c in checks)
    md = [f"# flexlink cross-check: native KED model vs Exudyn ({results['settings']['name']})", "",
          f"**{len(checks) - n_fail} of {len(checks)} checks passed.**" + ("" if not n_fail else " FAILED checks are listed first."), ""]
    order = sorted(checks, key=lambda c: c["passed"])
    md.append(_table([[c["name"], "PASS" if c["passed"] else "**FAIL**", f"{c['value']:.3g}", f"{c['tolerance']:.3g}", c["why"]]
                      for c in order], ["check", "result", "value", "tolerance", "why"]))
    fine = fr["meshes"][-1]
    md += ["", "## Frozen frequencies (crank locked, linkage at rest)", "",
           f"Paired by shape (MAC). Hz at mesh {fine}: native (with rho*I) / native without rho*I / Exudyn.", ""]
    rows = []
    for i, a in enumerate(fr["angles_deg"]):
        rows.append([a] + [f"{fr['native'][fine][i, j]:.3f} / {fr['native_no_rotary_inertia'][fine][i, j]:.3f} / "
                           f"{fr['exudyn'][fine][i, j]:.3f}" for j in range(fr["count"])])
    md.append(_table(rows, ["angle (deg)"] + [f"mode {j + 1}" for j in range(fr["count"])]))
    md += ["", "Largest relative difference per mesh (all angles and modes):", ""]
    md.append(_table([[m, f"{np.max(np.abs(fr['exudyn'][m] - fr['native'][m]) / fr['native'][m]):.2e}",
                       f"{np.max(np.abs(fr['exudyn'][m] - fr['native_no_rotary_inertia'][m]) / fr['native_no_rotary_inertia'][m]):.2e}",
                       f"{fr['mac_min'][m]:.4f}"] for m in fr["meshes"]],
                     ["mesh", "native vs Exudyn", "native w/o rho*I vs Exudyn", "min MAC"]))
    md += ["", "The paper mesh of the native model integrates each patch over part of an element; a cubic "
           "element cannot change its curvature at the patch ends, so that mesh is stiff (its first "
           "frequency is several % above the converged one). Exudyn's 'paper' mesh has nodes at the "
           "patch ends. With nodes at the patch ends both models converge at h^4 to the same limit; the "
           "remaining difference is the rotary inertia (rho*I) that KED includes and the ANCF cable does not.",
           "", "![frequencies](frequencies.png)", "", "![convergence](convergence.png)", ""]
    md += ["## Uncontrolled response (stiffness-proportional damping on both sides)", "",
           f"Mesh {unc['mesh']} (patch-end nodes) on both; native: Radau IIA collocation, "
           f"{unc['native_subintervals']} steps per cycle, steady cycle by Newton-Krylov shooting (the `dynamic` "
           f"variant: fixed point of its own axial strains at the collocation stages); Exudyn: generalized-alpha, "
           f"T/{unc['exudyn_steps_per_cycle']}, cycle {unc['exudyn_cycles']} of a run from the same start, the "
           f"first whose change from the previous cycle is at most {_tol(unc['exudyn_steady_tolerance'])} "
           f"(NRMSE; measured {_tol(unc['exudyn_last_cycle_change'])}). `none` is the paper's KED; the difference "
           f"of `none` from Exudyn is the measured model-form error of the KED assumption, `{MATCHED}` is the "
           "matched-physics comparison.", "",
           _table([[v, ax.upper(), f"{c['native_peak_m'][ax] * 1e3:.4f}", f"{c['exudyn_peak_m'][ax] * 1e3:.4f}",
                    f"{c['nrmse'][ax]:.4f}", f"{c['peak_difference'][ax]:+.4f}", f"{c['lag_s'][ax] * 1e3:.3f}",
                    _fixed(c["fixed_point"])]
                   for v, c in unc["native"].items() for ax in "xy"],
                  ["geometric stiffness", "axis", "native peak (mm)", "Exudyn peak (mm)", "NRMSE", "peak diff",
                   "lag (ms)", "fixed point"]),
           "", *_discretisation_lines(unc), "![uncontrolled](response_uncontrolled.png)", ""]
    md += ["## Speed sweep: model-form error of KED and the matched comparison", "",
           _table([[f"{s['rpm']:g}", v, f"{s['native'][v]['nrmse']['x']:.4f}", f"{s['native'][v]['nrmse']['y']:.4f}",
                    f"{s['native'][v]['peak_difference']['x']:+.4f}", f"{s['native'][v]['peak_difference']['y']:+.4f}",
                    f"{s['native'][v]['native_peak_m']['x'] * 1e3:.4f}", f"{s['exudyn_peak_m']['x'] * 1e3:.4f}",
                    _estimate(s), f"{s['exudyn_cycles']} ({_tol(s['exudyn_last_cycle_change'])})"]
                   for s in sweep for v in s["native"]],
                  ["rpm", "geometric stiffness", "NRMSE X", "NRMSE Y", "peak diff X", "peak diff Y",
                   "native peak X (mm)", "Exudyn peak X (mm)", "est. discretisation error",
                   "Exudyn cycles (last change)"]),
           "", SWEEP_EXPLANATION, "", "![sweep](speed_sweep.png)", ""]
    md += ["## Closed loop: native controller on both plants", "",
           f"Controller designed on the native paper-mesh model (S = {cl['subintervals']} gain sets per cycle, "
           f"stiffness damping, no geometric stiffness); {cl['cycles']} cycle(s) from the paper's start, plants "
           f"propagated with S = {cl['plant_subintervals']}; actuator limit +-{cl['actuator_limit_V']:g} V (the "
           "native plant holds saturated voltages over a subinterval; the Exudyn plant evaluates the controller "
           "inside every Newton iteration). Peaks and reductions over the last cycle.", "",
           _table([[f"native, {v}", f"{n['peak_m']['uncontrolled']['x'] * 1e3:.4f}", f"{n['peak_m']['controlled']['x'] * 1e3:.4f}",
                    f"{n['reduction_of_last_cycle_peak']['x']:.2%}", f"{n['reduction_of_last_cycle_peak']['y']:.2%}",
                    f"{n['response_nrmse']['x']:.4f} / {n['response_nrmse']['y']:.4f}",
                    f"{n['uncontrolled_response_nrmse']['x']:.4f} / {n['uncontrolled_response_nrmse']['y']:.4f}",
                    ", ".join(f"{e:.3f}" for e in n["voltage_nrmse"]), f"{n['saturated_fraction']:.2f}"]
                   for v, n in cl["native"].items()]
                  + [["Exudyn", f"{cl['exudyn_peak_m']['uncontrolled']['x'] * 1e3:.4f}",
                      f"{cl['exudyn_peak_m']['controlled']['x'] * 1e3:.4f}",
                      f"{cl['exudyn_reduction_of_last_cycle_peak']['x']:.2%}",
                      f"{cl['exudyn_reduction_of_last_cycle_peak']['y']:.2%}", "", "", "", ""]],
                  ["plant", "uncontrolled peak X (mm)", "controlled peak X (mm)", "reduction X", "reduction Y",
                   "controlled NRMSE X / Y vs Exudyn", "uncontrolled NRMSE X / Y", "voltage NRMSE", "saturated"]),
           "", "![closed loop](response_closed_loop.png)", "", "![voltages](voltages_closed_loop.png)", ""]
    tm = results["timing_s"]
    md += ["## Speed", "", _table([[k, f"{v:.3g}"] for k, v in tm["detail"].items()], ["what", "seconds"]),
           "", f"Native / Exudyn wall time for the same steady uncontrolled cycle: {tm['ratio_native_to_exudyn']:.3g}.", "",
           *_benchmark_lines(results["benchmarks"]),
           "## Versions", "", _table([[k, v] for k, v in results["versions"].items()], ["package", "version"]), ""]
    write_atomic(out / "report.md", "\n".join(md) + "\n")
    write_atomic(out / "results.json", json_text(results))
    return [out / "report.md", out / "results.json", *figures]


def _benchmark_lines(b: dict) -> list:
    def fmt(v):
        return "not measured" if v is None else f"{v:.3g}"
    lines = ["## Targets of the fast propagation (issue 11)", "",
             _table([[w, fmt(v), g, "" if m is None else ("met" if m else "**not met**")] for w, v, g, m in b["targets"]],
                    ["target", "measured", "goal", ""]), ""]
    if "cost_vs_dof" not in b:
        return lines + ["The other targets are measured by `flexlink bench --out DIR` and shown here with "
                        "`flexlink crosscheck --bench DIR/bench.json`.", ""]
    d, st = b["cost_vs_dof"], b["steady_uncontrolled_mesh4"]
    ex = st.get("exudyn", {})
    lines += [f"From `flexlink bench` (medians in one process; load average {fmt(b['load_average'][0])} at its start, "
              f"{fmt(b['load_average'][1])} at its end). Steady cycle at mesh 4: native {fmt(st['cpu_s'])} s CPU / "
              f"{fmt(st['wall_s'])} s wall ({st['steps']} Radau steps, error {st['error']:.1e}); Exudyn "
              f"{ex.get('cycles', '-')} cycles {fmt(ex.get('cpu_s'))} s CPU / {fmt(ex.get('wall_s'))} s wall (it repeats "
              f"its cycle to {st['tolerance']:g} after {ex.get('cycles_to_repeat_within_tolerance', '-')} cycles); "
              f"before: the paper scheme at S = 1440, {fmt(st['paper_scheme_S1440']['cpu_s'])} s CPU, error "
              f"{st['paper_scheme_S1440']['error']:.1e}.", "",
              _table([[m, r["dof"], fmt(r["cpu_s"]), fmt(r["wall_s"])] for m, r in d["by_mesh"].items()],
                     ["elements per link", "DOF", f"steady state, {d['steps']} steps: CPU s", "wall s"]),
              "", f"Fitted exponent of cost ~ DOF^p: {fmt(d['fitted_exponent'])} (CPU), "
              f"{fmt(d['fitted_exponent_wall'])} (wall).", ""]
    if b.get("figure"):
        lines += [f"![cost against DOF]({b['figure']})", ""]
    return lines


SWEEP_EXPLANATION = (
    "KED linearises the elastic motion about the prescribed rigid motion and keeps no geometric "
    "stiffness: the axial forces that the inertia loads put into the links (~ speed^2) change their "
    "bending stiffness in the nonlinear Exudyn model but not in KED. The `none` rows are therefore the "
    "measured model-form error of the paper's KED assumption; the `quasi_static` rows add the "
    "stiffening of the axial forces of the static response to the rigid-body inertia loads, the "
    "`dynamic` rows that of the response's own axial forces (fixed point over the cycle), the physics "
    "the Exudyn beams have. At 398 rpm the 10th crank harmonic (66 Hz) lies inside the band of the "
    "first frozen mode over the cycle (65-79 Hz), so the response is sensitive to small frequency "
    "shifts; at 600 rpm the harmonics sit closer still.")
