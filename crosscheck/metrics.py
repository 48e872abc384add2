"""Comparison metrics of the cross-check (pure functions, tested on constructed signals).

* :func:`relative_difference` — per-mode relative frequency difference.
* :func:`mac_matrix`, :func:`pair_modes` — modal assurance criterion and the optimal
  one-to-one pairing of two mode sets by shape (not by index).
* :func:`nrmse` — RMS of the difference normalised by the RMS of the reference.
* :func:`peak_difference` — difference of the peak magnitudes, relative to the reference's.
* :func:`lag_by_xcorr` — lag of a periodic signal behind a reference (circular
  cross-correlation with parabolic refinement), in samples.
* :func:`richardson_limit` — the mesh-converged limit of a sequence under refinement
  ratio 2 with a known order.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def relative_difference(value, reference) -> np.ndarray:
    """``|value - reference| / |reference|`` elementwise."""
    v, r = np.asarray(value, float), np.asarray(reference, float)
    return np.abs(v - r) / np.abs(r)


def mac_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """MAC between the columns of `a` (n, ka) and `b` (n, kb): ``|a^H b|^2 / (|a|^2 |b|^2)``."""
    a, b = np.asarray(a), np.asarray(b)
    num = np.abs(a.conj().T @ b) ** 2
    return num / np.outer(np.sum(np.abs(a) ** 2, 0), np.sum(np.abs(b) ** 2, 0))


def pair_modes(shapes_ref: np.ndarray, shapes_other: np.ndarray):
    """Pair the modes of `shapes_other` with those of `shapes_ref` by shape.

    Returns ``(perm, mac)``: ``shapes_other[:, perm[j]]`` is the partner of reference mode j
    (optimal assignment maximising the total MAC), and ``mac[j]`` the MAC of that pair.
    """
    m = mac_matrix(shapes_ref, shapes_other)
    rows, cols = linear_sum_assignment(-m)
    perm = np.empty(m.shape[0], int)
    perm[rows] = cols
    return perm, m[np.arange(m.shape[0]), perm]


def nrmse(signal, reference) -> float:
    """``rms(signal - reference) / rms(reference)`` over all samples (and channels)."""
    s, r = np.asarray(signal, float), np.asarray(reference, float)
    return float(np.sqrt(np.mean((s - r) ** 2)) / np.sqrt(np.mean(r**2)))


def peak_difference(signal, reference) -> float:
    """``(max|signal| - max|reference|) / max|reference|``."""
    s, r = np.max(np.abs(signal)), np.max(np.abs(reference))
    return float((s - r) / r)


def lag_by_xcorr(signal, reference) -> float:
    """Lag (samples) of a periodic `signal` behind `reference`, one period sampled uniformly.

    Positive when `signal` is `reference` delayed. Circular cross-correlation by FFT, the
    peak refined by a parabola through its neighbours (sub-sample resolution).
    """
    s = np.asarray(signal, float) - np.mean(signal)
    r = np.asarray(reference, float) - np.mean(reference)
    n = len(r)
    c = np.fft.irfft(np.fft.rfft(s) * np.conj(np.fft.rfft(r)), n)
    k = int(np.argmax(c))
    y0, y1, y2 = c[(k - 1) % n], c[k], c[(k + 1) % n]
    den = y0 - 2 * y1 + y2
    frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    lag = k + frac
    return float(lag - n if lag > n / 2 else lag)


def richardson_limit(coarse, fine, order: float = 4.0):
    """Limit of a sequence with error ~ h^order from two meshes with ratio 2."""
    c, f = np.asarray(coarse, float), np.asarray(fine, float)
    return f + (f - c) / (2.0**order - 1.0)
