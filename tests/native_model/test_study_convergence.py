"""The controlled case of the study converges in the steps per gain subinterval, and its
step-doubling estimate bounds its error against a finer, converged Radau solution.

External truth: the Radau solution at 16 steps per gain subinterval (the held-gain law and the
saturation rule unchanged), whose own error is ~1/3 of the 6-step one or less (measured errors
against it fall 3.7x from 3 to 6 steps and 2.7x from 6 to 8). The paper example saturates ~75 %
of the cycle at +-500 V, so the held voltages and gains jump at every boundary of the 360
subintervals (2388 Hz, on modes 12/13): the case the step-doubling estimate of the study has
to see.
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.simulation import Propagation, precompute
from native_model.study import AUTO_FIRST_CONTROLLED_STEPS, DEFAULT_TOLERANCE, _difference, _run_case, _with_steady

#: Five Radau solutions of the saturating closed loop, up to 5760 steps per cycle, three with
#: their periodic cycles (~10 s quiet).
pytestmark = pytest.mark.slow

#: Cycles marched from rest: the estimate's largest difference is in the first cycle (the start
#: from rest), the saturated pattern repeats from the second (measured).
CYCLES = 2


@pytest.fixture(scope="module")
def controlled_runs(paper_cfg):
    """Controlled runs from rest at 1, 2, 3, 6, 16 Radau steps per gain subinterval (one design)."""
    model = build_model(paper_cfg)
    settings = Propagation.of(paper_cfg, 360, control=True)
    first = precompute(model, settings)
    design = (first.plant.modes, first.controller)
    runs = {1: _run_case(model, paper_cfg, first, True, CYCLES)}
    for m in (2, 3, 6, 16):
        prop = precompute(model, replace(settings, steps_per_subinterval=m), design=design)
        runs[m] = _run_case(model, paper_cfg, prop, True, CYCLES)
        if m in (3, 6, 16):
            runs[m] = _with_steady(model, paper_cfg, runs[m])
    return runs


def test_controlled_estimate_bounds_the_error_against_the_converged_solution(controlled_runs):
    """At the study's choice (6 steps per gain subinterval, estimate 6 against 3: measured 6.7e-4)
    the estimate meets the default tolerance and bounds the error against 16 steps (measured
    2.4e-4 of the peak, 1/2.8 of the estimate): asserted error <= estimate / 2. The same check
    fails coarser pairs: 2 against 1 (3.2e-3) exceeds the tolerance. The steady cycle's and the
    voltages' estimates bound their errors too (steady 7.3e-4 against 4.0e-5, voltages 1.7e-6
    against 7.6e-7): asserted error <= estimate."""
    r = controlled_runs
    assert AUTO_FIRST_CONTROLLED_STEPS * 2 == 6
    est = _difference(r[6], r[3], True)
    err = _difference(r[6], r[16], True)
    assert max(est.values()) <= DEFAULT_TOLERANCE
    assert err["transient"] <= est["transient"] / 2, (err, est)
    assert err["steady"] <= est["steady"] and err["voltages"] <= est["voltages"], (err, est)
    assert _difference(r[2], r[1], True)["transient"] > DEFAULT_TOLERANCE


def test_controlled_case_converges_fast_enough_for_the_estimate(controlled_runs):
    """The error against 16 steps falls monotonically and by at least 2.5x from 3 to 6 steps per
    gain subinterval (measured 4.6e-3, 1.9e-3 at 1, 2; 8.7e-4 -> 2.4e-4, 3.7x, from 3 to 6):
    short of order 5's 32x (the axial modes at 20-35 kHz, omega h = 9-15 at 6 steps, are not
    resolved), but a fall of more than 2x is what makes the 6-against-3 difference
    (>= e_3 - e_6) overstate the 6-step error e_6."""
    r = controlled_runs
    peak = np.max(np.abs(r[16].mid))
    e = {m: np.max(np.abs(r[m].mid - r[16].mid)) / peak for m in (1, 2, 3, 6)}
    assert e[1] > e[2] > e[3] > e[6]
    assert e[6] <= e[3] / 2.5, e
