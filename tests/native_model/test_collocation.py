"""Radau IIA collocation on the second-order form: order, dense output, periodic and limit cases.

External truths: a manufactured solution of a time-varying system (the load is computed
from a chosen q(t)), the classical order 5 of 3-stage Radau IIA at the step points and order
4 (= s + 1) of its collocation polynomial between them, the decay of the transient at the
rate of the largest Floquet multiplier, and the quasi-static limit of slow crank speeds.
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model import assembly
from native_model.assembly import assemble, build_model
from native_model.collocation import RADAU_C, RADAU_ORDER, lagrange_weights, radau_maps
from native_model.parameters import with_overrides
from native_model.simulation import (
    FactoredOpenLoop,
    Propagation,
    march,
    precompute,
    steady_state,
)


def _manufactured(t):
    """M, C, K, B (time-varying, 2 DOF, one input) and the exact q, q', q''."""
    t = np.asarray(t, float)
    z = np.zeros_like(t)
    M = np.stack([np.stack([2 + np.sin(t), 0.3 + z], -1), np.stack([0.3 + z, 1.5 + 0.5 * np.cos(t)], -1)], -2)
    C = np.stack([np.stack([0.4 + z, 0.1 * np.sin(t)], -1), np.stack([-0.1 * np.sin(t), 0.3 + z], -1)], -2)
    K = np.stack([np.stack([50 + 10 * np.sin(2 * t), -5 + z], -1), np.stack([-5 + z, 80 + 5 * np.cos(t)], -1)], -2)
    B = np.stack([1.0 + z, t], -1)[..., None]
    q = np.stack([np.sin(3 * t) + 0.5 * np.cos(t), np.cos(2 * t) - 0.2 * np.sin(5 * t)], -1)
    dq = np.stack([3 * np.cos(3 * t) - 0.5 * np.sin(t), -2 * np.sin(2 * t) - np.cos(5 * t)], -1)
    ddq = np.stack([-9 * np.sin(3 * t) - 0.5 * np.cos(t), -4 * np.cos(2 * t) + 5 * np.sin(5 * t)], -1)
    return M, C, K, B, q, dq, ddq


def _manufactured_errors(n, T=2.0, v=0.7):
    """Errors at t = T (state) and at the step midpoints (dense output) with n steps."""
    h = T / n
    ts = (np.arange(n)[:, None] + RADAU_C[None, :]) * h
    M, C, K, B, q, dq, ddq = _manufactured(ts)
    F = (M @ ddq[..., None] + C @ dq[..., None] + K @ q[..., None])[..., 0] - B[..., 0] * v
    maps = radau_maps(M, C, K, F, B, h)
    _, _, _, _, q0, dq0, _ = _manufactured(np.array([0.0]))
    x = np.concatenate([dq0[0], q0[0]])
    w = lagrange_weights(np.array([0.5]))[0]
    dense_err = 0.0
    for k in range(n):
        st = maps.stage[k] @ x + maps.stage_g[k] + maps.stage_G[k] @ [v]
        xn = maps.Phi[k] @ x + maps.g[k] + maps.G[k] @ [v]
        xm = w @ np.stack([x, st[0], st[1], xn])
        _, _, _, _, qm, dqm, _ = _manufactured(np.array([(k + 0.5) * h]))
        dense_err = max(dense_err, np.max(np.abs(xm - np.concatenate([dqm[0], qm[0]]))))
        x = xn
    _, _, _, _, qT, dqT, _ = _manufactured(np.array([T]))
    return np.max(np.abs(x - np.concatenate([dqT[0], qT[0]]))), dense_err


