"""The controller's defining equations (section 3.2, eq. 29-32) on systems where they can be
met exactly, and their least-squares conditions where they cannot.

``z_c' = Lambda_c z_c + Pi_c v_a + w_c`` with ``v_a = F z_c + v_2``: the feedforward must turn
the modal forcing ``w_c`` into ``f_re = f w_c`` (eq. 31), i.e. ``Pi_c v_2 = (f - 1) w_c``; the
pole shift must give ``Lambda_c + Pi_c F`` the requested poles (tested in
``test_simulation.py``).
"""

import numpy as np
import pytest

from native_model.assembly import assemble, build_model
from native_model.control import design, target_poles
from native_model.modes import complex_modes


def test_square_feedforward_turns_the_forcing_into_the_reference(synthetic_system):
    """Two controlled pairs and four actuators: Pi_c is square and invertible, so eq. (32)
    holds exactly: ``Pi_c v2 = (f - 1) w_c`` (the closed modal forcing is ``f w_c``). Measured
    2.2e-13 relative (a 4x4 normal-equation solve with cond(Pi_c^H Pi_c) = 2e6, so ~1e-10 is
    the bound); tolerance 100 eps cond, as below. The opposite sign of v2 gives
    ``(1 - f) w_c``, an O(1) miss."""
    cm = complex_modes(synthetic_system(n_act=4, seed=2), track=False)
    for f in (0.0, 0.3, 1.7):
        ctrl = design(cm, n_controlled=2, target_damping=0.05, reference_fraction=f)
        Pi_c, w_c = cm.Pi[0, :4], cm.w[0, :4]
        tol = _solve_tol(Pi_c) * np.abs(w_c).max()
        np.testing.assert_allclose(Pi_c @ ctrl.v2[0], (f - 1.0) * w_c, rtol=0, atol=tol)
        # the closed-loop forcing of the controlled modes is f w_c
        np.testing.assert_allclose(w_c + Pi_c @ ctrl.v2[0], f * w_c, rtol=0, atol=tol)
        # square Pi_c: the reported closed-loop poles are exactly the requested ones
        want = target_poles(cm.lam[0, :4], 0.05)
        got = ctrl.closed_poles[0]
        assert ctrl.n_controlled == 2 and ctrl.target_damping == 0.05
        np.testing.assert_array_equal(ctrl.open_poles[0], cm.lam[0, :4])
        assert all(np.min(np.abs(got - p)) <= 1e-8 * abs(p) for p in want), (got, want)


def _solve_tol(Pi_c):
    """Relative accuracy of a least-squares solve through the normal equations."""
    return 100 * np.finfo(float).eps * np.linalg.cond(np.conj(Pi_c).T @ Pi_c)


