"""Defining properties of the dynamic geometric-stiffness solutions (``native_model.geometric``).

Fast checks on the paper mesh at 398 rpm (stiffness damping): the fixed point's steady cycle
is periodic and its strain table is its own strains; the iteration's bookkeeping (start,
count, cap); failures are reported; the controlled paths apply their control law (a
collocated velocity feedback, which adds damping: the Floquet multipliers shrink) and
saturate at the limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from native_model import geometric as gs
from native_model.assembly import assemble, build_model
from native_model.errors import InputError, NumericalError
from native_model.parameters import with_overrides
from native_model.simulation import MapClosedLoop, MapOpenLoop, Propagation

S = 180          # paper-scheme subintervals: converges in 17 iterations (0.2 s)
STEPS = 60       # Radau steps of the transient


@pytest.fixture(scope="module")
def model(paper_cfg):
    cfg = with_overrides(paper_cfg, model={"geometric_stiffness": "dynamic", "damping": "stiffness"},
                         operation={"crank_speed_rpm": 398.0})
    return build_model(cfg)


@pytest.fixture(scope="module")
def steady(model):
    return gs.dynamic_steady_state(model, Propagation.of(model.cfg, S))


def _velocity_feedback(model, n, gain=1e4, offset=20.0):
    """Gains ``(Fx, v2)`` of the collocated law ``v = g D_a^T q' + v_0`` at the mid angles of
    `n` subintervals: the actuator force ``-D_a v`` then holds ``-g D_a D_a^T q'``, a positive
    semi-definite damping, plus a constant input."""
    mid = (np.arange(n) + 0.5) * 2 * np.pi / n
    Da = assemble(model, mid, model.cfg.operation.crank_speed, damping="none").D_a
    Fx = np.concatenate([gain * np.swapaxes(Da, 1, 2), np.zeros((n, Da.shape[2], model.n_dof))], axis=2)
    return Fx, np.full((n, Da.shape[2]), offset)


def _state(r):
    return np.concatenate([r.dq, r.q], axis=1)


def _assert_cap_is_the_iterations_allowed(monkeypatch, solve, n, match="fixed-point iterations"):
    """`solve` converges in n fixed-point iterations with a cap of n and is reported as not
    converging (NumericalError matching `match`) with a cap of n - 1."""
    monkeypatch.setattr(gs, "FIXED_POINT_MAX", n)
    assert solve().iterations == [n]
    monkeypatch.setattr(gs, "FIXED_POINT_MAX", n - 1)
    with pytest.raises(NumericalError, match=match):
        solve()


def test_dynamic_steady_cycle_is_periodic_and_tabulates_its_own_strains(model, steady):
    """The steady cycle starts from ``y0`` and returns to it (the periodic solve with the last
    iteration's monodromy matrix: measured 4e-15 of the peak state, tol 1e-12); its strain
    table holds the element strains of that cycle at the subinterval boundaries (one cycle,
    the end angle 2 pi left out); its propagators are the quasi-static start's, S subintervals."""
    sol = steady
    r = sol.result.response
    y = _state(r)
    peak = np.abs(y).max()
    assert np.abs(y[0] - sol.result.y0).max() <= 1e-12 * peak
    assert np.abs(y[-1] - sol.result.y0).max() <= 1e-12 * peak
    ang = np.arange(S + 1) * 2 * np.pi / S
    np.testing.assert_array_equal(sol.strains.angles, ang[:-1])
    np.testing.assert_array_equal(sol.strains.strains, gs.element_strains(gs._base(model), r.q, ang)[:-1])
    assert isinstance(sol.propagators, MapOpenLoop) and sol.propagators.subintervals == S
    assert sol.result.floquet_max_abs < 1.0 and sol.change[0] < gs.FIXED_POINT_TOL


def test_fixed_point_starts_from_the_quasi_static_strains(model):
    """With a tolerance every change meets, the iteration stops after its first iterate, and
    the change it reports is that iterate's from the quasi-static strains at the boundaries
    (the start): the element strains of the quasi-static response ``K_structural q = P``."""
    sol = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S), tol=np.inf)
    assert sol.iterations == [1]
    ang = np.arange(S + 1) * 2 * np.pi / S
    base = gs._base(model)
    start = gs.quasi_static_strains(base, np.mod(ang, 2 * np.pi), model.cfg.operation.crank_speed)
    first = gs.element_strains(base, sol.result.response.q, ang)
    assert sol.change[0] == pytest.approx(gs._relative_change(first, start), rel=1e-12)
    assert sol.change[0] > 100 * gs.FIXED_POINT_TOL          # the start is not the fixed point