def test_manufactured_solution_converges_at_order_five():
    """Fitted order of the end-point error 5 (Radau IIA, s = 3: 2s - 1), of the dense output
    between step points 4 (the collocation polynomial, s + 1). Tolerances: +-0.4 on the
    fitted slopes (measured 4.99 and 4.38 over these step counts: the dense output is still
    pre-asymptotic at 80 steps, above its order 4)."""
    ns = np.array([10, 20, 40, 80])
    errs = np.array([_manufactured_errors(n) for n in ns])
    end_rate = -np.polyfit(np.log(ns), np.log(errs[:, 0]), 1)[0]
    dense_rate = -np.polyfit(np.log(ns), np.log(errs[:, 1]), 1)[0]
    assert end_rate == pytest.approx(RADAU_ORDER, abs=0.4), errs
    assert dense_rate == pytest.approx(4.0, abs=0.4), errs


def test_manufactured_check_sees_a_wrong_coefficient():
    """A perturbed Radau weight (the check's deliberate defect) drops the order to 1."""
    import native_model.collocation as col
    good = col.RADAU_A.copy()
    try:
        col.RADAU_A[2, 2] += 1e-3
        col.RADAU_A2[:] = col.RADAU_A @ col.RADAU_A
        e = [_manufactured_errors(n)[0] for n in (20, 40)]
    finally:
        col.RADAU_A[:] = good
        col.RADAU_A2[:] = good @ good
    assert np.log2(e[0] / e[1]) < 2.0


@pytest.fixture(scope="module")
def stiff_cfg(paper_cfg):
    """Stiffness-proportional damping: sparse, so the uncontrolled path has factored steps."""
    return with_overrides(paper_cfg, model={"damping": "stiffness"})


def _steady_mid(model, S):
    ss = steady_state(precompute(model, Propagation.of(model.cfg, S)))
    C = model.outputs.coupler_midpoint.sampled(360)
    return np.einsum("nij,nj->ni", C, ss.response.q[:360])


def test_linkage_steady_state_converges_at_order_five(stiff_cfg):
    """Paper mesh, 398 rpm: the steady coupler-midpoint error against S = 480 steps, fitted over
    S = 60..120 steps per cycle, has slope 5 (measured 4.8: 5.0e-3, 7.7e-4, 1.9e-4 of the peak).
    Tolerance 0.5: the first point is at the edge of the asymptotic range (the first modes have
    omega h ~ 0.5 at S = 60)."""
    model = build_model(stiff_cfg)
    ref = _steady_mid(model, 480)
    Ss = np.array([60, 90, 120])
    err = [np.max(np.abs(_steady_mid(model, S) - ref)) / np.max(np.abs(ref)) for S in Ss]
    rate = -np.polyfit(np.log(Ss), np.log(err), 1)[0]
    assert rate == pytest.approx(RADAU_ORDER, abs=0.5), err


def test_march_from_rest_reaches_the_periodic_solution(stiff_cfg):
    """The transient from rest decays like |mu_max|^n: after n cycles with |mu_max|^n < 1e-9 the
    marched cycle equals the Newton-Krylov periodic cycle (independent computations: marching
    vs. GMRES shooting) to 1e-8 of the peak."""
    model = build_model(stiff_cfg)
    p = precompute(model, Propagation.of(model.cfg, 90))
    assert isinstance(p, FactoredOpenLoop)
    ss = steady_state(p)
    n = int(np.ceil(np.log(1e-9) / np.log(ss.floquet_max_abs)))
    r = march(p, n)
    per = p.samples_per_cycle
    assert np.allclose(r.q[-per - 1:], ss.response.q, rtol=0, atol=1e-8 * np.abs(ss.response.q).max())


def test_shooting_multipliers_and_state_match_dense_monodromy(stiff_cfg):
    """The Ritz values of the shooting's Arnoldi basis contain the dominant Floquet multiplier of
    the dense monodromy matrix (to 1e-6), and the periodic state is its fixed point."""
    model = build_model(stiff_cfg)
    p = precompute(model, Propagation.of(model.cfg, 45))
    ss = steady_state(p)
    Phi, yp = p.monodromy()
    mu = np.linalg.eigvals(Phi)
    assert ss.floquet_max_abs == pytest.approx(np.max(np.abs(mu)), rel=1e-6)
    assert np.allclose(Phi @ ss.y0 + yp, ss.y0, rtol=0, atol=1e-8 * np.abs(ss.y0).max())


