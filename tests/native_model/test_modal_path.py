"""The paper's truncated modal path (``path="modal"``) against the full path's definitions:
its step maps are the full paper-scheme maps seen through the retained modes, its steady
cycle is periodic, its saturated steps are open-loop steps, and it refuses modes that are
not pairs. Also the closed-loop pole bookkeeping (``closed_loop_poles``,
``min_uncontrolled_damping``) on both paths."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from native_model.assembly import assemble, build_model
from native_model.errors import InputError, NumericalError
from native_model.modes import complex_modes
from native_model.simulation import (
    Propagation,
    closed_loop_poles,
    march,
    min_uncontrolled_damping,
    precompute,
    steady_state,
)

S = 20


@pytest.fixture(scope="module")
def model(paper_cfg):
    return build_model(paper_cfg)


@pytest.fixture(scope="module")
def modal(model, paper_cfg):
    """The paper's modal path closed by its controller (20 subintervals)."""
    return precompute(model, Propagation.of(paper_cfg, S, control=True, path="modal"))


@pytest.fixture(scope="module")
def full(model, paper_cfg, modal):
    """The full path, paper scheme, closed by the same controller (design reused)."""
    st = Propagation.of(paper_cfg, S, control=True, path="full", scheme="paper")
    return precompute(model, st, design=(modal.plant.modes, modal.controller))


@pytest.fixture(scope="module")
def radau(model, paper_cfg, modal):
    """The full path, Radau scheme, 18 steps per subinterval (maps between the 1-degree
    samples), closed by the same controller."""
    st = Propagation.of(paper_cfg, S, control=True, path="full", steps_per_subinterval=18)
    return precompute(model, st, design=(modal.plant.modes, modal.controller))


def _modal_coordinates(Ssys, X):
    """Rows mapping a physical state to the coordinates on the columns of `X` (right
    eigenvectors of `Ssys`), from an independent left eigen-decomposition of `Ssys`
    (LAPACK): ``z_r = y_r^H x / (y_r^H x_r)``."""
    lam, Y = scipy.linalg.eig(Ssys, left=True, right=False)
    mu = X.conj().T @ Ssys @ X / np.sum(X.conj() * X, axis=0)[:, None]     # Rayleigh quotients
    _, col = linear_sum_assignment(np.abs(np.diag(mu)[:, None] - lam[None, :]))
    Yr = Y[:, col]
    return Yr.conj().T / np.sum(Yr.conj() * X, axis=0)[:, None]


def test_modal_maps_are_the_full_paper_maps_on_the_retained_modes(modal, full):
    """Eq. (24) is the projection of the first-order system onto the retained modes, and the
    feedback ``F z_c`` acts through the controlled modes only, so over one subinterval
    (before re-projection) the modal maps are exactly the full paper-scheme maps seen through
    the retained modes: ``P Phi X_r``, ``P g``, ``P G_D`` with ``P`` from LAPACK's left
    eigenvectors, open and closed loop (the offsets ``v2`` included). Measured 5e-9 of each
    map's largest entry (eigenvector condition numbers reach ~1e6); tol 1e-7. A flipped
    offset sign changes ``g_cl`` by its own size."""
    assert full.controller is modal.controller and full.plant.modes is modal.plant.modes    # the design reused
    cm = modal.plant.modes
    r = slice(0, 2 * modal.controller.n_controlled + 4)     # the 5 retained pairs
    assert modal.plant.Phi.shape[-1] == r.stop
    for k in range(S):
        X = cm.X[k][:, r]
        P = _modal_coordinates(modal.plant.Ssys[k], X)
        pairs = ((P @ full.plant.Phi[k] @ X, modal.plant.Phi[k]), (P @ full.plant.gQ[k], modal.plant.gQ[k]),
                 (P @ full.plant.GD[k], modal.plant.GD[k]), (P @ full.Phi_cl[k] @ X, modal.Phi_cl[k]),
                 (P @ full.g_cl[k], modal.g_cl[k]))
        for i, (want, got) in enumerate(pairs):
            assert got.shape == want.shape, (k, i)
            assert np.max(np.abs(got - want)) <= 1e-7 * np.max(np.abs(want)), (k, i)
    # the offsets matter: without them the closed-loop load term would be far off
    assert np.max(np.abs(modal.g_cl - modal.plant.gQ)) > 0.1 * np.max(np.abs(modal.g_cl))


