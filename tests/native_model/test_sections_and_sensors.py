"""Section properties and sensor output of the assembled linkage against closed forms.

Displacement fields that cubic Hermite elements represent exactly are put on one link of the
paper mesh (the other links' elements emptied, so that the joints they share carry no
energy); the production assembly (``build_model``, ``assemble``) must return

* strain energy ``q^T K q = int EA eps^2 + int EI kappa^2 ds`` with ``EA``, ``EI`` from the
  section formulas (rectangle ``b t^3 / 12``; layer pair ``2 b (y2^3 - y1^3) / 3``) and, for the
  sensor layers, the modulus raised by the eq. (4c) term ``e31^2 / (xi33 - d31^2 E)``;
* kinetic energy of a rigid rotation about the link's first node,
  ``int (rhoA s^2 + rhoI) ds + m_end L^2``, which depends on where each patch sits;
* sensor voltages of a constant-curvature arc, ``v_s = -e31 h y_m kappa / xi'`` (the patch
  reads ``phi(x2) - phi(x1) = kappa L_s``; ``y_m`` the mid-plane distance of the upper layer).

All integrals below are exact (piecewise polynomials), so only round-off separates the sides.
"""

from dataclasses import replace

import numpy as np
import pytest

from native_model.assembly import assemble, build_model
from native_model.mesh import build_mesh
from native_model.parameters import with_overrides

LINKS = ("crank", "coupler", "follower")


def _raw_pair_modulus(cfg, patch):
    """Stiffness modulus of a layer pair from the material data: the modulus convention of the
    run, plus e31^2 / xi' for sensors when eq. (4c) is switched on (e31 = d31 E, the uniaxial E,
    and xi' = eps_r eps_0 - d31^2 E)."""
    mat = cfg.materials.actuator if patch.kind == "actuator" else cfg.materials.sensor
    E = cfg.modulus(mat)
    if patch.kind == "sensor" and cfg.model.sensor_stiffening:
        e31 = mat.d31_m_V * mat.youngs_modulus_Pa
        xi = mat.relative_permittivity * cfg.materials.vacuum_permittivity_F_m - mat.d31_m_V**2 * mat.youngs_modulus_Pa
        E = E + e31**2 / xi
    return E, mat.density_kg_m3


def _sections(cfg, link):
    """[(x1, x2, rhoA, rhoI, EA, EI)] of the bare link and of every patch on it, from the
    rectangle and layer-pair formulas."""
    lk, m = cfg.links[link], cfg.materials.link
    b, t = lk.width, lk.thickness
    rot = 1.0 if cfg.model.rotary_inertia else 0.0
    E = cfg.modulus(m)
    out = [(0.0, lk.length, m.density_kg_m3 * b * t, rot * m.density_kg_m3 * b * t**3 / 12,
            E * b * t, E * b * t**3 / 12)]
    for p in cfg.patches_on(link):
        y1, y2 = t / 2, t / 2 + p.layer_thickness
        A, I = 2 * p.width * p.layer_thickness, 2 * p.width * (y2**3 - y1**3) / 3
        Ep, rho = _raw_pair_modulus(cfg, p)
        out.append((p.start, p.end, rho * A, rot * rho * I, Ep * A, Ep * I))
    return out


def _int_poly(coeffs, x1, x2):
    """Exact integral of the polynomial sum c_k s^k over [x1, x2]."""
    return sum(c * (x2 ** (k + 1) - x1 ** (k + 1)) / (k + 1) for k, c in enumerate(coeffs))


def _global_values(model, link, theta, field):
    """Fixed-frame nodal vector q (n, N) of a local field ``field(s) -> (u, v, phi)`` given
    along the axes of `link` (other links' own nodes zero)."""
    c, s = np.cos(theta), np.sin(theta)
    q = np.zeros((len(theta), model.n_dof + 1))
    for e, el in enumerate(model.mesh.elements):
        if el.link != link:
            continue
        qe = np.empty((len(theta), 6))
        for o, st in ((0, el.s0), (3, el.s1)):
            u, v, phi = field(st)
            qe[:, o], qe[:, o + 1], qe[:, o + 2] = c * u - s * v, s * u + c * v, phi
        q[:, model.mesh.element_dofs[e]] = qe
    return q[:, :-1]


def _only(model, link, with_constants):
    """The model with every element off `link` emptied (zero constants)."""
    zero = lambda c: replace(c, **{k: 0.0 * getattr(c, k) for k in (
        "M", "M_spin", "G", "K", "P_x", "P_y", "P_cf", "P_tan", "d_a", "d_s", "G_a")})
    return with_constants(model, [c if el.link == link else zero(c)
                                  for el, c in zip(model.mesh.elements, model.constants)])


def _quadratic_form(B, q):
    """``q^T B q`` per angle and its round-off scale ``eps |q|^T |B| |q|``."""
    val = np.einsum("ni,nij,nj->n", q, B, q)
    return val, np.finfo(float).eps * np.einsum("ni,nij,nj->n", np.abs(q), np.abs(B), np.abs(q))


