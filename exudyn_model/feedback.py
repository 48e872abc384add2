"""Actuator voltages inside Exudyn's Newton iterations: feedback laws and their Exudyn object.

A *feedback law* maps time, crank angle and the native physical state ``x = [qdot, q]``
(the KED state in native DOF order, :class:`~exudyn_model.measure.NativeStateMap`) to the
actuator voltages and gives their derivative ``dv/dx``:

* :class:`PeriodicStateFeedback` — gains ``Fx_k`` and offsets ``v2_k`` held over the ``S``
  equal crank-angle subintervals, ``v = clip(Fx_k x + v2_k, -limit, limit)``: the form of the
  native given gains (``Propagation.of(cfg, control=True, gains=(Fx, v2))``). Zero gains with
  offsets are constant voltages.
* :class:`CallableFeedback` — any ``controller(t, crank_angle, q, qdot)``; its derivative is
  taken by forward differences.

Scheme. The actuator couples are the generalized forces of one ``ObjectGenericODE2`` on the
nodes the native DOF read and the patch-end nodes. Exudyn calls its force function at every
residual evaluation of every Newton iteration with the current iterate, so the loop is closed
*implicitly*, in the same step, with no one-step delay (feedback held over a step is an
explicit, delayed loop that excites the kHz element modes even at small collocated gains).
Its Jacobian function returns the exact derivative of those forces w.r.t. coordinates and
velocities: the chain ``df/dv dv/dx dx/du`` plus the dependence of the couple's generalized
force ``M (-y', x') / |r'|^2`` on the slope vector. Without it, Newton is a fixed-point
iteration on the feedback and fails at useful gains (tested). The Jacobian is one matrix
product per Newton update; a numerical load Jacobian instead re-evaluates the law once per
perturbed coordinate and velocity (about 600 evaluations per update on the paper mesh).

Caveat (physics, not numerics): feedback that is collocated on the native 30-DOF mesh (e.g.
the rotation rates of the nodes enclosing a patch) is *not* collocated on the finer Exudyn
mesh, and can be unstable there (spill-over into modes the native model lacks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Protocol

import exudyn.itemInterface as eii
import numpy as np

from exudyn_model.measure import NativeStateMap
from native_model.errors import InputError, NumericalError

#: Forward-difference step of :class:`CallableFeedback`: ``h_i = EPS * max(|x_i|, FLOOR)``
#: (Exudyn's own rule for numerical Jacobians: relative 1e-7, minimum coordinate size 0.01).
FD_RELATIVE_STEP = 1e-7
FD_MINIMUM_SIZE = 1e-2
TWO_PI = 2.0 * math.pi
#: A crank angle within this fraction of the cycle of a subinterval boundary is on it: far
#: above the round-off of an angle of a few cycles (1e-15 of the cycle), far below an Exudyn
#: step (1e-4 of the cycle at 2160 steps).
BOUNDARY_TOL = 1e-9


class FeedbackLaw(Protocol):
    """Voltages from the native physical state, and their derivative."""

    n_actuators: int

    def voltages(self, t: float, crank_angle: float, x: np.ndarray) -> np.ndarray:
        """``(n_actuators,)`` V at time `t`, crank angle (rad) and state ``x = [qdot, q]``."""

    def jacobian(self, t: float, crank_angle: float, x: np.ndarray) -> np.ndarray:
        """``dv/dx`` ``(n_actuators, 2 n_dof)``."""


@dataclass(frozen=True)
class PeriodicStateFeedback:
    """Periodic, piecewise-constant state feedback on the native physical state.

    ``v = clip(gains[k] @ [qdot, q] + offsets[k], -limit, limit)`` with ``k`` the crank-angle
    subinterval, ``k = floor(S mod(theta, 2 pi) / (2 pi))`` (the gain set is held over its
    subinterval, as in the native closed loop). A crank angle on a boundary (within
    :data:`BOUNDARY_TOL` of it, relative) belongs to the subinterval that ends there: the
    implicit step that ends on it lies in that subinterval. (A plain floor let the round-off
    of the angle pick either side at the steps ending on boundaries, differently from cycle
    to cycle: the paper's loop on Exudyn then never became periodic, its cycle-start
    velocities jumping by half their range.)

    Parameters
    ----------
    gains : array_like
        ``(S, n_actuators, 2 n_dof)`` gains ``Fx_k`` on ``[qdot, q]`` in native DOF order,
        V s/m (rates) and V/m (displacements; rad for rotations).
    offsets : array_like
        ``(S, n_actuators)`` offsets ``v2_k``, V.
    limit : float or None
        Actuator voltage limit (V); None for no clipping.
    """

    gains: np.ndarray
    offsets: np.ndarray
    limit: float | None = None

    def __post_init__(self):
        g = np.asarray(self.gains, float)
        o = np.asarray(self.offsets, float)
        if g.ndim != 3 or o.shape != g.shape[:2] or g.shape[0] < 1:
            raise InputError(f"feedback gains (S, n_actuators, 2 n_dof) and offsets (S, n_actuators) "
                             f"do not fit: {g.shape} and {o.shape}")
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(o))):
            raise InputError("feedback gains and offsets must be finite")
        if self.limit is not None and not self.limit > 0:
            raise InputError(f"feedback limit: must be positive or None (got {self.limit})")
        object.__setattr__(self, "gains", g)
        object.__setattr__(self, "offsets", o)
        object.__setattr__(self, "_last", [None, 0])   # (crank angle, subinterval) of the last lookup

    @property
    def n_actuators(self) -> int:
        """Number of actuator voltages."""
        return self.gains.shape[1]

    @property
    def n_state(self) -> int:
        """Length ``2 n_dof`` of the state the gains act on."""
        return self.gains.shape[2]

    def subinterval(self, crank_angle: float) -> int:
        """Index of the gain set held at `crank_angle` (rad); a boundary belongs to the
        subinterval that ends there."""
        S = self.gains.shape[0]
        x = (float(crank_angle) % TWO_PI) / TWO_PI * S
        b = round(x)
        if abs(x - b) <= BOUNDARY_TOL * S:
            return (b - 1) % S
        return math.floor(x) % S

    def _raw(self, crank_angle, x):
        last = self._last    # Newton evaluates the law many times at one crank angle
        if last[0] != crank_angle:
            last[:] = crank_angle, self.subinterval(crank_angle)
        k = last[1]
        return k, self.gains[k] @ x + self.offsets[k]

    def voltages(self, t, crank_angle, x):
        """Clipped voltages, V."""
        _k, v = self._raw(crank_angle, x)
        return v if self.limit is None else np.minimum(np.maximum(v, -self.limit), self.limit)

    def jacobian(self, t, crank_angle, x):
        """The gain set, with the rows of saturated actuators zero."""
        k, v = self._raw(crank_angle, x)
        if self.limit is None:
            return self.gains[k]
        return self.gains[k] * (np.abs(v) < self.limit)[:, None]


@dataclass(frozen=True)
class CallableFeedback:
    """A controller callable ``controller(t, crank_angle, q, qdot) -> (n_actuators,)`` V.

    It is called several times per step and must depend only on its arguments; its
    derivative is taken by forward differences (``2 n_dof`` extra calls per Jacobian).
    """

    controller: Callable
    n_actuators: int

    def voltages(self, t, crank_angle, x):
        """The controller's voltages, V."""
        n = x.size // 2
        return np.asarray(self.controller(t, crank_angle, x[n:], x[:n]), float).reshape(-1)

    def jacobian(self, t, crank_angle, x):
        """Forward differences of :meth:`voltages` w.r.t. ``x``."""
        v0 = self.voltages(t, crank_angle, x)
        h = FD_RELATIVE_STEP * np.maximum(np.abs(x), FD_MINIMUM_SIZE)
        J = np.empty((v0.size, x.size))
        for i in range(x.size):
            xp = x.copy()
            xp[i] += h[i]
            J[:, i] = (self.voltages(t, crank_angle, xp) - v0) / h[i]
        return J


