"""Frozen modes, static piezo response and transient runs (open and closed loop) of the Exudyn linkage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exudyn_model.build import build_linkage
from exudyn_model.feedback import CallableFeedback, PeriodicStateFeedback
from exudyn_model.measure import coupler_midpoint, native_mode_shape, native_state, sensor_voltages
from exudyn_model.solve import eigen, integrate, solve_static
from native_model.errors import InputError
from native_model.parameters import Config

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
        shapes = np.array([_normalise(native_mode_shape(m, v[:, i])) for i in range(count)])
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
    d = coupler_midpoint(m, u, crank_angle)[0]
    th2 = float(m.fourbar.links(crank_angle, 1.0)["coupler"].angle[0])
    q, _ = native_state(m, u, np.zeros_like(u), crank_angle, 0.0)
    return {
        "coupler_midpoint_displacement_m": [float(d[0]), float(d[1])],
        "coupler_midpoint_transverse_m": float(-np.sin(th2) * d[0] + np.cos(th2) * d[1]),
        "native_q": q[0],
        "dof_names": list(m.dof_names),
    }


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
    cycle_changes : tuple
        With a steady criterion (``simulate(steady_tolerance=...)``): the NRMSE change of
        every cycle from the previous one, from the second cycle on.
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
    cycle_changes: tuple = ()

    @property
    def cycles(self) -> float:
        """Crank cycles run (from :attr:`crank_angle`; fewer than asked when a steady
        criterion ended the run)."""
        return float((self.crank_angle[-1] - self.crank_angle[0]) / (2.0 * np.pi))


class SteadyStop:
    """Ends a run at the first cycle end where the cycle has become periodic.

    After every whole cycle (from the second on) the coupler midpoint's elastic X and Y
    over that cycle are compared with the previous cycle's: the change is the RMS of the
    difference over the RMS of the cycle (max of X, Y; the NRMSE of the cross-check). The
    run stops when the change is at most `tolerance`. The changes are kept in
    :attr:`changes`. With the transient decaying geometrically by a factor ``rho < 1`` per
    cycle the distance to the periodic cycle is ``change * rho / (1 - rho)``, i.e. at most
    the change for ``rho <= 1/2`` (the linkage's runs: rho 0.03-0.5 per cycle).
    """

    def __init__(self, model, steps_per_cycle: int, step: float, tolerance: float):
        self.model = model
        self.n = int(steps_per_cycle)
        self.step = float(step)
        self.tolerance = float(tolerance)
        self.changes: list = []
        self._previous = None

    def __call__(self, Us) -> bool:
        """True at a cycle end where the change is within the tolerance."""
        k = len(Us) - 1
        if k % self.n or k == 0:
            return False
        th = np.array([self.model.drive(self.step * i)[0] for i in range(k - self.n + 1, k + 1)])
        cycle = coupler_midpoint(self.model, np.asarray(Us[k - self.n + 1:]), th)
        previous, self._previous = self._previous, cycle
        if previous is None:
            return False
        change = float(np.max(np.sqrt(np.mean((cycle - previous) ** 2, axis=0) / np.mean(cycle ** 2, axis=0))))
        self.changes.append(change)
        return change <= self.tolerance


def simulate(cfg: Config, cycles: float = 3.0, steps_per_cycle: int = STEPS_PER_CYCLE,
             mesh="paper", feedback=None, controller=None, ramp: float | None = None,
             progress: bool = False, feedback_jacobian: bool = True,
             steady_tolerance: float | None = None) -> ExudynResponse:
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
    feedback : FeedbackLaw, optional
        Actuator voltages from the native physical state, evaluated inside every Newton
        iteration with their exact Jacobian (:mod:`exudyn_model.feedback`), e.g. a
        :class:`~exudyn_model.feedback.PeriodicStateFeedback`; see :func:`simulate_closed_loop`.
    controller : callable, optional
        ``controller(t, crank_angle, q, qdot) -> (n_actuators,)`` voltages (``cfg.actuators``
        order) from the native-order elastic state (a :class:`~exudyn_model.feedback.CallableFeedback`,
        Jacobian by forward differences). Excludes `feedback`.
    ramp : float, optional
        Duration of a smooth start from rest, s.
    progress : bool
        Print progress lines.
    feedback_jacobian : bool
        False: leave the feedback's Jacobian out of Newton (it then fails at useful gains;
        see ``tests/exudyn_model``).
    steady_tolerance : float, optional
        Stop at the first cycle end where the cycle changed from the previous one by at most
        this NRMSE (:class:`SteadyStop`); `cycles` is then the most cycles run. The changes
        are in ``cycle_changes`` of the result.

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
    if controller is not None:
        if feedback is not None:
            raise InputError("give either feedback or controller, not both")
        feedback = CallableFeedback(controller, len(cfg.actuators))
    beta = stiffness_damping_beta(cfg, mesh)
    model = build_linkage(cfg, mesh, 0.0, locked=False, beta=beta, ramp=ramp, feedback=feedback,
                          feedback_jacobian=feedback_jacobian)
    T = cfg.operation.period
    stop = None
    if steady_tolerance is not None:
        if ramp is not None or not steady_tolerance > 0:
            raise InputError("steady_tolerance: needs a positive tolerance and no ramp")
        stop = SteadyStop(model, steps_per_cycle, T / steps_per_cycle, steady_tolerance)
    t, U, Ut, V, wall = integrate(model, cycles * T, T / steps_per_cycle, progress, stop)
    drive = [model.drive(ti) for ti in t]
    th = np.array([d[0] for d in drive])
    om = np.array([d[1] for d in drive])
    q, qd = native_state(model, U, Ut, th, om)
    mid = coupler_midpoint(model, U, th)
    vs = sensor_voltages(model, U, th)
    return ExudynResponse(t, th, mid, q, qd, list(model.dof_names), vs, V, wall,
                          () if stop is None else tuple(stop.changes))


def simulate_closed_loop(cfg: Config, gains, offsets, *, limit: float | None = None,
                         cycles: float = 3.0, steps_per_cycle: int = STEPS_PER_CYCLE,
                         mesh="paper", progress: bool = False) -> ExudynResponse:
    """The Exudyn linkage under a periodic feedback law on the native physical state.

    ``v(t) = clip(Fx_k [qdot; q] + v2_k, -limit, limit)`` with ``k`` the subinterval of the
    crank angle among ``S`` equal ones, ``q, qdot`` the elastic state at the native paper-mesh
    DOF (names and order of :func:`exudyn_model.native_dof_names`, i.e. the native KED model's)
    measured on the Exudyn mesh. These are the gains the native propagation takes
    (``Propagation.of(cfg, control=True, gains=(Fx, v2))``), so any periodic controller designed on the native model (pole placement, LQR,
    feedforward as ``Fx = 0``) runs on the Exudyn plant unchanged. The law is evaluated inside
    every Newton iteration with its exact Jacobian (:mod:`exudyn_model.feedback`); the start
    and damping are those of :func:`simulate`.

    Parameters
    ----------
    cfg : Config
        The parameter set (``cfg.model.damping`` must be ``"stiffness"``).
    gains : array_like
        ``(S, n_actuators, 2 n_dof)`` gains ``Fx_k`` on ``[qdot, q]``.
    offsets : array_like
        ``(S, n_actuators)`` offsets ``v2_k``, V.
    limit : float, optional
        Actuator voltage limit, V (None: no clipping).
    cycles, steps_per_cycle, mesh, progress
        As for :func:`simulate`.

    Returns
    -------
    ExudynResponse
        ``actuator_voltages`` are the (clipped) voltages of the converged state of every step.
    """
    law = PeriodicStateFeedback(gains, offsets, limit)
    return simulate(cfg, cycles, steps_per_cycle, mesh, feedback=law, progress=progress)
