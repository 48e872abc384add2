"""The optimal periodic input (the bound): optimality certificates and the marched response.

A coarse cycle (S = 48 plant subintervals, inputs held over 2) keeps the LP/QP small; the
properties checked (KKT conditions, the steady cycle being affine in the input) hold at
any S.
"""

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.optimal_input import kkt_residuals, min_peak, min_rms
from native_model.periodic_plant import (
    affine_cycle,
    held_input_maps,
    march_held,
    midpoint_output,
    periodic_policy,
)
from native_model.simulation import Propagation

S, HOLD = 48, 2
#: KKT residuals of an exact vertex (HiGHS) / active-set (qpOASES) solution are round-off of
#: the scaled O(1) data (measured <= 1e-9); a perturbed point gives O(1e-2) or more.
KKT_TOL = 1e-7


@pytest.fixture(scope="module")
def plant(paper_cfg):
    model = build_model(paper_cfg, "paper")
    maps = held_input_maps(model, Propagation.of(model.cfg, S))
    C = midpoint_output(model, S)
    return model, maps, C, affine_cycle(maps, C, HOLD)


def _steady_mid(maps, C, v, cycles):
    run = march_held(maps, HOLD, periodic_policy(v), cycles)
    return np.einsum("kij,kj->ki", C, run.y[-S - 1:-1])


@pytest.mark.parametrize("solve", [min_peak, min_rms], ids=["lp_peak", "qp_rms"])
def test_optimum_satisfies_kkt_and_a_perturbed_point_does_not(plant, solve):
    sol = solve(plant[3], 500.0).solution
    res = kkt_residuals(sol)
    assert max(res.values()) < KKT_TOL, res
    # the check can fail: a feasible point 5 % inside the box is not optimal
    bad = type(sol)(**{**sol.__dict__, "x": 0.95 * sol.x})
    assert max(kkt_residuals(bad).values()) > 100 * KKT_TOL


@pytest.mark.parametrize("solve", [min_peak, min_rms], ids=["lp_peak", "qp_rms"])
def test_marched_optimal_input_reproduces_the_predicted_cycle(plant, solve):
    """March the optimal input from the paper's zero start: after 40 cycles the transient
    has decayed by |mu|^40 < 1e-12 (open-loop |mu|max ~ 0.46 per cycle), so the last cycle
    equals the predicted steady cycle to round-off (1e-9 relative)."""
    model, maps, C, cyc = plant
    opt = solve(cyc, 500.0)
    mid = _steady_mid(maps, C, opt.v, 40)
    scale = np.max(np.abs(opt.outputs))
    assert np.max(np.abs(mid - opt.outputs)) < 1e-9 * scale
    if opt.objective == "peak":
        assert np.max(np.abs(mid)) == pytest.approx(opt.value, rel=1e-9)
    # the comparison can fail: the same input one controller step late gives another cycle
    late = _steady_mid(maps, C, np.roll(opt.v, 1, axis=0), 40)
    assert np.max(np.abs(late - opt.outputs)) > 1e-2 * scale


def test_bound_is_below_every_feasible_input_and_falls_with_the_limit(plant):
    """Defining property of a bound: no feasible periodic input does better; a larger
    limit can only lower it; an input within 250 V is feasible for 500 V."""
    cyc = plant[3]
    vals = {lim: min_peak(cyc, lim).value for lim in (250.0, 500.0, 1000.0)}
    assert vals[250.0] > vals[500.0] > vals[1000.0] > 0
    rng = np.random.default_rng(0)
    m = cyc.G.shape[2]
    for _ in range(20):
        v = rng.uniform(-500.0, 500.0, m).reshape(-1, 3)
        assert np.max(np.abs(cyc.outputs(v))) >= vals[500.0]
    assert np.max(np.abs(cyc.outputs(min_peak(cyc, 250.0).v))) >= vals[500.0]
    assert np.max(np.abs(min_peak(cyc, 500.0).v)) <= 500.0 * (1 + 1e-12)


def test_peak_optimum_is_the_least_energy_one_of_the_optimal_inputs(plant):
    """The peak LP's optimum need not be unique (on the study's design model a 1e-12 change
    of the data moved HiGHS' vertex by up to 1000 V at the same peak; the least-energy
    input by 4 V): min_peak returns the least-energy input within PEAK_TIE_TOL of the
    optimal peak, a strictly convex QP whose KKT conditions it satisfies, with no more
    energy than the LP's vertex and the same peak; a point 5 % inside fails the KKT
    conditions (the check can fail)."""
    from native_model.optimal_input import PEAK_TIE_TOL, VOLT_SCALE

    cyc = plant[3]
    a = min_peak(cyc, 500.0)
    tie = a.tie_break
    assert max(kkt_residuals(tie).values()) < KKT_TOL
    lp_peak = a.solution.x[-1] * np.max(np.abs(cyc.free))
    assert lp_peak <= a.value <= lp_peak * (1 + 2 * PEAK_TIE_TOL)
    vertex = a.solution.x[:-1] * VOLT_SCALE
    assert np.sum(a.v ** 2) <= np.sum(vertex ** 2) * (1 + 1e-9)
    bad = type(tie)(**{**tie.__dict__, "x": 0.95 * tie.x})
    assert max(kkt_residuals(bad).values()) > 100 * KKT_TOL
