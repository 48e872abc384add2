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


def test_the_floor_is_the_stage_solves_of_the_steps_the_study_computed(paper_cfg, monkeypatch):
    """The floor of ``simulate --control both`` that ``flexlink bench`` reports counts the Radau
    steps from the study's own record (``steps_per_cycle_ladder``: every step size each case ran,
    one cycle of stage systems each): that count is every stage system the study solved
    (counted here at the solver), while the finest step sizes alone (``steps_per_cycle``, what
    the bench showed before) miss the coarser ones. The floor moves with the counts, and it
    is below the measured cost of the study it bounds (the study does much more than solve)."""
    import time

    import native_model.stage_systems as stage_systems
    import native_model.subinterval_maps as subinterval_maps
    from crosscheck.commands.bench import controller_design, simulate_floor, stage_solve_time
    from native_model.study import run_study

    solved = []
    for module in (stage_systems, subinterval_maps):
        real = module.solve_stage_systems

        def counting(Jt, Rt, real=real):
            solved.append(Jt.shape[0])
            return real(Jt, Rt)
        monkeypatch.setattr(module, "solve_stage_systems", counting)
    c0 = time.process_time()
    st = run_study(paper_cfg, "both")
    study_cpu = time.process_time() - c0
    metrics = {name: c.metrics for name, c in st.cases.items()}
    assert sum(sum(m["steps_per_cycle_ladder"]) for m in metrics.values()) == sum(solved)
    assert sum(m["steps_per_cycle"] for m in metrics.values()) < sum(solved)
    monkeypatch.undo()
    solve = stage_solve_time(paper_cfg, metrics["controlled"]["steps_per_cycle"], 3)
    design = controller_design(paper_cfg, 1)["cpu_s"]
    floor = simulate_floor(metrics, solve, design)
    assert floor["radau_steps"] == {name: sum(m["steps_per_cycle_ladder"]) for name, m in metrics.items()}
    assert floor["stage_solves_s"] == pytest.approx(solve * sum(solved), rel=1e-12)
    assert floor["floor_s"] == pytest.approx(floor["stage_solves_s"] + design, rel=1e-12)
    fewer = {**metrics, "controlled": {**metrics["controlled"],
                                       "steps_per_cycle_ladder": metrics["controlled"]["steps_per_cycle_ladder"][1:]}}
    dropped = metrics["controlled"]["steps_per_cycle_ladder"][0]
    assert simulate_floor(fewer, solve, design)["floor_s"] == pytest.approx(floor["floor_s"] - solve * dropped,
                                                                           rel=1e-12)
    assert 0 < floor["stage_solves_s"] < floor["floor_s"] < study_cpu


def test_the_floor_is_shown_beside_the_target_and_not_judged():
    """The floor is a remark on the ``simulate --control both`` row; the row is still judged by
    the study's own time against 0.5 s (a floor above the goal does not change that)."""
    res = _result(31.0, 1.0)
    plain = target_rows(res)[2]
    res["simulate_control_both"]["floor"] = {"radau_steps": {"uncontrolled": 630, "controlled": 3240},
                                             "stage_solves_s": 0.5, "controller_design_s": 0.13, "floor_s": 0.63}
    row = target_rows(res)[2]
    assert "floor" not in plain[0] and "3870 Radau stage solves 0.50 s" in row[0] and "= 0.63 s" in row[0]
    assert row[1:] == plain[1:] == [0.4, "<= 0.5", True]
