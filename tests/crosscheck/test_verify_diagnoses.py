"""verify on partial and faulty candidates: ``not provided`` rows, ``--require``, and the
one-line diagnoses that name the cause (a model term, a sign, a DOF order, the solver, the
eigenvector scale).

The reference is the committed bundle (``test_reference.py`` checks that the code still
reproduces it). Every faulty candidate is built the way the fault arises, by a model or a
solver with that fault, not by editing the numbers to match the diagnosis.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from bundle_tools import diagnosis_lines, read_bundle, run_verify, status_of, sums_only, write_candidate
from independent_candidate import assemble_global_masses, independent_candidate, without_joint_masses

from native_model.assembly import System, build_model
from native_model.modes import first_order
from native_model.parameters import with_overrides
from native_model.reference_export import angle_stages, element_stage
from native_model.simulation import Propagation
from reference_bundle.files import DEFAULT_REFERENCE
from reference_bundle.spec import SPECS

SENSOR_QUANTITIES = ("element.d_s", "assembly.D_s", "responses.uncontrolled.sensor_voltages",
                     "responses.controlled.sensor_voltages")


@pytest.fixture(scope="module")
def reference():
    """The committed reference bundle: (path, document, arrays)."""
    return (DEFAULT_REFERENCE, *read_bundle(DEFAULT_REFERENCE))


def model_stages(cfg, meta) -> dict:
    """Element, assembly, mode and controller arrays of model `cfg` at the bundle's states."""
    model = build_model(cfg, "paper")
    st = meta["settings"]
    _, arrays = element_stage(model, np.radians(st["element_state"]["crank_angle_deg"]),
                              st["crank_speed_rad_s"])
    settings = Propagation.of(cfg, control=True, scheme="paper")
    arrays.update(angle_stages(model, settings, np.radians(st["crank_angles_deg"])))
    return sums_only(arrays)


def test_candidate_without_sensor_stages_passes_with_not_provided_rows(reference, tmp_path, capsys):
    path, meta, arrays = reference
    given = {k: v for k, v in sums_only(arrays).items() if k not in SENSOR_QUANTITIES}
    cand = write_candidate(tmp_path / "cand.json", meta, given)
    code, out, _ = run_verify(cand, path, capsys, "--require", "element", "assembly", "responses")
    assert code == 0, out
    status = status_of(out)
    assert {q for q, s in status.items() if s == "not provided"} == set(SENSOR_QUANTITIES)
    assert set(status.values()) == {"ok", "not provided"}
    assert not any("[" in q for q in status)              # no terms given: no term rows
    n = len(given) + 1                                    # + the parameters
    assert f"summary: {n} provided, {n} agree, 4 not provided" in out
    assert out.rstrip().endswith("all provided quantities agree")


def test_required_stage_missing_fails(reference, tmp_path, capsys):
    """The same check with a defect: a required stage left out gives exit 1 and says so."""
    path, meta, arrays = reference
    given = {k: v for k, v in sums_only(arrays).items() if SPECS[k].stage != "controller"}
    cand = write_candidate(tmp_path / "cand.json", meta, given)
    assert run_verify(cand, path, capsys)[0] == 0
    code, out, _ = run_verify(cand, path, capsys, "--require", "controller")
    assert code == 1
    assert "required but not provided: controller" in out


def test_zero_placeholder_is_a_failure_that_says_leave_it_out(reference, tmp_path, capsys):
    path, meta, arrays = reference
    given = dict(sums_only(arrays), **{"assembly.D_s": np.zeros_like(arrays["assembly.D_s"])})
    code, out, _ = run_verify(write_candidate(tmp_path / "c.json", meta, given), path, capsys)
    assert code == 1
    assert "all zeros: leave a quantity out to mark it not provided" in out


def test_missing_sensor_stiffening_is_named(paper_cfg, reference, tmp_path, capsys):
    """A model without eq. (4c): one diagnosis line names the term at both stages."""
    path, meta, _ = reference
    no4c = with_overrides(paper_cfg, model={"sensor_stiffening": False})
    cand = write_candidate(tmp_path / "cand.json", meta, model_stages(no4c, meta))
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    assert "first disagreeing stage: element (element.Kbar)" in out
    lines = [d for d in diagnosis_lines(out) if "sensor-stiffening" in d]
    assert lines == ["element.Kbar and assembly.K differ by exactly the sensor-stiffening term: "
                     "your model omits eq. (4c), the sensor-stiffening modulus "
                     "e31^2/(xi33T - d31^2 E) of the sensor layers"]
    assert status_of(out)["assembly.C"] == "FAIL"            # the modal damping follows K
    assert any(d.startswith("assembly.C follows the assembly.K difference") for d in
               diagnosis_lines(out))


