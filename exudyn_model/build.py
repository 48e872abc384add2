"""Build and assemble the flexible four-bar (and single test beams) as Exudyn ANCF models.

Each builder adds the nodes, elements, constraints and masses, assembles the system, derives
the measurement operators (:mod:`exudyn_model.measure`) and, when voltages are given, adds
the actuator couples with their feedback law (:mod:`exudyn_model.feedback`); it returns the
immutable :class:`~exudyn_model.model.ExudynModel`. The modelling choices are listed in
:mod:`exudyn_model.model`.
"""

from __future__ import annotations

import math

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np

from exudyn_model.feedback import (
    ActuatorCouples,
    FeedbackLoop,
    PeriodicStateFeedback,
    add_feedback_object,
)
from exudyn_model.measure import RigidMotion, native_state_map, probes
from exudyn_model.mesh import (
    LinkMesh,
    _translation_label,
    elements_per_link,
    link_mesh,
    native_dof_names,
    native_nodes,
    patch_index,
)
from exudyn_model.model import Beam, CrankDrive, ExudynModel
from exudyn_model.piezo import actuator_moment_per_volt
from native_model.errors import InputError
from native_model.kinematics import FourBar
from native_model.parameters import LINK_NAMES, Config, Section


def _add_beam(mbs, mesh: LinkMesh, origin, angle: float, beta: float):
    """Nodes and elements of one link; returns ``(mesh, origin, angle, nodes, elements)``."""
    e = np.array([np.cos(angle), np.sin(angle)])
    origin = np.asarray(origin, float)
    nodes, elements = [], []
    for s in mesh.stations:
        p = origin + s * e
        nodes.append(mbs.AddNode(eii.NodePoint2DSlope1(referenceCoordinates=[p[0], p[1], e[0], e[1]])))
    for k, sec in enumerate(mesh.sections):
        h = mesh.stations[k + 1] - mesh.stations[k]
        elements.append(mbs.AddObject(eii.ObjectANCFCable2D(
            length=h, massPerLength=sec.rhoA, bendingStiffness=sec.EI,
            axialStiffness=sec.EA, bendingDamping=beta * sec.EI,
            axialDamping=beta * sec.EA, nodeNumbers=[nodes[k], nodes[k + 1]])))
    return mesh, origin, float(angle), tuple(nodes), tuple(elements)


def _coordinate_fix(mbs, ground_marker, node, coordinate, offset_function=None):
    mk = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=node, coordinate=coordinate))
    if offset_function is None:
        return mbs.AddObject(eii.CoordinateConstraint(markerNumbers=[ground_marker, mk]))
    return mbs.AddObject(eii.CoordinateConstraint(
        markerNumbers=[ground_marker, mk], offsetUserFunction=offset_function))


def _ground_marker(mbs):
    gn = mbs.AddNode(eii.NodePointGround())
    return mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=gn, coordinate=0))


def _assembled_beams(mbs, parts: dict) -> dict:
    return {link: Beam(*p, np.array([[mbs.GetNodeODE2Index(n) + c for c in range(4)] for n in p[3]]))
            for link, p in parts.items()}


def _voltage_law(n_actuators: int, n_dof: int, actuator_volts, feedback):
    """The feedback law of the builders' voltage arguments (None without voltages)."""
    if actuator_volts is not None and feedback is not None:
        raise InputError("give either actuator_volts or feedback, not both")
    if actuator_volts is not None:
        v = np.asarray(actuator_volts, float)
        if v.shape != (n_actuators,):
            raise InputError(f"actuator voltages: expected shape ({n_actuators},), got {v.shape}")
        return PeriodicStateFeedback(np.zeros((1, n_actuators, 2 * n_dof)), v[None])
    if feedback is not None:
        if feedback.n_actuators != n_actuators:
            raise InputError(f"feedback: {feedback.n_actuators} voltages for {n_actuators} actuators")
        n_state = getattr(feedback, "n_state", 2 * n_dof)
        if n_state != 2 * n_dof:
            raise InputError(f"feedback gains act on {n_state} states; the native state has {2 * n_dof}")
    return feedback


