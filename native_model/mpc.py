"""Constrained receding-horizon control (MPC) on the periodic held-input model.

The controller regulates the deviation ``e = y - y*`` from a periodic reference cycle
``(y*, v*)`` of the plant (the optimal periodic input and its steady cycle, or zero) with
``u = v - v*``. At step k (phase k mod S) it solves the condensed QP

``min sum_{j<N} e_j' Q_{k+j} e_j + u_j' R u_j + e_N' P_{k+N} e_N``
``s.t. e_{j+1} = A_{k+j} e_j + B_{k+j} u_j,  -limit <= v*_{k+j} + u_j <= limit``

and applies the first input. The terminal weight ``P`` is the periodic LQR solution, so
with no active constraint the first input is exactly the LQR law ``u_0 = -K_k e_0``
(the finite-horizon problem with the infinite-horizon cost-to-go as terminal cost).

The condensed Hessian and the map from ``e_0`` to the gradient depend only on the phase,
so they are built once per phase; one solve per step is a dense box-constrained QP of
``N n_a`` variables, solved by qpOASES through :func:`casadi.conic` (an active-set method:
exact, and its cost is what a real-time implementation would pay).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi
import numpy as np

from native_model.errors import InputError, NumericalError
from native_model.optimal_input import quiet_stdout


@dataclass(frozen=True)
class CondensedPhase:
    """QP data of one phase: ``1/2 u'Hu + (F e0)'u``."""

    H: np.ndarray
    F: np.ndarray


def condense(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray,
             horizon: int) -> list[CondensedPhase]:
    """Condensed QP data for every phase of the periodic model (see module docstring)."""
    S, n, m = B.shape
    if horizon < 1:
        raise InputError(f"MPC horizon: expected a positive integer, got {horizon}")
    phases = []
    for k in range(S):
        idx = [(k + j) % S for j in range(horizon)]
        # e_j = Phi_j e0 + sum_i Gam[j, i] u_i
        Phi = np.empty((horizon + 1, n, n))
        Gam = np.zeros((horizon + 1, n, horizon * m))
        Phi[0] = np.eye(n)
        for j, kj in enumerate(idx):
            Phi[j + 1] = A[kj] @ Phi[j]
            Gam[j + 1] = A[kj] @ Gam[j]
            Gam[j + 1][:, j * m:(j + 1) * m] += B[kj]
        W = [Q[kj] for kj in idx] + [P[(k + horizon) % S]]
        H = np.zeros((horizon * m, horizon * m))
        F = np.zeros((horizon * m, n))
        for j in range(horizon + 1):
            GW = Gam[j].T @ W[j]
            H += GW @ Gam[j]
            F += GW @ Phi[j]
        H += np.kron(np.eye(horizon), R)
        phases.append(CondensedPhase(2 * H, 2 * F))
    return phases


class MPCPolicy:
    """The receding-horizon controller as a policy ``policy(k, y) -> v`` (see module docstring).

    Parameters
    ----------
    phases : list of CondensedPhase
        From :func:`condense` on the controller-rate maps.
    y_ref, v_ref : numpy.ndarray
        ``(S, n)`` and ``(S, m)`` the periodic reference cycle at the controller boundaries.
    limit : float or None
        Actuator limit, V.
    solver : str
        CasADi conic plugin (default ``qpoases``).

    Attributes
    ----------
    solve_times : list of float
        Wall time of every QP solve, s.
    solve_cpu_times : list of float
        CPU time of this thread for every QP solve, s (what a dedicated core would take:
        on a loaded machine the wall time also counts the waits for a core).
    """

    def __init__(self, phases, y_ref, v_ref, limit, solver: str = "qpoases"):
        self.phases = phases
        self.y_ref = np.asarray(y_ref, float)
        self.v_ref = np.asarray(v_ref, float)
        self.limit = limit
        S, m = self.v_ref.shape
        self.m, self.S = m, S
        self.horizon = phases[0].H.shape[0] // m
        nv = self.horizon * m
        opts = {"printLevel": "none", "sparse": False, "error_on_fail": False} if solver == "qpoases" else {}
        with quiet_stdout():
            self._qp = casadi.conic("mpc", solver, {"h": casadi.Sparsity.dense(nv, nv),
                                                    "a": casadi.Sparsity(0, nv)}, opts)
        self.solve_times: list[float] = []
        self.solve_cpu_times: list[float] = []

    def bounds(self, k: int):
        """Bounds on ``u`` over the horizon from phase k."""
        idx = [(k + j) % self.S for j in range(self.horizon)]
        vr = self.v_ref[idx].ravel()
        lim = np.inf if self.limit is None else self.limit
        return -lim - vr, lim - vr

    def __call__(self, k: int, meas) -> np.ndarray:
        """The voltages of step `k` for the measurement `meas`."""
        e0 = np.asarray(meas.state, float) - self.y_ref[k]
        ph = self.phases[k]
        lb, ub = self.bounds(k)
        with quiet_stdout():
            t0, c0 = time.perf_counter(), time.thread_time()
            res = self._qp(h=ph.H, g=ph.F @ e0, lbx=lb, ubx=ub)
            self.solve_cpu_times.append(time.thread_time() - c0)
            self.solve_times.append(time.perf_counter() - t0)
        if not self._qp.stats().get("success", False):
            raise NumericalError(f"MPC QP failed at step {k}: {self._qp.stats().get('return_status')}")
        u = np.asarray(res["x"]).ravel()[: self.m]
        return self.v_ref[k] + u
