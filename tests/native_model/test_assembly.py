"""Assembly of the linkage (eq. 16-19) and of single beams with the same scatter code."""

import numpy as np
import pytest
import scipy.linalg

from native_model.assembly import assemble, build_model, rotation
from native_model.element import Segment, element_constants, local_matrices
from native_model.lincomb import Pattern, RotatedBlock, matrix_block_columns, matrix_lincomb
from native_model.mesh import build_mesh
from native_model.output_operators import PointDisplacement
from native_model.parameters import beam_section, patch_section

# Aluminium strip 1 m long (values only set the scale; the analytic ratios are exact)
L, RHOA, EI, EA = 1.0, 0.2025, 37.8, 5.04e6


def _beam(n_el, bc):
    """A straight beam of n_el elements built with the linkage's element and scatter code.

    bc: 'pinned' (v = 0 at both ends, u = 0 at the left) or 'clamped' (left end clamped).
    Returns the frozen stiffness and mass matrices of the free DOF.
    """
    h = L / n_el
    const = element_constants(h, [Segment(0.0, h, RHOA, 0.0, EA, EI)])
    z = np.zeros(1)
    Mb, _, Kb, _ = local_matrices(const, z, z, z, z, z)
    fixed = {0, 1, 2} if bc == "clamped" else {0, 1, 3 * n_el + 1}
    free = [d for d in range(3 * (n_el + 1)) if d not in fixed]
    num = {d: i for i, d in enumerate(free)}
    ground = len(free)
    edofs = np.array([[num.get(3 * e + k, ground) for k in range(6)] for e in range(n_el)])
    pattern = Pattern.of_mesh(edofs, len(free))
    group = np.zeros(n_el, int)

    def glob(X):  # one group, the beam along +X (theta = 0)
        op = matrix_lincomb(pattern, [matrix_block_columns(pattern, edofs, np.broadcast_to(X[0], (n_el, 6, 6)),
                                                           group, 1, 0)], 9)
        co = np.zeros((1, 9))
        RotatedBlock(0, ("beam",)).coefficients(co, np.ones((1, 1)), np.zeros((1, 1)))
        return op.dense(co)[0]

    return glob(Kb), glob(Mb)


def _bending_freqs(n_el, bc, count):
    K, M = _beam(n_el, bc)
    w = np.sqrt(scipy.linalg.eigvalsh(K, M))
    # the first axial mode, pi/2 sqrt(EA/rhoA)/L ~ 7.8e3 rad/s, lies above bending mode 3 (~1.2e3)
    return w[:count]


def _check_against(w, exact, k, h):
    """Rayleigh-Ritz bounds from above; the consistent-mass cubic Hermite element's leading
    frequency error is (k h)^4 / 1440 (k the wavenumber), so the relative error must lie in
    (0, 1.2 (k h)^4 / 1440] (20 % for the next-order terms, measured < 3 % here)."""
    rel = (w - exact) / exact
    assert np.all(rel > 0)
    assert np.all(rel <= 1.2 * (k * h) ** 4 / 1440), (rel, (k * h) ** 4 / 1440)


def test_pinned_pinned_beam_against_euler_bernoulli():
    """omega_n = (n pi / L)^2 sqrt(EI / rhoA) (simply supported Euler-Bernoulli beam)."""
    exact = (np.arange(1, 4) * np.pi / L) ** 2 * np.sqrt(EI / RHOA)
    _check_against(_bending_freqs(16, "pinned", 3), exact, np.arange(1, 4) * np.pi / L, L / 16)


def test_clamped_free_beam_against_euler_bernoulli():
    """omega_n = (beta_n L)^2 sqrt(EI / rhoA / L^4), beta_n L roots of cos x cosh x = -1."""
    from scipy.optimize import brentq
    roots = [brentq(lambda x: np.cos(x) * np.cosh(x) + 1, a, a + 1.5) for a in (1.0, 4.0, 7.2)]
    exact = np.array(roots) ** 2 * np.sqrt(EI / RHOA) / L**2
    _check_against(_bending_freqs(16, "clamped", 3), exact, np.array(roots) / L, L / 16)


def test_beam_convergence_rate_is_fourth_order():
    """Fitted rate of the frequency error under h-refinement: 4 for cubic Hermite elements."""
    exact = (3 * np.pi / L) ** 2 * np.sqrt(EI / RHOA)
    ns = np.array([4, 8, 16])
    err = [abs(_bending_freqs(n, "pinned", 3)[2] - exact) / exact for n in ns]
    rate = np.polyfit(np.log(1.0 / ns), np.log(err), 1)[0]
    assert rate == pytest.approx(4.0, abs=0.2)


