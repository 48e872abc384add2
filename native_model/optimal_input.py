"""The best steady cycle any controller can reach with these actuators: the optimal periodic input.

On the steady cycle of the linear periodic plant every output is an affine function of the
periodic input sequence ``v`` (S subintervals x n_a actuators, held per subinterval; see
:func:`native_model.periodic_plant.affine_cycle`): ``o = f + G v``. A controller that
stays within ``|v| <= limit`` can reach at best

* the **peak** problem, a linear programme: ``min t`` s.t. ``-t <= f + G v <= t``,
  ``|v| <= limit`` (the largest |output| over the boundaries of the cycle);
* the **RMS** problem, a convex quadratic programme: ``min mean((f + G v)^2)`` s.t.
  ``|v| <= limit``.

Whatever a feedback law does, its steady cycle is produced by *some* periodic held input, so
these optima bound it (on the same outputs, sampled at the same boundaries).

Solvers (bundled with the pinned CasADi wheel, through :func:`casadi.conic`):

* LP: **HiGHS** (dual simplex / interior point). It is the one bundled LP solver that is
  exact at a vertex and returns dual values, so the KKT conditions can be checked (measured
  residuals ~1e-14); the dense problem of S = 360 boundaries with inputs held over 3
  (1 440 rows, 361 columns) takes 2-12 s.
* QP: **qpOASES** (dense, active set). The box-constrained QP has a dense positive
  semi-definite Hessian of size ``S_c n_a``; an active-set method terminates at an exact
  KKT point (measured residuals ~1e-16, 0.5-0.8 s for 360 inputs). OSQP (ADMM) stops at
  its tolerance and reports the unlimited problem dual infeasible; HiGHS' QP solver is as
  fast but its KKT residuals are ~1e-7; DAQP is 7x faster but returned points outside the
  box by 4 % of the limit.

Units inside the solvers: outputs divided by a scale (their open-loop peak), voltages in
kV, so that both problems are well conditioned.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import casadi
import numpy as np

from native_model.errors import InputError, NumericalError
from native_model.periodic_plant import AffineCycle

#: Voltage unit inside the solvers (V): keeps the decision variables O(1).
VOLT_SCALE = 1000.0
#: The peak LP's optimum is not unique (a 1e-12 change of its data moved the optimal input by
#: up to 1000 V at the same peak, to 7e-10): :func:`min_peak` returns the least-energy input
#: among those within this fraction of the optimal peak (a strictly convex QP: unique).
PEAK_TIE_TOL = 1e-7


@contextlib.contextmanager
def quiet_stdout():
    """Silence the process's stdout file descriptor (C-level prints of the solvers)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


@dataclass(frozen=True)
class ConicSolution:
    """A solved ``min 1/2 x'Hx + g'x`` s.t. ``lba <= A x <= uba``, ``lbx <= x <= ubx``.

    Multipliers follow CasADi's convention: stationarity ``H x + g + A' lam_a + lam_x = 0``,
    a positive multiplier at an active upper bound and a negative one at an active lower
    bound. The problem data are kept for checking the KKT conditions.
    """

    x: np.ndarray
    lam_a: np.ndarray
    lam_x: np.ndarray
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lba: np.ndarray
    uba: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    solver: str


def solve_conic(solver: str, H, g, A, lba, uba, lbx, ubx, options: dict | None = None) -> ConicSolution:
    """Solve one LP/QP with a CasADi conic plugin (dense data); raise NumericalError on failure."""
    H, A = np.atleast_2d(H), np.atleast_2d(A)
    spH = casadi.DM(H).sparsity() if np.any(H) else casadi.Sparsity(H.shape[0], H.shape[1])
    opts = {"highs": {"highs": {"output_flag": False}},
            "qpoases": {"printLevel": "none", "sparse": False, "error_on_fail": False},
            }.get(solver, {})
    opts = {**opts, "error_on_fail": False, **(options or {})}
    with quiet_stdout():  # qpOASES prints its licence banner on stdout at every solve
        fn = casadi.conic("bound", solver, {"h": spH, "a": casadi.DM(A).sparsity()}, opts)
        res = fn(h=casadi.DM(H), g=g, a=casadi.DM(A), lba=lba, uba=uba, lbx=lbx, ubx=ubx)
    stats = fn.stats()
    if not stats.get("success", False):
        raise NumericalError(f"{solver} failed: {stats.get('return_status', 'unknown status')}")
    out = [np.asarray(res[k]).ravel() for k in ("x", "lam_a", "lam_x")]
    return ConicSolution(*out, H, np.asarray(g, float), A, np.asarray(lba, float), np.asarray(uba, float),
                         np.asarray(lbx, float), np.asarray(ubx, float), solver)


