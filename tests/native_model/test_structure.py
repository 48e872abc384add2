"""Structured assembly: the LincombOperator form equals the direct element transform (eq. 17-18).

The oracle is the direct per-element form: local matrices at the rigid motion, multiplied by
the rotation matrices and scattered element by element (the assembly before the structured
form). The two share only the element constants, not the rotation algebra nor the scatter.
"""

import numpy as np
import pytest

from native_model.assembly import StiffnessTerm, assemble, build_model, build_structure, rotation
from native_model.element import local_matrices


def _direct(model, th1, omega, beta=0.0):
    """M, C, K, P, D_a, D_s by transforming and scattering every element (dense loops)."""
    N = model.n_dof
    n = th1.shape[0]
    M, C, K = (np.zeros((n, N + 1, N + 1)) for _ in range(3))
    P = np.zeros((n, N + 1))
    Da = np.zeros((n, N + 1, len(model.cfg.actuators)))
    Ds = np.zeros((n, len(model.cfg.sensors), N + 1))
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        fr = model.fourbar.frame(el.link, el.s0, th1, omega)
        Mb, Cb, Kb, Pb = local_matrices(const, fr.theta, fr.dtheta, fr.ddtheta, fr.ddX0, fr.ddY0)
        Cb = Cb + beta * const.K
        R = rotation(fr.theta)
        dR = rotation(fr.theta, 1) * fr.dtheta[:, None, None]
        ddR = (rotation(fr.theta, 1) * fr.ddtheta[:, None, None]
               + rotation(fr.theta, 2) * (fr.dtheta ** 2)[:, None, None])
        Rt = np.swapaxes(R, 1, 2)
        d = model.mesh.element_dofs[e]
        ix = np.ix_(d, d)
        for i in range(n):
            M[i][ix] += Rt[i] @ Mb[i] @ R[i]
            C[i][ix] += Rt[i] @ Cb[i] @ R[i] + 2 * Rt[i] @ Mb[i] @ dR[i]
            K[i][ix] += Rt[i] @ Kb[i] @ R[i] + Rt[i] @ Mb[i] @ ddR[i] + Rt[i] @ Cb[i] @ dR[i]
            P[i][d] += Rt[i] @ Pb[i]
            Da[i][np.ix_(d, model.actuator_of[e])] += Rt[i] @ const.d_a.T
            Ds[i][np.ix_(model.sensor_of[e], d)] += const.d_s @ R[i]
    return M[:, :N, :N], C[:, :N, :N], K[:, :N, :N], P[:, :N], Da[:, :N], Ds[:, :, :N]


@pytest.mark.parametrize("mesh", ["paper", 3])
def test_structured_assembly_equals_direct_transform(paper_cfg, mesh):
    """Random angles and a random speed: every array agrees to round-off (1e-12 of its scale;
    the two sum the same products in different orders); with stiffness damping ``beta K`` in
    the element's C (eq. 17) at beta = 3e-5 s and at exactly 1 s (no value but 0 is special)."""
    model = build_model(paper_cfg, mesh)
    rng = np.random.default_rng(7)
    th1 = rng.uniform(0, 2 * np.pi, 5)
    omega = rng.uniform(20, 60)
    s = assemble(model, th1, omega, damping="none")
    ref = _direct(model, th1, omega)
    for name, got, want in zip("M C K P D_a D_s".split(), (s.M, s.C, s.K, s.P, s.D_a, s.D_s), ref):
        assert np.allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max()), name
    st = model.structure
    for beta in (3e-5, 1.0):
        co = st.coefficients(st.motion(model.fourbar, th1, omega), beta)
        refb = _direct(model, th1, omega, beta)
        for name, want in (("C", refb[1]), ("K", refb[2])):
            got = st.matrix.dense(co[name])
            assert np.allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max()), (name, beta)