def test_factored_and_explicit_maps_agree(stiff_cfg):
    """The banded-LU steps and the dense step maps solve the same stage equations: the same
    steady cycle to 1e-8 (round-off of the stiff stage systems, measured 1e-10)."""
    model = build_model(stiff_cfg)
    a = steady_state(precompute(model, Propagation.of(model.cfg, 60)))
    b = steady_state(precompute(model, Propagation.of(model.cfg, 60, control=True)).open_loop)
    assert np.allclose(a.response.q, b.response.q, rtol=0, atol=1e-8 * np.abs(b.response.q).max())


def test_zero_speed_limit_is_quasi_static(stiff_cfg):
    """As the crank slows the steady response tends to the quasi-static q = K^-1 P at each angle.
    The dynamic part is first order in speed (damping force 2 zeta Omega/omega_1 of the elastic
    one) plus second order (inertia): measured 1.7e-3, 5.7e-4, 2.2e-4 of the peak at 1/8, 1/16,
    1/32 of 398 rpm. Asserted: each halving cuts it by at least 40 %, and below 4e-4 at 1/32."""
    d = []
    for f in (8, 16, 32):
        cfg = with_overrides(stiff_cfg, operation={"crank_speed_rpm": 398.0 / f})
        model = build_model(cfg)
        q = steady_state(precompute(model, Propagation.of(model.cfg, 90))).response.q[:360]
        s = assemble(model, np.arange(360) * 2 * np.pi / 360, cfg.operation.crank_speed,
                     cfg.model.damping, cfg.model.damping_ratio)
        qs = np.linalg.solve(s.K, s.P[..., None])[..., 0]
        d.append(np.max(np.abs(q - qs)) / np.max(np.abs(qs)))
    assert d[1] < 0.6 * d[0] and d[2] < 0.6 * d[1] and d[2] < 4e-4, d


def test_one_model_serves_every_speed_and_damping(stiff_cfg, monkeypatch):
    """Settings apart from the model: a speed sweep and a damping change run on one model
    without building any of it again (no call of the model builders) and give the same steady
    cycle as a model built from a configuration with those settings: bitwise where the speeds
    agree to the last bit, 3.6e-12 at 1.3x (there the rpm -> rad/s conversion rounds the speed
    differently, 7e-15 rad/s)."""
    model = build_model(stiff_cfg)
    builds = []
    for name in ("build_model", "build_structure", "build_mesh", "element_inputs"):
        original = getattr(assembly, name)
        monkeypatch.setattr(assembly, name, lambda *a, _f=original, **k: builds.append(_f) or _f(*a, **k))
    base = Propagation.of(stiff_cfg, 45)
    runs = [("crank_speed_rpm", 0.6, replace(base, crank_speed=0.6 * base.crank_speed)),
            ("crank_speed_rpm", 1.3, replace(base, crank_speed=1.3 * base.crank_speed)),
            ("damping_ratio", 2.0, replace(base, damping_ratio=2.0 * base.damping_ratio))]
    swept = [steady_state(precompute(model, s)) for _, _, s in runs]
    assert builds == []
    monkeypatch.undo()
    for (key, f, s), a in zip(runs, swept):
        section = "operation" if key == "crank_speed_rpm" else "model"
        value = f * (stiff_cfg.operation.crank_speed_rpm if section == "operation" else stiff_cfg.model.damping_ratio)
        cfg = with_overrides(stiff_cfg, **{section: {key: value}})
        b = steady_state(precompute(build_model(cfg), Propagation.of(cfg, 45)))
        assert np.allclose(a.response.q, b.response.q, rtol=0, atol=1e-10 * np.abs(b.response.q).max()), key
        assert a.response.time[-1] == pytest.approx(2 * np.pi / s.crank_speed)
    # the check can fail: the speed is not ignored
    assert not np.allclose(swept[0].response.q, swept[1].response.q, rtol=0, atol=1e-3 * np.abs(swept[1].response.q).max())


