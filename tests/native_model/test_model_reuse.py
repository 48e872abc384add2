"""One model, many propagation settings: which keys of a configuration define the model, and
a study run on a model built from another configuration.

External truths: the model built afresh from each configuration (its element constants and
constant arrays, and every result of the study on it, to the last bit); the refusal of a
model of another configuration names the key that differs.
"""

import numpy as np
import pytest

from native_model import study as study_module
from native_model.assembly import build_model, check_model_of
from native_model.errors import InputError
from native_model.mesh import build_mesh
from native_model.parameters import PROPAGATION_KEYS, config_from_dict, model_defining, model_difference, with_overrides
from native_model.study import run_study

#: One change of every propagation key (section or key) of :data:`PROPAGATION_KEYS`.
PROPAGATION_CHANGES = {
    "operation.crank_speed_rpm": 250.0,
    "model.damping": "stiffness",
    "model.damping_ratio": 0.05,
    "control.retained_modes": 6,
    "control.controlled_modes": 2,
    "control.target_damping_ratio": 0.3,
    "control.reference_fraction": 0.5,
    "control.actuator_limit_V": 100.0,
    "simulation.subintervals": 90,
    "simulation.cycles": 3,
}
#: A change of model-defining keys of each kind: geometry, links and their meshes, materials,
#: joint masses, patches, the model switches (``operation.gravity`` is model-defining too but
#: enters no term yet).
MODEL_CHANGES = {
    "geometry.ground_length_mm": 330.0,
    "links.coupler.elements": 5,
    "links.follower.thickness_mm": 3.5,
    "materials.link.youngs_modulus_Pa": 6.9e10,
    "materials.sensor.d31_m_V": 2.2e-11,
    "joint_masses.B_kg": 0.05,
    "patches.3.length_mm": 30.0,
    "patches.0.poling": "same",
    "model.rotary_inertia": False,
    "model.sensor_stiffening": False,
    "model.modulus": "uniaxial",
    "model.geometric_stiffness": "quasi_static",
}


def _changed(cfg, key, value):
    data = cfg.model_dump()
    *head, last = [int(p) if p.isdigit() else p for p in key.split(".")]
    node = data
    for part in head:
        node = node[part]
    node[last] = value
    return config_from_dict(data)


def _arrays(model):
    """Everything a built model holds: element constants, the structure's constant arrays and
    the kinematics (link angles, rates, accelerations at a few crank angles, unit speed)."""
    st = model.structure
    out = [np.asarray(getattr(c, f)) for c in model.constants for f in c.__dataclass_fields__]
    out += [lc.basis.toarray() for lc in (st.matrix, st.load, st.actuator, st.sensor_t)]
    links = model.fourbar.links(np.array([0.0, 1.0, 2.5, 4.0]), 1.0)
    out += [getattr(links[ln], f) for ln in sorted(links) for f in ("angle", "omega", "alpha")]
    return out


def test_propagation_keys_cover_every_setting_the_propagation_reads(paper_cfg):
    """Every key of the configuration is either model-defining or a propagation key, and the
    propagation keys are the sections and keys :data:`PROPAGATION_CHANGES` changes (all of
    ``control`` and ``simulation``, the speed, the damping model and ratio)."""
    md = model_defining(paper_cfg)
    assert set(md) | {"control", "simulation"} == set(paper_cfg.model_dump())
    assert "crank_speed_rpm" not in md["operation"] and "damping" not in md["model"]
    assert {k.split(".")[0] if k.split(".")[0] in ("control", "simulation") else k
            for k in PROPAGATION_CHANGES} == set(PROPAGATION_KEYS)
    for section in ("control", "simulation"):
        assert {k.split(".")[1] for k in PROPAGATION_CHANGES if k.startswith(section)} == set(
            paper_cfg.model_dump()[section])


