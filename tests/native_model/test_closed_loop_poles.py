"""The closed-loop poles reported without a full eigen-decomposition (block-triangular
structure, ``simulation.closed_loop_poles`` / ``min_uncontrolled_damping``) against the
eigenvalues of the full physical closed loop ``-A^-1 B + A^-1 D F_x``."""

import numpy as np
from scipy.optimize import linear_sum_assignment

from native_model.assembly import build_model
from native_model.simulation import Propagation, closed_loop_poles, precompute

S = 20


def test_closed_loop_poles_are_those_of_the_full_closed_loop(paper_cfg):
    """Paper mesh and controller, 20 subintervals: every reported pole (retained modes, the
    controlled ones moved) is an eigenvalue of the full closed loop at its subinterval
    (measured 8.3e-12 relative, eigvals' round-off of the non-normal closed loop; tol 1e-10).
    The smallest uncontrolled damping against the same spectrum: test_modal_path.py."""
    prop = precompute(build_model(paper_cfg), Propagation.of(paper_cfg, S, control=True, path="full", scheme="paper"))
    poles = closed_loop_poles(prop)
    assert poles.shape[0] == S
    for k in range(S):
        full = np.linalg.eigvals(prop.plant.Ssys[k] + prop.plant.Ainv_D[k] @ prop.Fy[k])
        _, c = linear_sum_assignment(np.abs(poles[k][:, None] - full[None, :]))
        assert np.max(np.abs(poles[k] - full[c]) / np.abs(poles[k])) <= 1e-10, k
    # the controlled modes moved: the reported poles are not the open-loop ones
    assert np.max(np.abs(poles - prop.plant.modes.lam)) > 1e-3 * np.max(np.abs(poles))


def test_modal_closed_loop_maps_have_the_closed_loop_poles_and_project_onto_the_modes(paper_cfg):
    """The paper's modal path, closed by its controller: each subinterval's closed-loop map is
    ``exp((Lambda + Pi F) dt)``, so its eigenvalues are ``exp(p dt)`` of the closed-loop poles
    (the controller's placed poles and the other modes' open-loop ones; measured 8.3e-15
    relative, eigvals' round-off; tol 1e-13); and a physical start state equal to a retained mode's shape at
    angle 0 projects onto that mode alone (bi-orthogonality; measured 4.5e-12, tol 1e-9)."""
    prop = precompute(build_model(paper_cfg), Propagation.of(paper_cfg, S, control=True, path="modal"))
    poles = closed_loop_poles(prop)
    for k in range(S):
        mu, want = np.linalg.eigvals(prop.Phi_cl[k]), np.exp(poles[k] * prop.dt)
        _, c = linear_sum_assignment(np.abs(want[:, None] - mu[None, :]))
        assert np.max(np.abs(mu[c] - want) / np.abs(want)) <= 1e-13, k
    plant = prop.plant
    n = plant.Phi.shape[-1]
    for r in (0, 3, n - 1):
        y = plant.initial_state(plant.modes.X[0][:, r])
        np.testing.assert_allclose(y, np.eye(n)[r], rtol=0, atol=1e-9)
