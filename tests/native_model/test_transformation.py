"""Element frame to fixed frame (eq. 16-18) on the real linkage kinematics, against truths that
use neither the element energies nor the transformation formulas.

* Point masses carried by massless, stiffless elements on the crank, coupler and follower
  (every element of the paper mesh, at its own station): in the fixed frame Newton's law
  ``m q'' = -m a`` must come out, ``a`` the absolute acceleration of the material point
  (second difference in time of its rigid position), with no elastic coupling (C = K = 0).
* The transport terms of eq. (17): for any smooth fixed-frame motion ``q(t)`` the
  element-frame displacement is ``delta(t) = R(t) q(t)`` (R the physical rotation into the
  link's axes), and the fixed-frame element equation must be the element-frame one,
  ``R^T (Mbar delta'' + Cbar delta' + Kbar delta)``, with ``delta'``, ``delta''`` taken by finite
  differences in time of the rotated motion. This is the check that catches a sign flipped in
  ``2 R^T Mbar R'`` or ``R^T Mbar R''``.

Both go through the production path (``build_model``, the structure of ``build_structure``,
``assemble``).
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import assemble, build_model
from native_model.element import EndMasses, Segment, element_constants, local_matrices

ANGLES = np.radians([17.0, 95.0, 203.0, 311.0])

#: Five-point central differences in time.
D1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
D2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0


@pytest.fixture(scope="module")
def model(paper_cfg):
    return build_model(paper_cfg)


def _axes(theta):
    """Unit vectors of a link's axes (n, 2): along the link and its left normal."""
    return (np.stack([np.cos(theta), np.sin(theta)], -1),
            np.stack([-np.sin(theta), np.cos(theta)], -1))


def _to_element_frame(theta, q):
    """delta of the element from fixed-frame nodal values q (n, 6): translations resolved in
    the link's axes, rotations unchanged (eq. 16 written from its meaning)."""
    e, n = _axes(theta)
    d = np.empty_like(q)
    for o in (0, 3):
        d[:, o] = np.einsum("nc,nc->n", q[:, o:o + 2], e)
        d[:, o + 1] = np.einsum("nc,nc->n", q[:, o:o + 2], n)
        d[:, o + 2] = q[:, o + 2]
    return d


def _point_acceleration(fourbar, link, s, crank_angle, omega, h):
    """Absolute acceleration of the rigid point at station s: second difference in time of
    its position (the crank turns at constant speed: crank angle = omega t)."""
    pos = np.stack([fourbar.point(link, s, crank_angle + k * omega * h, omega).position
                    for k in (-2, -1, 0, 1, 2)])
    return np.einsum("k,knc->nc", D2, pos) / h**2


def _scatter(model, per_element):
    """Sum element vectors (n, 6) into global ones (n, N) by the mesh's DOF map (ground
    slot dropped): the test's own scatter."""
    n = next(iter(per_element.values())).shape[0]
    out = np.zeros((n, model.n_dof + 1))
    for e, v in per_element.items():
        np.add.at(out, (slice(None), model.mesh.element_dofs[e]), v)
    return out[:, :-1]


def _point_mass_model(model, rng, with_constants, unit=False):
    """The paper mesh with every element replaced by a massless, stiffless one carrying
    random point masses and rotary inertias at its two nodes (or 1 kg and 1 kg m^2 each)."""
    masses = [EndMasses(1.0, 1.0, 1.0, 1.0) if unit else
              EndMasses(*rng.uniform(0.5, 1.5, 2), *rng.uniform(0.01, 0.1, 2))
              for _ in model.mesh.elements]
    consts = []
    for el, m, c in zip(model.mesh.elements, masses, model.constants):
        pm = element_constants(el.length, [Segment(0.0, el.length, 0.0, 0.0, 0.0, 0.0)], m)
        consts.append(replace(pm, d_a=0.0 * c.d_a, d_s=0.0 * c.d_s, G_a=0.0 * c.G_a))
    return with_constants(model, consts), masses


@pytest.mark.parametrize("unit", [False, True], ids=["random", "unit"])
def test_point_masses_on_the_linkage_obey_newton_in_the_fixed_frame(model, paper_cfg, with_constants, unit):
    """M = diag(sum m, sum m, sum I), C = K = 0 and P = -sum m a at every node, a the
    absolute acceleration of the node from differences in time of its rigid position (each
    element carries its own masses; joints A and B collect those of both links). Random
    masses, and unit ones (element-frame entries of exactly +-1 must be assembled like any
    other value).

    Tolerance: the second difference with h = T/2000 has truncation error
    (omega h)^4 |a| / 90 ~ 1e-12 relative and round-off ~ 5 eps |x| / (omega h)^2 |a| ~ 1e-10
    (|x| / |a| ~ 1 / omega^2); measured 1.6e-10 relative to the largest load, C 1.4e-14,
    K 9e-13 (round-off of terms ~40 and ~2e3). A transport term with the wrong sign leaves
    an O(1) residual (C, K no longer vanish)."""
    w = paper_cfg.operation.crank_speed
    pm, masses = _point_mass_model(model, np.random.default_rng(7), with_constants, unit)
    sys_ = assemble(pm, ANGLES, w, damping="none")
    h = paper_cfg.operation.period / 2000
    n = len(ANGLES)
    mass, load = {}, {}
    for e, (el, m) in enumerate(zip(model.mesh.elements, masses)):
        a0 = _point_acceleration(model.fourbar, el.link, el.s0, ANGLES, w, h)
        a1 = _point_acceleration(model.fourbar, el.link, el.s1, ANGLES, w, h)
        alpha = model.fourbar.links(ANGLES, w)[el.link].alpha
        mass[e] = np.tile([m.m_left, m.m_left, m.I_left, m.m_right, m.m_right, m.I_right], (n, 1))
        load[e] = -np.column_stack([m.m_left * a0, m.I_left * alpha, m.m_right * a1, m.I_right * alpha])
    want_M = np.stack([np.diag(d) for d in _scatter(model, mass)])
    np.testing.assert_allclose(sys_.M, want_M, rtol=0, atol=1e-14)
    # rates omega ~ 42 rad/s: C ~ m omega ~ 40, K ~ m omega^2 ~ 2e3 term by term
    np.testing.assert_allclose(sys_.C, 0.0, atol=1e-12)
    np.testing.assert_allclose(sys_.K, 0.0, atol=1e-10)
    want_P = _scatter(model, load)
    np.testing.assert_allclose(sys_.P, want_P, rtol=0, atol=1e-9 * np.abs(want_P).max())


