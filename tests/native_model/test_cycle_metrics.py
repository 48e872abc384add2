"""The one cycle-metric convention (half-open last cycle) on signals with known peak and RMS."""

import numpy as np
import pytest

from native_model.cycle_metrics import AxisValues, CycleMetrics, cycle_metrics, last_cycle, peak_rms
from native_model.errors import InputError

T = 0.15  # s, any period
S = 36    # samples per cycle


def test_boundary_samples_of_a_cosine_give_its_exact_rms():
    """``A cos(2 pi t / T)`` and ``B sin(...)`` at the S + 1 boundaries of one cycle: the
    mean of S uniform samples of a sinusoid over one period is exactly ``amp^2 / 2``
    (S >= 3), so the RMS is ``A / sqrt(2)`` to round-off. The cosine's peak A sits at both
    ends; counting the end sample twice would give ``sqrt((S/2 + 1) / (S + 1)) A``, 1.3 %
    too high at S = 36, far outside the round-off tolerance."""
    A, B = 2.0e-3, 0.5e-3
    t = np.arange(S + 1) * T / S
    xy = np.stack([A * np.cos(2 * np.pi * t / T), B * np.sin(2 * np.pi * t / T)], 1)
    m = cycle_metrics(t, xy, T)
    assert isinstance(m, CycleMetrics) and m.samples == S
    assert m.rms.x == pytest.approx(A / np.sqrt(2), rel=1e-12)
    assert m.rms.y == pytest.approx(B / np.sqrt(2), rel=1e-12)
    assert m.peak.x == pytest.approx(A, rel=1e-15)
    both_ends = np.sqrt((S / 2 + 1) / (S + 1)) * A
    assert abs(both_ends / m.rms.x - 1) > 1e-2   # the convention is visible at this S
    assert m.as_dict() == {"steady_peak_m": {"x": m.peak.x, "y": m.peak.y},
                           "steady_rms_m": {"x": m.rms.x, "y": m.rms.y}}


def test_last_cycle_of_a_ramp_includes_its_start_and_excludes_its_end():
    """Over two cycles, X = t rises and Y = 2T - t falls. The last cycle
    ``T <= t < 2T`` (samples ``t_k = T + k T / S``, k = 0..S-1) has X's peak
    ``2T - T/S`` (the end sample 2T excluded) and Y's peak ``T`` (its start sample
    included); RMS from the closed-form sums ``sum k = S(S-1)/2`` and
    ``sum k^2 = (S-1)S(2S-1)/6``."""
    t = np.arange(2 * S + 1) * T / S
    m = cycle_metrics(t, np.stack([t, 2 * T - t], 1), T)
    h = T / S
    k = S
    mean_x2 = T**2 + 2 * T * h * (k - 1) / 2 + h**2 * (k - 1) * (2 * k - 1) / 6
    mean_y2 = T**2 - 2 * T * h * (k - 1) / 2 + h**2 * (k - 1) * (2 * k - 1) / 6
    assert m.samples == S
    assert m.peak.x == pytest.approx(2 * T - h, rel=1e-12)
    assert m.peak.y == pytest.approx(T, rel=1e-12)
    assert m.rms.x == pytest.approx(np.sqrt(mean_x2), rel=1e-12)
    assert m.rms.y == pytest.approx(np.sqrt(mean_y2), rel=1e-12)


def test_last_cycle_tolerates_rounded_times_and_refuses_short_runs():
    """Times that are sums of steps (not exact multiples) select the same S samples."""
    t = np.cumsum(np.full(2 * S, T / S))
    t = np.concatenate([[0.0], t])
    assert last_cycle(t, T).sum() == S
    with pytest.raises(InputError):
        last_cycle(t[: S // 2], T)
    with pytest.raises(InputError):
        peak_rms(np.zeros((4, 3)))
    assert AxisValues(1.0, 2.0).as_dict() == {"x": 1.0, "y": 2.0}