def _paper_stage_system(model, n_steps, w):
    """Stage matrices of `n_steps` Radau steps of one cycle at crank speed `w`, and the step."""
    h = 2 * np.pi / w / n_steps
    st = assemble(model, (w * h * (np.arange(n_steps)[:, None] + RADAU_C[None, :])).ravel(), w,
                  model.cfg.model.damping, model.cfg.model.damping_ratio)
    N = model.n_dof
    shp = (n_steps, 3)
    return ([getattr(st, a).reshape(shp + (N, N)) for a in ("M", "C", "K")]
            + [st.P.reshape(shp + (N,)), -st.D_a.reshape(shp + (N, -1))], h)


def _stage_solve_reference(M, C, K, F, B, h, x, v, transpose=False):
    """One Radau step by the stage equations of the module docstring, each step's 3N system
    built block by block and solved by ``np.linalg.solve`` (``transpose``: the blocks of the
    transposed stage matrix, the deliberate defect)."""
    from native_model.collocation import RADAU_A
    N = M.shape[-1]
    A2 = RADAU_A @ RADAU_A
    out = []
    for k in range(M.shape[0]):
        J = np.block([[(i == j) * M[k, i] + h * RADAU_A[i, j] * C[k, i] + h * h * A2[i, j] * K[k, i]
                       for j in range(3)] for i in range(3)])
        p, q = x[:N], x[N:]
        r = np.concatenate([F[k, i] + B[k, i] @ v - C[k, i] @ p - K[k, i] @ (q + h * RADAU_C[i] * p)
                            for i in range(3)])
        a = np.linalg.solve(J.T if transpose else J, r).reshape(3, N)
        out.append(np.concatenate([p + h * RADAU_A[2] @ a, q + h * p + h * h * A2[2] @ a]))
    return np.array(out)


def test_radau_maps_solve_the_stage_equations(paper_cfg):
    """The step maps (stage systems solved by LAPACK in place, stored transposed) give the
    step of the stage equations solved directly: to 1e-10 of the state (round-off of the
    stiff stage systems; measured 6e-12). The check fails the transposed stage matrix (off
    by 400 times the state). A singular stage matrix is reported."""
    from native_model.errors import NumericalError
    model = build_model(paper_cfg)
    (M, C, K, F, B), h = _paper_stage_system(model, 24, paper_cfg.operation.crank_speed)
    rng = np.random.default_rng(7)
    N = model.n_dof
    x = rng.normal(size=2 * N) * np.concatenate([np.full(N, 1e-2), np.full(N, 1e-4)])
    v = rng.normal(size=B.shape[-1]) * 50.0
    op = radau_maps(M, C, K, F, B, h)
    got = op.Phi @ x + op.g + op.G @ v
    want = _stage_solve_reference(M, C, K, F, B, h, x, v)
    assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
    wrong = _stage_solve_reference(M, C, K, F, B, h, x, v, transpose=True)
    assert np.abs(wrong - want).max() > 1e-2 * np.abs(want).max()
    with pytest.raises(NumericalError, match="singular"):
        radau_maps(0 * M, 0 * C, 0 * K, F, B, h)


def test_closed_loop_maps_equal_the_collocation_of_the_closed_loop(paper_cfg):
    """The held-gain closed loop from the open loop's stage-input maps (Woodbury, a 3 n_a system
    per step) equals the collocation of the closed-loop system itself (``C - B F_p``,
    ``K - B F_q``, load ``+ B v2`` in the stage matrices): step and stage maps to 1e-10
    (round-off of the stiff stage systems; measured 9e-12). The check fails a law applied from
    the step start only (the open loop's G times F): off by 22 %."""
    from native_model.collocation import closed_loop_maps
    model = build_model(paper_cfg)
    (M, C, K, F, B), h = _paper_stage_system(model, 24, paper_cfg.operation.crank_speed)
    rng = np.random.default_rng(5)
    N = model.n_dof
    Fy = rng.normal(size=(24, B.shape[-1], 2 * N)) * 20.0
    v2 = rng.normal(size=(24, B.shape[-1])) * 100.0
    op = radau_maps(M, C, K, F, B, h)
    got = closed_loop_maps(op, Fy, v2)
    BF = B @ Fy[:, None]
    want = radau_maps(M, C - BF[..., :N], K - BF[..., N:], F + (B @ v2[:, None, :, None])[..., 0], B, h)
    for a in ("Phi", "g", "stage", "stage_g"):
        x, y = getattr(got, a), getattr(want, a)
        assert np.abs(x - y).max() <= 1e-10 * np.abs(y).max(), a
    held = op.Phi + op.G @ Fy
    assert np.abs(held - want.Phi).max() > 1e-2 * np.abs(want.Phi).max()


