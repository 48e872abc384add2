"""The propagator types of one setting agree where their definitions coincide: the Radau
maps of several steps (``steps_per_subinterval`` > 1, boundaries on the samples) are the
same Radau steps as the banded factored ones; a closed loop with zero gains is the open loop,
extra stage loads included; a saturated constant law holds the clipped voltage."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from native_model.assembly import assemble, build_model
from native_model.errors import InputError
from native_model.simulation import (
    DesignedControl,
    FactoredClosedLoop,
    FactoredOpenLoop,
    GivenGains,
    MapClosedLoop,
    MapOpenLoop,
    Propagation,
    closed_loop_poles,
    march,
    precompute,
)


@pytest.fixture(scope="module")
def model(paper_cfg):
    return build_model(paper_cfg)


def _settings(cfg, S, **kw):
    return Propagation(subintervals=S, crank_speed=cfg.operation.crank_speed, damping="stiffness",
                       damping_ratio=0.05, retained=5, **kw)


def test_multi_step_maps_are_the_factored_radau_steps(model, paper_cfg):
    """20 subintervals of 36 Radau steps as explicit maps of 2 steps each (the 1-degree
    samples on their boundaries) against 720 single banded Radau steps, with the settings'
    damping (stiffness-proportional, ratio 0.05: not the configuration's modal 0.01): the
    same discrete solution, one cycle from rest (measured 6e-12 (q) and 5e-11 (q') of the
    peak: the round-off of the stiff stage solves, dense against banded; tol 1e-9). Both count 720 Radau steps per cycle. At 2-degree samples the maps are of 4 steps and give
    every other sample. Undamped (``none``) the two agree as well (measured 5e-11) and differ
    from the damped response."""
    maps = precompute(model, _settings(paper_cfg, 20, steps_per_subinterval=36, explicit_maps=True))
    fact = precompute(model, _settings(paper_cfg, 720))
    assert isinstance(maps, MapOpenLoop) and isinstance(fact, FactoredOpenLoop)
    assert maps.scheme == "radau" and maps.steps_per_map == 2
    assert maps.subintervals * maps.steps_per_map == fact.subintervals == 720
    a, b = march(maps, 1), march(fact, 1)
    np.testing.assert_allclose(a.crank_angle, b.crank_angle, rtol=0, atol=1e-12)
    for x, y in ((a.q, b.q), (a.dq, b.dq)):
        assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y))
    # without damping (the factored steps add none)
    undamped = [precompute(model, replace(_settings(paper_cfg, 20, steps_per_subinterval=36, explicit_maps=True),
                                          damping="none")), precompute(model, replace(_settings(paper_cfg, 720),
                                                                                      damping="none"))]
    u = [march(p, 1).q for p in undamped]
    assert np.max(np.abs(u[0] - u[1])) <= 1e-9 * np.max(np.abs(u[1]))
    assert np.max(np.abs(u[1] - b.q)) > 1e-3 * np.max(np.abs(b.q))
    # 2-degree samples: maps of 4 steps, every other sample of the 1-degree response
    coarse = precompute(model, _settings(paper_cfg, 20, steps_per_subinterval=36, explicit_maps=True,
                                         resolution_deg=2.0))
    assert coarse.steps_per_map == 4 and coarse.samples_per_cycle == 180
    c = march(coarse, 1)
    np.testing.assert_allclose(c.crank_angle, b.crank_angle[::2], rtol=0, atol=1e-12)
    assert np.max(np.abs(c.q - b.q[::2])) <= 1e-9 * np.max(np.abs(b.q))


def test_zero_gain_loop_is_the_open_loop_and_saturation_holds_the_clipped_law(model, paper_cfg):
    """Factored Radau steps with extra stage loads (a random force of the model's load size at
    every stage): the loop closed by ``Fx = 0, v2 = 0`` is the open loop (measured equal; tol
    1e-12 of the peak); the constant law ``v2 = (200, -300, 50) V`` saturating at 100 V is
    propagated with ``(100, -100, 50) V`` held, the same as the unsaturated law ``v2 = (100,
    -100, 50) V`` through the feedback's Woodbury form (measured 1e-11 of the peak, the stiff
    stage solves' round-off; tol 1e-9), and both differ from the open loop."""
    S = 24
    open_ = precompute(model, _settings(paper_cfg, S))
    N, na = model.n_dof, open_.n_inputs
    rng = np.random.default_rng(7)
    scale = np.max(np.abs(open_.steps.F))
    loads = scale * rng.normal(size=(S, 3 * N))

    def closed(v2):
        gains = GivenGains(np.zeros((S, na, 2 * N)), np.tile(np.asarray(v2, float), (S, 1)))
        prop = precompute(model, _settings(paper_cfg, S, control=gains))
        assert isinstance(prop, FactoredClosedLoop)
        return prop

    ref = march(open_, 1, loads=loads)
    peak = np.max(np.abs(ref.q))
    zero = march(closed([0.0] * na), 1, loads=loads)
    assert np.max(np.abs(zero.q - ref.q)) <= 1e-12 * peak
    sat = march(closed([200.0, -300.0, 50.0]), 1, limit=100.0, loads=loads)
    assert np.all(sat.saturated[:-1])
    held = march(closed([100.0, -100.0, 50.0]), 1, loads=loads)
    assert not np.any(held.saturated)
    for x, y in ((sat.q, held.q), (sat.dq, held.dq)):
        assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y))
    assert np.max(np.abs(held.q - ref.q)) > 1e-5 * peak
    # the loads matter: without them the response is another
    assert np.max(np.abs(march(open_, 1).q - ref.q)) > 1e-3 * peak