def test_paper_mesh_has_30_dof(paper_cfg):
    assert build_mesh(paper_cfg).n_dof == 30
    names = build_mesh(paper_cfg).dof_names
    assert len(set(names)) == 30 and "A.X" in names and "coupler.n2.Y" in names
    assert "crank.n0.X" not in names and "follower.n0.phi" in names


def test_total_mass_of_free_linkage(paper_cfg):
    """A rigid unit translation of every node: t^T M t = links + patch layers + joint masses."""
    model = build_model(paper_cfg, build_mesh(paper_cfg, "paper", supports=False))
    M = assemble(model, [0.7], 0.0, damping="none").M[0]
    total = sum(beam_section(paper_cfg, l).rhoA * paper_cfg.links[l].length for l in ("crank", "coupler", "follower"))
    total += sum(patch_section(paper_cfg, p).rhoA * p.length for p in paper_cfg.patches)
    total += paper_cfg.joint_masses.A_kg + paper_cfg.joint_masses.B_kg
    for axis in "XY":
        t = np.array([1.0 if n.endswith("." + axis) else 0.0 for n in model.dof_names])
        assert t @ M @ t == pytest.approx(total, rel=1e-12)


def test_frozen_matrices_symmetric_and_definite(paper_cfg):
    s = assemble(build_model(paper_cfg), np.radians([0, 135]), 0.0, damping="none")
    for M, K in zip(s.M, s.K):
        assert np.allclose(M, M.T, rtol=0, atol=1e-14 * np.abs(M).max())
        assert np.allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max())
        assert np.linalg.eigvalsh(M).min() > 0 and np.linalg.eigvalsh(K).min() > 0


def test_running_system_reduces_to_frozen_at_zero_speed(paper_cfg):
    model = build_model(paper_cfg)
    s = assemble(model, [1.0], 0.0, damping="none")
    assert np.allclose(s.K, s.K_structural) and np.allclose(s.C, 0) and np.allclose(s.P, 0)


def test_rotation_derivatives_by_differences():
    th = np.array([0.3, 2.0])
    h = 1e-4  # central differences: truncation ~h^2 = 1e-8, round-off ~1e-16/h^2 = 1e-8
    d1 = (rotation(th + h) - rotation(th - h)) / (2 * h)
    d2 = (rotation(th + h) - 2 * rotation(th) + rotation(th - h)) / h**2
    assert np.allclose(d1, rotation(th, 1), atol=1e-7)
    assert np.allclose(d2, rotation(th, 2), atol=1e-6)


def test_actuator_column_is_a_couple_pair_with_patch_end_nodes(paper_cfg):
    """With nodes at the patch ends, int phi'' = phi(x2) - phi(x1): D_a is -M/V on the rotation
    of the far end and +M/V on the near end, M/V = e31 b (h_b + h_a) (DESIGN.md equivalent load)."""
    model = build_model(paper_cfg, 8)
    Da = assemble(model, [0.4], 0.0, damping="none").D_a[0]
    for i, p in enumerate(paper_cfg.actuators):
        st = model.mesh.stations[p.link]
        k1, k2 = int(np.argmin(abs(st - p.start))), int(np.argmin(abs(st - p.end)))
        MV = paper_cfg.e31(paper_cfg.materials.actuator) * p.width * (paper_cfg.links[p.link].thickness + p.layer_thickness)
        col = np.zeros(model.n_dof)
        col[model.mesh.dof(f"{p.link}.n{k2}.phi")] = -MV
        col[model.mesh.dof(f"{p.link}.n{k1}.phi")] = +MV
        assert np.allclose(Da[:, i], col, rtol=1e-12, atol=1e-12 * MV)


def test_coupler_midpoint_interpolation_at_a_node(paper_cfg):
    """On the paper mesh the coupler midpoint is node coupler.n2: interpolation returns q there."""
    model = build_model(paper_cfg)
    q = np.random.default_rng(1).normal(size=model.n_dof)
    d = PointDisplacement(model.mesh, model.fourbar, "coupler", 0.5 * paper_cfg.links.coupler.length).displacement(q, [0.3])[0]
    assert np.allclose(d, [q[model.mesh.dof("coupler.n2.X")], q[model.mesh.dof("coupler.n2.Y")]])