def _motion(t, coeffs):
    """A smooth fixed-frame motion q(t) (n, N) and its exact time derivatives."""
    q0, q1, q2, nu = coeffs
    s, c = np.sin(nu * t)[:, None], np.cos(nu * t)[:, None]
    q = q0 + q1 * s + q2 * c
    dq = nu * (q1 * c - q2 * s)
    ddq = -nu**2 * (q1 * s + q2 * c)
    return q, dq, ddq


def _transport_residual(model, w):
    """Largest |fixed-frame transport terms - R^T (element-frame terms)| relative to the
    largest inertia term, over four crank angles (see the test below)."""
    rng = np.random.default_rng(11)
    N, h = model.n_dof, 2e-5
    coeffs = (rng.normal(size=N) * 1e-3, rng.normal(size=N) * 1e-3, rng.normal(size=N) * 1e-3, 300.0)
    t0 = ANGLES / w
    ground = np.zeros((len(ANGLES), 1))
    local = {}
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        dofs = model.mesh.element_dofs[e]
        deltas = []
        for k in (-2, -1, 0, 1, 2):
            t = t0 + k * h
            theta = model.fourbar.links(w * t, w)[el.link].angle
            qe = np.concatenate([_motion(t, coeffs)[0], ground], axis=1)[:, dofs]
            deltas.append(_to_element_frame(theta, qe))
        deltas = np.stack(deltas)
        d1 = np.einsum("k,kni->ni", D1, deltas) / h
        d2 = np.einsum("k,kni->ni", D2, deltas) / h**2
        fr = model.fourbar.frame(el.link, el.s0, ANGLES, w)
        Mb, Cb, Kb, _ = local_matrices(const, fr.theta, fr.dtheta, fr.ddtheta, fr.ddX0, fr.ddY0)
        f = (np.einsum("nij,nj->ni", Mb, d2) + np.einsum("nij,nj->ni", Cb, d1)
             + np.einsum("nij,nj->ni", Kb - const.K, deltas[2]))
        e_ax, n_ax = _axes(fr.theta)
        back = np.empty_like(f)  # R^T of the element-frame force: translations to fixed axes
        for o in (0, 3):
            back[:, o:o + 2] = f[:, o, None] * e_ax + f[:, o + 1, None] * n_ax
            back[:, o + 2] = f[:, o + 2]
        local[e] = back
    want = _scatter(model, local)
    sys_ = assemble(model, ANGLES, w, damping="none")
    q, dq, ddq = _motion(t0, coeffs)
    inertia = np.einsum("nij,nj->ni", sys_.M, ddq)
    got = inertia + np.einsum("nij,nj->ni", sys_.C, dq) + np.einsum("nij,nj->ni", sys_.K - sys_.K_structural, q)
    return np.abs(got - want).max() / np.abs(inertia).max()


def test_transport_terms_by_differences_in_time(model, paper_cfg):
    """``M q'' + C q' + (K - K_s) q = sum_e scatter R^T (Mbar delta'' + Cbar delta' +
    (Kbar - K) delta)`` with ``delta = R q^e`` differentiated numerically in time, every
    element of the paper mesh (patches and joint masses included), four crank angles.

    The structural stiffness (``K_s = sum R^T K R``, which transports nothing) is taken out of
    both sides: it is ~1e7 times larger than the transport terms and would hide them.
    Step h = 2e-5 s with nu = 300 rad/s: truncation (nu h)^4 / 90 ~ 1e-12, round-off
    eps / (nu h)^2 ~ 6e-12, times the ~30 spread of the mass entries; measured 1.3e-10
    relative to the largest inertia term. Tolerance 1e-9; the smallest transport term that a
    flipped sign changes (R^T Mbar R'' q, ~omega^2 M q) is ~2 % of the scale.
    """
    assert _transport_residual(model, paper_cfg.operation.crank_speed) <= 1e-9


def test_transport_check_fails_for_a_flipped_transport_sign(model, paper_cfg, monkeypatch):
    """The check above can fail: with every ``R^T A R''`` term (the ``dtheta^2`` part of
    ``R^T Mbar R''``) given the wrong sign in the production structure, the transport
    residual is 1.4e-2, far above 1e-9."""
    import native_model.lincomb as lincomb

    real = lincomb.RotatedBlock.coefficients

    def flipped(self, out, scalar, theta, a=0, b=0, **kw):
        return real(self, out, -scalar if b == 2 else scalar, theta, a, b, **kw)

    monkeypatch.setattr(lincomb.RotatedBlock, "coefficients", flipped)
    assert _transport_residual(model, paper_cfg.operation.crank_speed) > 1e-3
