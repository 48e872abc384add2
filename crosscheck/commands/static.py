"""``flexlink static``: static response of the frozen linkage to one actuator's voltage."""

from __future__ import annotations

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
from native_model.parameters import LINK_NAMES


def add_parser(sub) -> None:
    """Register ``static``."""
    p = sub.add_parser("static", help="static coupler-midpoint response to an actuator voltage")
    add_config_option(p)
    p.add_argument("--angle", type=finite_float, required=True, metavar="DEG")
    p.add_argument("--actuator", choices=LINK_NAMES, required=True)
    p.add_argument("--volts", type=finite_float, required=True)
    add_mesh_option(p)
    p.add_argument("--solver", choices=("native", "exudyn"), default="native")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def static_report(cfg, angle_deg, actuator, volts, mesh, solver="native") -> dict:
    """The JSON document of ``flexlink static``."""
    mesh = parse_mesh_spec(mesh)
    a = float(angles_rad([angle_deg])[0])
    if abs(volts) > cfg.control.actuator_limit_V:
        raise InputError(f"{volts:g} V exceeds the actuator limit "
                         f"+-{cfg.control.actuator_limit_V:g} V", "volts")
    if solver == "exudyn":
        import exudyn_model

        out = exudyn_model.static_response(cfg, a, actuator, volts, mesh=mesh)
    else:
        from native_model.statics import static_response

        out = static_response(cfg, a, actuator, volts, mesh=mesh)
    return {"solver": solver, "angle_deg": angle_deg, "actuator": actuator, "volts": volts,
            "coupler_midpoint_displacement_m": list(out["coupler_midpoint_displacement_m"]),
            "coupler_midpoint_transverse_m": float(out["coupler_midpoint_transverse_m"])}


def run(args) -> int:
    """Run ``flexlink static``; return the exit status."""
    cfg = config_of(args)
    rep = static_report(cfg, args.angle, args.actuator, args.volts, checked_mesh(args, cfg), args.solver)
    if args.json:
        print_json(rep)
        return 0
    dx, dy = rep["coupler_midpoint_displacement_m"]
    print(f"{rep['solver']}: {args.actuator} actuator at {args.volts:g} V, crank {args.angle:g} deg")
    print(f"coupler midpoint dX = {dx * 1e6:.4f} um, dY = {dy * 1e6:.4f} um, "
          f"transverse = {rep['coupler_midpoint_transverse_m'] * 1e6:.4f} um")
    return 0
