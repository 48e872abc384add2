"""Solving an assembled Exudyn model: eigenvalues, linearisation, statics, time integration."""

from __future__ import annotations

import sys
import time

import exudyn as exu
import numpy as np

from exudyn_model.model import ExudynModel
from native_model.errors import NumericalError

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


def eigen(model: ExudynModel, count: int):
    """Lowest `count` undamped eigenpairs of an assembled model (constraints projected).

    Returns
    -------
    freqs_hz : numpy.ndarray
        ``(count,)`` natural frequencies, Hz.
    vectors : numpy.ndarray
        ``(n_coordinates, count)`` ODE2 mode vectors.

    Raises
    ------
    NumericalError
        If Exudyn's eigen solution fails or returns non-finite values.
    """
    try:
        f, v = model.mbs.ComputeODE2Eigenvalues(convert2Frequencies=True,
                                                useAbsoluteValues=True)
    except Exception as exc:  # Exudyn raises plain exceptions on solver failure
        raise NumericalError(f"Exudyn eigenvalue computation failed: {exc}") from exc
    f = np.asarray(f)[:count]
    v = np.asarray(v)[:, :count]
    if f.size < count or not np.all(np.isfinite(f)):
        raise NumericalError("Exudyn eigenvalue computation returned too few or non-finite values")
    return f, v


def solver_settings(step: float, t_end: float, *, spectral_radius: float,
                    tolerance: float) -> exu.SimulationSettings:
    """Quiet generalized-alpha settings with a sparse solver and a fixed step."""
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = int(round(t_end / step))
    ti.endTime = t_end
    ti.verboseMode = 0
    ti.adaptiveStep = False
    ti.generalizedAlpha.spectralRadius = spectral_radius
    ti.newton.relativeTolerance = tolerance
    ti.newton.absoluteTolerance = tolerance
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    ss.solution.file.write = False
    ss.solution.sensors.active = False
    ss.show.statistics = False
    ss.show.computationTime = False
    ss.staticSolver.verboseMode = 0
    return ss


def linear_matrices(model: ExudynModel):
    """Mass and stiffness matrices and a constraint null-space basis at the initial state.

    Returns
    -------
    M, K : numpy.ndarray
        ``(n, n)`` mass matrix and tangent stiffness ``-d(f)/dq`` of the ODE2 equations.
    N : numpy.ndarray
        ``(n, n - r)`` orthonormal basis of the null space of the constraint Jacobian
        (``r`` independent constraints), from an SVD.
    """
    mbs = model.mbs
    solver = exu.MainSolverStatic()
    ss = exu.SimulationSettings()
    ss.staticSolver.verboseMode = 0
    ss.solution.file.write = False
    solver.InitializeSolver(mbs, ss)
    n = solver.GetODE2size()
    solver.ComputeMassMatrix(mbs)
    M = np.array(solver.GetSystemMassMatrix())
    solver.ComputeJacobianODE2RHS(mbs, scalarFactor_ODE2=-1.0, scalarFactor_ODE2_t=0.0,
                                  scalarFactor_ODE1=0.0)
    solver.ComputeJacobianAE(mbs, scalarFactor_ODE2=1.0, scalarFactor_ODE2_t=0.0,
                             scalarFactor_ODE1=0.0, velocityLevel=False)
    J = np.array(solver.GetSystemJacobian())
    K = J[:n, :n]
    C = J[:n, n:]
    U, sv, _ = np.linalg.svd(C)
    r = int((np.abs(sv) > 1e-12 * max(1.0, sv.max(initial=0.0))).sum())
    return M, K, U[:, r:]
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


def integrate(model: ExudynModel, t_end: float, step: float, progress: bool = False, stop=None):
    """Run generalized-alpha on an assembled model; record the state after every step.

    The voltages of the model's feedback loop (if any) are recorded at the converged state
    of every step. ``stop(Us) -> bool``, called after every step with the list of recorded
    ODE2 coordinates (initial state first), ends the run early when it returns True (e.g.
    :class:`SteadyStop`: a periodic steady state reached before `t_end`).

    Returns
    -------
    t : numpy.ndarray
        ``(n,)`` times (0 = initial state); fewer than ``t_end / step + 1`` when `stop` ended
        the run.
    U, Ut : numpy.ndarray
        ``(n, n_coordinates)`` ODE2 coordinates and velocities.
    V : numpy.ndarray
        ``(n, n_actuators)`` actuator voltages (zeros without a feedback loop).
    wall : float
        Wall time of the integration, s.

    Raises
    ------
    NumericalError
        On a Newton failure, a non-finite state or a controller error.
    """
    mbs = model.mbs
    sd = mbs.systemData
    loop = model.feedback
    n_act = len(model.actuator_patches)

    def voltages(t, u, ut):
        return loop.voltages_at(t, u, ut) if loop is not None else np.zeros(n_act)

    u0 = np.asarray(sd.GetODE2Coordinates(exu.ConfigurationType.Initial))
    ut0 = np.asarray(sd.GetODE2Coordinates_t(exu.ConfigurationType.Initial))
    ts, Us, Uts, Vs = [0.0], [u0], [ut0], [voltages(0.0, u0, ut0)]
    n_steps = int(round(t_end / step))
    report = max(1, n_steps // 20)
    if loop is not None:
        loop.prepare(np.arange(n_steps + 1) * step)

    def post(mbs_, t):
        if t <= ts[-1]:  # Exudyn also calls it for the initial state
            return True
        u, ut = np.asarray(sd.GetODE2Coordinates()), np.asarray(sd.GetODE2Coordinates_t())
        ts.append(t)
        Us.append(u)
        Uts.append(ut)
        Vs.append(voltages(t, u, ut))
        if progress and len(ts) % report == 0:
            print(f"exudyn: t = {t:.4f} / {t_end:.4f} s", file=sys.stderr, flush=True)
        if not (np.all(np.isfinite(u)) and (loop is None or loop.error is None)):
            return False
        if stop is not None and stop(Us):
            stopped[0] = True
            return False
        return True

    stopped = [False]
    mbs.SetPostStepUserFunction(post)
    ss = solver_settings(step, t_end, spectral_radius=SPECTRAL_RADIUS, tolerance=NEWTON_TOLERANCE)
    t0 = time.perf_counter()
    try:
        ok = mbs.SolveDynamic(ss)
    except Exception as exc:  # Exudyn raises RuntimeError on solver failure
        if loop is not None and loop.error is not None:
            raise loop.error from exc       # the loop's own failure (the controller's output) stopped it
        raise NumericalError(
            f"Exudyn time integration failed at t = {ts[-1]:.6g} s of {t_end:.6g} s: {exc}"
        ) from exc
    wall = time.perf_counter() - t0
    mbs.SetPostStepUserFunction(0)
    if loop is not None and loop.error is not None:
        raise loop.error
    U = np.array(Us)
    if ok is False or not np.all(np.isfinite(U)) or (len(ts) < n_steps + 1 and not stopped[0]):
        raise NumericalError(
            f"Exudyn time integration stopped at t = {ts[-1]:.6g} s of {t_end:.6g} s")
    return np.array(ts), U, np.array(Uts), np.array(Vs), wall
