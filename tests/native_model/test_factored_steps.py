"""The banded Radau steps (:class:`~native_model.collocation.FactoredSteps`) and the
Newton-Krylov periodic solve that applies them.

External truths: the dense step maps of the same collocation equations
(:func:`~native_model.collocation.radau_maps`, built from :func:`~native_model.assembly.assemble`
by a separate code path: dense stage matrices, one dense solve per step), and the eigenvalues
of the dense monodromy matrix.
"""

import dataclasses

import numpy as np
import pytest

import native_model.simulation as sim
from native_model import collocation as col
from native_model.assembly import build_model
from native_model.parameters import with_overrides
from native_model.simulation import FactoredOpenLoop, MapOpenLoop, Propagation, precompute, steady_state

#: Steps per cycle of these tests (small: the dense maps and monodromy are formed).
STEPS = 60
#: Relative agreement of one factored step with the dense step map: round-off of the stiff
#: stage systems (cond(J) ~ 1e9 on mesh 4 at 120 steps), measured <= 9e-12 per part (q', q)
#: on the paper mesh; 1e-10 leaves a factor 10.
STEP_RTOL = 1e-10


@pytest.fixture(scope="module")
def stiff(paper_cfg):
    """The paper mesh with stiffness-proportional damping (sparse: factored steps)."""
    cfg = with_overrides(paper_cfg, model={"damping": "stiffness"})
    return cfg, build_model(cfg)


def _step_mismatch(fac: FactoredOpenLoop, maps: MapOpenLoop, y0: np.ndarray) -> float:
    """Largest relative difference (per part q', q, end and stage states) between a factored
    step and the dense step map, from perturbed physical states with a held input."""
    rng = np.random.default_rng(1)
    N = fac.n_dof
    worst = 0.0
    for k in (0, 17, STEPS - 1):
        x = y0 * (1 + 0.5 * rng.standard_normal(y0.shape))
        v = 50.0 * rng.standard_normal(fac.n_inputs)
        end, stages = fac.steps.advance(k, x, v=v)
        ref_end = maps.Phi[k] @ x + maps.gQ[k] + maps.GD[k] @ v
        ref_stages = maps.stage[k] @ x + maps.stage_g[k] + maps.stage_G[k] @ v
        for a, b in ((end, ref_end), (stages, ref_stages)):
            for part in (slice(0, N), slice(N, 2 * N)):
                worst = max(worst, np.max(np.abs(a[..., part] - b[..., part])) / np.max(np.abs(b[..., part])))
    return worst


def test_factored_step_equals_the_dense_step_map(stiff):
    """One banded step (stage matrices from the lincomb coefficients, banded LU, the stage
    relations as one sparse map) gives the end state and the two inner stage states of the
    dense step maps of the same collocation equations, with a held input, to round-off."""
    cfg, model = stiff
    fac = precompute(model, Propagation.of(cfg, STEPS))
    maps = precompute(model, Propagation.of(cfg, STEPS, explicit_maps=True))
    assert isinstance(fac, FactoredOpenLoop) and isinstance(maps, MapOpenLoop)
    assert _step_mismatch(fac, maps, steady_state(fac).y0) <= STEP_RTOL


def test_factored_step_check_sees_a_wrong_coefficient(stiff, monkeypatch):
    """The same check fails when the factored steps are built with (A^2)_ij off by 1e-6
    relative (stage matrices and stage relations both): the mismatch is far above round-off."""
    cfg, model = stiff
    maps = precompute(model, Propagation.of(cfg, STEPS, explicit_maps=True))
    good = precompute(model, Propagation.of(cfg, STEPS))
    monkeypatch.setattr(col, "RADAU_A2", col.RADAU_A2 * (1 + 1e-6))
    bad = precompute(model, Propagation.of(cfg, STEPS))
    monkeypatch.undo()
    assert _step_mismatch(bad, maps, steady_state(good).y0) > 100 * STEP_RTOL


def _multiplier_error(cfg, model) -> float:
    p = precompute(model, Propagation.of(cfg, STEPS))
    Phi, _ = p.monodromy()
    mu = np.max(np.abs(np.linalg.eigvals(Phi)))
    return abs(steady_state(p).floquet_max_abs - mu) / mu


