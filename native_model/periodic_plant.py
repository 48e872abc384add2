"""The linear periodic plant seen by a sampled-data controller: held-input maps and outputs.

One crank cycle is cut into ``S`` subintervals. A controller samples the physical state
``y = {q', q}`` at boundary ``k`` (crank angle ``2 pi k / S``) and holds its voltages ``v_k``
over subinterval ``k``; the plant then steps exactly as

``y_{k+1} = Phi_k y_k + gQ_k + GD_k v_k``

(:class:`HeldInputMaps`). Everything in the control study (the optimal periodic input, the
periodic LQR, MPC, the Kalman filter and the closed-loop marches) works on these maps, which
:func:`held_input_maps` obtains from the propagation in one place.

Outputs are linear in ``y`` at each boundary: the coupler midpoint's elastic (X, Y), the
elastic translations of every node, the three PVDF sensor voltages ``D_s q``, and a factor
``R_k`` of the elastic stiffness with ``q^T K_k q = |R_k q|^2`` (strain energy ``|R q|^2 / 2``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from native_model.assembly import LinkageModel, assemble
from native_model.errors import InputError, NumericalError
from native_model.simulation import Propagation, precompute


@dataclass(frozen=True)
class HeldInputMaps:
    """The held-input step of every subinterval of one cycle (leading axis S).

    Attributes
    ----------
    Phi : numpy.ndarray
        ``(S, n, n)`` state transition over subinterval k.
    gQ : numpy.ndarray
        ``(S, n)`` response to the inertial (rigid-motion) load from a zero state.
    GD : numpy.ndarray
        ``(S, n, n_a)`` response to unit voltages held over the subinterval.
    dt : float
        Subinterval length, s (the sampling period of a controller).
    """

    Phi: np.ndarray
    gQ: np.ndarray
    GD: np.ndarray
    dt: float

    @property
    def subintervals(self) -> int:
        """Number of subintervals S per cycle."""
        return self.Phi.shape[0]

    @property
    def n_states(self) -> int:
        """State dimension n = 2N."""
        return self.Phi.shape[1]

    @property
    def n_inputs(self) -> int:
        """Number of actuators."""
        return self.GD.shape[2]


def held_input_maps(model: LinkageModel, settings: Propagation) -> HeldInputMaps:
    """The held-input maps of one cycle of the full physical state (no truncation) with
    `settings` (its ``subintervals``, speed and damping; always explicit maps)."""
    p = precompute(model, replace(settings, explicit_maps=True))
    return HeldInputMaps(np.asarray(p.Phi), np.asarray(p.gQ), np.asarray(p.GD), float(p.dt))


def boundary_angles(S: int) -> np.ndarray:
    """Crank angles of the S boundaries that start the subintervals, rad."""
    return np.arange(S) * 2 * np.pi / S


def _on_state(Cq: np.ndarray) -> np.ndarray:
    """Operators on q (S, p, N) extended to the state {q', q} (S, p, 2N)."""
    return np.concatenate([np.zeros_like(Cq), Cq], axis=2)


def midpoint_output(model: LinkageModel, S: int) -> np.ndarray:
    """``(S, 2, 2N)``: coupler midpoint elastic (X, Y) from the state at each boundary, m."""
    return _on_state(model.outputs.coupler_midpoint.at(boundary_angles(S)))


def nodal_translation_output(model: LinkageModel, S: int) -> np.ndarray:
    """``(S, p, 2N)``: every elastic nodal translation (the X and Y DOF of all nodes), m."""
    names = model.dof_names
    rows = [i for i, nm in enumerate(names) if nm.endswith(".X") or nm.endswith(".Y")]
    Cq = np.zeros((len(rows), model.n_dof))
    Cq[np.arange(len(rows)), rows] = 1.0
    return _on_state(np.broadcast_to(Cq, (S, *Cq.shape)).copy())


def sensor_output(model: LinkageModel, S: int) -> np.ndarray:
    """``(S, n_s, 2N)``: PVDF sensor voltages ``D_s q`` at each boundary, V."""
    return _on_state(model.outputs.sensor_voltages.at(boundary_angles(S)))


def strain_energy_factor(model: LinkageModel, S: int) -> np.ndarray:
    """``(S, N, 2N)``: ``R_k`` on the state with ``q^T K_k q = |R_k q|^2`` (K the frozen
    elastic stiffness at boundary k); the strain energy is ``|R_k q|^2 / 2``, J."""
    K = assemble(model, boundary_angles(S), 0.0, damping="none").K_structural    # the link angles only
    try:
        L = np.linalg.cholesky(K)
    except np.linalg.LinAlgError as exc:
        raise NumericalError("the elastic stiffness is not positive definite") from exc
    return _on_state(np.swapaxes(L, 1, 2))


def coarsen(maps: HeldInputMaps, hold: int) -> HeldInputMaps:
    """The maps of a controller that holds its voltages over `hold` consecutive subintervals
    of `maps`: ``S / hold`` steps per cycle, each the product of `hold` fine steps."""
    S = maps.subintervals
    if hold < 1 or S % hold:
        raise InputError(f"hold: {hold} must divide the {S} plant subintervals per cycle")
    n, na = maps.n_states, maps.n_inputs
    Sc = S // hold
    Phi = np.empty((Sc, n, n))
    gQ = np.empty((Sc, n))
    GD = np.empty((Sc, n, na))
    for c in range(Sc):
        P, g, D = np.eye(n), np.zeros(n), np.zeros((n, na))
        for k in range(c * hold, (c + 1) * hold):
            P, g, D = maps.Phi[k] @ P, maps.Phi[k] @ g + maps.gQ[k], maps.Phi[k] @ D + maps.GD[k]
        Phi[c], gQ[c], GD[c] = P, g, D
    return HeldInputMaps(Phi, gQ, GD, maps.dt * hold)


def periodic_state(maps: HeldInputMaps, v: np.ndarray) -> np.ndarray:
    """Steady periodic boundary states ``(S + 1, n)`` (last = first) under the input `v`
    (S, n_a), held one subinterval of `maps` each."""
    v = np.asarray(v, float)
    S, n = maps.subintervals, maps.n_states
    if v.shape != (S, maps.n_inputs):
        raise InputError(f"periodic input: expected shape ({S}, {maps.n_inputs}), got {v.shape}")
    M, y = np.eye(n), np.zeros(n)
    for k in range(S):
        M = maps.Phi[k] @ M
        y = maps.Phi[k] @ y + maps.gQ[k] + maps.GD[k] @ v[k]
    if np.max(np.abs(np.linalg.eigvals(M))) >= 1.0:
        raise NumericalError("the open loop is unstable: no steady cycle for a periodic input")
    ys = np.empty((S + 1, n))
    ys[0] = np.linalg.solve(np.eye(n) - M, y)
    for k in range(S):
        ys[k + 1] = maps.Phi[k] @ ys[k] + maps.gQ[k] + maps.GD[k] @ v[k]
    return ys


@dataclass(frozen=True)
class AffineCycle:
    """The steady output cycle as an affine function of the periodic input.

    ``outputs(v) = free + G @ v.ravel()`` with ``free`` (S, p) and ``G`` (S, p, S_c n_a);
    row k is the output at plant boundary k; ``v`` (S_c, n_a) holds one voltage vector per
    controller step (``hold`` plant subintervals), ``v.ravel()`` ordered step by step.
    """

    free: np.ndarray
    G: np.ndarray
    hold: int

    def outputs(self, v: np.ndarray) -> np.ndarray:
        """Steady outputs (S, p) under the periodic input `v` (S_c, n_a)."""
        return self.free + self.G @ np.asarray(v, float).ravel()


def affine_cycle(maps: HeldInputMaps, C: np.ndarray, hold: int = 1) -> AffineCycle:
    """The steady cycle of the outputs ``C_k y_k`` as an affine function of the periodic input.

    The input is held over `hold` consecutive subintervals of `maps`. One pass over the
    cycle: ``y_k = Psi_k y_0 + X_k v + x_k`` from a zero start (``Psi_k`` the transition
    from boundary 0), then the periodicity ``y_0 = y_S`` gives ``y_0 = (I - Psi_S)^-1
    (X_S v + x_S)``.
    """
    S, n, na = maps.subintervals, maps.n_states, maps.n_inputs
    if C.shape[0] != S or C.shape[2] != n:
        raise InputError(f"output operator: expected shape ({S}, p, {n}), got {C.shape}")
    if hold < 1 or S % hold:
        raise InputError(f"hold: {hold} must divide the {S} plant subintervals per cycle")
    p = C.shape[1]
    Psi = np.eye(n)
    X = np.zeros((n, S // hold * na))
    x = np.zeros(n)
    CPsi = np.empty((S, p, n))
    G = np.empty((S, p, X.shape[1]))
    free = np.empty((S, p))
    for k in range(S):
        CPsi[k] = C[k] @ Psi
        G[k] = C[k] @ X
        free[k] = C[k] @ x
        Psi = maps.Phi[k] @ Psi
        X = maps.Phi[k] @ X
        c = k // hold
        X[:, c * na:(c + 1) * na] += maps.GD[k]
        x = maps.Phi[k] @ x + maps.gQ[k]
    if np.max(np.abs(np.linalg.eigvals(Psi))) >= 1.0:
        raise NumericalError("the open loop is unstable: no steady cycle for a periodic input")
    sol = np.linalg.solve(np.eye(n) - Psi, np.concatenate([X, x[:, None]], axis=1))
    G += CPsi @ sol[:, :-1]
    free += CPsi @ sol[:, -1]
    return AffineCycle(free, G, hold)


@dataclass(frozen=True)
class Measurement:
    """What a controller sees at a sample: ``state`` the design model's state (full-state
    controllers; None when not measured) and ``sensors`` the sensor voltages (V; None when
    not measured)."""

    state: np.ndarray | None
    sensors: np.ndarray | None


def full_state(k: int, y: np.ndarray) -> Measurement:
    """The measurement of a full-state controller on its own design model: the state."""
    return Measurement(y, None)


@dataclass(frozen=True)
class Run:
    """A closed-loop march on the plant, at plant boundaries (``cycles * S + 1`` samples).

    ``y`` (n, n_plant) plant states, ``v`` (n, n_a) voltages applied from each boundary
    (the last repeats the one before), ``saturated`` (n,) whether the commanded voltage was
    clipped at the step that starts there.
    """

    y: np.ndarray
    v: np.ndarray
    saturated: np.ndarray


#: A commanded voltage counts as clipped when it exceeds the limit by more than this
#: fraction (a constrained controller returns voltages *at* the limit to solver round-off).
CLIP_TOL = 1e-6


def march_held(maps: HeldInputMaps, hold: int, policy, cycles: int, y0: np.ndarray | None = None,
               limit: float | None = None, measure=full_state) -> Run:
    """March the plant `cycles` cycles under a sampled-data controller.

    Every `hold` plant subintervals (controller step ``c``) the controller is called as
    ``policy(c, measure(k, y))`` (``k`` the plant boundary, ``y`` the plant state) and
    returns the voltages to hold until its next call; a voltage beyond `limit` is clipped
    (flagged when beyond it by more than :data:`CLIP_TOL`).
    """
    S, n = maps.subintervals, maps.n_states
    if cycles < 1:
        raise InputError(f"cycles: expected a positive integer, got {cycles}")
    if hold < 1 or S % hold:
        raise InputError(f"hold: {hold} must divide the {S} plant subintervals per cycle")
    total = cycles * S
    ys = np.empty((total + 1, n))
    vs = np.zeros((total + 1, maps.n_inputs))
    sat = np.zeros(total + 1, bool)
    y = np.zeros(n) if y0 is None else np.asarray(y0, float).copy()
    v = np.zeros(maps.n_inputs)
    clipped = False
    for i in range(total):
        k = i % S
        ys[i] = y
        if k % hold == 0:
            v = np.asarray(policy(k // hold, measure(k, y)), float)
            if limit is not None:
                clipped = bool(np.max(np.abs(v)) > limit * (1 + CLIP_TOL))
                v = np.clip(v, -limit, limit)
        vs[i], sat[i] = v, clipped
        y = maps.Phi[k] @ y + maps.gQ[k] + maps.GD[k] @ v
        if not np.all(np.isfinite(y)):
            raise NumericalError(f"the closed loop's state became non-finite at step {i}")
    ys[total], vs[total] = y, v
    return Run(ys, vs, sat)


def periodic_policy(v: np.ndarray):
    """The open-loop controller that applies the periodic input `v` (S_c, n_a)."""
    v = np.asarray(v, float)
    return lambda c, meas: v[c]


@dataclass(frozen=True)
class LinearLaw:
    """``v_k = v_ref_k - K_k (y - y_ref_k)``: periodic state feedback about a reference cycle.

    ``K`` (S_c, n_a, n), ``y_ref`` (S_c, n), ``v_ref`` (S_c, n_a) at the controller boundaries.
    """

    K: np.ndarray
    y_ref: np.ndarray
    v_ref: np.ndarray

    def __call__(self, c: int, meas: Measurement) -> np.ndarray:
        """The voltages of step `c` for the measurement `meas`."""
        return self.v_ref[c] - self.K[c] @ (meas.state - self.y_ref[c])
