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

Geometric stiffness (not part of the paper's KED model): with the nonlinear mid-plane strain
``U' + 1/2 V'^2`` the axial strain energy adds ``eps0 K_geo`` to the stiffness about a state of
axial strain ``eps0``; ``K_geo`` is generated with the other constants and is used only when
``model.geometric_stiffness`` asks for it.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass

import numpy as np

from native_model.errors import InputError

POLINGS = ("reverse", "same")


@functools.cache
def _generated_terms():
    """The generated module, imported on first use (so ``flexlink codegen`` can rebuild it)."""
    try:
        return importlib.import_module("native_model._generated.element_terms")
    except (ImportError, SyntaxError) as exc:
        raise InputError(f"generated element code native_model/_generated/element_terms.py is "
                         f"missing or broken ({type(exc).__name__}); regenerate it with "
                         f"`flexlink codegen`") from None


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
    K_geo : numpy.ndarray, shape (6, 6)
        Geometric stiffness per unit mid-plane axial strain of the composite section:
        ``sum over segments of EA int phi_i' phi_j'`` over each segment's span (transverse
        ``i, j``). At the axial strain ``eps0 = (u2 - u1)/L`` of the element the geometric
        stiffness is ``eps0 K_geo`` (:func:`geometric_stiffness`); the segment ``k`` carries
        the axial force ``N_k = EA_k eps0`` over its span.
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
    K_geo: np.ndarray


def _columns(items, names):
    return [np.array([float(getattr(it, n)) for it in items]) for n in names]


#: Relative slack on ``x2 <= L``: a span end computed as a difference of stations may exceed
#: ``L`` by rounding (a few ulps); anything beyond this is an input error.
_SPAN_SLACK = 1e-12


def _validated(L, segments, masses, actuators, sensors, where=""):
    L = float(L)
    if not L > 0.0:
        raise ValueError(f"{where}element length must be positive, got {L}")
    segments, actuators, sensors = tuple(segments), tuple(actuators), tuple(sensors)
    if not segments:
        raise ValueError(f"{where}an element needs at least one segment")
    for what, items in (("segments", segments), ("actuators", actuators), ("sensors", sensors)):
        for k, it in enumerate(items):
            if not (0.0 <= it.x1 < it.x2 <= L * (1.0 + _SPAN_SLACK)):
                raise ValueError(f"{where}{what}[{k}]: need 0 <= x1 < x2 <= L = {L}, "
                                 f"got [{it.x1}, {it.x2}]")
    for what, items in (("actuators", actuators), ("sensors", sensors)):
        for k, c in enumerate(items):
            if c.poling not in POLINGS:
                raise ValueError(f"{where}{what}[{k}]: poling must be one of {POLINGS}, got {c.poling!r}")
    for k, c in enumerate(sensors):
        if not (c.patch_length > 0.0 and c.permittivity > 0.0):
            raise ValueError(f"{where}sensors[{k}]: patch_length and permittivity must be positive")
    return L, segments, masses, actuators, sensors


def _piezo_rows(Ls, groups, generated, names):
    """``(rows, extra)`` of all couplings of all elements, one generated call; split per element."""
    flat = [c for g in groups for c in g]
    counts = [len(g) for g in groups]
    if not flat:
        return [np.zeros((0, 6)) for _ in groups], [np.zeros(0) for _ in groups]
    L_each = np.repeat(Ls, counts)
    out = generated(L_each, *_columns(flat, names))
    reverse = np.array([c.poling == "reverse" for c in flat])
    rows = np.where(reverse[:, None], out[1], out[0])
    cuts = np.cumsum(counts)[:-1]
    extra = out[2] if len(out) > 2 else np.zeros(len(flat))
    return np.split(rows, cuts), np.split(np.asarray(extra, float), cuts)


