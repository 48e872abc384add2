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
from native_model.assembly import build_model
from native_model.cycle_metrics import cycle_metrics, last_cycle, peak_rms
from native_model.errors import InputError, NumericalError
from native_model.geometric import FIXED_POINT_TOL, QuasiStaticSteps, dynamic_steady_cycle, dynamic_transient
from native_model.mesh import build_mesh, common_dofs, link_stations, mesh_from_stations
from native_model.modes import frozen_modes as native_frozen_modes
from native_model.parameters import Config, with_overrides
from native_model.simulation import Propagation, march, precompute, steady_state


@dataclass(frozen=True)
class Settings:
    """Sizes of one cross-check run."""

    name: str
    angles_deg: tuple
    meshes: tuple            # refined meshes (elements per link), ascending, ratio 2
    modes: int
    response_mesh: int       # mesh of both response models
    subintervals: int        # native Radau steps per cycle of the steady responses
    exudyn_cycles: int       # most cycles to march Exudyn to its steady state
    steps_per_cycle: int     # Exudyn time steps per cycle
    closed_loop_cycles: int
    control_subintervals: int
    sweep_rpm: tuple
    refine: tuple = ()       # speeds at which both solvers' discretisation errors are estimated
    plant_subintervals: int = 1440       # native closed-loop plant: subintervals per cycle
    exudyn_steady_tolerance: float | None = None   # cycle-to-cycle NRMSE that ends Exudyn's run


#: Exudyn's run to steady state stops at the first cycle that differs from the previous one
#: by at most this NRMSE (coupler midpoint, max of X, Y; at most ``exudyn_cycles``). 1e-4 is
#: 1/9 of Exudyn's own time-discretisation error at 398 rpm (T/4000 vs T/2000: 9e-4) and
#: 1/100 of the tightest matched check (1 %). Measured on mesh 4 (20-cycle runs): the cycle
#: where it stops is within 6e-7 (100 rpm, cycle 5), 2.4e-5 (398 rpm, cycle 11) and 6.1e-5
#: (600 rpm, cycle 15) of cycle 20, i.e. below the change itself (the transient decays by
#: 0.03-0.5 per cycle).
EXUDYN_STEADY_TOLERANCE = 1e-4

FULL = Settings("full", tuple(range(0, 360, 45)), (8, 16, 32), 6, 4, 180, 30, 2000, 3, 360,
                (100.0, 200.0, 398.0, 600.0), (398.0, 600.0), 1440, EXUDYN_STEADY_TOLERANCE)
QUICK = Settings("quick", (0, 90, 180, 270), (8, 16), 6, 2, 120, 20, 2000, 1, 360,
                 (100.0, 398.0), (), 720, EXUDYN_STEADY_TOLERANCE)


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


def native_steady_cycle(model, settings: Propagation):
    """``(propagators, steady state, fixed-point record)`` of the uncontrolled steady cycle
    by Radau collocation with `settings`, with the model's geometric-stiffness setting
    (the dynamic one by its fixed point, :func:`~native_model.geometric.dynamic_steady_cycle`)."""
    if model.cfg.model.geometric_stiffness == "dynamic":
        sol = dynamic_steady_cycle(model, settings)
        return sol.propagators, sol.result, {"iterations": sol.iterations[0], "strain_change": sol.change[0],
                                             "tolerance": FIXED_POINT_TOL}
    prop = precompute(model, settings)
    return prop, steady_state(prop), None


def _native_steady(cfg: Config, mesh, steps: int) -> dict:
    t0 = time.process_time()
    model = build_model(cfg, mesh)
    prop, ss, fixed = native_steady_cycle(model, Propagation.of(cfg, steps))
    per = prop.samples_per_cycle
    ang = np.arange(per) * 2 * np.pi / per
    mid = model.outputs.coupler_midpoint.displacement(ss.response.q[:-1], ang)
    vs = np.einsum("nij,nj->ni", model.outputs.sensor_voltages.sampled(per), ss.response.q[:-1])
    T = cfg.operation.period
    return {"time": np.arange(per) * T / per, "coupler_mid": mid, "sensor_voltages": vs,
            "floquet_max_abs": ss.floquet_max_abs, "dof": model.n_dof, "fixed_point": fixed,
            "steps": steps, "timing_s": {"steady_cycle_cpu": time.process_time() - t0}}


