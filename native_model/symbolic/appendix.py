"""The named matrices of Appendix A and their composition into eq. (13), errata applied.

Every matrix of Appendix A is a CasADi Function with named inputs and outputs, for one
segment ``[x1, x2]`` where the paper sums over segments (beam ``[0, L]``, actuator and
sensor layer pairs over their spans). :func:`compose` assembles ``Mbar, Cbar, Kbar, Pbar``,
``d_a``, ``G_a`` and ``d_s`` exactly as Appendix A does, with the corrections of
``paper/ERRATA.md``; each correction can be switched back to the printed form (by name,
see :data:`ERRATA`) so the tests can show that the printed form disagrees with the
energy-derived oracle (:mod:`.derive`) and the corrected one agrees.

Index sets (zero-based): axial ``{0, 3}`` (paper's 1, 4), transverse ``{1, 2, 4, 5}``
(paper's 2, 3, 5, 6). ``phi_i`` is the shape function of DOF ``i`` (eq. 1).

:func:`kinetic_energy_eq8` evaluates the matrix form (8) of T (errata of eq. 8 applied,
printed forms in :data:`ERRATA_EQ8`) for the check against the exact kinetic energy.

The functions :func:`segment_terms`, :func:`end_mass_terms`, :func:`actuator_terms` and
:func:`sensor_terms` regroup the same matrices into the motion-independent constants the
runtime needs; they are what ``flexlink codegen`` turns into NumPy code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from native_model.element import Segment
from native_model.symbolic.basis import integrate, shape_derivatives

AXIAL = (0, 3)
TRANSVERSE = (1, 2, 4, 5)

#: Appendix A misprints (name -> what the printed form says); see ``paper/ERRATA.md``.
ERRATA = {
    "P_theta_factor": "Pbar: factor dtheta (printed) instead of ddtheta before [D2 + D3 + D4 + ...]",
    "D3_density": "D3 = rho A int phi' (printed) instead of rho I int phi'",
    "B2_derivative": "B2 = dB1/dt / theta (printed) instead of dB1/dtheta",
    "B4_derivative": "B4 = -dB3/dt / theta (printed) instead of -dB3/dtheta",
    "D4_entries": "D4 = {0, 0, I_L, 0, m_R, L} (printed 'm_R, L_b' read as two entries) "
    "instead of {0, 0, I_L, 0, m_R L, I_R}",
    "C_actuator_b": "Cbar: the actuator sum uses b_s (printed) instead of b_a",
    "M_I_missing": "Mbar: M_I is undefined as printed (only M_L is defined); read as absent",
    "b_index": "b, second case: i, j in {2,3,5,6} (printed) instead of i in {2,3,5,6}, j in {1,4}",
    "K_s_area": "K_s: axial part with A_a (printed) instead of A_s",
    "d_a_reverse": "d_a, reverse poling: (y2 - y1) (printed) instead of (y1 + y2)/2",
    "d_s_sign": "d_s, reverse poling: the printed sign, opposite to the charge integral",
}


def _syms(*names):
    return [ca.SX.sym(n) for n in names]


def _mask(rows, cols):
    m = np.zeros((6, 6))
    for i in rows:
        for j in cols:
            m[i, j] = 1.0
    return ca.DM(m)


def _vmask(rows):
    m = np.zeros((6, 1))
    m[list(rows), 0] = 1.0
    return ca.DM(m)


def _phis(L):
    """Callables ``x -> phi, phi', phi''`` (6x1 columns) of eq. (1)."""
    d = shape_derivatives(L)
    return (
        lambda x: (d["Nu"](x) + d["Nv"](x)).T,
        lambda x: (d["dNu"](x) + d["dNv"](x)).T,
        lambda x: d["ddNv"](x).T,
    )


def _fn(name, inputs, in_names, outputs, out_names):
    return ca.Function(name, inputs, [ca.densify(o) for o in outputs], in_names, out_names)


