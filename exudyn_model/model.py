"""The flexible four-bar (and single test beams) as Exudyn ANCF cable models.

Model (DESIGN.md, "Exudyn model")
---------------------------------
* Every link is a chain of ``ObjectANCFCable2D`` elements on ``NodePoint2DSlope1`` nodes
  (coordinates ``x, y, x', y'``: position and slope vector w.r.t. the undeformed arc
  length); each link has its own nodes, running O->A, A->B, C->B. Nodes sit at the mesh
  stations and at every patch end (:mod:`exudyn_model.mesh`).
* Elements under a patch carry the composite section (bare link + layer pair): ``EA``,
  ``EI`` and ``rhoA``. The ANCF cable has **no rotary inertia**, so the ``rhoI`` of the
  sections (which the native model includes) is not represented; its effect on the low
  bending modes of these slender links is of order ``(h/L)^2``.
* ``ObjectMassPoint2D`` joint masses on the crank end node (A) and the coupler end node (B);
  ``ObjectJointRevolute2D`` between node-position markers at A (crank end / coupler start),
  B (coupler end / follower end) and between the follower start and the ground at C.
* The crank is held at O by coordinate constraints on the O node: ``x, y`` fixed and the
  slope vector prescribed as ``(cos theta(t), sin theta(t))`` through offset user
  functions (constant when locked). Prescribing both slope components also fixes the
  axial strain at O to zero, a point constraint of the axial field with vanishing effect on
  the bending modes as the mesh is refined.
* Stiffness-proportional (strain-rate) damping: ``bendingDamping = beta EI`` and
  ``axialDamping = beta EA`` on every element.
* Piezo actuators as the equivalent loads of the paper's ``d_a``: a couple ``+M`` at the
  patch's second end (farther from the link's first node) and ``-M`` at its first end,
  ``M = e31 b (h_beam + h_act) V`` (counter-clockwise positive), applied as
  ``LoadTorqueVector`` on ``MarkerNodeRigid`` of the patch-end nodes (for the slope node the
  torque acts on the slope angle ``atan2(y', x')``).

The reference configuration of the nodes is the rigid linkage at the build crank angle, so
the ODE2 coordinates are displacements from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np

from native_model.errors import InputError, NumericalError
from native_model.kinematics import FourBar
from native_model.parameters import LINK_NAMES, Config, Section

from exudyn_model.mesh import (
    LinkMesh,
    _translation_label,
    elements_per_link,
    link_mesh,
    native_dof_names,
    native_nodes,
)
from exudyn_model.piezo import actuator_moment_per_volt, sensor_gains


def _wrap(a):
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


@dataclass
class _Beam:
    """One link's nodes, elements and coordinate indices inside an Exudyn system."""

    mesh: LinkMesh
    origin: np.ndarray
    angle: float
    nodes: list = field(default_factory=list)
    elements: list = field(default_factory=list)
    ode2: np.ndarray | None = None  # (n_nodes, 4) global ODE2 indices after Assemble


def _add_beam(mbs, mesh: LinkMesh, origin, angle: float, beta: float) -> _Beam:
    e = np.array([np.cos(angle), np.sin(angle)])
    beam = _Beam(mesh, np.asarray(origin, float), float(angle))
    for s in mesh.stations:
        p = beam.origin + s * e
        beam.nodes.append(mbs.AddNode(eii.NodePoint2DSlope1(
            referenceCoordinates=[p[0], p[1], e[0], e[1]])))
    for k, sec in enumerate(mesh.sections):
        h = mesh.stations[k + 1] - mesh.stations[k]
        beam.elements.append(mbs.AddObject(eii.ObjectANCFCable2D(
            length=h, massPerLength=sec.rhoA, bendingStiffness=sec.EI,
            axialStiffness=sec.EA, bendingDamping=beta * sec.EI,
            axialDamping=beta * sec.EA, nodeNumbers=[beam.nodes[k], beam.nodes[k + 1]])))
    return beam