def test_a_difference_that_is_no_term_gets_no_term_diagnosis(reference, tmp_path, capsys):
    """The defect check of the term diagnosis: one perturbed entry is no model term."""
    path, meta, arrays = reference
    K = arrays["assembly.K"].copy()
    K[3, 4, 4] *= 1.001
    cand = write_candidate(tmp_path / "c.json", meta, dict(sums_only(arrays), **{"assembly.K": K}))
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    assert not any("differ" in d and "term" in d for d in diagnosis_lines(out)), out


def test_joint_masses_outside_the_element_are_named(paper_cfg, reference, tmp_path, capsys):
    """Element sums from a code that adds the joint masses globally: the four element
    matrices differ by exactly the joint-mass term, and its assembly agrees."""
    path, meta, _ = reference
    st = meta["settings"]
    mats, names = assemble_global_masses(paper_cfg, np.radians(st["crank_angles_deg"]),
                                         st["crank_speed_rad_s"])
    _, el = element_stage(without_joint_masses(paper_cfg),
                          np.radians(st["element_state"]["crank_angle_deg"]), st["crank_speed_rad_s"])
    given = {k: el[k] for k in ("element.Mbar", "element.Cbar", "element.Kbar", "element.Pbar")}
    given.update({f"assembly.{k}": mats[k] for k in ("M", "C", "K", "P")})
    cand = write_candidate(tmp_path / "cand.json", dict(meta, mesh=dict(meta["mesh"], dof_names=names)),
                           given)
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    status = status_of(out)
    assert [q for q, s in status.items() if s == "FAIL"] == list(given)[:4]
    assert diagnosis_lines(out)[0].startswith(
        "element.Mbar, element.Cbar, element.Kbar and element.Pbar differ by exactly the "
        "joint-mass term: your model omits the joint masses")


def test_eigenvalues_from_unbalanced_qz_blame_the_solver(reference, tmp_path, capsys):
    """Exact matrices, eigenvalues from double QZ on the unscaled pencil (B, A): the
    eigenvalue stage fails and the diagnosis names the solver, not the model."""
    path, meta, arrays = reference
    given = {k: v for k, v in sums_only(arrays).items() if SPECS[k].stage == "assembly"}
    n_r = meta["settings"]["complex_pairs"]
    sys_ = System(None, 0.0, arrays["assembly.M"], arrays["assembly.C"], arrays["assembly.K"],
                  arrays["assembly.P"], arrays["assembly.D_a"], arrays["assembly.D_s"], None, "", ())
    A, B = first_order(sys_)[:2]
    lam = []
    for a, b in zip(A, B):
        x = scipy.linalg.eigvals(-b, a)                     # QZ (LAPACK ggev), no scaling
        x = x[x.imag > 0]
        lam.append(x[np.argsort(np.abs(x))][:n_r])
    given["complex_modes.eigenvalues"] = np.array(lam)
    code, out, _ = run_verify(write_candidate(tmp_path / "c.json", meta, given), path, capsys)
    assert code == 1
    assert status_of(out)["complex_modes.eigenvalues"] == "FAIL"
    assert any(d.startswith("complex_modes is off by") and "the eigen-solver is the cause" in d
               for d in diagnosis_lines(out)), out
    alone = {"complex_modes.eigenvalues": given["complex_modes.eigenvalues"]}
    code, out, _ = run_verify(write_candidate(tmp_path / "e.json", meta, alone), path, capsys)
    assert code == 1
    assert diagnosis_lines(out) == ["complex_modes is off and the assembly stage is not "
                                    "provided: give it too, so that a model difference can be "
                                    "told from a solver one"]


def _flip_actuator(meta, arrays, k):
    """The quantities of a code whose actuator `k` has the opposite voltage sign: its d_a and
    D_a columns, gain rows and commanded voltages change sign; the closed loop is the same."""
    axes = {name: SPECS[name].channel_axis[0] for name in arrays
            if SPECS[name].channel_axis and SPECS[name].channel_axis[1] == "actuator"}
    out = dict(arrays)
    for name, axis in axes.items():
        a = arrays[name].copy()
        idx = [slice(None)] * a.ndim
        idx[axis] = k
        a[tuple(idx)] *= -1.0
        out[name] = a
    return out


def test_one_reversed_actuator_sign_is_named(reference, tmp_path, capsys):
    path, meta, arrays = reference
    cand = write_candidate(tmp_path / "c.json", meta, _flip_actuator(meta, sums_only(arrays), 1))
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    line = [d for d in diagnosis_lines(out) if "negated" in d]
    assert len(line) == 1, out
    assert line[0].startswith("element.d_a, assembly.D_a, controller.Fx, controller.v2, "
                              "controller.F and responses.controlled.actuator_voltages agree "
                              "once actuator 1 (coupler.actuator) is negated")


