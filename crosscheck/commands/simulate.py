"""``flexlink simulate``: time response of the example, uncontrolled and/or controlled.

Writes ``DIR/results.json``, ``DIR/timeseries.npz`` and the figures ``DIR/fig3_response.png``
and ``DIR/fig4_voltages.png``, as one set: all of them into a temporary sibling folder that
replaces DIR whole when the run has finished (:class:`crosscheck.outputs.OutputSet`).
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np

from crosscheck.commands._common import (
    add_config_option,
    add_mesh_option,
    checked_mesh,
    config_of,
)
from crosscheck.outputs import OutputSet, json_text, print_json
from crosscheck.progress import progress_factory
from native_model.errors import InputError


def add_parser(sub) -> None:
    """Register ``simulate``."""
    p = sub.add_parser("simulate", help="time response over crank cycles (paper's Figs. 3 and 4)")
    add_config_option(p)
    p.add_argument("--control", choices=("off", "on", "both"), default="both")
    p.add_argument("--cycles", type=int, default=None, help="crank cycles (default from the config)")
    p.add_argument("--subintervals", type=int, default=None, help="constant-matrix subintervals per cycle")
    p.add_argument("--path", choices=("modal", "full"), default="full",
                   help="full state (reference) or the paper's truncated modal path")
    p.add_argument("--scheme", choices=("radau", "paper"), default="radau",
                   help="time scheme: Radau IIA collocation (default) or the paper's frozen-midpoint "
                        "exponential (the modal path is always the paper's)")
    p.add_argument("--tolerance", type=float, default=None,
                   help="time-error target of the automatic step choice (default 1e-3 of the peak)")
    add_mesh_option(p)
    p.add_argument("--solver", choices=("native", "exudyn"), default="native")
    p.add_argument("--steps-per-cycle", type=int, default=2000, help="Exudyn time steps per cycle")
    p.add_argument("--out", default="results/simulate", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print results.json on stdout, no progress")
    p.set_defaults(func=run)


def write_outputs(out: Path, results: dict, series: dict, figures) -> list[Path]:
    """Write results.json, timeseries.npz and the figures into the folder `out`."""
    (out / "results.json").write_text(json_text(results))
    buf = io.BytesIO()
    np.savez_compressed(buf, **series)
    (out / "timeseries.npz").write_bytes(buf.getvalue())
    return [out / "results.json", out / "timeseries.npz", *figures(out)]


def native_outputs(cfg, args, progress):
    """The results document, time series and figure writer of the native simulation."""
    from crosscheck import figures as figs
    from native_model.study import DEFAULT_TOLERANCE, run_study

    tol = DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance
    st = run_study(cfg, args.control, args.cycles, args.subintervals, args.path, args.mesh, progress,
                   scheme=args.scheme, tolerance=tol)
    results = {"solver": "native", "settings": st.settings,
               **{name: c.metrics for name, c in st.cases.items()}}
    if "controlled" in st.cases:
        results["notes"] = [
            "pole shift is least-squares (Pi_c is 2n_c x n_a): achieved_damping_ratios are the "
            "eigenvalues of Lambda_c + Pi_c F",
            "voltages are held over a subinterval when saturation is active",
        ]
    series = {}
    any_case = next(iter(st.cases.values()))
    series["time_s"] = any_case.response.time
    series["crank_angle_rad"] = any_case.response.crank_angle
    for name, c in st.cases.items():
        series[f"{name}_coupler_mid_x_m"] = c.coupler_mid[:, 0]
        series[f"{name}_coupler_mid_y_m"] = c.coupler_mid[:, 1]
        for i, p in enumerate(cfg.actuators):
            series[f"{name}_actuator_{p.link}_V"] = c.response.voltages[:, i]
        for i, p in enumerate(cfg.sensors):
            series[f"{name}_sensor_{p.link}_V"] = c.sensor_voltages[:, i]
    unc = st.cases.get("uncontrolled")
    con = st.cases.get("controlled")

    def figures(out):
        t = any_case.response.time
        made = [figs.fig3_response(t, unc.coupler_mid if unc else None, con.coupler_mid if con else None,
                                   out / "fig3_response.png",
                                   f"coupler midpoint, {cfg.operation.crank_speed_rpm:g} rpm, native {args.path}, {st.settings['scheme']}")]
        if con is not None:
            made.append(figs.fig4_voltages(t, con.response.voltages, [p.link for p in cfg.actuators],
                                           cfg.control.actuator_limit_V, out / "fig4_voltages.png"))
        return made

    return results, series, figures


def run(args) -> int:
    """Run ``flexlink simulate``; return the exit status."""
    cfg = config_of(args)
    if args.cycles is not None and args.cycles < 1:
        raise InputError(f"--cycles: expected a positive integer, got {args.cycles}")
    args.mesh = checked_mesh(args, cfg, args.subintervals or cfg.simulation.subintervals)
    progress = None if args.json else progress_factory("cycles")
    with OutputSet(args.out) as out:  # the folder is checked and locked before computing
        if args.solver == "exudyn":
            from crosscheck.exudyn_outputs import exudyn_simulate_outputs

            results, series, figures = exudyn_simulate_outputs(cfg, args, progress)
        else:
            results, series, figures = native_outputs(cfg, args, progress)
        paths = [out.target / p.name for p in write_outputs(out.path, results, series, figures)]
    if args.json:
        print_json(results)
    else:
        for name in ("uncontrolled", "controlled"):
            if name in results:
                m = results[name]
                fl = m.get("floquet_max_abs")
                print(f"{name:>12}: steady peak X {m['steady_peak_m']['x'] * 1e3:.4f} mm, "
                      f"Y {m['steady_peak_m']['y'] * 1e3:.4f} mm ({m['steady_source']})"
                      + ("" if fl is None else f"; Floquet max |mu| {fl:.4f}"))
        print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0