def _link_system(cfg, link, ang, with_constants):
    """Model (no supports: the clamp at O would hold the crank's rotation there), the system
    with only `link`'s elements, and the link angle."""
    model = build_model(cfg, build_mesh(cfg, "paper", supports=False))
    sys_ = assemble(_only(model, link, with_constants), ang, cfg.operation.crank_speed, damping="none")
    return model, sys_, model.fourbar.links(ang, 0.0)[link].angle


def _bending_field(s, a=0.3, b=2.0, eps=1e-4):
    return eps * s, a * s**2 / 2 + b * s**3 / 6, a * s + b * s**2 / 2


@pytest.fixture(scope="module", params=[True, False], ids=["stiffening", "no_stiffening"])
def cfg(request, paper_cfg):
    return with_overrides(paper_cfg, model={"sensor_stiffening": request.param})


ANG = np.radians([33.0, 250.0])


@pytest.mark.parametrize("link", LINKS)
def test_bending_and_axial_energy_of_exact_fields(cfg, link, with_constants):
    """Linearly varying curvature kappa = a + b s (v = a s^2/2 + b s^3/6, phi = v') and uniform
    stretch u = eps s: ``q^T K_s q = int EI kappa^2 + int EA eps^2``.

    The quadratic form cancels large terms (axial entries EA/h ~ 1e9 N/m against a bending
    energy ~1 J): its round-off bound is ``eps |q|^T |K| |q|`` (3.6e-11 relative on coupler
    and follower), measured error 4.5e-12 relative; asserted within the bound. The eq. (4c)
    term alone is 5.8e-6 of the coupler's energy (0.47 % of a pair that carries ~1 % of the
    bending stiffness over 13 % of the length), 1.6e5 times the bound (test below)."""
    model, sys_, theta = _link_system(cfg, link, ANG, with_constants)
    got, roundoff = _quadratic_form(sys_.K_structural, _global_values(model, link, theta, _bending_field))
    want = _strain_energy(cfg, link)
    assert np.all(np.abs(got - want) <= roundoff), (got - want) / want


def _strain_energy(cfg, link, a=0.3, b=2.0, eps=1e-4):
    return sum(EI * _int_poly([a * a, 2 * a * b, b * b], x1, x2) + EA * eps**2 * (x2 - x1)
               for x1, x2, _, _, EA, EI in _sections(cfg, link))


@pytest.mark.parametrize("link", LINKS)
def test_kinetic_energy_of_a_rigid_rotation(cfg, link, with_constants):
    """Unit angular velocity about the link's first node (u' = 0, v' = s, phi' = 1):
    ``qdot^T M qdot = int (rhoA s^2 + rhoI) ds + m_end L^2`` (m_end the joint mass the link's
    last element carries: A on the crank, B on the coupler). Tolerance 1e-12: a sum of
    positive terms, rounding only (measured < 1e-15)."""
    model, sys_, theta = _link_system(cfg, link, ANG, with_constants)
    L = cfg.links[link].length
    got, _ = _quadratic_form(sys_.M, _global_values(model, link, theta, lambda s: (0.0, s, 1.0)))
    m_end = {"crank": cfg.joint_masses.A_kg, "coupler": cfg.joint_masses.B_kg, "follower": 0.0}[link]
    want = sum(rhoA * _int_poly([0, 0, 1], x1, x2) + rhoI * (x2 - x1)
               for x1, x2, rhoA, rhoI, _, _ in _sections(cfg, link)) + m_end * L**2
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_energy_check_sees_a_missing_eq_4c_term(paper_cfg, with_constants):
    """The check can fail: the linkage built without the eq. (4c) term (e31^2 / xi' =
    8.5e6 Pa on E_eff = 1.8e9 Pa, +0.47 %) against the section formulas with it misses by
    more than 1000 times the bound of the check above."""
    off = with_overrides(paper_cfg, model={"sensor_stiffening": False})
    model, sys_, theta = _link_system(off, "coupler", ANG, with_constants)
    got, roundoff = _quadratic_form(sys_.K_structural, _global_values(model, "coupler", theta, _bending_field))
    assert np.all(np.abs(got - _strain_energy(paper_cfg, "coupler")) > 1000 * roundoff)


