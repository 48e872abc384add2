"""Geometric stiffness of the element (``K_geo``) against external truth, with convergence rates.

Straight beams are built from the runtime element and the linkage's scatter code. Beams are
Euler-Bernoulli (no rotary inertia) so that the classical closed forms apply exactly.
"""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
import scipy.linalg

from native_model.element import (
    Segment,
    axial_strain,
    element_constants,
    geometric_stiffness,
    local_matrices,
)

L, RHOA, EI = 1.0, 0.2025, 37.8


def _rate(ns, err):
    """Fitted order p of err ~ h^p, h = L / n."""
    return np.polyfit(np.log(1.0 / np.asarray(ns, float)), np.log(err), 1)[0]


class Beam:
    """A straight beam of `n_el` equal elements; `fixed` are the constrained global DOF."""

    def __init__(self, n_el, fixed, EA=5.04e6):
        self.n_el, h = n_el, L / n_el
        self.const = element_constants(h, [Segment(0.0, h, RHOA, 0.0, EA, EI)])
        free = [d for d in range(3 * (n_el + 1)) if d not in set(fixed)]
        num = {d: i for i, d in enumerate(free)}
        self.n = len(free)  # index n: the ground slot of constrained DOF
        self.edofs = np.array([[num.get(3 * e + k, self.n) for k in range(6)] for e in range(n_el)])

    def matrix(self, blocks):
        """Global matrix of element blocks (n_el, 6, 6) or of one block for every element."""
        out = np.zeros((self.n + 1, self.n + 1))
        blocks = np.broadcast_to(blocks, (self.n_el, 6, 6))
        for dofs, blk in zip(self.edofs, blocks):
            out[np.ix_(dofs, dofs)] += blk
        return out[:-1, :-1]

    def vector(self, vec):
        out = np.zeros(self.n + 1)
        for dofs, v in zip(self.edofs, np.broadcast_to(vec, (self.n_el, 6))):
            out[dofs] += v
        return out[:-1]

    def element_values(self, q):
        """Element displacement vectors (n_el, 6) of global `q` (ground slot zero)."""
        return np.append(q, 0.0)[self.edofs]


def _pinned(n_el):
    return Beam(n_el, fixed=(0, 1, 3 * n_el + 1))


