"""The closed-loop poles reported without a full eigen-decomposition (block-triangular
structure, ``simulation.closed_loop_poles`` / ``min_uncontrolled_damping``) against the
eigenvalues of the full physical closed loop ``-A^-1 B + A^-1 D F_x``."""

import numpy as np
from scipy.optimize import linear_sum_assignment

from native_model.assembly import build_model
from native_model.simulation import Propagation, closed_loop_poles, min_uncontrolled_damping, precompute

S = 20


def test_closed_loop_poles_and_uncontrolled_damping_are_those_of_the_full_closed_loop(paper_cfg):
    """Paper mesh and controller, 20 subintervals: every reported pole (retained modes, the
    controlled ones moved) is an eigenvalue of the full closed loop at its subinterval
    (measured 8.3e-12 relative, tol 1e-9), and the smallest damping ratio of the modes left
    uncontrolled is the full spectrum's less the controller's poles, at the subintervals the
    function samples (every 10th; measured equal to 8e-16)."""
    prop = precompute(build_model(paper_cfg), Propagation.of(paper_cfg, S, control=True, path="full", scheme="paper"))
    poles = closed_loop_poles(prop)
    assert poles.shape[0] == S
    dmin = np.inf
    for k in range(S):
        full = np.linalg.eigvals(prop.plant.Ssys[k] + prop.plant.Ainv_D[k] @ prop.Fy[k])
        _, c = linear_sum_assignment(np.abs(poles[k][:, None] - full[None, :]))
        assert np.max(np.abs(poles[k] - full[c]) / np.abs(poles[k])) <= 1e-9, k
        if k % 10 == 0:
            _, cc = linear_sum_assignment(np.abs(prop.controller.closed_poles[k][:, None] - full[None, :]))
            rest = np.delete(full, cc)
            dmin = min(dmin, float(np.min(-rest.real / np.abs(rest))))
    assert abs(min_uncontrolled_damping(prop) - dmin) <= 1e-12
    # the controlled modes moved: the reported poles are not the open-loop ones
    assert np.max(np.abs(poles - prop.plant.modes.lam)) > 1e-3 * np.max(np.abs(poles))
