"""The Radau steps' held actuator voltage (the saturated branch of the factored closed loop)
against the static response of :mod:`native_model.statics` (beam-theory checked)."""

import numpy as np

from native_model.assembly import build_model
from native_model.parameters import with_overrides
from native_model.simulation import FactoredClosedLoop, Propagation, march, precompute
from native_model.statics import static_displacement


def test_held_saturated_voltages_at_a_crawl_give_the_static_response(paper_cfg):
    """At 0.5 rpm (a 120 s cycle, 36 steps of 3.3 s, far longer than every period of the
    linkage) the L-stable Radau steps (R(inf) = 0) leave no transient, so with the law
    saturated at every step (offsets 100, -40, 70 V, limit 50 V: the voltages held are 50, -40,
    50 V) each step's displacement is the static response K q = -D_a v at its crank angle.
    Measured 7.3e-5 of the peak (the inertia terms, ~ (crank speed / lowest frequency)^2,
    and the motion over a step; measured at every step 1.1e-4 at most), tol 1e-3; a sign error
    of the input gives 2."""
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"}, operation={"crank_speed_rpm": 0.5})
    model = build_model(cfg, 16)
    S, N = 36, model.n_dof
    v2 = np.tile([100.0, -40.0, 70.0], (S, 1))
    prop = precompute(model, Propagation.of(cfg, S, control=True, gains=(np.zeros((S, 3, 2 * N)), v2),
                                            resolution_deg=10.0))
    assert isinstance(prop, FactoredClosedLoop)
    r = march(prop, 1, limit=50.0)
    assert np.all(r.saturated[:-1])
    np.testing.assert_array_equal(r.voltages[:-1], np.tile([50.0, -40.0, 50.0], (S, 1)))
    for j in range(1, S):
        q = static_displacement(model, r.crank_angle[j], r.voltages[j])
        assert np.abs(r.q[j] - q).max() <= 1e-3 * np.abs(q).max(), j