class _Probes:
    """Linear maps from ODE2 coordinates to positions and slopes of material points.

    A probe is ``(link, s)``; its position is the Hermite interpolation of the element that
    contains station ``s`` (exact at nodes).
    """

    def __init__(self, beams: dict, points: list[tuple[str, float]], n_ode2: int,
                 ref: np.ndarray):
        m = len(points)
        self.points = points
        self.P = np.zeros((2, m, n_ode2))   # position rows (x, y)
        self.S = np.zeros((2, m, n_ode2))   # slope rows (x', y')
        for j, (link, s) in enumerate(points):
            b = beams[link]
            st = b.mesh.stations
            k = int(np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 2))
            h = st[k + 1] - st[k]
            N, dN = hermite((s - st[k]) / h, h)
            ia, ib = b.ode2[k], b.ode2[k + 1]
            for c in range(2):
                cols = [ia[c], ia[2 + c], ib[c], ib[2 + c]]
                self.P[c, j, cols] += N
                self.S[c, j, cols] += dN
        self.pos_ref = np.einsum("cjn,n->jc", self.P, ref)
        self.slope_ref = np.einsum("cjn,n->jc", self.S, ref)

    def position(self, u: np.ndarray) -> np.ndarray:
        """Absolute positions ``(..., m, 2)`` for displacement vectors ``u`` ``(..., n)``."""
        return self.pos_ref + np.einsum("cjn,...n->...jc", self.P, u)

    def velocity(self, ut: np.ndarray) -> np.ndarray:
        """Velocities ``(..., m, 2)``."""
        return np.einsum("cjn,...n->...jc", self.P, ut)

    def slope(self, u: np.ndarray) -> np.ndarray:
        """Slope vectors ``(..., m, 2)``."""
        return self.slope_ref + np.einsum("cjn,...n->...jc", self.S, u)

    def angle(self, u: np.ndarray, ut: np.ndarray | None = None):
        """Slope angles ``(..., m)`` and, if `ut` is given, their rates."""
        r = self.slope(u)
        phi = np.arctan2(r[..., 1], r[..., 0])
        if ut is None:
            return phi
        rt = np.einsum("cjn,...n->...jc", self.S, ut)
        dphi = (r[..., 0] * rt[..., 1] - r[..., 1] * rt[..., 0]) / (r[..., 0] ** 2 + r[..., 1] ** 2)
        return phi, dphi


