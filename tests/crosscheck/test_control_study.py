"""The control study's metrics on constructed signals, the Exudyn zero-order hold, and the
command end to end (quick settings)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from crosscheck.control_study import electrical_power, patch_capacitance, settling_time


def test_settling_time_of_a_decaying_transient(paper_cfg):
    """``a sin(w t) + A exp(-t / tau)`` leaves the 5 % band of its steady peak ``a`` for the
    last time at ``tau ln(A / (0.05 a))`` (to the sampling step); a slower decay settles later."""
    T, n = 0.1, 20
    t = np.linspace(0.0, n * T, n * 2000 + 1)
    a, A, tau = 1.0, 3.0, 0.05

    def signal(tau_):
        x = a * np.sin(2 * np.pi * t / T) + A * np.exp(-t / tau_)
        return np.stack([x, 0.5 * x], axis=1)

    expected = tau * np.log(A / (0.05 * a))
    assert settling_time(t, signal(tau), T) == pytest.approx(expected, abs=2 * T / 2000)
    assert settling_time(t, signal(2 * tau), T) > 1.5 * expected


def test_electrical_power_of_a_square_wave(paper_cfg):
    """A voltage switching between -V and +V twice per period charges each patch capacitance
    from -V to +V and back: ``int |v| C dv = C V^2`` per switch, power ``2 C V^2 / T``; a
    constant voltage draws nothing."""
    V, T, n = 400.0, 0.15, 100
    sq = np.where(np.arange(n) < n // 2, V, -V)[:, None] * np.ones((1, 3))
    C = sum(patch_capacitance(paper_cfg, p) for p in paper_cfg.actuators)
    assert electrical_power(paper_cfg, sq, T) == pytest.approx(2 * C * V ** 2 / T, rel=1e-12)
    assert electrical_power(paper_cfg, np.full((n, 3), V), T) == 0.0
    # the capacitance is the two PZT layers in parallel: 2 eps33 A / h (coupler: 40 x 25 mm, 0.5 mm)
    cp = next(p for p in paper_cfg.actuators if p.link == "coupler")
    assert patch_capacitance(paper_cfg, cp) == pytest.approx(2 * 1700 * 8.85e-12 * 0.04 * 0.025 / 0.5e-3, rel=1e-12)


@pytest.mark.exudyn
def test_exudyn_hold_samples_the_converged_state(paper_cfg):
    """The held controller on Exudyn sees, at every controller boundary, the converged state
    the integrator records there (round-off, 1e-10 relative), and its voltage is constant
    over the Exudyn steps of each hold; the state one Exudyn step later differs (the check
    can fail)."""
    from crosscheck.control_exudyn import run_held
    from crosscheck.scenarios import stiffness_damped

    cfg = stiffness_damped(paper_cfg)
    sub = 25
    run = run_held(cfg, lambda c, m: 100.0 * np.sin(np.arange(3) + 0.3 * c), 1, 40, sub, 500.0)
    scale = np.max(np.abs(run.recorded_states))
    assert np.max(np.abs(run.sample_states - run.recorded_states)) < 1e-10 * scale
    assert np.max(np.abs(run.sample_states[1:] - run.recorded_states[:-1])) > 1e-3 * scale
    held = run.voltages[1:].reshape(40, sub, 3)
    assert np.all(held == held[:, :1, :])
    assert np.allclose(held[:, 0, :], run.sample_voltages, rtol=0, atol=1e-12)


def test_control_study_bad_out_exits_2(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    r = subprocess.run([sys.executable, "-m", "crosscheck.cli", "control-study", "--quick", "--out", str(f)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "--out" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_control_study_quick_end_to_end(tmp_path):
    """Quick study (S = 120, native plants): the MPC reaches the bound on its design plant
    within the limit without clipping and settles faster than the paper's clipped
    controller, which is saturated most of the cycle; the outputs are complete."""
    out = tmp_path / "cs"
    r = subprocess.run([sys.executable, "-m", "crosscheck.cli", "control-study", "--quick", "--out", str(out),
                        "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert sorted(p.name for p in out.iterdir()) == ["bound_vs_limit.png", "report.md", "responses.png",
                                                     "results.json", "voltages.png"]
    nat = res["rows"]["native"]
    lim = res["settings"]["actuator_limit_V"]
    # 6 cycles: the transient left in the last cycle is below 1 % of the steady peak
    assert nat["mpc"]["fraction_of_bound_reduction"] > 0.97
    assert nat["mpc"]["saturated_fraction"] == 0.0 and nat["mpc"]["max_abs_voltage_V"] <= lim * (1 + 1e-6)
    assert nat["mpc"]["settling_time_s"] < nat["paper_clipped"]["settling_time_s"]
    assert nat["paper_clipped"]["saturated_fraction"] > 0.5
    assert "mpc" in res["goal_met_by"]["native"]


def _affine_cycle_starts(rng, lam, n, outputs):
    """n cycle starts x_{k+1} = M x_k + c of an affine cycle map with eigenvalues `lam` (its first
    two a complex pair, the rest real) in a random basis, seen through `outputs` random rows."""
    k = lam.size
    blocks = np.diag(lam.real)
    blocks[0, 1], blocks[1, 0] = lam[0].imag, -lam[0].imag
    V = rng.standard_normal((k, k))
    M = V @ blocks @ np.linalg.inv(V)
    c = rng.standard_normal(k)
    x = [rng.standard_normal(k)]
    for _ in range(n - 1):
        x.append(M @ x[-1] + c)
    return np.array(x) @ rng.standard_normal((outputs, k)).T


def test_transient_floquet_finds_the_slowest_multipliers_of_an_affine_cycle_map():
    """Iterates of ``x -> M x + c`` from an arbitrary start, seen through a linear map onto
    more coordinates than there are modes (the Exudyn loop exposes 60+ coordinates): the DMD of the cycle-to-cycle differences returns the
    eigenvalues of ``M`` of largest modulus (to round-off) without knowing the fixed point.
    From the iterates themselves (not their differences) the unknown fixed point spoils it
    (the check can fail)."""
    from crosscheck.control_study import TRANSIENT_SKIP, transient_floquet

    lam = np.array([0.35 + 0.1j, 0.35 - 0.1j, -0.2, 0.08, 0.02, 0.005])
    seen = _affine_cycle_starts(np.random.default_rng(1), lam, 10, 10)
    mu = transient_floquet(seen, skip=0)
    assert np.abs(mu[0]) == pytest.approx(abs(lam[0]), rel=1e-6)
    assert np.sort_complex(mu[:3]) == pytest.approx(np.sort_complex(lam[:3]), abs=1e-6)
    # the defect: a DMD of the iterates themselves (a sequence whose differences they are)
    # sees the fixed point as a mode at 1
    wrong = transient_floquet(np.cumsum(seen, axis=0), skip=0)
    assert abs(np.abs(wrong[0]) - 1.0) < 1e-6
    # by default the first TRANSIENT_SKIP starts (the far start of a transient from rest) are left out
    assert np.array_equal(transient_floquet(seen), transient_floquet(seen[TRANSIENT_SKIP:], skip=0))


def test_transient_floquet_leaves_out_the_solver_floor(monkeypatch):
    """A transient that decays into a solver floor: 20 iterates of an affine cycle map
    (slowest pair |mu| = 0.316) carrying noise at 1e-6 of the state, as a QP or Newton
    tolerance leaves. Once the differences stall, the DMD keeps only the directions above
    the floor: the slowest multiplier to 3e-3 (measured <= 2e-3 for four of five noise
    seeds; in the fifth the differences stall above the floor level and nothing is cut);
    without that cut the floor's noise is fitted as a mode at 0.7-1.5 (the check can fail)."""
    import crosscheck.control_study as cs

    rng = np.random.default_rng(2)
    lam = np.array([0.3 + 0.1j, 0.3 - 0.1j, 0.1, 0.02])
    seen = _affine_cycle_starts(rng, lam, 20, 12)
    seen = seen + 1e-6 * np.max(np.abs(seen)) * rng.standard_normal(seen.shape)
    assert np.abs(cs.transient_floquet(seen)[0]) == pytest.approx(abs(lam[0]), abs=3e-3)
    monkeypatch.setattr(cs, "TRANSIENT_FLOOR_FACTOR", 0.0)
    assert np.abs(cs.transient_floquet(seen)[0]) > 0.5
