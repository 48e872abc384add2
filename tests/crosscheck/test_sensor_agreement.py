"""Sensor voltages, native model against the independent Exudyn model.

* Static: the locked linkage (crank clamped, pins at A, B, C) is statically determinate, so an
  actuator's self-equilibrated couple pair bends only the span under the actuator and every
  sensor (none overlaps an actuator) reads zero. Both solvers must give that.
* Frozen modes: per unit coupler-midpoint motion, each mode's three sensor voltages
  (native ``D_s phi``; Exudyn's slope-angle difference across each patch times its gain)
  must agree as the frequencies do, on the same mesh with the same physics (no rho I: the
  ANCF cable has none).
"""

import numpy as np
import pytest

import exudyn_model as em
from native_model.assembly import assemble, build_model
from native_model.modes import frozen_modes
from native_model.parameters import with_overrides
from native_model.statics import static_displacement

pytestmark = pytest.mark.exudyn

ANGLE = np.radians(30.0)
MESH = 16


@pytest.fixture(scope="module")
def cfg(paper_cfg):
    return with_overrides(paper_cfg, model={"rotary_inertia": False})


def _own_patch_voltage(cfg, link, volts):
    """What the link's sensor would read under the actuator's own curvature M / EI_c
    (the scale against which 'zero' is judged: 0.9-1.1 V at 100 V)."""
    from native_model.parameters import beam_section, patch_section
    act = cfg.patches_on(link, "actuator")[0]
    sen = cfg.patches_on(link, "sensor")[0]
    kappa = em.actuator_moment_per_volt(cfg, act) * volts / (beam_section(cfg, link) + patch_section(cfg, act)).EI
    return abs(em.sensor_gains(cfg, sen) * kappa * sen.length)


@pytest.mark.parametrize("link", ["crank", "coupler", "follower"])
def test_static_sensor_voltages_vanish_in_both_models(cfg, link):
    """100 V on one actuator: every sensor reads zero in both models, to 1e-8 of the voltage
    the actuator's own curvature would induce (measured up to 1e-9 V native and 2.7e-9 V
    Exudyn, whose Newton tolerance sets it, against ~1 V)."""
    v = np.array([100.0 if p.link == link else 0.0 for p in cfg.actuators])
    model = build_model(cfg, MESH)
    q = static_displacement(model, ANGLE, v)
    native = assemble(model, [ANGLE], 0.0, damping="none").D_s[0] @ q
    m = em.build_linkage(cfg, MESH, ANGLE, locked=True, actuator_volts=v)
    exu = em.sensor_voltages(m, em.solve_static(m), ANGLE)[0]
    scale = _own_patch_voltage(cfg, link, 100.0)
    assert scale > 0.5
    assert np.abs(native).max() <= 1e-8 * scale and np.abs(exu).max() <= 1e-8 * scale
    assert np.abs(q).max() > 1e-6  # the linkage did deflect (under the actuator)


def _modal_sensor_voltages(cfg_native, cfg_exudyn, count=4):
    """Per mode, native and Exudyn sensor voltages per metre of coupler-midpoint motion."""
    model = build_model(cfg_native, MESH)
    fm = frozen_modes(model, [ANGLE], count)[0]
    Ds = assemble(model, [ANGLE], 0.0, damping="none").D_s[0]
    m = em.build_linkage(cfg_exudyn, MESH, ANGLE, locked=True)
    _, vec = em.eigen(m, count)
    out = []
    for k in range(count):
        phi = fm.shapes[:, k]
        mid_n = model.outputs.coupler_midpoint.displacement(phi, [ANGLE])[0]
        eps = 1e-7 / np.abs(vec[:, k]).max()  # a linear-range perturbation of the Exudyn mode
        u = eps * vec[:, k]
        mid_e = em.coupler_midpoint(m, u, ANGLE)[0]
        scale = mid_e @ mid_n / (mid_n @ mid_n)
        out.append((Ds @ phi, em.sensor_voltages(m, u, ANGLE)[0] / scale))
    return out


def test_modal_sensor_voltages_agree(cfg):
    """Modes 1-4 at 30 deg, mesh 16: measured max difference 2.0e-5 of the largest voltage
    (mode 4; modes 1-3 3e-6 .. 1e-5), the size of the frequency differences (1e-6 .. 3e-7) times
    the shape sensitivity; halves on mesh 32. Tolerance 1e-4."""
    for k, (native, exu) in enumerate(_modal_sensor_voltages(cfg, cfg)):
        assert np.abs(native - exu).max() <= 1e-4 * np.abs(native).max(), (k, native, exu)


def test_modal_sensor_check_fails_for_a_thicker_native_sensor(cfg):
    """The check can fail: native sensor layers 25 % thicker (a gain ~25 % larger) miss by far
    more than the tolerance."""
    thick = with_overrides(cfg, patches=[
        dict(p.model_dump(), layer_thickness_mm=1.25 * p.layer_thickness_mm) if p.kind == "sensor"
        else p.model_dump() for p in cfg.patches])
    native, exu = _modal_sensor_voltages(thick, cfg, count=1)[0]
    assert np.abs(native - exu).max() > 100 * 1e-4 * np.abs(native).max()