@pytest.mark.parametrize("link", LINKS)
def test_sensor_voltage_of_a_constant_curvature_arc(paper_cfg, link):
    """v = kappa s^2 / 2, phi = kappa s on the link (any crank angle, through ``assemble``):
    its sensor reads ``-e31 h y_m kappa / xi'``, whatever its length and station (the
    cubic elements interpolate the arc exactly). Measured 1e-16 relative; tolerance 1e-12."""
    model = build_model(paper_cfg)
    ang = np.radians([61.0, 173.0])
    sys_ = assemble(model, ang, paper_cfg.operation.crank_speed, damping="none")
    theta = model.fourbar.links(ang, 0.0)[link].angle
    kappa = 0.05
    q = _global_values(model, link, theta, lambda s: (0.0, kappa * s**2 / 2, kappa * s))
    vs = np.einsum("nij,nj->ni", sys_.D_s, q)
    mat = paper_cfg.materials.sensor
    e31 = mat.d31_m_V * mat.youngs_modulus_Pa
    xi = mat.relative_permittivity * paper_cfg.materials.vacuum_permittivity_F_m - mat.d31_m_V**2 * mat.youngs_modulus_Pa
    for i, p in enumerate(paper_cfg.sensors):
        if p.link != link:
            np.testing.assert_array_equal(vs[:, i], 0.0)  # other links carry no strain
            continue
        ym = paper_cfg.links[link].thickness / 2 + p.layer_thickness / 2
        np.testing.assert_allclose(vs[:, i], -e31 * p.layer_thickness * ym * kappa / xi, rtol=1e-12)


@pytest.mark.parametrize("kind", ["sensor", "actuator"])
def test_each_coupling_is_local_to_its_own_patches(paper_cfg, kind):
    """A patch's electromechanical coupling (``d_a`` of an actuator, ``d_s`` of a sensor) is an
    integral over its own layers only: removing every patch of one kind (the paper mesh keeps
    its nodes) leaves the other kind's coupling matrix unchanged at every angle and speed, and
    the removed kind has no channels. A linkage without sensors (or actuators) is valid input."""
    full = build_model(paper_cfg)
    cut_cfg = with_overrides(paper_cfg, patches=[p.model_dump() for p in paper_cfg.patches if p.kind != kind])
    cut = build_model(cut_cfg)
    assert cut.n_dof == full.n_dof
    angles, w = np.radians([0.0, 97.0, 211.0]), paper_cfg.operation.crank_speed
    damping = (paper_cfg.model.damping, paper_cfg.model.damping_ratio)
    a, b = assemble(full, angles, w, *damping), assemble(cut, angles, w, *damping)
    kept, removed = ("D_a", "D_s") if kind == "sensor" else ("D_s", "D_a")
    # the same element vectors rotated and summed: measured identical; 1e-13 allows reordering
    np.testing.assert_allclose(getattr(b, kept), getattr(a, kept), rtol=0,
                               atol=1e-13 * np.abs(getattr(a, kept)).max())
    assert np.abs(getattr(a, kept)).max() > 0
    assert getattr(b, removed).size == 0 and getattr(a, removed).size > 0


def test_actuator_dielectric_term_is_the_layer_pair_capacitance(paper_cfg):
    """``G_a`` (the dielectric term of eq. 9, ``-d^2 W / dv^2``) of each actuator, summed over
    the elements its patch covers, is the capacitance of its two layers in parallel, parallel
    plates ``2 xi33T b L_p / h_a`` from the material data (xi33T = eps_r eps_0): round-off."""
    model = build_model(paper_cfg)
    mat = paper_cfg.materials.actuator
    xi = mat.relative_permittivity * paper_cfg.materials.vacuum_permittivity_F_m
    for i, p in enumerate(paper_cfg.actuators):
        total = sum(float(np.sum(c.G_a[np.asarray(a) == i]))
                    for c, a in zip(model.constants, model.actuator_of))
        assert total == pytest.approx(2 * xi * p.width * p.length / p.layer_thickness, rel=1e-12)


def test_joint_rotary_inertias_add_to_their_nodes_rotation_only(paper_cfg):
    """Rotary inertias at the joints A and B (the paper gives point masses only: 0 there) add
    ``I_A`` to the mass matrix at the crank's end rotation and ``I_B`` at the coupler's end
    rotation, nothing elsewhere, at any angle (a rotation DOF is the same in the link and the
    fixed frame): round-off of the other entries."""
    IA, IB = 1e-4, 2e-4
    base = build_model(paper_cfg)
    cfg = with_overrides(paper_cfg, joint_masses={"A_inertia_kg_m2": IA, "B_inertia_kg_m2": IB})
    model = build_model(cfg)
    want = np.zeros((model.n_dof + 1, model.n_dof + 1))
    for link, inertia in (("crank", IA), ("coupler", IB)):
        e = max((k for k, el in enumerate(model.mesh.elements) if el.link == link),
                key=lambda k: model.mesh.elements[k].s1)
        r = model.mesh.element_dofs[e][5]                      # the element's right rotation
        want[r, r] += inertia
    angles = np.radians([0.0, 140.0])
    dM = assemble(model, angles, 0.0, damping="none").M - assemble(base, angles, 0.0, damping="none").M
    np.testing.assert_allclose(dM, np.broadcast_to(want[:-1, :-1], dM.shape), rtol=0, atol=1e-15)
