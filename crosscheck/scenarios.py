"""The cross-check scenarios: the native KED model against the independent Exudyn model.

Each scenario returns a plain dict of measured data; :mod:`crosscheck.checks` turns them
into pass/fail checks with their tolerances and reasons, :mod:`crosscheck.report` into the
report. Settings of a run are a :class:`Settings` (``full`` for ``make run``, ``quick`` for
the test suite).

Scenarios
---------
* frozen frequencies — crank locked, at rest, >= 8 crank angles (4 quick), first 6 modes,
  both solvers on the paper mesh and refined meshes; modes paired by shape (MAC of the
  translations at the paper-mesh nodes); the native model also without rotary inertia
  (the ANCF cable has none), which isolates that one modelling difference.
* uncontrolled response — steady cycle of the coupler midpoint's elastic X, Y and the sensor
  voltages, native full state (monodromy) vs Exudyn (marched to steady state), both with
  stiffness-proportional damping, same start, same mesh (patch-end nodes on both).
* closed loop — the native controller designed on the native paper-mesh model, run on the
  native plant and on the Exudyn plant, both from the paper's start.
* speed sweep — the uncontrolled difference at several crank speeds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from crosscheck.metrics import lag_by_xcorr, nrmse, pair_modes, peak_difference, richardson_limit
from native_model.assembly import assemble, build_model
from native_model.cycle_metrics import cycle_metrics, last_cycle, peak_rms
from native_model.errors import InputError, NumericalError
from native_model.geometric import FIXED_POINT_TOL, dynamic_march, dynamic_steady_state
from native_model.mesh import build_mesh, common_dofs, link_stations, mesh_from_stations
from native_model.modes import frozen_modes as native_frozen_modes
from native_model.parameters import Config, with_overrides
from native_model.simulation import (
    coupler_midpoint_operator,
    march,
    precompute,
    steady_state,
    without_control,
)


@dataclass(frozen=True)
class Settings:
    """Sizes of one cross-check run."""

    name: str
    angles_deg: tuple
    meshes: tuple            # refined meshes (elements per link), ascending, ratio 2
    modes: int
    response_mesh: int       # mesh of both response models
    subintervals: int        # native subintervals per cycle for responses
    exudyn_cycles: int       # cycles to march Exudyn to its steady state
    steps_per_cycle: int     # Exudyn time steps per cycle
    closed_loop_cycles: int
    control_subintervals: int
    sweep_rpm: tuple
    refine: tuple = ()       # speeds at which both solvers' discretisation errors are estimated


FULL = Settings("full", tuple(range(0, 360, 45)), (8, 16, 32), 6, 4, 1440, 12, 2000, 3, 360,
                (100.0, 200.0, 398.0, 600.0), (398.0, 600.0))
QUICK = Settings("quick", (0, 90, 180, 270), (8, 16), 6, 2, 720, 8, 2000, 1, 360,
                 (100.0, 398.0))


def exudyn_paper_stations(cfg: Config) -> dict:
    """Stations of the Exudyn 'paper' mesh: the paper's nodes plus every patch end."""
    out = {}
    for link in ("crank", "coupler", "follower"):
        s = np.concatenate([link_stations(cfg, link, "paper"),
                            [x for p in cfg.patches_on(link) for x in (p.start, p.end)]])
        out[link] = np.unique(np.round(s, 12))
    return out


def stiffness_damped(cfg: Config, rpm: float | None = None) -> Config:
    """The configuration with the cross-check's damping model (``stiffness``, both sides)."""
    ops = {} if rpm is None else {"crank_speed_rpm": float(rpm)}
    return with_overrides(cfg, model={"damping": "stiffness"}, **({"operation": ops} if ops else {}))


# --- frozen frequencies -------------------------------------------------------------
def _native_frozen(cfg: Config, mesh, angles, count):
    model = build_model(cfg, mesh)
    idx = common_dofs(model.mesh, build_mesh(cfg))
    return [(f.frequencies_hz, f.shapes[idx, :]) for f in native_frozen_modes(model, angles, count + 2)]


