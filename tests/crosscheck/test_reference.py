"""The reference bundle: export, self-verification, the committed copy, and malformed candidates.

One bundle is exported per module (the expensive part, ~3 s); every candidate is a copy of it
with one defect, written beside it, and checked with the ``flexlink`` command line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from bundle_tools import run_verify, write_candidate

from crosscheck.cli import main
from crosscheck.commands.export_reference import export_reference
from native_model.terms import ASSEMBLY_ONLY, TERM_NAMES
from reference_bundle.files import DEFAULT_REFERENCE
from reference_bundle.spec import SPECS, TERMS_OF

#: Relative size of the perturbation that must be caught: far above the assembly tolerance
#: (1e-9) and far below anything a reviewer would notice in a printed matrix.
PERTURBATION = 1e-3


@pytest.fixture(scope="module")
def exported(tmp_path_factory, paper_cfg):
    """The paper example's bundle, exported once: (json path, document, arrays)."""
    out = tmp_path_factory.mktemp("bundle") / "paper_fourbar.json"
    export_reference(paper_cfg, out)
    meta = json.loads(out.read_text())
    with np.load(out.with_suffix(".npz"), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return out, meta, arrays


def verify(candidate, reference, capsys):
    """Run ``flexlink verify``; return (exit code, stdout, stderr)."""
    return run_verify(candidate, reference, capsys)


def test_bundle_verifies_against_itself(exported, capsys):
    path, _, _ = exported
    code, out, _ = verify(path, path, capsys)
    assert code == 0, out
    assert "all provided quantities agree" in out


def test_current_code_reproduces_committed_bundle(exported, capsys):
    """The committed, reviewed bundle is still what the code computes (all tolerances)."""
    path, _, _ = exported
    code, out, _ = verify(path, DEFAULT_REFERENCE, capsys)
    assert code == 0, out


def test_bundle_is_small_and_documented(exported):
    path, meta, arrays = exported
    size = path.stat().st_size + path.with_suffix(".npz").stat().st_size
    assert size < 3e6
    assert set(meta["quantities"]) == set(SPECS) == set(arrays)
    for name, entry in meta["quantities"].items():
        assert entry["unit"] and entry["description"], name
        assert list(arrays[name].shape) == entry["shape"], name
    assert {t for terms in TERMS_OF.values() for t in terms} == {*TERM_NAMES, *ASSEMBLY_ONLY}
    assert arrays["assembly.K"].shape == (12, 30, 30)
    assert arrays["responses.controlled.coupler_mid"].shape == (361, 2)
    assert meta["settings"]["subintervals"] == 360


@pytest.mark.parametrize("whole", sorted(TERMS_OF))
def test_terms_sum_to_the_whole(exported, whole):
    """The exported terms partition each split matrix: their sum is the matrix to round-off
    (they are computed separately, through the element code and the assembly)."""
    _, _, arrays = exported
    total = sum(arrays[f"{whole}[{t}]"] for t in TERMS_OF[whole])
    ax = SPECS[whole].scale_axes
    err = np.max(np.abs(total - arrays[whole]), axis=ax) / np.max(np.abs(arrays[whole]), axis=ax)
    assert np.max(err) < 1e-14          # measured <= 4.3e-16: summation order only


def test_one_perturbed_stiffness_entry_fails_at_assembly(exported, tmp_path, capsys):
    path, meta, arrays = exported
    K = arrays["assembly.K"].copy()
    i, j = np.unravel_index(np.argmax(np.abs(K[3])), K[3].shape)
    K[3, i, j] *= 1.0 + PERTURBATION
    cand = write_candidate(tmp_path / "cand.json", meta, dict(arrays, **{"assembly.K": K}))
    code, out, _ = verify(cand, path, capsys)
    assert code == 1
    assert "first disagreeing stage: assembly (assembly.K)" in out
    failing = [line.split()[1] for line in out.splitlines() if "  FAIL" in line]
    assert failing == ["assembly.K"]
    assert "largest difference at index [3, " in out


def test_shuffled_dof_order_with_its_names_passes(exported, tmp_path, capsys):
    path, meta, arrays = exported
    names = meta["mesh"]["dof_names"]
    N = len(names)
    perm = np.random.default_rng(8).permutation(N)          # candidate DOF i = reference perm[i]
    shuffled = {}
    for name, arr in arrays.items():
        for axis, kind in SPECS[name].dof_axes:
            idx = perm if kind == "q" else np.concatenate([perm, perm + N])
            arr = np.take(arr, idx, axis=axis)
        shuffled[name] = arr
    mesh = dict(meta["mesh"], dof_names=[names[k] for k in perm])
    cand = write_candidate(tmp_path / "cand.json", dict(meta, mesh=mesh), shuffled)
    code, out, _ = verify(cand, path, capsys)
    assert code == 0, out


def _drop_key(meta, arrays):
    meta = dict(meta)
    del meta["settings"]
    return meta, arrays


def _wrong_shape(meta, arrays):
    return meta, dict(arrays, **{"assembly.M": arrays["assembly.M"][:, :-1, :]})


def _wrong_declared_shape(meta, arrays):
    M = arrays["assembly.M"][:, :-1, :]
    q = dict(meta["quantities"])
    q["assembly.M"] = dict(q["assembly.M"], shape=list(M.shape))
    return dict(meta, quantities=q), dict(arrays, **{"assembly.M": M})


def _string_for_number(meta, arrays):
    params = json.loads(json.dumps(meta["parameters"]))
    params["operation"]["crank_speed_rpm"] = "398"
    return dict(meta, parameters=params), arrays


def _string_in_settings(meta, arrays):
    return dict(meta, settings=dict(meta["settings"], crank_speed_rad_s="41.7")), arrays


def _nan(meta, arrays):
    v2 = arrays["controller.v2"].copy()
    v2[0, 0] = np.nan
    return meta, dict(arrays, **{"controller.v2": v2})


def _declared_not_stored(meta, arrays):
    stored = {k: v for k, v in arrays.items() if k != "controller.Fx"}
    return meta, stored, meta["quantities"]


def _unknown_quantity(meta, arrays):
    K = arrays["assembly.K"]
    index = dict(meta["quantities"], **{"assembly.Kk": meta["quantities"]["assembly.K"]})
    return meta, dict(arrays, **{"assembly.Kk": K}), index


def _wrong_unit(meta, arrays):
    q = dict(meta["quantities"])
    q["frozen_modes.frequencies_hz"] = dict(q["frozen_modes.frequencies_hz"], unit="rad/s")
    return dict(meta, quantities=q), arrays


MALFORMED = {
    "missing key": (_drop_key, "field (top level): 'settings' is a required property"),
    "wrong shape": (_wrong_shape, "quantity assembly.M: array shape [12, 29, 30] differs"),
    "wrong declared shape": (_wrong_declared_shape,
                             "field quantities.assembly.M.shape: expected [12, 30, 30], got [12, 29, 30]"),
    "string for a number (parameters)": (_string_for_number,
                                         "field parameters.operation.crank_speed_rpm: expected a number"),
    "string for a number (settings)": (_string_in_settings,
                                       "field settings.crank_speed_rad_s: '41.7' is not of type 'number'"),
    "NaN": (_nan, "quantity controller.v2: contains NaN"),
    "declared but not stored": (_declared_not_stored,
                                "quantity controller.Fx: array missing from cand's npz archive"),
    "unknown quantity": (_unknown_quantity,
                         "field quantities.assembly.Kk: not a quantity of the format"),
    "wrong unit": (_wrong_unit, "field quantities.frozen_modes.frequencies_hz.unit: expected 'Hz'"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_candidate_exits_2_naming_the_field(case, exported, tmp_path, capsys):
    path, meta, arrays = exported
    make, message = MALFORMED[case]
    cand = write_candidate(tmp_path / "cand.json", *make(meta, arrays))
    code, _, err = verify(cand, path, capsys)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_truncated_json_exits_2(exported, tmp_path, capsys):
    path, meta, arrays = exported
    cand = write_candidate(tmp_path / "cand.json", meta, arrays)
    text = cand.read_text()
    cand.write_text(text[: len(text) // 2])
    code, _, err = verify(cand, path, capsys)
    assert code == 2
    assert "invalid JSON (truncated?)" in err


def test_nan_token_in_json_exits_2(exported, tmp_path, capsys):
    path, meta, arrays = exported
    cand = write_candidate(tmp_path / "cand.json", meta, arrays)
    cand.write_text(cand.read_text().replace('"damping_ratio": 0.01', '"damping_ratio": NaN', 1))
    code, _, err = verify(cand, path, capsys)
    assert code == 2
    assert "NaN is not valid JSON" in err


def test_missing_npz_exits_2(exported, tmp_path, capsys):
    path, meta, arrays = exported
    cand = write_candidate(tmp_path / "cand.json", meta, arrays)
    cand.with_suffix(".npz").unlink()
    code, _, err = verify(cand, path, capsys)
    assert code == 2
    assert "field arrays_file: cand.npz not found beside the JSON file" in err


def test_edited_npz_without_new_hash_exits_2(exported, tmp_path, capsys):
    path, meta, arrays = exported
    cand = write_candidate(tmp_path / "cand.json", meta, arrays)
    other = write_candidate(tmp_path / "other.json", meta, dict(arrays, **{"controller.v2": arrays["controller.v2"] * 2}))
    cand.with_suffix(".npz").write_bytes(other.with_suffix(".npz").read_bytes())
    code, _, err = verify(cand, path, capsys)
    assert code == 2
    assert "field arrays_sha256" in err


def test_json_report_and_conditioning_note(exported, tmp_path, capsys):
    """A mode-stage failure after a loose (but passing) assembly points back at the assembly."""
    path, meta, arrays = exported
    changed = {"assembly.K": arrays["assembly.K"] * (1 + 1e-10),
               "complex_modes.eigenvalues": arrays["complex_modes.eigenvalues"] * (1 + 1e-6)}
    cand = write_candidate(tmp_path / "cand.json", meta, dict(arrays, **changed))
    code = main(["verify", str(cand), "--reference", str(path), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 1
    assert report["first_failing_stage"] == "complex_modes"
    assert any("look at the assembly first" in d for d in report["diagnoses"])
    assert [c["quantity"] for c in report["checks"] if not c["ok"]] == ["complex_modes.eigenvalues"]
