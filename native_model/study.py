"""The time-response study of section 4: uncontrolled and controlled runs with their metrics.

Each case (``uncontrolled``, ``controlled``) is marched ``cycles`` crank cycles from the
paper's start (zero elastic state at crank angle 0, crank at speed); its periodic steady
state comes from the monodromy matrix. The metrics are those of ``results.json``: steady
peak and RMS of the coupler midpoint's elastic X and Y, the largest actuator voltage, the
fraction of subintervals spent saturated, the damping ratios the controller reaches, the
damping of the residual modes under control (spillover), the largest Floquet multiplier.

When the unsaturated periodic closed loop needs more than the actuator limit, it is not
reachable: the saturating loop is then marched on until one cycle repeats the previous one
(:func:`saturated_steady_cycle`), and ``steady_source`` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from native_model.assembly import LinkageModel, build_model, check_model_of
from native_model.cycle_metrics import cycle_metrics
from native_model.errors import InputError, NumericalError
from native_model.geometric import FIXED_POINT_TOL, dynamic_march, dynamic_steady_state
from native_model.parameters import Config
from native_model.simulation import (
    SCHEMES,
    MapClosedLoop,
    ModalClosedLoop,
    Propagation,
    Propagator,
    Response,
    closed_loop_poles,
    march,
    min_uncontrolled_damping,
    precompute,
    steady_state,
)


@dataclass(frozen=True)
class CaseResult:
    """One case: time series at subinterval boundaries and over the steady cycle, metrics.

    ``coupler_mid`` (n, 2) elastic X, Y of the coupler midpoint (m); ``sensor_voltages``
    (n, n_s) (V); ``steady_coupler_mid`` (S + 1, 2) is the steady cycle the metrics are
    taken from (see ``metrics["steady_source"]``).
    """

    name: str
    response: Response
    coupler_mid: np.ndarray
    sensor_voltages: np.ndarray
    steady_coupler_mid: np.ndarray
    metrics: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """The cases of one study, its settings, the model and each case's one-cycle propagators
    (case name -> propagators)."""

    cases: dict
    settings: dict
    model: LinkageModel
    propagators: dict


def _per_actuator(cfg: Config, v: np.ndarray) -> dict:
    return {p.link: float(np.max(np.abs(v[:, i]))) for i, p in enumerate(cfg.actuators)}


def _control_metrics(cfg: Config, prop: MapClosedLoop | ModalClosedLoop, resp: Response, ss_v: np.ndarray) -> dict:
    limit = cfg.control.actuator_limit_V
    nc, nr = cfg.control.controlled_modes, cfg.control.retained_modes
    zc = prop.controller.achieved_damping
    lam_cl = closed_loop_poles(prop)
    z_cl = -lam_cl.real / np.abs(lam_cl)
    z_res = z_cl[:, 2 * nc: 2 * nr: 2]
    return {
        "max_abs_voltage_V": _per_actuator(cfg, resp.voltages),
        "unsaturated_steady_max_abs_voltage_V": _per_actuator(cfg, ss_v),
        "saturated_fraction": float(np.mean(resp.saturated[:-1])),
        "saturation_handling": "voltage clipped to the limit and held over each saturating subinterval",
        "achieved_damping_ratios": {"min": zc.min(0).tolist(), "max": zc.max(0).tolist()},
        "closed_loop_controlled_damping_full_system": {
            "min": z_cl[:, : 2 * nc: 2].min(0).tolist(), "max": z_cl[:, : 2 * nc: 2].max(0).tolist()},
        "residual_damping_ratios": {"min": z_res.min(0).tolist(), "max": z_res.max(0).tolist()},
        "min_damping_any_uncontrolled_mode": min_uncontrolled_damping(prop),
        "steady_state_saturates": bool(np.max(np.abs(ss_v)) > limit),
    }


#: A saturating loop is steady when one more cycle changes the coupler midpoint by less
#: than this fraction of its peak (the periodic limit of the clipped loop has no closed form).
STEADY_CHANGE = 1e-4
#: Cycles marched at most in search of the saturating loop's periodic cycle.
STEADY_MAX_CYCLES = 200


def on_samples(ops: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Outputs (n, k) of the samples `q` (n, N) of a response by an output operator's matrices
    `ops` (per, k, N) at one cycle's sample angles (``sampled(per)``): the system is periodic in
    the angle, so sample j is at sample angle ``j mod per`` (a cycle's n = per + 1 samples end
    where they start)."""
    return np.einsum("nij,nj->ni", ops[np.arange(q.shape[0]) % ops.shape[0]], q)


