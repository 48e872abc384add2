"""The model's output operators (``model.outputs``): the coupler midpoint and the sensor voltages.

External truths: the element's own shape functions (linear axial, cubic Hermite transverse)
written out here at the station ``s = L/2`` of the coupler, a rigid motion of the coupler
whose midpoint displacement is known in closed form, and ``D_s`` of the assembled system
(eq. 19). Each check has a twin with a deliberate defect (another station, another link, the
rotation transposed, another angle) that it catches.
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import assemble, build_model
from native_model.output_operators import PointDisplacement
from native_model.parameters import with_overrides

ANGLES = np.array([0.0, 0.7, 2.1, 3.9, 5.5])


@pytest.fixture(scope="module", params=["paper", 3])
def model(request, paper_cfg):
    """The paper mesh (the midpoint is node coupler.n2) and 3 elements per link with the patch
    ends as nodes (the midpoint halfway inside an element: every shape function enters)."""
    return build_model(paper_cfg, request.param)


def _coupler_midpoint_by_shape_functions(model, q, crank_angle, transpose=False):
    """(X, Y) of the coupler point at L/2 from the nodal values of the element holding it,
    written out: nodal (X, Y, phi) rotated into the element frame by the coupler angle
    (``u = c X + s Y``, ``v = -s X + c Y``), ``U = (1 - xi) u1 + xi u2``, ``V`` by the Hermite
    functions on ``v1, phi1, v2, phi2``, and rotated back. `transpose`: the rotation's
    transpose (the defect)."""
    L = model.cfg.links.coupler.length
    st = model.mesh.stations["coupler"]
    k = int(np.searchsorted(st, 0.5 * L, side="right")) - 1
    k = min(k, len(st) - 2)
    le = st[k + 1] - st[k]
    xi = (0.5 * L - st[k]) / le
    qq = np.append(q, 0.0)                                    # the constrained DOF's slot is zero
    (X1, Y1, p1), (X2, Y2, p2) = (qq[list(model.mesh.node_dofs[("coupler", j)])] for j in (k, k + 1))
    th = model.fourbar.links(np.array([crank_angle]), 0.0)["coupler"].angle[0]
    c, s = np.cos(th), (-1.0 if transpose else 1.0) * np.sin(th)
    u1, v1, u2, v2 = c * X1 + s * Y1, -s * X1 + c * Y1, c * X2 + s * Y2, -s * X2 + c * Y2
    U = (1 - xi) * u1 + xi * u2
    V = ((1 - 3 * xi**2 + 2 * xi**3) * v1 + le * (xi - 2 * xi**2 + xi**3) * p1
         + (3 * xi**2 - 2 * xi**3) * v2 + le * (xi**3 - xi**2) * p2)
    return np.array([c * U - s * V, s * U + c * V])


def test_coupler_midpoint_operator_is_the_coupler_element_interpolated_at_half_its_length(model):
    """``model.outputs.coupler_midpoint.at(angles) @ q`` is the coupler element's interpolation
    at ``s = L/2`` of random nodal values, at five crank angles (measured <= 2e-16 of the
    largest value: round-off; tol 1e-13). Defects: the station at 0.45 L and the follower's
    midpoint miss it by more than 1 % of the largest value, and so does the rotation
    transposed where the midpoint is inside an element (at a node, the paper mesh's, the
    rotations into and out of the element frame cancel)."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=(len(ANGLES), model.n_dof))
    op = model.outputs.coupler_midpoint
    got = np.einsum("nij,nj->ni", op.at(ANGLES), q)
    want = np.array([_coupler_midpoint_by_shape_functions(model, qk, a) for qk, a in zip(q, ANGLES)])
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(op.displacement(q, ANGLES), want, rtol=0, atol=1e-13 * scale)
    transposed = np.array([_coupler_midpoint_by_shape_functions(model, qk, a, transpose=True)
                           for qk, a in zip(q, ANGLES)])
    at_node = 0.5 * model.cfg.links.coupler.length in model.mesh.stations["coupler"]
    assert at_node == (model.mesh.spec == "paper")
    assert at_node or np.abs(got - transposed).max() > 1e-2 * scale
    L = model.cfg.links.coupler.length
    for wrong in (PointDisplacement(model.mesh, model.fourbar, "coupler", 0.45 * L),
                  PointDisplacement(model.mesh, model.fourbar, "follower", 0.5 * model.cfg.links.follower.length)):
        assert np.abs(np.einsum("nij,nj->ni", wrong.at(ANGLES), q) - want).max() > 1e-2 * scale