# --- matrices of one segment ----------------------------------------------------------
def M1() -> ca.Function:
    """``M1 = rhoA int phi_i phi_j`` for ``i, j`` both axial or both transverse."""
    L, x1, x2, rhoA = _syms("L", "x1", "x2", "rhoA")
    phi, _, _ = _phis(L)
    J = integrate(lambda x: phi(x) @ phi(x).T, x1, x2)
    mask = _mask(AXIAL, AXIAL) + _mask(TRANSVERSE, TRANSVERSE)
    return _fn("M1", [L, x1, x2, rhoA], ["L", "x1", "x2", "rhoA"], [rhoA * mask * J], ["M1"])


def M2() -> ca.Function:
    """``M2 = rhoI int phi_i' phi_j'`` for transverse ``i, j`` (rotary inertia)."""
    L, x1, x2, rhoI = _syms("L", "x1", "x2", "rhoI")
    _, dphi, _ = _phis(L)
    J = integrate(lambda x: dphi(x) @ dphi(x).T, x1, x2)
    mask = _mask(TRANSVERSE, TRANSVERSE)
    return _fn("M2", [L, x1, x2, rhoI], ["L", "x1", "x2", "rhoI"], [rhoI * mask * J], ["M2"])


def b(printed: bool = False) -> ca.Function:
    """Gyroscopic matrix ``b``: ``-rhoA int phi_i phi_j`` (i axial, j transverse),
    ``+rhoA int phi_i phi_j`` (i transverse, j axial) -- or the printed second case."""
    L, x1, x2, rhoA = _syms("L", "x1", "x2", "rhoA")
    phi, _, _ = _phis(L)
    J = integrate(lambda x: phi(x) @ phi(x).T, x1, x2)
    second = _mask(TRANSVERSE, TRANSVERSE) if printed else _mask(TRANSVERSE, AXIAL)
    out = rhoA * (second - _mask(AXIAL, TRANSVERSE)) * J
    return _fn("b", [L, x1, x2, rhoA], ["L", "x1", "x2", "rhoA"], [out], ["b"])


def K() -> ca.Function:
    """Stiffness ``EA int phi_i' phi_j'`` (axial) ``+ EI int phi_i'' phi_j''`` (transverse)."""
    L, x1, x2, EA, EI = _syms("L", "x1", "x2", "EA", "EI")
    _, dphi, ddphi = _phis(L)
    Ja = integrate(lambda x: dphi(x) @ dphi(x).T, x1, x2)
    Jb = integrate(lambda x: ddphi(x) @ ddphi(x).T, x1, x2)
    out = EA * _mask(AXIAL, AXIAL) * Ja + EI * _mask(TRANSVERSE, TRANSVERSE) * Jb
    return _fn("K", [L, x1, x2, EA, EI], ["L", "x1", "x2", "EA", "EI"], [out], ["K"])


def K_G() -> ca.Function:
    """Geometric stiffness per unit axial force over ``[x1, x2]``, from the second variation.

    The axial strain energy with the nonlinear mid-plane strain,
    ``W = 1/2 EA int (U' + 1/2 V'^2)^2``, has the Hessian
    ``EA int (U'_i U'_j + (U' + 1/2 V'^2) V'_i V'_j + V' V'_i (...))`` in ``delta``. At a state
    of uniform axial strain ``eps0`` and no transverse displacement it is the linear axial
    stiffness plus ``N int phi_i' phi_j'`` (``i, j`` transverse) with ``N = EA eps0``; the
    output is that second part per unit ``N`` (the derivative of the Hessian in ``eps0``,
    divided by ``EA``), i.e. the textbook ``int phi_i' phi_j'`` over the span.
    """
    L, x1, x2, eps0 = _syms("L", "x1", "x2", "eps0")
    q = ca.SX.sym("delta", 6)
    d = shape_derivatives(L)
    strain = lambda x: d["dNu"](x) @ q + 0.5 * (d["dNv"](x) @ q) ** 2  # noqa: E731
    W = 0.5 * integrate(lambda x: strain(x) ** 2, x1, x2, degree=8)  # EA = 1
    H = ca.hessian(W, q)[0]
    strained = ca.vertcat(0, 0, 0, eps0 * L, 0, 0)
    out = ca.substitute(ca.jacobian(ca.vec(ca.substitute(H, q, strained)), eps0), eps0, 0)
    return _fn("K_G", [L, x1, x2], ["L", "x1", "x2"], [ca.reshape(out, 6, 6)], ["K_G"])