def saturated_steady_cycle(prop: Propagator, resp: Response, Cmid: np.ndarray,
                           limit: float) -> tuple[np.ndarray, int]:
    """March a saturating closed loop on from the end of `resp` until one cycle repeats the
    previous one (to :data:`STEADY_CHANGE` of its peak); return that cycle's coupler
    midpoint (at its samples, last = first) and the number of extra cycles. `Cmid`: the
    coupler-midpoint operator's matrices at one cycle's samples (``sampled(per)``).

    Raises
    ------
    NumericalError
        If no periodic cycle is reached within :data:`STEADY_MAX_CYCLES`.
    """
    y = np.concatenate([resp.dq[-1], resp.q[-1]])
    prev = None
    for n in range(1, STEADY_MAX_CYCLES + 1):
        r = march(prop, 1, limit, y0=y)
        mid = on_samples(Cmid, r.q)
        if prev is not None and np.max(np.abs(mid - prev)) <= STEADY_CHANGE * np.max(np.abs(mid)):
            return mid, n
        prev = mid
        y = np.concatenate([r.dq[-1], r.q[-1]])
    raise NumericalError(f"the saturating closed loop reached no periodic cycle in {STEADY_MAX_CYCLES} cycles")


#: Default tolerance of the automatic step choice: the time-discretisation error estimate of
#: the coupler midpoint (transient and steady cycle) relative to the peak of the marched response.
DEFAULT_TOLERANCE = 1e-3
#: Radau steps per cycle of the first uncontrolled try of the automatic choice (doubled until
#: the estimate meets the tolerance).
AUTO_FIRST_STEPS = 90
#: Most doublings of the automatic choice (uncontrolled: 90 ... 720 steps per cycle).
AUTO_MAX_DOUBLINGS = 3
#: Radau steps per gain subinterval of the controlled case's first try (doubled until the
#: estimate meets the tolerance). The voltage jumps of the held law at the subinterval
#: boundaries (gains, saturated voltages) drive the modes near the subinterval rate (S = 360
#: at 398 rpm: 2388 Hz, modes 12/13) near resonance, which one or two steps per subinterval
#: do not resolve: on the paper example 2 against 1 gives 3.2e-3, 4 against 2 1.7e-3, 6
#: against 3 6.7e-4 (the estimate meets 1e-3 there, bounding the 6-step error 2.4e-4 against
#: 16 steps; 8 against 4 would give 6.2e-4 at a third more steps).
AUTO_FIRST_CONTROLLED_STEPS = 3
#: Most doublings of the controlled case's steps per gain subinterval (3, 6, 12, 24).
AUTO_MAX_CONTROLLED_DOUBLINGS = 3


@dataclass(frozen=True)
class _Run:
    """One case at one step size: its propagators, responses and sampled outputs."""

    prop: object
    resp: Response
    mid: np.ndarray
    vs: np.ndarray
    ss: object
    smid: np.ndarray


def _run_case(model, cfg, prop, on: bool, cycles: int) -> _Run:
    """March from rest (saturating if controlled); the steady cycle is added by :func:`_with_steady`."""
    limit = cfg.control.actuator_limit_V
    p = prop if on else prop.open_loop
    return _sampled(model, cfg, p, march(p, cycles, limit if on else None))


def _sampled(model, cfg, prop, resp: Response, ss=None, smid=None) -> _Run:
    """`resp` of `prop` with its coupler midpoint and sensor voltages."""
    per, out = prop.samples_per_cycle, model.outputs
    return _Run(prop, resp, on_samples(out.coupler_midpoint.sampled(per), resp.q),
                on_samples(out.sensor_voltages.sampled(per), resp.q), ss, smid)


