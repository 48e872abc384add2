"""The explicit-map (controlled) propagation paths reuse what a design fixes.

External truth: the midpoint systems assembled afresh and their first-order form
(:func:`native_model.modes.state_space`), computed without any cache.
"""

from dataclasses import replace

import numpy as np

from native_model.assembly import assemble, build_model
from native_model.control import subinterval_midpoints
from native_model.modes import state_space
from native_model.simulation import Propagation, precompute


def test_a_reused_design_carries_its_midpoint_system(paper_cfg):
    """A second propagation with the first one's design (another step count, as the study's
    ladder does) takes the midpoint systems and their first-order form from the design instead
    of assembling and solving them again: bitwise those of the midpoint systems assembled
    afresh. The check sees a midpoint system at another crank speed (it differs)."""
    model = build_model(paper_cfg)
    S = 36
    settings = Propagation.of(paper_cfg, S, control=True)
    first = precompute(model, settings)
    second = precompute(model, replace(settings, steps_per_subinterval=2), design=(first.plant.modes, first.controller))
    fresh = assemble(model, subinterval_midpoints(S), settings.crank_speed, damping=settings.damping,
                     ratio=settings.damping_ratio)
    Ssys, _, Ainv_D = state_space(fresh)
    for prop in (first, second):
        assert np.array_equal(prop.plant.Ssys, Ssys) and np.array_equal(prop.plant.Ainv_D, Ainv_D)
    other = state_space(assemble(model, subinterval_midpoints(S), 1.3 * settings.crank_speed,
                                 damping=settings.damping, ratio=settings.damping_ratio))[0]
    assert not np.allclose(other, Ssys)