def K_s() -> ca.Function:
    """Sensor stiffness ``(E + e31^2/xi') (A int phi'phi', I int phi''phi'')``, ``xi' = xi33T - d31^2 E``."""
    L, x1, x2, E_eff, E, e31, xi, d31, A, I = _syms(
        "L", "x1", "x2", "E_eff", "E", "e31", "xi33T", "d31", "A", "I"
    )
    modulus = E_eff + e31**2 / (xi - d31**2 * E)
    out = K()(L, x1, x2, modulus * A, modulus * I)
    names = ["L", "x1", "x2", "E_eff", "E", "e31", "xi33T", "d31", "A", "I"]
    return _fn("K_s", [L, x1, x2, E_eff, E, e31, xi, d31, A, I], names, [out], ["K_s"])


def B1() -> ca.Function:
    """``B1 = rhoA int phi_i * (s for i axial, c for i transverse)``."""
    L, x1, x2, rhoA, th = _syms("L", "x1", "x2", "rhoA", "theta")
    phi, _, _ = _phis(L)
    J = integrate(phi, x1, x2)
    out = rhoA * (ca.sin(th) * _vmask(AXIAL) + ca.cos(th) * _vmask(TRANSVERSE)) * J
    return _fn("B1", [L, x1, x2, rhoA, th], ["L", "x1", "x2", "rhoA", "theta"], [out], ["B1"])


def B2() -> ca.Function:
    """``B2 = dB1/dtheta`` (ERRATA: the printed ``dB1/dt / theta`` is a misprint)."""
    L, x1, x2, rhoA, th = _syms("L", "x1", "x2", "rhoA", "theta")
    out = ca.jacobian(B1()(L, x1, x2, rhoA, th), th)
    return _fn("B2", [L, x1, x2, rhoA, th], ["L", "x1", "x2", "rhoA", "theta"], [out], ["B2"])


def _moment_vector(name, rows, weight_x, deriv, coeff_name):
    L, x1, x2, coef = _syms("L", "x1", "x2", coeff_name)
    phi, dphi, _ = _phis(L)
    f = dphi if deriv else phi
    J = integrate(lambda x: (x if weight_x else 1) * f(x), x1, x2)
    out = coef * _vmask(rows) * J
    return _fn(name, [L, x1, x2, coef], ["L", "x1", "x2", coeff_name], [out], [name])


def D1() -> ca.Function:
    """``D1 = rhoA int x phi_i`` (i axial)."""
    return _moment_vector("D1", AXIAL, True, False, "rhoA")


def D2() -> ca.Function:
    """``D2 = rhoA int x phi_i`` (i transverse)."""
    return _moment_vector("D2", TRANSVERSE, True, False, "rhoA")


def D3() -> ca.Function:
    """``D3 = rho I int phi_i'`` (i transverse); pass ``rhoA`` for the printed misprint."""
    return _moment_vector("D3", TRANSVERSE, False, True, "rhoI")


# --- concentrated masses ---------------------------------------------------------------
def M_c() -> ca.Function:
    """``M_c = diag(m_L, m_L, 0, m_R, m_R, 0)``."""
    mL, mR = _syms("m_L", "m_R")
    return _fn("M_c", [mL, mR], ["m_L", "m_R"], [ca.diag(ca.vertcat(mL, mL, 0, mR, mR, 0))], ["M_c"])


def M_I() -> ca.Function:
    """``M_I = diag(0, 0, I_L, 0, 0, I_R)``."""
    IL, IR = _syms("I_L", "I_R")
    return _fn("M_I", [IL, IR], ["I_L", "I_R"], [ca.diag(ca.vertcat(0, 0, IL, 0, 0, IR))], ["M_I"])


def b_c() -> ca.Function:
    """Gyroscopic matrix of the end masses (Appendix A)."""
    mL, mR = _syms("m_L", "m_R")
    out = ca.SX.zeros(6, 6)
    out[0, 1], out[1, 0], out[3, 4], out[4, 3] = -mL, mL, -mR, mR
    return _fn("b_c", [mL, mR], ["m_L", "m_R"], [out], ["b_c"])