def _dynamic_run(model, cfg, cycles: int, S: int, path: str) -> tuple[_Run, dict]:
    """The uncontrolled case with the geometric stiffness of its own strains (paper scheme,
    `S` subintervals): the transient iterated cycle by cycle, the steady cycle by its fixed
    point (:mod:`native_model.geometric`; a fixed point that does not converge or diverges
    raises :class:`NumericalError`). Returns the run and the fixed-point record."""
    try:
        with np.errstate(all="ignore"):   # a diverging iteration is reported below, once
            settings = Propagation.of(cfg, S, path=path)
            tr = dynamic_march(model, settings, cycles, None)
            st = dynamic_steady_state(model, settings)
    except NumericalError as exc:
        raise NumericalError(f"the dynamic geometric-stiffness iteration at {S} subintervals per cycle "
                             f"failed: {exc}") from None
    per = tr.propagators.samples_per_cycle
    smid = on_samples(model.outputs.coupler_midpoint.sampled(per), st.result.response.q)
    record = {"tolerance": FIXED_POINT_TOL, "converged": True,
              "transient_iterations_per_cycle": tr.iterations, "transient_strain_change": tr.change,
              "steady_iterations": st.iterations[0], "steady_strain_change": st.change[0]}
    return _sampled(model, cfg, tr.propagators, tr.result, st.result, smid), record


def _steps_per_cycle(prop) -> int:
    """Time steps of one cycle of `prop` (Radau steps, or the paper scheme's subintervals)."""
    return prop.subintervals * getattr(prop.open_loop, "steps_per_map", 1)