def _assert_poles_in_the_closed_loop_spectrum(prop):
    """Each reported closed-loop pole (the plant's modes, the controlled ones moved) is an
    eigenvalue of the physical closed loop ``Ssys + Ainv_D Fx`` (measured 5e-12 relative;
    tol 1e-9)."""
    poles = closed_loop_poles(prop)
    ctrl, plant = prop.controller, prop.plant
    for k in (0, poles.shape[0] // 2):
        spec = np.linalg.eigvals(plant.Ssys[k] + plant.Ainv_D[k] @ ctrl.Fx[k])
        d = np.min(np.abs(poles[k][:, None] - spec[None, :]), axis=1)
        assert np.max(d / np.abs(poles[k])) <= 1e-9


def _designed_and_factored(model, cfg, m):
    """The designed closed loop of 20 subintervals of m Radau steps as explicit maps
    (stiffness damping 0.012: the controlled modes stay below the target 0.03), and the banded
    factored steps closed by the same gains."""
    st = replace(_settings(cfg, 20, control=DesignedControl.of(cfg), steps_per_subinterval=m), damping_ratio=0.012)
    maps = precompute(model, st)
    assert isinstance(maps, MapClosedLoop) and maps.plant.scheme == "radau"
    _assert_poles_in_the_closed_loop_spectrum(maps)
    fact = precompute(model, replace(st, control=GivenGains(maps.controller.Fx, maps.controller.v2)))
    assert isinstance(fact, FactoredClosedLoop)
    return st, maps, fact


def _assert_same_closed_loop(st, maps, fact):
    """One cycle of both, unsaturated and saturated at 50 V: the same saturated samples and
    the same q, q', voltages (tol 1e-9 of the peak), sample times = crank angle / speed."""
    for limit in (None, 50.0):
        a, b = march(maps, 1, limit=limit), march(fact, 1, limit=limit)
        np.testing.assert_array_equal(a.saturated, b.saturated)
        for x, y in ((a.q, b.q), (a.dq, b.dq), (a.voltages, b.voltages)):
            assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y)), limit
        for r in (a, b):
            np.testing.assert_allclose(r.time * st.crank_speed, r.crank_angle, rtol=1e-14, atol=0)
    assert 0 < np.mean(a.saturated) < 1


def test_multi_step_closed_loop_is_the_factored_closed_loop(model, paper_cfg):
    """18 Radau steps per subinterval: the designed closed loop as maps between the 1-degree
    samples (one step each) against the factored steps with the same gains; saturated at 50 V
    the clipped voltage is decided at each subinterval's start and held over its 18 steps on
    both (99.7 % of the samples saturated; measured 9e-11 of the peak, the stiff stage solves'
    round-off; tol 1e-9). The design's midpoint systems have the settings' damping ratio
    (0.012, not the configuration's 0.01)."""
    st, maps, fact = _designed_and_factored(model, paper_cfg, 18)
    assert maps.sample_step is None and maps.steps_per_subinterval == 18
    N = model.n_dof
    mid = assemble(model, (np.arange(20) + 0.5) * 2 * np.pi / 20, st.crank_speed, damping="stiffness", ratio=0.012)
    damp = mid.M @ maps.plant.Ssys[:, :N, :N]
    assert np.max(np.abs(damp + mid.C)) <= 1e-12 * np.max(np.abs(mid.C))
    _assert_same_closed_loop(st, maps, fact)


@pytest.mark.parametrize("m", [1, 2])
def test_dense_map_closed_loop_is_the_factored_closed_loop_between_the_steps(model, paper_cfg, m):
    """m = 1 or 2 Radau steps per subinterval, 1-degree samples: 18 or 9 samples inside every
    step (no maps between samples possible), taken from the collocation polynomial through the
    step's stage states. The designed closed loop as explicit step maps (closed-loop stage
    maps; saturated: the clipped voltage held over the subinterval, open-loop stage maps) and
    the same gains on the banded factored steps (the law at every stage in Woodbury form) are
    the same discrete solution at every sample: measured 2e-11 of the peak (the stiff stage
    solves' round-off; tol 1e-9)."""
    st, maps, fact = _designed_and_factored(model, paper_cfg, m)
    assert maps.sample_step is not None
    _assert_same_closed_loop(st, maps, fact)