def _feedback_loop(mbs, cfg: Config, beams: dict, ref, state_map, drive, acts, law, jacobian):
    """Add the actuator couples' object driven by `law`; return its :class:`FeedbackLoop`."""
    act_nodes = []
    for a, p in enumerate(acts):
        n1, n2 = beams[p.link].mesh.patch_nodes[patch_index(cfg, p)]
        nodes = beams[p.link].nodes
        act_nodes += [(nodes[n1], beams[p.link].ode2[n1], a, -1.0, actuator_moment_per_volt(cfg, p)),
                      (nodes[n2], beams[p.link].ode2[n2], a, +1.0, actuator_moment_per_volt(cfg, p))]
    read = set(state_map.cols.tolist())
    chosen = {act[0]: act[1] for act in act_nodes}
    for b in beams.values():
        for node, row in zip(b.nodes, b.ode2):
            if read.intersection(row.tolist()):
                chosen[node] = row
    order = sorted(chosen, key=lambda n: chosen[n][0])
    cols = np.concatenate([chosen[n] for n in order])
    local = {int(c): i for i, c in enumerate(cols)}
    couples = ActuatorCouples(
        actuator=np.array([e[2] for e in act_nodes], int), sign=np.array([e[3] for e in act_nodes]),
        moment_per_volt=np.array([e[4] for e in act_nodes]),
        ix=np.array([local[int(e[1][2])] for e in act_nodes], int),
        iy=np.array([local[int(e[1][3])] for e in act_nodes], int),
        ref_x=np.array([ref[e[1][2]] for e in act_nodes]), ref_y=np.array([ref[e[1][3]] for e in act_nodes]))
    loop = FeedbackLoop(law, state_map, drive, cols, couples, jacobian)
    add_feedback_object(mbs, order, loop)
    return loop


def _finish(cfg: Config, SC, mbs, parts: dict, drive: CrankDrive, fourbar, beta: float,
            dof_points, dof_spec, dof_names, actuator_volts, feedback, feedback_jacobian) -> ExudynModel:
    """Assemble; derive the probes, the native-state map and the voltages' loop."""
    mbs.Assemble()
    beams = _assembled_beams(mbs, parts)
    n = int(mbs.systemData.ODE2Size())
    ref = np.asarray(mbs.systemData.GetODE2Coordinates(exu.ConfigurationType.Reference), float)
    placements = {k: (b.origin, b.angle) for k, b in beams.items()}
    dof = probes(beams, dof_points, n, ref)
    state_map = native_state_map(dof, [d[0] for d in dof_spec], [d[1] for d in dof_spec],
                                 RigidMotion(dof.points, fourbar, placements))
    patch_pts, patch_probe_index = [], {}
    for i, p in enumerate(cfg.patches):
        if p.link in beams:
            patch_probe_index[i] = len(patch_pts)
            patch_pts += [(p.link, p.start), (p.link, p.end)]
    mid = probes(beams, [("coupler", 0.5 * cfg.links.coupler.length)], n, ref) if "coupler" in beams and \
        fourbar is not None else None
    acts = tuple(p for p in cfg.actuators if p.link in beams)
    law = _voltage_law(len(acts), len(dof_names), actuator_volts, feedback)
    loop = None
    if law is not None:
        loop = _feedback_loop(mbs, cfg, beams, ref, state_map, drive, acts, law, feedback_jacobian)
        mbs.Assemble()
    return ExudynModel(cfg, SC, mbs, beams, drive, fourbar, float(beta), n, int(mbs.systemData.AEsize()),
                       ref, tuple(dof_names), dof, state_map, probes(beams, patch_pts, n, ref),
                       patch_probe_index, mid, acts, loop)