def B3() -> ca.Function:
    """``B3 = {m_L c, -m_L s, 0, m_R c, -m_R s, 0}``."""
    mL, mR, th = _syms("m_L", "m_R", "theta")
    c, s = ca.cos(th), ca.sin(th)
    out = ca.vertcat(mL * c, -mL * s, 0, mR * c, -mR * s, 0)
    return _fn("B3", [mL, mR, th], ["m_L", "m_R", "theta"], [out], ["B3"])


def B4() -> ca.Function:
    """``B4 = -dB3/dtheta`` (ERRATA)."""
    mL, mR, th = _syms("m_L", "m_R", "theta")
    out = -ca.jacobian(B3()(mL, mR, th), th)
    return _fn("B4", [mL, mR, th], ["m_L", "m_R", "theta"], [out], ["B4"])


def D4(printed: bool = False) -> ca.Function:
    """``D4 = {0, 0, I_L, 0, m_R L, I_R}`` (ERRATA); printed: ``{0, 0, I_L, 0, m_R, L}``."""
    L, mR, IL, IR = _syms("L", "m_R", "I_L", "I_R")
    out = ca.vertcat(0, 0, IL, 0, mR, L) if printed else ca.vertcat(0, 0, IL, 0, mR * L, IR)
    return _fn("D4", [L, mR, IL, IR], ["L", "m_R", "I_L", "I_R"], [out], ["D4"])


def D5() -> ca.Function:
    """``D5 = {0, 0, 0, m_R L, 0, 0}``."""
    L, mR = _syms("L", "m_R")
    return _fn("D5", [L, mR], ["L", "m_R"], [ca.vertcat(0, 0, 0, mR * L, 0, 0)], ["D5"])


# --- piezo coupling ---------------------------------------------------------------------
def d_a(poling: str, printed: bool = False) -> ca.Function:
    """Row of ``d_a`` for one actuator pair.

    ``same``: ``(e31 A/h) int phi_j'`` (j axial); ``reverse``:
    ``-(e31 A/h) (y1 + y2)/2 int phi_j''`` (j transverse) -- printed: ``(y2 - y1)``.
    ``A`` is the area of both layers, ``y1, y2`` one layer's inner and outer faces.
    """
    L, x1, x2, e31, A, h, y1, y2 = _syms("L", "x1", "x2", "e31", "A", "h", "y1", "y2")
    _, dphi, ddphi = _phis(L)
    if poling == "same":
        out = e31 * A / h * _vmask(AXIAL) * integrate(dphi, x1, x2)
    elif poling == "reverse":
        arm = (y2 - y1) if printed else 0.5 * (y1 + y2)
        out = -e31 * A / h * arm * _vmask(TRANSVERSE) * integrate(ddphi, x1, x2)
    else:
        raise ValueError(f"poling must be 'reverse' or 'same', got {poling!r}")
    names = ["L", "x1", "x2", "e31", "A", "h", "y1", "y2"]
    return _fn("d_a", [L, x1, x2, e31, A, h, y1, y2], names, [out.T], ["d_a"])


def G_a() -> ca.Function:
    """``G_a = xi33T A (x2 - x1) / h^2`` (dielectric term of eq. 9, this element's portion)."""
    x1, x2, xi, A, h = _syms("x1", "x2", "xi33T", "A", "h")
    return _fn("G_a", [x1, x2, xi, A, h], ["x1", "x2", "xi33T", "A", "h"],
               [xi * A * (x2 - x1) / h**2], ["G_a"])


def d_s(poling: str, printed: bool = False) -> ca.Function:
    """Row of ``d_s`` for one sensor pair (sign convention of :mod:`.derive`).

    ``same``: ``(e31 h/(xi' L_s)) int phi_j'``; ``reverse``:
    ``-(e31 h/(xi' L_s)) (y1 + y2)/2 int phi_j''`` (the printed sign is ``+``).
    ``xi' = xi33T - d31^2 E`` is passed as ``xi_s``.
    """
    L, x1, x2, Ls, e31, h, y1, y2, xi = _syms("L", "x1", "x2", "L_s", "e31", "h", "y1", "y2", "xi_s")
    _, dphi, ddphi = _phis(L)
    gain = e31 * h / (xi * Ls)
    if poling == "same":
        out = gain * _vmask(AXIAL) * integrate(dphi, x1, x2)
    elif poling == "reverse":
        sign = 1 if printed else -1
        out = sign * gain * 0.5 * (y1 + y2) * _vmask(TRANSVERSE) * integrate(ddphi, x1, x2)
    else:
        raise ValueError(f"poling must be 'reverse' or 'same', got {poling!r}")
    names = ["L", "x1", "x2", "L_s", "e31", "h", "y1", "y2", "xi_s"]
    return _fn("d_s", [L, x1, x2, Ls, e31, h, y1, y2, xi], names, [out.T], ["d_s"])