def test_the_iteration_cap_is_the_number_of_iterations_allowed(model, steady, monkeypatch):
    """The fixed point that needs n iterations converges with a cap of n and is reported as not
    converging (NumericalError) with a cap of n - 1."""
    n = steady.iterations[0]
    assert 2 < n < gs.FIXED_POINT_MAX
    _assert_cap_is_the_iterations_allowed(monkeypatch, lambda: gs.dynamic_steady_state(model, Propagation.of(model.cfg, S)), n)


def test_an_unstable_quasi_static_loop_is_reported(model, monkeypatch):
    """A quasi-static loop with a Floquet multiplier of modulus 1.3 has no periodic steady state
    to iterate on: refused (the monodromy matrix scaled by 1.3 / max |mu|, a deliberate defect)."""
    real = MapOpenLoop.monodromy

    def scaled(prop):
        Phi, yp = real(prop)
        return Phi * (1.3 / np.max(np.abs(np.linalg.eigvals(Phi)))), yp
    monkeypatch.setattr(MapOpenLoop, "monodromy", scaled)
    with pytest.raises(NumericalError, match="unstable"):
        gs.dynamic_steady_state(model, Propagation.of(model.cfg, S))


def test_a_non_finite_iterate_is_a_numerical_failure(model, monkeypatch):
    """An iterate whose held force is not finite is reported as a diverging fixed point
    (NumericalError, exit 3), not a crash of the linear solve."""
    monkeypatch.setattr(gs, "geometric_force", lambda *a: np.full((S, model.n_dof), np.nan))
    with pytest.raises(NumericalError, match="diverges"):
        gs.dynamic_steady_state(model, Propagation.of(model.cfg, S))


def test_controlled_dynamic_steady_cycle_applies_its_law_and_is_damped_by_it(model, steady):
    """Closed by a collocated velocity feedback (g = 1e4, v0 = 20 V): the cycle is periodic
    under the closed loop (measured 6e-15 of the peak state, tol 1e-12), the voltage held over
    each subinterval is the law ``Fx y_k + v2`` at its start (measured 8e-17 relative, tol
    1e-10), the cycle differs from the open loop (measured 4.9 % of the peak) and the added
    damping lowers the largest Floquet multiplier modulus (measured 0.335 open, 0.186 closed)."""
    Fx, v2 = _velocity_feedback(model, S)
    sol = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S, control=True, gains=(Fx, v2)))
    assert isinstance(sol.propagators, MapClosedLoop)
    r = sol.result.response
    y = _state(r)
    peak = np.abs(y).max()
    assert np.abs(y[-1] - sol.result.y0).max() <= 1e-12 * peak
    assert np.abs(y[0] - sol.result.y0).max() <= 1e-12 * peak
    law = np.einsum("kij,kj->ki", Fx, y[:-1]) + v2
    np.testing.assert_allclose(r.voltages[:-1], law, rtol=0, atol=1e-10 * np.abs(law).max())
    q_open = steady.result.response.q
    assert np.abs(r.q - q_open).max() > 0.01 * np.abs(q_open).max()
    assert sol.result.floquet_max_abs < steady.result.floquet_max_abs


def test_quasi_static_steps_hold_the_quasi_static_strains_at_their_stages(model):
    """The transient's start: the quasi-static strains at the Radau stage angles, interpolated
    linearly from every degree: equal to the strains computed at those angles to the
    interpolation error (h^2/8 |eps''| with h = 1 degree: measured 8.0e-5 of the peak strain,
    tol 2e-4)."""
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, STEPS))
    n = STEPS
    from native_model.collocation import RADAU_C
    ang = ((np.arange(n)[:, None] + RADAU_C[None, :]) * 2 * np.pi / n).ravel()
    np.testing.assert_allclose(qs.angles, ang, rtol=0, atol=1e-15)
    want = gs.quasi_static_strains(qs.base, ang, model.cfg.operation.crank_speed)
    assert np.abs(qs.strains - want).max() <= 2e-4 * np.abs(want).max()
    assert not qs.propagators.controlled and qs.propagators.subintervals == n


