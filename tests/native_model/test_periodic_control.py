"""Periodic LQR, MPC and the periodic Kalman filter: their defining properties.

A coarse cycle (S = 48 plant subintervals, voltages held over 2: 24 controller steps) of
the paper mesh; the properties hold at any S.
"""

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.mpc import MPCPolicy, condense
from native_model.observer import ObserverPolicy, design_filter
from native_model.periodic_lqr import closed_loop_maps, monodromy_of, periodic_lqr, riccati_cycle
from native_model.periodic_plant import (
    LinearLaw,
    Measurement,
    coarsen,
    held_input_maps,
    march_held,
    midpoint_output,
    sensor_output,
)
from native_model.simulation import Propagation

S, HOLD = 48, 2


@pytest.fixture(scope="module")
def design(paper_cfg):
    model = build_model(paper_cfg, "paper")
    fine = held_input_maps(model, Propagation.of(model.cfg, S))
    c = coarsen(fine, HOLD)
    C = midpoint_output(model, S)[::HOLD]
    Q = np.einsum("kpi,kpj->kij", C, C) / 1e-6 + 1e-3 * np.eye(c.n_states)
    R = 0.1 * np.eye(3) / 500.0 ** 2
    return model, fine, c, Q, R, periodic_lqr(c.Phi, c.GD, Q, R)


def test_periodic_riccati_is_a_fixed_point_and_stabilises(design):
    """The periodic solution is mapped onto itself by one more cycle of the Riccati map
    (to the iteration's 1e-11 tolerance), and the closed-loop monodromy is stable and
    more damped than the open loop's."""
    _m, _f, c, Q, R, g = design
    P, _K = riccati_cycle(g.P[0], c.Phi, c.GD, Q, R)
    assert np.max(np.abs(P[:-1] - g.P)) < 1e-9 * np.max(np.abs(g.P))
    mu_cl = np.max(np.abs(np.linalg.eigvals(monodromy_of(closed_loop_maps(c.Phi, c.GD, g.K)))))
    mu_ol = np.max(np.abs(np.linalg.eigvals(monodromy_of(c.Phi))))
    assert mu_cl < mu_ol < 1.0
    # the fixed-point check can fail: the solution of another input weight is not a fixed point
    P2, _ = riccati_cycle(g.P[0], c.Phi, c.GD, Q, 10 * R)
    assert np.max(np.abs(P2[:-1] - g.P)) > 1e-3 * np.max(np.abs(g.P))


def test_lqr_gain_is_optimal_against_perturbed_gains(design):
    """The cost-to-go from a state under the LQR gain is ``y0' P_0 y0`` and no perturbed
    gain does better (the defining property of the optimum)."""
    _m, _f, c, Q, R, g = design
    rng = np.random.default_rng(1)
    y0 = rng.standard_normal(c.n_states) * 1e-4

    def cost(K, cycles=30):
        y, J = y0.copy(), 0.0
        for i in range(cycles * c.subintervals):
            k = i % c.subintervals
            v = -K[k] @ y
            J += y @ Q[k] @ y + v @ R @ v
            y = c.Phi[k] @ y + c.GD[k] @ v
        return J

    J0 = cost(g.K)
    assert J0 == pytest.approx(y0 @ g.P[0] @ y0, rel=1e-8)
    for _ in range(3):
        dK = rng.standard_normal(g.K.shape) * 0.02 * g.K
        assert cost(g.K + dK) > J0


def test_mpc_with_inactive_constraints_equals_lqr(design):
    """With the periodic Riccati solution as terminal cost, the first MPC input equals the
    LQR input while no constraint is active (QP solved to round-off: 1e-9 relative);
    with an active limit it differs."""
    _m, _f, c, Q, R, g = design
    phases = condense(c.Phi, c.GD, Q, R, g.P, horizon=4)
    zero_y = np.zeros((c.subintervals, c.n_states))
    zero_v = np.zeros((c.subintervals, c.n_inputs))
    rng = np.random.default_rng(2)
    y = rng.standard_normal(c.n_states) * 1e-5
    free = MPCPolicy(phases, zero_y, zero_v, None)
    for k in (0, 5, 17):
        v_lqr = -g.K[k] @ y
        v_mpc = free(k, Measurement(y, None))
        assert np.max(np.abs(v_mpc - v_lqr)) < 1e-9 * np.max(np.abs(v_lqr))
    tight = 0.5 * np.max(np.abs(-g.K[0] @ y))
    v_c = MPCPolicy(phases, zero_y, zero_v, tight)(0, Measurement(y, None))
    assert np.max(np.abs(v_c)) <= tight * (1 + 1e-9)
    assert np.max(np.abs(v_c - (-g.K[0] @ y))) > 1e-3 * tight


def test_kalman_filter_converges_to_the_true_state(design):
    """Matched model, zero sensor noise: the estimate of a plant started away from the
    filter's prior converges to the true state (error below 1e-8 of the initial error after
    60 cycles: the filter's slowest error multiplier is ~0.7 per cycle), under LQR feedback
    on the estimate; a filter whose sensor model is 5 % off does not converge (the check can
    fail)."""
    model, fine, c, Q, R, g = design
    Cs = sensor_output(model, S)[::HOLD]
    kf = design_filter(c, Cs, sensor_noise_V=0.01, disturbance_V=10.0)
    law = LinearLaw(g.K, np.zeros((c.subintervals, c.n_states)), np.zeros((c.subintervals, c.n_inputs)))
    Cs_fine = sensor_output(model, S)
    y0 = np.random.default_rng(3).standard_normal(c.n_states) * 1e-4

    def error_ratio(C_filter):
        obs = ObserverPolicy(c, C_filter, kf, law)
        run = march_held(fine, HOLD, obs, 60, y0=y0, measure=lambda k, y: Measurement(None, Cs_fine[k] @ y))
        est = np.array(obs.estimates)
        true = run.y[:-1:HOLD]
        err = np.linalg.norm(est - true, axis=1)
        return err[-1] / err[0]

    assert error_ratio(Cs) < 1e-8
    assert error_ratio(1.05 * Cs) > 1e-3