def test_point_displacement_reproduces_a_cubic_field_between_nodes(paper_cfg):
    """The elements interpolate the axial displacement linearly and the transverse one by cubic
    Hermite functions, so a field with ``U(s)`` linear and ``V(s)`` cubic along the coupler (set at
    its nodes, with the slope ``V'`` as the rotation, in fixed-frame components) is returned
    exactly at any station between the nodes, at any crank angle; only rounding remains."""
    model = build_model(paper_cfg)
    th1 = 0.7
    theta = model.fourbar.links(np.array([th1]), 0.0)["coupler"].angle[0]
    c, sn = np.cos(theta), np.sin(theta)

    def U(s):
        return 1e-4 + 2e-3 * s

    def V(s):
        return 3e-4 * s - 2e-3 * s**2 + 5e-3 * s**3

    def dV(s):
        return 3e-4 - 4e-3 * s + 1.5e-2 * s**2

    q = np.zeros(model.n_dof + 1)                                  # last: the ground slot
    for el, dofs in zip(model.mesh.elements, model.mesh.element_dofs):
        if el.link == "coupler":
            for s, nd in ((el.s0, dofs[:3]), (el.s1, dofs[3:])):
                q[nd] = [c * U(s) - sn * V(s), sn * U(s) + c * V(s), dV(s)]
    q = q[:-1]
    L = paper_cfg.links.coupler.length
    for s in L * np.array([0.07, 0.31, 0.5, 0.62, 0.93]):
        want = [c * U(s) - sn * V(s), sn * U(s) + c * V(s)]
        got = PointDisplacement(model.mesh, model.fourbar, "coupler", s).displacement(q, [th1])[0]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-17)


def test_free_linkage_has_five_zero_frequency_modes_which_modal_damping_leaves_undamped(paper_cfg):
    """Without the clamp at O and the pin at C the linkage is an open chain of three links pinned
    at A and B: three rigid-body modes and the two joint rotations, five frozen frequencies zero
    to round-off (measured <= 3e-3 rad/s, from omega^2 ~ eps omega_max^2 of either sign) below
    the first elastic one (572 rad/s). Modal
    damping ``M Phi diag(2 zeta omega) Phi^T M`` gives them no damping: C is finite and a rigid
    translation feels no damping force (measured 7.8e-8 of |C| |v|: the round-off frequencies)."""
    from native_model.assembly import frozen_frequencies_rad
    from native_model.mesh import build_mesh
    free = build_model(paper_cfg, build_mesh(paper_cfg, "paper", supports=False))
    w = frozen_frequencies_rad(free, [0.3])[0]
    assert np.all(w[:5] < 1e-2) and w[5] > 500.0
    C = assemble(free, [0.3], 0.0, damping="modal", ratio=paper_cfg.model.damping_ratio).C[0]
    v = np.array([1.0 if n.endswith(".X") else 0.0 for n in free.mesh.dof_names])   # shift along X
    assert np.all(np.isfinite(C))
    assert np.abs(C @ v).max() <= 1e-6 * np.abs(C).max() * np.abs(v).max()


def test_modal_damping_series_equals_the_eigen_decomposition(paper_cfg):
    """The modal damping matrix from its Fourier series in the crank angle equals the one from
    the eigen-decomposition at random angles to MODAL_DAMPING_RTOL of its largest entry (the
    series converges spectrally: measured 3e-13 with 48 harmonics, 1.4e-5 with 16), and the
    assembled damping is that matrix times the ratio. The same check fails a series of 8
    harmonics (the sampled matrix function is smooth but not that smooth: measured 2e-3)."""
    from native_model.assembly import (
        MODAL_DAMPING_RTOL,
        PeriodicSeries,
        _modal_damping_at,
        modal_damping_matrix,
        modal_damping_series,
    )
    model = build_model(paper_cfg)
    series = modal_damping_series(model)
    assert series is not None and series.error <= MODAL_DAMPING_RTOL
    th = np.random.default_rng(3).uniform(-4.0, 10.0, 40)
    ref = assemble(model, th, 0.0, damping="none")
    direct = modal_damping_matrix(ref.M, ref.K_structural, 1.0)
    scale = np.abs(direct).max()
    assert np.abs(series(th) - direct).max() <= MODAL_DAMPING_RTOL * scale
    ratio = 0.037
    C = assemble(model, th, 0.0, damping="modal", ratio=ratio).C
    assert np.abs(C - ref.C - ratio * direct).max() <= MODAL_DAMPING_RTOL * ratio * scale
    coarse, _ = PeriodicSeries.interpolate(_modal_damping_at(model, np.arange(17) * 2 * np.pi / 17))
    assert np.abs(PeriodicSeries(coarse, 0.0)(th) - direct).max() > 100 * MODAL_DAMPING_RTOL * scale