class ExudynModel:
    """An assembled Exudyn system of one or three ANCF links plus its bookkeeping.

    Built by :func:`build_linkage` or :func:`build_cantilever`; not meant to be constructed
    directly. Attributes: ``SC``, ``mbs``, ``cfg``, ``beams`` (link -> nodes, elements,
    coordinate indices), ``beta`` (stiffness-proportional damping coefficient, s),
    ``crank_angle`` (build angle, rad), ``locked``, ``n_coordinates`` (ODE2),
    ``n_constraints`` (algebraic equations), ``dof_names`` and ``actuator_loads``
    (per actuator: the two load numbers, first end then second end).
    """

    def __init__(self, cfg: Config, kind: str):
        self.cfg = cfg
        self.kind = kind
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        self.beams: dict[str, _Beam] = {}
        self.actuator_loads: list[tuple[int, int]] = []
        self.actuator_patches: tuple = ()
        self.beta = 0.0
        self.crank_angle = 0.0
        self.locked = True
        self.fourbar = FourBar.from_config(cfg)
        self._voltages = None  # callable(mbs, t) -> (n_act,) or None
        self._static_volts = None

    # --- assembly ----------------------------------------------------------------------
    def _finish(self, dof_points, dof_spec, dof_names):
        self.mbs.Assemble()
        for b in self.beams.values():
            b.ode2 = np.array([[self.mbs.GetNodeODE2Index(n) + c for c in range(4)]
                               for n in b.nodes])
        self.n_coordinates = int(self.mbs.systemData.ODE2Size())
        self.n_constraints = int(self.mbs.systemData.AEsize())
        ref = self.mbs.systemData.GetODE2Coordinates(exu.ConfigurationType.Reference)
        self.ref = np.asarray(ref, float)
        self.dof_names = list(dof_names)
        self.dof_probes = _Probes(self.beams, dof_points, self.n_coordinates, self.ref)
        self._dof_spec = dof_spec  # list of (probe index, component 0|1|2)
        self._spec_j = np.array([d[0] for d in dof_spec], int)
        self._spec_c = np.array([d[1] for d in dof_spec], int)
        patch_pts, self._patch_probe = [], {}
        for i, p in enumerate(self.cfg.patches):
            if p.link in self.beams:
                self._patch_probe[i] = len(patch_pts)
                patch_pts += [(p.link, p.start), (p.link, p.end)]
        self.patch_probes = _Probes(self.beams, patch_pts, self.n_coordinates, self.ref)
        mid = [("coupler", 0.5 * self.cfg.links.coupler.length)] if "coupler" in self.beams else []
        self.mid_probe = _Probes(self.beams, mid, self.n_coordinates, self.ref) if mid else None

    # --- rigid reference -----------------------------------------------------------------
    def rigid(self, link: str, stations, crank_angle, omega):
        """Rigid-body position ``(n, m, 2)``, velocity, link angle ``(n,)`` and rate.

        For the linkage: the rigid four-bar at crank angles `crank_angle` (n,) and crank
        speeds `omega` (n,) (velocities scale linearly with the crank speed). For a single
        beam: its fixed undeformed placement.
        """
        th = np.atleast_1d(np.asarray(crank_angle, float))
        om = np.broadcast_to(np.asarray(omega, float), th.shape)
        st = np.atleast_1d(np.asarray(stations, float))
        if self.kind != "linkage":
            b = self.beams[link]
            e = np.array([np.cos(b.angle), np.sin(b.angle)])
            pos = np.broadcast_to(b.origin + st[:, None] * e, (th.size, st.size, 2))
            return pos, np.zeros_like(pos), np.full(th.shape, b.angle), np.zeros(th.shape)
        pos = np.empty((th.size, st.size, 2))
        vel = np.empty_like(pos)
        for j, s in enumerate(st):
            pm = self.fourbar.point(link, s, th, 1.0)
            pos[:, j] = pm.position
            vel[:, j] = pm.velocity * om[:, None]
        lm = self.fourbar.links(th, 1.0)[link]
        return pos, vel, lm.angle, lm.omega * om

    # --- measurements ----------------------------------------------------------------------
    def rigid_points(self, points, crank_angle, omega):
        """Rigid-body motion of material points ``[(link, s), ...]`` (vectorised).

        Returns position and velocity ``(n, m, 2)`` and link angle and rate ``(n, m)`` at
        crank angles `crank_angle` ``(n,)`` and crank speeds `omega` ``(n,)``.
        """
        th = np.atleast_1d(np.asarray(crank_angle, float))
        om = np.broadcast_to(np.asarray(omega, float), th.shape)
        n, m = th.size, len(points)
        pos, vel = np.empty((n, m, 2)), np.empty((n, m, 2))
        ang, w = np.empty((n, m)), np.empty((n, m))
        if self.kind != "linkage":
            for j, (link, s) in enumerate(points):
                b = self.beams[link]
                pos[:, j] = b.origin + s * np.array([np.cos(b.angle), np.sin(b.angle)])
                vel[:, j] = 0.0
                ang[:, j], w[:, j] = b.angle, 0.0
            return pos, vel, ang, w
        lm = self.fourbar.links(th, 1.0)
        fb = self.fourbar
        for j, (link, s) in enumerate(points):
            a, wl = lm[link].angle, lm[link].omega
            e = np.stack([np.cos(a), np.sin(a)], axis=-1)
            ep = np.stack([-np.sin(a), np.cos(a)], axis=-1)
            if link == "crank":
                o, ov = 0.0, 0.0
            elif link == "coupler":
                a1 = lm["crank"].angle
                o = fb.r1 * np.stack([np.cos(a1), np.sin(a1)], axis=-1)
                ov = fb.r1 * np.stack([-np.sin(a1), np.cos(a1)], axis=-1)
            else:
                o, ov = np.array([fb.g, 0.0]), 0.0
            pos[:, j] = o + s * e
            vel[:, j] = (ov + s * wl[:, None] * ep) * om[:, None]
            ang[:, j], w[:, j] = a, wl * om
        return pos, vel, ang, w

    def native_state(self, u, ut, crank_angle, omega, rigid=None):
        """Elastic state in native DOF order: ``q, qdot`` of shape ``(n, n_dof)``.

        Translations: absolute position (velocity) minus the rigid-body one at the same crank
        angle; rotations: slope angle (rate) minus the rigid link angle (rate). `rigid` may
        pass a precomputed ``rigid_points(self.dof_probes.points, ...)``.
        """
        u = np.atleast_2d(u)
        ut = np.atleast_2d(ut)
        pr = self.dof_probes
        pos, vel = pr.position(u), pr.velocity(ut)
        phi, dphi = pr.angle(u, ut)
        n = u.shape[0]
        if rigid is None:
            rigid = self.rigid_points(pr.points, np.broadcast_to(crank_angle, (n,)),
                                      np.broadcast_to(omega, (n,)))
        rpos, rvel, rang, rom = rigid
        dq = np.concatenate([pos - rpos, _wrap(phi - rang)[..., None]], axis=-1)
        dqt = np.concatenate([vel - rvel, (dphi - rom)[..., None]], axis=-1)
        return dq[:, self._spec_j, self._spec_c], dqt[:, self._spec_j, self._spec_c]

    def native_mode_shape(self, v: np.ndarray) -> np.ndarray:
        """Linearised native DOF of an ODE2 perturbation `v` about the reference state."""
        pr = self.dof_probes
        dpos = pr.velocity(v[None])[0]
        r = pr.slope_ref
        ds = np.einsum("cjn,n->jc", pr.S, v)
        dphi = (r[:, 0] * ds[:, 1] - r[:, 1] * ds[:, 0]) / (r[:, 0] ** 2 + r[:, 1] ** 2)
        full = np.concatenate([dpos, dphi[:, None]], axis=-1)
        return np.array([full[j, c] for j, c in self._dof_spec])

    def coupler_midpoint(self, u, crank_angle, omega=0.0):
        """Elastic displacement ``(n, 2)`` of the coupler midpoint (absolute minus rigid)."""
        u = np.atleast_2d(u)
        pos = self.mid_probe.position(u)[:, 0]
        n = u.shape[0]
        rp, _v, _a, _w = self.rigid("coupler", [0.5 * self.cfg.links.coupler.length],
                                    np.broadcast_to(crank_angle, (n,)), np.zeros(n))
        return pos - rp[:, 0]

    def patch_end_motion(self, u, ut=None):
        """Slope angle (and rate) at both ends of every patch: arrays ``(n, n_patch_pts)``."""
        return self.patch_probes.angle(np.atleast_2d(u), None if ut is None else np.atleast_2d(ut))

    def sensor_voltages(self, u, crank_angle=0.0):
        """Sensor voltages ``(n, n_sensors)`` of the sensors on the model's links.

        Reverse poling: ``v_s = g_phi (phi(x2) - phi(x1))``; same poling:
        ``v_s = g_u (U(x2) - U(x1))`` with ``U`` the axial elastic displacement (see
        :func:`exudyn_model.piezo.sensor_gains`).
        """
        u = np.atleast_2d(u)
        n = u.shape[0]
        phi = self.patch_probes.angle(u)
        pos = self.patch_probes.position(u)
        out = []
        for i, p in enumerate(self.cfg.patches):
            if p.kind != "sensor" or i not in self._patch_probe:
                continue
            j = self._patch_probe[i]
            g = sensor_gains(self.cfg, p)
            if p.poling == "reverse":
                out.append(g * _wrap(phi[:, j + 1] - phi[:, j]))
            else:
                rp, _v, ang, _w = self.rigid(p.link, [p.start, p.end],
                                             np.broadcast_to(crank_angle, (n,)), np.zeros(n))
                e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
                U = np.einsum("njc,nc->nj", pos[:, j:j + 2] - rp, e)
                out.append(g * (U[:, 1] - U[:, 0]))
        return np.stack(out, axis=-1) if out else np.zeros((n, 0))

    def drive(self, t: float):
        """Crank angle and speed of the drive at time `t` (constant when locked)."""
        return self._drive(t)

    def _drive(self, t):
        return self.crank_angle, 0.0


