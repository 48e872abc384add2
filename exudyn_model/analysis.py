"""Frozen modes, static piezo response and transient runs of the Exudyn linkage model."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import exudyn as exu
import numpy as np

from native_model.errors import InputError, NumericalError
from native_model.parameters import Config

from exudyn_model.model import ExudynModel, build_linkage, eigen, solver_settings

#: Generalized-alpha spectral radius at infinite frequency: damps the kHz axial/element
#: modes numerically while keeping the low modes' period and damping (brief: 0.8-0.9).
SPECTRAL_RADIUS = 0.85
#: Newton tolerance (relative and absolute). With EA ~ 5e6 N a tolerance of 1e-8 does not
#: converge in double precision; 1e-6 does and is far below the measured elastic motion.
NEWTON_TOLERANCE = 1e-6
#: Static Newton tolerance (relative; absolute 1 % of it). The static solve converges
#: quadratically: at 1e-4 the coupler-midpoint deflection of meshes 8, 16, 32 is identical
#: to 11 digits, while 1e-6 stalls on the residual's round-off floor (EA ~ 5e6 N) from
#: mesh 16 (measured).
STATIC_NEWTON_TOLERANCE = 1e-4
#: Default time steps per crank cycle (T/2000).
STEPS_PER_CYCLE = 2000


@dataclass(frozen=True)
class FrozenModes:
    """Natural modes of the frozen linkage (crank locked, at rest) at one crank angle.

    Attributes
    ----------
    crank_angle : float
        Crank angle, rad.
    frequencies_hz : numpy.ndarray
        ``(count,)`` undamped natural frequencies, Hz, increasing.
    shapes : numpy.ndarray
        ``(count, n_native_dof)`` mode shapes in native DOF order (translations in the
        global frame, rotations = elastic slope angle), each scaled to max-abs 1 with its
        largest entry positive.
    dof_names : list of str
        Native DOF names.
    n_coordinates : int
        Exudyn ODE2 coordinates of the model.
    n_constraints : int
        Exudyn algebraic (constraint) equations.
    """

    crank_angle: float
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    dof_names: list
    n_coordinates: int
    n_constraints: int


def _normalise(s: np.ndarray) -> np.ndarray:
    k = int(np.argmax(np.abs(s)))
    return s / s[k]


def frozen_modes(cfg: Config, angles_rad, mesh="paper", count: int = 6) -> list[FrozenModes]:
    """Natural frequencies and mode shapes of the frozen linkage at crank angles.

    Parameters
    ----------
    cfg : Config
        The parameter set.
    angles_rad : array_like
        Crank angles, rad.
    mesh : "paper" or int
        Mesh (see :func:`exudyn_model.build_linkage`).
    count : int
        Number of modes.

    Returns
    -------
    list of FrozenModes
        One per angle.
    """
    if count < 1:
        raise InputError(f"count: must be >= 1 (got {count})")
    out = []
    for th in np.atleast_1d(np.asarray(angles_rad, float)):
        m = build_linkage(cfg, mesh, float(th), locked=True)
        f, v = eigen(m, count)
        shapes = np.array([_normalise(m.native_mode_shape(v[:, i])) for i in range(count)])
        out.append(FrozenModes(float(th), f, shapes, list(m.dof_names), m.n_coordinates,
                               m.n_constraints))
    return out


def first_frequency_rad_s(cfg: Config, mesh="paper") -> float:
    """The model's own first frozen natural frequency at crank angle 0, rad/s."""
    return 2.0 * np.pi * float(frozen_modes(cfg, [0.0], mesh, count=1)[0].frequencies_hz[0])


def stiffness_damping_beta(cfg: Config, mesh="paper") -> float:
    """``beta = 2 zeta / omega_1`` (s): stiffness-proportional damping giving mode 1 ratio zeta.

    ``omega_1`` is the model's own first frozen frequency at crank angle 0 and
    ``zeta = cfg.model.damping_ratio`` (the native ``stiffness`` model's rule).
    """
    return 2.0 * cfg.model.damping_ratio / first_frequency_rad_s(cfg, mesh)