def _translations(cfg: Config) -> np.ndarray:
    return np.array([not n.endswith(".phi") for n in build_mesh(cfg).dof_names])


def frozen_frequencies(cfg: Config, st: Settings, exudyn_cfg: Config | None = None,
                       progress=print) -> dict:
    """Frozen frequencies of both solvers per mesh and angle, paired by shape with the native.

    ``exudyn_cfg`` (default `cfg`) lets a test give the Exudyn side a perturbed model.
    """
    import exudyn_model as ex

    exudyn_cfg = cfg if exudyn_cfg is None else exudyn_cfg
    angles = np.radians(np.asarray(st.angles_deg, float))
    tr = _translations(cfg)
    no_rot = with_overrides(cfg, model={"rotary_inertia": False})
    meshes = ("paper",) + tuple(st.meshes)
    out = {"angles_deg": list(st.angles_deg), "meshes": [str(m) for m in meshes], "count": st.modes,
           "native": {}, "native_no_rotary_inertia": {}, "exudyn": {}, "mac_min": {}, "timing_s": {}}
    for mesh in meshes:
        progress(f"frozen modes, mesh {mesh}")
        t0 = time.perf_counter()
        nat = _native_frozen(cfg, mesh, angles, st.modes)
        nat_nr = _native_frozen(no_rot, mesh, angles, st.modes)
        t1 = time.perf_counter()
        exu = ex.frozen_modes(exudyn_cfg, angles, mesh=mesh, count=st.modes + 2)
        t2 = time.perf_counter()
        fn, fnr, fe, macs = [], [], [], []
        for (f_n, s_n), (f_r, _), e in zip(nat, nat_nr, exu):
            perm, mac = pair_modes(s_n[tr, : st.modes], e.shapes.T[tr])
            fn.append(f_n[: st.modes])
            fnr.append(f_r[: st.modes])
            fe.append(e.frequencies_hz[perm])
            macs.append(mac.min())
        key = str(mesh)
        out["native"][key] = np.array(fn)
        out["native_no_rotary_inertia"][key] = np.array(fnr)
        out["exudyn"][key] = np.array(fe)
        out["mac_min"][key] = float(np.min(macs))
        out["timing_s"][key] = {"native": t1 - t0, "exudyn": t2 - t1}
    fine, coarse = str(st.meshes[-1]), str(st.meshes[-2])
    for side in ("native", "native_no_rotary_inertia", "exudyn"):
        out[f"{side}_limit"] = richardson_limit(out[side][coarse], out[side][fine])
        out[f"{side}_error_estimate"] = np.abs(out[f"{side}_limit"] - out[side][fine]) / out[f"{side}_limit"]
    return out


# --- responses ----------------------------------------------------------------------
#: The native variants of ``model.geometric_stiffness`` compared with Exudyn at every speed:
#: ``dynamic`` has the physics of Exudyn's nonlinear beams (the matched comparison), ``none``
#: is the paper's KED (its difference is the measured model-form error of that assumption).
VARIANTS = ("none", "quasi_static", "dynamic")
MATCHED = "dynamic"


def with_geometric_stiffness(cfg: Config, setting: str) -> Config:
    """`cfg` with ``model.geometric_stiffness = setting``."""
    return with_overrides(cfg, model={"geometric_stiffness": setting})


def native_steady_cycle(model, S: int):
    """``(propagators, steady state, fixed-point record)`` of the uncontrolled steady cycle
    with the model's geometric-stiffness setting (the dynamic one by its fixed point)."""
    if model.cfg.model.geometric_stiffness == "dynamic":
        sol = dynamic_steady_state(model, S)
        return sol.propagators, sol.result, {"iterations": sol.iterations[0], "strain_change": sol.change[0],
                                             "tolerance": FIXED_POINT_TOL}
    prop = precompute(model, S, path="full")
    return prop, steady_state(prop), None


