"""``flexlink simulate`` with ``model.geometric_stiffness = "dynamic"``: the study's steady cycle
is the fixed point of ``strains -> response -> strains``, and a fixed point that does not
converge is a numerical failure (exit 3, one line)."""

import numpy as np
import pytest

from crosscheck import cli
from native_model import geometric as gs
from native_model.errors import InputError
from native_model.parameters import default_config_path, with_overrides
from native_model.simulation import Propagation, march
from native_model.study import run_study

#: Subintervals per cycle (the default; the study's step-doubling estimate also runs S/2 =
#: 180). The fixed point's property (strains reproduce themselves) holds at any S where it
#: converges: at S = 90 the explicit held-force iteration does not (measured).
S = 360


def _one_more_iteration(model, strains_q, prop, corr, ang):
    """Strains of the periodic cycle whose held force uses `strains_q` = (q, strains)."""
    q, strains = strains_q
    p = corr.applied(prop, q, strains)
    Phi, yp = p.monodromy()
    y0 = np.linalg.solve(np.eye(Phi.shape[0]) - Phi, yp)
    r = march(p, 1, None, y0=y0)
    return gs.element_strains(gs._base(model), r.q, ang), r


@pytest.fixture(scope="module")
def dynamic_study(paper_cfg):
    cfg = with_overrides(paper_cfg, model={"geometric_stiffness": "dynamic", "damping": "stiffness"})
    return cfg, run_study(cfg, "off", cycles=2, subintervals=S)


def test_study_steady_cycle_is_the_fixed_point(dynamic_study):
    """The strains of the study's converged steady cycle reproduce themselves: one more
    iteration (held force from that cycle's own q and strains) changes them by less than
    the stated tolerance, and its coupler midpoint by < 1e-5 of the peak (the map contracts:
    measured ratio of successive changes ~0.2-0.3). The deliberate defect — the quasi-static
    strains, where the iteration starts — changes by far more than the tolerance. The study's
    cycle equals the paper scheme's dynamic steady cycle (``dynamic_steady_state``) to the
    fixed-point tolerance."""
    cfg, st = dynamic_study
    case = st.cases["uncontrolled"]
    fixed = case.metrics["geometric_stiffness_fixed_point"]
    assert fixed["converged"] and fixed["steady_strain_change"] < gs.FIXED_POINT_TOL
    assert st.settings["geometric_stiffness"] == "dynamic" and st.settings["scheme"] == "paper"

    model = st.model
    base, ang, qs, prop, corr = gs._quasi_static_start(model, Propagation.of(model.cfg, S, path="full"))
    ss_q = gs.dynamic_steady_state(model, Propagation.of(model.cfg, S)).result.response.q
    own = gs.element_strains(base, ss_q, ang)
    again, r = _one_more_iteration(model, (ss_q, own), prop, corr, ang)
    assert gs._relative_change(again, own) < gs.FIXED_POINT_TOL
    peak = np.abs(case.steady_coupler_mid).max()
    Cmid = model.outputs.coupler_midpoint.sampled(S)
    mid_again = np.einsum("nij,nj->ni", Cmid[np.arange(S + 1) % S], r.q)
    assert np.abs(mid_again - case.steady_coupler_mid).max() < 1e-5 * peak
    assert np.abs(case.steady_coupler_mid - np.einsum("nij,nj->ni", Cmid[np.arange(S + 1) % S], ss_q)).max() \
        < 1e-5 * peak

    start = qs.strains[np.arange(ang.size) % qs.strains.shape[0]]
    Phi, yp = prop.monodromy()
    q0 = march(prop, 1, None, y0=np.linalg.solve(np.eye(Phi.shape[0]) - Phi, yp)).q
    moved, _ = _one_more_iteration(model, (q0, start), prop, corr, ang)
    assert gs._relative_change(moved, start) > 100 * gs.FIXED_POINT_TOL


def test_non_converging_fixed_point_exits_3(paper_cfg, tmp_path, monkeypatch, capsys):
    """An iteration cap of 1 cannot meet the tolerance: ``simulate`` exits 3 with one line
    and writes nothing."""
    cfg_path = tmp_path / "dyn.toml"
    text = default_config_path().read_text(encoding="utf-8")
    text = text.replace('geometric_stiffness = "none"', 'geometric_stiffness = "dynamic"')
    cfg_path.write_text(text.replace('damping = "modal"', 'damping = "stiffness"'))
    monkeypatch.setattr(gs, "FIXED_POINT_MAX", 1)
    out = tmp_path / "out"
    code = cli.main(["simulate", "--config", str(cfg_path), "--control", "off", "--cycles", "1",
                     "--subintervals", str(S), "--out", str(out), "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1 and "dynamic geometric stiffness" in err[0] and "iterations" in err[0], err
    assert not out.exists()


def test_dynamic_refuses_the_controlled_case(paper_cfg):
    """The controlled case is not iterated with ``dynamic``: refused before computing (exit 2)."""
    cfg = with_overrides(paper_cfg, model={"geometric_stiffness": "dynamic"})
    with pytest.raises(InputError, match="--control off"):
        run_study(cfg, "both")
