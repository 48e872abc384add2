"""``flexlink bench``: timings of the native model against its targets (medians of repeated runs).

Speed is measured here, not in timed tests. Every time is the median of repeated runs in this
one process, as wall-clock and CPU time (CPU time is the fairer figure on a loaded machine;
the load average at the start and end is recorded). Reports:

* the uncontrolled steady cycle at the cross-check's mesh (4) and damping (``stiffness``):
  the fewest Radau steps per cycle whose coupler midpoint is within ``--steady-tolerance``
  (3e-4 of the peak) of a converged reference (Radau, 8x the steps), its cost (model, steps,
  periodic solve, output) against Exudyn's run to steady state (``--exudyn-cycles`` cycles,
  and the cycles Exudyn needs to repeat its cycle to the same 3e-4) in the same run, and,
  before, the paper scheme at S = 1440 with its error;
* the cost of the uncontrolled steady state against the DOF (2 ... 32 elements per link) at
  the same steps per cycle, with the fitted exponent of cost ~ N^p (and a plot with ``--out``);
* ``run_study`` (what ``flexlink simulate --control both`` computes, without figures) on the
  paper's example, with its time-error estimates, and its floor on this machine: the LAPACK
  stage solves of every Radau step its cases computed (the steps per cycle of each step size
  the study reports, times one step's stage solve timed on the example's own stage systems)
  plus the controller design; whether the target is reachable with this method can be read
  from it;
* the controller design at S = 360 as the simulation does it (system at the S mid-angles,
  retained complex modes by continuation, gains: :func:`native_model.control.design_at`).

With ``--out DIR`` the results go to ``DIR/bench.json`` and ``DIR/cost_vs_dof.png``; the
cross-check report shows them (``flexlink crosscheck --bench DIR/bench.json``).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np

from crosscheck.commands._common import add_config_option, config_of, positive_int
from crosscheck.outputs import OutputSet, json_text, print_json, write_atomic

#: The steady-cycle accuracy target of the benchmark (relative to the coupler-midpoint peak).
STEADY_TOLERANCE = 3e-4
#: Radau steps per cycle tried, fewest first, for the steady-cycle target.
STEADY_STEPS = (60, 90, 100, 120, 180, 240, 360)
#: Control subintervals of the controller-design benchmark (the paper's S).
DESIGN_SUBINTERVALS = 360
#: The targets of the benchmark: ``key -> (goal, how it compares)``.
TARGETS = {"speedup_vs_exudyn": (30.0, ">="), "fitted_exponent": (1.3, "<="),
           "simulate_control_both_s": (0.5, "<="), "controller_design_s": (0.2, "<="),
           "make_run_s": (60.0, "<=")}


def add_parser(sub) -> None:
    """Register ``bench``."""
    p = sub.add_parser("bench", help="time the native model against its targets (medians of repeated runs)")
    add_config_option(p)
    p.add_argument("--repeats", type=positive_int, default=5, help="runs per native timing (median reported)")
    p.add_argument("--exudyn-repeats", type=positive_int, default=3, help="runs of Exudyn (median reported)")
    p.add_argument("--meshes", nargs="+", default=["2", "4", "8", "16", "32"],
                   help="elements per link of the DOF scaling")
    p.add_argument("--exudyn-cycles", type=int, default=12,
                   help="cycles of Exudyn's run to steady state (0: skip Exudyn)")
    p.add_argument("--steps-per-cycle", type=positive_int, default=2000, help="Exudyn time steps per cycle")
    p.add_argument("--out", default=None, metavar="DIR", help="write bench.json and cost_vs_dof.png here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def median_times(fn, repeats: int) -> dict:
    """Median wall and CPU time (s) of `repeats` calls of `fn`: ``{"wall_s", "cpu_s"}``."""
    wall, cpu = [], []
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"wall_s": statistics.median(wall), "cpu_s": statistics.median(cpu)}


def _steady_mid(cfg, mesh, steps: int, scheme: str = "radau") -> np.ndarray:
    """The uncontrolled steady coupler midpoint every degree (model built here: part of the cost)."""
    from native_model.assembly import build_model
    from native_model.simulation import Propagation, precompute, steady_state

    model = build_model(cfg, mesh)
    ss = steady_state(precompute(model, Propagation.of(cfg, steps, scheme=scheme)))
    q = ss.response.q[:-1]
    stride = q.shape[0] // 360
    return model.outputs.coupler_midpoint.displacement(q[::stride], np.arange(360) * 2 * np.pi / 360)


def _relative_error(mid: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(mid - ref)) / np.max(np.abs(ref)))


def steady_target(cfg, repeats: int, exudyn_cycles: int, exudyn_steps: int, exudyn_repeats: int = 3) -> dict:
    """The steady-cycle target at mesh 4 (see the module docstring)."""
    from crosscheck.scenarios import stiffness_damped

    c = stiffness_damped(cfg)
    ref = _steady_mid(c, 4, 8 * STEADY_STEPS[-1])
    out = {"mesh": 4, "rpm": c.operation.crank_speed_rpm, "tolerance": STEADY_TOLERANCE,
           "reference_steps": 8 * STEADY_STEPS[-1]}
    for n in STEADY_STEPS:
        err = _relative_error(_steady_mid(c, 4, n), ref)
        if err <= STEADY_TOLERANCE:
            break
    out.update({"steps": n, "error": err, **median_times(lambda: _steady_mid(c, 4, n), repeats)})
    out["paper_scheme_S1440"] = {
        "error": _relative_error(_steady_mid(c, 4, 1440, "paper"), ref),
        **median_times(lambda: _steady_mid(c, 4, 1440, "paper"), max(1, repeats // 2))}
    if exudyn_cycles > 0:
        import exudyn_model as ex

        run = {}

        def exudyn():
            run["r"] = ex.simulate(c, cycles=float(exudyn_cycles), steps_per_cycle=exudyn_steps, mesh=4,
                                   steady_tolerance=None)
        times = median_times(exudyn, exudyn_repeats)
        r = ex.simulate(c, cycles=float(exudyn_cycles), steps_per_cycle=exudyn_steps, mesh=4,
                        steady_tolerance=STEADY_TOLERANCE)
        out["exudyn"] = {"cycles": exudyn_cycles, "steps_per_cycle": exudyn_steps, **times,
                         "cycles_to_repeat_within_tolerance": int(round(r.cycles)),
                         "repeats": exudyn_repeats}
        out["speedup_vs_exudyn"] = {k: times[k] / out[k] for k in ("wall_s", "cpu_s")}
    return out


def cost_vs_dof(cfg, meshes, steps: int, repeats: int) -> dict:
    """Uncontrolled steady-state cost (model, steps, periodic solve) against the DOF."""
    from crosscheck.scenarios import stiffness_damped
    from native_model.assembly import build_model

    c = stiffness_damped(cfg)
    rows = {}
    for m in meshes:
        rows[str(m)] = {"dof": build_model(c, int(m)).n_dof,
                        **median_times(lambda: _steady_mid(c, int(m), steps), repeats)}
    dof = np.array([r["dof"] for r in rows.values()], float)
    fit = {}
    for k in ("cpu_s", "wall_s"):
        sec = np.array([r[k] for r in rows.values()])
        fit[k] = float(np.polyfit(np.log(dof), np.log(sec), 1)[0]) if len(rows) > 1 else None
    return {"steps": steps, "by_mesh": rows, "fitted_exponent": fit["cpu_s"], "fitted_exponent_wall": fit["wall_s"]}


def controller_design(cfg, repeats: int) -> dict:
    """Median times of the controller design at :data:`DESIGN_SUBINTERVALS` as the simulation
    designs its controller (:func:`native_model.control.design_at` on the system at the
    subinterval mid-points, model built once outside the timing)."""
    from native_model.assembly import assemble, build_model
    from native_model.control import design_at, subinterval_midpoints

    model = build_model(cfg)
    mid = subinterval_midpoints(DESIGN_SUBINTERVALS)
    return median_times(lambda: design_at(assemble(model, mid, cfg.operation.crank_speed, cfg.model.damping,
                                                              cfg.model.damping_ratio), cfg.control), repeats)


#: Stage systems of the controlled case timed for the floor of ``simulate --control both`` (one batch).
FLOOR_BATCH = 64


def stage_solve_time(cfg, steps_per_cycle: int, repeats: int) -> float:
    """CPU time (s) per Radau step of the stage solve alone: LAPACK ``dgesv`` of a step's 3N
    stage system with its 2N + 1 + 3 n_a right-hand sides
    (:func:`native_model.collocation.solve_stage_systems`, as the study calls it), the median of
    `repeats` solves of a batch of the paper example's own stage systems at `steps_per_cycle`
    (copied back before each, outside the timing)."""
    from native_model.assembly import build_model
    from native_model.collocation import RADAU_C, solve_stage_systems
    from native_model.stage_systems import stage_systems

    model = build_model(cfg)
    w = cfg.operation.crank_speed
    h = 2 * np.pi / w / steps_per_cycle
    Jt, Rt = stage_systems(model, w * h * (np.arange(FLOOR_BATCH)[:, None] + RADAU_C[None, :]), w, h,
                           cfg.model.damping, cfg.model.damping_ratio)
    J, R = Jt.copy(), Rt.copy()
    cpu = []
    for _ in range(max(1, repeats)):
        J[:], R[:] = Jt, Rt
        c0 = time.process_time()
        solve_stage_systems(J, R)
        cpu.append((time.process_time() - c0) / FLOOR_BATCH)
    return statistics.median(cpu)


def simulate_floor(metrics: dict, solve_s: float, design_s: float) -> dict:
    """What ``simulate --control both`` cannot go below with its method on this machine: the
    stage solves of every Radau step its cases computed (``metrics``: case -> the study's
    metrics, whose ``steps_per_cycle_ladder`` lists the steps per cycle of each step size the
    case ran; one cycle of maps each), at `solve_s` per step (:func:`stage_solve_time`), plus
    the controller design `design_s`."""
    steps = {name: int(sum(m["steps_per_cycle_ladder"])) for name, m in metrics.items()}
    solves = solve_s * sum(steps.values())
    return {"radau_steps": steps, "stage_solve_s_per_step": solve_s, "stage_solves_s": solves,
            "controller_design_s": design_s, "floor_s": solves + design_s}


def bench(cfg, repeats=5, meshes=("2", "4", "8", "16", "32"), exudyn_cycles=12, exudyn_steps=2000,
          exudyn_repeats=3) -> dict:
    """The timings (seconds) as a dict."""
    from native_model.study import run_study

    out = {"repeats": repeats, "load_average_start": os.getloadavg()[0]}
    st = steady_target(cfg, repeats, exudyn_cycles, exudyn_steps, exudyn_repeats)
    out["steady_uncontrolled_mesh4"] = st
    out["steady_cost_vs_dof"] = cost_vs_dof(cfg, meshes, st["steps"], max(1, repeats // 2))
    res = {}

    def study():
        res["st"] = run_study(cfg, "both")
    t = median_times(study, max(1, repeats // 2))
    metrics = {name: c.metrics for name, c in res["st"].cases.items()}
    out["simulate_control_both"] = {
        **t, **{name: {k: m[k] for k in ("steps_per_cycle", "steps_per_cycle_ladder", "time_error_estimate")}
                for name, m in metrics.items()}}
    out["controller_design_S360"] = controller_design(cfg, repeats)
    solve = stage_solve_time(cfg, metrics["controlled"]["steps_per_cycle"], repeats)
    out["simulate_control_both"]["floor"] = simulate_floor(metrics, solve, out["controller_design_S360"]["cpu_s"])
    out["load_average_end"] = os.getloadavg()[0]
    return out


#: What the ``make_run_s`` row measures: the full cross-check (``make run``), or a quick one,
#: whose wall time is shown but not judged against the target.
MAKE_RUN_LABEL = {False: "make run (the cross-check), wall s",
                  True: "cross-check --quick (not the full make run: not judged), wall s"}


def floor_note(res: dict) -> str:
    """The floor of ``simulate --control both`` on the bench's machine
    (:func:`simulate_floor`) as a remark, or "" if the result has none."""
    f = res["simulate_control_both"].get("floor")
    if f is None:
        return ""
    return (f" (its floor on this machine: {sum(f['radau_steps'].values())} Radau stage solves "
            f"{f['stage_solves_s']:.2f} s + controller design {f['controller_design_s']:.2f} s = {f['floor_s']:.2f} s)")


def target_rows(res: dict, make_run_s: float | None = None, quick: bool = False) -> list:
    """``[what, measured, goal, met]`` for each target of `res` (a :func:`bench` result;
    `make_run_s`: the cross-check's own wall time, when known; `quick`: that of a quick
    cross-check, which does not measure the make run target)."""
    st = res["steady_uncontrolled_mesh4"]
    values = {"speedup_vs_exudyn": st.get("speedup_vs_exudyn", {}).get("cpu_s"),
              "fitted_exponent": res["steady_cost_vs_dof"]["fitted_exponent"],
              "simulate_control_both_s": res["simulate_control_both"]["cpu_s"],
              "controller_design_s": res["controller_design_S360"]["cpu_s"],
              "make_run_s": make_run_s}
    what = {"speedup_vs_exudyn": f"Exudyn's run to steady state / native steady cycle (mesh 4, "
                                 f"{st['steps']} Radau steps, error {st['error']:.1e} <= {st['tolerance']:g}), CPU",
            "fitted_exponent": "cost ~ DOF^p of the steady state, 2-32 elements per link (CPU)",
            "simulate_control_both_s": "simulate --control both without figures, CPU s" + floor_note(res),
            "controller_design_s": "controller design at S = 360, CPU s",
            "make_run_s": MAKE_RUN_LABEL[quick]}
    rows = []
    for k, (goal, op) in TARGETS.items():
        v = values[k]
        met = None if v is None or (quick and k == "make_run_s") else (v >= goal if op == ">=" else v <= goal)
        rows.append([what[k], v, f"{op} {goal:g}", met])
    return rows


def cost_figure(res: dict, path: Path) -> Path:
    """Log-log plot of the steady-state cost against the DOF, with the fitted and target slopes."""
    from crosscheck import figures as figs

    plt = figs.plt
    d = res["steady_cost_vs_dof"]
    rows = list(d["by_mesh"].values())
    dof = np.array([r["dof"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, style in (("cpu_s", "k-o"), ("wall_s", "b--x")):
        ax.loglog(dof, [r[k] for r in rows], style, label=k.replace("_s", " time"))
    c0 = rows[0]["cpu_s"]
    ax.loglog(dof, c0 * (dof / dof[0]) ** 1.3, "r:", label="slope 1.3 (target bound)")
    ax.set_xlabel("DOF")
    ax.set_ylabel(f"uncontrolled steady state, {d['steps']} Radau steps (s)")
    ax.set_title(f"fitted exponent {d['fitted_exponent']:.2f} (CPU)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return figs.save(fig, path)


def run(args) -> int:
    """Run ``flexlink bench``; return the exit status."""
    cfg = config_of(args)
    if args.out:
        with OutputSet(args.out) as out:  # the folder is checked and locked before computing
            res = bench(cfg, args.repeats, args.meshes, args.exudyn_cycles, args.steps_per_cycle, args.exudyn_repeats)
            write_atomic(out.path / "bench.json", json_text(res))
            cost_figure(res, out.path / "cost_vs_dof.png")
    else:
        res = bench(cfg, args.repeats, args.meshes, args.exudyn_cycles, args.steps_per_cycle, args.exudyn_repeats)
    if args.json:
        print_json(res)
        return 0

    def show(d, indent=0):
        for k, v in d.items():
            if isinstance(v, dict):
                print(" " * indent + f"{k}:")
                show(v, indent + 4)
            else:
                print(" " * indent + (f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}"))
    show(res)
    print("targets:")
    for what, v, goal, met in target_rows(res):
        print(f"    {what}: {'not measured' if v is None else f'{v:.3g}'} (goal {goal})"
              + ("" if met is None else (" met" if met else " NOT met")))
    return 0
