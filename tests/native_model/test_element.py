"""Runtime element (``native_model.element``): closed forms, exact partial-span integrals,
defining properties of the matrices, and an energy-free point-mass truth.

Inputs are random, of order one (dimensionless units), so the checks hold for any
consistent unit system. Unless stated otherwise the tolerance is 1e-12 relative to the
largest entry of the reference: the generated code evaluates each entry with a few dozen
floating-point operations (rounding ~1e-15), and any formula error is of order one.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from native_model.element import (
    EndMasses,
    PiezoCoupling,
    Segment,
    element_constants,
    element_constants_many,
    local_matrices,
)
from native_model.symbolic.sample import random_element

RTOL = 1e-12
P = np.polynomial.Polynomial
AX, TR = [0, 3], [1, 2, 4, 5]


def _rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max()


@pytest.fixture
def rng():
    return np.random.default_rng(20240601)


def _uniform(rng):
    L = rng.uniform(0.5, 1.5)
    rhoA, rhoI, EA, EI = rng.uniform(0.5, 1.5, 4)
    return L, Segment(0.0, L, rhoA, rhoI, EA, EI)


# --- textbook closed forms of the Euler-Bernoulli frame element ------------------------
def test_full_element_matches_textbook_frame_element(rng):
    """Consistent mass with rotary inertia and stiffness (e.g. Przemieniecki, *Theory of Matrix
    Structural Analysis*, 1968, ch. 11; Cook et al., *Concepts and Applications of FEA*)."""
    L, seg = _uniform(rng)
    c = element_constants(L, [seg])
    Ma = seg.rhoA * L / 6 * np.array([[2, 1], [1, 2]])
    Mt = seg.rhoA * L / 420 * np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L**2, 13 * L, -3 * L**2],
                                        [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L**2, -22 * L, 4 * L**2]])
    Mr = seg.rhoI / (30 * L) * np.array([[36, 3 * L, -36, 3 * L], [3 * L, 4 * L**2, -3 * L, -L**2],
                                        [-36, -3 * L, 36, -3 * L], [3 * L, -L**2, -3 * L, 4 * L**2]])
    Ka = seg.EA / L * np.array([[1, -1], [-1, 1]])
    Kt = seg.EI / L**3 * np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                                   [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L**2, -6 * L, 4 * L**2]])
    M, K = np.zeros((6, 6)), np.zeros((6, 6))
    M[np.ix_(AX, AX)], M[np.ix_(TR, TR)] = Ma, Mt + Mr
    K[np.ix_(AX, AX)], K[np.ix_(TR, TR)] = Ka, Kt
    assert _rel(c.M, M) < RTOL
    assert _rel(c.M_spin, M) < RTOL  # no end masses: M_spin == M
    assert _rel(c.K, K) < RTOL
    # load vectors: int phi, int x phi, int phi' over [0, L]
    int_v = np.array([0, L / 2, L**2 / 12, 0, L / 2, -L**2 / 12])
    int_u = np.array([L / 2, 0, 0, L / 2, 0, 0])
    int_xu = np.array([L**2 / 6, 0, 0, L**2 / 3, 0, 0])
    int_xv = np.array([0, 3 * L**2 / 20, L**3 / 30, 0, 7 * L**2 / 20, -L**3 / 20])
    int_dv = np.array([0, -1, 0, 0, 1, 0])
    assert _rel(c.P_x, seg.rhoA * int_u) < RTOL
    assert _rel(c.P_y, seg.rhoA * int_v) < RTOL
    assert _rel(c.P_cf, seg.rhoA * int_xu) < RTOL
    assert _rel(c.P_tan, seg.rhoA * int_xv + seg.rhoI * int_dv) < RTOL


# --- partial spans vs exact polynomial integration -------------------------------------
def _shape_polys(L):
    """phi_i(x) of eq. (1) as numpy Polynomials in x."""
    s = P([0, 1 / L])
    one = P([1])
    zero = P([0])
    return [one - s, 1 - 3 * s**2 + 2 * s**3, L * (s - 2 * s**2 + s**3),
            s, 3 * s**2 - 2 * s**3, L * (s**3 - s**2)], zero


def _int(p, x1, x2):
    F = p.integ()
    return F(x2) - F(x1)


def _reference(L, seg):
    """Segment constants from exact antiderivatives of the shape-function products."""
    phi, _ = _shape_polys(L)
    dphi = [p.deriv() for p in phi]
    ddphi = [p.deriv(2) for p in phi]
    x = P([0, 1])
    a, b = seg.x1, seg.x2
    M, G, K = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            same = (i in AX) == (j in AX)
            if same:
                M[i, j] = seg.rhoA * _int(phi[i] * phi[j], a, b)
            if i in TR and j in TR:
                M[i, j] += seg.rhoI * _int(dphi[i] * dphi[j], a, b)
                K[i, j] = seg.EI * _int(ddphi[i] * ddphi[j], a, b)
            if i in AX and j in AX:
                K[i, j] = seg.EA * _int(dphi[i] * dphi[j], a, b)
            if i in AX and j in TR:
                G[i, j] = -seg.rhoA * _int(phi[i] * phi[j], a, b)
            if i in TR and j in AX:
                G[i, j] = seg.rhoA * _int(phi[i] * phi[j], a, b)
    ip = np.array([_int(p, a, b) for p in phi])
    ixp = np.array([_int(x * p, a, b) for p in phi])
    idp = np.array([_int(p, a, b) for p in dphi])
    ax, tr = np.isin(np.arange(6), AX), np.isin(np.arange(6), TR)
    return {"M": M, "G": G, "K": K, "P_x": seg.rhoA * ip * ax, "P_y": seg.rhoA * ip * tr,
            "P_cf": seg.rhoA * ixp * ax, "P_tan": (seg.rhoA * ixp + seg.rhoI * idp) * tr}


@pytest.mark.parametrize("span", ["random", "short", "at_left_node", "at_right_node"])
def test_partial_span_matches_exact_polynomial_integral(rng, span):
    """A segment over [x1, x2] inside the element, including a very short one (1e-4 L).

    The reference subtracts antiderivatives, F(x2) - F(x1), and so loses about
    log10(L/(x2 - x1)) digits; its error is ~eps L/(x2 - x1) relative. The tolerance is
    1e-12 times max(1, L/(x2 - x1)) for that reason (the generated Gauss rule on
    [x1, x2] has no such cancellation).
    """
    L, full = _uniform(rng)
    x1, x2 = {"random": np.sort(rng.uniform(0, L, 2)), "short": (0.37 * L, 0.37 * L + 1e-4 * L),
              "at_left_node": (0.0, 0.3 * L), "at_right_node": (0.6 * L, L)}[span]
    seg = Segment(float(x1), float(x2), full.rhoA, full.rhoI, full.EA, full.EI)
    c = element_constants(L, [seg])
    ref = _reference(L, seg)
    tol = RTOL * max(1.0, L / (x2 - x1))
    for name, value in ref.items():
        assert _rel(getattr(c, name), value) < tol, name


def test_segments_superpose(rng):
    """Splitting a uniform segment at any point changes nothing (energies are additive in x)."""
    L, seg = _uniform(rng)
    a = float(rng.uniform(0.1, 0.9) * L)
    parts = [Segment(0.0, a, seg.rhoA, seg.rhoI, seg.EA, seg.EI),
             Segment(a, L, seg.rhoA, seg.rhoI, seg.EA, seg.EI)]
    one, two = element_constants(L, [seg]), element_constants(L, parts)
    for name in ("M", "M_spin", "G", "K", "P_x", "P_y", "P_cf", "P_tan"):
        assert _rel(getattr(two, name), getattr(one, name)) < RTOL, name


# --- defining properties ------------------------------------------------------------------
def _loaded_element(rng):
    L, beam = _uniform(rng)
    x1, x2 = 0.2 * L, 0.6 * L
    layer = Segment(x1, x2, *rng.uniform(0.5, 1.5, 4))
    act = PiezoCoupling(x1, x2, 1.0, 1.0, 0.1, 0.5, 0.6, "reverse", permittivity=1.0)
    sen = PiezoCoupling(x1, x2, 1.0, 1.0, 0.1, 0.5, 0.6, "same", patch_length=L, permittivity=1.0)
    masses = EndMasses(*rng.uniform(0.5, 1.5, 2), *rng.uniform(0.01, 0.1, 2))
    return L, element_constants(L, [beam, layer], masses, [act, act], [sen]), masses


def test_mass_symmetric_positive_definite_and_G_skew(rng):
    L, c, m = _loaded_element(rng)
    np.testing.assert_array_equal(c.M, c.M.T)
    np.testing.assert_array_equal(c.M_spin, c.M_spin.T)
    np.testing.assert_array_equal(c.G, -c.G.T)
    assert np.linalg.eigvalsh(c.M).min() > 0
    # M - M_spin is the rotary inertia of the end masses only
    np.testing.assert_allclose(c.M - c.M_spin, np.diag([0, 0, m.I_left, 0, 0, m.I_right]),
                               rtol=0, atol=RTOL * np.abs(c.M).max())


def test_free_element_stiffness_has_exactly_the_three_rigid_modes(rng):
    """K annihilates translation in x, in y, and rotation about node 1 (small angle:
    v = x * alpha, phi = alpha); the other three eigenvalues are clearly positive.
    Threshold 1e-12 of the largest eigenvalue: rounding of K entries of order one."""
    L, c, _ = _loaded_element(rng)
    rigid = np.array([[1, 0, 0, 1, 0, 0], [0, 1, 0, 0, 1, 0], [0, 0, 1, 0, L, 1]], float).T
    assert np.abs(c.K @ rigid).max() < RTOL * np.abs(c.K).max()
    ev = np.linalg.eigvalsh(c.K)
    small = np.abs(ev) < RTOL * ev.max()
    assert small.sum() == 3
    assert ev[~small].min() > 0


def test_piezo_rows_follow_input_order_and_poling(rng):
    """Each coupling fills its own row; reverse poling acts on bending DOFs only, same on axial."""
    L, beam = _uniform(rng)
    rev = PiezoCoupling(0.1 * L, 0.5 * L, 1.0, 1.0, 0.1, 0.5, 0.6, "reverse", L, 1.0)
    same = PiezoCoupling(0.1 * L, 0.5 * L, 1.0, 1.0, 0.1, 0.5, 0.6, "same", L, 1.0)
    c = element_constants(L, [beam], actuators=[rev, same], sensors=[same, rev])
    assert c.d_a.shape == (2, 6) and c.d_s.shape == (2, 6) and c.G_a.shape == (2,)
    np.testing.assert_array_equal(c.d_a[0, AX], 0)
    np.testing.assert_array_equal(c.d_a[1, TR], 0)
    np.testing.assert_array_equal(c.d_s[0, TR], 0)
    np.testing.assert_array_equal(c.d_s[1, AX], 0)
    # an axial actuator pushes the two nodes apart equally and oppositely
    assert c.d_a[1, 0] == -c.d_a[1, 3] != 0


# --- point masses: energy-free truth in the global frame ------------------------------------
def _R(theta):
    c, s = np.cos(theta), np.sin(theta)
    n = theta.shape[0]
    R = np.zeros((n, 6, 6))
    dR = np.zeros((n, 6, 6))
    for k in (0, 3):
        R[:, k, k], R[:, k, k + 1], R[:, k + 1, k], R[:, k + 1, k + 1] = c, s, -s, c
        dR[:, k, k], dR[:, k, k + 1], dR[:, k + 1, k], dR[:, k + 1, k + 1] = -s, c, -c, -s
    R[:, 2, 2] = R[:, 5, 5] = 1.0
    d2R = -R.copy()
    d2R[:, 2, 2] = d2R[:, 5, 5] = 0.0
    return R, dR, d2R


def test_point_masses_reduce_to_newton_in_the_global_frame(rng):
    """A massless, stiffless element carrying m_L, m_R, I_L, I_R, transformed with eq. (16)
    (delta = R q): M^e = diag(m, m, I), C^e = K^e = 0, and P^e = -(m a, I ddtheta) with a
    the absolute acceleration of the rigid end point -- Newton's law, no energy used.
    Tolerance 1e-12 relative to the largest force: a handful of rounded operations."""
    n = 16
    L = rng.uniform(0.5, 1.5)
    mL, mR, IL, IR = rng.uniform(0.5, 1.5, 4)
    c = element_constants(L, [Segment(0.0, L, 0.0, 0.0, 0.0, 0.0)], EndMasses(mL, mR, IL, IR))
    th, w, al, ax, ay = (rng.uniform(-3, 3, n) for _ in range(5))
    Mb, Cb, Kb, Pb = local_matrices(c, th, w, al, ax, ay)
    R, dR, d2R = _R(th)
    Rd = w[:, None, None] * dR
    Rdd = al[:, None, None] * dR + (w * w)[:, None, None] * d2R
    RT = np.swapaxes(R, 1, 2)
    Me = RT @ Mb @ R
    Ce = RT @ Cb @ R + 2 * RT @ Mb @ Rd
    Ke = RT @ Kb @ R + RT @ Mb @ Rdd + RT @ Cb @ Rd
    Pe = np.einsum("nij,nj->ni", RT, Pb)
    scale = max(mL, mR) * (1 + np.abs(w).max() ** 2 + np.abs(al).max())
    np.testing.assert_allclose(Me, np.broadcast_to(np.diag([mL, mL, IL, mR, mR, IR]), Me.shape),
                               rtol=0, atol=RTOL * max(mL, mR))
    np.testing.assert_allclose(Ce, 0, atol=RTOL * scale)
    np.testing.assert_allclose(Ke, 0, atol=RTOL * scale)
    # absolute accelerations of the rigid end points (node 1 is the frame origin)
    cs, sn = np.cos(th), np.sin(th)
    aB = np.stack([ax - al * L * sn - w**2 * L * cs, ay + al * L * cs - w**2 * L * sn], axis=1)
    expected = -np.column_stack([mL * ax, mL * ay, IL * al, mR * aB[:, 0], mR * aB[:, 1], IR * al])
    np.testing.assert_allclose(Pe, expected, rtol=0, atol=RTOL * scale * (1 + L))


# --- API behaviour ------------------------------------------------------------------------------
def test_local_matrices_is_vectorised_over_states(rng):
    """A batch of states gives what each state gives alone. (The values themselves are
    checked against the Lagrangian oracle in test_codegen.py, not against a copy of the
    formulas.)"""
    L, c, _ = _loaded_element(rng)
    states = [rng.uniform(-2, 2, 7) for _ in range(5)]
    batch = local_matrices(c, *states)
    assert [a.shape for a in batch] == [(7, 6, 6)] * 3 + [(7, 6)]
    for k in range(7):
        single = local_matrices(c, *(np.array([s[k]]) for s in states))
        for b, s in zip(batch, single):
            np.testing.assert_allclose(b[k], s[0], rtol=1e-15, atol=0)


def test_importing_the_element_does_not_import_casadi():
    code = "import sys, native_model.element; sys.exit('casadi' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def _patch(x1=0.1, x2=0.2, poling="reverse", patch_length=0.1, permittivity=1e-10):
    return PiezoCoupling(x1, x2, 1, 1, 0.1, 0.5, 0.6, poling, patch_length, permittivity)


# Each message names the offending item (one-line errors naming what is wrong).
@pytest.mark.parametrize("kwargs,match", [
    ({"L": 0.0}, "positive"),
    ({"segments": []}, "at least one segment"),
    ({"segments": [Segment(0.0, 2.0, 1, 1, 1, 1)]}, "^segments\\[0\\]: need 0 <= x1 < x2 <= L"),
    ({"segments": [Segment(0.0, 1.0, 1, 1, 1, 1), Segment(0.5, 0.5, 1, 1, 1, 1)]},
     "^segments\\[1\\]"),                                    # zero length
    ({"actuators": [_patch(x2=1.5)]}, "^actuators\\[0\\]: need"),
    ({"sensors": [_patch(x1=-0.1)]}, "^sensors\\[0\\]: need"),
    ({"actuators": [_patch(poling="sideways")]}, "^actuators\\[0\\]: poling"),
    ({"sensors": [_patch(poling="sideways")]}, "^sensors\\[0\\]: poling"),
    ({"sensors": [_patch(patch_length=0.0, permittivity=0.0)]}, "patch_length"),
    ({"sensors": [_patch(patch_length=0.0)]}, "^sensors\\[0\\]: patch_length"),
    ({"sensors": [_patch(permittivity=0.0)]}, "^sensors\\[0\\]: patch_length"),
])
def test_bad_input_raises(kwargs, match):
    args = {"L": 1.0, "segments": [Segment(0.0, 1.0, 1, 1, 1, 1)]} | kwargs
    with pytest.raises(ValueError, match=match):
        element_constants(**args)


def test_many_elements_in_one_pass_equal_one_by_one(rng):
    """The batched evaluation is the same arithmetic per entry: equal to the last bit."""
    elements = [random_element(rng, p, q).runtime_args()
                for p, q in (("reverse", "same"), ("same", "reverse"), ("reverse", "reverse"))]
    elements.append((1.0, [Segment(0.0, 1.0, 1, 1, 1, 1)]))  # defaults for the rest
    many = element_constants_many(elements)
    for args, got in zip(elements, many):
        one = element_constants(*args)
        for name in ("M", "M_spin", "G", "K", "P_x", "P_y", "P_cf", "P_tan", "d_a", "d_s", "G_a"):
            np.testing.assert_array_equal(getattr(got, name), getattr(one, name), err_msg=name)
    assert element_constants_many([]) == []
    with pytest.raises(ValueError, match="element 1: "):
        element_constants_many([elements[0], (0.0, [Segment(0.0, 1.0, 1, 1, 1, 1)])])
    with pytest.raises(ValueError, match="element 0: need"):        # one argument too many
        element_constants_many([(*elements[0], ())])