def build_linkage(cfg: Config, mesh="paper", crank_angle: float = 0.0, locked: bool = False,
                  *, beta: float = 0.0, crank_speed: float | None = None,
                  ramp: float | None = None, actuator_volts=None, feedback=None,
                  feedback_jacobian: bool = True) -> ExudynModel:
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
    feedback : FeedbackLaw, optional
        Voltages from the native state, evaluated inside Newton's iterations
        (:mod:`exudyn_model.feedback`). Excludes `actuator_volts`.
    feedback_jacobian : bool
        False: leave the feedback's Jacobian out of Newton (see :class:`FeedbackLoop`).

    Returns
    -------
    ExudynModel
    """
    counts = elements_per_link(cfg, mesh)
    fb = FourBar.from_config(cfg)
    omega = float(cfg.operation.crank_speed if crank_speed is None else crank_speed)
    th0 = float(crank_angle)
    drive = CrankDrive(th0, 0.0) if locked else CrankDrive(th0, omega, ramp)
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    lm = fb.links(th0, 1.0)
    parts = {link: _add_beam(mbs, link_mesh(cfg, link, counts[link]), fb.origin(link, th0, 1.0).position[0],
                             float(lm[link].angle[0]), beta) for link in LINK_NAMES}
    cr, co, fo = (parts[n][3] for n in LINK_NAMES)

    mg = _ground_marker(mbs)
    ground = mbs.AddObject(eii.ObjectGround())
    # crank held at O; slope vector prescribed (drive)
    _coordinate_fix(mbs, mg, cr[0], 0)
    _coordinate_fix(mbs, mg, cr[0], 1)
    c0, s0 = np.cos(th0), np.sin(th0)
    # CoordinateConstraint: factor1 * q_m1 - q_m0 - offset = 0, with q_m0 = ground (0)
    _coordinate_fix(mbs, mg, cr[0], 2, lambda mbs_, t, i, off: math.cos(drive(t)[0]) - c0)
    _coordinate_fix(mbs, mg, cr[0], 3, lambda mbs_, t, i, off: math.sin(drive(t)[0]) - s0)

    def pos_marker(node):
        return mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=node))

    for a, b in ((cr[-1], co[0]), (co[-1], fo[-1])):
        mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[pos_marker(a), pos_marker(b)]))
    mC = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=ground, localPosition=[fb.g, 0.0, 0.0]))
    mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[mC, pos_marker(fo[0])]))
    for node, m in ((cr[-1], cfg.joint_masses.A_kg), (co[-1], cfg.joint_masses.B_kg)):
        if m > 0.0:
            mbs.AddObject(eii.ObjectMassPoint2D(mass=m, nodeNumber=node))

    if not locked and ramp is None:
        # rigid-body velocities at t = 0 on every node (positions are the rigid ones)
        for link, (lmesh, _o, _a, nodes, _e) in parts.items():
            rigid = RigidMotion(tuple((link, s) for s in lmesh.stations), fb, {})
            _p, v, ang, w = rigid.at([th0], [omega])
            for k, node in enumerate(nodes):
                sv = w[0, k] * np.array([-np.sin(ang[0, k]), np.cos(ang[0, k])])
                mbs.SetNodeParameter(node, "initialVelocities", [v[0, k, 0], v[0, k, 1], sv[0], sv[1]])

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
    return _finish(cfg, SC, mbs, parts, drive, fb, beta, points, spec, names, actuator_volts, feedback,
                   feedback_jacobian)


def build_cantilever(cfg: Config, link: str, n_elements: int, *, beta: float = 0.0,
                     actuator_volts=None, feedback=None, feedback_jacobian: bool = True,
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
    actuator_volts, feedback, feedback_jacobian
        As for :func:`build_linkage`, for the actuators on this link.
    with_patches : bool
        False: a bare beam (no patch nodes, sections or actuators).
    dof_stations : sequence of float, optional
        Stations (m) at which the DOF are measured.
    """
    if link not in LINK_NAMES:
        raise InputError(f"link: must be one of {LINK_NAMES} (got {link!r})")
    use = cfg if with_patches else _without_patches(cfg)
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    mesh = link_mesh(use, link, elements_per_link(use, n_elements)[link])
    parts = {link: _add_beam(mbs, mesh, [0.0, 0.0], 0.0, beta)}
    mg = _ground_marker(mbs)
    for c in range(4):
        _coordinate_fix(mbs, mg, parts[link][3][0], c)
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
    return _finish(use, SC, mbs, parts, CrankDrive(0.0, 0.0), None, beta, points, spec, names,
                   actuator_volts, feedback, feedback_jacobian)


def build_beam(length: float, section: Section, n_elements: int, supports: str,
               beta: float = 0.0) -> ExudynModel:
    """A uniform ANCF beam along +X for analytic checks (no patches, no native DOF).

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
    cfg = load_config()
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    mesh = LinkMesh("beam", length, np.linspace(0.0, length, n_elements + 1), tuple([section] * n_elements), {})
    parts = {"beam": _add_beam(mbs, mesh, [0.0, 0.0], 0.0, beta)}
    nodes = parts["beam"][3]
    mg = _ground_marker(mbs)
    fixes = [(nodes[0], c) for c in range(4)] if supports == "clamped-free" else \
        [(nodes[0], 0), (nodes[0], 1), (nodes[-1], 1)]
    for node, c in fixes:
        _coordinate_fix(mbs, mg, node, c)
    return _finish(cfg, SC, mbs, parts, CrankDrive(0.0, 0.0), None, beta, [], [], [], None, None, True)


def _without_patches(cfg: Config) -> Config:
    data = cfg.model_dump()
    data["patches"] = ()
    return type(cfg).model_validate(data)