def _actuator_loads(model: ExudynModel, link_filter, volts, voltage_function):
    """Add the couple pairs of every actuator on the model's links."""
    cfg, mbs = model.cfg, model.mbs
    acts = [p for p in cfg.actuators if p.link in model.beams and p.link in link_filter]
    model.actuator_patches = tuple(acts)
    if volts is not None:
        volts = np.asarray(volts, float)
        if volts.shape != (len(acts),):
            raise InputError(f"actuator voltages: expected shape ({len(acts)},), got {volts.shape}")
    for a, p in enumerate(acts):
        mesh = model.beams[p.link].mesh
        i = [k for k, q in enumerate(cfg.patches) if q is p or q == p][0]
        n1, n2 = mesh.patch_nodes[i]
        nodes = model.beams[p.link].nodes
        kM = actuator_moment_per_volt(cfg, p)
        pair = []
        for node, sign in ((nodes[n1], -1.0), (nodes[n2], +1.0)):
            mk = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=node))
            if voltage_function is not None:
                def uf(mbs_, t, load, a=a, sign=sign, kM=kM):
                    return [0.0, 0.0, sign * kM * voltage_function(mbs_, t)[a]]
                pair.append(mbs.AddLoad(eii.LoadTorqueVector(
                    markerNumber=mk, loadVectorUserFunction=uf)))
            else:
                v = 0.0 if volts is None else volts[a]
                pair.append(mbs.AddLoad(eii.LoadTorqueVector(
                    markerNumber=mk, loadVector=[0.0, 0.0, sign * kM * v])))
        model.actuator_loads.append(tuple(pair))


