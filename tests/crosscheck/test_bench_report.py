"""The benchmark targets as the cross-check report shows them (no timing here)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crosscheck.commands.bench import TARGETS, median_times, target_rows
from crosscheck.commands.crosscheck import _bench
from crosscheck.run import benchmarks
from native_model.errors import InputError


def _result(speedup, exponent):
    return {"steady_uncontrolled_mesh4": {"steps": 120, "error": 1.6e-4, "tolerance": 3e-4,
                                          "speedup_vs_exudyn": {"cpu_s": speedup, "wall_s": speedup}},
            "steady_cost_vs_dof": {"fitted_exponent": exponent},
            "simulate_control_both": {"cpu_s": 0.4}, "controller_design_S360": {"cpu_s": 0.3}}


def test_each_target_is_judged_against_its_goal():
    assert len(target_rows(_result(31.0, 1.4))) == len(TARGETS)
    met = [r[3] for r in target_rows(_result(31.0, 1.4), make_run_s=59.0)]
    assert met == [True, False, True, False, True]
    assert [r[3] for r in target_rows(_result(29.0, 1.0), make_run_s=61.0)] == [False, True, True, False, False]
    assert target_rows(_result(31.0, 1.0))[-1][3] is None           # make run not measured


def test_without_a_bench_result_the_report_has_the_make_run_target_only():
    b = benchmarks(None, 42.0)
    assert b["targets"] == [["make run (the cross-check), wall s", 42.0, "<= 60", True]]


def test_a_quick_cross_check_does_not_claim_the_make_run_target():
    """A quick cross-check's wall time is shown as what it is and not judged (it is not the
    full make run), with or without a bench result."""
    (what, v, _, met), = benchmarks(None, 42.0, quick=True)["targets"]
    assert "--quick" in what and "make run (" not in what and v == 42.0 and met is None
    rows = target_rows(_result(31.0, 1.4), make_run_s=42.0, quick=True)
    assert "--quick" in rows[-1][0] and rows[-1][3] is None and rows[0][3] is True


def test_bench_results_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        _bench(str(tmp_path / "absent.json"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"something": 1}))
    with pytest.raises(InputError, match="not a flexlink bench result"):
        _bench(str(bad))
    good = tmp_path / "bench.json"
    good.write_text(json.dumps(_result(30.0, 1.0)))
    data, fig = _bench(str(good))
    assert data["steady_cost_vs_dof"]["fitted_exponent"] == 1.0 and fig == tmp_path / "cost_vs_dof.png"


def test_median_times_are_medians_of_wall_and_cpu():
    t = median_times(lambda: sum(range(10000)), 3)
    assert set(t) == {"wall_s", "cpu_s"} and t["wall_s"] > 0 and t["cpu_s"] >= 0



def test_the_design_benchmark_times_the_simulations_own_design(paper_cfg, monkeypatch):
    """``flexlink bench`` times the controller design the simulation uses: both go through
    ``control.design_at`` on the same system (the S = 360 mid-angles at the configured speed),
    so the benchmark cannot drift from the product (it once timed the dense eigensolver)."""
    import native_model.control as control
    import native_model.simulation as simulation
    from crosscheck.commands.bench import DESIGN_SUBINTERVALS, controller_design
    from native_model.assembly import build_model

    original, seen = control.design_at, []

    def recording(sys_mid, *args, **kw):
        seen.append(sys_mid)
        return original(sys_mid, *args, **kw)
    monkeypatch.setattr(simulation, "design_at", recording)
    monkeypatch.setattr(control, "design_at", recording)
    settings = simulation.Propagation.of(paper_cfg, DESIGN_SUBINTERVALS, control=True)
    prop = simulation.precompute(build_model(paper_cfg), settings)
    assert controller_design(paper_cfg, 1)["cpu_s"] > 0
    assert len(seen) == 2 and prop.controller is not None
    for k in ("crank_angle", "M", "C", "K", "D_a"):
        np.testing.assert_array_equal(getattr(seen[0], k), getattr(seen[1], k))
