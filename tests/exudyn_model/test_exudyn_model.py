"""Verification of the Exudyn ANCF model of the flexible four-bar.

Every test runs Exudyn and is marked ``exudyn``. Tolerances are the measured values
(written beside each check) with a margin; they are never loosened to pass.
"""

from __future__ import annotations

import exudyn as exu
import numpy as np
import pytest

import exudyn_model as em
import exudyn_model.measure as em_measure
from exudyn_model.mesh import patch_index
from exudyn_model.solve import integrate, linear_matrices
from native_model.errors import InputError
from native_model.parameters import beam_section, load_config, patch_section, with_overrides

pytestmark = pytest.mark.exudyn

#: Euler-Bernoulli roots beta_n L of the clamped-free beam, cos(bL) cosh(bL) = -1.
CLAMPED_FREE_ROOTS = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613])


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def cfg_stiff(cfg):
    return with_overrides(cfg, model={"damping": "stiffness"})


# --- single beams vs analytic Euler-Bernoulli -----------------------------------------
@pytest.mark.parametrize("supports", ["clamped-free", "pinned-pinned"])
def test_beam_frequencies_converge_to_euler_bernoulli(cfg, supports):
    """Bare coupler section, L = 0.302 m, vs f_n = (lambda_n^2 / 2 pi L^2) sqrt(EI / rhoA).

    lambda_n = beta_n L (clamped-free, cos cosh = -1) or n pi (pinned-pinned). The ANCF
    cable has no rotary inertia, so its limit is exactly Euler-Bernoulli. Cubic Hermite
    elements converge as h^4: measured relative errors of mode 1 at 4/8/16 elements
    3.3e-5/2.1e-6/1.3e-7 (clamped-free) and 2.6e-4/1.6e-5/1.0e-6 (pinned-pinned), rate 3.99.
    """
    sec = beam_section(cfg, "coupler")
    L = cfg.links.coupler.length
    scale = np.sqrt(sec.EI / sec.rhoA) / (2.0 * np.pi * L**2)
    lam = CLAMPED_FREE_ROOTS if supports == "clamped-free" else np.pi * np.arange(1, 4)
    exact = lam**2 * scale
    errors = []
    for n in (4, 8, 16):
        f, _ = em.eigen(em.build_beam(L, sec, n, supports), 3)
        errors.append(np.abs(f - exact) / exact)
    errors = np.array(errors)
    rate = np.polyfit(np.log([4, 8, 16]), np.log(errors[:, 0]), 1)[0]
    assert -4.3 < rate < -3.7  # measured -3.99
    # 16 elements: measured max 4.0e-5 (clamped-free mode 3), 8.3e-5 (pinned-pinned mode 3)
    assert errors[-1].max() < 2e-4


# --- piezo couple on a cantilever -------------------------------------------------------
@pytest.mark.parametrize("link", ["crank", "coupler"])
def test_piezo_couple_cantilever_matches_beam_theory(cfg, link):
    """Clamped-free link with its actuator at V = 100 V, static.

    The couple pair +M at x2, -M at x1 gives the bending moment M on x1 < x < x2 and zero
    elsewhere, so the curvature is M / EI_c under the patch (EI_c = beam + layer pair) and
    zero outside. Tip rotation ``phi_tip = M Lp / EI_c`` (Lp = x2 - x1); tip deflection
    ``w_tip = int_x1^x2 (M / EI_c)(L - x) dx = M Lp (L - (x1 + x2) / 2) / EI_c``, with
    ``M = e31 b (h_beam + h_act) V`` from the material data: each layer carries the stress
    ``e31 V / h_act`` (``e31 = d31 E``) over ``b h_act`` at the arm ``(h_beam + h_act) / 2``. Measured relative differences: rotation 1e-12 /
    3e-10, deflection 5e-9 / 4e-8 (crank / coupler; geometric nonlinearity and Newton);
    tolerance 1e-7.
    """
    act = cfg.patches_on(link, "actuator")[0]
    L = cfg.links[link].length
    V = 100.0
    m = em.build_cantilever(cfg, link, 8, actuator_volts=[V], dof_stations=[L])
    u = em.solve_static(m)
    q, _ = em.native_state(m, u, np.zeros_like(u), 0.0, 0.0)
    mat = cfg.materials.actuator
    layer_force = mat.d31_m_V * mat.youngs_modulus_Pa * V / act.layer_thickness * act.width * act.layer_thickness
    M = 2 * layer_force * 0.5 * (cfg.links[link].thickness + act.layer_thickness)
    EI = (beam_section(cfg, link) + patch_section(cfg, act)).EI
    rot = M * act.length / EI
    defl = rot * (L - 0.5 * (act.start + act.end))
    assert q[0, 2] == pytest.approx(rot, rel=1e-7)
    assert q[0, 1] == pytest.approx(defl, rel=1e-7)
    assert rot > 0 and defl > 0  # positive voltage bends counter-clockwise (+Y)