@pytest.fixture(scope="module")
def paper_modes(paper_cfg):
    model = build_model(paper_cfg)
    sys_ = assemble(model, np.radians([40.0, 220.0]), paper_cfg.operation.crank_speed,
                    paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    return complex_modes(sys_, track=False)


def test_rectangular_feedforward_is_the_least_squares_solution(paper_modes, paper_cfg):
    """The paper's example: 6 modal rows, 3 actuators. v2 must satisfy the normal equations
    of ``min |Pi_c v - (f - 1) w_c|`` over real v: ``Re(Pi_c^H (Pi_c v2 - (f - 1) w_c)) = 0``
    (the residual orthogonal to every real actuator direction). Measured 2e-16 of
    ``|Pi_c|^2 |v2|``; tolerance 100 eps cond(Pi_c^H Pi_c), the accuracy of the normal-equation
    solve. A sign flip of the right-hand side misses by ``2 |Pi_c^H w_c|``, ~1 on this scale."""
    c = paper_cfg.control
    ctrl = design(paper_modes, c.controlled_modes, c.target_damping_ratio, c.reference_fraction)
    k = 2 * c.controlled_modes
    for i in range(paper_modes.lam.shape[0]):
        Pi_c, w_c = paper_modes.Pi[i, :k], paper_modes.w[i, :k]
        r = Pi_c @ ctrl.v2[i] - (c.reference_fraction - 1.0) * w_c
        g = (np.conj(Pi_c).T @ r).real
        scale = np.linalg.norm(Pi_c, 2) ** 2 * np.linalg.norm(ctrl.v2[i])
        assert np.max(np.abs(g)) <= _solve_tol(Pi_c) * scale
        assert np.max(np.abs(np.conj(Pi_c).T @ w_c)) > 0.1 * scale  # measured 1.0: not empty


def test_rectangular_pole_shift_is_the_least_squares_solution(paper_modes, paper_cfg):
    """``F`` minimises ``|Pi_c F - dLambda|`` column by column: the normal equations
    ``Pi_c^H (Pi_c F - dLambda) = 0`` hold (dLambda = diag(target - lambda)). Measured 1e-16
    relative; tolerance as above."""
    c = paper_cfg.control
    ctrl = design(paper_modes, c.controlled_modes, c.target_damping_ratio, c.reference_fraction)
    k = 2 * c.controlled_modes
    for i in range(paper_modes.lam.shape[0]):
        lam = paper_modes.lam[i, :k]
        dL = np.diag(target_poles(lam, c.target_damping_ratio) - lam)
        Pi_c = paper_modes.Pi[i, :k]
        g = np.conj(Pi_c).T @ (Pi_c @ ctrl.F[i] - dL)
        assert np.max(np.abs(g)) <= _solve_tol(Pi_c) * np.linalg.norm(Pi_c, 2) * np.abs(dL).max()


def test_target_poles_keep_the_frequency_and_set_the_damping():
    """``|p| = |lambda|``, ``-Re p / |p| = zeta``, same half plane of Im (exact up to rounding)."""
    lam = np.array([-1.0 + 100.0j, -1.0 - 100.0j, -30.0 + 4000.0j])
    p = target_poles(lam, 0.03)
    np.testing.assert_allclose(np.abs(p), np.abs(lam), rtol=1e-15)
    np.testing.assert_allclose(-p.real / np.abs(p), 0.03, rtol=1e-13)
    assert np.all(np.sign(p.imag) == np.sign(lam.imag))


def test_an_uncontrollable_mode_is_reported(synthetic_system):
    """An actuator set that cannot reach a controlled mode (its Pi_c row zero: actuator
    columns orthogonal to the mode's left vector) is a numerical failure, not a gain."""
    from dataclasses import replace

    from native_model.errors import NumericalError
    cm = complex_modes(synthetic_system(n_act=2, seed=4), track=False)
    Pi = cm.Pi.copy()
    Pi[:, 2:4, :] = 0.0  # mode 2 (both pair members) unreachable
    with pytest.raises(NumericalError, match="uncontrollable"):
        design(replace(cm, Pi=Pi), n_controlled=2, target_damping=0.05, reference_fraction=0.3)
    # two actuators acting alike (parallel columns): Pi_c^H Pi_c is singular
    Pi = cm.Pi.copy()
    Pi[:, :, 1] = 2.0 * Pi[:, :, 0]
    with pytest.raises(NumericalError, match="singular"):
        design(replace(cm, Pi=Pi), n_controlled=2, target_damping=0.05, reference_fraction=0.3)


def test_a_broken_conjugate_pairing_is_reported(synthetic_system):
    """Gains are real only when z_c holds conjugate pairs with conjugate Pi_c rows: a pair
    whose second member's row is not the conjugate gives complex voltages, which are refused
    (|imag| / |v| is O(1) against the round-off tolerance 1e-8)."""
    from dataclasses import replace

    from native_model.errors import NumericalError
    cm = complex_modes(synthetic_system(n_act=4, seed=2), track=False)
    Pi = cm.Pi.copy()
    Pi[:, 1, :] *= np.exp(0.7j)  # second member no longer the conjugate of the first
    with pytest.raises(NumericalError, match="feedforward voltage v2 is not real"):
        design(replace(cm, Pi=Pi), n_controlled=2, target_damping=0.05, reference_fraction=0.3)
    # Pi_c intact (real v2) but the second member's left vector re-phased: F W_c is complex
    Xl = cm.Xl.copy()
    Xl[:, :, 1] *= np.exp(0.7j)
    with pytest.raises(NumericalError, match="state feedback gain F W_c is not real"):
        design(replace(cm, Xl=Xl), n_controlled=2, target_damping=0.05, reference_fraction=0.3)


def test_an_overdamped_controlled_mode_is_reported(synthetic_system):
    from dataclasses import replace

    from native_model.errors import NumericalError
    cm = complex_modes(synthetic_system(n_act=4), track=False)
    with pytest.raises(NumericalError, match="overdamped"):
        design(replace(cm, n_pairs=np.array([1])), n_controlled=2, target_damping=0.05,
               reference_fraction=0.3)


def test_every_underdamped_mode_may_be_controlled(synthetic_system):
    """n_controlled equal to the number of pairs (4) is allowed: 8 modal rows, 4 actuators
    (Pi_c has rank N = 4, the number of independent force directions), least squares; its
    normal equations hold (tolerance as above)."""
    cm = complex_modes(synthetic_system(n_act=4, seed=5), track=False)
    assert cm.n_pairs[0] == 4
    ctrl = design(cm, n_controlled=4, target_damping=0.05, reference_fraction=0.3)
    lam, Pi_c = cm.lam[0], cm.Pi[0]
    g = np.conj(Pi_c).T @ (Pi_c @ ctrl.F[0] - np.diag(target_poles(lam, 0.05) - lam))
    assert np.max(np.abs(g)) <= _solve_tol(Pi_c) * np.linalg.norm(Pi_c, 2) * np.abs(lam).max()


def test_imaginary_parts_are_judged_relative_to_the_size():
    """``real_part_checked`` accepts round-off (|imag| <= 1e-8 |x|) and refuses more, at any
    scale: small gains (1e-6) with a 1e-6 relative imaginary part are refused too."""
    from native_model.control import real_part_checked
    from native_model.errors import NumericalError
    x = np.array([3.0 + 1e-10j, -2.0])
    np.testing.assert_array_equal(real_part_checked(x, "x"), [3.0, -2.0])
    for scale in (1e-6, 1.0, 1e6):
        with pytest.raises(NumericalError, match="not real"):
            real_part_checked(scale * np.array([1.0 + 1e-6j, 0.5]), "gain")


def test_design_at_retains_the_configured_number_of_modes_by_default(paper_cfg):
    """``design_at`` without `retained` keeps ``control.retained_modes`` pairs (its documented
    default): the same modes and gains as asking for that number explicitly, and as many pairs
    as configured, at every midpoint."""
    from native_model.control import design_at, subinterval_midpoints
    model = build_model(paper_cfg)
    sys_ = assemble(model, subinterval_midpoints(6), paper_cfg.operation.crank_speed,
                    paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    nr = paper_cfg.control.retained_modes
    cm, ctrl = design_at(sys_, paper_cfg.control)
    cm_n, ctrl_n = design_at(sys_, paper_cfg.control, nr)
    assert cm.lam.shape == (6, 2 * nr)
    np.testing.assert_array_equal(cm.lam, cm_n.lam)
    np.testing.assert_array_equal(ctrl.Fx, ctrl_n.Fx)