def test_dynamic_transient_output_resolution_and_cycle_count(model):
    """One cycle is a valid transient (zero is not); the output resolution asked for is the
    response's sampling (6 degrees: 61 samples a cycle)."""
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, STEPS, resolution_deg=6.0))
    run = gs.dynamic_transient(qs, 1)
    assert len(run.iterations) == 1 and run.result.time.shape == (61,)
    np.testing.assert_allclose(np.degrees(run.result.crank_angle), np.arange(61) * 6.0, rtol=0, atol=1e-9)
    with pytest.raises(InputError, match="cycles"):
        gs.dynamic_transient(qs, 0)


def test_controlled_dynamic_transient_saturates_at_the_limit(model):
    """Closed by the velocity feedback with a 20 V offset and limited to 15 V: every applied
    voltage is within the limit, the steps at which the law exceeds it apply exactly +-15 V
    and are flagged saturated; open loop (``open_loop``) applies none."""
    Fx, v2 = _velocity_feedback(model, STEPS)
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, STEPS, control=True, gains=(Fx, v2), resolution_deg=6.0))
    assert qs.propagators.controlled
    run = gs.dynamic_transient(qs, 2, limit=15.0).result
    assert np.all(np.abs(run.voltages) <= 15.0)
    sat = np.asarray(run.saturated, bool)
    assert sat.any()
    assert np.all(np.max(np.abs(run.voltages[sat]), axis=1) == 15.0)
    free = gs.dynamic_transient(qs, 2).result
    assert np.max(np.abs(free.voltages)) > 15.0               # unlimited, the law exceeds it
    opened = gs.dynamic_transient(qs.open_loop, 2).result
    assert not qs.open_loop.propagators.controlled
    assert np.all(opened.voltages == 0.0) and not np.any(opened.saturated)


def _fields(r):
    return {f: getattr(r, f) for f in ("time", "crank_angle", "q", "dq", "voltages", "saturated")}


def _check_joined(run3, run4, samples, w):
    """An n-cycle transient is the first n cycles of a longer one (every field, exactly: the
    same computation), its last sample the state the next cycle starts from; the time runs
    uniformly over the cycles (``samples`` per cycle) and the crank angle is ``w t``."""
    a, b = _fields(run3.result), _fields(run4.result)
    n = 3 * samples + 1
    for f in a:
        assert a[f].shape[0] == n and b[f].shape[0] == n + samples, f
        np.testing.assert_array_equal(a[f], b[f][:n], err_msg=f)
    np.testing.assert_allclose(a["time"], np.arange(n) * 2 * np.pi / (w * samples), rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["crank_angle"], w * a["time"], rtol=0, atol=1e-12)
    assert len(run3.iterations) == len(run3.change) == len(run3.strains) == 3
    assert all(i >= 1 for i in run3.iterations) and max(run3.change) < gs.FIXED_POINT_TOL


def test_dynamic_march_joins_its_cycles_and_decays_to_the_steady_cycle(model, steady):
    """Paper scheme, from rest. Each cycle's strain table holds that cycle's element strains at
    its S + 1 boundaries (not periodic: a transient). The deviation of cycle c from the steady
    cycle (the fixed point of the periodic problem) falls every cycle by about the largest
    Floquet multiplier (0.335): measured factors 0.45, 0.26, 0.30; asserted < 0.6 per cycle
    and < 5 % of the peak after the fourth (measured 3.9 %)."""
    w = model.cfg.operation.crank_speed
    run3, run4 = gs.dynamic_march(model, Propagation.of(model.cfg, S), 3), gs.dynamic_march(model, Propagation.of(model.cfg, S), 4)
    _check_joined(run3, run4, S, w)
    ang = np.arange(S + 1) * 2 * np.pi / S
    base = gs._base(model)
    for c, table in enumerate(run3.strains):
        assert not table.periodic
        np.testing.assert_array_equal(table.angles, ang)
        np.testing.assert_array_equal(table.strains,
                                      gs.element_strains(base, run3.result.q[c * S:(c + 1) * S + 1], ang))
    q_ss = steady.result.response.q
    dev = [np.abs(run4.result.q[c * S:(c + 1) * S + 1] - q_ss).max() / np.abs(q_ss).max() for c in range(4)]
    assert all(dev[c + 1] < 0.6 * dev[c] for c in range(3)) and dev[-1] < 0.05, dev