def test_unstated_dof_permutation_is_named(reference, tmp_path, capsys):
    """A code that writes its arrays with two DOF swapped but the reference's names."""
    path, meta, arrays = reference
    names = meta["mesh"]["dof_names"]
    i, j = names.index("coupler.n1.X"), names.index("coupler.n1.Y")
    perm = np.arange(len(names))
    perm[[i, j]] = perm[[j, i]]
    given = {}
    for name, a in sums_only(arrays).items():
        for axis, kind in SPECS[name].dof_axes:
            a = np.take(a, perm if kind == "q" else np.concatenate([perm, perm + len(perm)]), axis=axis)
        given[name] = a
    code, out, _ = run_verify(write_candidate(tmp_path / "c.json", meta, given), path, capsys)
    assert code == 1
    line = [d for d in diagnosis_lines(out) if "reordering" in d]
    assert line == ["assembly.M, assembly.C and assembly.K agree after reordering 2 DOF that "
                    "mesh.dof_names does not state: the row you name coupler.n1.Y holds "
                    "coupler.n1.X; the row you name coupler.n1.X holds coupler.n1.Y; list your "
                    "DOF in mesh.dof_names in the order of your arrays"], out


def test_element_matrices_in_another_local_order_are_named(reference, tmp_path, capsys):
    """A code whose element DOF are ordered (u1, u2, v1, phi1, v2, phi2)."""
    path, meta, arrays = reference
    local = [0, 3, 1, 2, 4, 5]                     # candidate position i holds local DOF local[i]
    given = dict(sums_only(arrays))
    for name in ("element.Mbar", "element.Cbar", "element.Kbar"):
        given[name] = arrays[name][:, local][:, :, local]
    given["element.Pbar"] = arrays["element.Pbar"][:, local]
    for name in ("element.d_a", "element.d_s"):
        given[name] = arrays[name][:, :, local]
    code, out, _ = run_verify(write_candidate(tmp_path / "c.json", meta, given), path, capsys)
    assert code == 1
    line = [d for d in diagnosis_lines(out) if "reordering" in d]
    assert line == ["element.Mbar, element.Cbar and element.Kbar agree after reordering 3 DOF "
                    "that settings.element_state.local_dof_order does not state: the row you "
                    "name phi1 holds v1; the row you name u2 holds phi1 (and 1 more); write "
                    "the element matrices in that local order"], out


def test_independent_candidate_passes_where_the_physics_is_equal(paper_cfg, reference, tmp_path,
                                                                 capsys):
    """Joint masses global, its own DOF order and solver, element stage as terms without the
    joint-mass term, controller on the stated normalisation: every provided quantity agrees."""
    path, meta, _ = reference
    cand = write_candidate(tmp_path / "c.json",
                           *independent_candidate(paper_cfg, meta, mass_normalised=False))
    code, out, _ = run_verify(cand, path, capsys, "--require", "element", "assembly",
                              "frozen_modes", "complex_modes", "controller")
    assert code == 0, out
    status = status_of(out)
    not_given = {q for q, s in status.items() if s == "not provided"}
    assert {q for q in not_given if q.startswith("element.")} == {
        "element.Mbar", "element.Cbar", "element.Kbar", "element.Pbar", "element.Mbar[joint_mass]",
        "element.Cbar[joint_mass]", "element.Kbar[joint_mass]", "element.Pbar[joint_mass]"}
    assert all(status[q] == "not provided" for q in status if q.startswith("responses."))
    assert not diagnosis_lines(out)


def test_independent_candidate_mass_normalised_gains_blame_the_scale(paper_cfg, reference,
                                                                     tmp_path, capsys):
    """The same code designing on mass-normalised eigenvectors: eigenvalues agree, gains
    do not, and the diagnosis names the eigenvector scale."""
    path, meta, _ = reference
    cand = write_candidate(tmp_path / "c.json", *independent_candidate(paper_cfg, meta))
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    status = status_of(out)
    assert status["complex_modes.eigenvalues"] == "ok"
    assert status["controller.Fx"] == "FAIL"
    assert any("off while the eigenvalues agree: check the eigenvector normalisation" in d
               for d in diagnosis_lines(out)), out


def test_independent_candidate_without_eq_4c_is_named_at_the_assembly(paper_cfg, reference,
                                                                      tmp_path, capsys):
    """Its physics made to differ (no sensor stiffening; it then gives no such term): the
    element terms it gives agree, and the assembly names the missing term."""
    path, meta, _ = reference
    no4c = with_overrides(paper_cfg, model={"sensor_stiffening": False})
    terms = ("beam", "actuator_layers", "sensor_layers", "rotary_inertia", "G", "theta_dot2",
             "theta_ddot", "frame_acceleration")
    cand = write_candidate(tmp_path / "c.json", *independent_candidate(
        no4c, meta, mass_normalised=False, element_terms_given=terms))
    code, out, _ = run_verify(cand, path, capsys)
    assert code == 1
    status = status_of(out)
    assert status["element.Kbar[sensor_layers]"] == "ok"
    assert status["element.Kbar[sensor_stiffening]"] == "not provided"
    assert "first disagreeing stage: assembly" in out
    assert any(d.startswith("assembly.K differs by exactly the sensor-stiffening term: your "
                            "model omits eq. (4c)") for d in diagnosis_lines(out)), out
