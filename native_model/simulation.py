"""Time response over crank cycles: exact propagation of the piecewise-constant system.

The cycle is cut into ``S`` subintervals with constant matrices (evaluated at each
subinterval's mid-angle, sec. 2.2). Inside a subinterval the affine system
``x' = Ssys x + A^-1 (Q + D v)`` is propagated exactly by the matrix exponential of the
augmented matrix (no small-step integrator). The system is periodic: the per-subinterval
propagators of one cycle are built once (:func:`precompute`) and reused for every cycle.

Two paths:

* ``full`` — the physical state ``x = {q', q}`` without truncation (the reference);
* ``modal`` — the paper's truncated path: the retained complex modes only (5 modes = 10
  complex states in the example), diagonal modal equations (24), projected with the left
  eigenvectors at each subinterval boundary ``z_{k+1} = W_{k+1} A_{k+1} X_k z_k``.

Control ``v_a = F z_c + v_2`` (sec. 3.2) enters continuously (the closed loop is propagated
exactly). When the unsaturated voltage at a subinterval's start exceeds the actuator limit,
that subinterval is propagated open-loop with the saturated voltage held constant over it
(reported as ``saturated_fraction``).

Periodic steady state from the one-cycle transition (monodromy) matrix ``Phi`` and the
particular response ``x_p`` from a zero start: ``x0 = (I - Phi)^-1 x_p``; the Floquet
multipliers are the eigenvalues of ``Phi`` (stable iff all ``|mu| < 1``).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from native_model.assembly import LinkageModel, assemble, point_displacement
from native_model.control import ModalController, design
from native_model.errors import InputError, NumericalError
from native_model.modes import ComplexModes, complex_modes, state_space


@dataclass(frozen=True)
class CyclePropagators:
    """Everything one cycle needs, per subinterval k (leading axis S).

    ``Phi`` (S, n, n), ``gQ`` (S, n) and ``GD`` (S, n, n_a): the open-loop step
    ``y_{k+1} = Phi_k y_k + gQ_k + GD_k v`` (v held); ``Phi_cl``, ``g_cl``: the closed
    loop (None without control). ``Fy`` (S, n_a, n), ``v2`` (S, n_a): the control law on
    the propagated state y (physical x or modal z). ``out_q`` (S+1, N, n) maps y at each
    subinterval *boundary* to q; ``out_dq`` likewise to q'. Boundary k sits at angle
    ``k * 2 pi / S``; subinterval k spans boundaries k..k+1.
    """

    path: str
    subintervals: int
    dt: float
    Phi: np.ndarray
    gQ: np.ndarray
    GD: np.ndarray
    Phi_cl: np.ndarray | None
    g_cl: np.ndarray | None
    Fy: np.ndarray | None
    v2: np.ndarray | None
    project: np.ndarray | None
    out_q: np.ndarray
    out_dq: np.ndarray
    modes: ComplexModes | None
    controller: ModalController | None
    Ssys: np.ndarray
    Ainv_D: np.ndarray


def _augmented_expm(Amat: np.ndarray, inputs: np.ndarray, dt: float):
    """exp([[A, U], [0, 0]] dt) -> (Phi, Gamma) with Gamma = int_0^dt e^{A s} ds U (batched)."""
    n, m = Amat.shape[-1], inputs.shape[-1]
    S = Amat.shape[0]
    Z = np.zeros((S, n + m, n + m), dtype=np.result_type(Amat, inputs))
    Z[:, :n, :n] = Amat * dt
    Z[:, :n, n:] = inputs * dt
    E = scipy.linalg.expm(Z)
    return E[:, :n, :n], E[:, :n, n:]


def precompute(model: LinkageModel, subintervals: int | None = None, control: bool = False,
               path: str = "full", retained: int | None = None,
               gains: tuple | None = None) -> CyclePropagators:
    """Build the propagators of one crank cycle (see :class:`CyclePropagators`).

    ``gains = (Fx, v2)`` closes the loop with a given physical-state control law
    ``v = Fx[k] x + v2[k]`` (arrays (S, n_a, 2N) and (S, n_a)) instead of designing one on
    this model: e.g. a controller designed on a coarser mesh, mapped onto this one
    (full path only).
    """
    cfg = model.cfg
    S = cfg.simulation.subintervals if subintervals is None else int(subintervals)
    if S < 4:
        raise InputError(f"expected at least 4, got {S}", "subintervals")
    if path not in ("full", "modal"):
        raise InputError(f"expected modal or full, got {path!r}", "path")
    nr = cfg.control.retained_modes if retained is None else int(retained)
    if not 1 <= nr <= model.n_dof:
        raise InputError(f"retained modes must be within 1..{model.n_dof}, got {nr}")
    nc = cfg.control.controlled_modes
    if control and nc > nr:
        raise InputError(f"controlled_modes ({nc}) exceeds the retained modes ({nr})")
    w = cfg.operation.crank_speed
    dt = cfg.operation.period / S
    mid = (np.arange(S) + 0.5) * 2 * np.pi / S
    sys_mid = assemble(model, mid, w)
    # complex modes only where they are used (modal path, controller): the uncontrolled full
    # path needs no eigen-decomposition
    cm = complex_modes(sys_mid) if ((control and gains is None) or path == "modal") else None
    Ssys, f, Ainv_D = state_space(sys_mid)
    Ainv_Q = f[..., None]
    if gains is not None and (path != "full" or not control):
        raise InputError("gains need control=True and the full path")
    ctrl = None
    if control and gains is None:
        ctrl = design(cm, nc, cfg.control.target_damping_ratio, cfg.control.reference_fraction)
    N = model.n_dof
    if path == "full":
        Phi_cl = g_cl = Fy = v2 = None
        with ThreadPoolExecutor(max_workers=2) as pool:  # open and closed loop in parallel
            open_loop = pool.submit(_augmented_expm, Ssys, np.concatenate([Ainv_Q, Ainv_D], axis=2), dt)
            if control:
                Fy, v2 = (ctrl.Fx, ctrl.v2) if gains is None else (np.asarray(gains[0]), np.asarray(gains[1]))
                closed = pool.submit(_augmented_expm, Ssys + Ainv_D @ Fy, Ainv_Q + Ainv_D @ v2[..., None], dt)
                Phi_cl, g = closed.result()
                g_cl = g[:, :, 0]
            Phi, G = open_loop.result()
        gQ, GD = G[:, :, 0], G[:, :, 1:]
        eye = np.eye(2 * N)
        out_q = np.broadcast_to(eye[N:], (S + 1, N, 2 * N))
        out_dq = np.broadcast_to(eye[:N], (S + 1, N, 2 * N))
        project = None
    else:
        if np.any(cm.n_pairs < nr):
            raise NumericalError(f"fewer than {nr} underdamped modes at some crank angle: "
                                 "the modal path retains pairs only")
        r = slice(0, 2 * nr)
        lam = cm.lam[:, r]
        Pi, wv = cm.Pi[:, r, :], cm.w[:, r]
        L = lam[:, :, None] * np.eye(2 * nr)
        Phi, G = _augmented_expm(L, np.concatenate([wv[..., None], Pi], axis=2), dt)
        gQ, GD = G[:, :, 0], G[:, :, 1:]
        Phi_cl = g_cl = Fy = v2 = None
        if control:
            Fy = np.zeros((S, Pi.shape[2], 2 * nr), complex)
            Fy[:, :, : 2 * nc] = ctrl.F
            v2 = ctrl.v2
            Phi_cl, g = _augmented_expm(L + Pi @ Fy, (wv + np.einsum("sra,sa->sr", Pi, v2))[..., None], dt)
            g_cl = g[:, :, 0]
        # boundary k is the end of subinterval k-1 and the start of subinterval k:
        # re-project the state of subinterval k-1's modes onto subinterval k's modes.
        Xr = cm.X[:, :, r]
        Wr = np.swapaxes(cm.Xl[:, :, r] / cm.a[:, None, r], 1, 2) @ cm.A
        project = Wr @ np.roll(Xr, 1, axis=0)     # project[k] = W_k A_k X_{k-1}
        # outputs at boundaries use the modes of the subinterval that starts there
        Xb = np.concatenate([Xr, Xr[:1]], axis=0)
        out_q, out_dq = Xb[:, N:, :], Xb[:, :N, :]
    return CyclePropagators(path, S, dt, Phi, gQ, GD, Phi_cl, g_cl, Fy, v2, project,
                            out_q, out_dq, cm, ctrl, Ssys, Ainv_D)


@dataclass(frozen=True)
class Response:
    """Time series at subinterval boundaries: ``time`` (n,), ``crank_angle`` (n,), ``q``
    (n, N), ``dq`` (n, N), ``voltages`` (n, n_a) applied at each boundary (held or
    feedback value at that instant), ``saturated`` (n,) bool per subinterval start."""

    time: np.ndarray
    crank_angle: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    voltages: np.ndarray
    saturated: np.ndarray


def march(prop: CyclePropagators, cycles: int, limit: float | None = None,
          y0: np.ndarray | None = None, progress=None) -> Response:
    """March `cycles` crank cycles from state `y0` (default zero elastic state at angle 0).

    `y0` is the physical state ``{q', q}`` (both paths); the modal path projects it onto
    the retained modes of subinterval 0.
    """
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    S = prop.subintervals
    n = prop.Phi.shape[-1]
    na = prop.GD.shape[-1]
    modal = prop.path == "modal"
    dtype = complex if modal else float
    N = prop.out_q.shape[1]
    if y0 is None:
        y = np.zeros(n, dtype)
    elif modal:
        cm = prop.modes
        r = n
        W0 = (np.swapaxes(cm.Xl[0, :, :r] / cm.a[0, None, :r], 0, 1) @ cm.A[0])
        y = W0 @ y0
    else:
        y = np.asarray(y0, float).copy()
    total = cycles * S
    qs = np.empty((total + 1, N))
    dqs = np.empty((total + 1, N))
    vs = np.zeros((total + 1, na))
    sat = np.zeros(total + 1, bool)
    controlled = prop.Phi_cl is not None
    for c in range(cycles):
        for k in range(S):
            i = c * S + k
            if modal and i > 0:
                y = prop.project[k] @ y
            qs[i] = (prop.out_q[k] @ y).real
            dqs[i] = (prop.out_dq[k] @ y).real
            if controlled:
                v = (prop.Fy[k] @ y).real + prop.v2[k]
                if limit is not None and np.max(np.abs(v)) > limit:
                    v = np.clip(v, -limit, limit)
                    sat[i] = True
                    y = prop.Phi[k] @ y + prop.gQ[k] + prop.GD[k] @ v
                else:
                    y = prop.Phi_cl[k] @ y + prop.g_cl[k]
                vs[i] = v
            else:
                y = prop.Phi[k] @ y + prop.gQ[k]
            if not np.all(np.isfinite(y)):
                raise NumericalError(f"state became non-finite at step {i}")
        if progress is not None:
            progress.update(1)
    if modal:
        y = prop.project[0] @ y
    qs[total] = (prop.out_q[S] @ y).real
    dqs[total] = (prop.out_dq[S] @ y).real
    if controlled:
        vs[total] = (prop.Fy[0] @ y).real + prop.v2[0]
        if limit is not None:
            vs[total] = np.clip(vs[total], -limit, limit)
    t = np.arange(total + 1) * prop.dt
    ang = np.arange(total + 1) * 2 * np.pi / S
    return Response(t, ang, qs, dqs, vs, sat)


@dataclass(frozen=True)
class SteadyState:
    """Periodic steady state of one cycle from the monodromy matrix."""

    y0: np.ndarray
    floquet: np.ndarray
    response: Response

    @property
    def floquet_max_abs(self) -> float:
        """Largest Floquet multiplier modulus (stable iff < 1)."""
        return float(np.max(np.abs(self.floquet)))


def monodromy(prop: CyclePropagators, controlled: bool):
    """One-cycle transition ``Phi`` and particular response ``y_p`` (from a zero start)."""
    Phis = prop.Phi_cl if controlled else prop.Phi
    gs = prop.g_cl if controlled else prop.gQ
    n = Phis.shape[-1]
    Phi = np.eye(n, dtype=Phis.dtype)
    yp = np.zeros(n, dtype=Phis.dtype)
    for k in range(prop.subintervals):
        if prop.project is not None and k > 0:
            Phi, yp = prop.project[k] @ Phi, prop.project[k] @ yp
        Phi, yp = Phis[k] @ Phi, Phis[k] @ yp + gs[k]
    if prop.project is not None:
        Phi, yp = prop.project[0] @ Phi, prop.project[0] @ yp
    return Phi, yp


def steady_state(prop: CyclePropagators, controlled: bool = False) -> SteadyState:
    """Periodic steady state ``y0 = (I - Phi)^-1 y_p`` and the Floquet multipliers.

    The controlled steady state is the unsaturated closed loop's.
    """
    if controlled and prop.Phi_cl is None:
        raise InputError("steady_state(controlled=True) needs propagators built with control")
    Phi, yp = monodromy(prop, controlled)
    mu = np.linalg.eigvals(Phi)
    if np.max(np.abs(mu)) >= 1.0:
        raise NumericalError(f"the {'closed' if controlled else 'open'} loop is unstable: "
                             f"largest Floquet multiplier |mu| = {np.max(np.abs(mu)):.6f}")
    y0 = np.linalg.solve(np.eye(Phi.shape[0]) - Phi, yp)
    resp = _one_cycle_from(prop, y0, controlled)
    return SteadyState(y0, mu, resp)


def _one_cycle_from(prop, y0, controlled):
    """One cycle from state y0 of the propagated kind (physical or modal), no saturation."""
    if prop.path == "full":
        p = prop if controlled else without_control(prop)
        return march(p, 1, None, y0=y0)
    # modal: y0 is already modal at subinterval 0; reconstruct the physical state there
    x0 = (prop.modes.X[0][:, : y0.shape[0]] @ y0).real
    p = prop if controlled else without_control(prop)
    return march(p, 1, None, y0=x0)


def without_control(prop: CyclePropagators) -> CyclePropagators:
    """The same propagators with the control law removed (the open loop)."""
    return replace(prop, Phi_cl=None, g_cl=None, Fy=None, v2=None)


def closed_loop_poles(prop: CyclePropagators) -> np.ndarray:
    """Eigenvalues of the full physical closed loop ``-A^-1 B + A^-1 D F_x`` per subinterval,
    ordered like the open-loop modes (optimal assignment by eigenvalue distance), (S, 2N)."""
    if prop.controller is None:
        raise InputError("closed_loop_poles needs propagators built with control")
    lam_cl = np.linalg.eigvals(prop.Ssys + prop.Ainv_D @ prop.controller.Fx)
    out = np.empty_like(lam_cl)
    for k in range(lam_cl.shape[0]):
        r, c = linear_sum_assignment(np.abs(prop.modes.lam[k][:, None] - lam_cl[k][None, :]))
        out[k, r] = lam_cl[k, c]
    return out


def coupler_midpoint_operator(model: LinkageModel, angles: np.ndarray) -> np.ndarray:
    """Matrices (n, 2, N) mapping q to the coupler midpoint's elastic (X, Y) at `angles`."""
    N = model.n_dof
    s = 0.5 * model.cfg.links.coupler.length
    out = np.empty((len(angles), 2, N))
    eye = np.eye(N)
    for j in range(N):
        out[:, :, j] = point_displacement(model, np.tile(eye[j], (len(angles), 1)), "coupler", s, angles)
    return out
