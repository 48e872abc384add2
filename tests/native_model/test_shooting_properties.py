"""The periodic solve's documented contract (``simulation.krylov_periodic``): its stopping test
is the GMRES residual of ``(I - Phi) y0 = y_p`` relative to ``|y_p|`` whatever the scale of
``y_p``, the dimension it reports is the number of cycles it stepped, and a zero particular
response needs no cycle."""

import numpy as np
import pytest

from native_model.errors import NumericalError
from native_model.simulation import RITZ_RTOL, SHOOTING_RTOL, krylov_periodic


def _contraction(n=40, seed=11):
    """A non-normal Phi with known eigenvalues: a dominant complex pair 0.7 e^{+-0.9i}, two
    real ones, the rest small."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n))
    A = np.zeros((n, n))
    a, b = 0.7 * np.cos(0.9), 0.7 * np.sin(0.9)
    A[:2, :2] = [[a, -b], [b, a]]
    A[2, 2], A[3, 3] = 0.5, -0.45
    A[4:, 4:] = np.diag(0.03 * rng.standard_normal(n - 4))
    return X @ A @ np.linalg.inv(X), rng.standard_normal(n)


@pytest.mark.parametrize("scale", [1e-12, 1e-6, 1.0, 1e6, 1e18])
def test_periodic_solve_meets_its_relative_residual_and_counts_its_cycles(scale):
    """For ``y_p`` of any size: the true residual ``|(I - Phi) y0 - y_p|`` is within
    SHOOTING_RTOL of ``|y_p|`` (measured 3.1e-11 relative at all five scales, 11 cycles each;
    at 1e18 a breakdown test measured against ``|y_p|`` instead of ``|Phi v_j|`` stopped at
    the first vector with a residual of order one; the GMRES residual is the stopping test,
    up to the round-off of the recurrence: tol 2 SHOOTING_RTOL),
    the reported dimension is the number of applications of Phi (one cycle of stepping each),
    and the largest Ritz modulus is the dominant pair's 0.7 (measured 4e-12 relative; tol
    40 RITZ_RTOL: the Ritz residual test's RITZ_RTOL times the pair's eigenvalue condition
    number, 34). A space too small
    for the residual is reported at every scale."""
    Phi, yp = _contraction()
    yp = scale * yp
    calls = []

    def apply(y):
        calls.append(1)
        return Phi @ y

    y0, ritz, dim = krylov_periodic(apply, yp)
    res = np.linalg.norm(y0 - Phi @ y0 - yp) / np.linalg.norm(yp)
    assert res <= 2 * SHOOTING_RTOL, res
    assert dim == len(calls) and 0 < dim < Phi.shape[0]
    assert np.max(np.abs(ritz)) == pytest.approx(0.7, rel=40 * RITZ_RTOL)
    with pytest.raises(NumericalError, match="did not converge"):
        krylov_periodic(apply, yp, max_dim=3)


def test_zero_particular_response_needs_no_cycle():
    """``y_p = 0`` (no load): the periodic state is zero, found without stepping a cycle."""
    calls = []
    y0, ritz, dim = krylov_periodic(lambda y: calls.append(1) or y, np.zeros(12))
    assert y0.shape == (12,) and not np.any(y0)
    assert dim == 0 and not calls
    assert np.max(np.abs(ritz)) == 0.0


@pytest.mark.parametrize("contraction", [1e-8, 1e-4])
def test_periodic_solve_of_a_strongly_damped_cycle(contraction):
    """A cycle that all but erases its start state (``Phi`` scaled by 1e-8 or 1e-4: multipliers
    7e-9 or 7e-5): the periodic state still meets the relative residual and the dominant
    multiplier is the scaled 0.7 (measured 1e-16 and 3e-16 relative residual, 11 cycles; the
    modulus 4e-12 relative, tol as above; the
    Arnoldi breakdown test is relative to ``|Phi v_j|``, so a small ``|Phi v_j|`` is no
    breakdown)."""
    Phi, yp = _contraction()
    Phi = contraction * Phi
    y0, ritz, dim = krylov_periodic(lambda y: Phi @ y, yp)
    assert np.linalg.norm(y0 - Phi @ y0 - yp) <= 2 * SHOOTING_RTOL * np.linalg.norm(yp)
    assert np.max(np.abs(ritz)) == pytest.approx(0.7 * contraction, rel=40 * RITZ_RTOL)


def test_periodic_solve_may_use_its_whole_space():
    """With ``max_dim`` equal to the dimension an unlimited solve needs, the solve succeeds
    with the same periodic state (the last allowed vector is used, not refused)."""
    Phi, yp = _contraction()
    y0, _, dim = krylov_periodic(lambda y: Phi @ y, yp)
    y1, _, dim1 = krylov_periodic(lambda y: Phi @ y, yp, max_dim=dim)
    assert dim1 == dim
    np.testing.assert_array_equal(y1, y0)


def test_periodic_state_is_the_dense_solve():
    """The periodic state equals the dense solve of ``(I - Phi) y0 = y_p`` within SHOOTING_RTOL
    times the condition number of ``I - Phi`` (2.2e3 here: tol 2.2e-7 of the largest entry;
    measured 6e-12); the same comparison fails for the transposed operator (off by 2.8)."""
    Phi, yp = _contraction()
    ref = np.linalg.solve(np.eye(Phi.shape[0]) - Phi, yp)
    bound = SHOOTING_RTOL * np.linalg.cond(np.eye(Phi.shape[0]) - Phi) * np.max(np.abs(ref))
    y0, _, _ = krylov_periodic(lambda y: Phi @ y, yp)
    assert np.max(np.abs(y0 - ref)) <= bound
    wrong, _, _ = krylov_periodic(lambda y: Phi.T @ y, yp)
    assert np.max(np.abs(wrong - ref)) > 1e3 * bound
