"""Measurements on the Exudyn model: material points, rigid-body motion, native state, outputs.

Everything here is a linear map of the ODE2 coordinates (cubic Hermite interpolation of the
ANCF cable) followed by a few nonlinear operations (slope angle ``atan2(y', x')``, the rigid
motion subtracted). There is one rigid-motion path (:class:`RigidMotion`) and one map to the
native elastic state (:class:`NativeStateMap`), used by the post-processing of a run and,
with its Jacobian, by the feedback inside Exudyn's Newton iterations
(:mod:`exudyn_model.feedback`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from exudyn_model.piezo import sensor_gains
from native_model.kinematics import FourBar
from native_model.parameters import LINK_NAMES

if TYPE_CHECKING:
    from exudyn_model.model import ExudynModel


def wrap_angle(a):
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def hermite(xi: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite shape functions of the ANCF cable and their arc-length derivatives.

    ``r(s) = N1 r_a + N2 r'_a + N3 r_b + N4 r'_b`` with ``xi = (s - s_a) / h``.

    Returns
    -------
    N, dN : numpy.ndarray
        Values ``(4,)`` and derivatives w.r.t. the arc length ``(4,)``.
    """
    N = np.array([1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3),
                  3 * xi**2 - 2 * xi**3, h * (-(xi**2) + xi**3)])
    dN = np.array([(-6 * xi + 6 * xi**2) / h, 1 - 4 * xi + 3 * xi**2,
                   (6 * xi - 6 * xi**2) / h, -2 * xi + 3 * xi**2])
    return N, dN


@dataclass(frozen=True)
class Probes:
    """Linear maps from ODE2 coordinates to positions and slopes of material points.

    A point is ``(link, s)``; its position is the Hermite interpolation of the element that
    contains station ``s`` (exact at nodes). Build with :func:`probes`.

    Attributes
    ----------
    points : tuple
        The points ``(link, s)``.
    P, S : numpy.ndarray
        ``(2, m, n)`` position and slope rows (x, y) over the ``n`` ODE2 coordinates.
    pos_ref, slope_ref : numpy.ndarray
        ``(m, 2)`` reference position and slope vector.
    """

    points: tuple
    P: np.ndarray
    S: np.ndarray
    pos_ref: np.ndarray
    slope_ref: np.ndarray

    def position(self, u: np.ndarray) -> np.ndarray:
        """Absolute positions ``(..., m, 2)`` for displacement vectors ``u`` ``(..., n)``."""
        return self.pos_ref + np.einsum("cjn,...n->...jc", self.P, u)

    def slope(self, u: np.ndarray) -> np.ndarray:
        """Slope vectors ``(..., m, 2)``."""
        return self.slope_ref + np.einsum("cjn,...n->...jc", self.S, u)

    def angle(self, u: np.ndarray) -> np.ndarray:
        """Slope angles ``(..., m)``."""
        r = self.slope(u)
        return np.arctan2(r[..., 1], r[..., 0])


def probes(beams: dict, points, n_ode2: int, ref: np.ndarray) -> Probes:
    """The :class:`Probes` of `points` ``[(link, s), ...]`` on assembled `beams`."""
    points = tuple(points)
    m = len(points)
    P = np.zeros((2, m, n_ode2))
    S = np.zeros((2, m, n_ode2))
    for j, (link, s) in enumerate(points):
        b = beams[link]
        st = b.mesh.stations
        k = int(np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 2))
        h = st[k + 1] - st[k]
        N, dN = hermite((s - st[k]) / h, h)
        ia, ib = b.ode2[k], b.ode2[k + 1]
        for c in range(2):
            cols = [ia[c], ia[2 + c], ib[c], ib[2 + c]]
            P[c, j, cols] += N
            S[c, j, cols] += dN
    return Probes(points, P, S, np.einsum("cjn,n->jc", P, ref), np.einsum("cjn,n->jc", S, ref))