def _exudyn_last_cycle(cfg: Config, mesh, cycles: int, steps: int, feedback=None,
                       steady_tolerance: float | None = None) -> dict:
    """Exudyn's last cycle of a run of (at most, with `steady_tolerance`) `cycles` cycles."""
    import exudyn_model as ex

    t0, c0 = time.perf_counter(), time.process_time()
    r = ex.simulate(cfg, cycles=float(cycles), steps_per_cycle=steps, mesh=mesh, feedback=feedback,
                    steady_tolerance=steady_tolerance)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    T = cfg.operation.period
    keep = last_cycle(r.time, T)
    if not np.all(np.isfinite(r.coupler_mid)):
        raise NumericalError("the Exudyn response became non-finite")
    n = int(round(r.cycles))
    return {"time": r.time[keep] - (n - 1) * T, "coupler_mid": r.coupler_mid[keep],
            "sensor_voltages": r.sensor_voltages[keep], "actuator_voltages": r.actuator_voltages[keep],
            "full": r, "cycles": n, "last_change": r.cycle_changes[-1] if r.cycle_changes else None,
            "timing_s": {"total": wall, "total_cpu": cpu, "per_cycle": r.wall_time_s / n}}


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


# --- running the independent pieces in parallel ---------------------------------------------
def _silent(msg) -> None:
    """A progress callback that prints nothing (inside worker processes)."""


def _timed(fn, args):
    t0 = time.perf_counter()
    return fn(*args), time.perf_counter() - t0


def run_tasks(tasks: dict, jobs: int = 1, progress=print) -> dict:
    """Results of independent ``key -> (function, args)`` tasks, by key.

    With ``jobs > 1`` the tasks run in that many worker processes (forked: the libraries are
    already imported), submitted in the order given (put the longest first); otherwise here,
    one after the other. `progress` gets one line per finished task.
    """
    out = {}
    if jobs <= 1 or len(tasks) <= 1:
        for key, (fn, args) in tasks.items():
            out[key], dt = _timed(fn, args)
            progress(f"{_name(key)} done ({dt:.1f} s)")
        return out
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork")) as pool:
        futures = {pool.submit(_timed, fn, args): key for key, (fn, args) in tasks.items()}
        for f in as_completed(futures):
            key = futures[f]
            out[key], dt = f.result()
            progress(f"{_name(key)} done ({dt:.1f} s)")
    return out


#: Rough CPU seconds of each kind of task (measured on the full settings), to start the
#: longest first so that the worker processes finish together.
_COST = {"closed loop, native plant": 20.0, "closed loop, Exudyn plant": 4.0, "Exudyn steady cycle": 4.0,
         "Exudyn steady cycle, half step": 2.0, "Exudyn steady cycle, half mesh": 2.0,
         "native steady cycle": 0.5, "native steady cycle, half step": 0.5, "native steady cycle, half mesh": 0.3,
         "frozen frequencies": 2.0}


def _cost(key) -> float:
    c = _COST.get(key[0], 1.0)
    if key[-1] == "dynamic":
        c *= 1.5
    if key[0].startswith("Exudyn steady") and isinstance(key[1], float):
        c *= key[1] / 400.0     # more cycles to steady state at higher speed
    return c


def longest_first(tasks: dict) -> dict:
    """`tasks` ordered by their estimated cost, largest first."""
    return dict(sorted(tasks.items(), key=lambda kv: -_cost(kv[0])))


def _name(key) -> str:
    return " ".join(f"{k:g} rpm" if isinstance(k, float) else str(k) for k in key)