# --- composition of eq. (13) ---------------------------------------------------------------
#: A uniform part ``[x1, x2]`` of the element (beam or a layer pair): the runtime's segment.
Layer = Segment


@dataclass(frozen=True)
class Actuator:
    """An actuator pair: its layers (as a :class:`Layer`) and its coupling data."""

    layer: Layer
    e31: float
    A: float
    h: float
    y1: float
    y2: float
    xi33T: float
    poling: str = "reverse"


@dataclass(frozen=True)
class Sensor:
    """A sensor pair: mass data, elastic modulus ``E_eff`` (stiffness), and eq. (4c) data."""

    x1: float
    x2: float
    rhoA: float
    rhoI: float
    E_eff: float
    L_s: float
    e31: float
    A: float
    h: float
    y1: float
    y2: float
    xi33T: float
    d31: float
    E: float
    poling: str = "reverse"

    @property
    def I(self) -> float:  # noqa: E743 -- the paper's name
        """Second moment of area of the pair about the beam mid-plane."""
        return self.A * (self.y1**2 + self.y1 * self.y2 + self.y2**2) / 3.0

    def layer(self) -> Layer:
        """The mass part as a :class:`Layer` (stiffness goes through ``K_s``)."""
        return Layer(self.x1, self.x2, self.rhoA, self.rhoI, 0.0, 0.0)


@dataclass(frozen=True)
class AppendixElement:
    """An element as Appendix A sees it: beam, ``n_a`` actuators, ``n_s`` sensors, end masses."""

    L: float
    beam: Layer
    actuators: tuple = ()
    sensors: tuple = ()
    masses: tuple = (0.0, 0.0, 0.0, 0.0)  # m_L, m_R, I_L, I_R
    printed: frozenset = field(default_factory=frozenset)


def _ev(f, *args):
    return np.array(f(*args), dtype=float)


def _col(f, *args):
    """A vector-valued Function's value as a flat array."""
    return _ev(f, *args).reshape(-1)


