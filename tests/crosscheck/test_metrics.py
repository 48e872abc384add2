"""Cross-check metrics on constructed signals with known answers."""

import numpy as np
import pytest

from crosscheck.metrics import (
    lag_by_xcorr,
    mac_matrix,
    nrmse,
    pair_modes,
    peak_difference,
    relative_difference,
    richardson_limit,
)

N = 400
T = np.arange(N) / N


def _signal(shift=0.0):
    return np.sin(2 * np.pi * (T - shift)) + 0.3 * np.cos(6 * np.pi * (T - shift))


@pytest.mark.parametrize("lag", [0.0, 3.0, 7.25, -11.5])
def test_lag_of_a_delayed_periodic_signal(lag):
    """A signal delayed by `lag` samples is found `lag` samples behind (sub-sample accuracy
    from the parabolic refinement: within 0.05 sample for these smooth signals)."""
    assert lag_by_xcorr(_signal(lag / N), _signal()) == pytest.approx(lag, abs=0.05)


def test_amplitude_ratio():
    """k * s against s: NRMSE = |k - 1|, peak difference = k - 1."""
    s = _signal()
    assert nrmse(1.1 * s, s) == pytest.approx(0.1, rel=1e-12)
    assert peak_difference(0.8 * s, s) == pytest.approx(-0.2, rel=1e-12)


def test_nrmse_of_a_phase_error():
    """sin shifted by a small phase d: NRMSE = 2 sin(d/2) (exact for a pure sine)."""
    d = 0.05
    s = np.sin(2 * np.pi * T)
    assert nrmse(np.sin(2 * np.pi * T - d), s) == pytest.approx(2 * np.sin(d / 2), rel=1e-9)


def test_pairing_under_swapped_and_scaled_modes():
    rng = np.random.default_rng(0)
    ref = np.linalg.qr(rng.normal(size=(20, 5)))[0]
    perm = np.array([2, 0, 4, 1, 3])
    other = ref[:, perm] * np.array([-3.0, 0.5, 2.0, -1.0, 7.0])   # any scale and sign
    found, mac = pair_modes(ref, other)
    assert np.array_equal(perm[found], np.arange(5))
    assert np.allclose(mac, 1.0)
    assert np.allclose(np.diag(mac_matrix(ref, ref)), 1.0)


def test_richardson_limit_is_exact_for_pure_fourth_order_error():
    exact, c = 10.0, 3.0
    f = lambda h: exact + c * h**4
    assert richardson_limit(f(0.2), f(0.1)) == pytest.approx(exact, rel=1e-14)
    assert relative_difference(11.0, 10.0) == pytest.approx(0.1)
