"""Order of accuracy of the paper's time scheme on a manufactured solution of a time-varying
system, through the production ``precompute`` and ``march``.

The scheme freezes the system matrices over each of the S subintervals of the cycle and
propagates exactly. Frozen at the subinterval's *midpoint* (sec. 2.2) it is the exponential
midpoint rule, second order in dt = T / S; frozen anywhere else it is first order. The test
replaces the linkage's assembled system by a small one whose matrices and forcing vary with
the crank angle and whose exact solution is known, and fits the observed order.
"""

from types import SimpleNamespace

import numpy as np
import pytest

import native_model.simulation as simulation
from native_model.assembly import System

N = 3
M0 = np.array([[2.0, 0.3, 0.0], [0.3, 1.5, 0.2], [0.0, 0.2, 1.0]])
K0 = np.diag([4.0, 9.0, 16.0])  # times omega^2: natural frequencies 2-4 x the crank speed


def _exact(theta, w):
    """q*(theta) and its time derivatives (crank angle theta = w t)."""
    a, b, c = np.array([1.0, -0.5, 0.25]), np.array([0.3, 0.8, -0.6]), np.array([0.1, 0.0, 0.2])
    q = a * np.sin(theta)[:, None] + b * np.cos(2 * theta)[:, None] + c
    dq = w * (a * np.cos(theta)[:, None] - 2 * b * np.sin(2 * theta)[:, None])
    ddq = -w**2 * (a * np.sin(theta)[:, None] + 4 * b * np.cos(2 * theta)[:, None])
    return q, dq, ddq


def _manufactured_system(theta, w, shift=0.0):
    """M, C, K periodic in the crank angle and P = M q*'' + C q*' + K q*, evaluated at
    ``theta + shift`` (shift != 0: matrices taken away from where the scheme asks)."""
    th = np.atleast_1d(theta) + shift
    n = th.shape[0]
    M = M0 * (1.0 + 0.3 * np.cos(th))[:, None, None]
    K = w**2 * K0 * (1.0 + 0.4 * np.sin(th))[:, None, None]
    C = 0.05 * w * np.broadcast_to(np.eye(N), (n, N, N)) * (1.0 + 0.5 * np.cos(2 * th))[:, None, None]
    q, dq, ddq = _exact(th, w)
    P = np.einsum("nij,nj->ni", M, ddq) + np.einsum("nij,nj->ni", C, dq) + np.einsum("nij,nj->ni", K, q)
    return System(th, w, M, C, K, P, np.zeros((n, N, 1)), np.zeros((n, 1, N)), K, "none", tuple("abc"))


def _cycle_error(monkeypatch, cfg, S, shift=0.0):
    """Largest error of q over one cycle from the exact start, relative to max |q*|."""
    w = cfg.operation.crank_speed
    monkeypatch.setattr(simulation, "assemble",
                        lambda model, ang, omega, *a, **k: _manufactured_system(ang, omega, shift))
    stand_in = SimpleNamespace(cfg=cfg, n_dof=N)
    prop = simulation.precompute(stand_in, simulation.Propagation.of(cfg, S, retained=1, scheme="paper"))
    q0, dq0, _ = _exact(np.zeros(1), w)
    r = simulation.march(prop, 1, y0=np.concatenate([dq0[0], q0[0]]))
    q, _, _ = _exact(r.crank_angle, w)
    return np.max(np.abs(r.q - q)) / np.max(np.abs(q))


SUBINTERVALS = (24, 48, 96, 192)


def _order(errors):
    return -np.polyfit(np.log(SUBINTERVALS), np.log(errors), 1)[0]


def test_midpoint_frozen_scheme_is_second_order(monkeypatch, paper_cfg):
    """Measured errors 2.3e-2, 6.0e-3, 1.5e-3, 3.8e-4 (S = 24..192): fitted order 1.98.
    Asserted 2 +- 0.1, and the error at S = 192 below 5e-4."""
    err = [_cycle_error(monkeypatch, paper_cfg, S) for S in SUBINTERVALS]
    assert _order(err) == pytest.approx(2.0, abs=0.1), err
    assert err[-1] < 5e-4


def test_matrices_taken_at_the_subinterval_start_give_first_order(monkeypatch, paper_cfg):
    """The check can fail: matrices frozen at the start of each subinterval instead of its
    midpoint (a shift of -pi/S in the angle) drop the order to 1 (measured 0.99, errors
    0.29 .. 0.037)."""
    err = [_cycle_error(monkeypatch, paper_cfg, S, shift=-np.pi / S) for S in SUBINTERVALS]
    assert _order(err) == pytest.approx(1.0, abs=0.15), err


def test_an_unstable_periodic_system_is_reported(monkeypatch, paper_cfg):
    """Negative damping (C -> -C in the manufactured system) makes the cycle grow by a factor
    between 1 and 2 (largest Floquet multiplier measured 1.19): the periodic steady state does
    not exist, and steady_state says so instead of returning (I - Phi)^-1 y_p."""
    from native_model.errors import NumericalError

    def negative(ang, omega):
        s = _manufactured_system(ang, omega)
        return System(s.crank_angle, s.omega, s.M, -s.C, s.K, s.P, s.D_a, s.D_s, s.K_structural,
                      s.damping, s.dof_names)

    monkeypatch.setattr(simulation, "assemble", lambda model, ang, omega, *a, **k: negative(ang, omega))
    prop = simulation.precompute(SimpleNamespace(cfg=paper_cfg, n_dof=N),
                                 simulation.Propagation.of(paper_cfg, 96, retained=1, scheme="paper"))
    mu = np.max(np.abs(np.linalg.eigvals(prop.monodromy()[0])))
    assert 1.0 < mu < 2.0
    with pytest.raises(NumericalError, match="unstable"):
        simulation.steady_state(prop)
