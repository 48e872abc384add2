"""The dynamic geometric-stiffness steady cycle by Radau collocation (``dynamic_steady_cycle``)."""

from __future__ import annotations

import numpy as np
import pytest

from native_model import geometric as gs
from native_model.assembly import build_model
from native_model.errors import InputError
from native_model.parameters import with_overrides
from native_model.simulation import Propagation


def _model(paper_cfg, damping="stiffness"):
    cfg = with_overrides(paper_cfg, model={"geometric_stiffness": "dynamic", "damping": damping},
                         operation={"crank_speed_rpm": 398.0})
    return build_model(cfg)


def _mid(model, q):
    n = q.shape[0] - 1
    return np.einsum("nij,nj->ni", model.outputs.coupler_midpoint.sampled(n), q[:-1])


@pytest.mark.slow
def test_radau_fixed_point_converges_and_agrees_with_the_paper_schemes(paper_cfg):
    """Two discretisations of the same dynamic model (paper mesh, 398 rpm). The Radau fixed
    point (strains at the collocation stages) converges at high order in its steps (measured
    9.9e-4 at 90 and 3.4e-5 at 180 steps against 360: rate 4.9, scheme order 5). The paper
    scheme's lagged-force fixed point (2nd order) approaches it under S = 360 -> 720 -> 1440:
    11 %, 3.1 %, 0.56 % of the peak (factors 3.5 and 5.6 per doubling, pre-asymptotic like the
    paper scheme without geometric stiffness, which is 0.29 % off at S = 1440 here)."""
    model = _model(paper_cfg)
    radau = {}
    for n in (90, 180, 360):
        sol = gs.dynamic_steady_cycle(model, Propagation.of(model.cfg, n), tol=1e-9)
        assert sol.change[0] < 1e-9 and sol.result.floquet_max_abs < 1.0
        radau[n] = _mid(model, sol.result.response.q)          # 360 samples (1 degree) each
    ref = radau[360]
    scale = np.abs(ref).max()
    e90, e180 = (np.abs(radau[n] - ref).max() / scale for n in (90, 180))
    assert np.log2(e90 / e180) >= 4.0 and e180 < 1e-4
    paper = {}
    for S in (360, 720, 1440):
        q = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S), tol=1e-9).result.response.q    # boundaries (S + 1)
        paper[S] = _mid(model, q)[:: S // 180]                                # every 2 degrees
    diffs = [np.abs(paper[S] - ref[::2]).max() / scale for S in (360, 720, 1440)]
    assert diffs[0] > 3 * diffs[1] and diffs[1] > 3 * diffs[2] and diffs[2] < 1e-2, diffs


def test_radau_fixed_point_needs_sparse_damping(paper_cfg):
    modal = _model(paper_cfg, "modal")
    with pytest.raises(InputError, match="damping"):
        gs.dynamic_steady_cycle(modal, Propagation.of(modal.cfg, 60))


def test_radau_transient_from_rest_reaches_the_radau_steady_cycle(paper_cfg):
    """Two computations of the same discrete dynamic model: marching from rest cycle by cycle
    (quasi-static steps, the rest of the geometric stiffness as stage forces) and the fixed
    point of the periodic cycle (stage strains in the step matrices, Newton-Krylov). After n
    cycles with |mu_max|^n < 1e-6 the marched cycle equals the periodic one to 1e-5 of the
    peak (fixed points converged to 1e-9)."""
    model = _model(paper_cfg)
    steady = gs.dynamic_steady_cycle(model, Propagation.of(model.cfg, 120), tol=1e-9)
    n = int(np.ceil(np.log(1e-6) / np.log(steady.result.floquet_max_abs)))
    assert 5 <= n <= 60
    qs = gs.QuasiStaticSteps.of(model, Propagation.of(model.cfg, 120))
    run = gs.dynamic_transient(qs, n, tol=1e-9)
    assert len(run.iterations) == n and max(run.change) < 1e-9
    a, b = _mid(model, run.result.q[-361:]), _mid(model, steady.result.response.q)
    assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max()
    # the first cycle from rest is far from it (the transient the march resolves)
    first = _mid(model, run.result.q[:361])
    assert np.abs(first - b).max() > 0.1 * np.abs(b).max()