def kkt_residuals(sol: ConicSolution) -> dict:
    """Largest violations of the KKT conditions of a :class:`ConicSolution` (relative to the
    data's size): stationarity, primal feasibility, dual sign and complementarity."""
    x, la, lx = sol.x, sol.lam_a, sol.lam_x
    Ax = sol.A @ x
    grad = sol.H @ x + sol.g
    scale = max(1.0, np.max(np.abs(sol.g)), np.max(np.abs(sol.A.T @ la)), np.max(np.abs(lx)))
    stat = np.max(np.abs(grad + sol.A.T @ la + lx)) / scale

    def viol(val, lo, hi, lam):
        prim = np.max(np.concatenate([[0.0], np.maximum(lo - val, 0), np.maximum(val - hi, 0)]))
        # a multiplier pushes against the bound of its sign: its product with that bound's
        # slack must vanish (a multiplier at an infinite bound is itself the violation)
        bound = np.where(lam > 0, hi, lo)
        slack = np.abs(bound - val)
        comp = np.where(np.isfinite(bound), np.abs(lam) * np.where(np.isfinite(slack), slack, 0.0), np.abs(lam))
        return prim, float(np.max(np.concatenate([[0.0], comp])))

    pa, ca = viol(Ax, sol.lba, sol.uba, la)
    px, cx = viol(x, sol.lbx, sol.ubx, lx)
    return {"stationarity": float(stat), "primal": float(max(pa, px)), "complementarity": max(ca, cx) / scale}


@dataclass(frozen=True)
class OptimalInput:
    """The optimal periodic input of one problem.

    Attributes
    ----------
    objective : {"peak", "rms"}
    limit_V : float or None
        Voltage limit (None: unlimited).
    v : numpy.ndarray
        ``(S, n_a)`` optimal held voltages, V.
    value : float
        Optimal objective in output units (peak or RMS over the cycle's boundaries).
    outputs : numpy.ndarray
        ``(S, p)`` predicted steady outputs.
    solution : ConicSolution
        The scaled problem as solved (for the KKT check).
    tie_break : ConicSolution or None
        The peak problem's second stage: the least-energy input within
        :data:`PEAK_TIE_TOL` of the optimal peak (``v``), as solved.
    """

    objective: str
    limit_V: float | None
    v: np.ndarray
    value: float
    outputs: np.ndarray
    solution: ConicSolution
    tie_break: ConicSolution | None = None


def _bounds(n: int, limit: float | None):
    if limit is not None and not limit > 0:
        raise InputError(f"voltage limit must be positive, got {limit}")
    b = np.inf if limit is None else limit / VOLT_SCALE
    return -b * np.ones(n), b * np.ones(n)


def min_peak(cyc: AffineCycle, limit: float | None) -> OptimalInput:
    """The periodic input minimising the largest |output| over the steady cycle (LP, HiGHS),
    the least-energy one of the optimal inputs (QP, qpOASES: the LP's optimum is not unique).

    Parameters
    ----------
    cyc : AffineCycle
        Steady outputs as an affine function of the input.
    limit : float or None
        ``|v| <= limit`` (V) on every actuator and subinterval; None for no limit.
    """
    S, p, m = cyc.G.shape
    f = cyc.free.reshape(-1)
    G = cyc.G.reshape(S * p, m)
    s = max(np.max(np.abs(f)), 1e-300)
    Gs, fs = G * (VOLT_SCALE / s), f / s
    one = np.ones((S * p, 1))
    A = np.block([[Gs, -one], [Gs, one]])
    inf = np.inf * np.ones(S * p)
    lbv, ubv = _bounds(m, limit)
    sol = solve_conic("highs", np.zeros((m + 1, m + 1)), np.r_[np.zeros(m), 1.0], A,
                      np.r_[-inf, -fs], np.r_[-fs, inf], np.r_[lbv, 0.0], np.r_[ubv, np.inf])
    t = sol.x[m] * (1.0 + PEAK_TIE_TOL)
    tie = solve_conic("qpoases", np.eye(m), np.zeros(m), Gs, -t - fs, t - fs, lbv, ubv,
                      {"nWSR": 50 * (m + S * p)})
    v = tie.x.reshape(S // cyc.hold, -1) * VOLT_SCALE
    out = cyc.outputs(v)
    return OptimalInput("peak", limit, v, float(np.max(np.abs(out))), out, sol, tie)


def min_rms(cyc: AffineCycle, limit: float | None) -> OptimalInput:
    """The periodic input minimising the RMS of the outputs over the steady cycle (QP, qpOASES).

    The RMS is over all boundaries and outputs: ``sqrt(mean(o^2))``.
    """
    S, p, m = cyc.G.shape
    f = cyc.free.reshape(-1)
    G = cyc.G.reshape(S * p, m)
    s = max(np.max(np.abs(f)), 1e-300)
    Gs, fs = G * (VOLT_SCALE / s), f / s
    c = 2.0 / (S * p)
    H = c * (Gs.T @ Gs)
    g = c * (Gs.T @ fs)
    lbv, ubv = _bounds(m, limit)
    # working-set changes allowed: the box can switch every bound more than once; the
    # Hessian is only semi-definite without a limit (more inputs than the steady cycle
    # resolves), which qpOASES handles with its regularisation
    sol = solve_conic("qpoases", H, g, np.zeros((0, m)), np.zeros(0), np.zeros(0), lbv, ubv,
                      {"nWSR": 50 * m, "enableRegularisation": True})
    v = sol.x.reshape(S // cyc.hold, -1) * VOLT_SCALE
    out = cyc.outputs(v)
    return OptimalInput("rms", limit, v, float(np.sqrt(np.mean(out ** 2))), out, sol)
