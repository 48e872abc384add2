"""Defining properties of the first-order system and the complex modes (section 3.1).

What the module documents and the controller relies on, checked as properties (they hold
whatever algorithm computes the modes): the first-order system reproduces the second-order
equation (19) and its static response is the beam-theory-checked static solution; the
documented normalisation of the right eigenvectors; the modal assurance criterion; and mode
tracking through a crossing of two eigenvalues.
"""

import numpy as np
import pytest
import scipy.linalg

from native_model.assembly import System, assemble, build_model
from native_model.modes import complex_modes, continued_modes, first_order, frozen_modes, mac, state_space
from native_model.statics import static_displacement

ANG = np.radians([30.0, 211.0])


@pytest.fixture(scope="module")
def paper_model(paper_cfg):
    return build_model(paper_cfg)


def test_first_order_system_reproduces_the_second_order_equation(paper_model, paper_cfg):
    """``x' = S x + f + G v`` with ``x = {q', q}``: the velocity part of x' is q'' of
    ``M q'' + C q' + K q = P - D_a v`` (eq. 19), its displacement part is q'. Random state and
    voltages at the paper speed; the residual is relative to the largest force term
    (measured 4e-16 and 9e-16: one solve with M), tol 1e-13."""
    s = assemble(paper_model, ANG, paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    S, f, G = state_space(s)
    N, na = s.M.shape[1], s.D_a.shape[2]
    rng = np.random.default_rng(1)
    for i in range(len(ANG)):
        qd, q, v = rng.normal(size=N), rng.normal(size=N), rng.normal(size=na) * 100.0
        xd = S[i] @ np.r_[qd, q] + f[i] + G[i] @ v
        qdd = xd[:N]
        np.testing.assert_array_equal(xd[N:], qd)
        terms = [s.M[i] @ qdd, s.C[i] @ qd, s.K[i] @ q, s.P[i], s.D_a[i] @ v]
        res = terms[0] + terms[1] + terms[2] - terms[3] + terms[4]
        assert np.max(np.abs(res)) <= 1e-13 * max(np.max(np.abs(t)) for t in terms)


def test_static_response_of_the_first_order_system_is_the_static_solution(paper_cfg):
    """At rest (crank locked, no inertia load: f = 0) ``{0, q}`` with q the static displacement
    of :mod:`statics` (value and sign checked against beam theory in test_statics) is an
    equilibrium of the first-order system: ``S {0, q} + G v = 0``. A flipped actuator input
    G = +M^-1 D_a leaves 2 G v. Residual relative to |G v|: measured 1.5e-11 and 2.7e-11 (the
    solve with K, cond ~ 1e9, on mesh 16 as test_statics), tol 1e-9."""
    model = build_model(paper_cfg, 16)
    N = model.n_dof
    for angle in ANG:
        s = assemble(model, [angle], 0.0, damping="none")
        S, f, G = state_space(s)
        assert np.all(f[0] == 0.0)
        v = np.array([100.0, -40.0, 70.0])
        q = static_displacement(model, angle, v)
        res = S[0] @ np.r_[np.zeros(N), q] + f[0] + G[0] @ v
        assert np.max(np.abs(res)) <= 1e-9 * np.max(np.abs(G[0] @ v))


def _check_normalised(cm, N):
    """Each right eigenvector: displacement part of unit norm, its largest component real and
    positive; the second member of each pair the exact conjugate of the first; the left
    vectors scaled to a_r = 1 (b_r = -lambda_r follows)."""
    for i in range(cm.lam.shape[0]):
        disp = cm.X[i, N:, :]
        np.testing.assert_allclose(np.linalg.norm(disp, axis=0), 1.0, rtol=0, atol=1e-13)
        big = disp[np.argmax(np.abs(disp), axis=0), np.arange(disp.shape[1])]
        assert np.all(big.real > 0)
        npr = int(cm.n_pairs[i])
        # conjugate members are exact conjugates, so their largest component is real too: the
        # phase is fixed to rounding (measured <= 5e-17)
        np.testing.assert_allclose(big.imag, 0.0, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(cm.X[i, :, 1:2 * npr:2], np.conj(cm.X[i, :, 0:2 * npr:2]))
        np.testing.assert_array_equal(cm.lam[i, 1:2 * npr:2], np.conj(cm.lam[i, 0:2 * npr:2]))
        # velocity part lambda phi (the right eigenvector of the pencil, eq. 20)
        np.testing.assert_allclose(cm.X[i, :N, :], cm.lam[i] * disp, rtol=0,
                                   atol=1e-12 * np.max(np.abs(cm.lam[i])))
        np.testing.assert_allclose(cm.a[i], 1.0, rtol=0, atol=1e-12)
        assert np.all(np.abs(cm.b[i] + cm.lam[i]) <= 5e-11 * np.abs(cm.lam[i]))


@pytest.mark.parametrize("track", [False, True])
def test_complex_mode_shapes_are_normalised_as_documented(paper_model, paper_cfg, track):
    """The controller gains depend on the normalisation (ERRATA). Measured (dense, tracked and
    not, overdamped, continued): unit norm to 6e-16 (tol 1e-13), the largest component's
    imaginary part 5e-17 (tol 1e-14), velocity part lambda phi to 1.2e-14 of max |lambda| (tol
    1e-12), a_r = 1 to 2.9e-14 (tol 1e-12), b_r = -lambda_r to 4.4e-12 relative (the
    eigenvectors' backward error; tol 5e-11)."""
    s = assemble(paper_model, ANG, paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    cm = complex_modes(s, track=track)
    np.testing.assert_array_equal(cm.crank_angle, ANG)
    _check_normalised(cm, paper_model.n_dof)


def test_overdamped_mode_shapes_are_normalised_as_documented(paper_cfg):
    """Under stiffness-proportional damping the high modes are real (overdamped): their
    eigenvectors are real and normalised the same way."""
    from native_model.parameters import with_overrides
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"})
    model = build_model(cfg)
    cm = complex_modes(assemble(model, [0.3], cfg.operation.crank_speed,
                                cfg.model.damping, cfg.model.damping_ratio), track=False)
    npr = int(cm.n_pairs[0])
    assert npr < model.n_dof
    assert np.all(cm.X[0, :, 2 * npr:].imag == 0)
    _check_normalised(cm, model.n_dof)


def test_continued_mode_shapes_are_normalised_as_documented(paper_model, paper_cfg):
    s = assemble(paper_model, np.radians(np.arange(0.0, 40.0, 1.0)), paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    cm, rep = continued_modes(s, 3, anchor_every=15)
    assert not rep.dense
    np.testing.assert_array_equal(cm.crank_angle, s.crank_angle)
    _check_normalised(cm, paper_model.n_dof)


def test_mac_defining_properties():
    """MAC(a, b) = |a^H b|^2 / (|a|^2 |b|^2): 1 for a vector and any complex multiple of
    itself, 0 for orthogonal vectors, in [0, 1] (Cauchy-Schwarz), MAC(b, a) = MAC(a, b)^T,
    and independent of the columns' scales (to rounding: measured 1.6e-15, tol 1e-13)."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 4)) + 1j * rng.normal(size=(6, 4))
    c = np.array([2.0 - 3.0j, -0.5j, 7.0, 1e-3 + 1e-3j])
    np.testing.assert_allclose(np.diag(mac(a, a * c)), 1.0, rtol=0, atol=1e-13)
    q, _ = np.linalg.qr(a)                               # orthonormal complex columns
    m = mac(q, q * c)
    np.testing.assert_allclose(m, np.eye(4), rtol=0, atol=1e-13)
    b = rng.normal(size=(6, 3)) + 1j * rng.normal(size=(6, 3))
    m = mac(a, b)
    assert m.shape == (4, 3) and np.all(m >= 0.0) and np.all(m <= 1.0 + 1e-15)
    np.testing.assert_allclose(mac(b, a), m.T, rtol=1e-13, atol=0)
    np.testing.assert_allclose(mac(a * c, b * 5.0), m, rtol=1e-13, atol=0)
    # a hand value: a = (1, i), b = (1, 0): |a^H b|^2 = 1, |a|^2 = 2
    assert mac(np.array([[1.0], [1j]]), np.array([[1.0], [0.0]]))[0, 0] == pytest.approx(0.5, rel=1e-15)
    assert mac(np.array([[1.0], [1j]]), np.array([[1j], [-1.0]]))[0, 0] == pytest.approx(1.0, rel=1e-15)


def _crossing_system(stiffness_of_mode_0):
    """Eight uncoupled DOFs (diagonal M, C, K): mode j's shape is e_j. DOF 0's stiffness is
    swept through those of DOFs 1 and 2 (angle by angle), the others are fixed."""
    n, N = len(stiffness_of_mode_0), 8
    k = np.tile([1.0, 2.0, 3.0, 5.0, 8.0, 13.0, 21.0, 34.0], (n, 1)) * 1e4
    k[:, 0] = stiffness_of_mode_0
    M = np.tile(np.eye(N), (n, 1, 1))
    K = k[:, :, None] * np.eye(N)
    C = 2e-5 * K
    z = np.zeros
    return System(np.linspace(0.0, 1.0, n), 0.0, M, C, K, z((n, N)), z((n, N, 1)), z((n, 1, N)), K, "test",
                  tuple(f"q{j}" for j in range(N)))


def test_tracking_follows_each_mode_through_eigenvalue_crossings():
    """DOF 0's frequency rises through those of DOFs 1 and 2. Sorted by frequency alone the
    modes would swap at each crossing; tracked (MAC of the shapes) mode r keeps its shape e_r
    at every angle and its eigenvalue follows that DOF's analytic |lambda| = sqrt(k_r) (measured
    6e-16 relative, shapes 2e-16; tol 1e-13). Dense tracking and continuation alike; with one
    mode continued, the anchors past the first crossing start from another mode (the lowest),
    so the chains from there are re-run from the arriving mode (``restarted``)."""
    k0 = np.linspace(0.5, 3.6, 32) * 1e4                 # through 2e4 and 3e4, never equal
    sys_ = _crossing_system(k0)
    N = 8
    want_w = np.sqrt(np.stack([k0, np.full_like(k0, 2e4), np.full_like(k0, 3e4)], axis=1))
    dense = complex_modes(sys_)
    cont, rep = continued_modes(sys_, 2, anchor_every=8)
    one, rep1 = continued_modes(sys_, 1, anchor_every=8)
    assert not rep.dense and not rep1.dense and len(rep1.restarted) > 0
    # restarted: the chains whose anchor lies past the first crossing (DOF 0 no longer lowest)
    assert all(k0[rep1.anchors[c]] > 2e4 for c in rep1.restarted)
    for cm, r in ((dense, 3), (cont, 2), (one, 1)):
        shapes = np.abs(cm.X[:, N:, 0:2 * r:2])
        np.testing.assert_allclose(shapes, np.tile(np.eye(N)[:, :r], (len(k0), 1, 1)), rtol=0, atol=1e-13)
        np.testing.assert_allclose(np.abs(cm.lam[:, 0:2 * r:2]), want_w[:, :r], rtol=1e-13, atol=0)
    # untracked, the same modes come sorted by frequency: mode 0 is not DOF 0 past the crossing
    raw = complex_modes(sys_, track=False)
    np.testing.assert_allclose(np.abs(raw.lam[:, 0:6:2]), np.sort(want_w, axis=1), rtol=1e-13, atol=0)


def test_first_order_matrices_are_eq_20(paper_model, paper_cfg):
    """A = [[0, M], [M, C]], B = [[-M, 0], [0, K]], Q = {0, P}, D = -{0, D_a}, S = [0, D_s]:
    the pencil (lambda A + B) {lambda phi, phi} = 0 is then exactly the quadratic eigenproblem
    (lambda^2 M + lambda C + K) phi = 0, checked on the state-space eigenpairs of the first
    five modes (relative residual measured 1.9e-12 .. 1.6e-11, tol 1e-10)."""
    s = assemble(paper_model, ANG[:1], paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    A, B, Q, D, S = first_order(s)
    N = s.M.shape[1]
    cm = complex_modes(s, track=False)
    for r in range(0, 10, 2):
        lam, phi = cm.lam[0, r], cm.X[0, N:, r]
        chi = np.r_[lam * phi, phi]
        res = (lam * A[0] + B[0]) @ chi
        quad = (lam**2 * s.M[0] + lam * s.C[0] + s.K[0]) @ phi
        scale = np.abs(lam) ** 2 * np.linalg.norm(s.M[0] @ phi) + np.linalg.norm(s.K[0] @ phi)
        assert np.linalg.norm(res) <= 1e-10 * scale and np.linalg.norm(quad) <= 1e-10 * scale
    v = np.array([1.0, 2.0, 3.0])[: s.D_a.shape[2]]
    np.testing.assert_array_equal(Q[0], np.r_[np.zeros(N), s.P[0]])
    np.testing.assert_array_equal(D[0] @ v, np.r_[np.zeros(N), -(s.D_a[0] @ v)])
    xs = np.arange(2.0 * N)
    np.testing.assert_allclose(S[0] @ xs, s.D_s[0] @ xs[N:], rtol=1e-14, atol=0)


@pytest.mark.parametrize("k0", [0.01, 1e-10])
def test_a_slow_mode_is_an_underdamped_pair_like_any_other(k0):
    """A mode of 0.1 rad/s (|Im lambda| < 1) or 1e-5 rad/s is a conjugate pair, sorted first,
    with the analytic eigenvalue of a damped oscillator: lambda = -zeta w +- i w sqrt(1 - zeta^2),
    zeta = 1e-5 w (C = 2e-5 K) (measured 2e-16 relative; tol 1e-12). Real or pair is decided by
    |Im lambda| against a fraction of |lambda| (the damping ratio), whatever the time unit: a
    threshold not proportional to |lambda| (REAL_TOL / |lambda|) calls the 1e-5 rad/s pair real."""
    sys_ = _crossing_system(np.array([k0]))
    cm = complex_modes(sys_, track=False)
    w = np.sqrt(np.array([k0, 2e4, 3e4, 5e4, 8e4, 13e4, 21e4, 34e4]))
    zeta = 1e-5 * w
    want = -zeta * w + 1j * w * np.sqrt(1 - zeta**2)
    assert cm.n_pairs[0] == 8
    np.testing.assert_allclose(cm.lam[0, 0::2], want, rtol=1e-12, atol=0)
    np.testing.assert_allclose(cm.lam[0, 1::2], np.conj(want), rtol=1e-12, atol=0)


def test_frozen_modes_are_the_mass_normalised_eigenpairs_at_each_angle(paper_model):
    """K phi = omega^2 M phi with phi^T M phi = 1, frequencies ascending, at each requested
    angle (its angle recorded), `count` lowest kept. Residual relative to |K phi| measured
    6.7e-12, mass normalisation 9e-16; tol 5e-11 / 1e-13."""
    angles = np.radians([10.0, 250.0])
    fm = frozen_modes(paper_model, angles, count=4)
    s = assemble(paper_model, angles, 0.0, damping="none")
    assert len(fm) == 2
    for i, f in enumerate(fm):
        assert f.crank_angle == angles[i]
        assert f.frequencies_hz.shape == (4,) and np.all(np.diff(f.frequencies_hz) > 0)
        Phi, w2 = f.shapes, (2 * np.pi * f.frequencies_hz) ** 2
        KP = s.K_structural[i] @ Phi
        assert np.max(np.abs(KP - s.M[i] @ Phi * w2)) <= 5e-11 * np.max(np.abs(KP))
        np.testing.assert_allclose(Phi.T @ s.M[i] @ Phi, np.eye(4), rtol=0, atol=1e-13)
    full = frozen_modes(paper_model, angles[:1])[0]
    assert full.frequencies_hz.shape == (paper_model.n_dof,)
    np.testing.assert_array_equal(full.frequencies_hz[:4], fm[0].frequencies_hz)


@pytest.mark.parametrize("fraction, refused", [(0.5, True), (2.0, False), (4.0, False)])
def test_the_singular_threshold_is_relative_to_the_largest_omega_squared(paper_model, monkeypatch,
                                                                         fraction, refused):
    """The stiffness with its lowest mode moved to ``omega^2 = f SINGULAR_RTOL omega_max^2`` (a
    rank-one change ``K + (w - w_1) M phi_1 phi_1^T M``, every other mode unchanged, so a
    single near-zero mode): refused at f = 0.5, accepted at f = 2 and 4 with that omega^2.
    eigh's round-off of an omega^2 is ~0.4 eps omega_max^2 (module comment), 4 % of the
    threshold: measured 0.3 % and 0.003 % off at f = 2 and 4, tol 5 %."""
    from dataclasses import replace

    import native_model.modes as modes_module
    from native_model.errors import NumericalError
    production = modes_module.assemble

    def moved(*args, **kw):
        s = production(*args, **kw)
        K, M = s.K_structural[0], s.M[0]
        w2, Phi = scipy.linalg.eigh(K, M)             # M-orthonormal shapes
        Mp = M @ Phi[:, 0]
        K2 = K + (fraction * modes_module.SINGULAR_RTOL * w2[-1] - w2[0]) * np.outer(Mp, Mp)
        return replace(s, K_structural=K2[None])

    monkeypatch.setattr(modes_module, "assemble", moved)
    if refused:
        with pytest.raises(NumericalError, match="singular"):
            frozen_modes(paper_model, [0.3])
    else:
        f = frozen_modes(paper_model, [0.3])[0].frequencies_hz
        w2 = (2 * np.pi * f) ** 2
        assert w2[0] == pytest.approx(fraction * modes_module.SINGULAR_RTOL * w2[-1], rel=0.05)


def test_a_continuation_step_is_lost_on_a_changed_shape_or_two_modes_on_one_eigenvalue():
    """The step check of the continuation (:func:`modes._lost`), on unit vectors: a shape with
    MAC 0.5 or 0.85 to the previous angle's is lost (below TRACK_MAC_MIN = 0.9), one with MAC
    0.92 is kept; two retained modes on one eigenvalue (relative distance 1e-10) are lost, 1e-6
    apart they are two modes; an unconverged pair (backward error 1e-8) is lost."""
    from native_model.modes import _lost
    e1, e2 = np.eye(3)[0], np.eye(3)[1]
    lam = np.array([[-1.0 + 100.0j, -2.0 + 300.0j]])           # one chain, two pairs
    prev = np.stack([e1, np.eye(3)[2]])[None].astype(complex)
    ok = np.array([[1e-14, 1e-14]])

    def with_mac(m):
        v = np.sqrt(m) * e1 + 1j * np.sqrt(1 - m) * e2
        return np.stack([v, np.eye(3)[2]])[None]
    assert not _lost(lam, with_mac(0.92), prev, ok)[0]
    assert _lost(lam, with_mac(0.85), prev, ok)[0] and _lost(lam, with_mac(0.5), prev, ok)[0]
    same = lam.copy()
    same[0, 1] = lam[0, 0] * (1 + 1e-10)
    assert _lost(same, prev, prev, ok)[0]
    same[0, 1] = lam[0, 0] * (1 + 1e-6)
    assert not _lost(same, prev, prev, ok)[0]
    assert _lost(lam, prev, prev, np.array([[1e-14, 1e-8]]))[0]


def test_rayleigh_quotient_iteration_converges_at_least_quadratically(paper_model, paper_cfg):
    """The two-sided Rayleigh-quotient iteration from the dense pairs of the first five modes
    (40 degrees, paper speed) perturbed by 1e-4 (every vector entry, relative to the largest,
    and the eigenvalues): the backward error falls at least quadratically, eta_{k+1} <=
    10 eta_k^2 (measured 8.5e-3, 3.1e-8, 1.1e-16: faster, as the two-sided iteration is
    cubic), and the eigenvalues end at the dense ones to the dense solver's accuracy (measured
    4e-12 relative, tol 1e-10)."""
    from native_model.modes import rayleigh_quotient_iteration
    s = assemble(paper_model, np.radians([40.0]), paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    N, r = paper_model.n_dof, 5
    cm = complex_modes(s, track=False)
    lam = cm.lam[:, 0:2 * r:2]
    phi, psi = (np.swapaxes(V[:, N:, 0:2 * r:2], 1, 2) for V in (cm.X, cm.Xl))
    rng = np.random.default_rng(0)

    def off(v):
        return v + 1e-4 * (rng.normal(size=v.shape) + 1j * rng.normal(size=v.shape)) * np.abs(v).max(axis=2, keepdims=True)
    start = (lam * (1 + 3e-5), off(phi), off(psi))
    eta = [rayleigh_quotient_iteration(s.M, s.C, s.K, *start, max_iter=k, tol=0.0)[3].max() for k in (1, 2, 3)]
    assert eta[0] < 0.1 and eta[1] <= 10 * eta[0] ** 2 and eta[2] <= max(10 * eta[1] ** 2, 1e-15), eta
    got = rayleigh_quotient_iteration(s.M, s.C, s.K, *start, max_iter=3, tol=0.0)[0]
    assert np.max(np.abs(got - lam) / np.abs(lam)) <= 1e-10


def test_tracking_weighs_the_relative_eigenvalue_distance_against_the_shape():
    """``tracked_order``: cost = |lambda - lambda_prev| / |lambda_prev| - MAC. A candidate 1 %
    away with the same shape beats one 0.5 % away with an orthogonal shape; a candidate at a
    tenth of the frequency with the same shape loses to one at the same frequency with MAC
    0.5 (the far-apart mode that the MAC alone would pick)."""
    from native_model.modes import tracked_order
    e1, e2 = np.eye(2)
    lam_prev, phi_prev = np.array([-1.0 + 100.0j]), e1[:, None].astype(complex)
    near_other, far_same = -1.0 + 100.5j, -1.0 + 101.5j
    assert tracked_order(lam_prev, phi_prev, np.array([near_other, far_same]), np.stack([e2, e1], axis=1))[0] == 1
    tenth, half = -0.1 + 10.0j, -1.0 + 100.0j
    shapes = np.stack([e1, (e1 + e2) / np.sqrt(2)], axis=1).astype(complex)
    assert tracked_order(lam_prev, phi_prev, np.array([tenth, half]), shapes)[0] == 1


def test_a_junction_agrees_only_when_eigenvalues_and_shapes_both_agree():
    """``_agrees`` (the dense check of a chain arriving at an anchor): the same pairs in another
    order give the permutation; the same shapes with an eigenvalue off by 1e-6 (above
    JUNCTION_RTOL = 1e-9), or the same eigenvalues with a changed shape, are not the same pairs."""
    from native_model.modes import _agrees, _unit
    rng = np.random.default_rng(5)
    phi = _unit(rng.normal(size=(3, 6)) + 1j * rng.normal(size=(3, 6)))
    np.testing.assert_allclose(np.linalg.norm(phi, axis=1), 1.0, rtol=0, atol=1e-15)
    lam = np.array([-1.0 + 100.0j, -2.0 + 300.0j, -3.0 + 700.0j])
    order = np.array([2, 0, 1])
    perm = _agrees((lam, phi), lam[order], phi[order])
    np.testing.assert_array_equal(order[perm], np.arange(3))
    off = lam[order].copy()
    off[0] *= 1 + 1e-6
    assert _agrees((lam, phi), off, phi[order]) is None
    bent = phi[order].copy()
    bent[0] = _unit(bent[0] + 0.1 * phi[order][1])
    assert _agrees((lam, phi), lam[order], bent) is None


def test_modal_sensor_matrix_is_the_output_operator_on_each_mode(paper_model, paper_cfg):
    """``H`` (n, n_s, 2N) of eq. (25): column r is the sensor voltages of the state on mode r,
    i.e. the model's sensor output operator (``model.outputs.sensor_voltages``, D_s q) on
    the mode's displacement part (measured 1.1e-16 of the largest entry, round-off; tol 1e-13).
    The modes are complex and not symmetric in any sense the product could hide."""
    s = assemble(paper_model, ANG, paper_cfg.operation.crank_speed,
                 paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    cm = complex_modes(s)
    N = paper_model.n_dof
    want = np.einsum("nsj,njr->nsr", paper_model.outputs.sensor_voltages.at(ANG), cm.X[:, N:, :])
    scale = np.abs(want).max()
    assert scale > 0
    np.testing.assert_allclose(cm.H, want, rtol=0, atol=1e-13 * scale)


def test_more_pairs_than_the_continuation_takes_are_the_dense_modes():
    """Asked for more than N // CONTINUE_FRACTION pairs (3 of the 8-DOF system's 8), the whole
    problem goes to complex_modes: its tracked modes exactly, reported as dense, with no
    fallback angle and no restarted chain."""
    k0 = np.linspace(0.5, 3.6, 12) * 1e4
    sys_ = _crossing_system(k0)
    cm, rep = continued_modes(sys_, 3, anchor_every=4)
    dense = complex_modes(sys_)
    assert rep.dense and rep.fallbacks == () and rep.restarted == ()
    np.testing.assert_array_equal(cm.lam, dense.lam)
    # the anchors' (and the last angle's) full spectra, as the untracked dense modes sort them
    spectra = complex_modes(sys_, track=False).lam[np.append(rep.anchors, len(k0) - 1)]
    np.testing.assert_allclose(rep.anchor_eigenvalues, spectra, rtol=1e-13, atol=0)


@pytest.mark.parametrize("count", [1, 2])
def test_continued_modes_when_the_last_angle_is_an_anchor(count):
    """25 angles, an anchor every 8th: the last angle (24) is itself an anchor, so the last
    chain ends on it. The continued pairs are the tracked dense ones at every angle (measured
    2.2e-16 relative; tol 1e-10, the continuation's acceptance), through the crossings."""
    k0 = np.linspace(0.5, 3.6, 25) * 1e4
    sys_ = _crossing_system(k0)
    cm, rep = continued_modes(sys_, count, anchor_every=8)
    dense = complex_modes(sys_)
    assert not rep.dense and rep.anchors[-1] == 24
    np.testing.assert_allclose(cm.lam, dense.lam[:, :2 * count], rtol=1e-10, atol=0)
    spectra = complex_modes(sys_, track=False).lam[np.append(rep.anchors, len(k0) - 1)]
    np.testing.assert_allclose(rep.anchor_eigenvalues, spectra, rtol=1e-13, atol=0)



def test_an_overdamped_mode_among_the_continued_ones_sends_the_problem_to_complex_modes():
    """Eight uncoupled DOFs, all but the first overdamped (damping ratio 2: two real
    eigenvalues each), at five angles: asked for two pairs (within N // CONTINUE_FRACTION),
    there is one, so continued_modes returns complex_modes' modes, reported as dense (the
    continuation follows pairs only)."""
    n, N = 5, 8
    w = np.array([10.0, 20.0, 30.0, 50.0, 80.0, 130.0, 210.0, 340.0])
    zeta = np.full(N, 2.0)
    zeta[0] = 0.05
    M = np.tile(np.eye(N), (n, 1, 1))
    K, C = np.tile(np.diag(w**2), (n, 1, 1)), np.tile(np.diag(2 * zeta * w), (n, 1, 1))
    z = np.zeros
    sys_ = System(np.linspace(0.0, 1.0, n), 0.0, M, C, K, z((n, N)), z((n, N, 1)), z((n, 1, N)), K, "test",
                  tuple(f"q{j}" for j in range(N)))
    cm, rep = continued_modes(sys_, 2, anchor_every=2)
    assert rep.dense
    np.testing.assert_array_equal(cm.lam, complex_modes(sys_).lam)
