"""Rigid four-bar kinematics: loop closure, finite-difference rates, the special angles."""

import numpy as np
import pytest
from scipy.optimize import brentq

from native_model.kinematics import FourBar

OMEGA = 41.678  # rad/s, about the paper's 398 rpm


@pytest.fixture(scope="module")
def fb(paper_cfg):
    return FourBar.from_config(paper_cfg)


ANGLES = np.linspace(0, 2 * np.pi, 73)


def test_loop_closes(fb):
    """B reached through the coupler equals B reached through the follower, to 1e-12 m."""
    via_coupler = fb.point("coupler", fb.r2, ANGLES, OMEGA).position
    via_follower = fb.point("follower", fb.r3, ANGLES, OMEGA).position
    assert np.max(np.abs(via_coupler - via_follower)) < 1e-12


def test_open_branch_coupler_above_ground_at_90(fb):
    B = fb.point("coupler", fb.r2, [np.pi / 2], OMEGA).position[0]
    assert B[1] > 0
    # B lies to the left of A->C (the branch definition), checked by the cross product
    A = fb.point("crank", fb.r1, [np.pi / 2], OMEGA).position[0]
    ac, ab = np.array([fb.g, 0]) - A, B - A
    assert ac[0] * ab[1] - ac[1] * ab[0] > 0


@pytest.mark.parametrize("link", ["crank", "coupler", "follower"])
def test_rates_match_central_differences(fb, link):
    """omega and alpha against central differences in time (h = 1e-6 s, error O(h^2))."""
    h = 1e-6
    t = ANGLES[:-1]
    f = lambda dt: fb.links(t + OMEGA * dt, OMEGA)[link]
    m0, mp, mm = f(0), f(h), f(-h)
    dang = np.unwrap(np.stack([mm.angle, mp.angle]), axis=0)
    assert np.allclose((dang[1] - dang[0]) / (2 * h), m0.omega, rtol=1e-6, atol=1e-6)
    # alpha from differences of omega; round-off ~ |omega| * 1e-16 / h ~ 1e-9 relative
    assert np.allclose((mp.omega - mm.omega) / (2 * h), m0.alpha, rtol=1e-5, atol=1e-4)


def test_point_velocity_and_acceleration_by_differences(fb):
    h = 1e-6
    s = 0.5 * fb.r2
    p = lambda dt: fb.point("coupler", s, ANGLES + OMEGA * dt, OMEGA)
    p0, pp, pm = p(0), p(h), p(-h)
    assert np.allclose((pp.position - pm.position) / (2 * h), p0.velocity, rtol=1e-6, atol=1e-7)
    assert np.allclose((pp.velocity - pm.velocity) / (2 * h), p0.acceleration, rtol=1e-5, atol=1e-4)


def test_equal_coupler_and_follower_rates_where_instant_centre_is_C(fb):
    """omega_coupler = omega_follower exactly where the coupler's instantaneous centre is C.

    The coupler's instant centre is the intersection of lines OA and CB; it is C when A lies
    on the ground line, i.e. at crank angles 0 and 180 deg. Then v_B = w2 x (B - C) = w3 x (B - C).
    The roots of w2 - w3 over the cycle must be exactly these.
    """
    d = lambda a: (lambda m: m["coupler"].omega[0] - m["follower"].omega[0])(fb.links([a], OMEGA))
    grid = np.linspace(-0.3, 2 * np.pi - 0.3, 721)
    vals = np.array([d(a) for a in grid])
    roots = [brentq(d, grid[i], grid[i + 1], xtol=1e-14)
             for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0]
    assert len(roots) == 2
    assert np.allclose(np.sort(roots), [0.0, np.pi], atol=1e-10)  # grid starts at -0.3 rad
    # and the velocity of B is the rotation about C with the coupler's rate
    for a in roots:
        B = fb.point("coupler", fb.r2, [a], OMEGA)
        w2 = fb.links([a], OMEGA)["coupler"].omega[0]
        rel = B.position[0] - [fb.g, 0.0]
        assert np.allclose(B.velocity[0], w2 * np.array([-rel[1], rel[0]]), atol=1e-10)


def test_constant_crank_speed(fb):
    m = fb.links(ANGLES, OMEGA)["crank"]
    assert np.all(m.omega == OMEGA) and np.all(m.alpha == 0)


def test_frame_of_element_follows_its_first_node(fb):
    s0 = 0.25 * fb.r2
    fr = fb.frame("coupler", s0, ANGLES, OMEGA)
    p = fb.point("coupler", s0, ANGLES, OMEGA)
    assert np.allclose(np.c_[fr.ddX0, fr.ddY0], p.acceleration)
    assert np.allclose(fr.dtheta, fb.links(ANGLES, OMEGA)["coupler"].omega)