@dataclass(frozen=True)
class ActuatorCouples:
    """Where the actuator couples act: the slope coordinates of every patch end.

    Per end ``e``: actuator ``actuator[e]``, sign (-1 first end, +1 second end), couple per
    volt ``moment_per_volt[e]`` (N m/V), the object-local indices ``ix[e], iy[e]`` of the
    end node's slope coordinates and their reference values ``ref_x[e], ref_y[e]``.
    """

    actuator: np.ndarray
    sign: np.ndarray
    moment_per_volt: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    ref_x: np.ndarray
    ref_y: np.ndarray

    def _slopes(self, q):
        s = self._ref + q[self._ixy]
        e = self.ix.size
        sx, sy = s[:e], s[e:]
        return sx, sy, sx * sx + sy * sy

    def force(self, q, v):
        """Generalized forces ``(k,)`` of voltages `v` at object coordinates `q` ``(k,)``.

        A couple ``tau`` on the slope angle ``atan2(y', x')`` of a node is the generalized
        force ``tau (-y', x') / (x'^2 + y'^2)`` on its slope coordinates (summed where two
        patch ends share a node).
        """
        sx, sy, r2 = self._slopes(q)
        g = self._per_volt * v[self.actuator] / r2
        return np.bincount(self._ixy, np.concatenate([-g * sy, g * sx]), minlength=q.size)

    @cached_property
    def _per_volt(self) -> np.ndarray:
        return self.sign * self.moment_per_volt

    @cached_property
    def _ixy(self) -> np.ndarray:
        return np.concatenate([self.ix, self.iy])

    @cached_property
    def _ref(self) -> np.ndarray:
        return np.concatenate([self.ref_x, self.ref_y])

    def derivatives(self, q, v):
        """``df/dv`` ``(k, n_a)`` and ``df/dq`` ``(k, k)`` of :meth:`force`."""
        k = q.size
        sx, sy, r2 = self._slopes(q)
        per_volt = self._per_volt
        tau = per_volt * v[self.actuator]
        n_a = v.size
        ix, iy = self.ix, self.iy
        dfdv = np.bincount(np.concatenate([ix, iy]) * n_a + np.concatenate([self.actuator, self.actuator]),
                           np.concatenate([-per_volt * sy / r2, per_volt * sx / r2]),
                           minlength=k * n_a).reshape(k, n_a)
        r4 = r2 * r2
        rows, cols = np.concatenate([ix, ix, iy, iy]), np.concatenate([ix, iy, ix, iy])
        dfdq = np.bincount(rows * k + cols,
                           np.concatenate([2 * tau * sx * sy / r4, tau * (2 * sy * sy / r4 - 1 / r2),
                                           tau * (1 / r2 - 2 * sx * sx / r4), -2 * tau * sx * sy / r4]),
                           minlength=k * k).reshape(k, k)
        return dfdv, dfdq