@pytest.mark.parametrize("damping", ["modal", "stiffness"])
def test_subinterval_maps_are_the_products_of_the_step_maps(paper_cfg, damping):
    """A piece's maps (open loop with the input held, and closed loop) are the products of its
    Radau steps' maps, formed batch by batch from the stage systems assembled straight from the
    model's linear combinations (:mod:`native_model.stage_systems`): equal to the step-by-step
    products of :func:`radau_maps` on the assembled matrices to 1e-10 (round-off of the stiff
    stage systems; measured 4e-11), for each damping model (the dense modal damping is added
    to the blocks separately). The check fails pieces that start one step late (load part off
    by 9 %)."""
    from native_model.collocation import closed_loop_maps
    from native_model.subinterval_maps import subinterval_maps, subintervals_per_batch
    cfg = with_overrides(paper_cfg, model={"damping": damping})
    model = build_model(cfg)
    w = cfg.operation.crank_speed
    m, p = 4, 2
    chunk = subintervals_per_batch(m)
    S = chunk + 4                                        # two batches, 2 pieces of 2 steps each
    rng = np.random.default_rng(6)
    N, na = model.n_dof, len(cfg.actuators)
    Fy, v2 = rng.normal(size=(S, na, 2 * N)) * 20.0, rng.normal(size=(S, na)) * 100.0
    got = subinterval_maps(model, S, m, p, w, Fy, v2, damping=damping, ratio=cfg.model.damping_ratio)
    sysm, h = _paper_stage_system(model, S * m, w)
    op = radau_maps(*sysm, h)
    cl = closed_loop_maps(op, np.repeat(Fy, m, axis=0), np.repeat(v2, m, axis=0))
    assert got.h == pytest.approx(2 * h) and got.steps_per_piece == 2 and got.Phi.shape[0] == S * p

    def product(j, shift=0):
        a, b = 2 * j + shift, 2 * j + 1 + shift
        return (op.Phi[b] @ op.Phi[a], op.Phi[b] @ op.g[a] + op.g[b], op.Phi[b] @ op.G[a] + op.G[b],
                cl.Phi[b] @ cl.Phi[a], cl.Phi[b] @ cl.g[a] + cl.g[b])
    for j in (0, 17, 2 * chunk + 1, S * p - 1):
        for x, y in zip((got.Phi[j], got.g[j], got.G[j], got.Phi_cl[j], got.g_cl[j]), product(j)):
            assert np.abs(x - y).max() <= 1e-10 * np.abs(y).max(), j
    late = product(5, shift=1)
    assert np.abs(got.g[5] - late[1]).max() > 1e-2 * np.abs(late[1]).max()


@pytest.mark.parametrize("damping", ["modal", "stiffness"])
def test_model_step_maps_equal_the_maps_of_the_assembled_matrices(paper_cfg, damping):
    """The step maps from the stage systems assembled straight from the model (the explicit Radau
    maps of the full path) equal :func:`radau_maps` of the assembled stage matrices: every map
    (end of step, the two inner stages, the stage inputs) to 1e-10 (round-off of the stiff stage
    systems; measured 1.4e-11). The check fails maps one step late (off by 54 %)."""
    from native_model.stage_systems import model_step_maps
    cfg = with_overrides(paper_cfg, model={"damping": damping})
    model = build_model(cfg)
    w = cfg.operation.crank_speed
    n = 40                                               # two batches of stage systems
    got = model_step_maps(model, n, w, damping, cfg.model.damping_ratio)
    sysm, h = _paper_stage_system(model, n, w)
    want = radau_maps(*sysm, h)
    for a in ("Phi", "g", "G", "stage", "stage_g", "stage_G", "U"):
        x, y = getattr(got, a), getattr(want, a)
        assert np.abs(x - y).max() <= 1e-10 * np.abs(y).max(), a
    assert np.abs(got.g[1:] - want.g[:-1]).max() > 1e-2 * np.abs(want.g).max()


