"""The command line: JSON documents, written outputs, and bad input (exit 2, one line)."""

import json
import subprocess
import sys

import numpy as np
import pytest


def flexlink(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "crosscheck.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def jrun(*args):
    r = flexlink(*args)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_kinematics_json(paper_cfg):
    """The printed link angles close the loop (|B - C| = follower length, B from crank and
    coupler) and the printed coupler midpoint is A + r2/2 e(theta2), to round-off; the
    midpoint velocity is the time derivative of its position along the printed rates."""
    d = jrun("kinematics", "--angles", "0", "90", "--json")
    L = paper_cfg.links
    th = {k: np.array(v["angle_rad"]) for k, v in d["links"].items()}
    w = {k: np.array(v["omega_rad_s"]) for k, v in d["links"].items()}
    e = lambda a: np.stack([np.cos(a), np.sin(a)], axis=-1)
    ep = lambda a: np.stack([-np.sin(a), np.cos(a)], axis=-1)
    assert np.allclose(th["crank"], [0, np.pi / 2])
    A = L.crank.length * e(th["crank"])
    B = A + L.coupler.length * e(th["coupler"])
    C = np.array([paper_cfg.geometry.ground_length, 0.0])
    assert np.allclose(B, C + L.follower.length * e(th["follower"]), rtol=0, atol=1e-12)
    mid = A + 0.5 * L.coupler.length * e(th["coupler"])
    assert np.allclose(d["coupler_midpoint"]["position_m"], mid, rtol=0, atol=1e-12)
    vel = (L.crank.length * w["crank"][:, None] * ep(th["crank"])
           + 0.5 * L.coupler.length * w["coupler"][:, None] * ep(th["coupler"]))
    assert np.allclose(d["coupler_midpoint"]["velocity_m_s"], vel, rtol=1e-12, atol=1e-12)


def test_modes_frozen_json_paper_mesh():
    d = jrun("modes", "--frozen", "--angles", "0", "90", "180", "270", "--json")
    assert d["solver"] == "native" and d["dof"] == 30
    f = np.array(d["frequencies_hz"])
    assert f.shape == (4, 6) and np.all(np.diff(f, axis=1) > 0)
    assert np.all(np.array(d["damping_ratios"]) == 0)


def test_modes_running_has_damping():
    d = jrun("modes", "--angles", "0", "--count", "3", "--json")
    # modal damping 0.01 on the frozen modes; the rotating-frame terms at 398 rpm shift it by
    # up to 0.63 % (measured), so 1 %
    assert np.allclose(d["damping_ratios"], 0.01, rtol=0.01)


def test_static_is_linear_in_the_voltage():
    a = jrun("static", "--angle", "30", "--actuator", "coupler", "--volts", "100", "--json")
    b = jrun("static", "--angle", "30", "--actuator", "coupler", "--volts", "-200", "--json")
    assert b["coupler_midpoint_transverse_m"] == pytest.approx(-2 * a["coupler_midpoint_transverse_m"], rel=1e-10)


@pytest.mark.exudyn
def test_static_native_and_exudyn_agree_on_refined_meshes():
    """Both solvers with nodes at the patch ends: the static response agrees to 1e-3
    (measured 1.3e-4: native mesh 16 vs Exudyn; the ANCF static solve is nonlinear but the
    deflection is ~1e-4 of the link length)."""
    n = jrun("static", "--angle", "0", "--actuator", "coupler", "--volts", "100", "--mesh", "16", "--json")
    e = jrun("static", "--angle", "0", "--actuator", "coupler", "--volts", "100", "--mesh", "16",
             "--solver", "exudyn", "--json")
    assert e["coupler_midpoint_transverse_m"] == pytest.approx(n["coupler_midpoint_transverse_m"], rel=1e-3)


def test_simulate_writes_results_series_and_figures(tmp_path):
    r = flexlink("simulate", "--cycles", "2", "--subintervals", "120", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "results.json").read_text())
    for case in ("uncontrolled", "controlled"):
        for key in ("steady_peak_m", "steady_rms_m", "max_abs_voltage_V", "saturated_fraction", "floquet_max_abs"):
            assert key in res[case]
    assert {"achieved_damping_ratios", "residual_damping_ratios"} <= set(res["controlled"])
    ts = np.load(tmp_path / "timeseries.npz")
    # the written series are the run the results describe: 2 cycles sampled every degree (the
    # default scheme's dense output, whatever the step), the largest voltage of each actuator,
    # saturated at the 500 V limit (the paper's loop needs more)
    assert ts["time_s"].shape == (2 * 360 + 1,)
    assert ts["time_s"][-1] == pytest.approx(2 * 60.0 / 398.0, rel=1e-12)
    for link in ("crank", "coupler", "follower"):
        v = ts[f"controlled_actuator_{link}_V"]
        assert np.max(np.abs(v)) == pytest.approx(res["controlled"]["max_abs_voltage_V"][link], rel=1e-12)
        assert np.max(np.abs(v)) == pytest.approx(500.0, rel=1e-12)
        assert np.all(ts[f"uncontrolled_actuator_{link}_V"] == 0.0)
    for fig in ("fig3_response.png", "fig4_voltages.png"):
        head = (tmp_path / fig).read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n"
        assert int.from_bytes(head[16:20], "big") >= 400  # a real figure, not an empty canvas
    assert r.stderr == "" or "it/s" not in r.stderr  # no progress bar with --json


@pytest.mark.parametrize("args, fragment", [
    (("modes", "--angles", "0", "--mesh", "fine"), "--mesh"),
    (("modes", "--angles", "nan"), "--angles"),
    (("modes", "--angles", "0", "--count", "0"), "--count"),
    (("static", "--angle", "0", "--actuator", "coupler", "--volts", "900"), "--volts"),
    (("simulate", "--cycles", "0"), "--cycles"),
    (("simulate", "--subintervals", "2"), "--subintervals"),
    (("kinematics", "--angles", "0", "--config", "/nonexistent.toml"), "cannot read config"),
])
def test_bad_input_exits_2_with_one_line(args, fragment, tmp_path):
    r = flexlink(*args)
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
