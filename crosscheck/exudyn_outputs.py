"""``flexlink simulate --solver exudyn``: the same outputs as the native simulation.

The Exudyn beams have stiffness-proportional damping only, so the run uses the
``stiffness`` damping model (stated in results.json). The controlled case runs the native
controller designed on the native paper-mesh model (``crosscheck.scenarios``) as a
periodic state-feedback law inside Exudyn's Newton iterations. Steady metrics are those of the last simulated cycle; Exudyn
has no monodromy matrix, so ``floquet_max_abs`` is null.
"""

from __future__ import annotations

import numpy as np

from crosscheck import figures as figs
from crosscheck.scenarios import paper_mesh_controller, stiffness_damped
from native_model.cycle_metrics import cycle_metrics
from native_model.errors import InputError


def _metrics(cfg, r, T, controlled: bool) -> dict:
    m = {"steady_source": "last simulated cycle",
         **cycle_metrics(r.time, r.coupler_mid, T).as_dict(),
         "max_abs_voltage_V": {p.link: float(np.abs(r.actuator_voltages[:, i]).max()) for i, p in enumerate(cfg.actuators)},
         "floquet_max_abs": None, "wall_time_s": r.wall_time_s}
    lim = cfg.control.actuator_limit_V
    m["saturated_fraction"] = float(np.mean(np.any(np.abs(r.actuator_voltages) >= lim * (1 - 1e-12), axis=1))) if controlled else 0.0
    return m


def exudyn_simulate_outputs(cfg, args, progress):
    """Run the Exudyn linkage for ``flexlink simulate``; return (results, series, figures)."""
    import exudyn_model as ex

    if args.path != "full":
        raise InputError("the Exudyn solver has no modal path; use full", "path")
    c = stiffness_damped(cfg)
    cycles = float(args.cycles or cfg.simulation.cycles)
    T = c.operation.period
    mesh = "paper" if args.mesh in (None, "paper") else int(args.mesh)
    runs, results = {}, {"solver": "exudyn"}
    for name in [n for n, on in (("uncontrolled", args.control != "on"), ("controlled", args.control != "off")) if on]:
        law = None
        if name == "controlled":
            _, Fx, v2 = paper_mesh_controller(c, args.subintervals or c.simulation.subintervals)
            law = ex.PeriodicStateFeedback(Fx, v2, c.control.actuator_limit_V)
        r = ex.simulate(c, cycles=cycles, steps_per_cycle=args.steps_per_cycle, mesh=mesh, feedback=law,
                        progress=progress is not None)
        runs[name] = r
        results[name] = _metrics(c, r, T, name == "controlled")
    results["settings"] = {"cycles": cycles, "steps_per_cycle": args.steps_per_cycle, "mesh": str(mesh),
                           "crank_speed_rpm": c.operation.crank_speed_rpm,
                           "damping_model": "stiffness (the Exudyn beams support only stiffness-proportional damping)",
                           "damping_ratio": c.model.damping_ratio, "actuator_limit_V": c.control.actuator_limit_V,
                           "controller": "native, designed on the native paper mesh, evaluated in every Newton iteration",
                           "start": "rigid-body configuration and velocities at crank angle 0, crank at speed"}
    any_r = next(iter(runs.values()))
    series = {"time_s": any_r.time, "crank_angle_rad": any_r.crank_angle}
    for name, r in runs.items():
        series[f"{name}_coupler_mid_x_m"] = r.coupler_mid[:, 0]
        series[f"{name}_coupler_mid_y_m"] = r.coupler_mid[:, 1]
        for i, p in enumerate(c.actuators):
            series[f"{name}_actuator_{p.link}_V"] = r.actuator_voltages[:, i]
        for i, p in enumerate(c.sensors):
            series[f"{name}_sensor_{p.link}_V"] = r.sensor_voltages[:, i]

    def figures(out):
        unc, con = runs.get("uncontrolled"), runs.get("controlled")
        made = [figs.fig3_response(any_r.time, unc.coupler_mid if unc else None, con.coupler_mid if con else None,
                                   out / "fig3_response.png", f"coupler midpoint, {c.operation.crank_speed_rpm:g} rpm, Exudyn")]
        if con is not None:
            made.append(figs.fig4_voltages(con.time, con.actuator_voltages, [p.link for p in c.actuators],
                                           c.control.actuator_limit_V, out / "fig4_voltages.png"))
        return made

    return results, series, figures