class FeedbackLoop:
    """A feedback law evaluated in the force and Jacobian functions of an Exudyn object.

    Created by the builders (``feedback=`` of :func:`~exudyn_model.build.build_linkage`
    and :func:`~exudyn_model.build.build_cantilever`). It records the number of law
    evaluations (``calls``) and the first error of the law (``error``, re-raised by
    :func:`~exudyn_model.solve.integrate` after Exudyn has stopped).

    Parameters
    ----------
    law : FeedbackLaw
        The voltages.
    state_map : NativeStateMap
        The model's native-state map.
    drive : callable
        ``drive(t) -> (crank angle, crank speed)``.
    cols : numpy.ndarray
        Global ODE2 indices of the object's coordinates (increasing).
    couples : ActuatorCouples
        Where the voltages act.
    jacobian : bool
        False: the object reports no Jacobian (Newton then iterates on the feedback as a
        fixed point; kept to show why the Jacobian is needed).
    """

    def __init__(self, law, state_map: NativeStateMap, drive, cols, couples: ActuatorCouples,
                 jacobian: bool = True):
        self.law = law
        self.map = state_map
        self.drive = drive
        self.cols = np.asarray(cols, int)
        self.sel = np.searchsorted(self.cols, state_map.cols)
        self.couples = couples
        self.use_jacobian = bool(jacobian)
        self.n = law.n_actuators
        self.calls = 0
        self.error: Exception | None = None
        # z = ref + A u and zt = A ut of the map's measured rows in one product with the
        # object's [q; qt] (the map reads the columns `sel` of the object's coordinates)
        self._AT = np.zeros((self.cols.size, state_map.A.shape[0]))
        self._AT[self.sel] = state_map.A.T
        self._rigid_time = None
        self._rigid = None
        self._grid = np.zeros(0)
        self._grid_rigid = None
        self._last = None

    def prepare(self, times) -> None:
        """Compute the rigid parts of the native state at `times` in one call.

        Exudyn evaluates the loop at the end times of its steps, many times per step; the
        rigid parts at those (uniformly spaced) times are then looked up instead of being
        computed at every new time. Other times are computed when they occur.
        """
        self._grid = np.asarray(times, float)
        drive = [self.drive(t) for t in self._grid]
        self._grid_rigid = self.map.rigid_state(np.array([d[0] for d in drive]), np.array([d[1] for d in drive]))

    def _rigid_at(self, t, th, om):
        g = self._grid
        if g.size > 1:
            i = int(round((t - g[0]) / (g[1] - g[0])))
            if 0 <= i < g.size and g[i] == t:
                return self._grid_rigid[i]
        return self.map.rigid_state([th], [om])[0]

    def _state(self, t, Q):
        """Crank angle and native state ``x`` at object coordinates and velocities ``Q = [q; qt]``."""
        if self._rigid_time != t:   # Newton iterates many times at one t
            th, om = self.drive(t)
            self._rigid = self._rigid_at(t, th, om)
            self._th, self._rigid_time = th, t
        Z = Q @ self._AT
        return self._th, self.map.physical_state(Z[0] + self.map.ref, Z[1], self._rigid)

    def _voltages(self, t, th, x):
        self.calls += 1
        try:
            v = np.asarray(self.law.voltages(t, th, x), float).reshape(-1)
        except Exception as exc:  # re-raised by integrate() after Exudyn has stopped
            self.error = self.error or exc
            return np.zeros(self.n)
        if v.shape != (self.n,) or not np.isfinite(v).all():
            self.error = self.error or NumericalError(
                f"controller returned {v!r} at t = {t:g} s (need {self.n} finite voltages)")
            return np.zeros(self.n)
        return v

    def _evaluate(self, t, Q):
        """Crank angle, native state and voltages at ``Q = [q; qt]``, remembered for :meth:`_recall`."""
        th, x = self._state(t, Q)
        v = self._voltages(t, th, x)
        self._last = t, Q, th, x, v
        return th, x, v

    def _recall(self, t, Q):
        """:meth:`_evaluate`, or its last result when that was at the same `t` and ``Q``.

        Newton's last residual is at the state it accepts, so the converged state of a step
        (the recorded voltages) and the state of a Jacobian update are mostly the last one the
        force function saw (measured: every post-step state of the cross-check's closed loop).
        """
        last = self._last
        if last is not None and last[0] == t and np.array_equal(last[1], Q):
            return last[2:]
        return self._evaluate(t, Q)

    def force(self, mbs, t, item, q, qt):
        """Exudyn force user function: the actuator couples' generalized forces."""
        Q = np.array((q, qt), float)
        _th, _x, v = self._evaluate(t, Q)
        return self.couples.force(Q[0], v)

    def jacobian(self, mbs, t, item, q, qt, f_ode2, f_ode2_t):
        """Exudyn Jacobian user function: ``-(f_ode2 df/dq + f_ode2_t df/dq_t)``."""
        Q = np.array((q, qt), float)
        q, qt = Q
        k = q.size
        if not self.use_jacobian:
            return np.zeros((k, k))
        th, x, v = self._recall(t, Q)
        dfdv, dfdq = self.couples.derivatives(q, v)
        try:
            dvdx = np.asarray(self.law.jacobian(t, th, x), float)
        except Exception as exc:
            self.error = self.error or exc
            return np.zeros((k, k))
        dx_du, dx_dut = self.map.jacobian(q[self.sel], qt[self.sel])
        # the chain df/dv dv/dx dx/du contracted from its small (actuator) side
        J = -f_ode2 * dfdq
        J[:, self.sel] -= dfdv @ (dvdx @ (f_ode2 * dx_du + f_ode2_t * dx_dut))
        return J

    def voltages_at(self, t, U, Ut) -> np.ndarray:
        """The law's voltages at global ODE2 coordinates ``U, Ut`` (a converged state)."""
        return self._recall(t, np.array((np.asarray(U)[self.cols], np.asarray(Ut)[self.cols])))[2]


def add_feedback_object(mbs, nodes, loop: FeedbackLoop) -> int:
    """Add the ``ObjectGenericODE2`` carrying `loop` on `nodes` (4 coordinates each)."""
    k = 4 * len(nodes)
    return mbs.AddObject(eii.ObjectGenericODE2(
        nodeNumbers=[int(n) for n in nodes], massMatrix=np.zeros((k, k)),
        forceUserFunction=loop.force, jacobianUserFunction=loop.jacobian))