def static_response(cfg: Config, crank_angle: float, actuator_link: str, volts: float,
                    mesh="paper") -> dict:
    """Static deflection of the frozen linkage under one actuator's voltage.

    Parameters
    ----------
    cfg : Config
        The parameter set.
    crank_angle : float
        Crank angle, rad (crank locked, linkage at rest).
    actuator_link : str
        Link whose actuator is energised (the other actuators are at 0 V).
    volts : float
        Actuator voltage, V.
    mesh : "paper" or int
        Mesh.

    Returns
    -------
    dict
        ``coupler_midpoint_displacement_m``: ``[dX, dY]`` (global); ``coupler_midpoint_transverse_m``:
        the component along the coupler's left normal (+ to the left of A->B);
        ``native_q``: the native DOF vector; ``dof_names``.
    """
    acts = cfg.actuators
    if actuator_link not in [p.link for p in acts]:
        raise InputError(f"actuator_link: no actuator on {actuator_link!r}")
    v = np.array([volts if p.link == actuator_link else 0.0 for p in acts], float)
    m = build_linkage(cfg, mesh, crank_angle, locked=True, actuator_volts=v)
    u = solve_static(m)
    d = m.coupler_midpoint(u, crank_angle)[0]
    th2 = float(m.fourbar.links(crank_angle, 1.0)["coupler"].angle[0])
    q, _ = m.native_state(u, np.zeros_like(u), crank_angle, 0.0)
    return {
        "coupler_midpoint_displacement_m": [float(d[0]), float(d[1])],
        "coupler_midpoint_transverse_m": float(-np.sin(th2) * d[0] + np.cos(th2) * d[1]),
        "native_q": q[0],
        "dof_names": list(m.dof_names),
    }


def solve_static(model: ExudynModel) -> np.ndarray:
    """Nonlinear static solution of an assembled model (one load step); ODE2 coordinates.

    Newton tolerances: :data:`STATIC_NEWTON_TOLERANCE` relative, 1 % of it absolute (the
    residual's scale is that of the link forces, N).

    Raises
    ------
    NumericalError
        If Newton fails or the solution is not finite.
    """
    ss = solver_settings(1.0, 1.0, spectral_radius=SPECTRAL_RADIUS, tolerance=NEWTON_TOLERANCE)
    ss.staticSolver.newton.relativeTolerance = STATIC_NEWTON_TOLERANCE
    ss.staticSolver.newton.absoluteTolerance = STATIC_NEWTON_TOLERANCE * 1e-2
    ss.staticSolver.numberOfLoadSteps = 1
    try:
        ok = model.mbs.SolveStatic(ss)
    except Exception as exc:  # Exudyn raises SolverError on failure
        raise NumericalError(f"Exudyn static solve failed: {exc}") from exc
    if ok is False:
        raise NumericalError("Exudyn static solve did not converge")
    u = np.asarray(model.mbs.systemData.GetODE2Coordinates(), float)
    if not np.all(np.isfinite(u)):
        raise NumericalError("Exudyn static solve returned non-finite coordinates")
    return u


@dataclass(frozen=True)
class ExudynResponse:
    """A transient run of the Exudyn linkage.

    Attributes
    ----------
    time : numpy.ndarray
        ``(n,)`` s, from 0 (initial state) at every step.
    crank_angle : numpy.ndarray
        ``(n,)`` prescribed crank angle, rad (unwrapped).
    coupler_mid : numpy.ndarray
        ``(n, 2)`` elastic displacement of the coupler midpoint (absolute minus rigid), m.
    q, qdot : numpy.ndarray
        ``(n, n_dof)`` elastic state in native DOF order and its rate.
    dof_names : list of str
        Native DOF names.
    sensor_voltages : numpy.ndarray
        ``(n, n_sensors)`` V, ``cfg.sensors`` order.
    actuator_voltages : numpy.ndarray
        ``(n, n_actuators)`` V, ``cfg.actuators`` order (those of the converged states).
    wall_time_s : float
        Wall-clock time of the time integration.
    """

    time: np.ndarray
    crank_angle: np.ndarray
    coupler_mid: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    dof_names: list
    sensor_voltages: np.ndarray
    actuator_voltages: np.ndarray
    wall_time_s: float