@pytest.mark.parametrize("key", PROPAGATION_CHANGES)
def test_a_propagation_key_leaves_the_built_model_as_it_was(paper_cfg, key):
    """A configuration that differs in a propagation key defines the same model: the model
    built from it holds the same arrays, bitwise (the split is not too narrow)."""
    other = _changed(paper_cfg, key, PROPAGATION_CHANGES[key])
    assert model_difference(paper_cfg, other) is None
    a, b = _arrays(build_model(paper_cfg)), _arrays(build_model(other))
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("key", MODEL_CHANGES)
def test_a_model_key_changes_the_built_model_and_is_named(paper_cfg, key):
    """A model-defining key changes the model built from it (some array differs, or there are
    other DOF; the geometric stiffness adds a stiffness term), and the difference names it
    with both values (the split is not too wide)."""
    other = _changed(paper_cfg, key, MODEL_CHANGES[key])
    where = key.replace(".3.", "[3].").replace(".0.", "[0].")
    diff = model_difference(paper_cfg, other)
    assert diff is not None and diff[0] == where
    ma, mb = build_model(paper_cfg), build_model(other)
    a, b = _arrays(ma), _arrays(mb)
    differs = (len(a) != len(b) or any(x.shape != y.shape or not np.array_equal(x, y) for x, y in zip(a, b))
               or ma.structure.extra_terms != mb.structure.extra_terms)
    assert differs
    with pytest.raises(InputError) as exc:
        check_model_of(ma, other)
    assert exc.value.parameter == "model" and where in str(exc.value) and len(str(exc.value).splitlines()) == 1


def _same_study(a, b):
    for name, ca in a.cases.items():
        cb = b.cases[name]
        for f in ("coupler_mid", "sensor_voltages", "steady_coupler_mid"):
            assert np.array_equal(getattr(ca, f), getattr(cb, f)), (name, f)
        assert np.array_equal(ca.response.voltages, cb.response.voltages)
        assert ca.metrics == cb.metrics, name


@pytest.mark.parametrize("setting, change", [
    ("speed", {"operation": {"crank_speed_rpm": 300.0}}),
    ("damping", {"model": {"damping_ratio": 0.04}, "control": {"target_damping_ratio": 0.25}}),
])
def test_a_study_on_a_model_of_another_setting_is_the_study_of_its_own_configuration(paper_cfg, setting, change):
    """``run_study(cfg, model=m)`` with ``m`` built from the paper configuration and `cfg`
    another speed (or damping ratio and controller target): bitwise the study of `cfg` on its
    own model (no setting comes from the model's configuration). The paper configuration's
    own study differs (the check can fail)."""
    other = with_overrides(paper_cfg, **change)
    model = build_model(paper_cfg)
    args = dict(control="both", cycles=1, subintervals=40)
    shared = run_study(other, **args, model=model)
    _same_study(shared, run_study(other, **args))
    assert shared.model is model
    base = run_study(paper_cfg, **args, model=model)
    assert not np.array_equal(base.cases["controlled"].coupler_mid, shared.cases["controlled"].coupler_mid)


def test_the_dynamic_study_takes_its_speed_from_the_configuration_not_the_model(paper_cfg):
    """The dynamic geometric stiffness (paper scheme, fixed point per cycle) on a model built
    at 398 rpm run for 300 rpm: bitwise the 300 rpm study on its own model. (Its fixed-point
    functions took the speed from the model's configuration before; that gave the 398 rpm
    study, which differs.)"""
    cfg = with_overrides(paper_cfg, model={"geometric_stiffness": "dynamic", "damping": "stiffness"})
    slow = with_overrides(cfg, operation={"crank_speed_rpm": 300.0})
    model = build_model(cfg)
    args = dict(control="off", cycles=1, subintervals=240)
    shared = run_study(slow, **args, model=model)
    _same_study(shared, run_study(slow, **args))
    assert not np.array_equal(run_study(cfg, **args, model=model).cases["uncontrolled"].coupler_mid,
                              shared.cases["uncontrolled"].coupler_mid)


