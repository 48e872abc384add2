"""Parameter sweeps: the grid, the per-point task, resume, Dask, and what a sweep finds.

External truths: the single-speed study run directly (bit for bit), the frozen frequencies
computed directly at the Campbell crossings, and Mathieu's characteristic values
(``scipy.special.mathieu_a``/``mathieu_b``) for the location of the principal parametric
instability tongue.
"""

import json
import os
import signal
import subprocess
import sys
import time
from collections import OrderedDict

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq
from scipy.special import mathieu_a, mathieu_b

from crosscheck import sweep
from crosscheck.cli import main
from crosscheck.outputs import take_lock, to_jsonable
from crosscheck.sweep import (
    SPEED_KEY,
    SweepSpec,
    campbell_crossings,
    frozen_range,
    grid,
    parse_param,
    point_id,
    run_sweep,
    unstable_ranges,
    with_point,
)
from native_model.errors import InputError
from native_model.parameters import with_overrides
from native_model.simulation import MapOpenLoop
from native_model.study import run_study


def flexlink(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "crosscheck.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


# --- the grid ------------------------------------------------------------------------------
def test_parse_param_range_list_and_grid(paper_cfg):
    key, v = parse_param("operation.crank_speed_rpm=50:800:5", paper_cfg)
    assert key == SPEED_KEY and len(v) == 151 and v[-1] == 800
    assert parse_param("joint_masses.A_kg=0.1,0.3", paper_cfg)[1] == [0.1, 0.3]
    assert parse_param("links.coupler.elements=4,8", paper_cfg)[1] == [4, 8]
    assert parse_param("patches.2.center_mm=100:120:10", paper_cfg)[1] == [100, 110, 120]
    g = grid([("a", [1, 2, 3]), ("b", [10, 20])])
    assert g[:3] == [{"a": 1, "b": 10}, {"a": 2, "b": 10}, {"a": 3, "b": 10}] and len(g) == 6
    assert len({point_id(p) for p in g}) == 6
    assert with_point(paper_cfg, {"patches.2.center_mm": 110.0}).patches[2].center_mm == 110.0


@pytest.mark.parametrize("text, words", [
    ("operation.crank_speed=1:2:1", "not a key"),
    ("model.damping=1,2", "not a numeric key"),
    ("operation.crank_speed_rpm=800:50:5", "b >= a"),
    ("operation.crank_speed_rpm=1:2", "a:b:step"),
    ("operation.crank_speed_rpm=a,b", "not numbers"),
    ("links.coupler.elements=4.5", "integer key"),
    ("operation.crank_speed_rpm", "expected KEY="),
])
def test_parse_param_rejects(paper_cfg, text, words):
    with pytest.raises(InputError, match=words):
        parse_param(text, paper_cfg)


def test_cli_bad_input_exits_2_with_one_line(tmp_path):
    for args in (["--param", "operation.nope=1,2"],
                 ["--param", "operation.crank_speed_rpm=-5,10"],  # a point that is not a valid config
                 ["--param", "operation.crank_speed_rpm=100,200", "--param", "joint_masses.A_kg=0.1",
                  "--param", "joint_masses.B_kg=0.1"],
                 ["--param", "operation.crank_speed_rpm=100", "--workers", "0"]):
        r = flexlink("sweep", *args, "--out", str(tmp_path / "x"))
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("flexlink sweep: error:"), r.stderr


def _cli_error(capsys, *args) -> str:
    """Run ``flexlink sweep ARGS`` in this process; assert exit 2 and one line; return it."""
    code = main(["sweep", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("flexlink sweep: error:"), err
    return err[0]


def test_a_bad_setting_stops_the_sweep_naming_its_flag(tmp_path, capsys):
    """A setting the study rejects (too few subintervals) is bad input for every point: exit 2
    with the flag, not a sweep of failed points; no point file is left."""
    line = _cli_error(capsys, "--param", "operation.crank_speed_rpm=100,200", "--subintervals", "3",
                      "--control", "off", "--serial", "--out", str(tmp_path / "s"))
    assert "--subintervals: expected at least 4" in line
    assert not list((tmp_path / "s" / "points").glob("*.json"))
    with pytest.raises(InputError) as exc:
        SweepSpec(exudyn_steps_per_cycle=0)
    assert exc.value.parameter == "exudyn_steps_per_cycle"  # the command line shows --exudyn-steps
    assert "--exudyn-steps:" in _cli_error(capsys, "--param", "operation.crank_speed_rpm=100",
                                           "--exudyn-steps", "0", "--out", str(tmp_path / "s"))


def test_a_second_sweep_into_the_same_folder_is_refused(paper_cfg, tmp_path, capsys):
    """While one sweep writes a folder (its lock held), another into it exits 2 with one line;
    once the lock is released a sweep runs there."""
    out = tmp_path / "s"
    lock = take_lock(out)  # as a running sweep holds it
    try:
        line = _cli_error(capsys, "--param", "operation.crank_speed_rpm=100", "--serial", "--out", str(out))
        assert "--out:" in line and "being written by another run" in line
    finally:
        lock.close()
    summary, _ = run_sweep(paper_cfg, [(SPEED_KEY, [100.0])], SweepSpec(control="off"), out, serial=True,
                           compute=_fake_compute)
    assert summary["counts"]["ok"] == 1


def _fake_compute(cfg, spec, rec):
    rec["native"] = {"uncontrolled": {"floquet_max_abs": cfg.operation.crank_speed_rpm / 1000}}


def test_a_fresh_sweep_keeps_no_point_files_of_an_earlier_one(paper_cfg, tmp_path):
    spec, args = SweepSpec(control="off"), dict(serial=True, compute=_fake_compute)
    run_sweep(paper_cfg, [(SPEED_KEY, [100.0, 200.0])], spec, tmp_path, **args)
    run_sweep(paper_cfg, [(SPEED_KEY, [300.0])], spec, tmp_path, **args)
    assert [f.stem for f in (tmp_path / "points").glob("*.json")] == [point_id({SPEED_KEY: 300.0})]


# --- the per-point computation -------------------------------------------------------------
def _count_builds(monkeypatch) -> list:
    """Count the models built from here on, by the sweep and by studies (the sweep's kept
    models forgotten first)."""
    import native_model.assembly as assembly
    import native_model.study as study

    calls, real = [], assembly.build_model

    def counted(*a, **k):
        calls.append(a)
        return real(*a, **k)
    monkeypatch.setattr(sweep, "_models", OrderedDict())
    monkeypatch.setattr(assembly, "build_model", counted)
    monkeypatch.setattr(study, "build_model", counted)
    return calls


def test_speed_sweep_builds_one_model_and_equals_direct_runs_bit_for_bit(paper_cfg, tmp_path, monkeypatch):
    """A three-point speed sweep builds the model once (the points differ in a propagation
    setting only) and every point's numbers are those of the single-speed study run directly
    on a fresh model, to the last bit: the studies' metrics, the frozen frequencies and the
    step check (each computed again with the kept models forgotten: three more builds)."""
    spec = SweepSpec(control="both", cycles=1, subintervals=40)
    builds = _count_builds(monkeypatch)
    summary, paths = run_sweep(paper_cfg, [(SPEED_KEY, [300.0, 400.0, 500.0])], spec, tmp_path, serial=True)
    assert summary["counts"] == {"points": 3, "ok": 3, "failed": 0, "resumed": 0}
    assert len(builds) == 1
    for rec in summary["points"]:
        cfg = with_overrides(paper_cfg, operation={"crank_speed_rpm": rec["point"][SPEED_KEY]})
        st = run_study(cfg, "both", cycles=1, subintervals=40)
        for name, case in st.cases.items():
            direct = to_jsonable(case.metrics)
            for key, value in rec["native"][name].items():
                assert value == direct[key], (name, key)  # exact equality: the same computation
        monkeypatch.setattr(sweep, "_models", OrderedDict())
        fresh = {}
        sweep.point_metrics(cfg, spec, fresh)
        for key in ("frozen_hz", "native", "step_check"):
            assert to_jsonable(fresh[key]) == rec[key], key
        # the point file on disk holds the same record (JSON round trip of floats is exact)
        assert json.loads((tmp_path / "points" / f"{rec['id']}.json").read_text())["native"] == rec["native"]
    assert len(builds) == 1 + 3 + 3                           # + the direct studies and the fresh points
    assert {p.name for p in paths} >= {"sweep.json", "sweep.html", "campbell.png", "floquet.png", "peak.png"}


def test_a_sweep_over_a_model_key_builds_a_model_per_value(paper_cfg, tmp_path, monkeypatch):
    """Points that differ in a model-defining key (a patch length) get their own models; a
    grid of two patch lengths by two speeds builds two, and each point is its own
    configuration's study (the coupler sensor's length changes the coupler midpoint's peak)."""
    spec = SweepSpec(control="off", cycles=1, subintervals=40, step_check=False)
    builds = _count_builds(monkeypatch)
    params = [(SPEED_KEY, [300.0, 500.0]), ("patches.3.length_mm", [30.0, 40.0])]
    summary, _ = run_sweep(paper_cfg, params, spec, tmp_path, serial=True)
    assert summary["counts"]["ok"] == 4 and len(builds) == 2
    for rec in summary["points"]:
        cfg = with_point(paper_cfg, rec["point"])
        direct = to_jsonable(run_study(cfg, "off", cycles=1, subintervals=40).cases["uncontrolled"].metrics)
        assert all(rec["native"]["uncontrolled"][k] == direct[k] for k in rec["native"]["uncontrolled"])
    peaks = {tuple(r["point"].values()): r["native"]["uncontrolled"]["steady_peak_m"]["y"] for r in summary["points"]}
    assert peaks[(300.0, 30.0)] != peaks[(300.0, 40.0)]


@pytest.mark.exudyn
def test_exudyn_point_is_the_cross_checks_single_speed_comparison(paper_cfg, tmp_path):
    """With both solvers a point's NRMSE per native variant is the cross-check's comparison
    at that speed (bit for bit), and the NRMSE chart is drawn."""
    from dataclasses import replace

    from crosscheck.scenarios import QUICK, VARIANTS, uncontrolled_response

    spec = SweepSpec(solver="both", control="off", cycles=1, subintervals=120, exudyn_cycles=2,
                     exudyn_steps_per_cycle=500, exudyn_subintervals=360)
    summary, paths = run_sweep(paper_cfg, [(SPEED_KEY, [300.0])], spec, tmp_path, serial=True)
    rec = summary["points"][0]
    assert rec["status"] == "ok", rec["error"]
    st = replace(QUICK, response_mesh=2, subintervals=360, exudyn_cycles=2, steps_per_cycle=500)
    direct = uncontrolled_response(paper_cfg, st, 300.0, progress=lambda s: None, variants=VARIANTS)
    assert set(rec["nrmse"]) == set(VARIANTS) == {"none", "quasi_static", "dynamic"}
    for v in VARIANTS:  # one Exudyn run, each variant compared with it
        assert {ax: rec["nrmse"][v][ax] for ax in "xy"} == direct["native"][v]["nrmse"]
    assert rec["exudyn"]["uncontrolled"]["steady_peak_m"] == direct["exudyn_peak_m"]
    assert (tmp_path / "nrmse.png") in paths


def test_failed_point_is_recorded_and_the_sweep_goes_on(paper_cfg, tmp_path):
    def compute(cfg, spec, rec):
        if cfg.operation.crank_speed_rpm == 200.0:
            raise np.linalg.LinAlgError("singular matrix (deliberate)")
        rec["native"] = {"uncontrolled": {"floquet_max_abs": cfg.operation.crank_speed_rpm / 1000}}

    summary, _ = run_sweep(paper_cfg, [(SPEED_KEY, [100.0, 200.0, 300.0])], SweepSpec(control="off"),
                           tmp_path, serial=True, compute=compute)
    st = [p["status"] for p in summary["points"]]
    assert st == ["ok", "failed", "ok"]
    assert "singular matrix (deliberate)" in summary["points"][1]["error"]
    assert summary["counts"]["failed"] == 1


def test_a_point_the_study_rejects_as_unstable_keeps_its_floquet_multiplier(paper_cfg, tmp_path, monkeypatch):
    """When the study raises a numerical failure (as it does for an unstable loop), the point
    is recorded as failed with the error and the chart still gets its multiplier: the same
    number the study gives, to the agreement of two time discretisations: the study picks its
    own steps (and takes the multiplier from its shooting's Ritz values), the chart's function
    uses the configured subintervals and a dense monodromy; measured 1e-14 (uncontrolled) and
    up to 1.1e-5 (controlled at 400 rpm, 1 vs 2 to 4 steps per gain subinterval)."""
    import native_model.study as study
    from native_model.errors import NumericalError

    direct = run_study(with_overrides(paper_cfg, operation={"crank_speed_rpm": 400.0}), "both", cycles=1)

    def unstable(*args, **kwargs):
        raise NumericalError("the open loop is unstable (deliberate)")

    monkeypatch.setattr(study, "run_study", unstable)
    summary, _ = run_sweep(paper_cfg, [(SPEED_KEY, [400.0])], SweepSpec(control="both", cycles=1, step_check=False),
                           tmp_path, serial=True)
    rec = summary["points"][0]
    assert rec["status"] == "failed" and "unstable (deliberate)" in rec["error"]
    for name, case in direct.cases.items():
        assert rec["native_floquet_max_abs"][name] == pytest.approx(case.metrics["floquet_max_abs"], rel=5e-5)
    row = summary["findings"]["rows"][0]
    assert row["unstable"]["uncontrolled"] == []  # the multiplier is on the chart (< 1 here)


def test_step_check_flags_the_spurious_instability_of_a_coarse_step(paper_cfg, tmp_path):
    """At 700 rpm and S = 360 subintervals the paper's piecewise-constant scheme is unstable
    (|mu| = 2.02) where S = 720 and 1440 agree on 0.61-0.62: the point is flagged. At 500 rpm
    and S = 1440 doubling the step (720) changes |mu| by 6e-5 (0.52446 -> 0.52440): not flagged."""
    coarse, _ = run_sweep(paper_cfg, [(SPEED_KEY, [700.0])],
                          SweepSpec(control="off", cycles=1, subintervals=360, scheme="paper"),
                          tmp_path / "c", serial=True)
    rec = coarse["points"][0]
    assert rec["status"] == "failed" and "unstable" in rec["error"]
    assert rec["step_check"]["steps_per_cycle"] == [360, 720]
    mu, mu_fine = rec["step_check"]["floquet_max_abs"]
    assert mu > 1 > mu_fine
    assert coarse["findings"]["rows"][0]["step_unconverged"] == [700.0]
    fine, _ = run_sweep(paper_cfg, [(SPEED_KEY, [500.0])],
                        SweepSpec(control="off", cycles=1, subintervals=1440, scheme="paper"),
                        tmp_path / "f", serial=True)
    rec = fine["points"][0]
    assert rec["step_check"]["steps_per_cycle"] == [1440, 720] and rec["step_check"]["converged"]
    assert rec["step_check"]["floquet_max_abs"][0] == rec["native"]["uncontrolled"]["floquet_max_abs"]
    assert fine["findings"]["rows"][0]["step_unconverged"] == []


def test_step_check_of_the_adaptive_study_is_at_the_studys_own_steps(paper_cfg, tmp_path):
    """With the Radau default the study picks its steps per cycle n itself (720 at 100 rpm):
    the check compares |mu| at n (the study's) with n/2, not with a fixed S."""
    summary, _ = run_sweep(paper_cfg, [(SPEED_KEY, [100.0])], SweepSpec(control="off", cycles=1),
                           tmp_path, serial=True)
    rec = summary["points"][0]
    n = rec["native"]["uncontrolled"]["steps_per_cycle"]
    assert rec["step_check"]["steps_per_cycle"] == [n, n // 2]
    mu, mu_coarse = rec["step_check"]["floquet_max_abs"]
    assert mu == rec["native"]["uncontrolled"]["floquet_max_abs"] and mu != mu_coarse
    assert rec["step_check"]["converged"]  # |mu| = 0.046 at 720, 0.045 at 360 steps


# --- resume -------------------------------------------------------------------------------
def test_killed_sweep_resumes_without_recomputing_finished_points(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "--param", "operation.crank_speed_rpm=250:500:50", "--control", "off",
            "--cycles", "1", "--no-step-check", "--serial", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "crosscheck.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    pts = out / "points"
    deadline = time.time() + 300
    while time.time() < deadline and len(list(pts.glob("*.json")) if pts.exists() else []) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in pts.glob("*.json")}
    assert 2 <= len(before) < 6, "the kill must land mid-sweep"
    assert not list(pts.glob(".*")) or all(f.name.startswith(".") for f in pts.glob(".*"))  # temp names only
    r = flexlink(*args, "--resume", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["counts"]["resumed"] == len(before) and s["counts"]["ok"] == 6
    for name, (mtime, data) in before.items():
        f = pts / name
        assert f.stat().st_mtime_ns == mtime and f.read_bytes() == data  # not recomputed
    old_pids = {json.loads(d)["pid"] for _, d in before.values()}
    new = [p for p in s["points"] if f"{p['id']}.json" not in before]
    assert len(new) == 6 - len(before) and all(p["pid"] not in old_pids for p in new)
    # a different sweep in the same folder is refused
    r2 = flexlink(*args[:-2], "--out", str(out), "--resume", "--cycles", "2")
    assert r2.returncode == 2 and "different sweep" in r2.stderr


# --- Dask ---------------------------------------------------------------------------------
def test_sweep_on_a_running_local_cluster_with_two_workers(paper_cfg, tmp_path):
    """A real distributed.LocalCluster (2 worker processes) runs the sweep through
    --scheduler; the results are those of the serial run, bit for bit."""
    distributed = pytest.importorskip("distributed", reason="the 'sweep' extra (distributed) is not installed")
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=logging.ERROR) as cluster:
        r = flexlink("sweep", "--param", "operation.crank_speed_rpm=400,600", "--control", "off", "--cycles", "1",
                     "--no-step-check", "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "d"), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["counts"]["ok"] == 2
    assert len({p["pid"] for p in d["points"]}) >= 1 and all(p["pid"] != os.getpid() for p in d["points"])
    serial, _ = run_sweep(paper_cfg, [(SPEED_KEY, [400.0, 600.0])], SweepSpec(control="off", cycles=1, step_check=False),
                          tmp_path / "s", serial=True)
    for a, b in zip(d["points"], serial["points"]):
        assert a["native"] == b["native"] and a["frozen_hz"] == b["frozen_hz"]


@pytest.mark.slow
def test_a_lost_task_is_recorded_and_redone_on_resume(paper_cfg, tmp_path):
    """A task whose worker dies (here: the process exits) is recorded as failed, the sweep
    goes on, and --resume redoes it (a numerical failure is not redone: it is deterministic)."""
    distributed = pytest.importorskip("distributed", reason="the 'sweep' extra (distributed) is not installed")
    import logging

    import dask

    healed = tmp_path / "healed"

    def compute(cfg, spec, rec):
        if cfg.operation.crank_speed_rpm == 200.0 and not healed.exists():
            os._exit(1)
        rec["native"] = {"uncontrolled": {"floquet_max_abs": 0.5}}

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                                     silence_logs=logging.CRITICAL) as cluster:
        args = dict(scheduler=cluster.scheduler_address, compute=compute)
        first, _ = run_sweep(paper_cfg, [(SPEED_KEY, [100.0, 200.0])], SweepSpec(control="off"), tmp_path, **args)
        lost = first["points"][1]
        assert lost["status"] == "failed" and lost["task_failure"] and "KilledWorker" in lost["error"]
        # a task queued on the same worker dies with it: it is a lost task too, not a result
        assert all(p["status"] == "ok" or p["task_failure"] for p in first["points"])
        n_ok = sum(p["status"] == "ok" for p in first["points"])
        healed.touch()
        second, _ = run_sweep(paper_cfg, [(SPEED_KEY, [100.0, 200.0])], SweepSpec(control="off"), tmp_path,
                              resume=True, **args)
    assert second["counts"]["resumed"] == n_ok and [p["status"] for p in second["points"]] == ["ok", "ok"]


# --- what a sweep finds -------------------------------------------------------------------
def test_campbell_crossings_agree_with_frozen_frequencies_at_those_speeds(paper_cfg, tmp_path):
    spec = SweepSpec(control="off", cycles=1, harmonics=8, step_check=False)
    summary, _ = run_sweep(paper_cfg, [(SPEED_KEY, [550.0, 650.0, 750.0, 850.0])], spec, tmp_path, serial=True)
    cross = summary["findings"]["rows"][0]["campbell_crossings"]
    assert {(c["mode"], c["harmonic"]) for c in cross} >= {(1, 6), (1, 7), (1, 8)}
    for c in cross:
        f = frozen_range(with_point(paper_cfg, {SPEED_KEY: c["rpm"]}), spec.modes)["mean"][c["mode"] - 1]
        # the crossing is where k * Omega meets the frozen frequency computed at that speed
        assert c["harmonic"] * c["rpm"] / 60.0 == pytest.approx(f, rel=1e-9)
        assert c["frequency_hz"] == pytest.approx(f, rel=1e-9)


def test_campbell_crossings_of_a_linear_frequency_are_exact_and_a_wrong_one_fails():
    """f(x) = a + b x meets k x / 60 at x = a / (k/60 - b) exactly; a frequency 1 % off
    moves the crossing by more than the check's tolerance."""
    x = np.linspace(100, 900, 9)
    a, b = 40.0, 0.02
    for f, ok in ((a + b * x, True), (1.01 * (a + b * x), False)):
        c = [c for c in campbell_crossings(x, x, f[:, None], 8) if c["harmonic"] == 4][0]
        exact = a / (4 / 60 - b)
        assert (abs(c["rpm"] - exact) < 1e-9 * exact) == ok


def _mathieu_point(omega0, eps, zeta, S):
    """A sweep point function for ``y'' + 2 zeta omega0 y' + omega0^2 (1 + eps cos(Omega t)) y = 0``,
    Omega the point's crank speed; its Floquet multiplier by the library's monodromy of the
    piecewise-constant propagators (the linkage's scheme)."""
    def compute(cfg, spec, rec):
        W = cfg.operation.crank_speed
        dt = 2 * np.pi / W / S
        t = (np.arange(S) + 0.5) * dt
        A = np.zeros((S, 2, 2))
        A[:, 0, 1] = 1.0
        A[:, 1, 0] = -omega0**2 * (1 + eps * np.cos(W * t))
        A[:, 1, 1] = -2 * zeta * omega0
        Phi = scipy.linalg.expm(A * dt)
        prop = MapOpenLoop(subintervals=S, dt=dt, Phi=Phi, gQ=np.zeros((S, 2)), GD=np.zeros((S, 2, 0)),
                           out_q=None, out_dq=None, Ssys=A, Ainv_D=np.zeros((S, 2, 0)))
        P, _ = prop.monodromy()
        rec["native"] = {"uncontrolled": {"floquet_max_abs": float(np.max(np.abs(np.linalg.eigvals(P))))}}
    return compute


def _mathieu_tongue_rpm(omega0, eps, zeta):
    """Edges (rpm) of the principal tongue from Mathieu's characteristic values: with
    y = exp(-zeta omega0 t) u and tau = Omega t / 2, u'' + (a - 2 q cos 2 tau) u = 0 with
    a = 4 omega0^2 (1 - zeta^2) / Omega^2, q = -2 omega0^2 eps / Omega^2; the first tongue is
    b_1(|q|) < a < a_1(|q|) (damping this small moves the edges by ~1e-8 in a)."""
    def a_q(W):
        return 4 * omega0**2 * (1 - zeta**2) / W**2, 2 * omega0**2 * eps / W**2

    def edge(fn):
        return brentq(lambda W: a_q(W)[0] - fn(1, a_q(W)[1]), 1.5 * omega0, 2.5 * omega0) * 60 / (2 * np.pi)

    return sorted((edge(mathieu_a), edge(mathieu_b)))


def test_floquet_chart_finds_the_mathieu_tongue(paper_cfg, tmp_path):
    omega0, eps, zeta, S = 2 * np.pi * 10.0, 0.2, 1e-4, 360
    rpm = list(np.arange(1100.0, 1301.0, 4.0))
    summary, paths = run_sweep(paper_cfg, [(SPEED_KEY, rpm)], SweepSpec(control="off"), tmp_path, serial=True,
                               compute=_mathieu_point(omega0, eps, zeta, S))
    found = summary["findings"]["rows"][0]["unstable"]["uncontrolled"]
    lo, hi = _mathieu_tongue_rpm(omega0, eps, zeta)
    assert len(found) == 1
    # the edges are interpolated linearly between points 4 rpm apart, and |mu| - 1 grows like
    # the square root of the distance into the tongue: an edge is within one step; the
    # piecewise-constant scheme (S = 360) moves it by ~(2 pi / S)^2 ~ 3e-4 relative (0.4 rpm)
    assert found[0]["from"] == pytest.approx(lo, abs=4.0)
    assert found[0]["to"] == pytest.approx(hi, abs=4.0)
    assert (tmp_path / "floquet.png") in paths
    # a detuned oscillator (omega0 5 % high) puts its tongue elsewhere: the check fails
    off, _ = run_sweep(paper_cfg, [(SPEED_KEY, rpm)], SweepSpec(control="off"), tmp_path / "off", serial=True,
                       compute=_mathieu_point(1.05 * omega0, eps, zeta, S))
    f_off = off["findings"]["rows"][0]["unstable"]["uncontrolled"]
    assert not f_off or abs(f_off[0]["from"] - lo) > 4.0
    # and without the parametric excitation there is no tongue at all
    none, _ = run_sweep(paper_cfg, [(SPEED_KEY, rpm[::5])], SweepSpec(control="off"), tmp_path / "none",
                        serial=True, compute=_mathieu_point(omega0, 0.0, zeta, S))
    assert none["findings"]["rows"][0]["unstable"]["uncontrolled"] == []


def test_unstable_ranges_interpolate_the_unit_circle_crossings():
    x = np.arange(6.0)
    mu = np.array([0.5, 0.9, 1.1, 1.3, 0.7, 1.2])
    r = unstable_ranges(x, mu)
    assert r[0]["from"] == pytest.approx(1.5) and r[0]["to"] == pytest.approx(3 + 0.3 / 0.6)
    assert r[0]["max_abs"] == pytest.approx(1.3) and r[1] == {"from": 4 + 0.3 / 0.5, "to": 5.0, "max_abs": 1.2}


# --- the page in a real browser -----------------------------------------------------------
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


def _browser() -> tuple[str, str] | str:
    """Paths of chromium and chromedriver, installing the Debian packages if absent (as
    root); else the reason there is no browser."""
    def found():
        import shutil

        c = shutil.which("chromium") or shutil.which("chromium-browser")
        d = shutil.which("chromedriver")
        return (c, d) if c and d else None

    if found():
        return found()
    if os.geteuid() != 0:
        return "chromium/chromium-driver are not installed and installing them needs root"
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium", "chromium-driver"]):
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900,
                               env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
        except (OSError, subprocess.TimeoutExpired) as exc:
            return f"cannot install chromium: {exc}"
        if r.returncode != 0:
            return f"cannot install chromium ({' '.join(cmd)}): {r.stderr.strip()[-200:]}"
    return found() or "chromium installed but not found on PATH"


@pytest.fixture(scope="module")
def chromium():
    b = _browser()
    if isinstance(b, str):
        pytest.skip(b)
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium (the 'test' extra) is not installed")
    return b, webdriver, Service


@pytest.mark.browser
def test_html_page_opens_in_headless_chromium_with_every_image_loaded(paper_cfg, tmp_path, chromium):
    (chrome, driver_path), webdriver, Service = chromium
    run_sweep(paper_cfg, [(SPEED_KEY, [300.0, 500.0])], SweepSpec(control="off", cycles=1, step_check=False), tmp_path, serial=True)
    page = tmp_path / "sweep.html"
    assert "src=\"data:image/png;base64," in page.read_text() and "http" not in page.read_text()
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for f in CHROMIUM_FLAGS:
        opts.add_argument(f)
    opts.add_argument(f"--user-data-dir={tmp_path / 'profile'}")
    opts.add_argument("--window-size=1100,1400")
    drv = webdriver.Chrome(options=opts, service=Service(driver_path))
    try:
        drv.get(page.as_uri())
        imgs = drv.execute_script(
            "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight]);")
        shot = tmp_path / "screenshot.png"
        assert drv.save_screenshot(str(shot))
    finally:
        drv.quit()
    assert {i[0] for i in imgs} == {"campbell", "floquet", "peak"}
    assert all(ok and w > 100 and h > 100 for _, ok, w, h in imgs), imgs
    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000  # a rendered page, not a blank one