def test_sensor_voltage_of_a_constant_curvature_arc(cfg):
    """Set the coupler cantilever's nodes on a circular arc of curvature kappa.

    The slope angle is then ``kappa s``, so a reverse-poled sensor reads
    ``v_s = -e31_s h_s y_m kappa / xi'`` (``y_m`` the mid-plane distance of the upper
    layer, ``xi' = xi33 - d31^2 E``), independent of its length and position. The nodes
    interpolate the arc exactly at the nodes, so only rounding remains.
    """
    link = "coupler"
    m = em.build_cantilever(cfg, link, 8)
    kappa = 0.05  # 1/m, a 20 m radius: small strain
    u = np.zeros(m.n_coordinates)
    b = m.beams[link]
    for s, idx in zip(b.mesh.stations, b.ode2):
        pos = np.array([np.sin(kappa * s), 1.0 - np.cos(kappa * s)]) / kappa
        slope = np.array([np.cos(kappa * s), np.sin(kappa * s)])
        u[idx] = np.concatenate([pos - [s, 0.0], slope - [1.0, 0.0]])
    sen = cfg.patches_on(link, "sensor")[0]
    y1 = 0.5 * cfg.links[link].thickness
    ym = y1 + 0.5 * sen.layer_thickness
    e31 = cfg.e31(cfg.materials.sensor)
    expected = -e31 * sen.layer_thickness * ym * kappa / cfg.sensor_permittivity()
    assert em.sensor_voltages(m, u)[0, 0] == pytest.approx(expected, rel=1e-9)


def test_same_poled_sensor_reads_a_uniform_stretch(cfg):
    """A sensor pair poled alike reads the axial strain: the coupler cantilever's nodes
    stretched uniformly (u = eps s) give ``v_s = e31_s h_s eps / xi'`` (the end-difference of
    the axial displacement is ``eps L_s``), independent of the patch's length and station; only
    rounding remains (the ANCF positions and slopes represent the stretch exactly)."""
    link = "coupler"
    same = with_overrides(cfg, patches=[dict(p.model_dump(), poling="same") if p.kind == "sensor"
                                        else p.model_dump() for p in cfg.patches])
    m = em.build_cantilever(same, link, 8)
    eps = 1e-4
    u = np.zeros(m.n_coordinates)
    b = m.beams[link]
    for s, idx in zip(b.mesh.stations, b.ode2):
        u[idx] = np.array([eps * s, 0.0, eps, 0.0])
    sen = same.patches_on(link, "sensor")[0]
    e31 = same.e31(same.materials.sensor)
    expected = e31 * sen.layer_thickness * eps / same.sensor_permittivity()
    v = em.sensor_voltages(m, np.stack([u, 0.5 * u, np.zeros_like(u)]))  # a batch of states
    np.testing.assert_allclose(v[:, 0], [expected, 0.5 * expected, 0.0], rtol=1e-9, atol=1e-12 * expected)


