"""The feedback inside Exudyn's Newton iterations: laws, their Jacobian, the closed loop.

Every test that runs Exudyn is marked ``exudyn``.
"""

from __future__ import annotations

import numpy as np
import pytest

import exudyn_model as em
from crosscheck.scenarios import paper_mesh_controller, stiffness_damped
from exudyn_model.measure import native_state
from native_model.errors import InputError
from native_model.kinematics import FourBar
from native_model.parameters import load_config

pytestmark = pytest.mark.exudyn

#: Cycles of the short closed-loop runs (100 steps at T/2000: the controller saturates at
#: 500 V within them, measured, so clipping and its Jacobian are exercised).
SHORT = 0.05


@pytest.fixture(scope="module")
def cfg():
    return stiffness_damped(load_config())


@pytest.fixture(scope="module")
def native_gains(cfg):
    _, Fx, v2 = paper_mesh_controller(cfg, 360)
    return Fx, v2


def test_steps_ending_on_a_boundary_get_the_subinterval_they_lie_in():
    """The crank angles of the integrator's step ends, ``omega n dt`` over ten cycles: every
    step ending on a subinterval boundary lies in the subinterval before it, in every cycle
    (S = 360, 6 steps each). A plain floor of the angle picks the side by round-off, and
    differently from cycle to cycle (the check can fail)."""
    S, steps = 360, 6
    law = em.PeriodicStateFeedback(np.zeros((S, 1, 2)), np.zeros((S, 1)))
    T = 60.0 / 398.0
    omega, dt = 2 * np.pi / T, T / (S * steps)
    n = np.arange(1, 10 * S * steps + 1)
    theta = omega * (n * dt)
    on = n % steps == 0
    k = np.array([law.subinterval(a) for a in theta[on]])
    np.testing.assert_array_equal(k, (n[on] // steps - 1) % S)
    inside = np.array([law.subinterval(a) for a in theta[~on]])
    np.testing.assert_array_equal(inside, (n[~on] // steps) % S)
    floor = np.floor(np.mod(theta[on], 2 * np.pi) / (2 * np.pi) * S).astype(int) % S
    assert 0 < np.sum(floor != k) < floor.size


def test_periodic_law_holds_its_gain_set_and_clips():
    """Subinterval k = floor(S theta / 2 pi) of the wrapped angle (a boundary belongs to
    the subinterval that ends there); saturated voltages are clipped and their Jacobian rows
    vanish."""
    S, na, n = 4, 2, 3
    gains = np.arange(S * na * n, dtype=float).reshape(S, na, n)
    offsets = np.array([[0.0, 0.0], [1.0, -1.0], [0.0, 0.0], [0.0, 0.0]])
    law = em.PeriodicStateFeedback(gains, offsets, limit=10.0)
    assert [law.subinterval(a) for a in (0.0, 1.6, np.pi, 2 * np.pi + 0.1, -0.1, 0.1)] == [3, 1, 1, 0, 3, 0]
    # "on a boundary": within BOUNDARY_TOL of it relative to the cycle (S BOUNDARY_TOL subintervals)
    near = em.feedback.BOUNDARY_TOL * S
    assert [law.subinterval((1 + f * near) * np.pi / 2) for f in (0.5, 0.99, 1.5)] == [0, 0, 1]
    x = np.array([0.1, 0.0, 0.0])
    v = law.voltages(0.0, 1.6, x)                     # gains[1] @ x + offsets[1]
    np.testing.assert_allclose(v, [0.6 + 1.0, 0.9 - 1.0], rtol=1e-14)
    big = np.array([100.0, 0.0, 0.0])
    np.testing.assert_array_equal(law.voltages(0.0, 1.6, big), [10.0, 10.0])
    np.testing.assert_array_equal(law.jacobian(0.0, 1.6, big), 0.0)
    np.testing.assert_array_equal(law.jacobian(0.0, 1.6, x), gains[1])
    with pytest.raises(InputError):
        em.PeriodicStateFeedback(gains, offsets[:, :1])
    with pytest.raises(InputError, match="do not fit"):                      # no gain set at all
        em.PeriodicStateFeedback(gains[:0], offsets[:0])
    with pytest.raises(InputError):
        em.PeriodicStateFeedback(gains, offsets, limit=0.0)
    assert em.PeriodicStateFeedback(gains, offsets, limit=0.5).limit == 0.5   # any positive limit
    listed = em.PeriodicStateFeedback(gains.tolist(), offsets.tolist(), limit=10.0)    # array_like
    np.testing.assert_array_equal(listed.voltages(0.0, 1.6, x), v)
    bad = offsets.copy()
    bad[2, 1] = np.nan
    for g, o in ((gains, bad), (np.where(gains == 5.0, np.inf, gains), offsets)):
        with pytest.raises(InputError, match="finite"):     # either one not finite
            em.PeriodicStateFeedback(g, o)


def test_rigid_motion_matches_the_four_bar_kinematics(cfg):
    """The one rigid-motion path against the kinematics module's point motion (the rigid
    four-bar's closed form) at random angles and speeds: equal to round-off."""
    fb = FourBar.from_config(cfg)
    m = em.build_linkage(cfg, "paper", 0.0, locked=True)
    pts = [("crank", 0.03), ("coupler", 0.1), ("follower", 0.2), ("coupler", 0.0)]
    th = np.random.default_rng(1).uniform(0, 2 * np.pi, 5)
    om = np.full(5, 41.7)
    pos, vel, ang, rate = m.rigid(pts).at(th, om)
    for j, (link, s) in enumerate(pts):
        pm = fb.point(link, s, th, 41.7)
        lm = fb.links(th, 41.7)[link]
        np.testing.assert_allclose(pos[:, j], pm.position, rtol=0, atol=1e-15)
        np.testing.assert_allclose(vel[:, j], pm.velocity, rtol=0, atol=1e-13)
        np.testing.assert_allclose(ang[:, j], lm.angle, rtol=0, atol=1e-15)
        np.testing.assert_allclose(rate[:, j], lm.omega, rtol=0, atol=1e-13)


def test_feedback_jacobian_equals_finite_differences(cfg, native_gains):
    """The object's analytic Jacobian (law gains, native-state map, couple geometry) against
    central differences of its force function at a random deformed, moving state with the
    controller unsaturated (limit None). Central differences with step 1e-7 of a smooth map
    agree to ~1e-8 relative (measured 1.5e-9 for d/dq, 1.0e-8 for d/dq_t); a wrong sign or a
    missing term is of order 1 (the couple's slope-vector dependence alone is the largest
    entry of d/dq at this state, measured)."""
    Fx, v2 = native_gains
    m = em.build_linkage(cfg, "paper", 0.3, feedback=em.PeriodicStateFeedback(Fx, v2))
    loop = m.feedback
    rng = np.random.default_rng(2)
    k = loop.cols.size
    q = 1e-3 * rng.normal(size=k)
    qt = 1e-1 * rng.normal(size=k)
    t = 0.01
    J = loop.jacobian(m.mbs, t, 0, q, qt, 1.0, 0.0)
    Jt = loop.jacobian(m.mbs, t, 0, q, qt, 0.0, 1.0)
    h = 1e-7
    num, num_t = np.empty((k, k)), np.empty((k, k))
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        num[:, i] = -(loop.force(m.mbs, t, 0, q + e, qt) - loop.force(m.mbs, t, 0, q - e, qt)) / (2 * h)
        num_t[:, i] = -(loop.force(m.mbs, t, 0, q, qt + e) - loop.force(m.mbs, t, 0, q, qt - e)) / (2 * h)
    for a, b in ((J, num), (Jt, num_t)):
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max()
    assert np.abs(J).max() > 0 and np.abs(Jt).max() > 0


def test_the_loop_reuses_its_last_evaluation_only_at_the_same_time_and_state(cfg, native_gains):
    """The recorded voltages (and the Jacobian) reuse the force function's last law evaluation
    when it was at the same time and coordinates (Newton's accepted iterate) and evaluate the
    law afresh otherwise: at another velocity or time they are the law's there (round-off:
    the loop's product and the post-processing's read the same coordinates), not the
    remembered ones, which differ by far more (the check can fail)."""
    Fx, v2 = native_gains
    m = em.build_linkage(cfg, "paper", 0.3, feedback=em.PeriodicStateFeedback(Fx, v2))
    loop = m.feedback
    rng = np.random.default_rng(5)
    U, Ut = 1e-3 * rng.normal(size=m.n_coordinates), 1e-1 * rng.normal(size=m.n_coordinates)
    Ut2 = Ut.copy()
    Ut2[loop.map.cols] += 1e-1 * rng.normal(size=loop.map.cols.size)

    def law_at(t, U, Ut):
        th, om = m.drive(t)
        q, qd = native_state(m, U, Ut, th, om)
        return loop.law.voltages(t, th, np.concatenate([qd[0], q[0]]))

    t = 0.01
    loop.force(m.mbs, t, 0, U[loop.cols], Ut[loop.cols])
    calls = loop.calls
    v = loop.voltages_at(t, U, Ut)
    assert loop.calls == calls                                    # reused
    scale = np.abs(v).max()
    for tt, a, b in ((t + 1e-3, U, Ut), (t, U, Ut2)):
        vv = loop.voltages_at(tt, a, b)
        np.testing.assert_allclose(vv, law_at(tt, a, b), rtol=0, atol=1e-12 * scale)
        assert np.abs(vv - v).max() > 1e-3 * scale
    assert loop.calls == calls + 2


def test_a_prepared_loop_evaluates_the_law_at_grid_and_off_grid_times(cfg, native_gains):
    """``prepare`` tabulates the rigid parts of the native state at the run's step times, a
    cache only: on a grid time, between two (where the rigid motion has moved by 0.3 of a
    step: the voltages change by far more than the tolerance, so the check can fail) and after
    the last, the loop's voltages are the law's at the post-processing's native state
    (round-off, as above)."""
    Fx, v2 = native_gains
    m = em.build_linkage(cfg, "paper", 0.3, feedback=em.PeriodicStateFeedback(Fx, v2))
    loop = m.feedback
    step = 1e-4
    loop.prepare(np.arange(201) * step)
    rng = np.random.default_rng(7)
    U, Ut = 1e-3 * rng.normal(size=m.n_coordinates), 1e-1 * rng.normal(size=m.n_coordinates)

    def law_at(t):
        th, om = m.drive(t)
        q, qd = native_state(m, U, Ut, th, om)
        return loop.law.voltages(t, th, np.concatenate([qd[0], q[0]]))

    on, off, past = 37 * step, 37.3 * step, 201 * step        # past: one step after the grid
    scale = np.abs(law_at(on)).max()
    assert np.abs(law_at(off) - law_at(on)).max() > 1e-6 * scale
    for t in (on, off, past):
        np.testing.assert_allclose(loop.voltages_at(t, U, Ut), law_at(t), rtol=0, atol=1e-12 * scale)


def test_a_callback_laws_jacobian_is_its_derivative():
    """``CallableFeedback.jacobian`` (forward differences, step 1e-7 max(|x|, 1e-2) = 1e-9 here)
    of a nonlinear law against its analytic derivative: the truncation error h |v''| / 2 is
    at most 5e-8 (|v''| <= 100 for the sine) against |J| = 10, measured 1e-10 relative; tol 1e-8."""
    def law(t, th, q, qd):
        return np.array([q[0] ** 2 + 3.0 * q[1] * qd[0], np.sin(10.0 * q[0])])
    x = np.array([2e-3, -1e-3, 3e-3, 5e-3])                  # [qdot, q]
    qd, q = x[:2], x[2:]
    want = np.zeros((2, 4))
    want[0, 0], want[0, 2], want[0, 3] = 3.0 * q[1], 2.0 * q[0], 3.0 * qd[0]
    want[1, 2] = 10.0 * np.cos(10.0 * q[0])
    got = em.CallableFeedback(law, 2).jacobian(0.0, 0.0, x)
    assert np.abs(got - want).max() <= 1e-8 * np.abs(want).max()


def test_a_law_whose_jacobian_fails_stops_the_run_with_its_error(cfg):
    """A law whose voltages are fine (zero) but whose Jacobian raises: Exudyn's Newton still
    converges without the feedback's Jacobian (zero voltages), but the run must not pass for
    a good one: the law's exception is raised."""
    class NoJacobian:
        n_actuators = 3

        def voltages(self, t, th, x):
            return np.zeros(3)

        def jacobian(self, t, th, x):
            raise RuntimeError("no Jacobian")
    with pytest.raises(RuntimeError, match="no Jacobian"):
        em.simulate(cfg, cycles=0.005, feedback=NoJacobian())


def test_native_state_map_jacobian_equals_finite_differences(cfg):
    """d[q', q]/du and d[q', q]/du' of the map from ANCF coordinates to the native elastic state
    against central differences of the map itself, at a strongly deformed state (slope vectors
    stretched by -10 % ... +4 %: |r'|^2 = 0.81 ... 1.09, so terms in 1/|r'|^2 are exercised,
    which the near-unit slopes of a physical state would hide). Step 1e-6: truncation ~1e-12 and
    round-off ~eps/h ~ 1e-10 relative; measured 9.5e-10 (d/du) and 2.0e-9 (d/du')."""
    m = em.build_linkage(cfg, "paper", 0.3)
    mp = m.dof_map
    rng = np.random.default_rng(3)
    k = mp.cols.size
    u, ut = 0.05 * rng.normal(size=k), rng.normal(size=k)

    def x(u, ut):
        q, qt = mp.state(u, ut, 0.3, cfg.operation.crank_speed)
        return np.concatenate([qt[0], q[0]])

    J, Jt = mp.jacobian(u, ut)
    h = 1e-6
    for i in range(k):
        e = np.zeros(k)
        e[i] = h
        num = (x(u + e, ut) - x(u - e, ut)) / (2 * h)
        num_t = (x(u, ut + e) - x(u, ut - e)) / (2 * h)
        assert np.abs(J[:, i] - num).max() <= 1e-7 * np.abs(J).max(), i
        assert np.abs(Jt[:, i] - num_t).max() <= 1e-7 * np.abs(Jt).max(), i


def test_zero_gains_run_equals_the_open_loop_run(cfg, native_gains):
    """``Fx = 0, v2 = 0``: no couple acts and the Jacobian adds nothing, so the run is the
    open-loop one to round-off (measured 0)."""
    Fx, v2 = native_gains
    r0 = em.simulate(cfg, cycles=SHORT)
    r = em.simulate_closed_loop(cfg, np.zeros_like(Fx), np.zeros_like(v2), limit=500.0, cycles=SHORT)
    np.testing.assert_allclose(r.coupler_mid, r0.coupler_mid, rtol=0, atol=1e-12 * np.abs(r0.coupler_mid).max())
    assert np.abs(r.actuator_voltages).max() == 0.0


def test_native_gains_reproduce_the_controller_callback(cfg, native_gains):
    """The native controller as gains (exact Jacobian) and as a callback evaluated in every
    Newton iteration (Jacobian by differences): the same implicit loop, solved to the
    Newton tolerance 1e-6 (relative); measured agreement 1e-12 (coupler midpoint and
    voltages). Half the gains change the response by far more (measured 4e-2), so the
    check can fail."""
    Fx, v2 = native_gains
    lim = cfg.control.actuator_limit_V
    r = em.simulate_closed_loop(cfg, Fx, v2, limit=lim, cycles=SHORT)
    assert np.abs(r.actuator_voltages).max() == pytest.approx(lim)     # saturates

    held = em.PeriodicStateFeedback(Fx, v2, lim)

    def callback(t, theta, q, qdot):
        k = held.subinterval(theta)             # the same gain set (the boundary rule)
        return np.clip(Fx[k] @ np.concatenate([qdot, q]) + v2[k], -lim, lim)

    rc = em.simulate(cfg, cycles=SHORT, controller=callback)
    scale = np.abs(r.coupler_mid).max()
    assert np.abs(rc.coupler_mid - r.coupler_mid).max() <= 1e-6 * scale
    assert np.abs(rc.actuator_voltages - r.actuator_voltages).max() <= 1e-6 * lim
    r_half = em.simulate_closed_loop(cfg, 0.5 * Fx, 0.5 * v2, limit=lim, cycles=SHORT)
    assert np.abs(r_half.coupler_mid - r.coupler_mid).max() > 1e-3 * scale
    # the recorded voltages are the law at the recorded states
    law = em.PeriodicStateFeedback(Fx, v2, lim)
    x = np.concatenate([r.qdot[-1], r.q[-1]])
    np.testing.assert_allclose(law.voltages(0.0, r.crank_angle[-1], x), r.actuator_voltages[-1], atol=1e-9)


def test_the_rigid_motion_has_no_elastic_state_at_any_crank_angle(cfg):
    """The measured rows of the rigid motion itself (positions, slope vectors (cos a, sin a)
    and their rates) at crank angles all round the cycle: the native elastic state is zero to
    round-off (measured 1.5e-15 of the largest rigid velocity; tol 1e-12). The link angles pass
    +-pi there, where the measured slope angle jumps by 2 pi and must be wrapped back."""
    m = em.build_linkage(cfg, "paper", 0.0)
    mp = m.dof_map
    th = np.linspace(0.0, 2 * np.pi, 13)
    om = np.full_like(th, 40.0)
    pos, vel, ang, rate = mp.rigid.at(th, om)
    assert ang.max() > np.pi or ang.min() < -np.pi
    e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    z = np.concatenate([pos[..., 0], pos[..., 1], e[..., 0], e[..., 1]], axis=-1)
    zt = np.concatenate([vel[..., 0], vel[..., 1], -e[..., 1] * rate, e[..., 0] * rate], axis=-1)
    x = mp.physical_state(z, zt, mp.rigid_state(th, om))
    assert np.abs(x).max() <= 1e-12 * np.abs(vel).max()


def test_a_uniform_translation_of_every_node_is_that_translation_of_every_native_point(cfg):
    """Every ANCF node moved by (1, -2) mm, slopes unchanged, at the reference configuration:
    the Hermite interpolation reproduces a constant, so every native translation is (1, -2) mm
    and every rotation 0 (measured 1.7e-18 m; tol 1e-15 m)."""
    m = em.build_linkage(cfg, "paper", 0.0)
    mp = m.dof_map
    d = np.array([1e-3, -2e-3])
    u = np.zeros(m.n_coordinates)
    for b in m.beams.values():
        for node in b.ode2:
            u[node[0]], u[node[1]] = d
    th, _ = m.drive(0.0)
    q, qd = mp.state(u[mp.cols], np.zeros(mp.cols.size), th, 0.0)
    want = np.where(mp.component == 0, d[0], np.where(mp.component == 1, d[1], 0.0))
    np.testing.assert_allclose(q[0], want, rtol=0, atol=1e-15)
    assert np.abs(qd).max() == 0.0


def test_native_state_map_is_the_one_post_processing_uses(cfg):
    """The loop's state at a converged step equals the post-processed native state."""
    m = em.build_linkage(cfg, "paper", 0.0)
    U = 1e-4 * np.random.default_rng(3).normal(size=(2, m.n_coordinates))
    q, qd = native_state(m, U, U, [0.1, 0.2], [40.0, 40.0])
    mp = m.dof_map
    for i in range(2):
        qi, qdi = mp.state(U[i, mp.cols], U[i, mp.cols], 0.1 * (i + 1), 40.0)
        np.testing.assert_array_equal(qi[0], q[i])
        np.testing.assert_array_equal(qdi[0], qd[i])
