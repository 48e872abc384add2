"""``flexlink modes``: frozen or running (complex) modes at given crank angles."""

from __future__ import annotations

import numpy as np

from crosscheck.commands._common import (
    add_config_option,
    add_mesh_option,
    angles_rad,
    checked_mesh,
    config_of,
    finite_float,
)
from crosscheck.outputs import print_json
from native_model.errors import InputError
from native_model.mesh import parse_mesh_spec


def add_parser(sub) -> None:
    """Register ``modes``."""
    p = sub.add_parser("modes", help="natural frequencies (frozen) or complex modes at speed")
    add_config_option(p)
    p.add_argument("--angles", nargs="+", type=finite_float, required=True, metavar="DEG")
    p.add_argument("--frozen", action="store_true",
                   help="crank locked, linkage at rest (the quantity both solvers compute)")
    add_mesh_option(p)
    p.add_argument("--count", type=int, default=6, help="number of modes (default 6)")
    p.add_argument("--solver", choices=("native", "exudyn"), default="native")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def modes_report(cfg, angles_deg, frozen: bool, mesh, count: int, solver: str = "native") -> dict:
    """The JSON document of ``flexlink modes``."""
    if count < 1:
        raise InputError(f"expected a positive integer, got {count}", "count")
    mesh = parse_mesh_spec(mesh)
    t = angles_rad(angles_deg)
    if solver == "exudyn":
        if not frozen:
            raise InputError("exudyn computes frozen modes only: add --frozen", "solver")
        import exudyn_model

        res = exudyn_model.frozen_modes(cfg, t, mesh=mesh, count=count)
        return {"solver": "exudyn", "dof": int(res[0].n_coordinates),
                "constraints": int(res[0].n_constraints), "angles_deg": list(map(float, angles_deg)),
                "frequencies_hz": [r.frequencies_hz[:count] for r in res],
                "damping_ratios": [np.zeros(count) for _ in res]}
    from native_model.assembly import assemble, build_model
    from native_model.modes import complex_modes, frozen_modes

    model = build_model(cfg, mesh)
    if count > model.n_dof:
        raise InputError(f"the model has only {model.n_dof} modes", "count")
    if frozen:
        res = frozen_modes(model, t, count)
        freqs = [r.frequencies_hz for r in res]
        zetas = [np.zeros(count) for _ in res]
    else:
        cm = complex_modes(assemble(model, t, cfg.operation.crank_speed, cfg.model.damping, cfg.model.damping_ratio),
                           track=False)
        if np.any(cm.n_pairs < count):
            raise InputError(f"only {cm.n_pairs.min()} underdamped modes at some angle", "count")
        freqs = cm.frequencies_hz[:, 0:2 * count:2]
        zetas = cm.damping_ratios[:, 0:2 * count:2]
    return {"solver": "native", "dof": model.n_dof, "mesh": str(mesh), "frozen": frozen,
            "crank_speed_rpm": 0.0 if frozen else cfg.operation.crank_speed_rpm,
            "damping_model": "none" if frozen else cfg.model.damping,
            "angles_deg": list(map(float, angles_deg)),
            "frequencies_hz": freqs, "damping_ratios": zetas}


def run(args) -> int:
    """Run ``flexlink modes``; return the exit status."""
    cfg = config_of(args)
    rep = modes_report(cfg, args.angles, args.frozen, checked_mesh(args, cfg), args.count, args.solver)
    if args.json:
        print_json(rep)
        return 0
    kind = "frozen (crank locked, at rest)" if args.frozen else f"running at {cfg.operation.crank_speed_rpm:g} rpm"
    print(f"{rep['solver']} solver, {rep['dof']} DOF, mesh {args.mesh}, {kind}")
    for a, f, z in zip(rep["angles_deg"], rep["frequencies_hz"], rep["damping_ratios"]):
        cells = "  ".join(f"{fi:9.2f}" + ("" if args.frozen else f" ({zi:.4f})") for fi, zi in zip(f, z))
        print(f"{a:7.1f} deg: {cells}  Hz")
    return 0