@dataclass(frozen=True)
class RigidMotion:
    """Rigid-body motion of material points: the rigid four-bar's, or a fixed placement.

    Attributes
    ----------
    points : tuple
        The points ``(link, s)``.
    fourbar : FourBar or None
        The linkage; None for a single beam, which stays at its placement.
    placements : dict
        ``link -> (origin (2,), angle)`` of every beam (the undeformed reference placement).
    """

    points: tuple
    fourbar: FourBar | None
    placements: dict

    def at(self, crank_angle, omega):
        """Position, velocity ``(n, m, 2)``, link angle and its rate ``(n, m)``.

        At crank angles `crank_angle` ``(n,)`` and crank speeds `omega` ``(n,)``
        (velocities scale linearly with the crank speed); a single beam is at rest.
        """
        th = np.atleast_1d(np.asarray(crank_angle, float))
        om = np.broadcast_to(np.asarray(omega, float), th.shape)
        n = th.size
        links = [p[0] for p in self.points]
        s = np.array([p[1] for p in self.points], float)
        fb = self.fourbar
        if fb is None:
            o = np.array([self.placements[k][0] for k in links], float).reshape(-1, 2)
            a = np.array([self.placements[k][1] for k in links], float)
            pos = o + s[:, None] * np.stack([np.cos(a), np.sin(a)], axis=-1)
            return (np.broadcast_to(pos, (n,) + pos.shape).copy(), np.zeros((n,) + pos.shape),
                    np.broadcast_to(a, (n, a.size)).copy(), np.zeros((n, a.size)))
        lm = fb.links(th, 1.0)
        idx = np.array([LINK_NAMES.index(k) for k in links], int)
        ang = np.stack([lm[k].angle for k in LINK_NAMES], axis=-1)[:, idx]
        rate = np.stack([lm[k].omega for k in LINK_NAMES], axis=-1)[:, idx]
        a1 = lm["crank"].angle
        # first nodes O (fixed), A (crank end, unit crank speed), C (fixed)
        o_pos = np.zeros((n, 3, 2))
        o_vel = np.zeros((n, 3, 2))
        o_pos[:, 1] = fb.r1 * np.stack([np.cos(a1), np.sin(a1)], axis=-1)
        o_vel[:, 1] = fb.r1 * np.stack([-np.sin(a1), np.cos(a1)], axis=-1)
        o_pos[:, 2] = [fb.g, 0.0]
        e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        ep = np.stack([-e[..., 1], e[..., 0]], axis=-1)
        pos = o_pos[:, idx] + s[:, None] * e
        vel = (o_vel[:, idx] + (s * rate)[..., None] * ep) * om[:, None, None]
        return pos, vel, ang, rate * om[:, None]