def _coordinate_fix(mbs, ground_marker, node, coordinate, offset_function=None):
    mk = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=node, coordinate=coordinate))
    if offset_function is None:
        return mbs.AddObject(eii.CoordinateConstraint(markerNumbers=[ground_marker, mk]))
    return mbs.AddObject(eii.CoordinateConstraint(
        markerNumbers=[ground_marker, mk], offsetUserFunction=offset_function))


def _speed_profile(omega: float, ramp: float | None):
    """Crank angle increment and speed ``(dtheta(t), omega(t))`` for a constant speed or a
    smooth start ``omega(t) = omega (1 - cos(pi t / ramp)) / 2`` for ``t < ramp``."""
    if ramp is None or ramp <= 0.0:
        return lambda t: (omega * t, omega)

    def prof(t):
        if t >= ramp:
            return omega * (t - 0.5 * ramp), omega
        x = np.pi * t / ramp
        return 0.5 * omega * (t - ramp * np.sin(x) / np.pi), 0.5 * omega * (1.0 - np.cos(x))
    return prof


def build_linkage(cfg: Config, mesh="paper", crank_angle: float = 0.0, locked: bool = False,
                  *, beta: float = 0.0, crank_speed: float | None = None,
                  ramp: float | None = None, actuator_volts=None,
                  voltage_function=None) -> ExudynModel:
    """Build and assemble the flexible four-bar as an Exudyn ANCF model.

    Parameters
    ----------
    cfg : Config
        The parameter set.
    mesh : "paper" or int
        ``"paper"``: the paper's element counts (crank 2, coupler 4, follower 4); an integer:
        that many equal elements on every link. Nodes at the patch ends are always added.
    crank_angle : float
        Crank angle (rad) of the reference (undeformed, rigid) configuration.
    locked : bool
        True: the crank is held at `crank_angle` (frozen linkage). False: the crank is driven
        at `crank_speed` (default ``cfg.operation.crank_speed``), optionally with a smooth
        start of duration `ramp` (s); the initial velocities are then the rigid-body ones at
        the initial speed (zero with a ramp).
    beta : float
        Stiffness-proportional damping coefficient (s): element damping ``beta EI``,
        ``beta EA``.
    crank_speed : float, optional
        Crank speed, rad/s.
    ramp : float, optional
        Duration of the smooth speed ramp from rest, s.
    actuator_volts : array_like, optional
        Constant actuator voltages ``(n_actuators,)`` in ``cfg.actuators`` order.
    voltage_function : callable, optional
        ``voltage_function(mbs, t) -> (n_actuators,)`` evaluated inside the loads' user
        functions (closed loop). Excludes `actuator_volts`.

    Returns
    -------
    ExudynModel
    """
    if actuator_volts is not None and voltage_function is not None:
        raise InputError("give either actuator_volts or voltage_function, not both")
    counts = elements_per_link(cfg, mesh)
    model = ExudynModel(cfg, "linkage")
    model.beta = float(beta)
    model.crank_angle = float(crank_angle)
    model.locked = bool(locked)
    mbs, fb = model.mbs, model.fourbar
    omega = float(cfg.operation.crank_speed if crank_speed is None else crank_speed)
    lm = fb.links(crank_angle, 1.0)
    for link in LINK_NAMES:
        o = fb.origin(link, crank_angle, 1.0).position[0]
        model.beams[link] = _add_beam(mbs, link_mesh(cfg, link, counts[link]), o,
                                      float(lm[link].angle[0]), model.beta)
    cr, co, fo = (model.beams[n] for n in LINK_NAMES)

    ground_node = mbs.AddNode(eii.NodePointGround())
    mg = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=ground_node, coordinate=0))
    ground = mbs.AddObject(eii.ObjectGround())

    # crank held at O; slope vector prescribed (drive)
    O = cr.nodes[0]
    _coordinate_fix(mbs, mg, O, 0)
    _coordinate_fix(mbs, mg, O, 1)
    th0 = model.crank_angle
    if locked:
        model._drive = lambda t: (th0, 0.0)
    else:
        prof = _speed_profile(omega, ramp)
        model._drive = lambda t: (th0 + prof(t)[0], prof(t)[1])
    c0, s0 = np.cos(th0), np.sin(th0)
    # CoordinateConstraint: factor1 * q_m1 - q_m0 - offset = 0, with q_m0 = ground (0)
    _coordinate_fix(mbs, mg, O, 2, lambda mbs_, t, i, off: np.cos(model._drive(t)[0]) - c0)
    _coordinate_fix(mbs, mg, O, 3, lambda mbs_, t, i, off: np.sin(model._drive(t)[0]) - s0)

    def pos_marker(node):
        return mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=node))

    for a, b in ((cr.nodes[-1], co.nodes[0]), (co.nodes[-1], fo.nodes[-1])):
        mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[pos_marker(a), pos_marker(b)]))
    mC = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=ground,
                                              localPosition=[fb.g, 0.0, 0.0]))
    mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[mC, pos_marker(fo.nodes[0])]))
    for node, m in ((cr.nodes[-1], cfg.joint_masses.A_kg), (co.nodes[-1], cfg.joint_masses.B_kg)):
        if m > 0.0:
            mbs.AddObject(eii.ObjectMassPoint2D(mass=m, nodeNumber=node))

    _actuator_loads(model, LINK_NAMES, actuator_volts, voltage_function)

    if not locked and ramp is None:
        # rigid-body velocities at t = 0 on every node (positions are the rigid ones)
        for link, b in model.beams.items():
            _p, v, ang, w = model.rigid(link, b.mesh.stations, [th0], [omega])
            for k, node in enumerate(b.nodes):
                sv = w[0] * np.array([-np.sin(ang[0]), np.cos(ang[0])])
                mbs.SetNodeParameter(node, "initialVelocities",
                                     [v[0, k, 0], v[0, k, 1], sv[0], sv[1]])

    nodes = native_nodes(cfg)
    points = [(link, s) for link, _kind, _k, s in nodes]
    names = native_dof_names(cfg)
    # name -> (probe, component); a joint's X, Y are read at its first occurrence
    lookup = {}
    for j, (link, _kind, k, _s) in enumerate(nodes):
        label = _translation_label(cfg, link, k) or f"{link}.n{k}"
        for comp, tag in ((0, "X"), (1, "Y")):
            lookup.setdefault(f"{label}.{tag}", (j, comp))
        lookup[f"{link}.n{k}.phi"] = (j, 2)
    spec = [lookup[nm] for nm in names]
    model._finish(points, spec, names)
    return model


