"""Running eigenvalues at the paper's speed: native against the tangent Exudyn model.

About the rigid motion both solvers linearise the same undeformed linkage (native: KED's
M, C, K with the centrifugal, gyroscopic and rigid-motion terms; Exudyn: the Jacobians of its
absolute-coordinate equations), so their running frequencies must agree to the
discretisation error. About the steady cycle at 398 rpm Exudyn's tangent carries the
geometric stiffness of the deformation: the matched native model must follow it, KED must
not. Each check is shown to fail on a defect.
"""

import numpy as np
import pytest

from crosscheck import checks as ck
from crosscheck import tangent as tg
from native_model.parameters import config_from_dict, with_overrides

pytestmark = pytest.mark.exudyn

ANGLES = np.radians([0.0, 90.0, 180.0, 270.0])
MESH = 4


@pytest.fixture(scope="module")
def cfg398(paper_cfg):
    return with_overrides(paper_cfg, model={"damping": "stiffness"}, operation={"crank_speed_rpm": 398.0})


def test_underdamped_eigenvalues_of_a_damped_oscillator():
    """One DOF m x'' + c x' + k x = 0: lambda = -zeta w + i w sqrt(1 - zeta^2)."""
    m, k, zeta = 2.0, 800.0, 0.05
    w = np.sqrt(k / m)
    lam = tg.underdamped_eigenvalues(np.array([[m]]), np.array([[2 * zeta * w * m]]), np.array([[k]]), 1)
    assert tg.frequency_hz(lam)[0] == pytest.approx(w / (2 * np.pi), rel=1e-12)
    assert tg.damping_ratio(lam)[0] == pytest.approx(zeta, rel=1e-12)
    with pytest.raises(ValueError):
        tg.underdamped_eigenvalues(np.array([[m]]), np.array([[2 * 0.9 * w * m]]), np.array([[k]]), 1)


def test_the_tangent_about_the_rigid_motion_equals_the_ked_running_eigenvalues(cfg398, paper_cfg):
    """Native KED against Exudyn's tangent about the rigid motion at 398 rpm, modes 1-3 at 4
    angles; a 2 % stiffer Exudyn coupler fails the same check."""
    nat = tg.native_running(cfg398, MESH, ANGLES, 3, 360)
    d = tg.relative_frequency_difference(nat, tg.exudyn_rigid_running(cfg398, MESH, ANGLES, 3))
    tol = ck.RUNNING_EIGENVALUES["rigid"][0]
    assert np.max(np.abs(d)) <= tol
    data = cfg398.model_dump()
    data["links"]["coupler"]["thickness_mm"] *= 1.02 ** (1 / 3)
    stiff = tg.exudyn_rigid_running(config_from_dict(data), MESH, ANGLES, 3)
    assert np.max(np.abs(tg.relative_frequency_difference(nat, stiff))) > 10 * tol
    # damping: stiffness-proportional on both sides, the same ratios
    ex = tg.exudyn_rigid_running(cfg398, MESH, ANGLES[:1], 3)
    assert np.max(np.abs(tg.damping_ratio(nat[:1]) - tg.damping_ratio(ex))) < 2e-4


@pytest.mark.slow
def test_running_eigenvalues_about_the_steady_cycle_at_398_rpm(paper_cfg):
    """The bound at the paper's speed: the matched native model passes both checks, the
    paper's KED (none) fails the steady-cycle one (its frequencies miss the axial forces)."""
    r = tg.running_eigenvalue_comparison(paper_cfg, 398.0, np.arange(0.0, 360.0, 45.0),
                                         mesh=MESH, variants=("none", "dynamic"))
    matched = {c["name"]: c for c in ck.running_eigenvalue_checks(r, "dynamic")}
    assert all(c["passed"] for c in matched.values()), matched
    ked = {c["name"]: c for c in ck.running_eigenvalue_checks(r, "none")}
    assert not ked["running_eigenvalues_steady_cycle"]["passed"]
    # the deformation moves Exudyn's own running frequencies by more than the matched residual
    shift = np.max(np.abs(r["exudyn_steady_hz"] / r["exudyn_rigid_hz"] - 1))
    assert shift > 5 * r["steady"]["dynamic"]["rms"]
