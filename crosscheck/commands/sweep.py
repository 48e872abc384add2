"""``flexlink sweep``: stability, resonance and model-form error over one or two parameters.

Writes ``DIR/points/<id>.json`` (one per point, as it finishes), ``DIR/manifest.json``,
``DIR/sweep.json`` (every point and the findings), the figures ``campbell.png``,
``floquet.png``, ``peak.png``, ``nrmse.png`` (with Exudyn) and ``sweep.html`` (self-contained),
each under a temporary name, then renamed. Points run on Dask (a local cluster on this
machine's cores, or ``--scheduler ADDRESS``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from crosscheck.commands._common import add_config_option, config_of
from crosscheck.outputs import print_json
from crosscheck.progress import progress_factory
from native_model.errors import InputError


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise InputError(f"expected a positive integer, got {text!r}")
    return n


def add_parser(sub) -> None:
    """Register ``sweep``."""
    p = sub.add_parser("sweep", help="Floquet stability, Campbell diagram, peaks and model-form error "
                                     "over a parameter grid (on Dask)")
    add_config_option(p)
    p.add_argument("--param", action="append", required=True, metavar="KEY=a:b:step|KEY=v1,v2,...",
                   help="a numeric key of the parameter file and its values (range inclusive); "
                        "twice for a grid, e.g. operation.crank_speed_rpm=50:800:5")
    p.add_argument("--solver", choices=("native", "exudyn", "both"), default="native")
    p.add_argument("--control", choices=("off", "on", "both"), default="both")
    p.add_argument("--cycles", default=None, help="native crank cycles per point (default from the config)")
    p.add_argument("--subintervals", default=None, help="native subintervals per cycle (default from the config)")
    p.add_argument("--modes", default="3", help="frozen modes in the Campbell diagram (default 3)")
    p.add_argument("--harmonics", default="8", help="crank harmonics k = 1..K drawn and crossed (default 8)")
    p.add_argument("--exudyn-mesh", default="2", help="elements per link in the Exudyn comparison (default 2)")
    p.add_argument("--exudyn-subintervals", default="720",
                   help="native subintervals per cycle of the Exudyn comparison (default 720)")
    p.add_argument("--exudyn-steps", dest="exudyn_steps_per_cycle", default="2000", help="Exudyn time steps per cycle (default 2000)")
    p.add_argument("--exudyn-cycles", default=None,
                   help="Exudyn cycles (default: until the slowest mode's transient is below 1e-3)")
    p.add_argument("--no-step-check", action="store_true",
                   help="skip the uncontrolled Floquet multiplier at half the step (its convergence check)")
    p.add_argument("--out", default="results/sweep", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print sweep.json on stdout")
    p.add_argument("--resume", action="store_true", help="keep the finished points of the same sweep in DIR")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler (default: a local cluster on this machine's cores)")
    p.add_argument("--workers", default=None, help="processes of the local cluster (default: the cores)")
    p.add_argument("--serial", action="store_true", help="run the points one by one in this process (no Dask)")
    p.set_defaults(func=run)


def _int_option(args, name: str):
    v = getattr(args, name)
    if v is None:
        return None
    try:
        return _positive(v)
    except InputError as exc:
        raise InputError(exc.reason, name) from None  # the command line names the flag of `name`


def run(args) -> int:
    """Run ``flexlink sweep``; return the exit status."""
    from crosscheck.sweep import SweepSpec, parse_param, run_sweep

    cfg = config_of(args)
    params = [parse_param(t, cfg) for t in args.param]
    if args.serial and args.scheduler:
        raise InputError("--serial and --scheduler exclude each other")
    spec = SweepSpec(solver=args.solver, control=args.control, cycles=_int_option(args, "cycles"),
                     subintervals=_int_option(args, "subintervals"), modes=_int_option(args, "modes"),
                     harmonics=_int_option(args, "harmonics"), exudyn_mesh=_int_option(args, "exudyn_mesh"),
                     exudyn_subintervals=_int_option(args, "exudyn_subintervals"),
                     exudyn_steps_per_cycle=_int_option(args, "exudyn_steps_per_cycle"),
                     exudyn_cycles=_int_option(args, "exudyn_cycles"), step_check=not args.no_step_check)
    summary, paths = run_sweep(cfg, params, spec, Path(args.out), resume=args.resume, scheduler=args.scheduler,
                               workers=_int_option(args, "workers"), serial=args.serial,
                               progress=None if args.json else progress_factory("points"))
    if args.json:
        print_json(summary)
    else:
        c = summary["counts"]
        print(f"{c['points']} points: {c['ok']} ok, {c['failed']} failed ({c['resumed']} resumed), "
              f"{summary['wall_time_s']:.1f} s")
        for row in summary["findings"]["rows"]:
            for case, rs in row["unstable"].items():
                for r in rs:
                    print(f"unstable ({case}): {r['from']:.6g} .. {r['to']:.6g}, max |mu| {r['max_abs']:.4f}")
            if row["step_unconverged"]:
                print(f"Floquet multiplier not converged in the time step at {len(row['step_unconverged'])} "
                      "point(s): refine --subintervals (see sweep.html)")
            for v, t in row["trusted_up_to"].items():
                print(f"{v}: NRMSE within " + ", ".join(f"{float(k):.0%} up to {u if u is None else f'{u:.6g}'}"
                                                          for k, u in t.items()))
    print("wrote " + ", ".join(str(p) for p in paths), file=sys.stderr)
    return 0
