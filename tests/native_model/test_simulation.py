"""Time-varying solution, controller and periodic steady state (sections 2.2, 3.2, 4)."""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.control import design, target_poles
from native_model.modes import complex_modes
from native_model.simulation import Propagation, march, precompute, steady_state


@pytest.fixture(scope="module")
def model(paper_cfg):
    return build_model(paper_cfg)


@pytest.fixture(scope="module")
def prop_full(model):
    return precompute(model, Propagation.of(model.cfg, 360, control=True))


def test_truncated_path_approaches_full_path(model):
    """The modal path's error against the full path falls as modes are retained, and with
    all N modes retained the two paths agree to round-off (both with the paper's scheme)."""
    full = march(precompute(model, Propagation.of(model.cfg, 120, scheme="paper")), 2).q
    errs = []
    for nr in (5, 15, 20, model.n_dof):  # measured 0.26, 0.18, 0.09, 2e-9 (coupler midpoint ~ same)
        q = march(precompute(model, Propagation.of(model.cfg, 120, path="modal", retained=nr)), 2).q
        errs.append(np.max(np.abs(q - full)) / np.max(np.abs(full)))
    assert errs[0] > errs[1] > errs[2] > errs[3]
    assert errs[3] < 1e-8  # all modes: only round-off of the eigenvector projections


