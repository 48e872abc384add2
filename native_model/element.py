"""Runtime KED beam-piezo element: constants once per mesh, motion-dependent matrices per state.

The element equation (13) of the paper in the element (local, moving) frame is

    Mbar dd(delta) + Cbar d(delta) + Kbar delta = Pbar - d_a^T v_a,        v_s = d_s delta,

with, for a rigid frame motion ``(theta, dtheta, ddtheta, ddX0, ddY0)``,

* ``Mbar = M``
* ``Cbar = 2 dtheta G``
* ``Kbar = K - dtheta**2 M_spin + ddtheta G``
* ``Pbar = -a_x P_x - a_y P_y + dtheta**2 P_cf - ddtheta P_tan``, where
  ``a_x = ddX0 cos(theta) + ddY0 sin(theta)`` and ``a_y = -ddX0 sin(theta) + ddY0 cos(theta)``
  are the acceleration of the frame origin resolved in the element frame.

These are Appendix A of the paper with the corrections of ``paper/ERRATA.md``:
``M = sum(M1 + M2) + M_c + M_I``, ``M_spin = sum(M1 + M2) + M_c``, ``G = sum(b) + b_c``,
``K = sum(K)``, and ``-ddX0 B2 - ddY0 B1 = -a_x P_x - a_y P_y`` with ``P_x = B2(0)``,
``P_y = B1(0)`` (plus ``B3(0)``, ``B4(0)`` of the end masses), ``P_cf = sum(D1) + D5``,
``P_tan = sum(D2 + D3) + D4``. The constants come from the generated NumPy module
:mod:`native_model._generated.element_terms` (``flexlink codegen``), checked in the tests
against a Lagrangian derivation from the paper's energies. CasADi is not imported here.

Conventions
-----------
Nodal DOF order ``(u1, v1, phi1, u2, v2, phi2)`` in the element frame; ``x`` measured
from the first node, in metres; SI units throughout. A *segment* is a uniform section
part over ``[x1, x2]``: the bare beam ``[0, L]`` is one, each piezo layer pair over its span
another (energies are linear in the section properties, so segments superpose). The
``EA``, ``EI`` of a sensor pair's segment must already contain the eq. (4c) stiffening
``e31**2/(xi33T - d31**2 E)`` (``native_model.parameters.patch_section`` does this); the
element does not add it again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model._generated import element_terms as _terms

POLINGS = ("reverse", "same")


@dataclass(frozen=True)
class Segment:
    """Uniform section part over ``[x1, x2]`` of an element (local coordinate, metres).

    Attributes
    ----------
    x1, x2 : float
        Span, ``0 <= x1 < x2 <= L``.
    rhoA, rhoI : float
        Mass per length (kg/m) and rotary inertia per length (kg m) about the beam mid-plane.
    EA, EI : float
        Axial (N) and bending (N m^2) stiffness, modulus convention already applied.
    """

    x1: float
    x2: float
    rhoA: float
    rhoI: float
    EA: float
    EI: float


@dataclass(frozen=True)
class EndMasses:
    """Concentrated masses (kg) and rotary inertias (kg m^2) at the element's two nodes."""

    m_left: float = 0.0
    m_right: float = 0.0
    I_left: float = 0.0
    I_right: float = 0.0


