"""The held-gain closed loop on the factored Radau steps (Woodbury form) against the explicit
step maps of the same scheme."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.parameters import with_overrides
from native_model.simulation import FactoredClosedLoop, MapClosedLoop, Propagation, march, precompute, steady_state


@pytest.fixture(scope="module")
def loop(paper_cfg):
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"})
    model = build_model(cfg)
    ctrl = precompute(model, Propagation.of(cfg, 360, control=True)).controller
    return cfg, model, (ctrl.Fx, ctrl.v2)


@pytest.mark.parametrize("saturating", [False, True])
def test_factored_closed_loop_equals_the_explicit_step_maps(loop, saturating):
    """Same Radau discretisation, two solution paths: banded factors with the feedback as a
    low-rank (3 n_a) correction vs dense explicit closed-loop maps. Two cycles from the start,
    2 steps per gain subinterval, with the voltage limit (75 % of the subintervals saturated,
    held voltage) and without: equal to round-off (measured 1.3e-11 of the peak, voltages
    6e-10 V)."""
    cfg, model, gains = loop
    limit = cfg.control.actuator_limit_V if saturating else None
    settings = Propagation.of(cfg, 360, control=True, gains=gains, steps_per_subinterval=2)
    fact = precompute(model, settings)
    expl = precompute(model, replace(settings, explicit_maps=True))
    assert isinstance(fact, FactoredClosedLoop) and isinstance(expl, MapClosedLoop)
    a, b = march(fact, 2, limit), march(expl, 2, limit)
    assert np.abs(a.q - b.q).max() <= 1e-9 * np.abs(b.q).max()
    assert np.abs(a.dq - b.dq).max() <= 1e-9 * np.abs(b.dq).max()
    assert np.abs(a.voltages - b.voltages).max() <= 1e-6 * np.abs(b.voltages).max()
    assert np.array_equal(a.saturated, b.saturated) and (a.saturated.mean() > 0.5) == saturating
    # the open loop of the same propagators is the uncontrolled run
    u, v = march(fact.open_loop, 1), march(precompute(model, Propagation.of(cfg, 720)), 1)
    assert np.array_equal(u.q, v.q)


def test_factored_closed_loop_steady_state_equals_the_explicit_maps(loop):
    """The unsaturated closed loop's periodic state by shooting on the factored steps (the
    feedback inside every cycle of the Krylov product) equals the explicit closed-loop maps' to
    round-off (measured 1.7e-11 of the peak, multipliers 7e-12), and differs from the open loop's
    (by 1.26 of the peak: the
    check can fail, a cycle that dropped the feedback would give the open-loop cycle)."""
    cfg, model, gains = loop
    settings = Propagation.of(cfg, 360, control=True, gains=gains)
    fact, expl = precompute(model, settings), precompute(model, replace(settings, explicit_maps=True))
    a, b = steady_state(fact), steady_state(expl)
    peak = np.abs(b.response.q).max()
    assert np.abs(a.response.q - b.response.q).max() <= 1e-9 * peak
    assert a.floquet_max_abs == pytest.approx(b.floquet_max_abs, rel=1e-9)
    assert np.abs(steady_state(fact.open_loop).response.q - b.response.q).max() > 1e-3 * peak
