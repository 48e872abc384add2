"""The cross-check end to end (quick settings) and its ability to fail."""

import json
import subprocess
import sys

import pytest

from crosscheck import checks as ck
from crosscheck import scenarios as sc

pytestmark = pytest.mark.exudyn


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("crosscheck")
    r = subprocess.run([sys.executable, "-m", "crosscheck.cli", "crosscheck", "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=1800)
    return r, out


@pytest.mark.slow
def test_quick_crosscheck_passes_and_writes_the_report(quick_run):
    r, out = quick_run
    res = json.loads((out / "results.json").read_text())
    failed = [c for c in res["checks"] if not c["passed"]]
    assert r.returncode == 0, (failed, r.stderr[-2000:])
    assert not failed
    for c in res["checks"]:
        assert set(c) == {"name", "scenario", "value", "tolerance", "passed", "why"} and c["why"]
    assert set(res) >= {"checks", "frequencies", "responses", "timing_s", "versions"}
    assert set(res["versions"]) >= {"flexlink", "exudyn", "casadi", "numpy", "scipy"}
    for f in ("report.md", "frequencies.png", "convergence.png", "response_uncontrolled.png",
              "response_closed_loop.png", "voltages_closed_loop.png", "speed_sweep.png"):
        assert (out / f).stat().st_size > 0
    assert "[crosscheck]" in r.stderr  # progress on stderr


def test_a_stiffer_exudyn_coupler_fails_the_frequency_checks(paper_cfg):
    """The suite can fail: the Exudyn coupler 5 % stiffer in bending (thickness x 1.05^(1/3))
    must break the same-physics frequency check."""
    st = sc.Settings("test", (0, 180), (4, 8), 6, 2, 720, 1, 2000, 1, 360, (100.0,))
    h = paper_cfg.links.coupler.thickness_mm * 1.05 ** (1 / 3)
    data = paper_cfg.model_dump()
    data["links"]["coupler"]["thickness_mm"] = h
    from native_model.parameters import config_from_dict
    stiff = config_from_dict(data)
    fr = sc.frozen_frequencies(paper_cfg, st, exudyn_cfg=stiff, progress=lambda m: None)
    res = {c["name"]: c for c in ck.frequency_checks(fr)}
    assert not res["frozen_frequencies_same_physics"]["passed"]
    assert res["frozen_frequencies_common_limit"]["passed"] is False
    # and the unperturbed model passes with the same settings
    fr0 = sc.frozen_frequencies(paper_cfg, st, progress=lambda m: None)
    assert all(c["passed"] for c in ck.frequency_checks(fr0))


@pytest.mark.slow
def test_the_papers_ked_fails_the_matched_check_at_398_rpm(quick_run):
    """The matched check separates the models: at 398 rpm the native dynamic variant passes it
    and the same check applied to geometric_stiffness = none (the paper's KED) fails."""
    _, out = quick_run
    res = json.loads((out / "results.json").read_text())
    s = next(s for s in res["responses"]["speed_sweep"] if s["rpm"] == 398.0)
    assert ck.matched_steady_check(s, "dynamic", "quick")["passed"]
    assert not ck.matched_steady_check(s, "none", "quick")["passed"]


@pytest.mark.slow
def test_a_2_percent_stiffer_exudyn_coupler_fails_the_response_checks(paper_cfg):
    """The Exudyn coupler 2 % stiffer in bending (thickness x 1.02^(1/3)): the matched
    steady checks at 100 and 398 rpm must not both pass (quick sizes: mesh 2, S = 720)."""
    from dataclasses import replace

    from native_model.parameters import config_from_dict

    data = paper_cfg.model_dump()
    data["links"]["coupler"]["thickness_mm"] *= 1.02 ** (1 / 3)
    stiff = config_from_dict(data)
    st = replace(sc.QUICK, refine=())
    entries = [sc.uncontrolled_response(paper_cfg, st, rpm, progress=lambda m: None, exudyn_cfg=stiff,
                                        variants=(sc.MATCHED,)) for rpm in (100.0, 398.0)]
    results = [ck.matched_steady_check(e, sc.MATCHED, "quick") for e in entries]
    assert not all(r["passed"] for r in results), [(r["name"], r["value"]) for r in results]