def _native_steady(cfg: Config, mesh, S: int) -> dict:
    t0 = time.perf_counter()
    model = build_model(cfg, mesh)
    prop, ss, fixed = native_steady_cycle(model, S)
    t1 = time.perf_counter()
    t2 = time.perf_counter()
    march(prop, 1)
    t3 = time.perf_counter()
    per = prop.samples_per_cycle
    ang = np.arange(per) * 2 * np.pi / per
    mid = np.einsum("nij,nj->ni", coupler_midpoint_operator(model, ang), ss.response.q[:-1])
    Ds = assemble(model, ang, cfg.operation.crank_speed, damping="none").D_s
    vs = np.einsum("nij,nj->ni", Ds, ss.response.q[:-1])
    T = cfg.operation.period
    return {"time": np.arange(per) * T / per, "coupler_mid": mid, "sensor_voltages": vs,
            "floquet_max_abs": ss.floquet_max_abs, "dof": model.n_dof, "fixed_point": fixed,
            "timing_s": {"steady_cycle": t1 - t0, "per_cycle": t3 - t2}}


def _exudyn_last_cycle(cfg: Config, mesh, cycles: int, steps: int, feedback=None) -> dict:
    import exudyn_model as ex

    t0 = time.perf_counter()
    r = ex.simulate(cfg, cycles=float(cycles), steps_per_cycle=steps, mesh=mesh, feedback=feedback)
    wall = time.perf_counter() - t0
    T = cfg.operation.period
    keep = last_cycle(r.time, T)
    if not np.all(np.isfinite(r.coupler_mid)):
        raise NumericalError("the Exudyn response became non-finite")
    return {"time": r.time[keep] - (cycles - 1) * T, "coupler_mid": r.coupler_mid[keep],
            "sensor_voltages": r.sensor_voltages[keep], "actuator_voltages": r.actuator_voltages[keep],
            "full": r, "timing_s": {"total": wall, "per_cycle": r.wall_time_s / cycles}}


def _on_grid(t_src, y_src, t_dst, period):
    return np.stack([np.interp(t_dst, t_src, y_src[:, j], period=period) for j in range(y_src.shape[1])], 1)


def compare_steady(nat: dict, exu: dict, period: float) -> dict:
    """Metrics of the Exudyn steady cycle against the native one (native interpolated)."""
    t = exu["time"]
    nm = _on_grid(nat["time"], nat["coupler_mid"], t, period)
    nv = _on_grid(nat["time"], nat["sensor_voltages"], t, period)
    em, ev = exu["coupler_mid"], exu["sensor_voltages"]
    dt = t[1] - t[0]
    return {
        "nrmse": {"x": nrmse(em[:, 0], nm[:, 0]), "y": nrmse(em[:, 1], nm[:, 1])},
        "peak_difference": {"x": peak_difference(em[:, 0], nm[:, 0]), "y": peak_difference(em[:, 1], nm[:, 1])},
        "lag_s": {"x": lag_by_xcorr(em[:, 0], nm[:, 0]) * dt, "y": lag_by_xcorr(em[:, 1], nm[:, 1]) * dt},
        "sensor_nrmse": [nrmse(ev[:, j], nv[:, j]) for j in range(ev.shape[1])],
        "native_peak_m": peak_rms(nm).peak.as_dict(),
        "exudyn_peak_m": peak_rms(em).peak.as_dict(),
        "time": t, "native_mid": nm, "exudyn_mid": em, "native_sensors": nv, "exudyn_sensors": ev,
    }


def _self_difference(a: dict, b: dict, period: float) -> dict:
    """NRMSE of the coupler midpoint between two runs of one solver (``b`` on ``a``'s grid)."""
    nm = _on_grid(b["time"], b["coupler_mid"], a["time"], period)
    return {ax: nrmse(nm[:, j], a["coupler_mid"][:, j]) for j, ax in enumerate("xy")}


#: Keys of one variant's comparison kept in the results (the rest are arrays for the figures).
COMPARISON_KEYS = ("nrmse", "peak_difference", "lag_s", "native_peak_m", "exudyn_peak_m", "sensor_nrmse",
                   "native_floquet_max_abs", "fixed_point", "geometric_stiffness")