def test_element_geometric_stiffness_is_the_textbook_matrix():
    """Full span: ``N/(30 L) [[36, 3L, -36, 3L], [3L, 4L^2, -3L, -L^2], ...]`` (Przemieniecki,
    *Theory of Matrix Structural Analysis*, 1968, eq. 15.13), per unit strain times EA."""
    h, EA = 0.7, 3.0
    c = element_constants(h, [Segment(0.0, h, 1.0, 0.0, EA, 1.0)])
    ref = np.zeros((6, 6))
    ref[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = EA / (30 * h) * np.array(
        [[36, 3 * h, -36, 3 * h], [3 * h, 4 * h**2, -3 * h, -h**2],
         [-36, -3 * h, 36, -3 * h], [3 * h, -h**2, -3 * h, 4 * h**2]])
    assert np.abs(c.K_geo - ref).max() < 1e-12 * np.abs(ref).max()


def test_patch_span_adds_its_own_axial_force_over_its_span():
    """A layer over ``[x1, x2]`` carries ``EA_layer eps0`` over that span only: its part of
    ``K_geo`` is ``EA_layer int_{x1}^{x2} phi_i' phi_j'``, the exact polynomial integral."""
    h, EA_b, EA_l, x1, x2 = 1.1, 2.0, 0.7, 0.2, 0.65
    beam = Segment(0.0, h, 1.0, 0.0, EA_b, 1.0)
    layer = Segment(x1, x2, 0.5, 0.0, EA_l, 0.3)
    both = element_constants(h, [beam, layer]).K_geo
    s = np.polynomial.Polynomial([0, 1 / h])
    dN = [p.deriv() for p in (1 - 3 * s**2 + 2 * s**3, h * (s - 2 * s**2 + s**3),
                              3 * s**2 - 2 * s**3, h * (s**3 - s**2))]
    G = np.array([[(a * b).integ()(x2) - (a * b).integ()(x1) for b in dN] for a in dN])
    T = [1, 2, 4, 5]
    assert np.abs(both[np.ix_(T, T)] - element_constants(h, [beam]).K_geo[np.ix_(T, T)]
                  - EA_l * G).max() < 1e-12 * EA_l * np.abs(G).max()


def _axially_loaded_frequencies(n_el, N, count=3):
    """Pinned-pinned beam under the axial tension N: bending frequencies (rad/s)."""
    b = _pinned(n_el)
    z = np.zeros(1)
    Mb, _, Kb, _ = local_matrices(b.const, z, z, z, z, z)
    eps0 = N / (b.const.K[3, 3] * b.const.L)  # EA = K[3,3] L
    K = b.matrix(Kb[0] + geometric_stiffness(b.const, eps0))
    w2 = scipy.linalg.eigh(K, b.matrix(Mb[0]), eigvals_only=True)
    bending = w2[w2 < 0.5 * np.pi**2 * 5.04e6 / RHOA / L**2]  # below the first axial mode
    return np.sqrt(bending[:count])


@pytest.mark.parametrize("N_over_Ncr", [-0.5, 0.8, 3.0])
def test_pinned_beam_under_axial_load_follows_the_closed_form(N_over_Ncr):
    """``omega_n^2 = omega_n0^2 (1 + N L^2 / (n^2 pi^2 EI))`` (exact for the Euler-Bernoulli
    beam; compression for N < 0). The error must fall at the Rayleigh-Ritz rate of the cubic
    Hermite element, 4 (fitted over 4, 8, 16 elements: measured 4.0). Its size: the elastic
    part's error of omega^2, (k h)^4 / 720 omega_n0^2 (k = n pi / L), over the loaded
    omega_n^2, i.e. a relative frequency error (k h)^4 / 1440 / (1 + N / N_n); measured
    0.99-1.00 of that at 16 elements for every n and load, bound 1.1."""
    Ncr = np.pi**2 * EI / L**2
    N = N_over_Ncr * Ncr
    n = np.arange(1, 4)
    exact = (n * np.pi / L) ** 2 * np.sqrt(EI / RHOA) * np.sqrt(1 + N * L**2 / (n**2 * np.pi**2 * EI))
    ns = [4, 8, 16]
    err = np.array([np.abs(_axially_loaded_frequencies(m, N) - exact) / exact for m in ns])
    assert np.all(err[-1] <= 1.1 * (n * np.pi / 16) ** 4 / 1440 / (1 + N / (n**2 * Ncr)))
    assert _rate(ns, err[:, 2]) == pytest.approx(4.0, abs=0.25)


def test_without_geometric_stiffness_the_loaded_beam_fails_the_closed_form():
    """The same check with ``K_geo`` left out is off by the load term itself (~40 % at
    N = 3 N_cr, mode 3): the closed-form check above can fail."""
    Ncr = np.pi**2 * EI / L**2
    exact3 = (3 * np.pi / L) ** 2 * np.sqrt(EI / RHOA) * np.sqrt(1 + 3 * Ncr * L**2 / (9 * np.pi**2 * EI))
    assert abs(_axially_loaded_frequencies(16, 0.0)[2] - exact3) / exact3 > 0.1


def test_euler_buckling_load_from_the_geometric_eigenproblem():
    """``(K - P K_G1) phi = 0``, ``K_G1`` per unit compressive force: smallest ``P`` is
    ``pi^2 EI / L^2`` (pinned-pinned), higher ones ``n^2`` times it. From above
    (Rayleigh-Ritz), fitted rate 4, and within 1.1 (k h)^4 / 720 (the cubic element's
    eigenvalue error; measured 0.98-1.00 of it at 16 elements)."""
    def loads(n_el):
        b = _pinned(n_el)
        EA = b.const.K[3, 3] * b.const.L
        K = b.matrix(b.const.K)
        KG1 = b.matrix(geometric_stiffness(b.const, 1.0 / EA))
        T = np.abs(np.diag(KG1)) > 0  # transverse DOF (K_G1 has no axial part)
        P = scipy.linalg.eigh(K[np.ix_(T, T)], KG1[np.ix_(T, T)], eigvals_only=True)
        return P[:3]
    exact = np.pi**2 * EI / L**2 * np.arange(1, 4) ** 2
    ns = [4, 8, 16]
    err = np.array([(loads(n) - exact) / exact for n in ns])
    assert np.all(err > 0)  # Rayleigh-Ritz: from above
    assert np.all(err[-1] <= 1.1 * (np.arange(1, 4) * np.pi / 16) ** 4 / 720)
    assert _rate(ns, err[:, 0]) == pytest.approx(4.0, abs=0.25)


# --- centrifugal stiffening of a rotating clamped cantilever --------------------------------
def _southwell_exact() -> float:
    """Southwell coefficient ``K1 = d omega_1^2 / d Omega^2`` at ``Omega = 0``: by first-order
    perturbation ``int_0^1 (1 - xi^2)/2 w'^2 / int_0^1 w^2`` (``rhoA Omega^2 L^2 (1 - xi^2)/2``
    the centrifugal axial force) for the exact first clamped-free mode ``w``; mpmath, 25 digits."""
    mpmath.mp.dps = 25
    b = mpmath.findroot(lambda x: mpmath.cos(x) * mpmath.cosh(x) + 1, 1.875)
    sg = (mpmath.cosh(b) + mpmath.cos(b)) / (mpmath.sinh(b) + mpmath.sin(b))
    dw = lambda x: b * (mpmath.sinh(b * x) + mpmath.sin(b * x) - sg * (mpmath.cosh(b * x) - mpmath.cos(b * x)))  # noqa: E731
    w = lambda x: mpmath.cosh(b * x) - mpmath.cos(b * x) - sg * (mpmath.sinh(b * x) - mpmath.sin(b * x))  # noqa: E731
    return float(mpmath.quad(lambda x: (1 - x**2) / 2 * dw(x) ** 2, [0, 1])
                 / mpmath.quad(lambda x: w(x) ** 2, [0, 1]))


def _rotating_first_frequency2(n_el, Omega, in_plane, EA, gs=True):
    """omega_1^2 of a cantilever clamped at the hub (radius 0), spinning at Omega.

    The axial force comes from the element's own centrifugal load: the steady rotating
    response ``(K - Omega^2 M_spin) u = Omega^2 P_cf``, element strains ``eps0`` and
    ``eps0 K_geo``. ``in_plane``: the planar element's full rotating operator (the bending is
    chordwise: centrifugal softening ``-Omega^2 M_spin`` and Coriolis ``2 Omega G``);
    otherwise only ``K + K_G`` with ``M`` (flapwise bending: the centrifugal force has no
    component along a flapwise deflection, so no softening).
    """
    b = Beam(n_el, fixed=(0, 1, 2), EA=EA)
    # element e's frame: origin at radius r0 = e h on the X axis (theta = 0 at this instant),
    # origin acceleration -Omega^2 r0 (centripetal)
    r0 = np.arange(n_el) * b.const.L
    z, W = np.zeros(n_el), np.full(n_el, Omega)
    Mb, Cb, Kb, Pb = local_matrices(b.const, z, W, z, -Omega**2 * r0, z)
    Kr = b.matrix(Kb)
    u = np.linalg.solve(Kr, b.vector(Pb))
    KG = b.matrix(geometric_stiffness(b.const, axial_strain(b.const, b.element_values(u)))) * gs
    M = b.matrix(Mb)
    if not in_plane:
        w2 = scipy.linalg.eigh(b.matrix(b.const.K) + KG, M, eigvals_only=True)
        return w2[0]
    K, C = Kr + KG, b.matrix(Cb)
    n = K.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    lam = np.linalg.eigvals(A)
    return float(np.min(np.abs(lam.imag[lam.imag > 0])) ** 2)


def _southwell(n_el, in_plane, EA=5.04e6, gs=True):
    """FE Southwell coefficient ``d omega_1^2 / d Omega^2`` at ``Omega = 0``: ``k(Omega) = (omega_1^2(Omega) -
    omega_1^2(0)) / Omega^2 = K1 + c Omega^2 + ...`` at Omega = 0.02 and 0.04 omega_1, the
    ``c`` term removed by Richardson extrapolation (``(4 k(a) - k(2a)) / 3``; the remainder,
    O(Omega^4), is ~1e-7 of K1)."""
    w0 = _rotating_first_frequency2(n_el, 0.0, in_plane, EA, gs)
    k = [(_rotating_first_frequency2(n_el, a, in_plane, EA, gs) - w0) / a**2
         for a in (0.02 * np.sqrt(w0), 0.04 * np.sqrt(w0))]
    return (4.0 * k[0] - k[1]) / 3.0


def test_southwell_coefficient_reference_is_the_literature_value():
    """The exact first-mode Southwell coefficient (zero hub radius, uniform beam) is 1.193
    (Wright, Smith, Thresher & Wang, J. Appl. Mech. 49 (1982) 197, Table 1)."""
    assert _southwell_exact() == pytest.approx(1.193, abs=5e-4)


def test_flapwise_southwell_coefficient_converges_to_the_exact_value():
    """Flapwise bending (geometric stiffness alone, axial force from the element's own
    centrifugal load): ``omega^2 = omega_0^2 + K1 Omega^2``, K1 = 1.19334. The element strain
    is the element mean of the exact axial force (linear axial elements are nodally exact),
    so the error of K1 falls as h^2 (fitted over 4, 8, 16 elements: measured 2.0)."""
    exact = _southwell_exact()
    ns = [4, 8, 16]
    err = np.array([abs(_southwell(n, in_plane=False) - exact) / exact for n in ns])
    assert err[-1] < 3e-3
    assert _rate(ns, err) == pytest.approx(2.0, abs=0.2)


#: Axial stiffness of the in-plane test beam: EA L^2/EI = 1.3e8, omega_1/omega_axial = 6e-4.
#: The Coriolis coupling to the axial modes shifts the in-plane coefficient by a term of order
#: (omega_1/omega_axial)^2: measured 7e-4 of K1 - 1 at the 100x softer beam, 4e-7 here.
EA_RIGID = 5.04e8


def test_in_plane_southwell_coefficient_is_the_flapwise_one_minus_one():
    """The planar linkage's links bend in the plane of rotation (chordwise), where the
    centrifugal force also softens by ``-Omega^2`` per unit mass: ``K1_chord = K1 - 1 =
    0.19334`` for an axially rigid beam. This is what the model's rotating links see, so
    it is tested with the element's full rotating operator (softening ``-Omega^2 M_spin``,
    Coriolis ``2 Omega G``, centrifugal load). The discretisation error falls as h^2
    (fitted over 4, 8, 16 elements: measured 2.1) and is below 5e-3 of K1 - 1 at 16
    elements (measured 4.9e-3 = the flapwise 9.5e-4 absolute over 0.193)."""
    exact = _southwell_exact() - 1.0
    ns = [4, 8, 16]
    err = np.array([abs(_southwell(n, in_plane=True, EA=EA_RIGID) - exact) / exact for n in ns])
    assert err[-1] < 5e-3
    assert _rate(ns, err) == pytest.approx(2.0, abs=0.2)


@pytest.mark.parametrize("in_plane,expected", [(False, 0.0), (True, -1.0)])
def test_without_geometric_stiffness_no_centrifugal_stiffening(in_plane, expected):
    """Leaving ``K_geo`` out (the paper's KED) gives coefficient 0 flapwise and -1 in-plane
    (softening only, to the Coriolis part): the Southwell checks above can fail."""
    assert _southwell(16, in_plane, EA=EA_RIGID, gs=False) == pytest.approx(expected, abs=1e-3)