def compose(el: AppendixElement, theta, dtheta, ddtheta, ddX0, ddY0):
    """``Mbar, Cbar, Kbar, Pbar, d_a, G_a, d_s`` of eq. (13)/(14)/(15) as Appendix A sums them.

    Parameters
    ----------
    el : AppendixElement
        The element; ``el.printed`` names the :data:`ERRATA` to take as printed.
    theta, dtheta, ddtheta, ddX0, ddY0 : float
        Rigid motion of the element frame.

    Returns
    -------
    tuple of numpy.ndarray
        ``Mbar (6,6), Cbar (6,6), Kbar (6,6), Pbar (6,), d_a (n_a,6), G_a (n_a,), d_s (n_s,6)``.
    """
    unknown = set(el.printed) - set(ERRATA)
    if unknown:
        raise ValueError(f"unknown errata {sorted(unknown)}")
    pr = el.printed.__contains__
    L = el.L
    mL, mR, IL, IR = el.masses
    fM1, fM2, fK, fB1, fB2 = M1(), M2(), K(), B1(), B2()
    fb = b(printed=pr("b_index"))
    fD1, fD2, fD3 = D1(), D2(), D3()
    layers = [el.beam] + [a.layer for a in el.actuators] + [s.layer() for s in el.sensors]

    def mass(ly):
        return _ev(fM1, L, ly.x1, ly.x2, ly.rhoA) + _ev(fM2, L, ly.x1, ly.x2, ly.rhoI)

    Mc, MI = _ev(M_c(), mL, mR), _ev(M_I(), IL, IR)
    M_sum = sum(mass(ly) for ly in layers) + Mc
    Mbar = M_sum + (0 if pr("M_I_missing") else MI)

    bb = _ev(fb, L, el.beam.x1, el.beam.x2, el.beam.rhoA)
    ba = [_ev(fb, L, a.layer.x1, a.layer.x2, a.layer.rhoA) for a in el.actuators]
    bs = [_ev(fb, L, s.x1, s.x2, s.rhoA) for s in el.sensors]
    bc = _ev(b_c(), mL, mR)
    ba_in_C = bs[: len(ba)] if pr("C_actuator_b") else ba
    Cbar = 2 * dtheta * (bb + sum(ba_in_C) + sum(bs) + bc)
    Kbar_b = bb + sum(ba) + sum(bs) + bc

    Ks = _ev(fK, L, el.beam.x1, el.beam.x2, el.beam.EA, el.beam.EI)
    Ks = Ks + sum(_ev(fK, L, a.layer.x1, a.layer.x2, a.layer.EA, a.layer.EI) for a in el.actuators)
    for k, s in enumerate(el.sensors):
        A_axial = el.actuators[k].A if pr("K_s_area") else s.A
        Kax = _ev(K_s(), L, s.x1, s.x2, s.E_eff, s.E, s.e31, s.xi33T, s.d31, A_axial, 0.0)
        Kbe = _ev(K_s(), L, s.x1, s.x2, s.E_eff, s.E, s.e31, s.xi33T, s.d31, 0.0, s.I)
        Ks = Ks + Kax + Kbe
    Kbar = Ks - dtheta**2 * M_sum + ddtheta * Kbar_b

    def B2v(ly):
        if pr("B2_derivative"):
            return dtheta / theta * _ev(fB2, L, ly.x1, ly.x2, ly.rhoA, theta)
        return _ev(fB2, L, ly.x1, ly.x2, ly.rhoA, theta)

    B3v = _ev(B3(), mL, mR, theta)
    B4v = _ev(B4(), mL, mR, theta) * (dtheta / theta if pr("B4_derivative") else 1.0)
    D4v = _ev(D4(printed=pr("D4_entries")), L, mR, IL, IR)
    D5v = _ev(D5(), L, mR)
    P = -ddX0 * (sum(B2v(ly) for ly in layers) + B3v)
    P = P - ddY0 * (sum(_ev(fB1, L, ly.x1, ly.x2, ly.rhoA, theta) for ly in layers) + B4v)
    P = P + dtheta**2 * (sum(_ev(fD1, L, ly.x1, ly.x2, ly.rhoA) for ly in layers) + D5v)
    rho_rot = (lambda ly: ly.rhoA) if pr("D3_density") else (lambda ly: ly.rhoI)
    D23 = sum(_ev(fD2, L, ly.x1, ly.x2, ly.rhoA) + _ev(fD3, L, ly.x1, ly.x2, rho_rot(ly)) for ly in layers)
    P = P - (dtheta if pr("P_theta_factor") else ddtheta) * (D23 + D4v)

    da = [_ev(d_a(a.poling, printed=pr("d_a_reverse")), L, a.layer.x1, a.layer.x2, a.e31, a.A, a.h, a.y1, a.y2)
          for a in el.actuators]
    Ga = [_ev(G_a(), a.layer.x1, a.layer.x2, a.xi33T, a.A, a.h).item() for a in el.actuators]
    ds = [_ev(d_s(s.poling, printed=pr("d_s_sign")), L, s.x1, s.x2, s.L_s, s.e31, s.h, s.y1, s.y2,
              s.xi33T - s.d31**2 * s.E) for s in el.sensors]
    return (Mbar, Cbar, Kbar, P.reshape(6),
            np.array(da).reshape(-1, 6), np.array(Ga), np.array(ds).reshape(-1, 6))


