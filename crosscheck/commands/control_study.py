"""``flexlink control-study``: what the three actuators can do within the limit, and who gets there.

Writes into DIR (built in a temporary folder beside it and renamed into place, so DIR is
either the previous complete result or the new complete one): ``results.json``,
``report.md`` (one row per controller and plant) and the figures ``responses.png``,
``voltages.png`` and ``bound_vs_limit.png``.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from crosscheck.commands._common import add_config_option, config_of
from crosscheck.outputs import print_json, to_jsonable, write_atomic
from native_model.errors import InputError


def add_parser(sub) -> None:
    """Register ``control-study``."""
    p = sub.add_parser("control-study", help="optimal periodic input (the bound), LQR, MPC, observer; report")
    add_config_option(p)
    p.add_argument("--quick", action="store_true",
                   help="coarse cycle (S = 120, hold 2), 6 cycles, no Exudyn plant (CI)")
    p.add_argument("--no-exudyn", action="store_true", help="leave out the Exudyn plant")
    p.add_argument("--out", default="results/control_study", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print results.json on stdout, no progress")
    p.set_defaults(func=run)


def _mm(x):
    return "" if x is None else f"{x * 1e3:.4f}"


def _num(x, fmt):
    return "" if x is None else format(x, fmt)


def report_markdown(res: dict) -> str:
    """The Markdown report of a control study's results."""
    st, des = res["settings"], res["design"]
    lim = st["actuator_limit_V"]
    lines = [
        "# Control study",
        "",
        f"Crank speed {st['crank_speed_rpm']:g} rpm, damping `{st['damping_model']}` (zeta {st['damping_ratio']:g}), "
        f"actuator limit +-{lim:g} V. Design model: mesh `{st['design_mesh']}` ({st['design_dof']} DOF); plants: "
        f"`native` (the design model), `native_fine` (a finer mesh, {st['fine_plant_dof']} DOF: spillover), `exudyn` "
        "(the full-state rows only where it measures the design model's state). The paper's controller is designed on "
        "the paper mesh, as in the paper. "
        f"Controllers sample {st['controller_steps_per_cycle']} times per cycle "
        f"(every {st['controller_step_s'] * 1e3:.3f} ms) and hold their voltages; the paper's controller acts "
        "continuously. Every row starts from the paper's start (zero elastic state at crank angle 0) and is marched "
        f"{st['cycles']} cycles; the steady cycle is the last one.",
        "",
        "## The bound (optimal periodic input, design model)",
        "",
        f"Uncontrolled steady joint peak max(|X|, |Y|) of the coupler midpoint: {_mm(des['open_loop_joint_peak_m'])} mm. "
        "LP (HiGHS) for the peak, QP (qpOASES) for the RMS.",
        "",
        "| limit (V) | joint peak bound (mm) | reduction | X / Y peak of the optimum (mm) | max |V| of the optimum (V) | RMS bound (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for b in des["bound"]:
        lab = "unlimited" if b["limit_V"] is None else f"{b['limit_V']:g}"
        pk = b["peak_optimum_peak_m"]
        lines.append(f"| {lab} | {_mm(b['peak_bound_m'])} | {b['peak_reduction']:.1%} | {_mm(pk['x'])} / {_mm(pk['y'])} | "
                     f"{b['peak_optimum_max_abs_voltage_V']:.0f} | {_mm(b['rms_bound_m'])} |")
    lines += ["", "What the midpoint's optimum does to the rest of the linkage (within the limit):", "",
              "| input | mean strain energy (mJ) | peak nodal deflection (mm) | RMS nodal deflection (mm) |",
              "|---|---|---|---|"]
    for k, w in des["whole_linkage"].items():
        lines.append(f"| {k} | {w['mean_strain_energy_J'] * 1e3:.4g} | {_mm(w['peak_nodal_deflection_m'])} | "
                     f"{_mm(w['rms_nodal_deflection_m'])} |")
    lines += ["", "## Controllers", "",
              f"LQR input weight r = {des['lqr_input_weight']:.3g} (voltages in units of the limit, outputs in units "
              f"of the open-loop peak); FF + LQR: feedforward optimal at {des['ff_limit_V']:g} V, r = "
              f"{des['ff_lqr_input_weight']:.3g}. `bound %` is the row's reduction of the steady joint peak (against "
              "the plant's own uncontrolled peak) over the bound's reduction at the limit; settling is to 5 % of the "
              "steady joint peak; power is the mean |v i| with i = C dv/dt (patch capacitance from the free "
              "permittivity of the parameter file).", ""]
    head = ("| plant | controller | peak X (mm) | peak Y (mm) | RMS X (mm) | RMS Y (mm) | bound % | settling (s) | "
            "max |V| (V) | saturated | Floquet max |mu| (Jacobian) | (transient) | power (W) |")
    lines += [head, "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for plant, rows in res["rows"].items():
        for name, m in rows.items():
            lines.append(
                f"| {plant} | {res['labels'][name]} | {_mm(m['steady_peak_m']['x'])} | {_mm(m['steady_peak_m']['y'])} | "
                f"{_mm(m['steady_rms_m']['x'])} | {_mm(m['steady_rms_m']['y'])} | "
                f"{m['fraction_of_bound_reduction']:.0%} | {m['settling_time_s']:.3f} | {m['max_abs_voltage_V']:.0f} | "
                f"{m['saturated_fraction']:.0%} | {_num(m.get('floquet_max_abs'), '.4f')} | "
                f"{_num(m.get('floquet_transient_max_abs'), '.4f')} | "
                f"{m['electrical_power_W']:.3f} |")
    lines += ["", "Floquet multipliers: `Jacobian`, the eigenvalues of the one-cycle map's Jacobian on the native "
                  "plants (finite differences about the steady cycle's start; for the clipped and the MPC loops the "
                  "local linearisation, which can straddle a change of the active set); `transient`, the slowest ones "
                  "the transient from the paper's start excites, from a DMD of the cycle-to-cycle differences of the "
                  "loop's state at the cycle starts (the first two cycles left out), the only one on Exudyn and not "
                  "used with sensor noise. The paper's continuous loop on Exudyn keeps a high-frequency component whose "
                  "cycle-start states do not settle, so its transient multiplier there is not a decay rate."]
    obs = [f"{p} {rows['observer_mpc']['observer_midpoint_error_rel_rms']:.2%}" for p, rows in res["rows"].items()
           if "observer_midpoint_error_rel_rms" in rows.get("observer_mpc", {})]
    if obs:
        lines += ["", f"Observer (Kalman filter from the three PVDF sensor voltages, {st['sensor_noise_V'] * 1e3:g} mV RMS "
                      "noise on the native plants, Exudyn's read noise-free): relative RMS error of its coupler-midpoint "
                      "estimate over the last cycle: " + ", ".join(obs) + "."]
    mpc = res["rows"]["native"].get("mpc", {}).get("qp_solve_time_s")
    if mpc:
        lines += ["", f"MPC real-time cost: median {mpc['median'] * 1e3:.3f} ms per step, 95th percentile "
                      f"{mpc['p95'] * 1e3:.3f} ms, against the {mpc['budget_per_step'] * 1e3:.3f} ms controller step."]
    cost = res.get("mpc_cost_per_step")
    if cost:
        lines += ["", "MPC cost per step against the controller step (same horizon in steps, native design plant):", "",
                  "| steps per cycle | step (ms) | QP CPU median (ms) | CPU 95th percentile (ms) | CPU median / step | "
                  "wall median (ms) | wall 95th percentile (ms) |",
                  "|---|---|---|---|---|---|---|"]
        lines += [f"| {c['controller_steps_per_cycle']} | {c['step_s'] * 1e3:.3f} | {c['median_cpu_s'] * 1e3:.3f} | "
                  f"{c['p95_cpu_s'] * 1e3:.3f} | {c['median_cpu_fraction_of_step']:.2f} | {c['median_s'] * 1e3:.3f} | "
                  f"{c['p95_s'] * 1e3:.3f} |" for c in cost]
    op = res["design"].get("operating_point")
    if op:
        pk = op["nonlinear_joint_peak_m"]
        lines += ["", "Dynamic geometric stiffness: the design model and the native plants are linearised about the "
                      "steady cycle of the optimal input (strains frozen), re-linearised "
                      f"{op['iterations']} times. Nonlinear steady joint peak (fixed point, {op['dynamic_subintervals']} "
                      f"subintervals): uncontrolled {_mm(pk[0])} mm, under each iterate's optimum "
                      + ", ".join(_mm(x) for x in pk[1:]) + " mm; the linearised LP bounds "
                      + ", ".join(_mm(x) for x in op["linearised_bound_m"]) + " mm. Every row's reduction is against "
                      "its plant's own uncontrolled peak, the native plants' against the nonlinear one."]
    sp = res.get("spillover_native_fine")
    if sp:
        lines += ["", "Spillover (observer-based MPC on `native_fine`): closed-loop Floquet max |mu| "
                      f"{sp['closed_loop_max_abs']:.4f} (open loop {sp['open_loop_max_abs']:.4f}); smallest decay-rate "
                      f"ratio ln|mu_cl|/ln|mu_ol| of the modes the design model has {sp['decay_ratio_min_modelled']:.3f}, "
                      f"of the unmodelled modes {_num(sp['decay_ratio_min_unmodelled'], '.3f')} (< 1: the loop takes "
                      "damping away); the unmodelled modes' largest |mu| goes from "
                      f"{_num(sp['open_loop_abs_mu_unmodelled_max'], '.1e')} (open loop) to "
                      f"{_num(sp['closed_loop_abs_mu_unmodelled_max'], '.1e')}."]
    ex = res["rows"].get("exudyn", {})
    if "observer_mpc" in ex and "uncontrolled" in ex:
        lines += ["", "Spillover on Exudyn (its own mesh and beam model: modes the design model lacks): slowest "
                      f"multiplier of the observer-based MPC's transient {ex['observer_mpc']['floquet_transient_max_abs']:.4f}, "
                      f"of the uncontrolled plant's {ex['uncontrolled']['floquet_transient_max_abs']:.4f} (only the multipliers "
                      "the transient excites are seen)."]
    lines += ["", "Goal (within the limit without clipping, >= 90 % of the bound's reduction, settling no slower than "
                  "the paper's clipped controller) met by: "
              + "; ".join(f"{p}: {', '.join(v) if v else 'none'}" for p, v in res["goal_met_by"].items()), ""]
    return "\n".join(lines)


def figures(res: dict, series: dict, out: Path) -> list[Path]:
    """Responses, voltages and the bound against the voltage limit (PNG)."""
    from crosscheck.figures import plt, save

    made = []
    show = [n for n in ("uncontrolled", "paper_clipped", "ff_lqr", "mpc", "observer_mpc") if n in series["native"]]
    plants = list(series)
    period = 60.0 / res["settings"]["crank_speed_rpm"]
    fig, axes = plt.subplots(3, len(plants), figsize=(5 * len(plants), 8), squeeze=False)
    for j, p in enumerate(plants):
        for name in show:
            if name not in series[p]:
                continue
            r = series[p][name]
            t, mid = r["time"], r["coupler_mid"] * 1e3
            last = t >= t[-1] - period * (1 - 1e-9)
            angle = (t[last] - t[last][0]) / period * 360.0
            for i in range(2):
                axes[i, j].plot(angle, mid[last, i], lw=0.8, label=res["labels"][name])
            cyc = np.minimum((t / period * (1 - 1e-12)).astype(int), int(round(t[-1] / period)) - 1)
            peaks = [np.max(np.abs(mid[cyc == c])) for c in range(cyc[-1] + 1)]
            axes[2, j].plot(np.arange(1, len(peaks) + 1), peaks, "o-", ms=3, lw=0.8)
        axes[0, j].set_title(f"{p}: steady (last) cycle")
        axes[1, j].set_xlabel("crank angle (deg)")
        axes[2, j].set_xlabel("cycle from the paper's start")
    axes[0, 0].set_ylabel("X (mm)")
    axes[1, 0].set_ylabel("Y (mm)")
    axes[2, 0].set_ylabel("joint peak of the cycle (mm)")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    made.append(save(fig, out / "responses.png"))
    lim = res["settings"]["actuator_limit_V"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    traces = [("native", "paper_clipped"), ("native", "mpc"), ("exudyn", "observer_mpc")]
    for plant, name in traces:
        if name not in series.get(plant, {}):
            continue
        r = series[plant][name]
        for i, ax in enumerate(axes):
            ax.step(r["time"], r["voltages"][:, i], where="post", lw=0.8, label=f"{plant}: {res['labels'][name]}")
    for ax, lab in zip(axes, ("crank", "coupler", "follower")):
        ax.axhline(lim, color="k", lw=0.5, ls=":")
        ax.axhline(-lim, color="k", lw=0.5, ls=":")
        ax.set_ylabel(f"{lab} (V)")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time (s)")
    made.append(save(fig, out / "voltages.png"))
    fig, ax = plt.subplots(figsize=(6, 4))
    b = [x for x in res["design"]["bound"] if x["limit_V"] is not None]
    ax.plot([x["limit_V"] for x in b], [x["peak_bound_m"] * 1e3 for x in b], "ko-", label="bound (LP)")
    ax.axhline(res["design"]["open_loop_joint_peak_m"] * 1e3, color="k", ls=":", label="uncontrolled")
    for plant, fill in (("native", None), ("exudyn", "none")):
        for j, (name, mk) in enumerate((("paper_clipped", "s"), ("ff_lqr", "^"), ("mpc", "D"), ("observer_mpc", "v"))):
            m = res["rows"].get(plant, {}).get(name)
            if m:
                ax.plot(m["max_abs_voltage_V"], m["steady_joint_peak_m"] * 1e3, mk, color=f"C{j}", mfc=fill,
                        label=f"{plant}: {res['labels'][name]}")
    ax.set_xlabel("voltage limit (V)")
    ax.set_ylabel("steady joint peak (mm)")
    ax.legend(fontsize=7)
    made.append(save(fig, out / "bound_vs_limit.png"))
    return made


def write_dir(out: Path, res: dict, series: dict) -> list[str]:
    """Write every output into a temporary folder beside `out`, then rename it into place."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        write_atomic(tmp / "results.json", json.dumps(to_jsonable(res), indent=2) + "\n")
        write_atomic(tmp / "report.md", report_markdown(res))
        names = ["results.json", "report.md"] + [p.name for p in figures(res, series, tmp)]
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.rename(old / out.name)
        tmp.rename(out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [str(out / n) for n in names]


def run(args) -> int:
    """Run ``flexlink control-study``; return the exit status."""
    from crosscheck.control_study import FULL, QUICK, run_control_study

    cfg = config_of(args)
    st = QUICK if args.quick else FULL
    if args.no_exudyn:
        from dataclasses import replace

        st = replace(st, exudyn=False)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a directory")

    def progress(msg):
        if not args.json:
            print(f"control-study: {msg}", file=sys.stderr, flush=True)

    res, series = run_control_study(cfg, st, progress)
    paths = write_dir(out, res, series)
    if args.json:
        print_json(res)
    else:
        for plant, rows in res["rows"].items():
            for name, m in rows.items():
                print(f"{plant:>11} {name:>15}: joint peak {m['steady_joint_peak_m'] * 1e3:.4f} mm "
                      f"({m['fraction_of_bound_reduction']:.0%} of the bound's reduction), settling "
                      f"{m['settling_time_s']:.3f} s, max |V| {m['max_abs_voltage_V']:.0f} V")
        print(f"goal met by: {res['goal_met_by']}")
        print("wrote " + ", ".join(paths), file=sys.stderr)
    return 0
