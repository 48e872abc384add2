"""Frozen and running complex modes (section 3.1)."""

import numpy as np
import pytest

import native_model.modes as modes
from native_model.assembly import assemble, build_model
from native_model.mesh import bisected_stations, mesh_from_stations
from native_model.modes import complex_modes, continued_modes, first_order, frozen_modes, mac

ANG = np.radians([0.0, 97.0, 211.0])


@pytest.fixture(scope="module")
def running(paper_cfg):
    model = build_model(paper_cfg)
    sys_ = assemble(model, ANG, paper_cfg.operation.crank_speed, paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    return model, sys_, complex_modes(sys_, track=False)


#: Bi-orthogonality of independently computed left and right eigenvectors, relative to
#: ``|y_r| |x_s|`` (y_r = A^T chi'_r the left eigenvector of -A^-1 B): a backward-stable
#: eigensolver returns each pair exactly for a perturbation of relative size O(n eps), so
#: ``y_r^T x_s`` is O(n eps) on that scale whatever the eigenvalue conditioning
#: (|y_r| |x_r| = 1 / |cos| reaches 2e6 here). Measured up to 180 eps across damping models
#: and crank angles; 1000 eps.
BIORTH_TOL = 1000 * np.finfo(float).eps


def _biorthogonality_error(cm, i):
    """Largest off-diagonal ``|chi'_r^T A chi_s|`` and ``|chi'_r^T B chi_s|``, each relative to
    its conditioning scale ``|y_r| |x_s|`` (``|y_r| |lambda_s| |x_s|`` for B)."""
    X, Y = cm.X[i], cm.A[i].T @ cm.Xl[i]
    scale = np.outer(np.linalg.norm(Y, axis=0), np.linalg.norm(X, axis=0))
    out = []
    for G, sc in ((cm.Xl[i].T @ cm.A[i] @ X, scale), (cm.Xl[i].T @ cm.B[i] @ X, scale * np.abs(cm.lam[i]))):
        off = np.abs(G - np.diag(np.diag(G)))
        out.append(np.max(off / sc))
    return max(out)


def test_bi_orthogonality(running):
    """chi'_r^T A chi_s = a_r delta_rs and chi'_r^T B chi_s = b_r delta_rs (eq. 21), with the
    documented normalisation a_r = 1 to rounding (measured 4e-15; b_r = -lambda_r is checked
    in the next test)."""
    _, _, cm = running
    for i in range(len(ANG)):
        assert _biorthogonality_error(cm, i) <= BIORTH_TOL
        np.testing.assert_allclose(cm.a[i], 1.0, rtol=0, atol=1e-13)


def test_bi_orthogonality_check_fails_for_a_mispaired_left_vector(running):
    """The check can fail: swapping the left vectors of two modes makes the off-diagonal
    entries O(1) on the conditioning scale."""
    from dataclasses import replace
    _, _, cm = running
    Xl = cm.Xl.copy()
    Xl[:, :, [2, 4]] = Xl[:, :, [4, 2]]
    assert _biorthogonality_error(replace(cm, Xl=Xl), 0) > 1e6 * BIORTH_TOL


def test_eigenvalues_from_21_are_the_eigenvalues(running):
    """lambda_r = -b_r / a_r equals the stored eigenvalues, and every pair is an eigenpair of
    the pencil: backward error ||(lambda A + B) chi|| <= 1e-13 (|lambda| ||A|| + ||B||) ||chi||."""
    _, _, cm = running
    for i in range(len(ANG)):
        lam = cm.lam[i]
        assert np.allclose(-cm.b[i] / cm.a[i], lam, rtol=1e-12)
        X = cm.X[i]
        res = np.linalg.norm(cm.A[i] @ X * lam + cm.B[i] @ X, axis=0)
        scale = (np.abs(lam) * np.linalg.norm(cm.A[i], 2) + np.linalg.norm(cm.B[i], 2)) * np.linalg.norm(X, axis=0)
        assert np.all(res <= 1e-13 * scale)


@pytest.mark.slow
def test_retained_eigenvalues_against_40_digit_arithmetic(running):
    """External truth: the eigenvalues of -A^-1 B in 40-digit arithmetic (mpmath).

    The retained 5 pairs agree to 5e-11 relative (measured 7e-12). (Double-precision QZ on
    the unbalanced pencil is off by up to 1.5e-7 here, which is why it is not the oracle.)
    """
    import mpmath
    _, _, cm = running
    i = 2
    mpmath.mp.dps = 40
    S = -(mpmath.inverse(mpmath.matrix(cm.A[i].tolist())) * mpmath.matrix(cm.B[i].tolist()))
    exact = np.array([complex(e) for e in mpmath.eig(S, left=False, right=False)])
    for lam in cm.lam[i, :10]:
        e = exact[np.argmin(np.abs(exact - lam))]
        assert abs(lam - e) <= 5e-11 * abs(e)


def test_pairs_sorted_and_conjugate(running):
    _, _, cm = running
    assert np.all(cm.lam[:, 0::2].imag > 0)
    assert np.allclose(cm.lam[:, 1::2], np.conj(cm.lam[:, 0::2]))
    f = cm.frequencies_hz[:, 0::2]
    assert np.all(np.diff(f, axis=1) >= 0)


def test_modal_equations_reproduce_state_derivative(running, paper_cfg):
    """X (Lambda z + Pi v + w) = x' from eq. (20) for random x and voltages (eq. 23-24)."""
    model, sys_, cm = running
    A, B, Q, D, S = first_order(sys_)
    rng = np.random.default_rng(0)
    for i in range(len(ANG)):
        x = rng.normal(size=A.shape[1]) * 1e-4
        v = rng.normal(size=D.shape[2]) * 100
        xdot = np.linalg.solve(A[i], Q[i] + D[i] @ v - B[i] @ x)
        z = (cm.Xl[i] / cm.a[i]).T @ A[i] @ x
        zdot = cm.lam[i] * z + cm.Pi[i] @ v + cm.w[i]
        assert np.allclose(cm.X[i] @ zdot, xdot, rtol=1e-9, atol=1e-9 * np.abs(xdot).max())
        assert np.allclose(cm.H[i] @ z, S[i] @ x, atol=1e-9 * np.abs(S[i] @ x).max())


def test_running_modes_reduce_to_frozen_at_rest(paper_cfg):
    """theta' = 0, no damping: lambda = +- i omega_frozen."""
    model = build_model(paper_cfg)
    cm = complex_modes(assemble(model, ANG, 0.0, damping="none"), track=False)
    fm = frozen_modes(model, ANG)
    for i in range(len(ANG)):
        assert np.allclose(cm.lam[i, 0::2].imag / (2 * np.pi), fm[i].frequencies_hz, rtol=1e-9)
        assert np.max(np.abs(cm.lam[i].real)) < 1e-7 * np.abs(cm.lam[i]).max()


def test_modal_damping_gives_the_ratio_on_every_frozen_mode(paper_cfg):
    model = build_model(paper_cfg)
    cm = complex_modes(assemble(model, ANG, 0.0, damping="modal", ratio=0.01), track=False)
    assert np.allclose(cm.damping_ratios, 0.01, rtol=1e-8)


def test_tracking_keeps_modes_continuous_over_the_cycle(paper_cfg):
    """At the simulation's 1-degree spacing, tracked shapes of the 5 retained modes stay
    MAC > 0.9 from one angle to the next (a swap would give MAC ~ 0)."""
    model = build_model(paper_cfg)
    angles = np.radians(np.arange(361.0))
    cm = complex_modes(assemble(model, angles, paper_cfg.operation.crank_speed,
                                paper_cfg.model.damping, paper_cfg.model.damping_ratio))
    N = model.n_dof
    for k in range(1, len(angles)):
        m = mac(cm.X[k - 1, N:, 0:10:2], cm.X[k, N:, 0:10:2])
        assert np.all(np.diag(m) > 0.9)


@pytest.fixture(scope="module")
def stiffness_damped_S60(paper_cfg):
    """Stiffness damping at 6-degree spacing (S = 60 mid-angles): high modes heavily damped."""
    from native_model.parameters import with_overrides
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"})
    mid = (np.arange(60) + 0.5) * 2 * np.pi / 60
    return assemble(build_model(cfg), mid, cfg.operation.crank_speed, cfg.model.damping, cfg.model.damping_ratio)


def test_tracking_under_stiffness_damping_at_coarse_spacing(stiffness_damped_S60):
    """Under stiffness damping at S = 60 the displacement shapes of a 3.7 kHz pair of damping
    ratio 0.55 have MAC > 0.9 with modes 4/5 (347 Hz): tracking by the MAC less the eigenvalue
    distance stays on the 347 Hz pair all cycle, as the continuation (which steps from eigenpair
    to eigenpair) does; modes 4/5 stay within 340-355 Hz, their damping ratio below 0.06."""
    cm = complex_modes(stiffness_damped_S60)
    f, z = cm.frequencies_hz[:, 0:10:2], cm.damping_ratios[:, 0:10:2]
    assert np.all((f[:, 3:] > 340.0) & (f[:, 3:] < 355.0)) and np.all(z[:, 3:] < 0.06)
    cont = continued_modes(stiffness_damped_S60, 5)[0]
    np.testing.assert_allclose(cm.lam[:, :10], cont.lam, rtol=1e-10)


def test_tracking_by_shapes_alone_jumps_to_the_damped_pair(stiffness_damped_S60, monkeypatch):
    """The check can fail: matching by the MAC alone (the former rule) takes modes 4/5 to the
    3.7 kHz pair."""
    monkeypatch.setattr(modes, "tracked_order", lambda lp, pp, lam, phi: modes.linear_sum_assignment(-mac(pp, phi))[1])
    f = complex_modes(stiffness_damped_S60).frequencies_hz[:, 0:10:2]
    assert f[:, 3:].max() > 3000.0


def test_frozen_linkage_frequencies_converge_at_fourth_order(paper_cfg):
    """With nodes at the patch ends every element is uniform: cubic Hermite error O(h^4).

    Nested meshes (link and patch ends, each interval bisected k = 0..3 times: refinement
    ratio exactly 2). The rate comes from successive differences d_k = |f_k - f_{k+1}|,
    which need no reference solution; fitted for the first three modes at two crank angles
    and asserted within 0.3 of 4 (measured 3.7-4.0). Beyond k = 3 the differences reach
    the eigen-solver's round-off floor (~1e-8 relative) and are not used.
    """
    def freqs(levels, angle):
        st = {l: bisected_stations(paper_cfg, l, levels) for l in ("crank", "coupler", "follower")}
        return frozen_modes(build_model(paper_cfg, mesh_from_stations(st)), [angle], 3)[0].frequencies_hz

    for angle in (0.0, 2.0):
        f = np.array([freqs(k, angle) for k in range(4)])
        d = np.abs(np.diff(f, axis=0)) / f[-1]
        for j in range(3):
            rate = -np.polyfit(np.arange(3), np.log2(d[:, j]), 1)[0]
            assert rate == pytest.approx(4.0, abs=0.3), (angle, j, rate, d[:, j])


def test_overdamped_modes_are_stored_after_the_pairs(paper_cfg):
    """Stiffness-proportional damping (beta = 2 zeta / omega_1) overdamps the high modes
    (zeta_i = zeta omega_i / omega_1 > 1): their real eigenvalues follow all pairs, and the
    bi-orthogonality (21) still holds."""
    from native_model.parameters import with_overrides
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"})
    model = build_model(cfg)
    cm = complex_modes(assemble(model, [0.3], cfg.operation.crank_speed,
                                cfg.model.damping, cfg.model.damping_ratio), track=False)
    npr = int(cm.n_pairs[0])
    assert 0 < npr < model.n_dof
    lam = cm.lam[0]
    assert np.all(lam[0:2 * npr:2].imag > 0) and np.allclose(lam[1:2 * npr:2], np.conj(lam[0:2 * npr:2]))
    assert np.all(lam[2 * npr:].imag == 0) and np.all(lam[2 * npr:].real < 0)
    assert _biorthogonality_error(cm, 0) <= BIORTH_TOL
    # the beta rule: mode 1 of the frozen linkage at crank angle 0 has exactly the ratio
    cm0 = complex_modes(assemble(model, [0.0], 0.0, cfg.model.damping, cfg.model.damping_ratio), track=False)
    assert cm0.damping_ratios[0, 0] == pytest.approx(cfg.model.damping_ratio, rel=1e-9)


def test_frozen_modes_of_an_unsupported_linkage_are_refused(paper_cfg):
    """Without the clamp at O and the pin at C the linkage has three rigid-body modes and
    the rotations at its two joints: the frozen stiffness is singular (smallest eigenvalue ~1e-6 of round-off
    against ~1e5), which is reported instead of returned as frequencies."""
    from native_model.errors import NumericalError
    from native_model.mesh import build_mesh
    free = build_model(paper_cfg, build_mesh(paper_cfg, "paper", supports=False))
    with pytest.raises(NumericalError, match="not positive definite"):
        frozen_modes(free, [0.3])


def test_a_singular_frozen_stiffness_is_refused_whatever_the_sign_of_its_round_off(paper_cfg, monkeypatch):
    """The unsupported linkage's zero eigenvalues come out of eigh as round-off of either sign
    (within 0.4 eps omega_max^2, measured). Shifted by c M with c = 2 eps omega_max^2 (so every
    one is positive and of the size of round-off), the stiffness is still singular to working
    precision and is refused; the same shift of the supported linkage is accepted and moves each
    omega^2 by c (a shift of K by c M moves the spectrum of (K, M) by c) to within round-off."""
    from dataclasses import replace

    import scipy.linalg

    import native_model.modes as modes_module
    from native_model.errors import NumericalError
    from native_model.mesh import build_mesh
    eps = np.finfo(float).eps
    production = modes_module.assemble
    free = build_model(paper_cfg, build_mesh(paper_cfg, "paper", supports=False))
    s = production(free, [0.3], 0.0, damping="none")
    c = 2 * eps * scipy.linalg.eigh(s.K_structural[0], s.M[0], eigvals_only=True)[-1]

    def shifted(*args, **kw):
        s = production(*args, **kw)
        return replace(s, K_structural=s.K_structural + c * s.M)

    supported = build_model(paper_cfg)
    w2 = (2 * np.pi * frozen_modes(supported, [0.3])[0].frequencies_hz) ** 2
    monkeypatch.setattr(modes_module, "assemble", shifted)
    with pytest.raises(NumericalError, match="singular"):
        frozen_modes(free, [0.3])
    w2c = (2 * np.pi * frozen_modes(supported, [0.3])[0].frequencies_hz) ** 2
    # round-off of omega^2 ~ eps omega_max^2: the two eigh calls differ by up to 2.4 of it (measured)
    assert np.max(np.abs(w2c - w2 - c)) <= 10 * eps * w2[-1]


def test_a_mesh_of_128_elements_per_link_is_not_taken_for_singular(paper_cfg):
    """Mesh 128 without rotary inertia: the smallest omega^2 is 3.7e-14 of the largest (167 eps,
    measured; the former threshold of 1e3 eps refused it), physical: its first three frequencies
    are mesh 32's (converged there: mesh 64 agrees to 6e-8) to 2e-4 (measured 8.5e-5, eigh's
    rounding at this conditioning)."""
    from native_model.parameters import with_overrides

    cfg = with_overrides(paper_cfg, model={"rotary_inertia": False})
    f128, f32 = (frozen_modes(build_model(cfg, m), [0.0], 3)[0].frequencies_hz for m in (128, 32))
    np.testing.assert_allclose(f128, f32, rtol=2e-4)


def test_the_cross_checks_finest_mesh_is_not_taken_for_singular(paper_cfg):
    """Mesh 32 without rotary inertia (the cross-check's finest frozen-mode model): its smallest
    omega^2 is 1.3e-12 of the largest (measured), physical, and must pass the singularity test."""
    from native_model.parameters import with_overrides

    model = build_model(with_overrides(paper_cfg, model={"rotary_inertia": False}), 32)
    f = frozen_modes(model, [0.0], 1)[0].frequencies_hz
    assert 60.0 < f[0] < 90.0


# --- retained modes by continuation (continued_modes) ---

S_CONT = 360
R = 5          # retained pairs of the paper's example


@pytest.fixture(scope="module")
def paper_system(paper_cfg):
    model = build_model(paper_cfg)
    mid = (np.arange(S_CONT) + 0.5) * 2 * np.pi / S_CONT
    sys_ = assemble(model, mid, paper_cfg.operation.crank_speed, paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    return sys_, complex_modes(sys_)


def _difference(cm, dense):
    """Largest differences to the dense tracked modes: eigenvalues (relative), right and left
    vectors and the modal input matrix (relative to each column's / the array's largest entry)."""
    c = slice(0, 2 * R)

    def rel(a, b):
        return float(np.max(np.abs(a - b) / np.max(np.abs(b), axis=1, keepdims=True)))
    return {"lam": float(np.max(np.abs(cm.lam[:, c] - dense.lam[:, c]) / np.abs(dense.lam[:, c]))),
            "X": rel(cm.X[:, :, c], dense.X[:, :, c]), "Xl": rel(cm.Xl[:, :, c], dense.Xl[:, :, c]),
            "Pi": float(np.max(np.abs(cm.Pi[:, c] - dense.Pi[:, c])) / np.max(np.abs(dense.Pi[:, c])))}


#: Continuation against the dense tracked modes. Eigenvalues: the dense solver's own error on
#: this unbalanced pencil is ~1e-11 relative (40-digit check in test_modes; measured 1.3e-11
#: here), so 1e-10. Vectors: the near-degenerate modes 4 and 5 (gap 0.2 %) make the dense
#: vectors the less accurate side: at the angle of the largest difference (1.9e-10, mode 5;
#: 2.3e-10 for the left vectors) they are 1.9e-10 off 40-digit arithmetic, the continued ones
#: 3e-13; so 2e-9.
LAM_TOL, VEC_TOL = 1e-10, 2e-9


def test_continuation_equals_the_dense_tracked_modes(paper_system):
    sys_, dense = paper_system
    cm, rep = continued_modes(sys_, R)
    assert cm.lam.shape == (S_CONT, 2 * R) and not rep.dense
    assert rep.fallbacks == () and rep.restarted == ()       # the nominal case needs no rescue
    d = _difference(cm, dense)
    assert d["lam"] <= LAM_TOL and max(d["X"], d["Xl"], d["Pi"]) <= VEC_TOL, d


def test_continued_pairs_are_eigenpairs_and_bi_orthogonal(paper_system):
    """Backward error of every continued pair as test_modes asks of the dense ones, and
    bi-orthogonality (21) among the retained pairs on the conditioning scale."""
    sys_, _ = paper_system
    cm, _ = continued_modes(sys_, R)
    for i in range(0, S_CONT, 7):
        lam, X = cm.lam[i], cm.X[i]
        res = np.linalg.norm(cm.A[i] @ X * lam + cm.B[i] @ X, axis=0)
        scale = (np.abs(lam) * np.linalg.norm(cm.A[i], 2) + np.linalg.norm(cm.B[i], 2)) * np.linalg.norm(X, axis=0)
        assert np.all(res <= 1e-13 * scale)
        assert _biorthogonality_error(cm, i) <= BIORTH_TOL
        np.testing.assert_allclose(cm.a[i], 1.0, rtol=0, atol=1e-13)


def test_anchors_left_vectors_from_the_dense_left_problem_when_iteration_fails(paper_system, monkeypatch):
    """The anchors' left vectors come from the iteration started at the right vectors; if it
    does not return them, from the dense left eigenproblem: the result is the same."""
    sys_, dense = paper_system
    monkeypatch.setattr(modes, "_with_left_vectors", lambda *args: None)
    cm, rep = continued_modes(sys_, R)
    d = _difference(cm, dense)
    assert rep.fallbacks == () and d["lam"] <= LAM_TOL and max(d["X"], d["Xl"], d["Pi"]) <= VEC_TOL, d


def _wrong_shift_once(monkeypatch, step=5):
    """Make one continuation step of chain 0 start mode 1 at mode 3's shift and vectors (wrong
    tracking: the iteration then converges to mode 3; a wrong shift alone is corrected by the
    iteration, whose first shift is the Rayleigh functional's root at mode 1's vectors)."""
    calls = {"n": 0}
    original = modes._predicted

    def predicted(*args):
        p = original(*args)
        calls["n"] += 1
        if calls["n"] == step:
            p = tuple(x.copy() for x in p)
            for x in p:
                x[0, 0] = x[0, 2]
        return p
    monkeypatch.setattr(modes, "_predicted", predicted)


def test_a_wrong_shift_is_caught_by_the_step_check(paper_system, monkeypatch):
    """The lost step (mode 1's slot on mode 3: MAC ~ 0, two slots on one eigenvalue) is
    redone densely; the result is still the dense one."""
    sys_, dense = paper_system
    _wrong_shift_once(monkeypatch)
    cm, rep = continued_modes(sys_, R)
    assert rep.fallbacks == (5,)
    d = _difference(cm, dense)
    assert d["lam"] <= LAM_TOL and d["X"] <= VEC_TOL


def test_a_wrong_shift_past_the_step_check_is_caught_at_the_next_anchor(paper_system, monkeypatch):
    """With the step check off the chain carries mode 3 twice to the next anchor, whose dense
    pairs then disagree: the next chain is re-run from the matching dense pairs and the lost
    angles of the faulty chain are redone, so the result is still the dense one."""
    sys_, dense = paper_system
    _wrong_shift_once(monkeypatch)
    monkeypatch.setattr(modes, "_lost", lambda lam, phi, prev, eta: np.zeros(lam.shape[0], bool))
    cm, rep = continued_modes(sys_, R)
    assert 0 in rep.restarted
    d = _difference(cm, dense)
    assert d["lam"] <= LAM_TOL and d["X"] <= VEC_TOL


def test_without_both_checks_the_wrong_shift_corrupts_the_modes(paper_system, monkeypatch):
    """The comparison with the dense modes can fail: with no step check and a junction that
    accepts anything, mode 1 is lost from angle 5 on."""
    sys_, dense = paper_system
    _wrong_shift_once(monkeypatch)
    monkeypatch.setattr(modes, "_lost", lambda lam, phi, prev, eta: np.zeros(lam.shape[0], bool))
    monkeypatch.setattr(modes, "JUNCTION_RTOL", np.inf)
    cm, _ = continued_modes(sys_, R)
    assert _difference(cm, dense)["lam"] > 1e-2