def _assert_first_order_of_mid_angles(model, plant, omega, S):
    mid = (np.arange(S) + 0.5) * 2 * np.pi / S
    sys_ = assemble(model, mid, omega, model.cfg.model.damping, model.cfg.model.damping_ratio)
    N = model.n_dof
    Ssys, G = plant.Ssys, plant.Ainv_D
    top = np.concatenate([sys_.M @ Ssys[:, :N], sys_.M @ G[:, :N]], axis=2)
    want = -np.concatenate([sys_.C, sys_.K, sys_.D_a], axis=2)
    assert np.max(np.abs(top - want)) <= 1e-12 * np.max(np.abs(want))
    np.testing.assert_array_equal(Ssys[:, N:], np.broadcast_to(np.eye(2 * N)[:N], (S, N, 2 * N)))
    np.testing.assert_array_equal(G[:, N:], 0.0)


def test_plants_carry_the_first_order_system_of_the_mid_angles(model, modal, full, radau, paper_cfg):
    """The plants of both paths and schemes store eq. (20) frozen at each subinterval's
    mid-angle ``(k + 1/2) 2 pi / S``: ``M q'' = -C q' - K q - D_a v`` in the velocity rows,
    ``q' = q'`` in the displacement rows (measured 4e-16 of the largest term; tol 1e-12);
    also for a second design (8 subintervals) reused on the same model after the first."""
    assert radau.plant.subintervals == 360 and radau.plant.steps_per_map == 1     # maps between samples
    for plant in (modal.plant, full.plant, radau.plant):
        _assert_first_order_of_mid_angles(model, plant, paper_cfg.operation.crank_speed, S)
    other = precompute(model, Propagation.of(paper_cfg, 8, control=True, path="modal"))
    again = precompute(model, Propagation.of(paper_cfg, 8, control=True, path="full", scheme="paper"),
                       design=(other.plant.modes, other.controller))
    _assert_first_order_of_mid_angles(model, again.plant, paper_cfg.operation.crank_speed, 8)


@pytest.mark.parametrize("loop", ["open", "closed"])
def test_modal_steady_cycle_is_periodic_and_cycles_agree_with_the_march(modal, loop):
    """The steady state (dense monodromy, as the paper does) is a fixed point of one cycle:
    marched from it, the response ends where it started (measured 4e-12 of the peak; tol
    1e-9); and the cycle map (re-projection at every boundary, the closing one included)
    equals the march's end state over two cycles (measured equal; tol 1e-9), and the
    monodromy pair ``(Phi, y_p)`` gives the same cycle (measured 6e-16)."""
    prop = modal.plant if loop == "open" else modal
    ss = steady_state(prop)
    r = ss.response
    for a in (r.q, r.dq):
        assert np.max(np.abs(a[-1] - a[0])) <= 1e-9 * np.max(np.abs(a)), loop
    x0 = prop.physical_state(ss.y0) * 0.5      # off the steady cycle: a decaying transient
    marched = march(prop, 2, y0=x0)
    y = prop.cycle(prop.cycle(prop.initial_state(x0)))
    end = prop.physical_state(y)
    N = prop.n_dof
    for got, want in ((end[N:], marched.q[-1]), (end[:N], marched.dq[-1])):
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want)), loop
    Phi, yp = prop.monodromy()
    np.testing.assert_allclose(Phi @ prop.initial_state(x0) + yp, prop.cycle(prop.initial_state(x0)),
                               rtol=0, atol=1e-9 * np.max(np.abs(yp)))


def test_modal_loop_saturated_at_a_vanishing_limit_is_the_open_loop(modal):
    """Every subinterval saturates at a 1e-9 V limit and is propagated open loop with that
    voltage held: the response is the open loop's within the response to 1e-9 V (measured
    1.1e-12 of the peak; tol 1e-9 of the peak: the loop's voltages are ~100 V, so 1e-9 V
    moves the response by ~1e-11 of it). Unlimited, the loop differs from the open loop by
    86 % of the peak."""
    lim = 1e-9
    sat = march(modal, 1, limit=lim)
    ol = march(modal.plant, 1)
    assert np.all(sat.saturated[:-1])
    assert np.max(np.abs(sat.q - ol.q)) <= 1e-9 * np.max(np.abs(ol.q))
    # the loop without the limit is not the open loop
    assert np.max(np.abs(march(modal, 1).q - ol.q)) > 1e-3 * np.max(np.abs(ol.q))