def uncontrolled_response(cfg: Config, st: Settings, rpm: float | None = None, progress=print,
                          exudyn_cfg: Config | None = None, variants: tuple | None = None) -> dict:
    """Steady uncontrolled cycle of Exudyn and of native variants (stiffness damping).

    Returns the comparison of every geometric-stiffness setting of `variants` (default: the
    one of `cfg`) with the one Exudyn cycle (``native[variant]``; the keys of
    :data:`COMPARISON_KEYS` and the arrays also at the top level, for :data:`MATCHED` when it
    is among the variants, else the first) and, when ``st.refine`` holds this speed, each
    solver's discretisation error estimated by halving its resolution (``discretisation``).
    ``exudyn_cfg`` (default `cfg`) lets a test give the Exudyn side a perturbed model.
    """
    variants = (cfg.model.geometric_stiffness,) if variants is None else tuple(variants)
    primary = MATCHED if MATCHED in variants else variants[0]
    c = stiffness_damped(cfg, rpm)
    ce = stiffness_damped(cfg if exudyn_cfg is None else exudyn_cfg, rpm)
    rpm_ = c.operation.crank_speed_rpm
    T = c.operation.period
    progress(f"uncontrolled response at {rpm_:g} rpm (Exudyn, {st.exudyn_cycles} cycles)")
    exu = _exudyn_last_cycle(ce, st.response_mesh, st.exudyn_cycles, st.steps_per_cycle)
    out = {"rpm": rpm_, "mesh": st.response_mesh, "native_subintervals": st.subintervals,
           "exudyn_cycles": st.exudyn_cycles, "exudyn_steps_per_cycle": st.steps_per_cycle,
           "native": {}, "timing_s": {"exudyn": exu["timing_s"], "native": {}}}
    nats = {}
    for v in variants:
        progress(f"uncontrolled response at {rpm_:g} rpm (native, geometric stiffness {v})")
        nat = nats[v] = _native_steady(with_geometric_stiffness(c, v), st.response_mesh, st.subintervals)
        cmp_ = compare_steady(nat, exu, T)
        cmp_.update({"geometric_stiffness": v, "native_floquet_max_abs": nat["floquet_max_abs"],
                     "fixed_point": nat["fixed_point"]})
        out["native"][v] = cmp_
        out["timing_s"]["native"][v] = nat["timing_s"]["steady_cycle"]
    if rpm_ in st.refine:
        progress(f"discretisation errors at {rpm_:g} rpm (each solver at half its time step and mesh)")
        cm = with_geometric_stiffness(c, primary)
        half_mesh = max(1, st.response_mesh // 2)
        nat_dt = _native_steady(cm, st.response_mesh, st.subintervals // 2)
        nat_h = _native_steady(cm, half_mesh, st.subintervals)
        exu_dt = _exudyn_last_cycle(ce, st.response_mesh, st.exudyn_cycles, st.steps_per_cycle // 2)
        exu_h = _exudyn_last_cycle(ce, half_mesh, st.exudyn_cycles, st.steps_per_cycle)
        out["discretisation"] = {
            "how": (f"NRMSE of each solver's cycle against itself at half the time resolution "
                    f"(native S = {st.subintervals // 2}, Exudyn T/{st.steps_per_cycle // 2}) and at mesh "
                    f"{half_mesh}; the error of the finer run is this difference over (2^p - 1), p = 2 "
                    f"in time (native midpoint matrices, Exudyn generalized-alpha) and p = 4 in the mesh "
                    f"(cubic elements, measured on the frequencies): upper estimates with p = 2 throughout"),
            "geometric_stiffness": primary,
            "native_time": _self_difference(nats[primary], nat_dt, T),
            "native_mesh": _self_difference(nats[primary], nat_h, T),
            "exudyn_time": _self_difference(exu, exu_dt, T),
            "exudyn_mesh": _self_difference(exu, exu_h, T),
        }
        d = out["discretisation"]
        out["discretisation"]["estimate"] = {
            ax: sum(d[k][ax] for k in ("native_time", "native_mesh", "exudyn_time", "exudyn_mesh")) / 3.0
            for ax in "xy"}
    out.update({k: out["native"][primary][k] for k in COMPARISON_KEYS + ("time", "native_mid", "exudyn_mid")})
    return out


def speed_sweep(cfg: Config, st: Settings, done: dict | None = None, progress=print) -> list:
    """The comparison at each speed of ``st.sweep_rpm`` (reusing `done` by rpm), per variant."""
    done = done or {}
    out = []
    for rpm in st.sweep_rpm:
        r = done.get(rpm) or uncontrolled_response(cfg, st, rpm, progress, variants=VARIANTS)
        out.append({"rpm": r["rpm"], "exudyn_peak_m": r["exudyn_peak_m"],
                    "native": {v: {k: r["native"][v][k] for k in COMPARISON_KEYS} for v in VARIANTS},
                    **({"discretisation": r["discretisation"]} if "discretisation" in r else {})})
    return out


def paper_mesh_controller(cfg: Config, S: int):
    """The native controller designed on the paper mesh: ``(model, Fx, v2)``.

    ``Fx`` ``(S, n_a, 2 n_dof)`` are the gains on the physical state ``[q', q]`` at the
    paper-mesh DOF (native names and order) and ``v2`` ``(S, n_a)`` the offsets, one set
    per crank-angle subinterval; on the Exudyn plant they run as
    ``exudyn_model.PeriodicStateFeedback(Fx, v2, cfg.control.actuator_limit_V)``.
    """
    model = build_model(cfg, "paper")
    ctrl = precompute(model, S, control=True, path="full").controller
    return model, ctrl.Fx, ctrl.v2


def closed_loop(cfg: Config, st: Settings, progress=print, variants=VARIANTS) -> dict:
    """The native controller (paper mesh) on the Exudyn plant and on the native plant of each
    geometric-stiffness variant (``native[variant]``), from the paper's start."""
    c = stiffness_damped(cfg)
    S = st.control_subintervals
    lim = c.control.actuator_limit_V
    progress("closed loop: native controller design and native plant")
    design_model, Fx, v2 = paper_mesh_controller(c, S)
    # the native plant on the same nodes as the Exudyn plant (paper nodes + patch ends); the
    # controller reads the paper-node DOF of its state
    plant = build_model(c, mesh_from_stations(exudyn_paper_stations(c), "paper+patch-ends"))
    idx = common_dofs(plant.mesh, design_model.mesh)
    Nf, Nc = plant.n_dof, design_model.n_dof
    # the plant is propagated with the response scenario's finer subintervals (S = 360 is
    # not converged for a transient, see tests/native_model/test_simulation.py); the gain
    # schedule stays the controller's: Sp/S plant subintervals share one gain set
    Sp = st.subintervals
    if Sp % S:
        raise InputError(f"response subintervals {Sp} must be a multiple of the control subintervals {S}")
    rep = Sp // S
    Fx_plant = np.zeros((Sp, Fx.shape[1], 2 * Nf))
    Fx_plant[:, :, idx] = np.repeat(Fx[:, :, :Nc], rep, axis=0)
    Fx_plant[:, :, Nf + idx] = np.repeat(Fx[:, :, Nc:], rep, axis=0)
    gains = (Fx_plant, np.repeat(v2, rep, axis=0))
    n = st.closed_loop_cycles
    T = c.operation.period
    native = {}
    for v in variants:
        progress(f"closed loop: native plant, geometric stiffness {v}")
        native[v] = _native_transients(build_model(with_geometric_stiffness(c, v), plant.mesh), Sp, n, lim,
                                       gains)

    progress(f"closed loop: Exudyn plant, {n} cycle(s) (feedback inside every Newton iteration)")
    import exudyn_model as ex

    exu_c = _exudyn_last_cycle(c, "paper", n, st.steps_per_cycle, ex.PeriodicStateFeedback(Fx, v2, lim))
    progress("closed loop: Exudyn plant, uncontrolled")
    exu_u = _exudyn_last_cycle(c, "paper", n, st.steps_per_cycle)
    rc, ru = exu_c["full"], exu_u["full"]
    te = rc.time
    exu_peak = {name: cycle_metrics(r.time, r.coupler_mid, T).peak for name, r in (("controlled", rc), ("uncontrolled", ru))}
    exu_red = {ax: 1 - getattr(exu_peak["controlled"], ax) / getattr(exu_peak["uncontrolled"], ax) for ax in "xy"}
    out = {"cycles": n, "subintervals": S, "plant_subintervals": Sp, "actuator_limit_V": lim,
           "exudyn_peak_m": {name: p.as_dict() for name, p in exu_peak.items()},
           "exudyn_reduction_of_last_cycle_peak": exu_red,
           "exudyn_max_abs_voltage_V": float(np.abs(rc.actuator_voltages).max()),
           "exudyn_finite": bool(np.all(np.isfinite(rc.q))),
           "time": te, "exudyn_mid": rc.coupler_mid, "exudyn_uncontrolled_mid": ru.coupler_mid,
           "exudyn_voltages": rc.actuator_voltages,
           "timing_s": {"exudyn_per_cycle": exu_c["timing_s"]["per_cycle"]}, "native": {}}
    for v, nat in native.items():
        on = lambda name, j: np.interp(te, nat[name]["time"], nat[name]["signal"][:, j])  # noqa: E731
        peak = {name: cycle_metrics(nat[name]["time"], nat[name]["signal"][:, :2], T).peak for name in nat}
        na = len(c.actuators)
        out["native"][v] = {
            "geometric_stiffness": v,
            "peak_m": {name: p.as_dict() for name, p in peak.items()},
            "reduction_of_last_cycle_peak": {ax: 1 - getattr(peak["controlled"], ax) / getattr(peak["uncontrolled"], ax)
                                             for ax in "xy"},
            "response_nrmse": {ax: nrmse(rc.coupler_mid[:, j], on("controlled", j)) for j, ax in enumerate("xy")},
            "uncontrolled_response_nrmse": {ax: nrmse(ru.coupler_mid[:, j], on("uncontrolled", j))
                                            for j, ax in enumerate("xy")},
            "voltage_nrmse": [nrmse(rc.actuator_voltages[:, j], on("controlled", 2 + j)) for j in range(na)],
            "max_abs_voltage_V": float(np.abs(nat["controlled"]["signal"][:, 2:]).max()),
            "saturated_fraction": nat["controlled"]["saturated_fraction"],
            "fixed_point": {name: nat[name]["fixed_point"] for name in nat},
            "mid": np.stack([on("controlled", j) for j in range(2)], 1),
            "voltages": np.stack([on("controlled", 2 + j) for j in range(na)], 1),
        }
    return out


def _native_transients(plant, Sp: int, n: int, limit: float, gains) -> dict:
    """Controlled (saturating) and uncontrolled runs of `plant` over `n` cycles from the start,
    with its geometric-stiffness setting (``dynamic``: iterated cycle by cycle). Per run:
    ``time``, ``signal`` (coupler midpoint X, Y, then the actuator voltages), the saturated
    fraction and the fixed-point record."""
    out = {}
    dynamic = plant.cfg.model.geometric_stiffness == "dynamic"
    prop = None if dynamic else precompute(plant, Sp, path="full", control=True, gains=gains)
    for name, kw, lim in (("controlled", {"control": True, "gains": gains}, limit), ("uncontrolled", {}, None)):
        fixed = None
        if dynamic:
            sol = dynamic_march(plant, Sp, n, lim, path="full", **kw)
            r = sol.result
            fixed = {"iterations": sol.iterations, "strain_change": sol.change, "tolerance": FIXED_POINT_TOL}
        else:
            r = march(prop if kw else without_control(prop), n, lim)
        per = (r.q.shape[0] - 1) // n  # response samples per cycle (the scheme's output grid)
        ang = (np.arange(r.q.shape[0]) % per) * 2 * np.pi / per
        mid = np.einsum("nij,nj->ni", coupler_midpoint_operator(plant, ang), r.q)
        out[name] = {"time": r.time, "signal": np.concatenate([mid, r.voltages], axis=1),
                     "saturated_fraction": float(np.mean(r.saturated[:-1])), "fixed_point": fixed}
    return out