# --- regrouped constants for code generation ------------------------------------------------
def segment_terms() -> ca.Function:
    """Motion-independent constants of one uniform segment.

    Outputs ``M = M1 + M2``, ``G = b``, ``K``, ``P_x = B2(theta=0)`` (load per unit local-x
    rigid acceleration), ``P_y = B1(theta=0)``, ``P_cf = D1``, ``P_tan = D2 + D3``, and
    ``K_G`` (geometric stiffness per unit axial force over the segment's span).
    """
    L, x1, x2, rhoA, rhoI, EA, EI = _syms("L", "x1", "x2", "rhoA", "rhoI", "EA", "EI")
    M = M1()(L, x1, x2, rhoA) + M2()(L, x1, x2, rhoI)
    outs = [M, b()(L, x1, x2, rhoA), K()(L, x1, x2, EA, EI), B2()(L, x1, x2, rhoA, 0),
            B1()(L, x1, x2, rhoA, 0), D1()(L, x1, x2, rhoA),
            D2()(L, x1, x2, rhoA) + D3()(L, x1, x2, rhoI), K_G()(L, x1, x2)]
    return _fn("segment_terms", [L, x1, x2, rhoA, rhoI, EA, EI],
               ["L", "x1", "x2", "rhoA", "rhoI", "EA", "EI"], outs,
               ["M", "G", "K", "P_x", "P_y", "P_cf", "P_tan", "K_G"])


def end_mass_terms() -> ca.Function:
    """Constants of the end masses: ``M = M_c + M_I``, ``M_spin = M_c``, ``G = b_c``,
    ``P_x = B3(0)``, ``P_y = B4(0)``, ``P_cf = D5``, ``P_tan = D4``."""
    L, mL, mR, IL, IR = _syms("L", "m_L", "m_R", "I_L", "I_R")
    outs = [M_c()(mL, mR) + M_I()(IL, IR), M_c()(mL, mR), b_c()(mL, mR), B3()(mL, mR, 0),
            B4()(mL, mR, 0), D5()(L, mR), D4()(L, mR, IL, IR)]
    return _fn("end_mass_terms", [L, mL, mR, IL, IR], ["L", "m_L", "m_R", "I_L", "I_R"], outs,
               ["M", "M_spin", "G", "P_x", "P_y", "P_cf", "P_tan"])


def actuator_terms() -> ca.Function:
    """``d_a`` rows for both polings and ``G_a`` of one actuator portion."""
    L, x1, x2, e31, A, h, y1, y2, xi = _syms("L", "x1", "x2", "e31", "A", "h", "y1", "y2", "xi33T")
    args = (L, x1, x2, e31, A, h, y1, y2)
    outs = [d_a("same")(*args), d_a("reverse")(*args), G_a()(x1, x2, xi, A, h)]
    return _fn("actuator_terms", [*args, xi], ["L", "x1", "x2", "e31", "A", "h", "y1", "y2", "xi33T"],
               outs, ["d_same", "d_reverse", "G_a"])


def sensor_terms() -> ca.Function:
    """``d_s`` rows for both polings of one sensor portion (``xi_s = xi33T - d31^2 E``)."""
    L, x1, x2, Ls, e31, h, y1, y2, xi = _syms("L", "x1", "x2", "L_s", "e31", "h", "y1", "y2", "xi_s")
    args = (L, x1, x2, Ls, e31, h, y1, y2, xi)
    return _fn("sensor_terms", list(args), ["L", "x1", "x2", "L_s", "e31", "h", "y1", "y2", "xi_s"],
               [d_s("same")(*args), d_s("reverse")(*args)], ["d_same", "d_reverse"])


#: The Functions that ``flexlink codegen`` turns into NumPy code, in file order.
GENERATED = (segment_terms, end_mass_terms, actuator_terms, sensor_terms)


# --- the matrix form (8) of the kinetic energy ---------------------------------------------
#: Misprints of eq. (8) (name -> printed form); see ``paper/ERRATA.md``.
ERRATA_EQ8 = {
    "eq8_D23_velocity": "theta' delta^T (D2 + D3) (printed) instead of theta' ddelta^T (D2 + D3)",
    "eq8b_moment_density": "1/2 rho I (x2^2 - x1^2) (printed) instead of 1/2 rho A (x2^2 - x1^2)",
    "eq8c_half_mR_L": "1/2 m_R L theta' (...) (printed) instead of m_R L theta' (...)",
    "eq8c_M_I": "ddelta^T (M_c + M_1) ddelta: M_1 undefined for the end masses, read as absent",
    "eq8c_delta_velocity": "ddelta (printed) instead of delta in theta'^2 delta^T M_c delta, "
    "theta' ddelta^T b_c delta, dX0 theta' delta^T B4, dY0 theta' delta^T B3, theta'^2 delta^T D5",
}