@dataclass(frozen=True)
class PiezoCoupling:
    """One actuator or sensor patch's portion ``[x1, x2]`` inside this element.

    Attributes
    ----------
    x1, x2 : float
        Span of the portion in element coordinates (m).
    e31 : float
        Stress/charge coefficient (C/m^2).
    area : float
        Cross-section area of both layers (m^2).
    thickness : float
        Thickness of one layer (m).
    y_inner, y_outer : float
        Inner and outer face of the upper layer from the beam mid-plane (m).
    poling : {"reverse", "same"}
        ``"reverse"``: layers poled oppositely (bending); ``"same"``: axial.
    patch_length : float
        Sensors: total patch length ``L_s`` (for the capacitance). Actuators: unused.
    permittivity : float
        Sensors: ``xi33T - d31**2 E`` (F/m). Actuators: ``xi33T`` (for ``G_a``).

    Notes
    -----
    Sign conventions: for a reverse-poled actuator a positive voltage puts the upper layer
    in the poling sense that expands it (``d_a = -(e31 A/h) (y1 + y2)/2 int phi''``); a
    reverse-poled sensor pair reads its layers in parallel with their poling signs, so its
    output is the upper layer's bending voltage, positive for tension in the upper layer
    (``d_s = -(e31 h/(xi' L_s)) (y1 + y2)/2 int phi''``). The paper's printed ``d_s`` has the
    opposite sign (``paper/ERRATA.md``).
    """

    x1: float
    x2: float
    e31: float
    area: float
    thickness: float
    y_inner: float
    y_outer: float
    poling: str
    patch_length: float = 0.0
    permittivity: float = 0.0


@dataclass(frozen=True)
class ElementConstants:
    """Everything of one element independent of the rigid motion (evaluated once per mesh).

    Attributes
    ----------
    L : float
        Element length (m).
    M : numpy.ndarray, shape (6, 6)
        Mass matrix ``Mbar`` (symmetric positive definite).
    M_spin : numpy.ndarray, shape (6, 6)
        Matrix multiplying ``-dtheta**2`` in ``Kbar`` (``M`` without the end rotary inertias).
    G : numpy.ndarray, shape (6, 6)
        Skew gyroscopic matrix: ``Cbar = 2 dtheta G``; ``Kbar`` contains ``ddtheta G``.
    K : numpy.ndarray, shape (6, 6)
        Structural stiffness (beam and layers, sensor stiffening included via the segments).
    P_x, P_y : numpy.ndarray, shape (6,)
        Load per unit frame-origin acceleration along local x and y (``Pbar = -a_x P_x - ...``).
    P_cf : numpy.ndarray, shape (6,)
        Centrifugal load per unit ``dtheta**2``.
    P_tan : numpy.ndarray, shape (6,)
        Load per unit ``-ddtheta``.
    d_a : numpy.ndarray, shape (n_a, 6)
        Actuator matrix of eq. (13)/(14).
    d_s : numpy.ndarray, shape (n_s, 6)
        Sensor output matrix of eq. (15).
    G_a : numpy.ndarray, shape (n_a,)
        Diagonal of the actuator capacitance term of eq. (14) (this element's portions).
    """

    L: float
    M: np.ndarray
    M_spin: np.ndarray
    G: np.ndarray
    K: np.ndarray
    P_x: np.ndarray
    P_y: np.ndarray
    P_cf: np.ndarray
    P_tan: np.ndarray
    d_a: np.ndarray
    d_s: np.ndarray
    G_a: np.ndarray


def _columns(items, names):
    return [np.array([float(getattr(it, n)) for it in items]) for n in names]


def _check_spans(L, items, what):
    for k, it in enumerate(items):
        if not (0.0 <= it.x1 < it.x2 <= L * (1.0 + 1e-12)):
            raise ValueError(f"{what}[{k}]: need 0 <= x1 < x2 <= L = {L}, got [{it.x1}, {it.x2}]")


def _poled(rows_same, rows_reverse, couplings, what):
    rows = np.zeros((len(couplings), 6))
    for k, c in enumerate(couplings):
        if c.poling not in POLINGS:
            raise ValueError(f"{what}[{k}]: poling must be one of {POLINGS}, got {c.poling!r}")
        rows[k] = rows_reverse[k] if c.poling == "reverse" else rows_same[k]
    return rows


