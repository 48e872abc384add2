"""Static response of the locked linkage to an actuator voltage, against beam theory.

With the crank locked the linkage (crank clamped at O, pins at A, B, C) is statically
determinate, and an actuator's couple pair ``+-M``, ``M = e31 b (h_b + h_a) V`` (DESIGN.md) is
self-equilibrated: no reactions, no bending outside the patch. The patch span of its link
takes the curvature ``kappa = M / EI_c`` (beam + layer pair), every other part moves rigidly,
and to first order the chords AB and CB keep their lengths. Hence, at the coupler midpoint:

* coupler actuator: the coupler is a pinned-pinned beam (A and B do not move) with
  ``v'' = kappa`` on ``[x1, x2]`` (both before the midpoint): ``v(L/2) = -kappa (x2^2 - x1^2) / 4``;
* crank actuator: the crank is a cantilever, tip deflection ``kappa L_p (L_1 - x_c)`` along the
  crank's normal; B follows from the two rigid chords; the coupler midpoint is the mean of A, B;
* follower actuator: A and B do not move, so neither does the coupler midpoint.

Mesh 16 has nodes at the patch ends, where the cubic elements represent the piecewise
quadratic deflection exactly.
"""

import numpy as np
import pytest

from native_model.assembly import build_model
from native_model.errors import InputError
from native_model.parameters import beam_section, patch_section
from native_model.statics import static_displacement, static_response

ANGLE = np.radians(30.0)
VOLTS = 100.0


def _e(a):
    return np.array([np.cos(a), np.sin(a)])


def _n(a):
    return np.array([-np.sin(a), np.cos(a)])


def _curvature(cfg, link):
    act = cfg.patches_on(link, "actuator")[0]
    mat = cfg.materials.actuator
    M = mat.d31_m_V * mat.youngs_modulus_Pa * act.width * (cfg.links[link].thickness + act.layer_thickness) * VOLTS
    return act, M / (beam_section(cfg, link) + patch_section(cfg, act)).EI


def _expected_midpoint(cfg, link):
    """Coupler-midpoint elastic displacement (X, Y) from beam theory and rigid chords."""
    lm = build_model(cfg).fourbar.links([ANGLE], 0.0)
    t1, t2, t3 = (lm[k].angle[0] for k in ("crank", "coupler", "follower"))
    act, kappa = _curvature(cfg, link)
    if link == "coupler":
        return -kappa * (act.end**2 - act.start**2) / 4 * _n(t2)
    if link == "follower":
        return np.zeros(2)
    dA = kappa * act.length * (cfg.links.crank.length - 0.5 * (act.start + act.end)) * _n(t1)
    dB = np.linalg.solve(np.array([_e(t2), _e(t3)]), np.array([dA @ _e(t2), 0.0]))
    return 0.5 * (dA + dB)


@pytest.mark.parametrize("link", ["crank", "coupler", "follower"])
def test_static_coupler_midpoint_against_beam_theory(paper_cfg, link):
    """Measured 2.4e-9 (coupler) and 1.3e-9 (crank) relative to the deflection, 1e-16 m for
    the follower (against 2.8e-5 m): the sparse solve's rounding with cond(K) ~ 1e9. Tolerance
    1e-8 of the coupler actuator's deflection. The paper mesh (no nodes at the patch ends)
    is off by 49 % for the coupler: not a test mesh."""
    r = static_response(paper_cfg, ANGLE, link, VOLTS, mesh=16)
    want = _expected_midpoint(paper_cfg, link)
    scale = np.linalg.norm(_expected_midpoint(paper_cfg, "coupler"))
    np.testing.assert_allclose(r["coupler_midpoint_displacement_m"], want, rtol=0, atol=1e-8 * scale)
    t2 = build_model(paper_cfg).fourbar.links([ANGLE], 0.0)["coupler"].angle[0]
    assert r["coupler_midpoint_transverse_m"] == pytest.approx(want @ _n(t2), rel=0, abs=1e-8 * scale)
    # the returned nodal solution is the static solution of that load
    v = np.array([VOLTS if p.link == link else 0.0 for p in paper_cfg.actuators])
    np.testing.assert_array_equal(r["q"], static_displacement(build_model(paper_cfg, 16), ANGLE, v))


def test_static_displacement_is_linear_and_superposes(paper_cfg):
    """K q = -D_a v is linear: the response to all three voltages is the sum of each alone,
    and doubling a voltage doubles it (to round-off)."""
    model = build_model(paper_cfg, 16)
    v = np.array([30.0, -120.0, 75.0])
    q = static_displacement(model, ANGLE, v)
    parts = sum(static_displacement(model, ANGLE, v * (np.arange(3) == i)) for i in range(3))
    np.testing.assert_allclose(q, parts, rtol=0, atol=1e-12 * np.abs(q).max())
    np.testing.assert_allclose(static_displacement(model, ANGLE, 2 * v), 2 * q, rtol=1e-12, atol=0)


def test_static_bad_input(paper_cfg):
    model = build_model(paper_cfg)
    with pytest.raises(InputError, match="3 actuator voltages"):
        static_displacement(model, ANGLE, np.zeros(2))
    cfg = paper_cfg.model_copy(update={"patches": tuple(p for p in paper_cfg.patches
                                                        if not (p.link == "follower" and p.kind == "actuator"))})
    with pytest.raises(InputError, match="no actuator"):
        static_response(cfg, ANGLE, "follower", VOLTS)
