"""Peak and RMS of a response over one crank cycle: the single definition both solvers use.

End-sample convention
---------------------
A cycle of a uniformly sampled response is the half-open window ``[t_end - T, t_end)``:
its first sample is included and its last one (the next cycle's first) is not. A periodic
series given at the ``S + 1`` boundaries of one cycle (last = first) thus contributes its
``S`` distinct samples, and the RMS is the mean over one period of uniformly spaced samples
(exact for a sinusoid of any phase when ``S >= 3``). The "last cycle" of a longer run ends at
its last sample ``t_end``. The native study, the Exudyn outputs and the cross-check all take
their steady metrics from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.errors import InputError

#: Times closer than this fraction of the period are the same instant (the sample times of
#: both solvers are sums of steps, exact to a few ulps of the period).
TIME_TOLERANCE = 1e-9


@dataclass(frozen=True)
class AxisValues:
    """One value per in-plane axis (global X and Y), SI units."""

    x: float
    y: float

    def as_dict(self) -> dict:
        """``{"x": ..., "y": ...}`` (the form of ``results.json``)."""
        return {"x": self.x, "y": self.y}


@dataclass(frozen=True)
class CycleMetrics:
    """Peak and RMS of a planar response (coupler-midpoint elastic X, Y) over one cycle.

    Attributes
    ----------
    peak : AxisValues
        ``max |x|`` and ``max |y|`` over the cycle's samples, m.
    rms : AxisValues
        ``sqrt(mean(x^2))`` and ``sqrt(mean(y^2))``, m.
    samples : int
        Number of samples the metrics are taken over (the cycle without its end sample).
    """

    peak: AxisValues
    rms: AxisValues
    samples: int

    def as_dict(self) -> dict:
        """The ``steady_peak_m`` and ``steady_rms_m`` entries of ``results.json``."""
        return {"steady_peak_m": self.peak.as_dict(), "steady_rms_m": self.rms.as_dict()}


def last_cycle(time, period: float) -> np.ndarray:
    """Mask of the samples of the last cycle of a run, ``t_end - period <= t < t_end``.

    Parameters
    ----------
    time : array_like
        ``(n,)`` increasing sample times, s; ``t_end = time[-1]``.
    period : float
        Crank period, s.

    Raises
    ------
    InputError
        If the samples span less than one period.
    """
    t = np.asarray(time, float)
    if period <= 0 or t.size < 2 or t[-1] - t[0] < period * (1 - TIME_TOLERANCE):
        raise InputError(f"a cycle of {period:g} s needs samples spanning it "
                         f"(got {t.size} samples over {t[-1] - t[0] if t.size else 0.0:g} s)")
    tol = TIME_TOLERANCE * period
    return (t >= t[-1] - period - tol) & (t < t[-1] - tol)


def peak_rms(xy) -> CycleMetrics:
    """Peak and RMS of the samples ``xy`` ``(n, 2)`` of one cycle, taken as given.

    The samples are those of :func:`last_cycle` (no end sample); use :func:`cycle_metrics`
    to select them from a longer series.
    """
    a = np.asarray(xy, float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
        raise InputError(f"peak_rms: expected (n, 2) samples, got shape {a.shape}")
    pk = np.max(np.abs(a), axis=0)
    rms = np.sqrt(np.mean(a**2, axis=0))
    return CycleMetrics(AxisValues(float(pk[0]), float(pk[1])),
                        AxisValues(float(rms[0]), float(rms[1])), int(a.shape[0]))


def cycle_metrics(time, xy, period: float) -> CycleMetrics:
    """Peak and RMS over the last cycle of a uniformly sampled series.

    Parameters
    ----------
    time : array_like
        ``(n,)`` sample times, s.
    xy : array_like
        ``(n, 2)`` samples.
    period : float
        Crank period, s.

    Returns
    -------
    CycleMetrics
        Over the samples ``t_end - period <= t < t_end`` (:func:`last_cycle`).
    """
    a = np.asarray(xy, float)
    if a.shape[:1] != np.shape(time):
        raise InputError(f"cycle_metrics: {np.shape(time)} times but samples of shape {a.shape}")
    return peak_rms(a[last_cycle(time, period)])