def _uncontrolled_tasks(cfg: Config, st: Settings, rpm: float | None, exudyn_cfg: Config | None,
                        variants: tuple) -> dict:
    """The independent runs of :func:`uncontrolled_response` at one speed."""
    c = stiffness_damped(cfg, rpm)
    ce = stiffness_damped(cfg if exudyn_cfg is None else exudyn_cfg, rpm)
    r = c.operation.crank_speed_rpm
    mesh, S, spc = st.response_mesh, st.subintervals, st.steps_per_cycle
    tol = st.exudyn_steady_tolerance
    tasks = {("Exudyn steady cycle", r): (_exudyn_last_cycle, (ce, mesh, st.exudyn_cycles, spc, None, tol))}
    if r in st.refine:
        half = max(1, mesh // 2)
        tasks[("Exudyn steady cycle, half step", r)] = (_exudyn_last_cycle,
                                                        (ce, mesh, st.exudyn_cycles, spc // 2, None, tol))
        tasks[("Exudyn steady cycle, half mesh", r)] = (_exudyn_last_cycle,
                                                        (ce, half, st.exudyn_cycles, spc, None, tol))
        cm = with_geometric_stiffness(c, _primary(variants))
        tasks[("native steady cycle, half step", r)] = (_native_steady, (cm, mesh, S // 2))
        tasks[("native steady cycle, half mesh", r)] = (_native_steady, (cm, half, S))
    for v in variants:
        tasks[("native steady cycle", r, v)] = (_native_steady, (with_geometric_stiffness(c, v), mesh, S))
    return tasks


def _primary(variants: tuple) -> str:
    return MATCHED if MATCHED in variants else variants[0]


#: Orders of convergence used to turn a refinement difference into an error estimate of the
#: finer run, ``difference / (2^p - 1)``: Radau IIA in time (order 5; fitted 4.8 on the
#: linkage), generalized-alpha (2) and, for the meshes, 2 (an upper estimate: the cubic
#: elements converge at 4 on the frequencies).
REFINEMENT_ORDER = {"native_time": 5, "native_mesh": 2, "exudyn_time": 2, "exudyn_mesh": 2}


def _uncontrolled_result(cfg: Config, st: Settings, rpm: float | None, variants: tuple, done: dict) -> dict:
    """The comparison of :func:`uncontrolled_response` from the results of its tasks."""
    c = stiffness_damped(cfg, rpm)
    rpm_ = c.operation.crank_speed_rpm
    T = c.operation.period
    exu = done[("Exudyn steady cycle", rpm_)]
    primary = _primary(variants)
    out = {"rpm": rpm_, "mesh": st.response_mesh, "native_subintervals": st.subintervals,
           "native_scheme": "radau", "exudyn_cycles": exu["cycles"], "exudyn_max_cycles": st.exudyn_cycles,
           "exudyn_last_cycle_change": exu["last_change"], "exudyn_steady_tolerance": st.exudyn_steady_tolerance,
           "exudyn_steps_per_cycle": st.steps_per_cycle,
           "native": {}, "timing_s": {"exudyn": exu["timing_s"], "native": {}}}
    nats = {}
    for v in variants:
        nat = nats[v] = done[("native steady cycle", rpm_, v)]
        cmp_ = compare_steady(nat, exu, T)
        cmp_.update({"geometric_stiffness": v, "native_floquet_max_abs": nat["floquet_max_abs"],
                     "fixed_point": nat["fixed_point"]})
        out["native"][v] = cmp_
        out["timing_s"]["native"][v] = nat["timing_s"]["steady_cycle_cpu"]
    if rpm_ in st.refine:
        half_mesh = max(1, st.response_mesh // 2)
        runs = {"native_time": done[("native steady cycle, half step", rpm_)],
                "native_mesh": done[("native steady cycle, half mesh", rpm_)],
                "exudyn_time": done[("Exudyn steady cycle, half step", rpm_)],
                "exudyn_mesh": done[("Exudyn steady cycle, half mesh", rpm_)]}
        d = out["discretisation"] = {
            "how": (f"NRMSE of each solver's cycle against itself at half the time resolution "
                    f"(native {st.subintervals // 2} Radau steps per cycle, Exudyn T/{st.steps_per_cycle // 2}) "
                    f"and at mesh {half_mesh}; the error of the finer run is this difference over (2^p - 1), "
                    f"p = 5 for the native time steps (Radau IIA), 2 for Exudyn's (generalized-alpha) and 2 "
                    f"for the meshes (an upper estimate: the cubic elements converge at 4 on the frequencies)"),
            "geometric_stiffness": primary,
            **{k: _self_difference(nats[primary] if k.startswith("native") else exu, r, T)
               for k, r in runs.items()},
        }
        d["estimate"] = {ax: sum(d[k][ax] / (2 ** p - 1) for k, p in REFINEMENT_ORDER.items()) for ax in "xy"}
    out.update({k: out["native"][primary][k] for k in COMPARISON_KEYS + ("time", "native_mid", "exudyn_mid")})
    return out


def uncontrolled_response(cfg: Config, st: Settings, rpm: float | None = None, progress=print,
                          exudyn_cfg: Config | None = None, variants: tuple | None = None,
                          jobs: int = 1) -> dict:
    """Steady uncontrolled cycle of Exudyn and of native variants (stiffness damping).

    Returns the comparison of every geometric-stiffness setting of `variants` (default: the
    one of `cfg`) with the one Exudyn cycle (``native[variant]``; the keys of
    :data:`COMPARISON_KEYS` and the arrays also at the top level, for :data:`MATCHED` when it
    is among the variants, else the first) and, when ``st.refine`` holds this speed, each
    solver's discretisation error estimated by halving its resolution (``discretisation``).
    ``exudyn_cfg`` (default `cfg`) lets a test give the Exudyn side a perturbed model; `jobs`
    worker processes run the independent pieces (:func:`run_tasks`).
    """
    variants = (cfg.model.geometric_stiffness,) if variants is None else tuple(variants)
    rpm_ = stiffness_damped(cfg, rpm).operation.crank_speed_rpm
    progress(f"uncontrolled response at {rpm_:g} rpm")
    done = run_tasks(_uncontrolled_tasks(cfg, st, rpm, exudyn_cfg, variants), jobs, progress)
    return _uncontrolled_result(cfg, st, rpm, variants, done)


def sweep_entry(r: dict) -> dict:
    """The speed-sweep record of one :func:`uncontrolled_response` (all of :data:`VARIANTS`)."""
    return {"rpm": r["rpm"], "exudyn_peak_m": r["exudyn_peak_m"], "exudyn_cycles": r["exudyn_cycles"],
            "exudyn_last_cycle_change": r["exudyn_last_cycle_change"],
            "native": {v: {k: r["native"][v][k] for k in COMPARISON_KEYS} for v in VARIANTS},
            **({"discretisation": r["discretisation"]} if "discretisation" in r else {})}


def speed_sweep(cfg: Config, st: Settings, done: dict | None = None, progress=print, jobs: int = 1) -> list:
    """The comparison at each speed of ``st.sweep_rpm`` (reusing `done` by rpm), per variant."""
    done = dict(done or {})
    tasks = {}
    for rpm in st.sweep_rpm:
        if rpm not in done:
            tasks.update(_uncontrolled_tasks(cfg, st, rpm, None, VARIANTS))
    runs = run_tasks(tasks, jobs, progress)
    for rpm in st.sweep_rpm:
        if rpm not in done:
            done[rpm] = _uncontrolled_result(cfg, st, rpm, VARIANTS, runs)
    return [sweep_entry(done[rpm]) for rpm in st.sweep_rpm]


def paper_mesh_controller(cfg: Config, S: int):
    """The native controller designed on the paper mesh: ``(model, Fx, v2)``.

    ``Fx`` ``(S, n_a, 2 n_dof)`` are the gains on the physical state ``[q', q]`` at the
    paper-mesh DOF (native names and order) and ``v2`` ``(S, n_a)`` the offsets, one set
    per crank-angle subinterval; on the Exudyn plant they run as
    ``exudyn_model.PeriodicStateFeedback(Fx, v2, cfg.control.actuator_limit_V)``.
    """
    model = build_model(cfg, "paper")
    ctrl = precompute(model, Propagation.of(cfg, S, control=True)).controller
    return model, ctrl.Fx, ctrl.v2


def closed_loop_tasks(cfg: Config, st: Settings, variants=VARIANTS) -> dict:
    """The independent runs of :func:`closed_loop` (the controller is designed here)."""
    c = stiffness_damped(cfg)
    S = st.control_subintervals
    lim = c.control.actuator_limit_V
    design_model, Fx, v2 = paper_mesh_controller(c, S)
    # the native plant on the same nodes as the Exudyn plant (paper nodes + patch ends); the
    # controller reads the paper-node DOF of its state
    plant = build_model(c, mesh_from_stations(exudyn_paper_stations(c), "paper+patch-ends"))
    idx = common_dofs(plant.mesh, design_model.mesh)
    Nf, Nc = plant.n_dof, design_model.n_dof
    # the plant is propagated with finer subintervals (S = 360 is not converged for a
    # transient, see tests/native_model/test_simulation.py); the gain schedule stays the
    # controller's: Sp/S plant subintervals share one gain set
    Sp = st.plant_subintervals
    if Sp % S:
        raise InputError(f"plant subintervals {Sp} must be a multiple of the control subintervals {S}")
    rep = Sp // S
    Fx_plant = np.zeros((Sp, Fx.shape[1], 2 * Nf))
    Fx_plant[:, :, idx] = np.repeat(Fx[:, :, :Nc], rep, axis=0)
    Fx_plant[:, :, Nf + idx] = np.repeat(Fx[:, :, Nc:], rep, axis=0)
    gains = (Fx_plant, np.repeat(v2, rep, axis=0))
    n = st.closed_loop_cycles
    import exudyn_model as ex

    tasks = {("closed loop, native plant", v): (_closed_loop_native, (c, v, plant.mesh, Sp, n, lim, gains))
             for v in variants}
    tasks[("closed loop, Exudyn plant", "controlled")] = (
        _exudyn_last_cycle, (c, "paper", n, st.steps_per_cycle, ex.PeriodicStateFeedback(Fx, v2, lim)))
    tasks[("closed loop, Exudyn plant", "uncontrolled")] = (_exudyn_last_cycle, (c, "paper", n, st.steps_per_cycle))
    return tasks


def _closed_loop_native(c: Config, variant: str, mesh, Sp: int, n: int, lim: float, gains) -> dict:
    # output every step (4 per gain subinterval at the full sizes): the saturated voltages
    # are held over a subinterval, and the comparison interpolates them onto Exudyn's grid
    settings = Propagation.of(c, Sp, control=True, gains=gains, resolution_deg=360.0 / Sp)
    return _native_transients(build_model(with_geometric_stiffness(c, variant), mesh), settings, n, lim)


def closed_loop_result(cfg: Config, st: Settings, done: dict, variants=VARIANTS) -> dict:
    """The comparison of :func:`closed_loop` from the results of its tasks."""
    c = stiffness_damped(cfg)
    T = c.operation.period
    exu_c = done[("closed loop, Exudyn plant", "controlled")]
    rc, ru = exu_c["full"], done[("closed loop, Exudyn plant", "uncontrolled")]["full"]
    te = rc.time
    exu_peak = {name: cycle_metrics(r.time, r.coupler_mid, T).peak for name, r in (("controlled", rc), ("uncontrolled", ru))}
    exu_red = {ax: 1 - getattr(exu_peak["controlled"], ax) / getattr(exu_peak["uncontrolled"], ax) for ax in "xy"}
    out = {"cycles": st.closed_loop_cycles, "subintervals": st.control_subintervals,
           "plant_subintervals": st.plant_subintervals, "actuator_limit_V": c.control.actuator_limit_V,
           "exudyn_peak_m": {name: p.as_dict() for name, p in exu_peak.items()},
           "exudyn_reduction_of_last_cycle_peak": exu_red,
           "exudyn_max_abs_voltage_V": float(np.abs(rc.actuator_voltages).max()),
           "exudyn_finite": bool(np.all(np.isfinite(rc.q))),
           "time": te, "exudyn_mid": rc.coupler_mid, "exudyn_uncontrolled_mid": ru.coupler_mid,
           "exudyn_voltages": rc.actuator_voltages,
           "timing_s": {"exudyn_per_cycle": exu_c["timing_s"]["per_cycle"],
                        "exudyn_cpu": exu_c["timing_s"]["total_cpu"], "native_cpu": {}},
           "native": {}}
    na = len(c.actuators)
    for v in variants:
        nat = done[("closed loop, native plant", v)]
        on = lambda name, j: np.interp(te, nat[name]["time"], nat[name]["signal"][:, j])  # noqa: E731
        peak = {name: cycle_metrics(nat[name]["time"], nat[name]["signal"][:, :2], T).peak
                for name in ("controlled", "uncontrolled")}
        out["timing_s"]["native_cpu"][v] = nat["cpu_s"]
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
            "fixed_point": {name: nat[name]["fixed_point"] for name in ("controlled", "uncontrolled")},
            "mid": np.stack([on("controlled", j) for j in range(2)], 1),
            "voltages": np.stack([on("controlled", 2 + j) for j in range(na)], 1),
        }
    return out


def closed_loop(cfg: Config, st: Settings, progress=print, variants=VARIANTS, jobs: int = 1) -> dict:
    """The native controller (paper mesh) on the Exudyn plant and on the native plant of each
    geometric-stiffness variant (``native[variant]``), from the paper's start; `jobs` worker
    processes run the independent pieces (:func:`run_tasks`)."""
    progress("closed loop: native controller design")
    done = run_tasks(closed_loop_tasks(cfg, st, variants), jobs, progress)
    return closed_loop_result(cfg, st, done, variants)


def _native_transients(plant, settings: Propagation, n: int, limit: float) -> dict:
    """Controlled (saturating) and uncontrolled runs of `plant` with `settings` (given gains)
    over `n` cycles from the start, with its geometric-stiffness setting (``dynamic``: iterated
    cycle by cycle). Per run:
    ``time``, ``signal`` (coupler midpoint X, Y, then the actuator voltages), the saturated
    fraction and the fixed-point record."""
    c0 = time.process_time()
    out = {}
    if plant.cfg.model.geometric_stiffness == "dynamic":
        qs = QuasiStaticSteps.of(plant, settings)
        runs = (("controlled", qs, limit), ("uncontrolled", qs.open_loop, None))
    else:
        prop = precompute(plant, settings)
        runs = (("controlled", prop, limit), ("uncontrolled", prop.open_loop, None))
    for name, p, lim in runs:
        fixed = None
        if isinstance(p, QuasiStaticSteps):
            sol = dynamic_transient(p, n, lim)
            r = sol.result
            fixed = {"iterations": sol.iterations, "strain_change": sol.change, "tolerance": FIXED_POINT_TOL}
        else:
            r = march(p, n, lim)
        per = (r.q.shape[0] - 1) // n  # response samples per cycle (the scheme's output grid)
        ang = (np.arange(r.q.shape[0]) % per) * 2 * np.pi / per
        mid = plant.outputs.coupler_midpoint.displacement(r.q, ang)
        out[name] = {"time": r.time, "signal": np.concatenate([mid, r.voltages], axis=1),
                     "saturated_fraction": float(np.mean(r.saturated[:-1])), "fixed_point": fixed}
    out["cpu_s"] = time.process_time() - c0
    return out