def test_a_model_of_another_model_configuration_or_mesh_is_refused(paper_cfg, monkeypatch):
    """A model of another patch length or another mesh is refused with one line naming the key
    (or the mesh). Forced past the check, the study on the wrong model gives other numbers:
    the refusal is what keeps a shared model honest."""
    longer = with_overrides(paper_cfg, operation={"crank_speed_rpm": 300.0})
    longer = _changed(longer, "patches.3.length_mm", 30.0)
    model = build_model(paper_cfg)
    with pytest.raises(InputError) as exc:
        run_study(longer, "off", cycles=1, subintervals=40, model=model)
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1 and "patches[3].length_mm" in msg and "40.0" in msg and "30.0" in msg
    with pytest.raises(InputError) as exc:
        run_study(paper_cfg, "off", cycles=1, subintervals=40, mesh=4, model=model)
    assert exc.value.parameter == "mesh"
    run_study(paper_cfg, "off", cycles=1, subintervals=40, mesh="paper", model=model)   # its own mesh: accepted
    monkeypatch.setattr(study_module, "check_model_of", lambda *a: None)
    forced = run_study(longer, "off", cycles=1, subintervals=40, model=model).cases["uncontrolled"]
    own = run_study(longer, "off", cycles=1, subintervals=40).cases["uncontrolled"]
    assert np.abs(forced.steady_coupler_mid - own.steady_coupler_mid).max() > 1e-3 * np.abs(own.steady_coupler_mid).max()


def test_a_mesh_object_is_the_models_only_if_it_is_the_models_own(paper_cfg):
    """``check_model_of`` with a mesh object: the model's own mesh (and its spec) is accepted;
    a mesh of 4 elements per link is refused, naming ``mesh`` (the check can fail)."""
    model = build_model(paper_cfg)
    check_model_of(model, paper_cfg, mesh=model.mesh)
    check_model_of(model, paper_cfg, mesh="paper")
    for other in (build_mesh(paper_cfg, 4), 4):
        with pytest.raises(InputError) as exc:
            check_model_of(model, paper_cfg, mesh=other)
        assert exc.value.parameter == "mesh"


def test_assembly_takes_its_damping_from_the_call_not_the_model(paper_cfg):
    """``assemble`` of models built with damping ratios 0.02 and 0.05 (modal) at the ratio
    of the call gives the same ``C`` bitwise, which differs from ``C`` at the other ratio; a
    damping model without its ratio is refused, naming ``ratio``."""
    from native_model.assembly import assemble

    other = with_overrides(paper_cfg, model={"damping_ratio": 0.05})
    a, b = build_model(paper_cfg), build_model(other)
    ang, w = np.array([0.4, 2.0]), paper_cfg.operation.crank_speed
    Ca = assemble(a, ang, w, "modal", 0.05).C
    assert np.array_equal(Ca, assemble(b, ang, w, "modal", 0.05).C)
    assert np.abs(Ca - assemble(b, ang, w, "modal", 0.02).C).max() > 0.1 * np.abs(Ca).max()
    for damping in ("modal", "stiffness"):
        with pytest.raises(InputError) as exc:
            assemble(a, ang, w, damping)
        assert exc.value.parameter == "ratio"


def test_stage_systems_take_their_damping_from_the_call_not_the_model(paper_cfg):
    """The Radau stage systems of models built with damping ratios 0.02 and 0.05 at the ratio of
    the call are bitwise the same (and differ at the other ratio, for both damping models);
    without the ratio, or with an unknown damping model, they are refused, naming it."""
    from native_model.collocation import RADAU_C
    from native_model.stage_systems import stage_systems

    a = build_model(paper_cfg)
    b = build_model(with_overrides(paper_cfg, model={"damping_ratio": 0.05}))
    w = paper_cfg.operation.crank_speed
    h = 2 * np.pi / w / 360
    ang = w * h * (np.arange(2)[:, None] + RADAU_C[None, :])
    for damping in ("modal", "stiffness"):
        Ja = stage_systems(a, ang, w, h, damping, 0.05)[0]
        assert np.array_equal(Ja, stage_systems(b, ang, w, h, damping, 0.05)[0])
        # the damping's share of J at this step: 2.5e-3 of its largest entry (modal), 0.32 (stiffness)
        assert np.abs(Ja - stage_systems(b, ang, w, h, damping, 0.02)[0]).max() > 1e-3 * np.abs(Ja).max()
        with pytest.raises(InputError) as exc:
            stage_systems(a, ang, w, h, damping, None)
        assert exc.value.parameter == "ratio"
    with pytest.raises(InputError, match="expected none, modal or stiffness"):
        stage_systems(a, ang, w, h, "viscous", 0.02)