def kinetic_energy_eq8(el: AppendixElement, delta, ddelta, theta, dtheta, dX0, dY0,
                       printed=frozenset()) -> float:
    """Kinetic energy of the element in the matrix form (8a)-(8c), errata applied.

    Parameters
    ----------
    el : AppendixElement
        The element (its ``printed`` set is ignored here; use `printed`).
    delta, ddelta : array_like, shape (6,)
        Nodal displacements and velocities.
    theta, dtheta, dX0, dY0 : float
        Rigid motion of the element frame.
    printed : set of str
        Names of :data:`ERRATA_EQ8` to take as printed.

    Returns
    -------
    float
        ``T = T_b + sum T_a + sum T_s + T_c``.
    """
    unknown = set(printed) - set(ERRATA_EQ8)
    if unknown:
        raise ValueError(f"unknown eq. (8) errata {sorted(unknown)}")
    pr = set(printed).__contains__
    d, dd = np.asarray(delta, float).reshape(6), np.asarray(ddelta, float).reshape(6)
    L = el.L
    mL, mR, IL, IR = el.masses
    c, s = np.cos(theta), np.sin(theta)
    cross = dtheta * (dY0 * c - dX0 * s)
    v2 = dX0**2 + dY0**2
    layers = [el.beam] + [a.layer for a in el.actuators] + [z.layer() for z in el.sensors]
    T = 0.0
    for ly in layers:
        x1, x2 = ly.x1, ly.x2
        moment = (ly.rhoI if pr("eq8b_moment_density") else ly.rhoA) * (x2**2 - x1**2)
        T += 0.5 * ly.rhoA * (x2 - x1) * v2
        T += 0.5 * (ly.rhoI * (x2 - x1) + ly.rhoA * (x2**3 - x1**3) / 3) * dtheta**2
        T += 0.5 * moment * cross
        M = _ev(M1(), L, x1, x2, ly.rhoA) + _ev(M2(), L, x1, x2, ly.rhoI)
        B1v, B2v = _col(B1(), L, x1, x2, ly.rhoA, theta), _col(B2(), L, x1, x2, ly.rhoA, theta)
        D1v = _col(D1(), L, x1, x2, ly.rhoA)
        D23 = _col(D2(), L, x1, x2, ly.rhoA) + _col(D3(), L, x1, x2, ly.rhoI)
        T += 0.5 * dd @ M @ dd + 0.5 * dtheta**2 * d @ M @ d + dtheta * dd @ _ev(b(), L, x1, x2, ly.rhoA) @ d
        T += -dX0 * dtheta * d @ B1v + dY0 * dtheta * d @ B2v + dX0 * dd @ B2v + dY0 * dd @ B1v
        T += dtheta**2 * d @ D1v + dtheta * (d if pr("eq8_D23_velocity") else dd) @ D23
    # concentrated masses, eq. (8c)
    x = dd if pr("eq8c_delta_velocity") else d
    Mc, MI, bc = _ev(M_c(), mL, mR), _ev(M_I(), IL, IR), _ev(b_c(), mL, mR)
    B3v, B4v = _col(B3(), mL, mR, theta), _col(B4(), mL, mR, theta)
    T += 0.5 * (mL + mR) * v2 + 0.5 * (IL + IR + mR * L**2) * dtheta**2
    T += (0.5 if pr("eq8c_half_mR_L") else 1.0) * mR * L * cross
    T += 0.5 * dd @ (Mc + (0 if pr("eq8c_M_I") else MI)) @ dd + 0.5 * dtheta**2 * x @ Mc @ x
    T += dtheta * dd @ bc @ x - dX0 * dtheta * x @ B4v + dY0 * dtheta * x @ B3v
    T += dX0 * dd @ B3v + dY0 * dd @ B4v + dtheta**2 * x @ _col(D5(), L, mR)
    T += dtheta * dd @ _col(D4(), L, mR, IL, IR)
    return float(T)