def test_factored_gains_of_the_wrong_shape_are_refused(model, paper_cfg):
    """Given gains whose ``Fx`` or ``v2`` does not have the shape (S, n_a, 2N) / (S, n_a) are
    refused with an InputError naming the gains, each on its own."""
    S, N, na = 8, model.n_dof, 3
    good_F, good_v = np.zeros((S, na, 2 * N)), np.zeros((S, na))
    for F, v in ((np.zeros((S, na, N)), good_v), (good_F, np.zeros((S, na + 1)))):
        with pytest.raises(InputError, match="gains must be") as exc:
            precompute(model, _settings(paper_cfg, S, control=GivenGains(F, v)))
        assert exc.value.parameter == "gains"
    assert isinstance(precompute(model, _settings(paper_cfg, S, control=GivenGains(good_F, good_v))),
                      FactoredClosedLoop)


def test_integer_start_states_and_gains_are_taken_as_floats(model, paper_cfg):
    """A start state and given gains of integer dtype (e.g. built with ``np.zeros(n, int)``)
    give the same response as their float values (converted on entry; the banded steps'
    compiled kernels read float64)."""
    S, N = 8, model.n_dof
    x0 = np.zeros(2 * N, int)
    x0[N:N + 3] = (1, -2, 1)
    prop = precompute(model, _settings(paper_cfg, S))
    ref = march(prop, 1, y0=x0.astype(float))
    got = march(prop, 1, y0=x0)
    np.testing.assert_array_equal(got.q, ref.q)
    na = prop.n_inputs
    F, v = np.zeros((S, na, 2 * N), int), np.ones((S, na), int)
    loops = [precompute(model, Propagation.of(paper_cfg, S, control=True, gains=g, damping="stiffness"))
             for g in ((F, v), (F.astype(float), v.astype(float)))]
    assert all(isinstance(p, FactoredClosedLoop) for p in loops)
    a, b = (march(p, 1, y0=x0) for p in loops)
    np.testing.assert_array_equal(a.q, b.q)


def test_dense_voltages_are_the_law_at_each_sample_and_options_are_checked(model, paper_cfg):
    """Unsaturated, the voltage reported at every dense-output sample is the law ``Fx[k] x +
    v2[k]`` at that sample's own state (k its step; measured equal; tol 1e-12), also
    at the cycle's end (clipped there when saturating at 50 V); the progress bar advances one
    per cycle; the saturation flags are booleans; stage displacements are returned
    only when asked for, and stage loads or stage outputs on explicit maps are refused."""
    S, N = 20, model.n_dof
    _, maps, fact = _designed_and_factored(model, paper_cfg, 1)
    for prop in (maps, fact):
        r = march(prop, 1)
        x = np.concatenate([r.dq, r.q], axis=1)
        ks = np.append(prop.sample_step, 0)
        law = np.einsum("jan,jn->ja", prop.Fy[ks], x) + prop.v2[ks]
        assert np.max(np.abs(r.voltages - law)) <= 1e-12 * np.max(np.abs(law))
        assert r.saturated.dtype == bool and r.stage_q is None
        sat = march(prop, 1, limit=50.0)    # the end's voltage: the law at the end state, clipped
        end = prop.Fy[0] @ np.concatenate([sat.dq[-1], sat.q[-1]]) + prop.v2[0]
        assert np.max(np.abs(end)) > 50.0
        np.testing.assert_allclose(sat.voltages[-1], np.clip(end, -50.0, 50.0), rtol=1e-12, atol=0)
    counts = []
    march(fact, 3, progress=SimpleNamespace(update=counts.append))
    assert counts == [1, 1, 1]      # one step of the progress bar per cycle
    assert march(fact, 1, stages=True).stage_q.shape == (S, 3, N)
    for kw in ({"loads": np.zeros((S, 3 * N))}, {"stages": True}):
        with pytest.raises(InputError, match="factored"):
            march(maps, 1, **kw)


def test_settings_at_their_bounds(paper_cfg):
    """The documented bounds are inclusive where they say so: 90-degree samples and as many
    controlled as retained modes are accepted; a zero resolution is refused."""
    base = _settings(paper_cfg, 8)
    assert replace(base, resolution_deg=90.0).resolution_deg == 90.0
    law = DesignedControl(3, 0.03, 0.3)
    assert replace(base, retained=3, control=law).retained == 3
    with pytest.raises(InputError) as exc:
        replace(base, resolution_deg=0.0)
    assert exc.value.parameter == "resolution_deg"