def build_cantilever(cfg: Config, link: str, n_elements: int, *, beta: float = 0.0,
                     actuator_volts=None, voltage_function=None,
                     with_patches: bool = True, dof_stations=None) -> ExudynModel:
    """One link of `cfg` as a cantilever along +X, clamped at its first node, free at the end.

    The clamp fixes ``x, y`` and the slope vector of the first node, exactly like the
    crank's hold at O. Used for verification against analytic beam results and for the
    closed-loop damping test. The model's DOF (``dof_names``) are ``<link>.n<k>.X/Y/phi``
    at the link's paper-mesh nodes ``k >= 1`` or, if `dof_stations` is given, at those
    stations (``k`` = 0, 1, ... in the order given).

    Parameters
    ----------
    cfg : Config
        The parameter set.
    link : str
        Which link (its section and its patches).
    n_elements : int
        Equal elements before the patch-end nodes are inserted.
    beta : float
        Stiffness-proportional damping coefficient, s.
    actuator_volts, voltage_function
        As for :func:`build_linkage`, for the actuators on this link.
    with_patches : bool
        False: a bare beam (no patch nodes, sections or actuators).
    dof_stations : sequence of float, optional
        Stations (m) at which the DOF are measured.
    """
    if link not in LINK_NAMES:
        raise InputError(f"link: must be one of {LINK_NAMES} (got {link!r})")
    use = cfg if with_patches else _without_patches(cfg)
    model = ExudynModel(use, "beam")
    model.beta = float(beta)
    mesh = link_mesh(use, link, elements_per_link(use, n_elements)[link])
    model.beams[link] = _add_beam(model.mbs, mesh, [0.0, 0.0], 0.0, model.beta)
    mbs = model.mbs
    gn = mbs.AddNode(eii.NodePointGround())
    mg = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=gn, coordinate=0))
    for c in range(4):
        _coordinate_fix(mbs, mg, model.beams[link].nodes[0], c)
    _actuator_loads(model, (link,), actuator_volts, voltage_function)
    if dof_stations is None:
        E = use.links[link].elements
        st = np.linspace(0.0, use.links[link].length, E + 1)[1:]
        first = 1
    else:
        st = np.asarray(dof_stations, float)
        first = 0
    points = [(link, float(s)) for s in st]
    names, spec = [], []
    for j in range(len(points)):
        for comp, tag in ((0, "X"), (1, "Y"), (2, "phi")):
            names.append(f"{link}.n{j + first}.{tag}")
            spec.append((j, comp))
    model._finish(points, spec, names)
    return model


