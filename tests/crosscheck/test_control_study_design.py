"""The control study's design pieces: the operating-point linearisation of the dynamic
geometric stiffness and the static recovery of the patch-end DOF from the paper-mesh DOF."""

import numpy as np
import pytest

from crosscheck.control_study import Settings, design_mesh, nonlinear_cycle, operating_point_model, recovered_state_maps
from crosscheck.scenarios import stiffness_damped, with_geometric_stiffness
from native_model.assembly import assemble, build_model
from native_model.mesh import common_dofs
from native_model.periodic_plant import boundary_angles, held_input_maps, periodic_state
from native_model.simulation import Propagation, precompute, steady_state

S, HOLD, S_DYN = 120, 2, 480


@pytest.fixture(scope="module")
def patch_ends(paper_cfg):
    """The study's design model (paper nodes + patch ends), KED, stiffness damping."""
    cfg = stiffness_damped(paper_cfg)
    return build_model(cfg, design_mesh(cfg, "patch-ends"))


def _split(model):
    m = common_dofs(model.mesh, build_model(model.cfg, "paper").mesh)
    return m, np.setdiff1d(np.arange(model.n_dof), m)


def _measured(y, m, N):
    return np.concatenate([y[:, :N][:, m], y[:, N:][:, m]], axis=1)


def test_recovery_is_exact_for_a_static_state_without_loads_on_the_recovered_dof(patch_ends):
    """Guyan's condensation is exact for ``K q = f`` with ``f_e = 0`` on the recovered DOF
    (round-off: measured 3e-13 of the state), displacements and rates alike; the maps of
    another crank angle (a quarter cycle later) miss by ~10 % (the check can fail)."""
    model = patch_ends
    m, _ = _split(model)
    N = model.n_dof
    ang = boundary_angles(S)[::HOLD]
    T = recovered_state_maps(model, ang)
    K = assemble(model, ang, model.cfg.operation.crank_speed, damping="none").K_structural
    rng = np.random.default_rng(0)
    f = np.zeros((ang.size, N, 2))
    f[:, m] = rng.standard_normal((ang.size, m.size, 2))
    q = np.linalg.solve(K, f)
    y = np.concatenate([q[..., 1], q[..., 0]], axis=1)        # rates from a second static load
    ym = _measured(y, m, N)
    scale = np.max(np.abs(y))
    assert np.max(np.abs(np.einsum("kij,kj->ki", T, ym) - y)) < 1e-11 * scale
    late = np.roll(T, -ang.size // 4, axis=0)
    assert np.max(np.abs(np.einsum("kij,kj->ki", late, ym) - y)) > 1e-2 * scale


def test_recovery_error_on_the_uncontrolled_steady_cycle(patch_ends):
    """On the uncontrolled steady cycle of the patch-ends model (the finer mesh) the DOF
    recovered from the paper-mesh DOF are off by 0.43 % RMS (measured, displacements and
    rates): what the condensation leaves out, the rigid-body inertia loads on the patch-end
    nodes (with them the error falls to 0.085 %) and their elastic inertia (of order
    ``(w_1 / w_c)^2 = 5e-4``, first free 65 Hz against 3000 Hz with the measured DOF held).
    Bounded at 1 %. The maps of a quarter cycle later miss by 70-77 % (the check can fail)."""
    model = patch_ends
    m, e = _split(model)
    N = model.n_dof
    ang = boundary_angles(S)
    T = recovered_state_maps(model, ang)
    y = periodic_state(held_input_maps(model, Propagation.of(model.cfg, S)), np.zeros((S, len(model.cfg.actuators))))[:-1]
    ym = _measured(y, m, N)

    def err(maps):
        rec = np.einsum("kij,kj->ki", maps, ym)
        return [float(np.sqrt(np.mean((rec[:, s][:, e] - y[:, s][:, e]) ** 2) / np.mean(y[:, s][:, e] ** 2)))
                for s in (slice(0, N), slice(N, 2 * N))]

    assert max(err(T)) < 0.01
    assert min(err(np.roll(T, -S // 4, axis=0))) > 0.1


def _frozen_cycle(model, v):
    """Midpoint over the steady cycle of a frozen-strain `model` under the held input `v`,
    on the paper scheme at S_DYN subintervals (the nonlinear cycle's scheme)."""
    gains = (np.zeros((S_DYN, v.shape[1], 2 * model.n_dof)), np.repeat(v, S_DYN // v.shape[0], axis=0))
    r = steady_state(precompute(model, Propagation.of(model.cfg, S_DYN, control=True, gains=gains,
                                                       scheme="paper"))).response
    return np.einsum("nij,nj->ni", model.outputs.coupler_midpoint.at(np.mod(r.crank_angle, 2 * np.pi)), r.q)


def test_operating_point_model_reproduces_the_nonlinear_cycle_of_its_input(paper_cfg):
    """The dynamic geometric stiffness linearised about a cycle (strains frozen) has that
    cycle as its own steady cycle under the same input. Two iterations from zero input on the
    paper mesh: the model carries the strains of the nonlinear cycle under the first LP
    optimum (500 V). On the same (paper) scheme at 480 subintervals its steady cycle matches
    the nonlinear one to 9e-4 of the peak (the fixed point holds the stiffness change as a
    force at mid-subinterval values: an O(dt^2) difference, measured 5.8e-3 at 240, 6x
    more). Bounded at 2e-3. The model frozen at the uncontrolled cycle (one iteration)
    misses the cycle under that input by 16 % of the peak (the check can fail)."""
    cfg = stiffness_damped(with_geometric_stiffness(paper_cfg, "dynamic"))
    base = build_model(cfg, "paper")

    def settings(iterations):
        return Settings(plant_subintervals=S, hold=HOLD, dynamic_subintervals=S_DYN,
                        operating_point_iterations=iterations)

    model, _, op = operating_point_model(base, settings(2), 500.0)
    v = op["operating_input_V"]
    assert np.max(np.abs(v)) == pytest.approx(500.0)
    sol, peak = nonlinear_cycle(base, S_DYN, v)
    r = sol.result.response
    mid_nl = np.einsum("nij,nj->ni", base.outputs.coupler_midpoint.at(np.mod(r.crank_angle, 2 * np.pi)), r.q)
    assert np.max(np.abs(_frozen_cycle(model, v) - mid_nl)) < 2e-3 * peak
    first, _, _ = operating_point_model(base, settings(1), 500.0)
    assert np.max(np.abs(_frozen_cycle(first, v) - mid_nl)) > 5e-2 * peak
