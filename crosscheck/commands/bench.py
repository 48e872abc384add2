"""``flexlink bench``: timings of the native model against the targets (medians of repeated runs).

Speed is measured here, not in timed tests. Reports:

* the uncontrolled steady cycle at the cross-check's mesh (4) and damping (``stiffness``):
  the fewest Radau steps per cycle whose coupler midpoint is within ``--steady-tolerance``
  (3e-4) of a converged reference (Radau, 8x the steps), its cost (model, steps, periodic
  solve) against Exudyn's run to steady state (``--exudyn-cycles`` cycles) in the same run,
  and, before, the paper scheme at S = 1440 with its error;
* ``run_study`` (what ``flexlink simulate --control both`` computes, without figures) on the
  paper's example, with its time-error estimates;
* the controller design (complex modes at S mid-angles and the gains) at S = 360;
* the cost of the uncontrolled steady state against the DOF (2 ... 32 elements per link) at
  the same steps per cycle, with the fitted exponent of cost ~ N^p.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from crosscheck.commands._common import add_config_option, config_of
from crosscheck.outputs import print_json

#: The steady-cycle accuracy target of the benchmark (relative to the coupler-midpoint peak).
STEADY_TOLERANCE = 3e-4
#: Radau steps per cycle tried, fewest first, for the steady-cycle target.
STEADY_STEPS = (60, 90, 120, 180, 240, 360)


def add_parser(sub) -> None:
    """Register ``bench``."""
    p = sub.add_parser("bench", help="time the native model against its targets (medians of repeated runs)")
    add_config_option(p)
    p.add_argument("--repeats", type=int, default=5, help="runs per timing (median reported)")
    p.add_argument("--meshes", nargs="+", default=["2", "4", "8", "16", "32"],
                   help="elements per link of the DOF scaling")
    p.add_argument("--exudyn-cycles", type=int, default=12,
                   help="cycles of Exudyn's run to steady state (0: skip Exudyn)")
    p.add_argument("--steps-per-cycle", type=int, default=2000, help="Exudyn time steps per cycle")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def median_time(fn, repeats: int) -> float:
    """Median wall time of `repeats` calls of `fn` (seconds)."""
    ts = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _steady_mid(cfg, mesh, steps: int, scheme: str = "radau") -> np.ndarray:
    """The uncontrolled steady coupler midpoint at 360 angles (model built here: part of the cost)."""
    from native_model.assembly import build_model
    from native_model.simulation import coupler_midpoint_operator, precompute, steady_state

    model = build_model(cfg, mesh)
    ss = steady_state(precompute(model, steps, scheme=scheme))
    q = ss.response.q[:-1]
    stride = q.shape[0] // 360
    C = coupler_midpoint_operator(model, np.arange(360) * 2 * np.pi / 360)
    return np.einsum("nij,nj->ni", C, q[::stride])


def steady_target(cfg, repeats: int, exudyn_cycles: int, exudyn_steps: int) -> dict:
    """The steady-cycle target at mesh 4 (see the module docstring)."""
    from crosscheck.scenarios import stiffness_damped

    c = stiffness_damped(cfg)
    ref = _steady_mid(c, 4, 8 * STEADY_STEPS[-1])
    peak = np.max(np.abs(ref))
    out = {"mesh": 4, "tolerance": STEADY_TOLERANCE, "reference_steps": 8 * STEADY_STEPS[-1]}
    for n in STEADY_STEPS:
        err = float(np.max(np.abs(_steady_mid(c, 4, n) - ref)) / peak)
        if err <= STEADY_TOLERANCE:
            break
    out.update({"steps": n, "error": err, "seconds": median_time(lambda: _steady_mid(c, 4, n), repeats)})
    out["paper_scheme_S1440"] = {
        "error": float(np.max(np.abs(_steady_mid(c, 4, 1440, "paper") - ref)) / peak),
        "seconds": median_time(lambda: _steady_mid(c, 4, 1440, "paper"), max(1, repeats // 2))}
    if exudyn_cycles > 0:
        import exudyn_model as ex

        t0 = time.perf_counter()
        ex.simulate(c, cycles=float(exudyn_cycles), steps_per_cycle=exudyn_steps, mesh=4)
        te = time.perf_counter() - t0
        out["exudyn"] = {"cycles": exudyn_cycles, "steps_per_cycle": exudyn_steps, "seconds": te}
        out["speedup_vs_exudyn"] = te / out["seconds"]
    return out


def cost_vs_dof(cfg, meshes, steps: int, repeats: int) -> dict:
    """Uncontrolled steady-state cost (model, steps, periodic solve) against the DOF."""
    from crosscheck.scenarios import stiffness_damped
    from native_model.assembly import build_model

    c = stiffness_damped(cfg)
    rows = {}
    for m in meshes:
        rows[str(m)] = {"dof": build_model(c, int(m)).n_dof,
                        "seconds": median_time(lambda: _steady_mid(c, int(m), steps), repeats)}
    dof = np.array([r["dof"] for r in rows.values()], float)
    sec = np.array([r["seconds"] for r in rows.values()])
    return {"steps": steps, "by_mesh": rows,
            "fitted_exponent": float(np.polyfit(np.log(dof), np.log(sec), 1)[0]) if len(rows) > 1 else None}


def bench(cfg, repeats=5, meshes=("2", "4", "8", "16", "32"), exudyn_cycles=12, exudyn_steps=2000) -> dict:
    """The timings (seconds) as a dict."""
    from native_model.assembly import assemble, build_model
    from native_model.control import design
    from native_model.modes import complex_modes
    from native_model.study import run_study

    out = {"repeats": repeats}
    st = steady_target(cfg, repeats, exudyn_cycles, exudyn_steps)
    out["steady_uncontrolled_mesh4"] = st
    out["steady_cost_vs_dof"] = cost_vs_dof(cfg, meshes, st["steps"], max(1, repeats // 2))
    res = {}

    def study():
        res["st"] = run_study(cfg, "both")
    t = median_time(study, max(1, repeats // 2))
    out["simulate_control_both"] = {
        "seconds": t, **{name: {"steps_per_cycle": c.metrics["steps_per_cycle"],
                                "time_error_estimate": c.metrics["time_error_estimate"]}
                         for name, c in res["st"].cases.items()}}
    model = build_model(cfg)
    S = 360
    mid = (np.arange(S) + 0.5) * 2 * np.pi / S
    ctl = cfg.control

    def controller_design():
        cm = complex_modes(assemble(model, mid, cfg.operation.crank_speed))
        design(cm, ctl.controlled_modes, ctl.target_damping_ratio, ctl.reference_fraction)
    out["controller_design_S360"] = median_time(controller_design, repeats)
    return out


def run(args) -> int:
    """Run ``flexlink bench``; return the exit status."""
    cfg = config_of(args)
    res = bench(cfg, args.repeats, args.meshes, args.exudyn_cycles, args.steps_per_cycle)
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
    return 0