def element_constants(L, segments, masses=EndMasses(), actuators=(), sensors=()) -> ElementConstants:
    """Motion-independent constants of one element.

    Parameters
    ----------
    L : float
        Element length (m), positive.
    segments : sequence of Segment
        Uniform parts (at least one); their contributions are summed.
    masses : EndMasses
        Concentrated masses at the nodes.
    actuators, sensors : sequence of PiezoCoupling
        Patch portions inside the element, in the order of the element's ``v_a`` / ``v_s``.

    Returns
    -------
    ElementConstants

    Raises
    ------
    ValueError
        Non-positive ``L``, no segment, a span outside ``[0, L]``, a bad poling, or a sensor
        without positive ``patch_length`` and ``permittivity``.
    """
    L = float(L)
    if not L > 0.0:
        raise ValueError(f"element length must be positive, got {L}")
    segments, actuators, sensors = tuple(segments), tuple(actuators), tuple(sensors)
    if not segments:
        raise ValueError("an element needs at least one segment")
    _check_spans(L, segments, "segments")
    _check_spans(L, actuators, "actuators")
    _check_spans(L, sensors, "sensors")
    for k, s in enumerate(sensors):
        if not (s.patch_length > 0.0 and s.permittivity > 0.0):
            raise ValueError(f"sensors[{k}]: patch_length and permittivity must be positive")

    cols = _columns(segments, ("x1", "x2", "rhoA", "rhoI", "EA", "EI"))
    M, G, K, P_x, P_y, P_cf, P_tan = (a.sum(axis=0) for a in _terms.segment_terms(L, *cols))
    m = masses
    Mm, Mm_spin, Gm, Pxm, Pym, Pcfm, Ptanm = _terms.end_mass_terms(
        L, m.m_left, m.m_right, m.I_left, m.I_right)

    names = ("x1", "x2", "e31", "area", "thickness", "y_inner", "y_outer")
    if actuators:
        cols_a = _columns(actuators, names + ("permittivity",))
        d_same, d_rev, G_a = _terms.actuator_terms(L, *cols_a)
        d_a = _poled(d_same, d_rev, actuators, "actuators")
    else:
        d_a, G_a = np.zeros((0, 6)), np.zeros(0)
    if sensors:
        c = _columns(sensors, ("x1", "x2", "patch_length", "e31", "thickness", "y_inner",
                               "y_outer", "permittivity"))
        d_same, d_rev = _terms.sensor_terms(L, *c)
        d_s = _poled(d_same, d_rev, sensors, "sensors")
    else:
        d_s = np.zeros((0, 6))
    return ElementConstants(
        L=L, M=M + Mm, M_spin=M + Mm_spin, G=G + Gm, K=K, P_x=P_x + Pxm, P_y=P_y + Pym,
        P_cf=P_cf + Pcfm, P_tan=P_tan + Ptanm, d_a=d_a, d_s=d_s, G_a=np.asarray(G_a, float),
    )


def local_matrices(const: ElementConstants, theta, dtheta, ddtheta, ddX0, ddY0):
    """``Mbar, Cbar, Kbar, Pbar`` of eq. (13) for a batch of rigid-motion states.

    Parameters
    ----------
    const : ElementConstants
        From :func:`element_constants`.
    theta, dtheta, ddtheta : array_like, shape (n,)
        Angle of the element frame from global X (rad) and its first two time derivatives.
    ddX0, ddY0 : array_like, shape (n,)
        Global acceleration of the frame origin (the element's first node, rigid motion).

    Returns
    -------
    Mbar, Cbar, Kbar : numpy.ndarray, shape (n, 6, 6)
    Pbar : numpy.ndarray, shape (n, 6)
    """
    th, w, al, ax0, ay0 = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float))
                                                for a in (theta, dtheta, ddtheta, ddX0, ddY0)))
    if th.ndim != 1:
        raise ValueError("motion arguments must be 1-D arrays of the same length")
    c, s = np.cos(th), np.sin(th)
    a_x = ax0 * c + ay0 * s
    a_y = -ax0 * s + ay0 * c
    n = th.shape[0]
    Mbar = np.broadcast_to(const.M, (n, 6, 6)).copy()
    Cbar = (2.0 * w)[:, None, None] * const.G
    Kbar = const.K - (w * w)[:, None, None] * const.M_spin + al[:, None, None] * const.G
    Pbar = (-a_x[:, None] * const.P_x - a_y[:, None] * const.P_y
            + (w * w)[:, None] * const.P_cf - al[:, None] * const.P_tan)
    return Mbar, Cbar, Kbar, Pbar
