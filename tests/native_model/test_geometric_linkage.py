"""Geometric stiffness in the linkage model (``model.geometric_stiffness``)."""

from __future__ import annotations

import numpy as np
import pytest

from native_model import geometric as gs
from native_model.assembly import assemble, build_model
from native_model.errors import InputError
from native_model.parameters import config_from_dict, with_overrides
from native_model.simulation import Propagation, precompute, steady_state


def _cfg(paper_cfg, setting, rpm=398.0):
    return with_overrides(paper_cfg, model={"geometric_stiffness": setting, "damping": "stiffness"},
                          operation={"crank_speed_rpm": rpm})


def test_default_is_the_papers_ked_and_bad_values_are_input_errors(paper_cfg):
    assert paper_cfg.model.geometric_stiffness == "none"
    data = paper_cfg.model_dump()
    data["model"]["geometric_stiffness"] = "yes"
    with pytest.raises(InputError, match="geometric_stiffness"):
        config_from_dict(data)


def test_quasi_static_adds_the_element_geometric_stiffness_of_the_static_strains(paper_cfg):
    """``K(quasi_static) - K(none) = sum_e R^T eps_e K_geo_e R`` with ``eps`` the element
    strains of ``K_structural q = P``: the assembled structure term against the element-wise
    product (independent code paths, round-off)."""
    ang = np.radians([0.0, 77.0, 200.0])
    none = build_model(_cfg(paper_cfg, "none"))
    qs = build_model(_cfg(paper_cfg, "quasi_static"))
    w = qs.cfg.operation.crank_speed
    s0, s1 = assemble(none, ang, w, damping="none"), assemble(qs, ang, w, damping="none")
    q = np.linalg.solve(s0.K_structural, s0.P[..., None])[..., 0]
    eps = gs.element_strains(none, q, ang)
    rng = np.random.default_rng(3)
    x = rng.standard_normal((ang.size, none.n_dof))
    lhs = np.einsum("nij,nj->ni", s1.K - s0.K, x)
    rhs = gs.geometric_force(none, x, ang, eps)
    assert np.abs(lhs - rhs).max() <= 1e-10 * np.abs(rhs).max()
    # the static axial strains are those of K q = P: P(theta) scales with speed^2 at a fixed angle
    q2 = np.linalg.solve(s0.K_structural, assemble(none, ang, 2 * w, damping="none").P[..., None])[..., 0]
    assert np.abs(gs.element_strains(none, q2, ang) - 4 * eps).max() <= 1e-10 * np.abs(eps).max()


def _mid(model, q, S):
    ang = np.arange(S + 1) * 2 * np.pi / S
    return np.einsum("nij,nj->ni", model.outputs.coupler_midpoint.at(ang), q)


def test_dynamic_fixed_point_is_the_model_with_its_own_strains(paper_cfg):
    """The dynamic steady cycle (lagged-force iteration on the quasi-static propagators)
    against the direct construction: propagators rebuilt with the converged strain table.
    Both discretise the same model with O(dt^2) errors of their own (force held at
    subinterval mid values vs matrices at mid strains): the difference must fall at rate 2
    under S -> 2S (measured 2.03) and be below 1.2e-3 of the peak at S = 360 (measured 9.8e-4).
    The held force's mid angles shifted by one subinterval either way (an O(dt) error) give
    2.8e-3 and 3.8e-3 at S = 360. About 4 s, so not marked slow (it is in the mutation test
    selection)."""
    cfg = _cfg(paper_cfg, "dynamic")
    model = build_model(cfg)
    diffs = []
    for S in (180, 360):
        sol = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S), tol=1e-9)
        assert sol.change[0] < 1e-9
        direct = steady_state(precompute(gs.with_strains(model, sol.strains), Propagation.of(model.cfg, S, scheme="paper")))
        a, b = _mid(model, sol.result.response.q, S), _mid(model, direct.response.q, S)
        diffs.append(np.abs(a - b).max() / np.abs(b).max())
    assert diffs[-1] < 1.2e-3
    assert np.log2(diffs[0] / diffs[1]) == pytest.approx(2.0, abs=0.3)
