"""``flexlink kinematics``: rigid-body motion of the links and of the coupler midpoint."""

from __future__ import annotations

import numpy as np

from crosscheck.commands._common import add_config_option, angles_rad, config_of, finite_float
from crosscheck.outputs import print_json
from native_model.kinematics import FourBar
from native_model.parameters import LINK_NAMES


def add_parser(sub) -> None:
    """Register ``kinematics``."""
    p = sub.add_parser("kinematics", help="rigid-body kinematics at given crank angles")
    add_config_option(p)
    p.add_argument("--angles", nargs="+", type=finite_float, required=True, metavar="DEG",
                   help="crank angles in degrees (from +X, counter-clockwise)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def kinematics_report(cfg, angles_deg) -> dict:
    """The JSON document of ``flexlink kinematics``."""
    fb = FourBar.from_config(cfg)
    t = angles_rad(angles_deg)
    w = cfg.operation.crank_speed
    links = fb.links(t, w)
    mid = fb.point("coupler", 0.5 * fb.r2, t, w)
    return {
        "angles_deg": list(map(float, angles_deg)),
        "crank_speed_rad_s": w,
        "links": {
            name: {
                "angle_rad": links[name].angle,
                "omega_rad_s": links[name].omega,
                "alpha_rad_s2": links[name].alpha,
            }
            for name in LINK_NAMES
        },
        "coupler_midpoint": {
            "position_m": mid.position,
            "velocity_m_s": mid.velocity,
            "acceleration_m_s2": mid.acceleration,
        },
    }


def run(args) -> int:
    """Run ``flexlink kinematics``; return the exit status."""
    cfg = config_of(args)
    rep = kinematics_report(cfg, args.angles)
    if args.json:
        print_json(rep)
        return 0
    print(f"crank speed {cfg.operation.crank_speed_rpm:g} rpm = {rep['crank_speed_rad_s']:.4f} rad/s")
    hdr = f"{'crank deg':>9} | " + " | ".join(
        f"{n + ' deg':>12} {'w rad/s':>9} {'a rad/s2':>10}" for n in ("coupler", "follower")
    ) + f" | {'mid x mm':>9} {'mid y mm':>9}"
    print(hdr)
    print("-" * len(hdr))
    for i, a in enumerate(rep["angles_deg"]):
        cells = []
        for n in ("coupler", "follower"):
            L = rep["links"][n]
            cells.append(f"{np.degrees(L['angle_rad'][i]):12.4f} {L['omega_rad_s'][i]:9.4f} {L['alpha_rad_s2'][i]:10.2f}")
        x, y = rep["coupler_midpoint"]["position_m"][i] * 1e3
        print(f"{a:9.2f} | " + " | ".join(cells) + f" | {x:9.3f} {y:9.3f}")
    return 0
