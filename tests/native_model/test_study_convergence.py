"""The controlled case of the study converges in the steps per gain subinterval, and its
step-doubling estimate bounds its error against a finer, converged Radau solution.

External truth: the Radau solution at twice the steps (16 per gain subinterval, the held-gain
law and the saturation rule unchanged), whose own error is ~1/30 of the 8-step one in the
asymptotic range (order 5). The paper example saturates ~75 % of the cycle at +-500 V, so the
held voltages and gains jump at every boundary of the 360 subintervals (2388 Hz, on modes
12/13): the case the step-doubling estimate of the study has to see.
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.simulation import Propagation, precompute
from native_model.study import AUTO_FIRST_CONTROLLED_STEPS, DEFAULT_TOLERANCE, _difference, _run_case

#: Five Radau solutions of the saturating closed loop, up to 5760 steps per cycle (~10 s quiet).
pytestmark = pytest.mark.slow

#: Cycles marched from rest: the estimate's largest difference is in the first cycle (the start
#: from rest), the saturated pattern repeats from the second (measured).
CYCLES = 2


@pytest.fixture(scope="module")
def controlled_runs(paper_cfg):
    """Controlled runs from rest at 1, 2, 4, 8, 16 Radau steps per gain subinterval (one design)."""
    model = build_model(paper_cfg)
    settings = Propagation.of(paper_cfg, 360, control=True)
    first = precompute(model, settings)
    design = (first.plant.modes, first.controller)
    runs = {1: _run_case(model, paper_cfg, first, True, CYCLES)}
    for m in (2, 4, 8, 16):
        prop = precompute(model, replace(settings, steps_per_subinterval=m), design=design)
        runs[m] = _run_case(model, paper_cfg, prop, True, CYCLES)
    return runs


def test_controlled_estimate_bounds_the_error_against_the_converged_solution(controlled_runs):
    """At the study's choice (8 steps per gain subinterval, estimate 8 against 4: measured 6.2e-4)
    the estimate meets the default tolerance and bounds the error against 16 steps (measured
    8.7e-5 of the peak, 1/7 of the estimate): asserted error <= estimate / 4. The same check
    fails the coarse pairs the study does not accept: 2 against 1 (3.2e-3) and 4 against 2
    (1.7e-3) exceed the tolerance."""
    r = controlled_runs
    assert AUTO_FIRST_CONTROLLED_STEPS * 2 == 8
    est = _difference(r[8], r[4], True)["transient"]
    err = _difference(r[8], r[16], True)["transient"]
    assert est <= DEFAULT_TOLERANCE
    assert err <= est / 4, (err, est)
    for fine, coarse in ((2, 1), (4, 2)):
        assert _difference(r[fine], r[coarse], True)["transient"] > DEFAULT_TOLERANCE


def test_controlled_case_converges_at_high_order(controlled_runs):
    """The error against 16 steps falls by at least 4x from 4 to 8 steps per gain subinterval
    (measured 6.8e-4 -> 8.7e-5, 7.8x, and 4.6e-3, 1.9e-3 at 1, 2): still short of order 5's 32x,
    the axial modes at 20-35 kHz (omega h = 6.6-11 at 8 steps) are not yet resolved, but
    converging fast enough that the 8-against-4 estimate overstates the 8-step error."""
    r = controlled_runs
    peak = np.max(np.abs(r[16].mid))
    e = {m: np.max(np.abs(r[m].mid - r[16].mid)) / peak for m in (1, 2, 4, 8)}
    assert e[1] > e[2] > e[4] > e[8]
    assert e[8] <= e[4] / 4, e
