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

from dataclasses import dataclass, field

import numpy as np

from native_model.assembly import LinkageModel, assemble, build_model
from native_model.cycle_metrics import cycle_metrics
from native_model.errors import InputError, NumericalError
from native_model.parameters import Config
from native_model.simulation import (
    CyclePropagators, Response, closed_loop_poles, coupler_midpoint_operator, march,
    precompute, steady_state, without_control,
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
    """The cases of one study, its settings, the model and the one-cycle propagators."""

    cases: dict
    settings: dict
    model: LinkageModel
    propagators: CyclePropagators


def _per_actuator(cfg: Config, v: np.ndarray) -> dict:
    return {p.link: float(np.max(np.abs(v[:, i]))) for i, p in enumerate(cfg.actuators)}


def _control_metrics(cfg: Config, prop: CyclePropagators, resp: Response, ss_v: np.ndarray) -> dict:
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
        "min_damping_any_uncontrolled_mode": float(z_cl[:, 2 * nc:].min()),
        "steady_state_saturates": bool(np.max(np.abs(ss_v)) > limit),
    }


#: A saturating loop is steady when one more cycle changes the coupler midpoint by less
#: than this fraction of its peak (the periodic limit of the clipped loop has no closed form).
STEADY_CHANGE = 1e-4
#: Cycles marched at most in search of the saturating loop's periodic cycle.
STEADY_MAX_CYCLES = 200


def saturated_steady_cycle(prop: CyclePropagators, resp: Response, Cmid: np.ndarray,
                           limit: float) -> tuple[np.ndarray, int]:
    """March a saturating closed loop on from the end of `resp` until one cycle repeats the
    previous one (to :data:`STEADY_CHANGE` of its peak); return that cycle's coupler
    midpoint (S + 1 boundaries) and the number of extra cycles.

    Raises
    ------
    NumericalError
        If no periodic cycle is reached within :data:`STEADY_MAX_CYCLES`.
    """
    S = prop.subintervals
    k = np.arange(S + 1) % S
    y = np.concatenate([resp.dq[-1], resp.q[-1]])
    prev = None
    for n in range(1, STEADY_MAX_CYCLES + 1):
        r = march(prop, 1, limit, y0=y)
        mid = np.einsum("nij,nj->ni", Cmid[k], r.q)
        if prev is not None and np.max(np.abs(mid - prev)) <= STEADY_CHANGE * np.max(np.abs(mid)):
            return mid, n
        prev = mid
        y = np.concatenate([r.dq[-1], r.q[-1]])
    raise NumericalError(f"the saturating closed loop reached no periodic cycle in {STEADY_MAX_CYCLES} cycles")


def run_study(cfg: Config, control: str = "both", cycles: int | None = None,
              subintervals: int | None = None, path: str = "full", mesh="paper",
              progress=None) -> Study:
    """Run the uncontrolled and/or controlled case of the paper's example.

    Parameters
    ----------
    control : {"off", "on", "both"}
    cycles, subintervals : int or None
        Defaults from ``cfg.simulation``.
    path : {"full", "modal"}
        Full-state reference or the paper's truncated modal path.
    progress : callable or None
        ``progress(total_cycles)`` returns an object with ``update(n)`` and ``close()``.
    """
    if control not in ("off", "on", "both"):
        raise InputError(f"expected off, on or both, got {control!r}", "control")
    cycles = cfg.simulation.cycles if cycles is None else int(cycles)
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    S = cfg.simulation.subintervals if subintervals is None else int(subintervals)
    if cfg.model.geometric_stiffness == "dynamic":
        raise InputError("'dynamic' iterates the response's own axial strains, which only the cross-check "
                         "does; the study takes 'none' or 'quasi_static'", "model.geometric_stiffness")
    model = build_model(cfg, mesh)
    names = [n for n, on in (("uncontrolled", control != "on"), ("controlled", control != "off")) if on]
    prop = precompute(model, S, control="controlled" in names, path=path)
    limit = cfg.control.actuator_limit_V
    angles = np.arange(S) * 2 * np.pi / S
    Cmid = coupler_midpoint_operator(model, angles)
    Ds = assemble(model, angles, cfg.operation.crank_speed, damping="none").D_s
    T = cfg.operation.period
    cycle_time = np.arange(S + 1) * T / S            # the S + 1 boundaries of a steady cycle
    bar = progress(cycles * len(names)) if progress else None
    cases = {}
    for name in names:
        on = name == "controlled"
        p = prop if on else without_control(prop)
        resp = march(p, cycles, limit if on else None, progress=bar)
        ss = steady_state(p, controlled=on)
        k = np.arange(resp.q.shape[0]) % S            # the system is periodic in the angle
        ks = np.arange(S + 1) % S
        mid = np.einsum("nij,nj->ni", Cmid[k], resp.q)
        vs = np.einsum("nij,nj->ni", Ds[k], resp.q)
        smid = np.einsum("nij,nj->ni", Cmid[ks], ss.response.q)
        m = {"floquet_max_abs": ss.floquet_max_abs,
             "last_cycle": cycle_metrics(resp.time, mid, T).as_dict(),
             "monodromy_steady": cycle_metrics(cycle_time, smid, T).as_dict()}
        if on:
            m.update(_control_metrics(cfg, prop, resp, ss.response.voltages))
            if m["steady_state_saturates"]:
                scyc, n_more = saturated_steady_cycle(p, resp, Cmid, limit)
                m["steady_source"] = (f"marched to a periodic cycle ({cycles + n_more} cycles in all): the "
                                      "unsaturated periodic loop exceeds the actuator limit")
                m["steady_cycles_needed"] = cycles + n_more
                smid = scyc
            else:
                m["steady_source"] = "monodromy (unsaturated closed loop)"
        else:
            m.update({"steady_source": "monodromy", "max_abs_voltage_V": _per_actuator(cfg, resp.voltages),
                      "saturated_fraction": 0.0})
        m.update(cycle_metrics(cycle_time, smid, T).as_dict())
        cases[name] = CaseResult(name, resp, mid, vs, smid, m)
    if bar is not None:
        bar.close()
    settings = {"cycles": cycles, "subintervals": S, "path": path, "mesh": str(mesh), "dof": model.n_dof,
                "crank_speed_rpm": cfg.operation.crank_speed_rpm, "damping_model": cfg.model.damping,
                "damping_ratio": cfg.model.damping_ratio, "geometric_stiffness": cfg.model.geometric_stiffness,
                "retained_modes": cfg.control.retained_modes,
                "controlled_modes": cfg.control.controlled_modes,
                "target_damping_ratio": cfg.control.target_damping_ratio,
                "reference_fraction": cfg.control.reference_fraction, "actuator_limit_V": limit,
                "start": "zero elastic state at crank angle 0, crank at speed"}
    return Study(cases, settings, model, prop)