def test_controlled_dynamic_march_saturates_at_the_limit(model):
    """The paper-scheme transient closed by the velocity feedback (20 V offset), limited to
    15 V: every applied voltage within the limit, the saturated subintervals at exactly
    +-15 V; unlimited, the law exceeds it."""
    gains = _velocity_feedback(model, S)
    run = gs.dynamic_march(model, Propagation.of(model.cfg, S, control=True, gains=gains), 2, limit=15.0).result
    sat = np.asarray(run.saturated, bool)
    assert sat.any() and np.all(np.abs(run.voltages) <= 15.0)
    assert np.all(np.max(np.abs(run.voltages[sat]), axis=1) == 15.0)
    free = gs.dynamic_march(model, Propagation.of(model.cfg, S, control=True, gains=gains), 2).result
    assert np.max(np.abs(free.voltages)) > 15.0 and not np.any(free.saturated)


def test_controlled_dynamic_march_saturated_at_a_vanishing_limit_is_the_open_loop_march(model):
    """Closed by the velocity feedback (20 V offset) and limited to 1e-9 V, the loop applies at
    most 1e-9 V: its dynamic march is the open-loop dynamic march, the geometric correction of
    every iterate included in the saturated steps (the same fixed-point iterations; measured
    4.3e-12 of the peak, the 1e-9 V input's own response; tol 1e-8). A saturated step that
    took the plant without its held geometric force is 0.41 of the peak off."""
    gains = _velocity_feedback(model, S)
    sat = gs.dynamic_march(model, Propagation.of(model.cfg, S, control=True, gains=gains), 2, limit=1e-9)
    free = gs.dynamic_march(model, Propagation.of(model.cfg, S), 2)
    assert np.asarray(sat.result.saturated, bool).any() and np.all(np.abs(sat.result.voltages) <= 1e-9)
    assert sat.iterations == free.iterations
    q, q_free = sat.result.q, free.result.q
    np.testing.assert_allclose(q, q_free, rtol=0, atol=1e-8 * np.abs(q_free).max())


def test_dynamic_transient_joins_its_cycles(model):
    """The Radau transient (dense output every 6 degrees): as the paper scheme's, and its strain
    tables are the stage strains of each cycle (non-periodic, at the stage angles)."""
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, STEPS, resolution_deg=6.0))
    run3, run4 = gs.dynamic_transient(qs, 3), gs.dynamic_transient(qs, 4)
    _check_joined(run3, run4, 60, model.cfg.operation.crank_speed)
    assert run3.propagators is qs.propagators                # the quasi-static steps, built once
    for table in run3.strains:
        assert not table.periodic and table.strains.shape == (3 * STEPS, len(model.mesh.elements))
        np.testing.assert_array_equal(table.angles, qs.angles)
    assert not np.array_equal(run3.strains[0].strains, run3.strains[2].strains)


def test_radau_dynamic_steady_cycle_is_periodic_and_tabulates_its_stage_strains(model, monkeypatch):
    """The Radau fixed point (60 steps, 0.2 s): its cycle returns to its start to the shooting
    solve's residual (SHOOTING_RTOL = 1e-10; measured 6.7e-12 of the peak state, tol 1e-9), its
    strain table holds the element strains of its own stage displacements at the stage angles,
    its iteration count is the cap it needs (n converges, n - 1 is reported as not converging)."""
    sol = gs.dynamic_steady_cycle(model, Propagation.of(model.cfg, STEPS))
    y = _state(sol.result.response)
    assert np.abs(y[0] - sol.result.y0).max() <= 1e-12 * np.abs(y).max()
    assert np.abs(y[-1] - sol.result.y0).max() <= 1e-9 * np.abs(y).max()
    assert sol.propagators.subintervals == STEPS and not sol.propagators.controlled
    stage_q = gs._stage_displacements(sol.propagators, sol.result.y0)
    np.testing.assert_array_equal(sol.strains.strains, gs.element_strains(gs._base(model), stage_q, sol.strains.angles))
    n = sol.iterations[0]
    assert len(sol.change) == 1 and sol.change[0] < gs.FIXED_POINT_TOL and 2 < n
    _assert_cap_is_the_iterations_allowed(monkeypatch, lambda: gs.dynamic_steady_cycle(model, Propagation.of(model.cfg, STEPS)), n)