def element_constants_many(elements) -> list[ElementConstants]:
    """:func:`element_constants` for many elements in one vectorised pass.

    The generated code costs about the same for one segment as for a thousand (its run time
    is NumPy's per-operation overhead), so a mesh is best evaluated in one call.

    Parameters
    ----------
    elements : sequence of tuple
        Each ``(L, segments, masses, actuators, sensors)`` as the arguments of
        :func:`element_constants` (``masses``, ``actuators``, ``sensors`` may be omitted).

    Returns
    -------
    list of ElementConstants
        In the order of `elements`.

    Raises
    ------
    ValueError
        As :func:`element_constants`, naming the element.
    """
    defaults = (EndMasses(), (), ())
    items = []
    for i, el in enumerate(elements):
        el = tuple(el)
        if not 2 <= len(el) <= 5:
            raise ValueError(f"element {i}: need (L, segments[, masses, actuators, sensors])")
        items.append(_validated(*(el + defaults[len(el) - 2:]), where=f"element {i}: "))
    if not items:
        return []
    Ls = np.array([it[0] for it in items])
    segs = [s for it in items for s in it[1]]
    counts = [len(it[1]) for it in items]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    seg_out = _generated_terms().segment_terms(np.repeat(Ls, counts),
                                   *_columns(segs, ("x1", "x2", "rhoA", "rhoI", "EA", "EI")))
    EA = _columns(segs, ("EA",))[0]
    seg_out = (*seg_out[:7], EA[:, None, None] * seg_out[7])  # K_G per unit N -> per unit strain
    M, G, K, P_x, P_y, P_cf, P_tan, K_geo = (np.add.reduceat(a, starts, axis=0) for a in seg_out)
    mass_cols = _columns([it[2] for it in items], ("m_left", "m_right", "I_left", "I_right"))
    Mm, Mm_spin, Gm, Pxm, Pym, Pcfm, Ptanm = _generated_terms().end_mass_terms(Ls, *mass_cols)
    names = ("x1", "x2", "e31", "area", "thickness", "y_inner", "y_outer")
    d_a, G_a = _piezo_rows(Ls, [it[3] for it in items], _generated_terms().actuator_terms,
                           names + ("permittivity",))
    d_s, _ = _piezo_rows(Ls, [it[4] for it in items], _generated_terms().sensor_terms,
                         ("x1", "x2", "patch_length", "e31", "thickness", "y_inner", "y_outer",
                          "permittivity"))
    return [
        ElementConstants(
            L=float(Ls[e]), M=M[e] + Mm[e], M_spin=M[e] + Mm_spin[e], G=G[e] + Gm[e], K=K[e],
            P_x=P_x[e] + Pxm[e], P_y=P_y[e] + Pym[e], P_cf=P_cf[e] + Pcfm[e],
            P_tan=P_tan[e] + Ptanm[e], d_a=d_a[e], d_s=d_s[e], G_a=G_a[e], K_geo=K_geo[e],
        )
        for e in range(len(items))
    ]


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

    See Also
    --------
    element_constants_many : the same for a whole mesh in one vectorised pass (faster).
    """
    L, segments, masses, actuators, sensors = _validated(L, segments, masses, actuators, sensors)
    return element_constants_many([(L, segments, masses, actuators, sensors)])[0]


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


def axial_strain(const: ElementConstants, delta) -> np.ndarray:
    """Mid-plane axial strain ``eps0 = (u2 - u1)/L`` of local displacements `delta` (..., 6)."""
    d = np.asarray(delta, dtype=float)
    return (d[..., 3] - d[..., 0]) / const.L


def geometric_stiffness(const: ElementConstants, eps0) -> np.ndarray:
    """Geometric stiffness ``eps0 K_geo`` (..., 6, 6) at axial strain(s) `eps0` (...).

    The second variation of the axial strain energy with the nonlinear strain
    ``U' + 1/2 V'^2`` about a state of axial strain ``eps0`` and no transverse displacement
    (see ``native_model.symbolic.appendix.K_G``); composite section (beam and layers).
    """
    return np.asarray(eps0, dtype=float)[..., None, None] * const.K_geo