@pytest.mark.parametrize("angle", [0.0, np.radians(30.0)], ids=["default_angle", "30deg"])
def test_same_poled_sensors_on_the_linkage_read_their_own_links_stretch(cfg, angle):
    """On the locked linkage at crank angle theta, the coupler stretched uniformly along its own
    axis from A (displacement ``eps s e``, slope change ``eps e``; ``e`` its direction) gives
    the coupler's same-poled sensor ``e31_s h_s eps / xi'`` and every other sensor zero (their
    links did not move); the rigid configuration reads zero. The axial displacement is measured
    against the rigid motion at theta, so a wrong crank angle reads a spurious stretch (at
    theta = 0 the angle is left at its default). Only rounding remains, as on the cantilever."""
    same = with_overrides(cfg, patches=[dict(p.model_dump(), poling="same") if p.kind == "sensor"
                                        else p.model_dump() for p in cfg.patches])
    m = em.build_linkage(same, "paper", angle, locked=True)
    eps = 1e-4
    b = m.beams["coupler"]
    e = np.array([np.cos(b.angle), np.sin(b.angle)])
    u = np.zeros(m.n_coordinates)
    for s, idx in zip(b.mesh.stations, b.ode2):
        u[idx] = np.concatenate([eps * s * e, eps * e])
    sen = same.patches_on("coupler", "sensor")[0]
    expected = same.e31(same.materials.sensor) * sen.layer_thickness * eps / same.sensor_permittivity()
    want = np.array([expected if p.link == "coupler" else 0.0 for p in same.sensors])
    v = em.sensor_voltages(m, np.stack([u, np.zeros_like(u)]), *((angle,) if angle else ()))
    np.testing.assert_allclose(v, [want, 0.0 * want], rtol=1e-9, atol=1e-9 * expected)


