"""Generated element code: numerically equal to a fresh CasADi derivation; ``codegen --check``.

Generated code is compared *numerically* (PyDy style), never as text, except in the
byte-for-byte staleness check that ``flexlink codegen --check`` is about.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from crosscheck.commands import codegen as command
from native_model._generated import element_terms
from native_model.element import element_constants, geometric_stiffness, local_matrices
from native_model.symbolic import appendix, codegen
from native_model.symbolic.derive import element_oracle, tangent_stiffness_oracle
from native_model.symbolic.sample import random_element, random_motion


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("make", appendix.GENERATED, ids=lambda m: m.__name__)
def test_generated_numpy_equals_casadi_function(make):
    """Every generated function, on a batch of random inputs, equals the CasADi Function it
    was printed from. Same operations in the same order, so only the last bit may differ
    (NumPy vs CasADi's own evaluation of e.g. x**2): 1e-14 relative per output."""
    f = make()
    rng = np.random.default_rng(7)
    n = 25
    args = [rng.uniform(0.5, 1.5, n) for _ in range(f.n_in())]
    # spans: put x2 > x1 where the function has both (not needed for exactness, but physical)
    names = f.name_in()
    if "x1" in names and "x2" in names:
        i1, i2 = names.index("x1"), names.index("x2")
        args[i1], args[i2] = 0.4 * args[i1], 0.5 + 0.6 * args[i2]
    got = getattr(element_terms, f.name())(*args)
    for k in range(f.n_out()):
        ref = np.array([np.array(f(*(a[j] for a in args))[k]) for j in range(n)])
        assert _rel(got[k].reshape(n, -1), ref.reshape(n, -1)) < 1e-14, f.name_out(k)


@functools.lru_cache(maxsize=None)
def _oracle(act, sen):
    return element_oracle(3, act, sen)


@pytest.mark.parametrize("act,sen", [("reverse", "reverse"), ("same", "same")])
@pytest.mark.parametrize("seed", [11, 12])
def test_runtime_element_equals_lagrangian_oracle(act, sen, seed):
    """element_constants + local_matrices (generated code) against Lagrange's equation applied
    to the paper's T and W by CasADi. Both exact integrals; 1e-12 relative: rounding only."""
    rng = np.random.default_rng(seed)
    el = random_element(rng, act, sen)
    mot = random_motion(rng)
    ref = _oracle(act, sen)(**el.oracle_inputs(), **mot)
    c = element_constants(*el.runtime_args())
    M, C, K, P = local_matrices(c, *(np.array([mot[k]]) for k in ("theta", "dtheta", "ddtheta", "ddX0", "ddY0")))
    for name, value in {"M": M[0], "C": C[0], "K": K[0], "P": P[0], "d_a": c.d_a, "G_a": c.G_a,
                        "d_s": c.d_s}.items():
        assert _rel(value, np.array(ref[name]).reshape(np.shape(value))) < 1e-12, name


@pytest.mark.parametrize("sen", ["reverse", "same"])
def test_geometric_stiffness_equals_second_variation_of_the_energy(sen):
    """``K + eps0 K_geo`` (generated code) against the CasADi Hessian of the element's strain
    energy with the nonlinear strain ``U' + 1/2 V'^2`` (beam, actuator and sensor layers over
    their spans) at a state of uniform axial strain and no transverse displacement. Exact on
    both sides: 1e-12 relative (rounding). The linear K alone misses by ``eps0 K_geo``
    (~1e-2 relative here), so the check can fail."""
    rng = np.random.default_rng(21)
    el = random_element(rng, "reverse", sen)
    inp = el.oracle_inputs()
    f = tangent_stiffness_oracle(3, sen)
    c = element_constants(*el.runtime_args())
    for u1, eps0 in ((0.0, 0.013), (0.4, -0.02)):
        K_t = np.array(f(inp["L"], inp["seg"], inp["sen"], [u1, 0, 0, u1 + eps0 * el.L, 0, 0]))
        assert _rel(c.K + geometric_stiffness(c, eps0), K_t) < 1e-12
        assert _rel(c.K, K_t) > 1e-3


def test_oracle_load_does_not_depend_on_frame_velocity():
    """The absolute acceleration has no dX0, dY0 terms: the oracle's Pbar must not see them
    (the Lagrangian's velocity terms cancel exactly, up to rounding)."""
    rng = np.random.default_rng(13)
    el, mot = random_element(rng), random_motion(rng)
    f = _oracle("reverse", "reverse")
    a = np.array(f(**el.oracle_inputs(), **mot)["P"])
    b = np.array(f(**el.oracle_inputs(), **(mot | {"dX0": -5.0, "dY0": 7.0}))["P"])
    assert _rel(a, b) < 1e-13


# --- the committed files and `flexlink codegen --check` -----------------------------------------
def _args(**kw):
    return argparse.Namespace(**({"check": True, "dir": None} | kw))


def test_check_passes_on_committed_files():
    stale, note = codegen.check(codegen.PACKAGE_DIR)
    assert note is None and stale == []
    assert command.run(_args()) == 0


def test_generation_is_deterministic(tmp_path):
    a = codegen.generate(tmp_path / "a")
    b = codegen.generate(tmp_path / "b")
    assert [p.name for p in a] == [p.name for p in b]
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes(), pa.name


def test_generated_files_carry_header_and_manifest_hashes():
    manifest = json.loads((codegen.PACKAGE_DIR / codegen.MANIFEST_NAME).read_text())
    assert manifest["casadi_version"] == ca.__version__
    for name, digest in manifest["files"].items():
        data = (codegen.PACKAGE_DIR / name).read_bytes()
        assert data.startswith(b"# GENERATED FILE") and b"flexlink codegen" in data.splitlines()[0]
        assert hashlib.sha256(data).hexdigest() == digest
    assert set(manifest["generator_sources"]) == {f"native_model/{p}" for p in codegen.GENERATOR_SOURCES}


@pytest.fixture
def package_copy(tmp_path):
    dest = tmp_path / "_generated"
    shutil.copytree(codegen.PACKAGE_DIR, dest, ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def test_check_fails_naming_an_edited_file(package_copy, capsys):
    target = package_copy / codegen.MODULE_NAME
    target.write_text(target.read_text().replace("w1 = 0.5", "w1 = 0.50000001", 1))
    assert command.run(_args(dir=str(package_copy))) == 1
    err = capsys.readouterr().err
    assert codegen.MODULE_NAME in err and codegen.INIT_NAME not in err


def _other_casadi(package_copy):
    path = package_copy / codegen.MANIFEST_NAME
    manifest = json.loads(path.read_text())
    manifest["casadi_version"] = "0.0.0"
    path.write_text(json.dumps(manifest))


def test_check_skips_only_regeneration_for_another_casadi_version(package_copy, capsys):
    _other_casadi(package_copy)
    assert command.run(_args(dir=str(package_copy))) == 0
    assert "regeneration skipped" in capsys.readouterr().err


def test_another_casadi_version_does_not_bypass_the_recorded_hashes(package_copy, capsys):
    """Defect: a changed casadi_version used to skip the whole check (exit 0 on an edited file)."""
    _other_casadi(package_copy)
    (package_copy / codegen.MODULE_NAME).write_text("edited\n")
    assert command.run(_args(dir=str(package_copy))) == 1
    err = capsys.readouterr().err
    assert f"stale generated file: {package_copy / codegen.MODULE_NAME}" in err


def _flexlink_without_generated_module(*argv):
    """``flexlink ARGV`` in a fresh interpreter where the generated module cannot be imported."""
    code = ("import sys; sys.modules['native_model._generated.element_terms'] = None; "
            "from crosscheck.cli import main; sys.exit(main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)


def test_deleted_generated_file_is_a_clear_error_and_can_be_regenerated(tmp_path):
    """Defect: a deleted element_terms.py gave an ImportError traceback in every command."""
    r = _flexlink_without_generated_module("modes", "--angles", "0")
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "element_terms.py is missing" in r.stderr and "flexlink codegen" in r.stderr
    r = _flexlink_without_generated_module("codegen", "--dir", str(tmp_path / "gen"))
    assert r.returncode == 0, r.stderr
    assert codegen.check(tmp_path / "gen") == ([], None)


def test_check_reports_bad_input(tmp_path, capsys):
    assert command.run(_args(dir=str(tmp_path / "missing"))) == 2
    (tmp_path / "afile").write_text("x")
    assert command.run(_args(dir=str(tmp_path / "afile"))) == 2
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / codegen.MANIFEST_NAME).write_text("[]")
    assert command.run(_args(dir=str(tmp_path / "bad"))) == 2


def test_codegen_writes_a_fresh_folder(tmp_path):
    out = tmp_path / "gen"
    assert command.run(_args(check=False, dir=str(out))) == 0
    assert codegen.check(out) == ([], None)