def test_dominant_multiplier_is_converged_past_the_periodic_solve(stiff):
    """At 200 rpm GMRES reaches its residual before the dominant Ritz pair has converged:
    the Arnoldi process goes on until the pair's residual |h_{m+1,m} s_m| is below
    RITZ_RTOL |theta| (1e-10). The largest multiplier then equals the dense monodromy's to
    1e-8 relative (eigenvalue error <= condition x residual; measured 6e-11)."""
    cfg, _ = stiff
    cfg = with_overrides(cfg, operation={"crank_speed_rpm": 200.0})
    assert _multiplier_error(cfg, build_model(cfg)) <= 1e-8


def test_multiplier_check_sees_a_stop_at_the_gmres_residual(stiff, monkeypatch):
    """Without the Ritz-pair test (stopping at the GMRES residual alone) the same check fails
    (measured 7.7e-5 relative)."""
    cfg, _ = stiff
    cfg = with_overrides(cfg, operation={"crank_speed_rpm": 200.0})
    monkeypatch.setattr(sim, "RITZ_RTOL", np.inf)
    assert _multiplier_error(cfg, build_model(cfg)) > 1e-6


def _dense_output_mismatch(prop: FactoredOpenLoop, y0: np.ndarray, cycles: int = 2) -> float:
    """Largest difference (relative to the peak) between ``march``'s samples and each step's
    collocation polynomial (Lagrange cubic through the step's start, inner stages and end,
    :func:`~native_model.collocation.lagrange_weights` at the sample's position), with the
    nodes from stepping :meth:`FactoredSteps.advance` here."""
    r = sim.march(prop, cycles, y0=y0)
    S, per, N = prop.subintervals, prop.samples_per_cycle, prop.n_dof
    pos = np.arange(per) * S / per                          # sample position in steps
    x, q = y0, np.empty((cycles * per, N))
    for c in range(cycles):
        for k in range(S):
            end, stages = prop.steps.advance(k, x)
            at = np.flatnonzero(np.floor(pos + 1e-9).astype(int) == k)
            w = col.lagrange_weights(pos[at] - k)
            q[c * per + at] = w @ np.stack([x, stages[0], stages[1], end])[:, N:]
            x = end
    return np.max(np.abs(r.q[:-1] - q)) / np.max(np.abs(q))


def test_march_samples_are_the_collocation_polynomials(stiff):
    """March's dense output (all samples of a cycle at once) is, sample by sample, the
    collocation polynomial of the step holding it, over two cycles from rest (round-off:
    measured 2e-16)."""
    cfg, model = stiff
    prop = precompute(model, Propagation.of(cfg, 45))
    assert _dense_output_mismatch(prop, np.zeros(prop.n_states)) <= 1e-12


def test_dense_output_check_sees_samples_on_the_wrong_step(stiff):
    """The same check fails when each sample is taken from the next step's polynomial."""
    cfg, model = stiff
    prop = precompute(model, Propagation.of(cfg, 45))
    bad = dataclasses.replace(prop, sample_step=np.minimum(prop.sample_step + 1, prop.subintervals - 1))
    assert _dense_output_mismatch(bad, np.zeros(prop.n_states)) > 1e-3


def _cycle_mismatch(cycled: FactoredOpenLoop, stepped: FactoredOpenLoop, x: np.ndarray) -> float:
    """Largest difference between ``cycled.steps.cycle`` (the two-buffer loop) and stepping
    ``stepped.steps.advance`` through a cycle, with and without the load."""
    worst = 0.0
    for homogeneous in (False, True):
        y = x
        for k in range(stepped.subintervals):
            y, _ = stepped.steps.advance(k, y, homogeneous=homogeneous, stages=False)
        worst = max(worst, float(np.max(np.abs(cycled.steps.cycle(x, homogeneous) - y))))
    return worst


def test_cycle_is_the_stepping_of_advance(stiff):
    """One cycle of the open loop by the two-buffer loop is exactly (bitwise: the same
    operations) the end state of stepping :meth:`FactoredSteps.advance` through the cycle."""
    cfg, model = stiff
    prop = precompute(model, Propagation.of(cfg, STEPS))
    assert _cycle_mismatch(prop, prop, steady_state(prop).y0) == 0.0


def test_cycle_check_sees_a_wrong_step(stiff):
    """The same check fails when the loop's steps have one L_k off by 1e-6 relative."""
    cfg, model = stiff
    prop = precompute(model, Propagation.of(cfg, STEPS))
    L = prop.steps.L_data.copy()
    L[7] *= 1 + 1e-6
    bad = dataclasses.replace(prop, steps=dataclasses.replace(prop.steps, L_data=L))
    y0 = steady_state(prop).y0
    assert _cycle_mismatch(bad, prop, y0) > 1e-9 * np.max(np.abs(y0))
