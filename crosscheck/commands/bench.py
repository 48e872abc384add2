"""``flexlink bench``: timings of the native model's stages (medians of repeated runs).

Speed is measured here, not in timed tests. Reports, for the paper mesh unless stated:
element constants of the whole mesh, local matrices of all elements at S states, assembly at
one and at S angles, one-cycle propagators (uncontrolled, controlled, modal path), one more
cycle, the monodromy steady state; then the cost of the controlled precompute against the
mesh (DOF) and against S.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from crosscheck.commands._common import add_config_option, config_of, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="time the native model's stages (medians of repeated runs)")
    add_config_option(p)
    p.add_argument("--repeats", type=int, default=5, help="runs per timing (median reported)")
    p.add_argument("--meshes", nargs="+", default=["paper", "2", "4", "8"], help="meshes of the DOF scaling")
    p.add_argument("--subintervals", nargs="+", type=int, default=[180, 360, 720, 1440])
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


def bench(cfg, repeats=5, meshes=("paper", "2", "4", "8"), subintervals=(180, 360, 720, 1440)) -> dict:
    """The timings (seconds) as a dict."""
    from native_model.assembly import assemble, build_model, element_inputs
    from native_model.element import element_constants_many, local_matrices
    from native_model.simulation import march, precompute, steady_state

    S = cfg.simulation.subintervals
    w = cfg.operation.crank_speed
    model = build_model(cfg)
    inputs = element_inputs(cfg, model.mesh)[0]
    ang = (np.arange(S) + 0.5) * 2 * np.pi / S
    frames = [model.fourbar.frame(el.link, el.s0, ang, w) for el in model.mesh.elements]

    def all_local():
        for c, f in zip(model.constants, frames):
            local_matrices(c, f.theta, f.dtheta, f.ddtheta, f.ddX0, f.ddY0)

    out = {"dof": model.n_dof, "subintervals": S, "repeats": repeats}
    out["element_constants_whole_mesh"] = median_time(lambda: element_constants_many(inputs), repeats)
    out[f"local_matrices_all_elements_x{S}_states"] = median_time(all_local, repeats)
    out["assemble_1_angle"] = median_time(lambda: assemble(model, [0.3], w), repeats)
    out[f"assemble_{S}_angles"] = median_time(lambda: assemble(model, ang, w), repeats)
    out["precompute_full_uncontrolled"] = median_time(lambda: precompute(model, S, path="full"), repeats)
    out["precompute_full_controlled"] = median_time(lambda: precompute(model, S, control=True, path="full"), repeats)
    out["precompute_modal_controlled"] = median_time(lambda: precompute(model, S, control=True, path="modal"), repeats)
    prop = precompute(model, S, control=True, path="full")
    lim = cfg.control.actuator_limit_V
    out["march_one_cycle_controlled_saturating"] = median_time(lambda: march(prop, 1, lim), repeats)
    out["steady_state_monodromy_uncontrolled"] = median_time(lambda: steady_state(prop, False), repeats)
    out["steady_state_monodromy_controlled"] = median_time(lambda: steady_state(prop, True), repeats)
    out["precompute_controlled_by_mesh"] = {}
    for m in meshes:
        mdl = build_model(cfg, m)
        t = median_time(lambda: precompute(mdl, S, control=True, path="full"), max(1, repeats // 2))
        out["precompute_controlled_by_mesh"][str(m)] = {"dof": mdl.n_dof, "seconds": t}
    out["precompute_controlled_by_S"] = {
        str(s): median_time(lambda: precompute(model, s, control=True, path="full"), max(1, repeats // 2))
        for s in subintervals}
    return out


def run(args) -> int:
    cfg = config_of(args)
    res = bench(cfg, args.repeats, args.meshes, args.subintervals)
    if args.json:
        print_json(res)
        return 0
    for k, v in res.items():
        if isinstance(v, dict):
            print(f"{k}:")
            for kk, vv in v.items():
                print(f"    {kk:>8}: {vv}")
        else:
            print(f"{k:>45}: {v:.4g}" if isinstance(v, float) else f"{k:>45}: {v}")
    return 0