def build_beam(length: float, section: Section, n_elements: int, supports: str,
               beta: float = 0.0) -> ExudynModel:
    """A uniform ANCF beam along +X for analytic checks (no patches, no config).

    Parameters
    ----------
    length : float
        Beam length, m.
    section : Section
        Its section (``rhoA``, ``EA``, ``EI``; ``rhoI`` is not represented by the cable).
    n_elements : int
        Number of equal elements.
    supports : {"clamped-free", "pinned-pinned"}
        ``clamped-free``: position and slope vector fixed at x = 0. ``pinned-pinned``:
        position fixed at x = 0 and the transverse position fixed at x = L.
    beta : float
        Stiffness-proportional damping coefficient, s.
    """
    if supports not in ("clamped-free", "pinned-pinned"):
        raise InputError(f"supports: must be 'clamped-free' or 'pinned-pinned' (got {supports!r})")
    if n_elements < 1 or length <= 0:
        raise InputError("build_beam: need length > 0 and n_elements >= 1")
    from native_model.parameters import load_config
    model = ExudynModel(load_config(), "beam")
    stations = np.linspace(0.0, length, n_elements + 1)
    mesh = LinkMesh("beam", length, stations, tuple([section] * n_elements), {})
    model.beams["beam"] = _add_beam(model.mbs, mesh, [0.0, 0.0], 0.0, beta)
    mbs, nodes = model.mbs, model.beams["beam"].nodes
    gn = mbs.AddNode(eii.NodePointGround())
    mg = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=gn, coordinate=0))
    fixes = [(nodes[0], c) for c in range(4)] if supports == "clamped-free" else \
        [(nodes[0], 0), (nodes[0], 1), (nodes[-1], 1)]
    for node, c in fixes:
        _coordinate_fix(mbs, mg, node, c)
    model.mbs.Assemble()
    model.n_coordinates = int(mbs.systemData.ODE2Size())
    model.n_constraints = int(mbs.systemData.AEsize())
    for b in model.beams.values():
        b.ode2 = np.array([[mbs.GetNodeODE2Index(n) + c for c in range(4)] for n in b.nodes])
    return model


def _without_patches(cfg: Config) -> Config:
    data = cfg.model_dump()
    data["patches"] = ()
    return type(cfg).model_validate(data)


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
                    tolerance: float, load_jacobian: int = 0) -> exu.SimulationSettings:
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
    ti.computeLoadsJacobian = load_jacobian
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