def test_coupler_midpoint_of_a_rigid_motion_of_the_coupler(model):
    """Nodal values of a rigid motion of the coupler, a translation ``(a, b)`` plus a small
    rotation ``eps`` about A (station s: ``X = a - eps s sin th2``, ``Y = b + eps s cos th2``,
    ``phi = eps``), a field the elements reproduce exactly: the midpoint moves by
    ``(a - eps L/2 sin th2, b + eps L/2 cos th2)`` (measured <= 1e-17 m against 1e-4 m:
    round-off; tol 1e-13 of it). The operator at 0.45 L or on the follower misses it by
    more than 1 % of it."""
    L = model.cfg.links.coupler.length
    a, b, eps = 3e-5, -7e-5, 4e-4
    op = model.outputs.coupler_midpoint
    wrong = (PointDisplacement(model.mesh, model.fourbar, "coupler", 0.45 * L),
             PointDisplacement(model.mesh, model.fourbar, "follower", 0.5 * model.cfg.links.follower.length))
    for th1 in ANGLES:
        th2 = model.fourbar.links(np.array([th1]), 0.0)["coupler"].angle[0]
        q = np.zeros(model.n_dof + 1)
        for j, s in enumerate(model.mesh.stations["coupler"]):
            q[list(model.mesh.node_dofs[("coupler", j)])] = [a - eps * s * np.sin(th2), b + eps * s * np.cos(th2), eps]
        q = q[:-1]
        want = np.array([a - eps * 0.5 * L * np.sin(th2), b + eps * 0.5 * L * np.cos(th2)])
        got = op.at([th1])[0] @ q
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())
        for w in wrong:
            assert np.abs(w.at([th1])[0] @ q - want).max() > 1e-2 * np.abs(want).max()


def test_sensor_operator_is_the_assembled_sensor_matrix(model, paper_cfg):
    """``model.outputs.sensor_voltages.at(angles)`` is ``D_s`` of the assembled system at any
    crank speed and damping (bitwise: ``D_s`` has the link angles only) and ``D_s q`` the
    voltages of q. Defect: the sensors' rows in another order (each voltage read from the
    next sensor) miss ``D_s q`` by more than 10 % of its largest value. (The operator one
    degree late would not do: on the paper mesh ``d_s`` acts on the rotation DOF only, which
    the link rotation leaves unchanged.)"""
    op = model.outputs.sensor_voltages
    Ds = op.at(ANGLES)
    w = paper_cfg.operation.crank_speed
    for speed, damping in ((w, "modal"), (3.0 * w, "stiffness"), (0.0, "none")):
        assert np.array_equal(Ds, assemble(model, ANGLES, speed, damping, paper_cfg.model.damping_ratio).D_s)
    q = np.random.default_rng(8).normal(size=(len(ANGLES), model.n_dof))
    v = np.einsum("nij,nj->ni", assemble(model, ANGLES, w, damping="modal", ratio=paper_cfg.model.damping_ratio).D_s, q)
    assert np.array_equal(np.einsum("nij,nj->ni", Ds, q), v)
    shifted = np.einsum("nij,nj->ni", np.roll(Ds, 1, axis=1), q)
    assert np.abs(shifted - v).max() > 0.1 * np.abs(v).max()


def test_operators_are_sampled_once_and_belong_to_their_model(paper_cfg, with_constants):
    """``sampled(per)`` is formed once (the same array again) and is ``at`` of the cycle's
    ``per`` angles, bitwise. The operators do not depend on a propagation setting: models of
    configurations with another crank speed, damping model and ratio and controller give
    them bitwise. A model derived with other element constants (the sensors' ``d_s`` doubled)
    gets its own operators: its voltages double, the original's do not (the check can fail)."""
    m = build_model(paper_cfg)
    for op in (m.outputs.coupler_midpoint, m.outputs.sensor_voltages):
        first = op.sampled(12)
        assert op.sampled(12) is first
        assert np.array_equal(first, op.at(np.arange(12) * 2 * np.pi / 12))
    other = build_model(with_overrides(paper_cfg, operation={"crank_speed_rpm": 123.0},
                                       model={"damping": "stiffness", "damping_ratio": 0.05},
                                       control={"target_damping_ratio": 0.3}))
    assert np.array_equal(other.outputs.coupler_midpoint.sampled(12), m.outputs.coupler_midpoint.sampled(12))
    assert np.array_equal(other.outputs.sensor_voltages.sampled(12), m.outputs.sensor_voltages.sampled(12))
    doubled = with_constants(m, [replace(c, d_s=2.0 * c.d_s) for c in m.constants])
    Ds, D2 = m.outputs.sensor_voltages.at(ANGLES), doubled.outputs.sensor_voltages.at(ANGLES)
    np.testing.assert_allclose(D2, 2.0 * Ds, rtol=1e-15, atol=0)
    assert np.abs(D2 - Ds).max() > 0.5 * np.abs(Ds).max()
    assert np.array_equal(doubled.outputs.coupler_midpoint.at(ANGLES), m.outputs.coupler_midpoint.at(ANGLES))
