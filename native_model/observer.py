"""Output feedback: a periodic Kalman filter from the PVDF sensor voltages, and the loop it closes.

The design model is the held-input plant at the controller rate (one step per controller
sample, :func:`native_model.periodic_plant.coarsen`):

``y_{k+1} = A_k y_k + g_k + B_k v_k + w_k``,  ``z_k = C_k y_k + e_k``

with ``z`` the three sensor voltages at boundary k, ``e ~ N(0, sigma^2 I)`` the stated
sensor noise and ``w ~ N(0, W_k)`` a process noise that stands for model error. The filter
is the periodic steady Kalman filter (:func:`native_model.periodic_lqr.periodic_kalman`) in
its current-estimate form:

``y^_k|k = y^_k|k-1 + L_k (z_k - C_k y^_k|k-1)``,  ``v_k = law(k, y^_k|k)``,
``y^_{k+1|k} = A_k y^_k|k + g_k + B_k v_k``.

The policy sees the plant only through a :class:`Measurement` (the sensors), so the same
object runs on a finer native mesh (spillover: the plant has modes the filter lacks) and on
the Exudyn plant.
"""

from __future__ import annotations

import numpy as np

from native_model.periodic_lqr import PeriodicGain, periodic_kalman
from native_model.periodic_plant import HeldInputMaps, Measurement


def process_noise(maps: HeldInputMaps, level: float) -> np.ndarray:
    """``W_k = level^2 B_k B_k'`` (S, n, n) plus a small isotropic floor: model error that
    enters like an input disturbance of `level` volts, the floor keeping every mode
    observable-in-the-filter (relative 1e-12 of the largest entry)."""
    W = level ** 2 * np.einsum("kia,kja->kij", maps.GD, maps.GD)
    floor = 1e-12 * np.max(np.abs(W)) * np.eye(maps.n_states)
    return W + floor


def design_filter(maps: HeldInputMaps, C: np.ndarray, sensor_noise_V: float,
                  disturbance_V: float) -> PeriodicGain:
    """The periodic steady Kalman gains for the sensors `C` (S, p, n) of the design model."""
    V = sensor_noise_V ** 2 * np.eye(C.shape[1])
    return periodic_kalman(maps.Phi, C, process_noise(maps, disturbance_V), V)


class ObserverPolicy:
    """An estimated-state controller ``policy(k, measurement) -> v`` (see module docstring).

    Parameters
    ----------
    maps : HeldInputMaps
        Design model at the controller rate.
    C : numpy.ndarray
        ``(S, p, n)`` design sensor operator at the controller boundaries.
    gain : PeriodicGain
        From :func:`design_filter` (``K`` holds the measurement-update gains ``L_k``).
    law : callable
        ``law(k, y_estimate) -> v`` (any full-state policy).
    y0 : numpy.ndarray, optional
        Initial prior estimate (default zero: the paper's start is at rest).

    Attributes
    ----------
    estimates : list of numpy.ndarray
        The current estimate ``y^_k|k`` at every sample.
    """

    def __init__(self, maps: HeldInputMaps, C: np.ndarray, gain: PeriodicGain, law, y0=None):
        self.maps, self.C, self.L, self.law = maps, C, gain.K, law
        self.prior = np.zeros(maps.n_states) if y0 is None else np.asarray(y0, float).copy()
        self.estimates: list[np.ndarray] = []

    def __call__(self, k: int, meas: Measurement) -> np.ndarray:
        """The voltages of step `k` from the estimate updated with `meas`."""
        z = np.asarray(meas.sensors, float)
        est = self.prior + self.L[k] @ (z - self.C[k] @ self.prior)
        v = np.asarray(self.law(k, Measurement(est, None)), float)
        self.estimates.append(est)
        m = self.maps
        self.prior = m.Phi[k] @ est + m.gQ[k] + m.GD[k] @ v
        return v