class FeedbackLoop:
    """Evaluates a controller inside the actuator loads' user functions.

    Exudyn calls the loads' user functions at every residual evaluation of every Newton
    iteration, with the current iterate as the "current" configuration. The voltages are
    computed there from that iterate (so the loop is closed *implicitly*, in the same step,
    with no one-step delay) and cached for the other loads of the same evaluation.

    Why this scheme: feedback computed once per step (pre-step user function) and held over
    the step is an explicit, one-step-delayed loop that excites the kHz element modes even
    at small collocated gains. Evaluated in the loads, the loop is implicit; with the loads'
    numerical Jacobian w.r.t. coordinates *and velocities* (``computeLoadsJacobian = 2``,
    dependencies = every coordinate the native DOF read) Newton converges at useful gains
    and the added damping equals the exact linear closed-loop value (cantilever test:
    zeta 0.01051 vs 0.01053). Without the Jacobian Newton fails at such gains. Cost on the
    paper mesh: about 30 s per crank cycle at T/2000 (vs 0.56 s open loop), since the
    Jacobian perturbs ~100 coordinates/velocities per update.

    Caveat (physics, not numerics): feedback that is collocated on the native 30-DOF mesh
    (e.g. the rotation rates of the nodes enclosing a patch) is *not* collocated on this
    finer mesh, and can be unstable here (spill-over into modes the native model lacks).

    Parameters
    ----------
    model_ref : list
        One-element list that will hold the ExudynModel (the loads are created before the
        model exists).
    controller : callable
        ``controller(t, crank_angle, q, qdot) -> (n_actuators,)`` with native-order ``q``;
        it is called several times per step and must depend only on its arguments.
    n_actuators : int
        Expected length of the controller output.
    """

    def __init__(self, model_ref: list, controller, n_actuators: int):
        self.model_ref = model_ref
        self.controller = controller
        self.n = n_actuators
        self._key = None
        self._rigid_t = None
        self._rigid = None
        self.value = np.zeros(n_actuators)
        self.calls = 0
        self.error: Exception | None = None

    def _native(self, model, u, ut):
        """Fast single-state version of ``ExudynModel.native_state`` (same result)."""
        if getattr(self, "_map", None) is None:
            pr = model.dof_probes
            m = len(pr.points)
            self._map = np.concatenate([pr.P[0], pr.P[1], pr.S[0], pr.S[1]], axis=0)
            self._ref = np.concatenate([pr.pos_ref[:, 0], pr.pos_ref[:, 1],
                                        pr.slope_ref[:, 0], pr.slope_ref[:, 1]])
            self._m = m
        m = self._m
        z = self._ref + self._map @ u
        zt = self._map @ ut
        x, y, sx, sy = z[:m], z[m:2 * m], z[2 * m:3 * m], z[3 * m:]
        sxt, syt = zt[2 * m:3 * m], zt[3 * m:]
        rpos, rvel, rang, rom = (a[0] for a in self._rigid)
        phi = np.arctan2(sy, sx)
        dphi = (sx * syt - sy * sxt) / (sx * sx + sy * sy)
        dq = np.stack([x - rpos[:, 0], y - rpos[:, 1],
                       (phi - rang + np.pi) % (2.0 * np.pi) - np.pi], axis=-1)
        dqt = np.stack([zt[:m] - rvel[:, 0], zt[m:2 * m] - rvel[:, 1], dphi - rom], axis=-1)
        j, c = model._spec_j, model._spec_c
        return dq[j, c][None], dqt[j, c][None]

    def __call__(self, mbs, t: float) -> np.ndarray:
        sd = mbs.systemData
        u = sd.GetODE2Coordinates(exu.ConfigurationType.Current)
        ut = sd.GetODE2Coordinates_t(exu.ConfigurationType.Current)
        key = self._key
        if key is not None and key[0] == t and np.array_equal(key[1], u) and np.array_equal(key[2], ut):
            return self.value
        model = self.model_ref[0]
        th, om = model.drive(t)
        if self._rigid_t != t:
            self._rigid = model.rigid_points(model.dof_probes.points, [th], [om])
            self._rigid_t = t
        q, qd = self._native(model, u, ut)
        try:
            v = np.asarray(self.controller(t, th, q[0], qd[0]), float).reshape(-1)
        except Exception as exc:  # re-raised by integrate() after Exudyn has stopped
            self.error = exc
            v = np.zeros(self.n)
        if self.error is None and (v.shape != (self.n,) or not np.all(np.isfinite(v))):
            self.error = NumericalError(
                f"controller returned {v!r} at t = {t:g} s (need {self.n} finite voltages)")
            v = np.zeros(self.n)
        self.calls += 1
        self._key = (t, u.copy(), ut.copy())
        self.value = v
        return v