@dataclass(frozen=True)
class NativeStateMap:
    """The elastic state in native DOF order from ODE2 coordinates, and its Jacobian.

    Translations: absolute position (velocity) minus the rigid-body one at the same crank
    angle; rotations: slope angle ``atan2(y', x')`` (rate) minus the rigid link angle (rate).
    The map reads only the coordinates ``cols``; its argument vectors are those columns.

    Attributes
    ----------
    cols : numpy.ndarray
        ``(k,)`` ODE2 coordinates the native DOF read, increasing.
    A : numpy.ndarray
        ``(4 m, k)`` rows x, y, x', y' of the ``m`` measured points (blocks of ``m``).
    ref : numpy.ndarray
        ``(4 m,)`` their reference values.
    point, component : numpy.ndarray
        Native DOF ``i`` is component ``component[i]`` (0 X, 1 Y, 2 rotation) of point
        ``point[i]``.
    rigid : RigidMotion
        Rigid motion of the measured points.
    """

    cols: np.ndarray
    A: np.ndarray
    ref: np.ndarray
    point: np.ndarray
    component: np.ndarray
    rigid: RigidMotion

    @property
    def n_dof(self) -> int:
        """Number of native DOF."""
        return self.point.size

    @cached_property
    def flat(self) -> np.ndarray:
        """Index of each native DOF in the blocks (X, Y, rotation) of ``m`` points."""
        return self.component * (self.ref.size // 4) + self.point

    @cached_property
    def _x_index(self) -> np.ndarray:
        """Positions of ``x = [qdot, q]`` (native order) in ``[rates, displacements]`` (blocks of ``m``)."""
        return np.concatenate([self.flat, self.ref.size * 3 // 4 + self.flat])

    def rigid_state(self, crank_angle, omega) -> np.ndarray:
        """The rigid parts subtracted by :meth:`physical_state`: ``(n, 6 m)``.

        Blocks of ``m``: X, Y velocities, link rates, X, Y positions, link angles.
        """
        pos, vel, ang, rate = self.rigid.at(crank_angle, omega)
        return np.concatenate([vel[..., 0], vel[..., 1], rate, pos[..., 0], pos[..., 1], ang], axis=-1)

    def physical_state(self, z, zt, rigid) -> np.ndarray:
        """``x = [qdot, q]`` ``(..., 2 n_dof)`` from the measured rows ``z = ref + A u``,
        ``zt = A ut`` ``(..., 4 m)`` and the rigid parts `rigid` ``(..., 6 m)`` of :meth:`rigid_state`.

        The same few array operations for one state (the feedback inside Newton) and for many.
        """
        m = self.ref.size // 4
        sx, sy, sxt, syt = z[..., 2 * m:3 * m], z[..., 3 * m:], zt[..., 2 * m:3 * m], zt[..., 3 * m:]
        y = np.concatenate([zt[..., :2 * m], (sx * syt - sy * sxt) / (sx * sx + sy * sy),
                            z[..., :2 * m], np.arctan2(sy, sx)], axis=-1) - rigid
        a = y[..., 5 * m:]      # wrap_angle, in place
        a += np.pi
        np.remainder(a, 2.0 * np.pi, out=a)
        a -= np.pi
        return y[..., self._x_index]

    def state(self, u, ut, crank_angle, omega):
        """Native ``q, qdot`` ``(n, n_dof)`` from coordinates ``u, ut`` ``(n, k)`` or ``(k,)``."""
        u, ut = np.atleast_2d(u), np.atleast_2d(ut)
        n = u.shape[0]
        rigid = self.rigid_state(np.broadcast_to(crank_angle, (n,)), np.broadcast_to(omega, (n,)))
        x = self.physical_state(self.ref + u @ self.A.T, ut @ self.A.T, rigid)
        return x[:, self.n_dof:], x[:, :self.n_dof]

    def jacobian(self, u, ut):
        """Derivatives of the physical state ``x = [qdot, q]`` w.r.t. ``u`` and ``ut``.

        Single state ``u, ut`` ``(k,)``; returns two ``(2 n_dof, k)`` arrays. (The rigid
        motion depends on time only.)
        """
        m = self.ref.size // 4
        A = self.A
        z = self.ref + A @ u
        zt = A @ ut
        sx, sy, sxt, syt = z[2 * m:3 * m], z[3 * m:], zt[2 * m:3 * m], zt[3 * m:]
        Ax, Ay, Asx, Asy = (A[i * m:(i + 1) * m] for i in range(4))
        r2 = sx * sx + sy * sy
        dphi = (sx[:, None] * Asy - sy[:, None] * Asx) / r2[:, None]      # d(phi)/du
        w = (sx * syt - sy * sxt) / r2
        drate = ((syt / r2 - 2 * sx * w / r2)[:, None] * Asx
                 + (-sxt / r2 - 2 * sy * w / r2)[:, None] * Asy)           # d(phi rate)/du
        zero = np.zeros_like(Ax)
        # per point and component: (dq/du, dqt/du, dqt/dut); dq/dut = 0
        dq_du = np.stack([Ax, Ay, dphi], axis=1)[self.point, self.component]
        dqt_du = np.stack([zero, zero, drate], axis=1)[self.point, self.component]
        dqt_dut = dq_du
        k = self.cols.size
        return (np.concatenate([dqt_du, dq_du]),
                np.concatenate([dqt_dut, np.zeros((self.n_dof, k))]))


def native_state_map(dof: Probes, point, component, rigid: RigidMotion) -> NativeStateMap:
    """The :class:`NativeStateMap` of the native DOF measured by `dof`."""
    A = np.concatenate([dof.P[0], dof.P[1], dof.S[0], dof.S[1]], axis=0)
    cols = np.nonzero(np.any(A != 0.0, axis=0))[0]
    ref = np.concatenate([dof.pos_ref[:, 0], dof.pos_ref[:, 1], dof.slope_ref[:, 0], dof.slope_ref[:, 1]])
    return NativeStateMap(cols, A[:, cols], ref, np.asarray(point, int), np.asarray(component, int), rigid)


# --- measurements of a model --------------------------------------------------------------
def native_state(model: ExudynModel, U, Ut, crank_angle, omega):
    """Elastic state in native DOF order: ``q, qdot`` ``(n, n_dof)`` of ODE2 ``U, Ut`` ``(n, N)``."""
    mp = model.dof_map
    return mp.state(np.atleast_2d(U)[:, mp.cols], np.atleast_2d(Ut)[:, mp.cols], crank_angle, omega)


def native_mode_shape(model: ExudynModel, v: np.ndarray) -> np.ndarray:
    """Linearised native DOF ``(n_dof,)`` of an ODE2 perturbation `v` about the reference state."""
    mp = model.dof_map
    dx_du, _ = mp.jacobian(np.zeros(mp.cols.size), np.zeros(mp.cols.size))
    return dx_du[mp.n_dof:] @ v[mp.cols]


def coupler_midpoint(model: ExudynModel, U, crank_angle) -> np.ndarray:
    """Elastic displacement ``(n, 2)`` of the coupler midpoint (absolute minus rigid), m."""
    U = np.atleast_2d(U)
    n = U.shape[0]
    pos = model.mid_probe.position(U)[:, 0]
    rp, _v, _a, _w = model.rigid(model.mid_probe.points).at(np.broadcast_to(crank_angle, (n,)), np.zeros(n))
    return pos - rp[:, 0]


def sensor_voltages(model: ExudynModel, U, crank_angle=0.0) -> np.ndarray:
    """Sensor voltages ``(n, n_sensors)`` of the sensors on the model's links, V.

    Reverse poling: ``v_s = g_phi (phi(x2) - phi(x1))``; same poling:
    ``v_s = g_u (U(x2) - U(x1))`` with ``U`` the axial elastic displacement (see
    :func:`exudyn_model.piezo.sensor_gains`).
    """
    U = np.atleast_2d(U)
    n = U.shape[0]
    pp = model.patch_probes
    phi, pos = pp.angle(U), pp.position(U)
    out = []
    for i, p in enumerate(model.cfg.patches):
        if p.kind != "sensor" or i not in model.patch_probe_index:
            continue
        j = model.patch_probe_index[i]
        g = sensor_gains(model.cfg, p)
        if p.poling == "reverse":
            out.append(g * wrap_angle(phi[:, j + 1] - phi[:, j]))
        else:
            rp, _v, ang, _w = model.rigid(pp.points[j:j + 2]).at(
                np.broadcast_to(crank_angle, (n,)), np.zeros(n))
            e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
            axial = np.einsum("njc,njc->nj", pos[:, j:j + 2] - rp, e)
            out.append(g * (axial[:, 1] - axial[:, 0]))
    return np.stack(out, axis=-1) if out else np.zeros((n, 0))