def test_model_step_maps_without_a_modal_damping_series(paper_cfg, monkeypatch):
    """Where the modal damping has no Fourier series (a linkage with rigid-body modes: it is
    then formed by eigen-decomposition at every angle, from ``M`` and ``K_structural``), the
    step maps from the stage systems assembled straight from the model still equal
    :func:`radau_maps` of the assembled matrices to 1e-10 (round-off of the stiff stage
    systems, as with the series; measured 4.8e-11): the stage systems then ask for the
    structural stiffness too. Maps one step late fail the check."""
    import native_model.assembly as assembly
    import native_model.stage_systems as stage_systems
    from native_model.stage_systems import model_step_maps
    for module in (assembly, stage_systems):
        monkeypatch.setattr(module, "modal_damping_series", lambda model: None)
    model = build_model(paper_cfg)
    w = paper_cfg.operation.crank_speed
    n = 12
    got = model_step_maps(model, n, w, "modal", paper_cfg.model.damping_ratio)
    sysm, h = _paper_stage_system(model, n, w)
    want = radau_maps(*sysm, h)
    for a in ("Phi", "g", "G", "stage", "U"):
        x, y = getattr(got, a), getattr(want, a)
        assert np.abs(x - y).max() <= 1e-10 * np.abs(y).max(), a
    assert np.abs(got.g[1:] - want.g[:-1]).max() > 1e-2 * np.abs(want.g).max()


def test_stage_systems_without_a_workspace_are_those_built_in_one(paper_cfg):
    """The workspace of :func:`~native_model.stage_systems.stage_systems` is storage only: the
    stage matrices and right-hand sides built without one (fresh memory) are bitwise those
    built in a caller's buffer of the documented size, for both damping models."""
    from native_model.stage_systems import stage_system_columns, stage_systems
    model = build_model(paper_cfg)
    w = paper_cfg.operation.crank_speed
    h = 2 * np.pi / w / 720
    angles = w * h * (np.arange(5)[:, None] + RADAU_C[None, :])
    N, na = model.n_dof, len(paper_cfg.actuators)
    for damping in ("modal", "stiffness"):
        work = np.full((5, 3 * N * (3 * N + stage_system_columns(N, na))), np.nan)
        fresh = stage_systems(model, angles, w, h, damping, paper_cfg.model.damping_ratio)
        given = stage_systems(model, angles, w, h, damping, paper_cfg.model.damping_ratio, work)
        for x, y in zip(fresh, given):
            np.testing.assert_array_equal(x, y)


def test_pieces_per_subinterval_are_the_samples_on_step_boundaries():
    """``p = samples / S`` pieces per gain subinterval only when every sample falls on a step
    boundary: the samples a whole multiple of S, at least one per subinterval, and p dividing
    the m steps; otherwise None (the per-step path)."""
    from native_model.subinterval_maps import pieces_per_subinterval
    assert pieces_per_subinterval(360, 8, 360) == 1         # one sample per subinterval
    assert pieces_per_subinterval(180, 8, 360) == 2
    assert pieces_per_subinterval(90, 8, 360) == 4
    assert pieces_per_subinterval(120, 6, 360) == 3
    assert pieces_per_subinterval(100, 6, 360) is None      # 3.6 samples per subinterval
    assert pieces_per_subinterval(720, 8, 360) is None      # fewer samples than subintervals
    assert pieces_per_subinterval(90, 6, 360) is None       # 4 pieces do not divide 6 steps