def test_structured_assembly_check_sees_a_wrong_term(paper_cfg):
    """The comparison fails when one term is dropped (the rotation-rate part of C)."""
    model = build_model(paper_cfg)
    th1 = np.array([0.4, 2.2])
    st = model.structure
    mo = st.motion(model.fourbar, th1, 41.7)
    co = st.coefficients(mo)
    th = np.stack([mo.links[ln].angle for ln in st.links], axis=1)
    w = np.stack([mo.links[ln].omega for ln in st.links], axis=1)
    st.blocks["M"].coefficients(co["C"], -2.0 * w, th, 0, 1)    # remove 2 R^T M R'
    C = _direct(model, th1, 41.7)[1]
    assert not np.allclose(st.matrix.dense(co["C"]), C, rtol=0, atol=1e-6 * np.abs(C).max())


def test_extra_stiffness_term_adds_rotated_element_matrices(paper_cfg):
    """A per-element term sum_e N_e R^T KG_e R (here KG_e = the element's K, N_e random per
    element and angle) adds exactly N_e times the rotated, scattered element matrices."""
    model = build_model(paper_cfg)
    rng = np.random.default_rng(3)
    th1 = rng.uniform(0, 2 * np.pi, 3)
    ne = len(model.mesh.elements)
    N_e = rng.uniform(0.5, 2.0, (3, ne))
    term = StiffnessTerm(np.stack([c.K for c in model.constants]), lambda mo: N_e)
    st = build_structure(model.mesh, model.constants, model.actuator_of, model.sensor_of,
                         len(paper_cfg.actuators), len(paper_cfg.sensors), (term,))
    K_plus = st.matrix.dense(st.coefficients(st.motion(model.fourbar, th1, 30.0))["K"])
    K0 = assemble(model, th1, 30.0, damping="none").K
    N = model.n_dof
    want = np.zeros((3, N + 1, N + 1))
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        R = rotation(model.fourbar.links(th1, 30.0)[el.link].angle)
        d = model.mesh.element_dofs[e]
        for i in range(3):
            want[i][np.ix_(d, d)] += N_e[i, e] * R[i].T @ const.K @ R[i]
    assert np.allclose(K_plus - K0, want[:, :N, :N], rtol=0, atol=1e-12 * np.abs(want).max())


def test_one_assembly_forms_the_rotation_factors_of_each_order_once(paper_cfg, monkeypatch):
    """``Structure.coefficients`` shares the rotation factors at the link angles among its
    terms (its contract, for the time steps' cost): orders 0, 1 and 2 are each formed once per
    call (counted where :func:`~native_model.lincomb.rotation_factors` computes them, i.e.
    not found in the shared ones); with the outputs' ``D_s`` (not ``stages_only``) order 0 once
    more, by :meth:`~native_model.assembly.Structure.sensor_coefficients`, which forms its own.
    The stiffness-damping terms (beta != 0) share them too. A term that forms its own factors
    counts twice (the check can fail)."""
    from native_model import assembly, lincomb

    formed = []
    plain = lincomb.rotation_factors

    def counted(theta, order, known=None):
        if known is None or order not in known:
            formed.append(order)
        return plain(theta, order, known)

    monkeypatch.setattr(lincomb, "rotation_factors", counted)
    monkeypatch.setattr(assembly, "rotation_factors", counted)
    model = build_model(paper_cfg)
    st = model.structure
    mo = st.motion(model.fourbar, np.array([0.3, 1.9, 4.4]), 41.7)
    for stages_only, want in ((True, [0, 1, 2]), (False, [0, 0, 1, 2])):
        for beta in (0.0, 3e-5):
            formed.clear()
            st.coefficients(mo, beta, stages_only=stages_only)
            assert sorted(formed) == want, (stages_only, beta)
    formed.clear()
    th = np.stack([mo.links[ln].angle for ln in st.links], axis=1)
    st.blocks["M"].coefficients(np.zeros((3, st.matrix.n_terms)), np.ones_like(th), th, 0, 1)
    assert sorted(formed) == [0, 1]