def integrate(model: ExudynModel, t_end: float, step: float, loop: FeedbackLoop | None = None,
              load_jacobian: int = 0, progress: bool = False):
    """Run generalized-alpha on an assembled model; record the state after every step.

    Returns
    -------
    t : numpy.ndarray
        ``(n,)`` times (0 = initial state).
    U, Ut : numpy.ndarray
        ``(n, n_coordinates)`` ODE2 coordinates and velocities.
    V : numpy.ndarray
        ``(n, n_actuators)`` voltages of the converged states (zeros without `loop`).
    wall : float
        Wall time of the integration, s.

    Raises
    ------
    NumericalError
        On a Newton failure, a non-finite state or a controller error.
    """
    mbs = model.mbs
    sd = mbs.systemData
    n_act = len(model.actuator_patches)
    ts, Us, Uts, Vs = [0.0], [sd.GetODE2Coordinates(exu.ConfigurationType.Initial)], [], []
    Uts.append(sd.GetODE2Coordinates_t(exu.ConfigurationType.Initial))
    Vs.append(loop(mbs, 0.0).copy() if loop is not None else np.zeros(n_act))
    n_steps = int(round(t_end / step))
    report = max(1, n_steps // 20)

    def post(mbs_, t):
        if t <= ts[-1]:  # Exudyn also calls it for the initial state
            return True
        u = sd.GetODE2Coordinates()
        ts.append(t)
        Us.append(u)
        Uts.append(sd.GetODE2Coordinates_t())
        Vs.append(loop.value.copy() if loop is not None else np.zeros(n_act))
        if progress and len(ts) % report == 0:
            print(f"exudyn: t = {t:.4f} / {t_end:.4f} s", file=sys.stderr, flush=True)
        if not np.all(np.isfinite(u)) or (loop is not None and loop.error is not None):
            return False
        return True

    mbs.SetPostStepUserFunction(post)
    ss = solver_settings(step, t_end, spectral_radius=SPECTRAL_RADIUS,
                         tolerance=NEWTON_TOLERANCE, load_jacobian=load_jacobian)
    t0 = time.perf_counter()
    try:
        ok = mbs.SolveDynamic(ss)
    except Exception as exc:  # Exudyn raises RuntimeError on solver failure
        raise NumericalError(
            f"Exudyn time integration failed at t = {ts[-1]:.6g} s of {t_end:.6g} s: {exc}"
        ) from exc
    wall = time.perf_counter() - t0
    mbs.SetPostStepUserFunction(0)
    if loop is not None and loop.error is not None:
        raise loop.error
    U = np.array(Us)
    if ok is False or not np.all(np.isfinite(U)) or len(ts) < n_steps + 1:
        raise NumericalError(
            f"Exudyn time integration stopped at t = {ts[-1]:.6g} s of {t_end:.6g} s")
    return np.array(ts), U, np.array(Uts), np.array(Vs), wall


def simulate(cfg: Config, cycles: float = 3.0, steps_per_cycle: int = STEPS_PER_CYCLE,
             mesh="paper", controller=None, ramp: float | None = None,
             progress: bool = False, load_jacobian: int | None = None) -> ExudynResponse:
    """Transient of the linkage at constant crank speed from the rigid-body motion.

    The crank is driven at ``cfg.operation.crank_speed`` from crank angle 0; at t = 0 every
    node has the rigid configuration and the rigid-body velocity (or rest, with a `ramp`:
    smooth speed rise over `ramp` seconds). Damping: stiffness-proportional, ``beta = 2
    zeta / omega_1`` with the model's own first frozen frequency at crank angle 0.

    Parameters
    ----------
    cfg : Config
        The parameter set; ``cfg.model.damping`` must be ``"stiffness"`` (Exudyn's beams have
        no modal damping).
    cycles : float
        Crank revolutions to simulate.
    steps_per_cycle : int
        Time steps per revolution (T/2000 by default).
    mesh : "paper" or int
        Mesh.
    controller : callable, optional
        ``controller(t, crank_angle, q, qdot) -> (n_actuators,)`` voltages (``cfg.actuators``
        order) from the native-order elastic state; evaluated inside the loads at every Newton
        iteration (see :class:`FeedbackLoop`).
    ramp : float, optional
        Duration of a smooth start from rest, s.
    progress : bool
        Print progress lines.
    load_jacobian : int, optional
        Exudyn's ``computeLoadsJacobian``. Default: 2 with a controller (numerical load
        Jacobian w.r.t. coordinates and velocities of every coordinate the native DOF read;
        without it Newton does not converge for rate feedback of useful gain, see
        ``tests/exudyn_model``), 0 without one.

    Returns
    -------
    ExudynResponse
    """
    if cfg.model.damping != "stiffness":
        raise InputError(
            "model.damping: the Exudyn model supports only 'stiffness' damping "
            f"(got {cfg.model.damping!r}); use with_overrides(cfg, model={{'damping': 'stiffness'}})")
    if cycles <= 0 or steps_per_cycle < 1:
        raise InputError("simulate: need cycles > 0 and steps_per_cycle >= 1")
    if load_jacobian is None:
        load_jacobian = 2 if controller is not None else 0
    beta = stiffness_damping_beta(cfg, mesh)
    ref: list = []
    loop = None
    if controller is not None:
        loop = FeedbackLoop(ref, controller, len(cfg.actuators))
    model = build_linkage(cfg, mesh, 0.0, locked=False, beta=beta, ramp=ramp,
                          voltage_function=loop)
    ref.append(model)
    if loop is not None and load_jacobian:
        _add_load_dependencies(model)
    T = cfg.operation.period
    t, U, Ut, V, wall = integrate(model, cycles * T, T / steps_per_cycle, loop,
                                  load_jacobian, progress)
    drive = [model.drive(ti) for ti in t]
    th = np.array([d[0] for d in drive])
    om = np.array([d[1] for d in drive])
    q, qd = model.native_state(U, Ut, th, om)
    mid = model.coupler_midpoint(U, th)
    vs = model.sensor_voltages(U, th)
    return ExudynResponse(t, th, mid, q, qd, list(model.dof_names), vs, V, wall)


def _add_load_dependencies(model: ExudynModel) -> None:
    """Declare that the actuator loads depend on every coordinate the native DOF read."""
    cols = np.unique(np.nonzero(np.abs(model.dof_probes.P).sum(axis=(0, 1))
                                + np.abs(model.dof_probes.S).sum(axis=(0, 1)))[0])
    for pair in model.actuator_loads:
        for ld in pair:
            model.mbs.systemData.AddODE2LoadDependencies(ld, [int(c) for c in cols])
