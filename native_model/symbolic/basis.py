"""Element shape functions (eq. 1) and exact integration over symbolic spans.

The element has the nodal DOF order of the paper, ``(u1, v1, phi1, u2, v2, phi2)``:
axial displacement ``U`` is interpolated linearly with DOFs 1 and 4, the transverse
displacement ``V`` with cubic Hermite polynomials and DOFs 2, 3, 5, 6, and
``phi = dV/dx`` (eq. 1). ``x`` is the local coordinate measured from the first node.

All integrals along ``x`` are Gauss--Legendre sums over ``[x1, x2]`` mapped to
``[-1, 1]``; with ``n`` points the rule is exact for polynomials of degree ``2n - 1``,
so the symbolic result is the exact integral for symbolic ``x1`` and ``x2``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

#: Highest polynomial degree in ``x`` of any integrand of the element energies:
#: ``V**2`` with cubic ``V`` is degree 6 (kinetic energy); stiffness integrands are lower.
MAX_DEGREE = 6


def gauss_points(degree: int = MAX_DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """Gauss--Legendre nodes and weights on ``[-1, 1]`` exact up to `degree`.

    Parameters
    ----------
    degree : int
        Highest polynomial degree to integrate exactly.

    Returns
    -------
    nodes, weights : numpy.ndarray
        ``n = ceil((degree + 1) / 2)`` nodes and weights (rule exact for degree ``2n - 1``).
    """
    n = (degree + 2) // 2
    if n in _CLOSED_FORM:
        t, w = _CLOSED_FORM[n]()
        return np.array(t), np.array(w)
    return np.polynomial.legendre.leggauss(n)


def _gl2():
    a = 1.0 / math.sqrt(3.0)
    return (-a, a), (1.0, 1.0)


def _gl3():
    a = math.sqrt(3.0 / 5.0)
    return (-a, 0.0, a), (5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0)


def _gl4():
    r = 2.0 / 7.0 * math.sqrt(6.0 / 5.0)
    a, b = math.sqrt(3.0 / 7.0 - r), math.sqrt(3.0 / 7.0 + r)
    wa, wb = (18.0 + math.sqrt(30.0)) / 36.0, (18.0 - math.sqrt(30.0)) / 36.0
    return (-b, -a, a, b), (wb, wa, wa, wb)


#: Closed-form Gauss--Legendre rules (Abramowitz & Stegun 25.4.29): built from correctly
#: rounded ``math.sqrt``, so the generated constants do not depend on the NumPy version.
_CLOSED_FORM = {1: lambda: ((0.0,), (2.0,)), 2: _gl2, 3: _gl3, 4: _gl4}


def integrate(f, x1, x2, degree: int = MAX_DEGREE):
    """Exact integral of a polynomial integrand over ``[x1, x2]`` (symbolic bounds allowed).

    Parameters
    ----------
    f : callable
        ``f(x)`` returning a CasADi expression (any shape) polynomial in ``x`` of degree
        at most `degree`.
    x1, x2 : casadi.SX or float
        Integration bounds.
    degree : int
        Degree bound of the integrand.

    Returns
    -------
    casadi.SX
        ``sum_k w_k (x2 - x1)/2 f(x_k)`` with ``x_k = (x1 + x2)/2 + (x2 - x1)/2 t_k``.
    """
    t, w = gauss_points(degree)
    mid = 0.5 * (x1 + x2)
    half = 0.5 * (x2 - x1)
    total = 0
    for tk, wk in zip(t, w):
        total = total + float(wk) * f(mid + half * float(tk))
    return half * total


def shape_functions(x, L):
    """Row vectors ``(N_u, N_v)`` of eq. (1) at local coordinate `x`.

    Parameters
    ----------
    x : casadi.SX
        Local coordinate (scalar expression).
    L : casadi.SX
        Element length.

    Returns
    -------
    Nu, Nv : casadi.SX
        1x6 rows with ``U = Nu @ delta`` (nonzero in slots 1, 4 -- zero-based 0, 3) and
        ``V = Nv @ delta`` (slots 2, 3, 5, 6 -- zero-based 1, 2, 4, 5).
    """
    s = x / L
    Nu = ca.horzcat(1 - s, 0, 0, s, 0, 0)
    Nv = ca.horzcat(
        0,
        1 - 3 * s**2 + 2 * s**3,
        L * (s - 2 * s**2 + s**3),
        0,
        3 * s**2 - 2 * s**3,
        L * (s**3 - s**2),
    )
    return Nu, Nv


def shape_derivatives(L):
    """Shape functions and their first two ``x``-derivatives as callables of ``x``.

    Parameters
    ----------
    L : casadi.SX
        Element length.

    Returns
    -------
    dict
        Keys ``Nu, dNu, Nv, dNv, ddNv``; each value maps ``x`` to a 1x6 row expression.
    """
    xs = ca.SX.sym("x")
    Nu, Nv = shape_functions(xs, L)
    dNu = ca.jacobian(Nu, xs).T
    dNv = ca.jacobian(Nv, xs).T
    ddNv = ca.jacobian(dNv, xs).T
    out = {"Nu": Nu, "dNu": dNu, "Nv": Nv, "dNv": dNv, "ddNv": ddNv}
    return {k: _as_callable(v, xs) for k, v in out.items()}


def _as_callable(expr, xs):
    """``x -> expr`` with ``xs`` substituted (keeps other symbols free)."""
    return lambda x: ca.substitute(expr, xs, x)