def test_probes_interpolate_a_cubic_field_exactly_between_nodes(cfg):
    """Cubic Hermite interpolation reproduces any cubic centre line: nodes of the coupler
    cantilever (3 elements) set on ``r(s) = (s + a s^3, b s^2 + c s^3)`` with its slopes, the
    probes at stations inside the elements return ``r(s)`` and ``r'(s)`` to rounding."""
    m = em.build_cantilever(cfg, "coupler", 3)
    a, b_, c = 0.3, 0.05, -0.2

    def r(s):
        return np.array([s + a * s**3, b_ * s**2 + c * s**3])

    def dr(s):
        return np.array([1 + 3 * a * s**2, 2 * b_ * s + 3 * c * s**2])

    beam = m.beams["coupler"]
    ref, u = np.zeros(m.n_coordinates), np.zeros(m.n_coordinates)
    for s, idx in zip(beam.mesh.stations, beam.ode2):
        ref[idx] = [s, 0.0, 1.0, 0.0]
        u[idx] = np.concatenate([r(s), dr(s)]) - ref[idx]
    st = beam.mesh.stations
    inside = np.concatenate([st[k] + np.array([0.17, 0.5, 0.83]) * (st[k + 1] - st[k]) for k in range(len(st) - 1)])
    pr = em_measure.probes(m.beams, [("coupler", s) for s in inside], m.n_coordinates, ref)
    np.testing.assert_allclose(pr.position(u), r(inside).T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(pr.slope(u), dr(inside).T, rtol=0, atol=1e-13)


# --- the linkage -------------------------------------------------------------------------
def test_native_dof_names_paper_mesh(cfg):
    names = em.native_dof_names(cfg)
    assert len(names) == 30 and len(set(names)) == 30
    assert names[:6] == ["crank.n1.X", "crank.n1.Y", "crank.n1.phi", "A.X", "A.Y", "crank.n2.phi"]
    for n in ("coupler.n0.phi", "coupler.n4.phi", "B.X", "B.Y", "follower.n0.phi",
              "follower.n4.phi"):
        assert n in names
    for n in ("crank.n0.X", "crank.n0.phi", "follower.n0.X", "coupler.n0.X", "follower.n4.X"):
        assert n not in names


def test_linkage_coordinate_and_constraint_counts(cfg):
    """Paper mesh: crank 2 + coupler 4 + follower 4 elements, +2 nodes per patch (no patch
    end coincides with a mesh node): 3+4, 5+4, 5+4 = 25 nodes x 4 = 100 coordinates.
    Constraints: O x, y and two slope components (4), revolute A, B, C (2 each) = 10."""
    m = em.build_linkage(cfg, "paper", 0.0, locked=True)
    assert [len(b.nodes) for b in m.beams.values()] == [7, 9, 9]
    assert m.n_coordinates == 100
    assert m.n_constraints == 10
    assert list(m.dof_names) == em.native_dof_names(cfg)


def test_frozen_frequencies_converge_with_mesh(cfg):
    """First 6 frozen frequencies at crank angles 0 and 90 deg, 16 vs 32 elements per link.

    Measured max relative difference 7.1e-5 at both angles (mode 6, ~750 Hz; modes 1-3
    agree to < 1e-6); the paper mesh is within 1.52 % of the 32-element mesh.
    """
    ang = np.deg2rad([0.0, 90.0])
    f16 = em.frozen_modes(cfg, ang, 16)
    f32 = em.frozen_modes(cfg, ang, 32)
    for a, b in zip(f16, f32):
        rel = np.abs(a.frequencies_hz - b.frequencies_hz) / b.frequencies_hz
        assert rel.max() < 2e-4  # measured 7.1e-5
        assert a.shapes.shape == (6, 30) and a.n_constraints == 10
        assert np.all(np.diff(a.frequencies_hz) >= 0) and a.frequencies_hz[0] > 10.0
        # same shapes on both meshes (MAC ~ 1)
        for i in range(3):
            mac = (a.shapes[i] @ b.shapes[i]) ** 2 / (
                (a.shapes[i] @ a.shapes[i]) * (b.shapes[i] @ b.shapes[i]))
            assert mac > 0.999


def test_static_response_is_linear_and_bends_the_coupler(cfg):
    r1 = em.static_response(cfg, 0.0, "coupler", 100.0)
    r2 = em.static_response(cfg, 0.0, "coupler", 200.0)
    t1, t2 = r1["coupler_midpoint_transverse_m"], r2["coupler_midpoint_transverse_m"]
    assert t1 != 0.0
    assert t2 / t1 == pytest.approx(2.0, rel=1e-3)  # measured 1.99973 (geometric nonlinearity)
    with pytest.raises(InputError):
        em.static_response(cfg, 0.0, "ground", 1.0)


def test_short_transient_stays_finite(cfg_stiff):
    """0.1 crank cycle at T/2000 from the rigid-body motion: finite and small (measured
    peak coupler-midpoint elastic motion 0.7 mm, elastic rotations < 0.02 rad)."""
    r = em.simulate(cfg_stiff, cycles=0.1)
    assert r.time.shape == (201,) and r.q.shape == (201, 30) and r.qdot.shape == (201, 30)
    assert r.sensor_voltages.shape == (201, 3) and r.actuator_voltages.shape == (201, 3)
    for a in (r.q, r.qdot, r.coupler_mid, r.sensor_voltages):
        assert np.all(np.isfinite(a))
    assert np.abs(r.q[0]).max() < 1e-12
    assert np.abs(r.coupler_mid).max() < 5e-3
    assert r.crank_angle[-1] == pytest.approx(0.1 * 2 * np.pi)


def test_simulate_refuses_modal_damping(cfg):
    with pytest.raises(InputError):
        em.simulate(cfg, cycles=0.01)
    with pytest.raises(InputError):
        em.build_linkage(cfg, "fine")


def test_feedforward_controller_voltages_are_applied(cfg_stiff):
    """A state-independent controller's voltages are recorded exactly, and the run differs
    from the uncontrolled one (the couples act)."""
    amp, w = 100.0, 2 * np.pi * 50.0

    def ctrl(t, th, q, qd):
        return np.array([0.0, amp * np.sin(w * t), 0.0])

    r = em.simulate(cfg_stiff, cycles=0.05, controller=ctrl)
    r0 = em.simulate(cfg_stiff, cycles=0.05)
    np.testing.assert_allclose(r.actuator_voltages[:, 1], amp * np.sin(w * r.time), atol=1e-9)
    assert np.abs(r.coupler_mid - r0.coupler_mid).max() > 1e-7


# --- closed loop -----------------------------------------------------------------------
def _free_decay(cfg, gain, jacobian, steps_per_period=100, periods=10):
    """Coupler cantilever released from its first mode (tip 1 mm), collocated rate feedback
    ``V = -gain (dphi(x2)/dt - dphi(x1)/dt)`` of its own actuator's end slopes."""
    link = "coupler"
    act = cfg.patches_on(link, "actuator")[0]
    L = cfg.links[link].length
    law = None
    if gain is not None:
        law = em.CallableFeedback(lambda t, th, q, qd: np.array([-gain * (qd[5] - qd[2])]), 1)
    m = em.build_cantilever(cfg, link, 16, feedback=law, feedback_jacobian=jacobian,
                            dof_stations=[act.start, act.end, L])
    f, v = em.eigen(m, 1)
    m.mbs.systemData.SetODE2Coordinates(v[:, 0] / np.abs(v[:, 0]).max() * 1e-3,
                                        exu.ConfigurationType.Initial)
    T = 1.0 / f[0]
    t, U, Ut, V, _ = integrate(m, periods * T, T / steps_per_period)
    q, _ = em.native_state(m, U, Ut, 0.0, 0.0)
    y = q[:, 7]  # tip Y
    peaks = [i for i in range(1, len(y) - 1) if y[i] > max(y[i - 1], 0.0) and y[i] >= y[i + 1]]
    amp = y[peaks]
    zeta = np.log(amp[0] / amp[-1]) / (len(amp) - 1) / (2 * np.pi)
    return zeta, V, m


def _closed_loop_zeta(cfg, gain):
    """Exact damping ratio of mode 1 of the linearised closed loop: complex eigenvalues of
    ``M q'' + D q' + K q = 0`` on the constraint null space, ``D = gain kM b b^T`` with ``b``
    the linearised slope difference of the actuator's ends; ``M, K`` of the plant of
    :func:`_free_decay` at rest (without the loop, whose ``D`` is added here)."""
    act = cfg.patches_on("coupler", "actuator")[0]
    m = em.build_cantilever(cfg, "coupler", 16, dof_stations=[act.start, act.end, cfg.links.coupler.length])
    M, K, N = linear_matrices(m)
    pr, r = m.dof_probes, m.dof_probes.slope_ref
    rows = [r[j, 0] * pr.S[1, j] - r[j, 1] * pr.S[0, j] for j in range(2)]
    b = rows[1] - rows[0]
    kM = em.actuator_moment_per_volt(cfg, cfg.patches_on("coupler", "actuator")[0])
    Mn, Kn, Dn = (N.T @ X @ N for X in (M, K, gain * kM * np.outer(b, b)))
    n = Mn.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(Mn, Kn), -np.linalg.solve(Mn, Dn)]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    l1 = lam[np.argmin(np.abs(lam))]
    return -l1.real / abs(l1)