def test_iteration_counts_are_the_periodic_solves_and_the_transient_cap_holds(model, monkeypatch):
    """The Radau fixed point reports as its iterations the number of periodic solves it made,
    a transient cycle the number of its passes (both counted); a transient cycle that needs n
    passes converges with a cap of n and is reported as not converging with a cap of n - 1."""
    calls = []
    real = gs.steady_state
    monkeypatch.setattr(gs, "steady_state", lambda prop: calls.append(1) or real(prop))
    sol = gs.dynamic_steady_cycle(model, Propagation.of(model.cfg, STEPS))
    assert sol.iterations == [len(calls)]
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, STEPS, resolution_deg=6.0))
    passes = []
    march = gs.march
    monkeypatch.setattr(gs, "march", lambda *a, **k: passes.append(1) or march(*a, **k))
    n = gs.dynamic_transient(qs, 1).iterations[0]
    assert n == len(passes) and n > 2                       # one march of the cycle per pass
    _assert_cap_is_the_iterations_allowed(monkeypatch, lambda: gs.dynamic_transient(qs, 1), n, "transient cycle")


def test_fixed_point_is_the_model_with_its_own_strains_at_one_step_size(model, steady):
    """The held-force iteration's steady cycle against the direct construction (propagators
    rebuilt with the converged strain table; the slow test_geometric_linkage checks the O(dt^2)
    rate of their difference): at S = 180 they differ by 6.6e-3 of the peak displacement
    (measured), tol 8e-3. A wrong held force (mid values of the displacements or of the angles
    off: measured 0.13-0.36 and 1.07e-2) fails it."""
    from native_model.simulation import Propagation, precompute, steady_state
    direct = steady_state(precompute(gs.with_strains(model, steady.strains), Propagation.of(model.cfg, S, scheme="paper")))
    qa, qb = steady.result.response.q, direct.response.q
    assert np.abs(qa - qb).max() <= 8e-3 * np.abs(qb).max()


def test_a_periodic_strain_table_repeats_every_cycle_and_interpolates_linearly():
    """A periodic table of two elements at 4 angles: at any angle plus or minus whole cycles it
    gives the same strains, midway between two tabulated angles their mean, and between the
    last angle and 2 pi it interpolates towards the first entry (the cycle closes); a
    non-periodic table does not wrap (clamped at its ends)."""
    ang = np.arange(4) * np.pi / 2
    eps = np.array([[1.0, -1.0], [3.0, 0.0], [2.0, 4.0], [0.0, 2.0]])
    table = gs.StrainTable(ang, eps)
    th = np.array([0.3, np.pi / 4, 1.75 * np.pi])
    base = table(gs._Angles(th))
    for k in (-2, -1, 1, 2):
        np.testing.assert_allclose(table(gs._Angles(th + 2 * np.pi * k)), base, rtol=0, atol=1e-13)
    np.testing.assert_allclose(base[1], 0.5 * (eps[0] + eps[1]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(base[2], 0.5 * (eps[3] + eps[0]), rtol=0, atol=1e-15)
    once = gs.StrainTable(ang, eps, periodic=False)
    np.testing.assert_array_equal(once(gs._Angles(np.array([-1.0, 2 * np.pi]))), eps[[0, -1]])



def test_controlled_fixed_point_is_the_closed_loop_with_its_own_strains(model):
    """As test_fixed_point_is_the_model_with_its_own_strains_at_one_step_size, closed by the
    collocated velocity feedback: the held-force iteration's closed-loop cycle against the
    closed loop rebuilt with the converged strain table, 6.9e-3 of the peak at S = 180
    (measured; the scheme's O(dt^2) difference, as open loop), tol 8e-3. The held force left
    out of the closed loop's affine term gives 0.31."""
    from native_model.simulation import Propagation, precompute, steady_state
    Fx, v2 = _velocity_feedback(model, S)
    sol = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S, control=True, gains=(Fx, v2)))
    settings = Propagation.of(model.cfg, S, scheme="paper", control=True, gains=(Fx, v2))
    direct = steady_state(precompute(gs.with_strains(model, sol.strains), settings))
    qa, qb = sol.result.response.q, direct.response.q
    assert np.abs(qa - qb).max() <= 8e-3 * np.abs(qb).max()