def test_modal_path_refuses_retained_modes_that_are_not_pairs(model, paper_cfg):
    """With stiffness-proportional damping the high modes are overdamped (real eigenvalues):
    retaining all N modes is refused with a NumericalError naming the pairs; the same
    settings with the 5 lowest modes (all underdamped) are accepted."""
    st = Propagation(subintervals=4, crank_speed=paper_cfg.operation.crank_speed, damping="stiffness",
                     damping_ratio=0.3, retained=model.n_dof, path="modal")
    mid = (np.arange(4) + 0.5) * 2 * np.pi / 4
    cm = complex_modes(assemble(model, mid, st.crank_speed, damping="stiffness", ratio=0.3))
    assert np.min(cm.n_pairs) < model.n_dof      # the premise: some modes are real
    with pytest.raises(NumericalError, match="underdamped modes"):
        precompute(model, st)
    assert precompute(model, replace(st, retained=5)).n_states == 10


def test_closed_loop_poles_keep_each_slot_on_its_open_loop_mode(modal, full, radau):
    """``closed_loop_poles`` is ordered like the open-loop modes: the uncontrolled slots are
    the open-loop eigenvalues themselves, and each controlled slot holds the controller's
    pole that replaced that mode, in the same half-plane (a conjugate in the slot would put
    +i omega and -i omega in each other's place)."""
    nc2 = 2 * modal.controller.n_controlled
    for prop in (modal, full, radau):
        lam = prop.plant.modes.lam
        poles = closed_loop_poles(prop)
        np.testing.assert_array_equal(poles[:, nc2:], lam[:, nc2:poles.shape[1]])
        assert np.all(np.sign(poles[:, :nc2].imag) == np.sign(lam[:, :nc2].imag))
        for k in range(S):     # each slot holds the controller pole nearest its open-loop mode
            d = np.abs(lam[k, :nc2, None] - prop.controller.closed_poles[k][None, :])
            np.testing.assert_array_equal(poles[k, :nc2], prop.controller.closed_poles[k][np.argmin(d, axis=1)])


def test_pole_bookkeeping_needs_a_designed_controller(modal):
    """Open-loop propagators have no controller: a clear InputError, not an AttributeError."""
    with pytest.raises(InputError, match="designed controller"):
        closed_loop_poles(modal.plant)
    with pytest.raises(InputError, match="designed controller"):
        min_uncontrolled_damping(modal.plant)


def test_min_uncontrolled_damping_over_every_subinterval(modal, full):
    """``every=1`` samples every subinterval: the smallest damping ratio of the uncontrolled
    modes equals the full closed loop's spectrum (less the controller's poles) minimised over
    all 20 subintervals (measured 6e-15; tol 1e-12), for the modal and the full path, and by
    default over every 10th. The minimum is at subinterval 19 (odd, not 0: a coarser sampling
    misses it by 6.5e-6)."""
    d = np.empty(S)
    for k in range(S):
        spec = np.linalg.eigvals(full.plant.Ssys[k] + full.plant.Ainv_D[k] @ full.Fy[k])
        _, cc = linear_sum_assignment(np.abs(full.controller.closed_poles[k][:, None] - spec[None, :]))
        rest = np.delete(spec, cc)
        d[k] = np.min(-rest.real / np.abs(rest))
    assert np.argmin(d) % 2 == 1
    for prop in (modal, full):
        assert abs(min_uncontrolled_damping(prop, every=1) - d.min()) <= 1e-12
        assert abs(min_uncontrolled_damping(prop) - d[::10].min()) <= 1e-12   # the default: every 10th


def test_min_uncontrolled_damping_removes_the_controlled_pair_not_a_neighbour():
    """A synthetic spectrum: a controlled pair -1 +- 10i (damping 0.1) next to a barely damped
    uncontrolled pair -0.001 +- 10.5i. The smallest uncontrolled damping is the neighbour's,
    0.001 / |-0.001 + 10.5i|, even though the neighbour lies within the controlled pair's
    decay rate of its conjugate's mirror image."""
    ctl = np.array([-1 + 10j, -1 - 10j])
    lam = np.array([-1 + 10j, -1 - 10j, -0.001 + 10.5j, -0.001 - 10.5j, -5 + 300j, -5 - 300j])
    Ssys = np.diag(lam)[None]
    prop = SimpleNamespace(plant=SimpleNamespace(Ssys=Ssys), controller=SimpleNamespace(open_poles=ctl[None]))
    assert min_uncontrolled_damping(prop, every=1) == pytest.approx(0.001 / abs(-0.001 + 10.5j), rel=1e-12)