def test_closed_loop_rate_feedback_adds_the_predicted_damping(cfg):
    """Scheme: voltages evaluated in the actuator object's force function at every Newton
    iteration (implicit, no one-step delay) with its Jacobian w.r.t. coordinates and
    velocities (here a controller callable, differentiated by forward differences).

    Measured (gain 1000 V s/rad, 100 steps per period, 10 periods): zeta -0.00003 open loop
    (numerical damping of generalized-alpha is negligible at 100 steps/period),
    0.010533 closed loop vs 0.010528 from the exact linear closed-loop eigenvalue (5e-4;
    the log decrement of a 1 mm free decay at 100 steps/period); peak voltage 8.4 V.
    Without the Jacobian Newton fails at this gain (tested below).
    """
    zeta0, _, _ = _free_decay(cfg, None, True)
    zeta1, V, m = _free_decay(cfg, 1000.0, True)
    assert abs(zeta0) < 5e-4
    assert zeta1 > 0.008
    assert zeta1 == pytest.approx(_closed_loop_zeta(cfg, 1000.0), rel=2e-3)
    assert np.all(np.isfinite(V)) and np.abs(V).max() < 20.0


def test_closed_loop_without_feedback_jacobian_fails_loudly(cfg):
    """The same loop without its Jacobian: Newton does not converge (a fixed-point
    iteration on the feedback) and the run raises NumericalError instead of carrying on."""
    from native_model.errors import NumericalError

    with pytest.raises(NumericalError):
        _free_decay(cfg, 1000.0, False, periods=2)