@pytest.mark.slow
def test_results_converge_as_subintervals_double(model):
    """Constant matrices at each subinterval's mid-angle converge as S doubles.

    Measured on the paper mesh (first cycle of the coupler midpoint, max error over the cycle
    relative to its peak, against S = 11520): 32 % (S = 360), 25 % (720), 11 % (1440),
    0.61 % (2880), 0.15 % (5760). The midpoint rule is second order only once
    omega_max * dt << 1 (omega_max ~ 2.2e5 rad/s, the axial modes): at S = 11520 that product
    is still ~3, so the observed rate of the last doubling is ~1.6, not 2. Asserted: the
    successive differences shrink with every doubling from 2880 on, by at least 2x, and the
    5760 -> 11520 change is below 0.3 % of the peak (measured 0.16 %).
    """
    i = [model.mesh.dof("coupler.n2.X"), model.mesh.dof("coupler.n2.Y")]
    q = {S: march(precompute(model, Propagation.of(model.cfg, S, scheme="paper")), 1).q[:: S // 360][:, i]
         for S in (2880, 5760, 11520)}
    peak = np.max(np.abs(q[11520]))
    d1 = np.max(np.abs(q[2880] - q[5760])) / peak
    d2 = np.max(np.abs(q[5760] - q[11520])) / peak
    assert d2 < d1 / 2 and d2 < 3e-3, (d1, d2)


def test_marched_response_converges_to_monodromy_steady_state(prop_full):
    """|mu|max^cycles decays below 1e-10 after enough cycles: the march equals the steady cycle
    to 1e-9 of its peak (remaining transient |mu|^n times a start offset of a few peaks;
    measured 9e-11)."""
    p = prop_full.open_loop
    ss = steady_state(p)
    n = int(np.ceil(np.log(1e-10) / np.log(ss.floquet_max_abs))) + 1
    r = march(p, n)
    S = p.samples_per_cycle
    last = r.q[-S - 1:]
    assert np.allclose(last, ss.response.q, rtol=0, atol=1e-9 * np.abs(ss.response.q).max())


def test_marched_closed_loop_converges_to_its_monodromy_steady_state(prop_full):
    """The unsaturated closed loop marched from rest (step by step, not through the
    monodromy product) reaches the steady cycle solved from (I - Phi) y0 = y_p: its transient
    decays as |mu|max^cycles, so after n cycles with |mu|^n < 1e-10 the last cycle equals the
    steady one to 1e-9 of its peak (the remaining transient is |mu|^n < 1e-10 times the
    start's offset from the cycle, a few peaks; measured 1.6e-11). The closed loop is also more damped
    than the open loop (smaller largest Floquet multiplier)."""
    ss = steady_state(prop_full)
    n = int(np.ceil(np.log(1e-10) / np.log(ss.floquet_max_abs))) + 1
    r = march(prop_full, n)  # no limit: the unsaturated loop
    S = prop_full.samples_per_cycle
    peak = np.abs(ss.response.q).max()
    assert np.max(np.abs(r.q[-S - 1:] - ss.response.q)) <= 1e-9 * peak
    assert ss.floquet_max_abs < steady_state(prop_full.open_loop).floquet_max_abs


def test_saturated_steps_apply_exactly_the_clipped_feedback(prop_full, paper_cfg):
    """Each subinterval starts from the state y_k = {q', q} at its boundary. Where the feedback
    ``v = F_x y_k + v2`` exceeds the limit the step must be the open loop with ``clip(v)`` held:
    ``y_{k+1} = Phi y_k + gQ + GD clip(v)``, and the recorded voltage is ``clip(v)``; elsewhere
    the continuous closed loop ``Phi_cl y_k + g_cl``. The march does exactly these products
    (measured: equal to the last bit); 1e-12 of the state allows a reordered sum. The paper's loop saturates (its feedforward alone
    needs more than 500 V), so both kinds of steps occur."""
    lim = paper_cfg.control.actuator_limit_V
    p = prop_full
    r = march(p, 1, limit=lim)
    S = p.subintervals
    y = np.concatenate([r.dq, r.q], axis=1)
    scale = np.abs(y).max()
    assert 0 < r.saturated[:S].sum() < S
    for k in range(S):
        v = p.Fy[k] @ y[k] + p.v2[k]
        if r.saturated[k]:
            assert np.max(np.abs(v)) > lim
            np.testing.assert_allclose(r.voltages[k], np.clip(v, -lim, lim), rtol=1e-12, atol=1e-9)
            step = p.plant.Phi[k] @ y[k] + p.plant.gQ[k] + p.plant.GD[k] @ np.clip(v, -lim, lim)
        else:
            assert np.max(np.abs(v)) <= lim
            np.testing.assert_allclose(r.voltages[k], v, rtol=1e-12, atol=1e-9)
            step = p.Phi_cl[k] @ y[k] + p.g_cl[k]
        np.testing.assert_allclose(y[k + 1], step, rtol=0, atol=1e-12 * scale)


def test_exact_pole_placement_with_enough_actuators(synthetic_system):
    """With as many actuators as controlled complex states Pi_c is square: the least-squares
    pole shift is exact, and the physical closed loop has exactly the requested poles."""
    cm = complex_modes(synthetic_system(n_act=4), track=False)
    ctrl = design(cm, n_controlled=2, target_damping=0.05, reference_fraction=0.3)
    want = target_poles(cm.lam[0, :4], 0.05)
    got = np.linalg.eigvals(np.diag(cm.lam[0, :4]) + cm.Pi[0, :4] @ ctrl.F[0])
    # paired by distance (sorting conjugates with equal real parts is not stable)
    assert all(np.min(np.abs(got - w_)) <= 1e-10 * abs(w_) for w_ in want)
    S = -np.linalg.solve(cm.A[0], cm.B[0])
    AD = np.linalg.solve(cm.A[0], -np.concatenate([np.zeros((4, 4)), np.eye(4) @ synthetic_system(4).D_a[0]]))
    lam_cl = np.linalg.eigvals(S + AD @ ctrl.Fx[0])
    for w_ in want:
        assert np.min(np.abs(lam_cl - w_)) < 1e-8 * abs(w_)
    # the uncontrolled pairs are untouched (block-triangular closed loop in modal space)
    for l in cm.lam[0, 4:]:
        assert np.min(np.abs(lam_cl - l)) < 1e-8 * abs(l)


def test_one_actuator_per_pair_shifts_damping_half_way(synthetic_system):
    """A single pair (lambda, conj) and one actuator: Pi_c = [p, conj p]^T, real voltage needs
    F = [f, conj f], and the least-squares solution of Pi_c F = diag(d, conj d) is p f = d / 2:
    exactly half the requested shift. (Why the paper's example reaches ~0.02, not 0.03.)"""
    cm = complex_modes(synthetic_system(n_act=1, seed=3), track=False)
    ctrl = design(cm, n_controlled=1, target_damping=0.03, reference_fraction=0.3)
    lam = cm.lam[0, 0]
    d = target_poles(np.array([lam]), 0.03)[0] - lam
    assert cm.Pi[0, 0, 0] * ctrl.F[0, 0, 0] == pytest.approx(d / 2, rel=1e-10)


def test_gains_are_invariant_to_eigenvector_phase(model, paper_cfg):
    """Conjugate-transpose least squares: re-phasing each eigenvector pair (chi -> e^{i a} chi,
    chi' -> e^{-i a} chi') leaves the physical gain F W_c and v2 unchanged (ERRATA sec. 4)."""
    from native_model.assembly import assemble
    cm = complex_modes(assemble(model, [1.1], paper_cfg.operation.crank_speed,
                                paper_cfg.model.damping, paper_cfg.model.damping_ratio), track=False)
    c = paper_cfg.control
    base = design(cm, c.controlled_modes, c.target_damping_ratio, c.reference_fraction)
    ph = np.exp(1j * np.random.default_rng(5).uniform(0, 2 * np.pi, cm.lam.shape[1] // 2))
    f = np.empty(cm.lam.shape[1], complex)
    f[0::2], f[1::2] = ph, np.conj(ph)
    cm2 = replace(cm, X=cm.X * f, Xl=cm.Xl / f, Pi=cm.Pi / f[None, :, None], w=cm.w / f, H=cm.H * f)
    new = design(cm2, c.controlled_modes, c.target_damping_ratio, c.reference_fraction)
    assert np.allclose(new.Fx, base.Fx, rtol=1e-9, atol=1e-9 * np.abs(base.Fx).max())
    assert np.allclose(new.v2, base.v2, rtol=1e-9)
    # with the printed plain transpose the gains do change
    PiT = cm2.Pi[:, :6, :]
    Fplain = np.linalg.solve(np.swapaxes(PiT, 1, 2) @ PiT,
                             np.swapaxes(PiT, 1, 2) @ ((target_poles(cm2.lam[:, :6], 0.03) - cm2.lam[:, :6])[:, :, None] * np.eye(6)))
    W = np.swapaxes(cm2.Xl[:, :, :6] / cm2.a[:, None, :6], 1, 2) @ cm2.A
    assert not np.allclose((Fplain @ W).real, base.Fx, rtol=1e-3)


def test_saturating_loop_steady_cycle_repeats(model, prop_full, paper_cfg):
    """The periodic cycle found for the saturating loop repeats itself (to STEADY_CHANGE)."""
    from native_model.study import STEADY_CHANGE, saturated_steady_cycle
    lim = paper_cfg.control.actuator_limit_V
    S = prop_full.samples_per_cycle
    Cmid = model.outputs.coupler_midpoint.sampled(S)
    r = march(prop_full, 2, lim)
    cyc, n = saturated_steady_cycle(prop_full, r, Cmid, lim)
    r2 = march(prop_full, 2 + n, lim)
    last = np.einsum("nij,nj->ni", Cmid[np.arange(S + 1) % S], r2.q[-S - 1:])
    assert np.max(np.abs(last - cyc)) <= 1e-9 * np.max(np.abs(cyc))  # the same march, replayed
    r3 = march(prop_full, 3 + n, lim)
    nxt = np.einsum("nij,nj->ni", Cmid[np.arange(S + 1) % S], r3.q[-S - 1:])
    assert np.max(np.abs(nxt - cyc)) <= 2 * STEADY_CHANGE * np.max(np.abs(cyc))


@pytest.mark.parametrize("field, value", [("subintervals", 3), ("crank_speed", 0.0), ("scheme", "euler"),
                                          ("path", "reduced"), ("steps_per_subinterval", 0),
                                          ("resolution_deg", 91.0), ("control", True)])
def test_propagation_settings_are_checked_when_made(paper_cfg, field, value):
    """Bad settings are refused when the settings are made (also by ``replace``), naming the
    setting, before any model is touched; the configuration's own settings pass."""
    from native_model.errors import InputError
    good = Propagation.of(paper_cfg)
    with pytest.raises(InputError) as exc:
        replace(good, **{field: value})
    assert exc.value.parameter == field


def test_designed_control_needs_enough_retained_modes_and_gains_the_full_path(paper_cfg):
    """A controller of more modes than are retained, and given gains on the modal path, are
    refused when the settings are made."""
    from native_model.errors import InputError
    with pytest.raises(InputError, match="exceeds the retained modes"):
        Propagation.of(paper_cfg, control=True, retained=paper_cfg.control.controlled_modes - 1)
    with pytest.raises(InputError, match="the full path"):
        Propagation.of(paper_cfg, 8, control=True, gains=(np.zeros((8, 3, 60)), np.zeros((8, 3))), path="modal")