def _dynamic_case(model, cfg, cycles: int, path: str, subintervals: int | None, tolerance: float):
    """:func:`_dynamic_run` at ``S/2`` and ``S`` (paper scheme): ``(fine run, estimate,
    fixed-point record of the fine run, steps per cycle of both)``."""
    S = cfg.simulation.subintervals if subintervals is None else int(subintervals)
    coarse, _ = _dynamic_run(model, cfg, cycles, S // 2, path)
    fine, record = _dynamic_run(model, cfg, cycles, S, path)
    est = _difference(fine, coarse, False)
    est["meets_tolerance"] = bool(max(est.values()) <= tolerance)
    return fine, est, record, [_steps_per_cycle(coarse.prop), _steps_per_cycle(fine.prop)]


def _with_steady(model, cfg, run: _Run) -> _Run:
    """`run` with its (unsaturated) periodic steady state and that cycle's coupler midpoint."""
    ss = steady_state(run.prop)
    smid = on_samples(model.outputs.coupler_midpoint.sampled(run.prop.samples_per_cycle), ss.response.q)
    return replace(run, ss=ss, smid=smid)


def _difference(fine: _Run, coarse: _Run, on: bool) -> dict:
    """Step-doubling estimate: the fine run's difference to the coarse run (half the steps),
    relative to the fine run's peak coupler-midpoint displacement, on the coarse run's samples."""
    stride = (fine.mid.shape[0] - 1) // (coarse.mid.shape[0] - 1)
    peak = np.max(np.abs(fine.mid))
    out = {"transient": float(np.max(np.abs(fine.mid[::stride] - coarse.mid)) / peak)}
    if fine.smid is not None:
        out["steady"] = float(np.max(np.abs(fine.smid[::stride] - coarse.smid)) / peak)
    if on:
        vpk = max(np.max(np.abs(fine.resp.voltages)), 1e-300)
        out["voltages"] = float(np.max(np.abs(fine.resp.voltages[::stride] - coarse.resp.voltages)) / vpk)
    return out


def _converged_case(model, cfg, on: bool, cycles: int, scheme: str, path: str,
                    subintervals: int | None, tolerance: float):
    """Run a case at two step sizes (half and full): ``(fine run, estimate, steps per cycle of
    every step size run, in order)``.

    Adaptive (Radau, full path, no given `subintervals`): the steps are doubled until the
    transient's estimate meets `tolerance` (controlled: steps per gain subinterval 3, 6, 12, 24;
    the gains are designed once); the steady cycles are solved for the last two. Given
    `subintervals`: the uncontrolled steps are ``S/2`` and ``S``, the controlled steps per
    gain subinterval 1 and 2.
    """
    S_ctrl = cfg.simulation.subintervals if subintervals is None else int(subintervals)
    radau = scheme == "radau" and path == "full"
    adaptive = radau and subintervals is None
    design = None
    settings = Propagation.of(cfg, S_ctrl, control=on, path=path, scheme=scheme)   # one model, many steps

    def build(level):
        if radau and on:
            m = AUTO_FIRST_CONTROLLED_STEPS * 2 ** level if adaptive else 2 ** level
            return precompute(model, replace(settings, steps_per_subinterval=m), design=design)
        if radau:
            n = AUTO_FIRST_STEPS * 2 ** level if subintervals is None else (max(4, S_ctrl // 2), S_ctrl)[level]
            return precompute(model, replace(settings, subintervals=n))
        return precompute(model, replace(settings, subintervals=S_ctrl // 2 * 2 ** level))  # S/2, S

    first = build(0)
    if radau and on:
        design = (first.plant.modes, first.controller)
    coarse = _run_case(model, cfg, first, on, cycles)
    ladder = [_steps_per_cycle(first)]
    levels = (AUTO_MAX_CONTROLLED_DOUBLINGS if on else AUTO_MAX_DOUBLINGS) if adaptive else 1
    for level in range(1, levels + 1):
        fine = _run_case(model, cfg, build(level), on, cycles)
        ladder.append(_steps_per_cycle(fine.prop))
        if level == levels or _difference(fine, coarse, on)["transient"] <= tolerance:
            break
        coarse = fine
    fine, coarse = _with_steady(model, cfg, fine), _with_steady(model, cfg, coarse)
    est = _difference(fine, coarse, on)
    est["meets_tolerance"] = bool(max(est.values()) <= tolerance)
    return fine, est, ladder


def run_study(cfg: Config, control: str = "both", cycles: int | None = None,
              subintervals: int | None = None, path: str = "full", mesh=None,
              progress=None, scheme: str = "radau", tolerance: float = DEFAULT_TOLERANCE,
              model: LinkageModel | None = None) -> Study:
    """Run the uncontrolled and/or controlled case of the paper's example.

    Every case is run at two step sizes; the reported one is the finer, with the difference
    of the two as its time-discretisation error estimate (``metrics["time_error_estimate"]``,
    relative to the peak of the marched response; a bound on the finer run's error in the asymptotic range,
    where that error is ``2^-p`` of it, ``p`` the order: 5 Radau, 2 paper).

    Parameters
    ----------
    control : {"off", "on", "both"}
    cycles, subintervals : int or None
        Defaults from ``cfg.simulation``. With the Radau scheme and no `subintervals`, the
        uncontrolled steps per cycle (from 90) and the controlled steps per gain subinterval
        (from 3) are doubled until the estimate meets `tolerance`; with `subintervals` given
        the uncontrolled steps are ``subintervals/2`` and ``subintervals``, the controlled
        steps per gain subinterval 1 and 2.
    path : {"full", "modal"}
        Full-state reference or the paper's truncated modal path (always the paper scheme).
    mesh : str, int, Mesh or None
        The mesh of the model built here (None: ``"paper"``); with `model`, None or its mesh.
    scheme : {"radau", "paper"}
    tolerance : float
        Target of the automatic step choice.
    progress : callable or None
        ``progress(total_cycles)`` returns an object with ``update(n)`` and ``close()``.
    model : LinkageModel or None
        The model to run (None: built here from `cfg`), e.g. one model for every point of a
        speed sweep: every propagation setting (crank speed, damping, control, steps) comes
        from `cfg`, never from the model. Refused (:class:`InputError`, naming the first
        differing key) unless built from a configuration that defines the same model
        (:func:`~native_model.assembly.check_model_of`).
    """
    if control not in ("off", "on", "both"):
        raise InputError(f"expected off, on or both, got {control!r}", "control")
    cycles = cfg.simulation.cycles if cycles is None else int(cycles)
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    dynamic = cfg.model.geometric_stiffness == "dynamic"
    if dynamic and path != "full":
        raise InputError("'dynamic' geometric stiffness iterates the full-state response; use --path full",
                         "path")
    if dynamic and control != "off":
        raise InputError("'dynamic' geometric stiffness runs the uncontrolled case only; use --control off",
                         "control")
    if scheme not in SCHEMES:
        raise InputError(f"expected one of {', '.join(SCHEMES)}, got {scheme!r}", "scheme")
    if not tolerance > 0:
        raise InputError(f"expected a positive number, got {tolerance}", "tolerance")
    scheme = "paper" if path == "modal" or dynamic else scheme   # the fixed point is on the paper scheme
    if subintervals is not None and int(subintervals) < 4:
        raise InputError(f"expected at least 4, got {subintervals}", "subintervals")
    if scheme == "paper" and subintervals is not None and (int(subintervals) % 2 or int(subintervals) < 8):
        raise InputError(f"expected an even number of at least 8 with the paper scheme (its time-error "
                         f"estimate halves it), got {subintervals}", "subintervals")
    if model is None:
        model = build_model(cfg, "paper" if mesh is None else mesh)
    else:
        check_model_of(model, cfg, mesh)
    names = [n for n, on in (("uncontrolled", control != "on"), ("controlled", control != "off")) if on]
    limit = cfg.control.actuator_limit_V
    bar = progress(cycles * len(names)) if progress else None
    cases, props = {}, {}
    for name in names:
        on = name == "controlled"
        if dynamic:
            run, est, fixed, ladder = _dynamic_case(model, cfg, cycles, path, subintervals, tolerance)
        else:
            run, est, ladder = _converged_case(model, cfg, on, cycles, scheme, path, subintervals, tolerance)
        if bar is not None:
            bar.update(cycles)
        p, resp, ss = run.prop, run.resp, run.ss
        props[name] = p
        per = p.samples_per_cycle
        smid = run.smid
        T = cfg.operation.period
        cycle_time = np.arange(per + 1) * T / per      # the samples of a steady cycle (last = first)
        m = {"floquet_max_abs": ss.floquet_max_abs,
             "last_cycle": cycle_metrics(resp.time, run.mid, T).as_dict(),
             "periodic_steady": cycle_metrics(cycle_time, smid, T).as_dict(),
             "steps_per_cycle": _steps_per_cycle(p), "steps_per_cycle_ladder": ladder,
             "time_error_estimate": est}
        if dynamic:
            m["geometric_stiffness_fixed_point"] = fixed
        if on:
            m.update(_control_metrics(cfg, p, resp, ss.response.voltages))
            if m["steady_state_saturates"]:
                Cmid = model.outputs.coupler_midpoint.sampled(per)
                scyc, n_more = saturated_steady_cycle(p, resp, Cmid, limit)
                m["steady_source"] = (f"marched to a periodic cycle ({cycles + n_more} cycles in all): the "
                                      "unsaturated periodic loop exceeds the actuator limit")
                m["steady_cycles_needed"] = cycles + n_more
                smid = scyc
            else:
                m["steady_source"] = "periodic solve (unsaturated closed loop)"
        else:
            m.update({"steady_source": "periodic solve", "max_abs_voltage_V": _per_actuator(cfg, resp.voltages),
                      "saturated_fraction": 0.0})
        m.update(cycle_metrics(cycle_time, smid, T).as_dict())
        cases[name] = CaseResult(name, resp, run.mid, run.vs, smid, m)
    if bar is not None:
        bar.close()
    settings = {"cycles": cycles, "subintervals": cfg.simulation.subintervals if subintervals is None else int(subintervals),
                "scheme": scheme, "tolerance": tolerance,
                "path": path, "mesh": model.mesh.spec, "dof": model.n_dof,
                "crank_speed_rpm": cfg.operation.crank_speed_rpm, "damping_model": cfg.model.damping,
                "damping_ratio": cfg.model.damping_ratio, "geometric_stiffness": cfg.model.geometric_stiffness,
                "retained_modes": cfg.control.retained_modes,
                "controlled_modes": cfg.control.controlled_modes,
                "target_damping_ratio": cfg.control.target_damping_ratio,
                "reference_fraction": cfg.control.reference_fraction, "actuator_limit_V": limit,
                "start": "zero elastic state at crank angle 0, crank at speed"}
    return Study(cases, settings, model, props)