def test_non_collocated_rate_feedback_is_physically_unstable(cfg):
    """Feeding back the slope-rate difference of stations L/4 and L/2 (which enclose the
    coupler actuator, i.e. native-mesh nodes n1, n2) is *not* collocated on the Exudyn
    mesh: the linear closed loop has an eigenvalue with a large positive real part. A
    controller designed on the native 30-DOF model can therefore spill over into the
    finer Exudyn model; a Newton failure of such a run is this instability, not the
    scheme."""
    link = "coupler"
    L = cfg.links[link].length
    m = em.build_cantilever(cfg, link, 4, dof_stations=[L / 4, L / 2])
    M, K, N = linear_matrices(m)
    pr, r = m.dof_probes, m.dof_probes.slope_ref
    b_sense = (r[1, 0] * pr.S[1, 1] - r[1, 1] * pr.S[0, 1]) - (r[0, 0] * pr.S[1, 0] - r[0, 1] * pr.S[0, 0])
    act = cfg.patches_on(link, "actuator")[0]
    j0 = m.patch_probe_index[patch_index(cfg, act)]
    pp, ra = m.patch_probes, m.patch_probes.slope_ref
    rows = [ra[j, 0] * pp.S[1, j] - ra[j, 1] * pp.S[0, j] for j in (j0, j0 + 1)]  # actuator ends
    kM = em.actuator_moment_per_volt(cfg, act)
    D = 100.0 * kM * np.outer(rows[1] - rows[0], b_sense)
    Mn, Kn, Dn = (N.T @ X @ N for X in (M, K, D))
    n = Mn.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(Mn, Kn), -np.linalg.solve(Mn, Dn)]])
    assert np.linalg.eigvals(A).real.max() > 1e3  # measured 1.6e5 1/s


def test_speed_ramp_starts_from_rest(cfg_stiff):
    """With a smooth start ``omega(t) = Omega (1 - cos(pi t / t_r)) / 2`` the run starts at
    rest and the crank angle is ``Omega (t - t_r sin(pi t / t_r) / pi) / 2``."""
    T = cfg_stiff.operation.period
    W = cfg_stiff.operation.crank_speed
    r = em.simulate(cfg_stiff, cycles=0.05, ramp=0.02 * T)
    assert np.abs(r.qdot[0]).max() == 0.0
    t = r.time[-1]
    assert r.crank_angle[-1] == pytest.approx(W * (t - 0.01 * T), rel=1e-12)  # after the ramp
    assert np.all(np.isfinite(r.q))


@pytest.mark.parametrize("volts", [np.zeros(2), np.full(3, np.nan)])
def test_bad_controller_output_raises(cfg_stiff, volts):
    """Two voltages for three actuators, or NaN: a numerical failure whose message names what
    the controller returned and what was needed (not the Newton failure that follows it)."""
    from native_model.errors import NumericalError

    with pytest.raises(NumericalError, match=r"controller returned .* \(need 3 finite voltages\)"):
        em.simulate(cfg_stiff, cycles=0.005, controller=lambda t, th, q, qd: volts)


