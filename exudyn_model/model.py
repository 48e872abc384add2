"""The assembled Exudyn model as an immutable record (built by :mod:`exudyn_model.build`).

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
  ``M = e31 b (h_beam + h_act) V`` (counter-clockwise positive), acting on the slope angle
  ``atan2(y', x')`` of the patch-end nodes (:mod:`exudyn_model.feedback`).

The reference configuration of the nodes is the rigid linkage at the build crank angle, so
the ODE2 coordinates are displacements from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exudyn_model.measure import NativeStateMap, Probes, RigidMotion
from exudyn_model.mesh import LinkMesh
from native_model.kinematics import FourBar
from native_model.parameters import Config


@dataclass(frozen=True)
class Beam:
    """One link's nodes, elements and coordinate indices inside an assembled Exudyn system.

    Attributes
    ----------
    mesh : LinkMesh
        Stations and sections.
    origin : numpy.ndarray
        ``(2,)`` position of the first node in the reference configuration, m.
    angle : float
        Reference angle of the link, rad.
    nodes, elements : tuple of int
        Exudyn node and object numbers.
    ode2 : numpy.ndarray
        ``(n_nodes, 4)`` global ODE2 indices of the nodes' coordinates.
    """

    mesh: LinkMesh
    origin: np.ndarray
    angle: float
    nodes: tuple
    elements: tuple
    ode2: np.ndarray


@dataclass(frozen=True)
class CrankDrive:
    """Crank angle and speed against time: constant speed, a smooth start, or locked.

    ``omega(t) = omega (1 - cos(pi t / ramp)) / 2`` for ``t < ramp`` (a start from rest),
    ``omega`` afterwards; ``omega = 0`` holds the crank at `angle0` (frozen linkage).
    """

    angle0: float
    omega: float
    ramp: float | None = None

    def __call__(self, t: float) -> tuple[float, float]:
        """Crank angle (rad, unwrapped) and speed (rad/s) at time `t`."""
        w, r = self.omega, self.ramp
        if r is None or r <= 0.0:
            return self.angle0 + w * t, w
        if t >= r:
            return self.angle0 + w * (t - 0.5 * r), w
        x = math.pi * t / r
        return self.angle0 + 0.5 * w * (t - r * math.sin(x) / math.pi), 0.5 * w * (1.0 - math.cos(x))


@dataclass(frozen=True)
class ExudynModel:
    """An assembled Exudyn system of one or three ANCF links and its measurement operators.

    Built by :func:`~exudyn_model.build.build_linkage`, :func:`~exudyn_model.build.build_cantilever`
    or :func:`~exudyn_model.build.build_beam`; never changed afterwards (the Exudyn system
    ``mbs`` itself carries the solver state).

    Attributes
    ----------
    cfg : Config
        The parameter set.
    SC, mbs
        Exudyn system container and system.
    beams : dict
        Link name -> :class:`Beam`.
    drive : CrankDrive
        Crank motion (locked for single beams).
    fourbar : FourBar or None
        The rigid linkage (None for single beams).
    beta : float
        Stiffness-proportional damping coefficient, s.
    n_coordinates, n_constraints : int
        ODE2 coordinates and algebraic equations.
    ref : numpy.ndarray
        ``(n_coordinates,)`` reference coordinates.
    dof_names : tuple of str
        Native DOF names (empty for :func:`~exudyn_model.build.build_beam`).
    dof_probes : Probes or None
        The points the native DOF are measured at.
    dof_map : NativeStateMap or None
        The native-state map.
    patch_probes : Probes or None
        Both ends of every patch on the model's links.
    patch_probe_index : dict
        Index of a patch in ``cfg.patches`` -> row of its first end in `patch_probes`.
    mid_probe : Probes or None
        The coupler midpoint (linkage only).
    actuator_patches : tuple
        The actuators on the model's links, ``cfg.actuators`` order.
    feedback : FeedbackLoop or None
        The actuator voltages' loop (:mod:`exudyn_model.feedback`), if any.
    """

    cfg: Config
    SC: object
    mbs: object
    beams: dict
    drive: CrankDrive
    fourbar: FourBar | None
    beta: float
    n_coordinates: int
    n_constraints: int
    ref: np.ndarray
    dof_names: tuple
    dof_probes: Probes | None
    dof_map: NativeStateMap | None
    patch_probes: Probes | None
    patch_probe_index: dict
    mid_probe: Probes | None
    actuator_patches: tuple
    feedback: object | None

    def rigid(self, points) -> RigidMotion:
        """The rigid-body motion of material points ``[(link, s), ...]`` of this model."""
        placements = {k: (b.origin, b.angle) for k, b in self.beams.items()}
        return RigidMotion(tuple(points), self.fourbar, placements)
