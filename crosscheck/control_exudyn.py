"""The Exudyn linkage as the plant of a sampled-data controller (zero-order hold).

The controllers of the control study sample the state (or the sensors) at every controller
boundary ``t_c = c T / S_c`` and hold their voltages until the next one, exactly as in their
design model (:mod:`native_model.periodic_plant`). On the Exudyn plant the same hold is a
feedback law (:class:`exudyn_model.FeedbackLaw`) whose voltages do not depend on the Newton
iterate: the time steps are aligned with the boundaries (steps per cycle a multiple of
``S_c``), and at the first evaluation inside the step that starts at ``t_c`` the controller
is called once with the converged state at ``t_c`` (Exudyn's start-of-step configuration).
The law's Jacobian is zero, so a cycle costs about as much as an open-loop cycle.

The controller sees the elastic state in the native paper-mesh DOF
(:func:`exudyn_model.native_state`) and the PVDF sensor voltages
(:func:`exudyn_model.sensor_voltages`), as a :class:`native_model.periodic_plant.Measurement`.
"""

from __future__ import annotations

from dataclasses import dataclass

import exudyn as exu
import numpy as np

from exudyn_model import (
    build_linkage,
    coupler_midpoint,
    integrate,
    native_state,
    sensor_voltages,
    stiffness_damping_beta,
)
from native_model.errors import InputError, NumericalError
from native_model.parameters import Config
from native_model.periodic_plant import CLIP_TOL, Measurement

#: Tolerance (in controller steps) when locating the hold interval of a load evaluation time.
_T_EPS = 1e-6


class HeldVoltages:
    """A policy sampled at the controller boundaries and held: an Exudyn feedback law.

    Parameters
    ----------
    policy : callable
        ``policy(c, Measurement) -> (n_a,)`` volts, ``c`` the controller step in the cycle.
    period : float
        Crank period T, s.
    steps_per_cycle : int
        Controller steps S_c per cycle.
    limit : float or None
        Actuator limit (clipped, and flagged when exceeded by more than ``CLIP_TOL``).
    n_actuators : int
    """

    def __init__(self, policy, period: float, steps_per_cycle: int, limit, n_actuators: int):
        self.policy, self.T, self.Sc, self.limit = policy, period, steps_per_cycle, limit
        self.n_actuators = n_actuators
        self.dt = period / steps_per_cycle
        self.model = None
        self.index = -1
        self.value = np.zeros(n_actuators)
        self.samples: list[tuple[int, np.ndarray, bool, np.ndarray]] = []

    def _sample(self, c: int) -> None:
        sd = self.model.mbs.systemData
        which = exu.ConfigurationType.Initial if c == 0 else exu.ConfigurationType.StartOfStep
        u = np.asarray(sd.GetODE2Coordinates(which), float)
        ut = np.asarray(sd.GetODE2Coordinates_t(which), float)
        th, om = self.model.drive(c * self.dt)
        q, qd = native_state(self.model, u, ut, th, om)
        z = sensor_voltages(self.model, u, th)[0]
        y = np.concatenate([qd[0], q[0]])
        v = np.asarray(self.policy(c % self.Sc, Measurement(y, z)), float)
        clipped = False
        if self.limit is not None:
            clipped = bool(np.max(np.abs(v)) > self.limit * (1 + CLIP_TOL))
            v = np.clip(v, -self.limit, self.limit)
        if not np.all(np.isfinite(v)):
            raise NumericalError(f"controller returned non-finite voltages at step {c}")
        self.index, self.value = c, v
        self.samples.append((c, v.copy(), clipped, y))

    def voltages(self, t, crank_angle, x):
        """The held voltages of the hold interval that contains `t` (V)."""
        c = max(0, int(np.ceil(t / self.dt - _T_EPS)) - 1)
        if c != self.index:
            self._sample(c)
        return self.value

    def jacobian(self, t, crank_angle, x):
        """Zero: held voltages do not depend on the Newton iterate."""
        return np.zeros((self.n_actuators, np.size(x)))


@dataclass(frozen=True)
class ExudynRun:
    """A sampled-data closed loop on the Exudyn plant.

    ``time`` (n,), ``coupler_mid`` (n, 2) elastic midpoint, m; ``voltages`` (n, n_a) at
    each Exudyn step; per controller sample: ``sample_voltages`` (n_c, n_a), ``saturated``
    (n_c,) clipped, ``sample_states`` (n_c, 2N) the native-DOF state the controller saw and
    ``recorded_states`` (n_c, 2N) the converged state recorded at that time (equal when the
    hold is aligned); ``wall_time_s`` the integration's wall time.
    """

    time: np.ndarray
    coupler_mid: np.ndarray
    voltages: np.ndarray
    sample_voltages: np.ndarray
    saturated: np.ndarray
    sample_states: np.ndarray
    recorded_states: np.ndarray
    wall_time_s: float


def run_held(cfg: Config, policy, cycles: int, controller_steps: int, substeps: int,
             limit: float | None, mesh="paper") -> ExudynRun:
    """March the Exudyn linkage from the paper's start under a held-voltage controller.

    ``controller_steps`` per cycle, each ``substeps`` Exudyn time steps long.
    """
    if cfg.model.damping != "stiffness":
        raise InputError("the Exudyn plant needs model.damping = 'stiffness'")
    if cycles < 1 or controller_steps < 1 or substeps < 1:
        raise InputError("run_held: cycles, controller_steps and substeps must be positive")
    T = cfg.operation.period
    law = HeldVoltages(policy, T, controller_steps, limit, len(cfg.actuators))
    # the held voltages do not depend on the iterate, and the couples only weakly on the
    # slopes: Newton needs no Jacobian of the object (measured: same response to 1e-9 m)
    model = build_linkage(cfg, mesh, 0.0, locked=False, beta=stiffness_damping_beta(cfg, mesh), feedback=law,
                          feedback_jacobian=False)
    law.model = model
    t, U, Ut, V, wall = integrate(model, cycles * T, T / (controller_steps * substeps))
    drive = [model.drive(ti) for ti in t]
    th = np.array([dr[0] for dr in drive])
    om = np.array([dr[1] for dr in drive])
    mid = coupler_midpoint(model, U, th)
    if not np.all(np.isfinite(mid)):
        raise NumericalError("the Exudyn closed loop became non-finite")
    sv = np.array([s[1] for s in law.samples])
    sat = np.array([s[2] for s in law.samples])
    seen = np.array([s[3] for s in law.samples])
    at = np.array([s[0] for s in law.samples]) * substeps
    q, qd = native_state(model, U[at], Ut[at], th[at], om[at])
    return ExudynRun(t, mid, V, sv, sat, seen, np.concatenate([qd, q], axis=1), wall)
