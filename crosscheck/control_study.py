"""The control study: what three actuators can do within the limit, and which controller gets there.

One design model (by default the native model on the Exudyn plant's nodes: paper nodes +
patch ends, which removes the paper mesh's 5.5 % stiffness error) and three plants:

* ``native`` — the design model itself (matched);
* ``native_fine`` — the native model on a finer mesh (every element halved): modes the
  design model lacks or misplaces (spillover);
* ``exudyn`` — the independent nonlinear Exudyn linkage. It measures the elastic state at
  the paper mesh's DOF only, so the full-state rows run on it only with the paper mesh as
  design model; the sensor-based rows always do.

All use the cross-check's damping model (stiffness-proportional, mode 1 at ``zeta``), the
only one the Exudyn beams have. Controllers sample at ``S_c = S / hold`` boundaries per
cycle and hold their voltages (:mod:`native_model.periodic_plant`), except the paper's,
which acts continuously inside each subinterval as in :mod:`native_model.simulation`.

Rows: uncontrolled; the paper's controller clipped at the limit and unclipped; periodic LQR
(input weight the most aggressive that keeps the run within the limit); optimal
feedforward + LQR; MPC tracking the bound's optimal cycle; the observer-based MPC (Kalman
filter from the three PVDF sensors); and the bound itself (the optimal periodic input
applied open loop). Every row is marched from the paper's start (zero elastic state at
crank angle 0, crank at speed); its steady cycle is the last marched cycle.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from crosscheck.scenarios import exudyn_paper_stations, stiffness_damped, with_geometric_stiffness
from native_model.assembly import assemble, build_model
from native_model.errors import InputError, NumericalError
from native_model.geometric import dynamic_steady_state, with_strains
from native_model.mesh import common_dofs, mesh_from_stations
from native_model.mpc import MPCPolicy, condense
from native_model.observer import ObserverPolicy, design_filter
from native_model.optimal_input import min_peak, min_rms
from native_model.parameters import Config
from native_model.periodic_lqr import monodromy_of, periodic_lqr
from native_model.periodic_plant import (
    CLIP_TOL,
    LinearLaw,
    Measurement,
    affine_cycle,
    boundary_angles,
    coarsen,
    held_input_maps,
    march_held,
    midpoint_output,
    nodal_translation_output,
    periodic_policy,
    periodic_state,
    sensor_output,
    strain_energy_factor,
)
from native_model.simulation import Propagation, march, precompute


@dataclass(frozen=True)
class Settings:
    """Run settings of the study (the physics is in the parameter file).

    ``design_mesh`` the design model's nodes: ``"patch-ends"`` (paper nodes + patch ends,
    the Exudyn plant's nodes) or ``"paper"`` (the paper's 30 DOF, 5.5 % stiff in mode 1);
    ``plant_subintervals`` S per cycle of the native plants; ``hold`` plant subintervals per
    controller step; ``cycles`` marched from the paper's start; ``horizon`` of the MPC in
    controller steps; ``sensor_noise_V`` the RMS noise of each PVDF sensor voltage;
    ``disturbance_V`` the input-equivalent process noise of the Kalman filter;
    ``ff_fraction`` of the limit given to the feedforward of FF + LQR (the rest is the
    feedback's transient budget); ``voltage_margin`` the fraction of the limit the LQR
    designs keep free on the design plant (for model error on the other plants);
    ``exudyn_substeps`` Exudyn time steps per controller step; ``bound_limits`` the limits of the bound table (None = unlimited);
    ``geometric_stiffness`` the stiffening by the axial forces of the design model and the
    native plants (None: the configuration's ``model.geometric_stiffness``; ``"dynamic"``,
    the one that matches the Exudyn plant, see :func:`operating_point_model`), with
    ``dynamic_subintervals`` per cycle for its nonlinear steady cycles and
    ``operating_point_iterations`` re-linearisations about the optimal input's cycle.
    """

    name: str = "full"
    design_mesh: str = "patch-ends"
    plant_subintervals: int = 360
    hold: int = 3
    cycles: int = 10
    horizon: int = 10
    sensor_noise_V: float = 0.01
    disturbance_V: float = 10.0
    ff_fraction: float = 0.9
    voltage_margin: float = 0.05
    exudyn: bool = True
    exudyn_substeps: int = 18
    bound_limits: tuple = (250.0, 500.0, 1000.0, None)
    seed: int = 0
    geometric_stiffness: str | None = "dynamic"
    dynamic_subintervals: int = 1440
    operating_point_iterations: int = 3


FULL = Settings()
QUICK = Settings("quick", plant_subintervals=120, hold=2, cycles=6, horizon=5, exudyn=False,
                 bound_limits=(250.0, 500.0, None), geometric_stiffness=None)

#: Settling band: the response is settled once it stays within this fraction of the steady
#: joint peak of its steady cycle (the issue's "settling time to 5 %").
SETTLING_BAND = 0.05
#: DMD rank cut of :func:`transient_floquet`: singular values of the cycle-to-cycle
#: differences below this fraction of the largest are taken for the solver's convergence
#: floor (Exudyn's Newton tolerance, ~1e-8 of the state), not transient. A cut above a mode's
#: share biases the others (a mode at 5e-5 cut at 1e-4 moved |mu|max by 1 %).
TRANSIENT_RANK_TOL = 1e-6
#: Cycle starts :func:`transient_floquet` leaves out: from the paper's zero start the first
#: cycles are as far from the steady cycle as the response itself, outside the range where
#: the cycle map of the nonlinear Exudyn plant is linear. Measured on Exudyn (10 cycles): the
#: open-loop bound input gave a spurious 0.525 with the first cycles (0.351 without the
#: first two; the open-loop plant's multipliers are 0.347-0.348 with or without them); the
#: uncontrolled and the MPC rows change by < 0.002.
TRANSIENT_SKIP = 2
#: Singular directions of the transient's differences within this factor of the floor it
#: stalls at are cut from :func:`transient_floquet`. Measured: the MPC on its matched native
#: plant decays by 0.04-0.09 per cycle to a floor of 2e-7 (the QP's) by cycle 7, and the
#: floor's differences gave a spurious 0.49-1.6; with the cut 0.073. The Exudyn rows'
#: transients do not stall in 10 cycles (unchanged).
TRANSIENT_FLOOR_FACTOR = 10.0
#: A stall of the differences counts as the floor only below this fraction of the first
#: kept one (solver tolerances are 1e-6..1e-8 of the state; a transient of several modes
#: may grow for a cycle on its way down, as in the tests' affine map at 1e-3).
TRANSIENT_FLOOR_LEVEL = 1e-4
#: Input weights tried for the LQR (dimensionless: volts in units of the limit, outputs in
#: units of the open-loop peak), from aggressive to gentle.
R_GRID = tuple(10.0 ** np.arange(-3.0, 2.01, 0.25))


# --- design -----------------------------------------------------------------------------
@dataclass
class Design:
    """The design model at plant and controller rate, its outputs, bound and gains."""

    cfg: Config
    st: Settings
    model: object
    fine: object
    coarse: object
    C_mid: np.ndarray
    Q: np.ndarray
    open_peak: float
    bounds: dict
    rms_bounds: dict
    whole_linkage: dict
    lqr: dict
    ff_lqr: dict
    mpc_ref: tuple
    paper_gains: tuple
    timings: dict
    operating_point: dict | None = None
    strains: object = None
    phases: list | None = None


def output_weight(C: np.ndarray, scale: float) -> np.ndarray:
    """``Q_k = C_k' C_k / scale^2`` plus a floor of 1e-9 of its largest entry (positive definite)."""
    Q = np.einsum("kpi,kpj->kij", C, C) / scale ** 2
    return Q + 1e-9 * np.max(np.abs(Q)) * np.eye(Q.shape[1])


def input_weight(r: float, limit: float, n_a: int) -> np.ndarray:
    """``R = r I / limit^2``: volts measured in units of the limit."""
    return r * np.eye(n_a) / limit ** 2


def _joint(out):
    return float(np.max(np.abs(out)))


def _largest_r_fitting(design_run, limit):
    """The most aggressive input weight of :data:`R_GRID` whose run stays within `limit`
    (bisection on the grid: the peak voltage falls as the weight grows)."""
    fits = {}

    def ok(i):
        if i not in fits:
            gain, run = design_run(R_GRID[i])
            fits[i] = (np.max(np.abs(run.v)) <= limit, gain, run)
        return fits[i][0]

    lo, hi = 0, len(R_GRID) - 1
    if not ok(hi):
        raise NumericalError(f"no LQR weight in the grid keeps the voltages within {limit:g} V")
    if ok(lo):
        hi = lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return R_GRID[hi], fits[hi][1], fits[hi][2]


def make_design(cfg: Config, st: Settings, progress=print) -> Design:
    """Bounds, LQR, FF + LQR and MPC reference on the design model; the paper's controller.

    The paper's controller is designed as in the paper: on the paper mesh with the
    configuration's own damping model (its assumed modal damping); every plant, and the
    other designs, use stiffness-proportional damping.
    """
    paper_cfg = cfg
    cfg = stiffness_damped(cfg if st.geometric_stiffness is None
                           else with_geometric_stiffness(cfg, st.geometric_stiffness))
    limit = cfg.control.actuator_limit_V
    S, h = st.plant_subintervals, st.hold
    if h < 1 or S % h:
        raise InputError(f"hold {h} must divide the plant subintervals {S}")
    timings = {}
    t0 = time.perf_counter()
    model = build_model(cfg, design_mesh(cfg, st.design_mesh))
    operating = strains = None
    if cfg.model.geometric_stiffness == "dynamic":
        progress("dynamic geometric stiffness: linearising about the optimal input's steady cycle")
        model, strains, operating = operating_point_model(model, st, limit)
        timings["operating_point_s"] = time.perf_counter() - t0
    fine = held_input_maps(model, Propagation.of(cfg, S))
    coarse = coarsen(fine, h)
    C_mid = midpoint_output(model, S)
    cyc = affine_cycle(fine, C_mid, h)
    open_peak = _joint(cyc.free) if operating is None else operating["nonlinear_joint_peak_m"][0]
    timings["maps_s"] = time.perf_counter() - t0
    progress(f"bound: LP and QP at {', '.join('unlimited' if x is None else f'{x:g} V' for x in st.bound_limits)}")
    bounds, rms_bounds = {}, {}
    t0 = time.perf_counter()
    for lim in st.bound_limits:
        bounds[lim] = min_peak(cyc, lim)
    timings["lp_s"] = (time.perf_counter() - t0) / len(st.bound_limits)
    t0 = time.perf_counter()
    for lim in st.bound_limits:
        rms_bounds[lim] = min_rms(cyc, lim)
    timings["qp_s"] = (time.perf_counter() - t0) / len(st.bound_limits)
    whole = whole_linkage(model, fine, h, bounds, limit)
    # LQR: weights on the midpoint at the controller boundaries
    Q = output_weight(C_mid[::h], open_peak)
    budget = limit * (1.0 - st.voltage_margin)

    def lqr_run(r, ref=None):
        gain = periodic_lqr(coarse.Phi, coarse.GD, Q, input_weight(r, limit, coarse.n_inputs))
        y_ref, v_ref = ref if ref is not None else (np.zeros((coarse.subintervals, coarse.n_states)),
                                                    np.zeros((coarse.subintervals, coarse.n_inputs)))
        law = LinearLaw(gain.K, y_ref, v_ref)
        return gain, march_held(fine, h, law, st.cycles)

    progress("periodic LQR: input weight for the voltage limit")
    t0 = time.perf_counter()
    r, gain, _ = _largest_r_fitting(lqr_run, budget)
    timings["lqr_s"] = time.perf_counter() - t0
    lqr = {"r": r, "gain": gain, "law": LinearLaw(gain.K, np.zeros((coarse.subintervals, coarse.n_states)),
                                                   np.zeros((coarse.subintervals, coarse.n_inputs)))}
    progress(f"optimal feedforward at {st.ff_fraction:g} x limit + LQR")
    ff = min_peak(cyc, st.ff_fraction * limit)
    y_ff = periodic_state(coarse, ff.v)[:-1]
    r_ff, gain_ff, _ = _largest_r_fitting(lambda rr: lqr_run(rr, (y_ff, ff.v)), budget)
    ff_lqr = {"r": r_ff, "gain": gain_ff, "ff": ff, "law": LinearLaw(gain_ff.K, y_ff, ff.v)}
    opt = bounds.get(limit) or min_peak(cyc, limit)
    mpc_ref = (periodic_state(coarse, opt.v)[:-1], opt.v)
    ctrl = precompute(build_model(paper_cfg, "paper"), Propagation.of(paper_cfg, S, control=True)).controller
    return Design(cfg, st, model, fine, coarse, C_mid, Q, open_peak, bounds, rms_bounds, whole, lqr,
                  ff_lqr, mpc_ref, (ctrl.Fx, ctrl.v2), timings, operating, strains)


def nonlinear_cycle(base, subintervals: int, v: np.ndarray):
    """Steady cycle of the model with the dynamic geometric stiffness (its own axial strains,
    :func:`native_model.geometric.dynamic_steady_state`) under the periodic held input `v`
    (S_c, n_a): the fixed-point solution and its steady joint peak of the coupler midpoint."""
    Sc, na = v.shape
    if subintervals % Sc:
        raise InputError(f"dynamic_subintervals {subintervals} must be a multiple of the {Sc} controller steps")
    gains = (np.zeros((subintervals, na, 2 * base.n_dof)), np.repeat(v, subintervals // Sc, axis=0))
    # the design model's own configuration (built by make_design from the study's)
    sol = dynamic_steady_state(base, Propagation.of(base.cfg, subintervals, control=True, gains=gains))
    r = sol.result.response
    mid = np.einsum("nij,nj->ni", base.outputs.coupler_midpoint.at(np.mod(r.crank_angle, 2 * np.pi)), r.q)
    return sol, _joint(mid)


def operating_point_model(base, st: Settings, limit: float):
    """The design model of the dynamic geometric stiffness: linearised about the steady
    cycle of the optimal input.

    With the dynamic setting the stiffening ``eps(q) K_geo`` depends on the response, so
    the plant is not linear in the input: the optimal input of the model with the
    uncontrolled cycle's strains frozen (exact for the uncontrolled cycle) changes the
    strains. Iterated: strains of the nonlinear steady cycle under the current input
    (:func:`nonlinear_cycle`) -> model with those strains frozen -> its optimal input
    (peak LP at `limit`), `st.operating_point_iterations` times from zero input. Returns the
    last model, its frozen strains (:class:`~native_model.geometric.StrainTable` per
    element) and the history: nonlinear steady joint peak under each input (the first:
    uncontrolled; the last: under the final optimum), the LP's predicted peaks and the
    operating input (the input whose cycle's strains the model has, (S_c, n_a) V).

    The frozen strains make the model exact on the operating cycle, but it is not the
    tangent of the nonlinear map: the strain change ``eps(dq)`` of a perturbation, acting
    through ``K_geo q`` of the operating cycle, is left out.
    """
    S, h, Sd = st.plant_subintervals, st.hold, st.dynamic_subintervals
    v = np.zeros((S // h, len(base.cfg.actuators)))
    peaks, predicted = [], []
    if st.operating_point_iterations < 1:
        raise InputError(f"operating_point_iterations {st.operating_point_iterations} must be at least 1")
    for it in range(st.operating_point_iterations + 1):
        sol, peak = nonlinear_cycle(base, Sd, v)
        peaks.append(peak)
        if it == st.operating_point_iterations:
            break
        table, v_op = sol.strains, v
        model = with_strains(base, table)
        maps = held_input_maps(model, Propagation.of(base.cfg, S))
        opt = min_peak(affine_cycle(maps, midpoint_output(model, S), h), limit)
        v = opt.v
        predicted.append(opt.value)
    return model, table, {"nonlinear_joint_peak_m": peaks, "linearised_bound_m": predicted,
                          "dynamic_subintervals": Sd, "iterations": st.operating_point_iterations,
                          "operating_input_V": v_op}


def whole_linkage(model, fine, hold, bounds, limit) -> dict:
    """What the midpoint's optimal input does to the rest of the linkage, against the input
    that minimises the mean elastic strain energy over the cycle (a QP, within `limit`):
    mean strain energy, largest and RMS elastic nodal translation."""
    S = fine.subintervals
    R = strain_energy_factor(model, S)
    Cn = nodal_translation_output(model, S)
    se_cyc = affine_cycle(fine, R, hold)
    node_cyc = affine_cycle(fine, Cn, hold)

    def measures(v):
        se = 0.5 * np.sum(se_cyc.outputs(v) ** 2, axis=1)
        nodes = np.abs(node_cyc.outputs(v))
        return {"mean_strain_energy_J": float(np.mean(se)), "peak_nodal_deflection_m": float(np.max(nodes)),
                "rms_nodal_deflection_m": float(np.sqrt(np.mean(nodes ** 2)))}

    zero = np.zeros((S // hold, fine.n_inputs))
    mid_opt = bounds.get(limit)
    se_opt = min_rms(se_cyc, limit)
    out = {"uncontrolled": measures(zero), "strain_energy_optimal": measures(se_opt.v)}
    if mid_opt is not None:
        out["midpoint_peak_optimal"] = measures(mid_opt.v)
    unl = bounds.get(None)
    if unl is not None:
        out["midpoint_nulled_unlimited"] = measures(unl.v)
    return out


# --- plants -----------------------------------------------------------------------------
@dataclass
class NativePlant:
    """A native plant for the sampled-data controllers: maps, outputs, measurement."""

    name: str
    model: object
    maps: object
    C_mid: np.ndarray
    C_sens: np.ndarray
    state_map: np.ndarray | None
    noise: float
    rng: np.random.Generator

    def measure(self, k, y):
        """The design-model state and the noisy sensor voltages at plant boundary k."""
        x = y if self.state_map is None else self.state_map @ y
        z = self.C_sens[k] @ y
        if self.noise:
            z = z + self.noise * self.rng.standard_normal(z.shape)
        return Measurement(x, z)


def native_plant(name: str, d: Design, mesh, noise: float, seed: int) -> NativePlant:
    """The design model itself (``mesh is None``) or the native model on finer nodes."""
    S = d.st.plant_subintervals
    if mesh is None:
        model, maps, T = d.model, d.fine, None
    else:
        model = build_model(d.cfg, mesh)
        if d.strains is not None:
            model = with_strains(model, inherited_strains(d.strains, d.model.mesh, model.mesh))
        maps = held_input_maps(model, Propagation.of(d.cfg, S))
        T = state_map(model, d.model)
    return NativePlant(name, model, maps, midpoint_output(model, S), sensor_output(model, S), T, noise,
                       np.random.default_rng(seed))


def inherited_strains(table, coarse_mesh, fine_mesh):
    """Element strains for `fine_mesh` whose elements each lie inside one element of
    `coarse_mesh`: each takes its parent's (the strain is constant per element)."""
    parent = []
    for el in fine_mesh.elements:
        hit = [i for i, p in enumerate(coarse_mesh.elements)
               if p.link == el.link and p.s0 - 1e-12 <= el.s0 and el.s1 <= p.s1 + 1e-12]
        if len(hit) != 1:
            raise InputError(f"element {el.link}[{el.index}] is not inside one element of the design mesh")
        parent.append(hit[0])
    parent = np.array(parent)
    return lambda motion: table(motion)[:, parent]


def design_mesh(cfg: Config, spec: str):
    """The design model's mesh: ``"paper"`` or ``"patch-ends"`` (the Exudyn plant's nodes)."""
    if spec == "paper":
        return "paper"
    if spec == "patch-ends":
        return mesh_from_stations(exudyn_paper_stations(cfg), "paper+patch-ends")
    raise InputError(f"design mesh: expected paper or patch-ends, got {spec!r}")


def fine_mesh(cfg: Config, spec: str):
    """The spillover plant's mesh: the next finer one (patch-ends for a paper design; every
    element of the patch-ends mesh halved for a patch-ends design)."""
    if spec == "paper":
        return design_mesh(cfg, "patch-ends")
    st = exudyn_paper_stations(cfg)
    return mesh_from_stations({k: np.sort(np.concatenate([s, 0.5 * (s[:-1] + s[1:])])) for k, s in st.items()},
                              "patch-ends-bisected")


def state_map(fine_model, coarse_model) -> np.ndarray:
    """``(2 N_c, 2 N_f)``: picks the coarse model's state {q', q} out of the fine model's."""
    idx = common_dofs(fine_model.mesh, coarse_model.mesh)
    Nf, Nc = fine_model.n_dof, coarse_model.n_dof
    T = np.zeros((2 * Nc, 2 * Nf))
    T[np.arange(Nc), idx] = 1.0
    T[Nc + np.arange(Nc), Nf + idx] = 1.0
    return T


# --- metrics ----------------------------------------------------------------------------
def settling_time(t, mid, period) -> float:
    """First time after which the midpoint stays within :data:`SETTLING_BAND` of the steady
    joint peak around its steady cycle (the last cycle, repeated periodically), s."""
    n_cyc = int(round(t[-1] / period))
    last = t >= t[-1] - period * (1 - 1e-9)
    ref_t, ref = t[last] - (n_cyc - 1) * period, mid[last]
    phase = np.mod(t, period)
    steady = np.stack([np.interp(phase, ref_t, ref[:, j], period=period) for j in range(2)], 1)
    dev = np.max(np.abs(mid - steady), axis=1)
    band = SETTLING_BAND * np.max(np.abs(ref))
    out = np.nonzero(dev > band)[0]
    return 0.0 if out.size == 0 else float(t[min(out[-1] + 1, len(t) - 1)])


def patch_capacitance(cfg: Config, patch) -> float:
    """Capacitance of an actuator pair (F): its two PZT layers in parallel, each
    ``xi33^T A / h`` with the free permittivity of the parameter file (Table 2)."""
    return 2.0 * cfg.permittivity(cfg.patch_material(patch)) * patch.length * patch.width / patch.layer_thickness


def electrical_power(cfg: Config, v_cycle: np.ndarray, period: float) -> float:
    """Mean absolute electrical power ``|v i|``, ``i = C dv/dt``, over one cycle of sampled
    voltages (n, n_a), summed over the actuators (W). Between samples the voltage moves
    monotonically from ``v0`` to ``v1`` (a held voltage jumps), drawing
    ``int |v| C dv = C |v1 |v1| - v0 |v0|| / 2``."""
    Cp = np.array([patch_capacitance(cfg, p) for p in cfg.actuators])
    v = np.concatenate([v_cycle, v_cycle[:1]], axis=0)
    energy = Cp * np.sum(np.abs(np.diff(v * np.abs(v), axis=0)), axis=0) / 2
    return float(np.sum(energy) / period)


def row_metrics(cfg, t, mid, v, saturated, period, open_peak, bound_reduction) -> dict:
    """The table's columns from a marched run (time grid t, midpoint (n, 2), voltages (n, n_a)).

    ``fraction_of_bound_reduction``: the row's reduction of the steady joint peak against
    the plant's own uncontrolled `open_peak`, over the bound's reduction on the design model.
    """
    last = t >= t[-1] - period * (1 - 1e-9)
    prev = (t >= t[-1] - 2 * period * (1 - 1e-9)) & ~last
    body = mid[last][:-1]
    joint = float(np.max(np.abs(body)))
    red = 1.0 - joint / open_peak
    return {
        "steady_peak_m": {"x": float(np.max(np.abs(body[:, 0]))), "y": float(np.max(np.abs(body[:, 1])))},
        "steady_rms_m": {"x": float(np.sqrt(np.mean(body[:, 0] ** 2))), "y": float(np.sqrt(np.mean(body[:, 1] ** 2)))},
        "steady_joint_peak_m": joint,
        "steady_change_last_cycle": float(abs(joint - np.max(np.abs(mid[prev]))) / max(joint, 1e-300)),
        "reduction_of_joint_peak": float(red),
        "fraction_of_bound_reduction": float(red / bound_reduction),
        "settling_time_s": settling_time(t, mid, period),
        "max_abs_voltage_V": float(np.max(np.abs(v))),
        "saturated_fraction": float(np.mean(saturated)),
        "electrical_power_W": electrical_power(cfg, v[last][:-1], period),
    }


def fd_floquet(step, y0: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Floquet multipliers of a (piecewise) linear one-cycle map ``step`` about its periodic
    point ``y0``, from a forward-difference Jacobian with steps ``1e-6 scale`` (exact for a
    linear map up to round-off; for a clipped or constrained loop, the local linearisation
    with the active set of the steady cycle)."""
    base = step(y0)
    J = np.empty((y0.size, y0.size))
    for i in range(y0.size):
        e = np.zeros_like(y0)
        e[i] = 1e-6 * scale[i]
        J[:, i] = (step(y0 + e) - base) / e[i]
    return np.linalg.eigvals(J)


def transient_floquet(cycle_states: np.ndarray, skip: int = TRANSIENT_SKIP,
                      rank_tol: float = TRANSIENT_RANK_TOL) -> np.ndarray:
    """Floquet multipliers identified from a transient: DMD of the cycle-to-cycle differences.

    `cycle_states` (n_c + 1, m) are what the loop exposes at the starts of consecutive cycles
    (any linear function of its state, e.g. the measured plant DOF and the controller's
    estimate). Near a periodic point of the one-cycle map ``x -> M x + c`` the differences
    ``d_j = x_{j+1} - x_j`` obey ``d_{j+1} = M d_j`` exactly, whatever the periodic point, so
    ``d_0 .. d_J`` span a Krylov space of ``M`` and the eigenvalues of ``M`` restricted to it
    (the Ritz values of a DMD with the singular values above `rank_tol` of the largest) are
    the multipliers the transient excites, the slowest-decaying first (Arnoldi on the cycle
    map, with the plant's own transient as the perturbed runs). Needs no linearisation of
    the plant: used on Exudyn, checked against the exact Jacobian on the native plants.
    The first `skip` cycle starts are left out (:data:`TRANSIENT_SKIP`: "near" excludes
    the start of a transient from rest); once the differences stall below
    :data:`TRANSIENT_FLOOR_LEVEL` of the first (one no smaller than the one before: the
    solver's floor), directions within :data:`TRANSIENT_FLOOR_FACTOR` of the
    smallest difference are noise, not transient, and are cut from the DMD.
    """
    x = np.asarray(cycle_states, float)[skip:]
    x = x / (np.max(np.abs(x), axis=0) + 1e-300)
    d = np.diff(x, axis=0).T
    if d.shape[1] < 3:
        raise InputError(f"transient_floquet: needs at least 4 cycle starts after the first {skip}")
    size = np.linalg.norm(d, axis=0)
    stall = np.nonzero((size[1:] >= size[:-1]) & (size[:-1] < TRANSIENT_FLOOR_LEVEL * size[0]))[0]
    floor = TRANSIENT_FLOOR_FACTOR * np.min(size[stall[0]:]) if stall.size else 0.0
    X, Y = d[:, :-1], d[:, 1:]
    U, sv, Vt = np.linalg.svd(X, full_matrices=False)
    r = max(1, int(np.sum(sv > max(rank_tol * sv[0], floor))))
    A = U[:, :r].T @ Y @ Vt[:r].T / sv[:r]
    mu = np.linalg.eigvals(A)
    return mu[np.argsort(-np.abs(mu))]


# --- rows ---------------------------------------------------------------------------------
ROWS = ("uncontrolled", "paper_clipped", "paper_unclipped", "lqr", "ff_lqr", "mpc", "observer_mpc", "bound")
LABELS = {
    "uncontrolled": "uncontrolled",
    "paper_clipped": "paper's controller, clipped at the limit",
    "paper_unclipped": "paper's controller, unclipped",
    "lqr": "periodic LQR",
    "ff_lqr": "optimal feedforward + LQR",
    "mpc": "MPC (tracks the bound's cycle)",
    "observer_mpc": "observer-based MPC (PVDF sensors, Kalman filter)",
    "bound": "the bound: optimal periodic input, open loop",
}


def policy_of(d: Design, name: str):
    """A fresh sampled-data policy for row `name` (None for the paper's rows)."""
    limit = d.cfg.control.actuator_limit_V
    Sc, na = d.coarse.subintervals, d.coarse.n_inputs
    if name == "uncontrolled":
        return periodic_policy(np.zeros((Sc, na)))
    if name == "bound":
        return periodic_policy(d.mpc_ref[1])
    if name == "lqr":
        return d.lqr["law"]
    if name == "ff_lqr":
        return d.ff_lqr["law"]
    if name in ("mpc", "observer_mpc"):
        mpc = MPCPolicy(mpc_phases(d), *d.mpc_ref, limit)
        if name == "mpc":
            return mpc
        Cs = sensor_output(d.model, d.st.plant_subintervals)[:: d.st.hold]
        kf = design_filter(d.coarse, Cs, d.st.sensor_noise_V, d.st.disturbance_V)
        return ObserverPolicy(d.coarse, Cs, kf, mpc)
    return None


def mpc_phases(d: Design):
    """The MPC's condensed QPs (built once per design, kept on it)."""
    if d.phases is None:
        d.phases = condense(d.coarse.Phi, d.coarse.GD, d.Q,
                            input_weight(d.lqr["r"], d.cfg.control.actuator_limit_V, d.coarse.n_inputs),
                            d.lqr["gain"].P, d.st.horizon)
    return d.phases


def _metrics(d: Design, name, t, mid, v, sat, open_peak) -> dict:
    """:func:`row_metrics` against the plant's uncontrolled peak (the run's own for the
    uncontrolled row; the design model's when not given)."""
    if open_peak is None:
        open_peak = _joint(mid[t >= t[-1] - d.cfg.operation.period * (1 - 1e-9)]) if name == "uncontrolled" \
            else d.open_peak
    return row_metrics(d.cfg, t, mid, v, sat, d.cfg.operation.period, open_peak, bound_reduction(d))


def paper_gains_on(d: Design, model) -> tuple:
    """The paper's controller (designed on the paper mesh, as the paper does) as gains on
    the physical state of `model` (zero on the DOF the paper mesh lacks)."""
    Fx, v2 = d.paper_gains
    pm = build_model(d.cfg, "paper")
    if tuple(model.dof_names) == tuple(pm.dof_names):
        return Fx, v2
    return np.einsum("kai,ij->kaj", Fx, state_map(model, pm)), v2


def bound_reduction(d: Design) -> float:
    """The bound's reduction of the steady joint peak at the actuator limit (design model)."""
    return 1.0 - d.bounds[d.cfg.control.actuator_limit_V].value / d.open_peak


def run_native_row(d: Design, plant: NativePlant, name: str, open_peak: float | None = None,
                   floquet: bool = True) -> dict:
    """March row `name` on a native plant; its metrics and time series.

    `open_peak` is the plant's uncontrolled steady joint peak (default: the design model's).
    """
    cfg, st = d.cfg, d.st
    limit = cfg.control.actuator_limit_V
    S, T = st.plant_subintervals, cfg.operation.period
    t0 = time.perf_counter()
    if name.startswith("paper"):
        lim = limit if name == "paper_clipped" else None
        prop = precompute(plant.model, Propagation.of(cfg, S, control=True, gains=paper_gains_on(d, plant.model)))
        r = march(prop, st.cycles, lim)
        # the response's own sample grid (boundaries or dense output)
        Cq = plant.model.outputs.coupler_midpoint.at(np.mod(r.crank_angle, 2 * np.pi))
        mid = np.einsum("nij,nj->ni", Cq, r.q)
        v, sat, t_paper = r.voltages, r.saturated, r.time

        def step(y):
            rr = march(prop, 1, lim, y0=y)
            return np.concatenate([rr.dq[-1], rr.q[-1]])
        y_end = np.concatenate([r.dq[-1], r.q[-1]])
        at = np.searchsorted(r.time, np.arange(st.cycles + 1) * T * (1 - 1e-12))
        starts = np.concatenate([r.dq, r.q], axis=1)[at]
        solve_times, observer = None, False
    else:
        pol = policy_of(d, name)
        run = march_held(plant.maps, st.hold, pol, st.cycles, limit=limit, measure=plant.measure)
        k = np.arange(run.y.shape[0]) % S
        mid = np.einsum("nij,nj->ni", plant.C_mid[k], run.y)
        v, sat = run.v, run.saturated
        y_end = run.y[-1]
        starts = run.y[::S]
        solve_times = getattr(pol, "solve_times", None) or getattr(getattr(pol, "law", None), "solve_times", None)
        observer = isinstance(pol, ObserverPolicy)

        def step(y):
            if observer:
                n = plant.maps.n_states
                pol.prior = y[n:].copy()
                rr = march_held(plant.maps, st.hold, pol, 1, y0=y[:n], limit=limit, measure=noiseless)
                return np.concatenate([rr.y[-1], pol.prior])
            return march_held(plant.maps, st.hold, pol, 1, y0=y, limit=limit, measure=noiseless).y[-1]

        def noiseless(kk, y):
            x = y if plant.state_map is None else plant.state_map @ y
            return Measurement(x, plant.C_sens[kk] @ y)
        if observer:
            observer_error = observer_midpoint_error(d, pol, mid[:: st.hold])
            y_end = np.concatenate([y_end, pol.prior])
    wall = time.perf_counter() - t0
    t = t_paper if name.startswith("paper") else np.arange(mid.shape[0]) * T / S
    m = _metrics(d, name, t, mid, v, sat, open_peak)
    m["wall_time_s"] = wall
    if observer:
        m["observer_midpoint_error_rel_rms"] = observer_error
    else:
        # as on Exudyn (for the loops without sensor noise, which the DMD would fit)
        m["floquet_transient_max_abs"] = float(np.abs(transient_floquet(starts)[0]))
    if solve_times:
        m["qp_solve_time_s"] = {"median": float(np.median(solve_times)), "p95": float(np.percentile(solve_times, 95)),
                                "max": float(np.max(solve_times)), "budget_per_step": T / d.coarse.subintervals}
    if floquet:
        # the one-cycle map about the last marched state (the steady cycle's start)
        scale = np.abs(y_end) + 1e-3 * np.max(np.abs(y_end)) + 1e-300
        mu = fd_floquet(step, y_end, scale)
        m["floquet_max_abs"] = float(np.max(np.abs(mu)))
    else:
        mu = None
    return {"metrics": m, "time": t, "coupler_mid": mid, "voltages": v, "floquet": mu}


def observer_midpoint_error(d: Design, pol: ObserverPolicy, mid_at_samples: np.ndarray) -> float:
    """Relative RMS error of the observer's estimate of the coupler midpoint over the last
    marched cycle, against the plant's midpoint `mid_at_samples` at the controller samples."""
    est = np.array(pol.estimates)
    Sc = d.coarse.subintervals
    mid_est = np.einsum("kij,kj->ki", d.C_mid[:: d.st.hold][np.arange(len(est)) % Sc], est)
    true = mid_at_samples[: len(est)]
    last = slice(len(est) - Sc, len(est))
    return float(np.sqrt(np.mean((mid_est[last] - true[last]) ** 2) / np.mean(true[last] ** 2)))


def mpc_cost_per_step(d: Design, holds=None, cycles: int = 2) -> list:
    """The MPC's QP solve time per step against the controller step (the real-time budget).

    For every hold (plant subintervals per controller step; default: 1, 2 and 1, 2 and 4
    times the study's, those that divide S) the MPC is rebuilt at that rate with the study's horizon
    in steps (so the same QP size), weights and input weight, tracking the bound's optimal
    input resampled at the new steps (and its steady cycle), and marched `cycles` cycles on
    the design plant. Median and 95th percentile of the solve times (wall and CPU), s.
    """
    S, limit, na = d.st.plant_subintervals, d.cfg.control.actuator_limit_V, d.coarse.n_inputs
    if holds is None:
        holds = sorted(h for h in {1, 2, d.st.hold, 2 * d.st.hold, 4 * d.st.hold} if S % h == 0)
    v0 = d.mpc_ref[1]
    out = []
    for h in holds:
        coarse = coarsen(d.fine, h)
        Sc = coarse.subintervals
        v_ref = v0[(np.arange(Sc) * v0.shape[0]) // Sc]
        Q = output_weight(d.C_mid[::h], d.open_peak)
        R = input_weight(d.lqr["r"], limit, na)
        gain = periodic_lqr(coarse.Phi, coarse.GD, Q, R)
        pol = MPCPolicy(condense(coarse.Phi, coarse.GD, Q, R, gain.P, d.st.horizon),
                        periodic_state(coarse, v_ref)[:-1], v_ref, limit)
        march_held(d.fine, h, pol, cycles, limit=limit)
        ts, cpu = np.array(pol.solve_times), np.array(pol.solve_cpu_times)
        out.append({"hold": h, "controller_steps_per_cycle": Sc, "step_s": coarse.dt,
                    "median_s": float(np.median(ts)), "p95_s": float(np.percentile(ts, 95)),
                    "median_cpu_s": float(np.median(cpu)), "p95_cpu_s": float(np.percentile(cpu, 95)),
                    "median_cpu_fraction_of_step": float(np.median(cpu) / coarse.dt)})
    return out


def observer_error_multipliers(d: Design) -> np.ndarray:
    """Floquet multipliers of the Kalman filter's prior error on the design model,
    ``e_{k+1} = A_k (I - L_k C_k) e_k``."""
    Cs = sensor_output(d.model, d.st.plant_subintervals)[:: d.st.hold]
    kf = design_filter(d.coarse, Cs, d.st.sensor_noise_V, d.st.disturbance_V)
    A = d.coarse.Phi
    return np.linalg.eigvals(monodromy_of(A - A @ kf.K @ Cs))


def spillover(d: Design, plant: NativePlant, closed: np.ndarray) -> dict:
    """Decay of every plant mode in the observer-based loop against open loop (spillover).

    `closed` are the multipliers of the closed loop's one-cycle map (plant state + observer
    prior, from its Jacobian). They are paired with the open-loop plant's and the observer
    error's multipliers (optimal assignment by distance); for each plant multiplier the
    decay-rate ratio ``ln|mu_cl| / ln|mu_ol|`` says how the loop changed that mode's
    damping (< 1: damping taken away). Plant multipliers are ranked by open-loop ``|mu|``
    (stiffness damping: by frequency): the first ``2 N_design`` belong to modes the design
    model has, the rest to the plant's unmodelled higher modes.
    """
    mu_ol = np.linalg.eigvals(monodromy_of(plant.maps.Phi))
    order = np.argsort(-np.abs(mu_ol))
    mu_ol = mu_ol[order]
    ref = np.concatenate([mu_ol, observer_error_multipliers(d)])
    r, c = linear_sum_assignment(np.abs(ref[:, None] - closed[None, :]))
    paired = np.empty_like(ref)
    paired[r] = closed[c]
    n_p = mu_ol.size
    with np.errstate(divide="ignore"):
        ratio = np.log(np.abs(paired[:n_p])) / np.log(np.abs(mu_ol))
    nd = d.coarse.n_states
    out = {"closed_loop_max_abs": float(np.max(np.abs(closed))),
           "open_loop_max_abs": float(np.max(np.abs(mu_ol))),
           "decay_ratio_min_modelled": float(np.min(ratio[:nd])),
           "decay_ratio_min_unmodelled": float(np.min(ratio[nd:])) if n_p > nd else None,
           "open_loop_abs_mu_unmodelled_max": float(np.max(np.abs(mu_ol[nd:]))) if n_p > nd else None,
           "closed_loop_abs_mu_unmodelled_max": float(np.max(np.abs(paired[nd:n_p]))) if n_p > nd else None}
    return out


# --- Exudyn rows ------------------------------------------------------------------------
def run_exudyn_row(d: Design, name: str, open_peak: float | None = None) -> dict:
    """March row `name` on the Exudyn plant (the paper's rows with their continuous loop
    evaluated inside Newton, the others with their held voltages)."""
    import exudyn_model as ex
    from crosscheck.control_exudyn import run_held

    cfg, st = d.cfg, d.st
    limit = cfg.control.actuator_limit_V
    S = st.plant_subintervals
    Sc = d.coarse.subintervals
    t0 = time.perf_counter()
    pol = recovered = None
    if name.startswith("paper"):
        Fx, v2 = d.paper_gains
        lim = limit if name == "paper_clipped" else None
        steps = Sc * st.exudyn_substeps
        r = ex.simulate_closed_loop(cfg, Fx, v2, limit=lim, cycles=float(st.cycles),
                                    steps_per_cycle=steps)
        t, mid, v = r.time, r.coupler_mid, r.actuator_voltages
        k = np.floor(np.mod(r.crank_angle, 2 * np.pi) / (2 * np.pi) * S).astype(int) % S
        raw = np.einsum("nai,ni->na", Fx[k], np.concatenate([r.qdot, r.q], axis=1)) + v2[k]
        sat = np.max(np.abs(raw), axis=1) > limit * (1 + CLIP_TOL) if lim is not None else np.zeros(len(t), bool)
        starts = np.concatenate([r.qdot, r.q], axis=1)[::steps]
    else:
        pol = policy_of(d, name)
        recovered = name in FULL_STATE and not exudyn_measures_state(d)
        T = recovered_state_maps(d.model, boundary_angles(S)[:: st.hold]) if recovered else None
        run = run_held(cfg, RecoveredState(pol, T) if recovered else pol, st.cycles, Sc,
                       st.exudyn_substeps, limit)
        t, mid, v, sat = run.time, run.coupler_mid, run.voltages, run.saturated
        starts = run.sample_states[::Sc]
    m = _metrics(d, name, t, mid, v, sat, open_peak)
    m["wall_time_s"] = time.perf_counter() - t0
    if isinstance(pol, ObserverPolicy):
        starts = np.concatenate([starts, np.array(pol.estimates)[::Sc]], axis=1)
        m["observer_midpoint_error_rel_rms"] = observer_midpoint_error(d, pol, mid[:: st.exudyn_substeps])
    m["floquet_transient_max_abs"] = float(np.abs(transient_floquet(starts)[0]))
    if recovered:
        m["state"] = "recovered from the paper-mesh DOF"
    return {"metrics": m, "time": t, "coupler_mid": mid, "voltages": v}


#: Rows that read the design model's full state.
FULL_STATE = ("lqr", "ff_lqr", "mpc")


def exudyn_measures_state(d: Design) -> bool:
    """Whether the Exudyn plant provides the design model's state: it measures the state at
    the paper mesh's DOF only (``exudyn_model.native_state``)."""
    from exudyn_model import native_dof_names

    return tuple(native_dof_names(d.cfg)) == tuple(d.model.dof_names)


def recovered_state_maps(model, angles: np.ndarray) -> np.ndarray:
    """``(n, 2 N, 2 N_p)``: the state of `model` from its paper-mesh DOF (what the Exudyn
    plant measures) at the `n` crank angles (the controller boundaries).

    The DOF the paper mesh lacks (the patch-end nodes) are recovered statically from the
    measured ones, ``q_e = -K_ee^-1 K_em q_m`` (Guyan's condensation, ``K`` the frozen
    stiffness at the crank angle; their inertia and the actuator moments at the patch ends
    neglected), and their rates by the same map: exact for a static state without loads
    on the recovered DOF. Measured on the patch-ends model (S = 120, KED): the recovered
    DOF are off by 0.43 % (RMS) on the uncontrolled steady cycle, by 10 % (displacements)
    and 20 % (rates) on the cycle of the 500 V bound input (the actuator moments act at the
    patch ends); the MPC's reduction of the joint peak on the native plant fed the recovered
    state changes from 36.5 % to 36.4 %. What a full-state controller designed on the
    patch-ends model sees on a plant that exposes the paper-mesh state only.
    """
    m = common_dofs(model.mesh, build_model(model.cfg, "paper").mesh)
    N = model.n_dof
    e = np.setdiff1d(np.arange(N), m)
    K = assemble(model, angles, 0.0, damping="none").K_structural    # the link angles only
    Tq = np.zeros((K.shape[0], N, m.size))
    Tq[:, m, np.arange(m.size)] = 1.0
    Tq[:, e, :] = -np.linalg.solve(K[:, e][:, :, e], K[:, e][:, :, m])
    T = np.zeros((K.shape[0], 2 * N, 2 * m.size))
    T[:, :N, :m.size] = Tq
    T[:, N:, m.size:] = Tq
    return T


class RecoveredState:
    """A full-state policy fed :func:`recovered_state_maps` of the measured paper-mesh state."""

    def __init__(self, policy, T: np.ndarray):
        self.policy, self.T = policy, T

    def __call__(self, c: int, meas: Measurement) -> np.ndarray:
        """The voltages of step `c` from the state recovered from `meas`."""
        return self.policy(c, Measurement(self.T[c] @ meas.state, meas.sensors))


# --- the study ----------------------------------------------------------------------------
def bound_table(d: Design) -> list:
    """The bound at every limit of the settings: peak (LP) and RMS (QP) problems."""
    out = []
    for lim, opt in d.bounds.items():
        q = d.rms_bounds[lim]
        out.append({"limit_V": lim, "peak_bound_m": opt.value, "peak_reduction": 1.0 - opt.value / d.open_peak,
                    "peak_optimum_max_abs_voltage_V": float(np.max(np.abs(opt.v))),
                    "peak_optimum_peak_m": {"x": float(np.max(np.abs(opt.outputs[:, 0]))),
                                            "y": float(np.max(np.abs(opt.outputs[:, 1])))},
                    "rms_bound_m": q.value, "rms_optimum_peak_m": _joint(q.outputs)})
    return out


def goal(results: dict, limit: float) -> dict:
    """Which controllers meet the issue's goal on each plant: within the limit without
    clipping, >= 90 % of the bound's reduction of the steady joint peak, and settling no
    slower than the paper's (clipped) controller on that plant."""
    out = {}
    for plant, rows in results.items():
        paper = rows.get("paper_clipped", {}).get("settling_time_s")
        ok = []
        for name, m in rows.items():
            if name in ("uncontrolled", "paper_unclipped", "bound"):
                continue
            if (m["saturated_fraction"] == 0.0 and m["max_abs_voltage_V"] <= limit * (1 + CLIP_TOL)
                    and m["fraction_of_bound_reduction"] >= 0.9
                    and (paper is None or m["settling_time_s"] <= paper)):
                ok.append(name)
        out[plant] = ok
    return out


def run_control_study(cfg: Config, st: Settings = FULL, progress=print):
    """The whole study: design, bound, every row on every plant.

    Returns ``(results, series)``: a JSON-ready dict and the time series per plant and row.
    """
    d = make_design(cfg, st, progress)
    limit = d.cfg.control.actuator_limit_V
    plants = {"native": native_plant("native", d, None, st.sensor_noise_V, st.seed),
              "native_fine": native_plant("native_fine", d, fine_mesh(d.cfg, st.design_mesh), st.sensor_noise_V,
                                          st.seed)}
    rows, series, spill = {}, {}, None
    for pname, plant in plants.items():
        rows[pname], series[pname] = {}, {}
        # dynamic: the native plants are linearised about the optimum's cycle; every row is
        # measured against the nonlinear uncontrolled steady peak
        open_peak = None if d.operating_point is None else d.open_peak
        for name in ROWS:
            progress(f"{pname}: {LABELS[name]}")
            r = run_native_row(d, plant, name, open_peak)
            if name == "uncontrolled" and open_peak is None:
                open_peak = r["metrics"]["steady_joint_peak_m"]
            if name == "observer_mpc" and plant.state_map is not None:
                spill = spillover(d, plant, r["floquet"])
            rows[pname][name] = r["metrics"]
            series[pname][name] = r
    if st.exudyn:
        rows["exudyn"], series["exudyn"] = {}, {}
        open_peak = None
        for name in ROWS:
            progress(f"exudyn: {LABELS[name]}")
            r = run_exudyn_row(d, name, open_peak)
            if name == "uncontrolled":
                open_peak = r["metrics"]["steady_joint_peak_m"]
            rows["exudyn"][name] = r["metrics"]
            series["exudyn"][name] = r
    results = {
        "settings": {**asdict(st), "damping_model": d.cfg.model.damping, "damping_ratio": d.cfg.model.damping_ratio,
                     "crank_speed_rpm": d.cfg.operation.crank_speed_rpm, "actuator_limit_V": limit,
                     "controller_steps_per_cycle": d.coarse.subintervals,
                     "controller_step_s": d.coarse.dt, "design_dof": d.model.n_dof,
                     "fine_plant_dof": plants["native_fine"].model.n_dof,
                     "start": "zero elastic state at crank angle 0, crank at speed"},
        "design": {"open_loop_joint_peak_m": d.open_peak, "bound": bound_table(d),
                   "whole_linkage": d.whole_linkage, "lqr_input_weight": d.lqr["r"],
                   "ff_lqr_input_weight": d.ff_lqr["r"], "ff_limit_V": st.ff_fraction * limit,
                   "ff_bound_m": d.ff_lqr["ff"].value, "timings_s": d.timings,
                   "geometric_stiffness": d.cfg.model.geometric_stiffness, "operating_point": d.operating_point,
                   "patch_capacitance_F": {p.link: patch_capacitance(d.cfg, p) for p in d.cfg.actuators},
                   "solvers": {"lp": "highs", "qp": "qpoases", "mpc": "qpoases"}},
        "rows": rows,
        "labels": LABELS,
        "spillover_native_fine": spill,
        "mpc_cost_per_step": mpc_cost_per_step(d),
        "goal_met_by": goal(rows, limit),
    }
    return results, series
