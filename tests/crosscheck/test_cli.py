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


def test_kinematics_json():
    d = jrun("kinematics", "--angles", "0", "90", "--json")
    assert set(d["links"]) == {"crank", "coupler", "follower"}
    assert np.allclose(d["links"]["crank"]["angle_rad"], [0, np.pi / 2])
    assert np.array(d["coupler_midpoint"]["position_m"]).shape == (2, 2)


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
    assert {"time_s", "crank_angle_rad", "controlled_actuator_coupler_V", "uncontrolled_sensor_follower_V"} <= set(ts.files)
    assert max(abs(ts["controlled_actuator_coupler_V"])) <= 500.0
    assert (tmp_path / "fig3_response.png").stat().st_size > 0 and (tmp_path / "fig4_voltages.png").stat().st_size > 0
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