def test_trigonometric_interpolant_of_a_trigonometric_polynomial_is_the_polynomial():
    """``PeriodicSeries.interpolate`` of a matrix function that is a trigonometric polynomial of
    degree H, sampled at 2H + 1 angles, returns its coefficients ``[a_0, a_1 .. a_H, b_1 .. b_H]``
    and H, and the series equals the function at any angle (round-off: measured 5.8e-16 of the
    largest coefficient, tol 1e-13)."""
    from native_model.assembly import PeriodicSeries
    rng = np.random.default_rng(11)
    H = 3
    coef = rng.normal(size=(2 * H + 1, 2, 3))
    h = np.arange(1, H + 1)

    def f(th):
        return (coef[0] + np.einsum("nh,hij->nij", np.cos(np.outer(th, h)), coef[1:H + 1])
                + np.einsum("nh,hij->nij", np.sin(np.outer(th, h)), coef[H + 1:]))
    n = 2 * H + 1
    got, degree = PeriodicSeries.interpolate(f(np.arange(n) * 2 * np.pi / n))
    assert degree == H
    np.testing.assert_allclose(got, coef, rtol=0, atol=1e-13 * np.abs(coef).max())
    th = rng.uniform(-4.0, 10.0, 9)
    np.testing.assert_allclose(PeriodicSeries(got, 0.0)(th), f(th), rtol=0, atol=1e-13 * np.abs(coef).max())


def test_modal_damping_series_doubles_its_harmonics_once(paper_cfg, monkeypatch):
    """Starting from 24 harmonics (measured error above MODAL_DAMPING_RTOL) the series doubles
    them once: 48 harmonics, 97 coefficients, error 1.3e-13 (measured) within the tolerance;
    starting from 16, 32 still miss it and the direct eigen-decomposition is used (None)."""
    import native_model.assembly as asm
    monkeypatch.setattr(asm, "MODAL_DAMPING_HARMONICS", 24)
    series = asm.modal_damping_series(build_model(paper_cfg))
    assert series.coefficients.shape[0] == 2 * 48 + 1 and series.error <= asm.MODAL_DAMPING_RTOL
    monkeypatch.setattr(asm, "MODAL_DAMPING_HARMONICS", 16)
    assert asm.modal_damping_series(build_model(paper_cfg)) is None


def test_modal_damping_without_a_series_is_the_eigen_decomposition_of_m_and_k(paper_cfg):
    """The free linkage has rigid-body modes, so no Fourier series (None): ``modal_damping_at``
    then decomposes M and K_structural, formed from the coefficients when not given (as the
    stage systems call it), and ``transposed`` gives the transposes: all equal to
    ``modal_damping_matrix`` of the assembled M and K_structural (measured 0, the same
    operations; tol 1e-12 of the largest entry)."""
    from native_model.assembly import modal_damping_at, modal_damping_matrix, modal_damping_series
    from native_model.mesh import build_mesh
    free = build_model(paper_cfg, build_mesh(paper_cfg, "paper", supports=False))
    assert modal_damping_series(free) is None
    th, ratio = np.array([0.3, 1.1]), 0.04
    st = free.structure
    co = st.coefficients(st.motion(free.fourbar, th, 0.0), 0.0)
    ref = assemble(free, th, 0.0, damping="none")
    want = modal_damping_matrix(ref.M, ref.K_structural, ratio)
    tol = 1e-12 * np.abs(want).max()
    np.testing.assert_allclose(modal_damping_at(free, th, co, ratio), want, rtol=0, atol=tol)
    np.testing.assert_allclose(modal_damping_at(free, th, co, ratio, transposed=True),
                               np.swapaxes(want, 1, 2), rtol=0, atol=tol)
    # with the series (the supported linkage) too, the matrices are linear in the ratio
    model = build_model(paper_cfg)
    co = model.structure.coefficients(model.structure.motion(model.fourbar, th, 0.0), 0.0)
    one = modal_damping_at(model, th, co, 1.0)
    for r in (2.0, 0.04):
        np.testing.assert_allclose(modal_damping_at(model, th, co, r), r * one, rtol=1e-15, atol=0)