def test_a_failing_controller_stops_the_run_with_its_own_error(cfg_stiff):
    """A controller that raises during the run (inside Exudyn's Newton iterations, after its
    first steps), with or without the loop's Jacobian (which evaluates the law too): the run
    stops and the controller's exception is raised (not zero voltages carried on, nor the
    Newton failure that follows)."""
    def broken(t, th, q, qd):
        if t > 2e-4:
            raise ValueError("broken controller")
        return np.zeros(3)
    for jacobian in (True, False):
        with pytest.raises(ValueError, match="broken controller"):
            em.simulate(cfg_stiff, cycles=0.005, controller=broken, feedback_jacobian=jacobian)


def test_exudyn_model_imports_only_shared_native_modules():
    """Independence rule: only native_model.parameters, .kinematics and .errors."""
    import ast
    from pathlib import Path

    allowed = {"native_model.parameters", "native_model.kinematics", "native_model.errors"}
    for path in Path(em.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                if n.startswith("native_model"):
                    assert n in allowed, f"{path.name} imports {n}"


def test_run_to_steady_state_stops_when_the_cycle_repeats(cfg_stiff):
    """``steady_tolerance`` ends the run at the first cycle whose coupler-midpoint NRMSE change
    from the previous cycle is within it; that cycle is then within the tolerance of the
    periodic cycle (here: cycle 10 of a run without the criterion; the transient decays by
    ~0.03 per cycle at 100 rpm, measured on mesh 4). A tolerance the run cannot reach lets
    it go to the end."""
    c = with_overrides(cfg_stiff, operation={"crank_speed_rpm": 100.0})
    full = em.simulate(c, cycles=10.0, steps_per_cycle=500, mesh=2)
    tol = 1e-4
    r = em.simulate(c, cycles=10.0, steps_per_cycle=500, mesh=2, steady_tolerance=tol)
    n = int(round(r.cycles))
    assert 3 <= n < 10 and r.time.shape == (500 * n + 1,)
    assert r.cycle_changes[-1] <= tol < min(r.cycle_changes[:-1])
    last, ref = r.coupler_mid[-501:-1], full.coupler_mid[-501:-1]
    assert np.max(np.sqrt(np.mean((last - ref) ** 2, axis=0) / np.mean(ref ** 2, axis=0))) <= tol
    assert np.array_equal(r.coupler_mid, full.coupler_mid[: r.time.size])   # the same run, cut short
    never = em.simulate(c, cycles=4.0, steps_per_cycle=500, mesh=2, steady_tolerance=1e-12)
    assert never.cycles == pytest.approx(4.0) and len(never.cycle_changes) == 3
    with pytest.raises(InputError):
        em.simulate(c, cycles=2.0, steps_per_cycle=500, mesh=2, steady_tolerance=0.0)


def test_a_link_without_patches_has_no_sensor_voltages(cfg):
    """A cantilever built without its patches: the sensor voltages of three states are an
    empty (3, 0) array (no sensor), not an error."""
    m = em.build_cantilever(cfg, "coupler", 4, with_patches=False)
    v = em_measure.sensor_voltages(m, np.zeros((3, m.n_coordinates)), np.zeros(3))
    assert v.shape == (3, 0)


def test_wrap_angle_maps_every_angle_into_minus_pi_to_pi():
    """``wrap_angle`` (the sensor voltages' slope differences) returns the angle in [-pi, pi)
    that differs from its argument by whole turns."""
    a = np.array([0.0, 1.0, np.pi, 1.5 * np.pi, -1.5 * np.pi, 7.0, -7.0, 20.0])
    w = em_measure.wrap_angle(a)
    assert np.all((w >= -np.pi) & (w < np.pi))
    turns = (a - w) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)
    np.testing.assert_allclose(w[:5], [0.0, 1.0, -np.pi, -0.5 * np.pi, 0.5 * np.pi], rtol=0, atol=1e-15)
