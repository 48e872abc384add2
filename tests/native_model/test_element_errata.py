"""Appendix A (errata applied) against the energy-derived oracle, and each erratum's printed form.

The oracle (``native_model.symbolic.derive``) differentiates the paper's T and W; the
appendix form (``native_model.symbolic.appendix``) sums the named matrices of Appendix A.
Both are exact polynomial integrals evaluated in double precision, so they can differ only
by rounding: with order-one inputs a few hundred operations per entry give ~1e-15, and
1e-12 relative (to the largest entry of each matrix) leaves a wide margin while any real
formula difference is of order one (we require > 1e-3 for the printed forms).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from native_model.symbolic import appendix as ap
from native_model.symbolic.derive import element_oracle, energy_function
from native_model.symbolic.sample import random_element, random_motion

QUANTITIES = ("M", "C", "K", "P", "d_a", "G_a", "d_s")
AGREE = 1e-12     # rounding only (see module docstring)
DISAGREE = 1e-3   # a misprint changes some entry by a fraction of order one

#: Which quantities each Appendix A erratum changes (b enters Cbar and, via ddtheta, Kbar).
AFFECTS = {
    "P_theta_factor": ("P",), "D3_density": ("P",), "B2_derivative": ("P",),
    "B4_derivative": ("P",), "D4_entries": ("P",), "C_actuator_b": ("C",),
    "M_I_missing": ("M",), "b_index": ("C", "K"), "K_s_area": ("K",),
    "d_a_reverse": ("d_a",), "d_s_sign": ("d_s",),
}


@functools.lru_cache(maxsize=None)
def _oracle(act, sen, actuator_term):
    """The oracle Function, built once per variant (building is the slow part)."""
    return element_oracle(3, act, sen, actuator_term)


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b).max() / np.abs(b).max()


def _both(seed, printed=frozenset(), act="reverse", sen="reverse", actuator_term="corrected"):
    rng = np.random.default_rng(seed)
    el = random_element(rng, act, sen)
    mot = random_motion(rng)
    oracle = _oracle(act, sen, actuator_term)(**el.oracle_inputs(), **mot)
    mot_ap = {k: mot[k] for k in ("theta", "dtheta", "ddtheta", "ddX0", "ddY0")}
    comp = dict(zip(QUANTITIES, ap.compose(el.appendix(printed), **mot_ap)))
    orc = {k: np.array(oracle[k]).reshape(np.shape(comp[k])) for k in QUANTITIES}
    return comp, orc


def test_every_erratum_has_an_expected_effect():
    assert set(AFFECTS) == set(ap.ERRATA)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("act,sen", [("reverse", "reverse"), ("same", "same"), ("reverse", "same")])
def test_corrected_appendix_equals_oracle(seed, act, sen):
    """All of Mbar, Cbar, Kbar, Pbar, d_a, G_a, d_s agree at random parameters and motion."""
    comp, orc = _both(seed, act=act, sen=sen)
    for q in QUANTITIES:
        assert _rel(comp[q], orc[q]) < AGREE, q


@pytest.mark.parametrize("name", sorted(ap.ERRATA))
@pytest.mark.parametrize("seed", [3, 4])
def test_printed_form_disagrees_with_oracle(name, seed):
    """The printed form of each erratum changes its quantity; every other quantity still agrees."""
    comp, orc = _both(seed, printed={name})
    for q in AFFECTS[name]:
        assert _rel(comp[q], orc[q]) > DISAGREE, q
    for q in QUANTITIES:
        if q not in AFFECTS[name]:
            assert _rel(comp[q], orc[q]) < AGREE, q


def test_P_needs_both_fixes_together():
    """ERRATA: the ddtheta factor and D3 = rho I int phi' are both needed; either alone fails."""
    for printed in ({"P_theta_factor"}, {"D3_density"}, {"P_theta_factor", "D3_density"}):
        comp, orc = _both(5, printed=printed)
        assert _rel(comp["P"], orc["P"]) > DISAGREE


def test_printed_eq9_actuator_term_halves_d_a():
    """Eq. (9) as printed, ``(e31/h) dv`` without ``eps_x``, gives half the appendix d_a (which
    therefore needs the corrected term ``(e31/h) dv eps_x``)."""
    comp, orc = _both(6, actuator_term="printed")
    np.testing.assert_allclose(orc["d_a"], 0.5 * comp["d_a"], rtol=AGREE, atol=0)
    comp, orc = _both(6, actuator_term="corrected")
    assert _rel(comp["d_a"], orc["d_a"]) < AGREE


def test_unknown_erratum_is_rejected():
    el = random_element(np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown errata"):
        ap.compose(el.appendix({"no_such"}), 1.0, 1.0, 1.0, 1.0, 1.0)


def test_oracle_rejects_bad_poling():
    with pytest.raises(ValueError, match="poling"):
        element_oracle(1, actuator_poling="sideways")


# --- eq. (8): the matrix form of T, and eq. (10): the matrix form of W ----------------------
@functools.lru_cache(maxsize=None)
def _energy():
    return energy_function(3)


def _energy_case(seed):
    rng = np.random.default_rng(seed)
    el, mot = random_element(rng), random_motion(rng)
    d, dd, v = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), float(rng.uniform(0.5, 1.5))
    rigid = {k: mot[k] for k in ("theta", "dtheta", "dX0", "dY0")}
    ref = _energy()(**el.oracle_inputs(), delta=d, ddelta=dd, v_a=v, **rigid)
    return el, d, dd, v, rigid, {k: float(ref[k]) for k in ("T", "W")}


@pytest.mark.parametrize("seed", [21, 22])
def test_eq8_matrix_form_equals_kinetic_energy(seed):
    """T of eqs. (8a)-(8c), errata applied, equals the exact T (eqs. 6-7) at random states."""
    el, d, dd, _, rigid, ref = _energy_case(seed)
    T = ap.kinetic_energy_eq8(el.appendix(), d, dd, **rigid)
    assert abs(T - ref["T"]) < AGREE * abs(ref["T"])


@pytest.mark.parametrize("name", sorted(ap.ERRATA_EQ8))
def test_eq8_printed_form_disagrees(name):
    el, d, dd, _, rigid, ref = _energy_case(23)
    T = ap.kinetic_energy_eq8(el.appendix(), d, dd, printed={name}, **rigid)
    assert abs(T - ref["T"]) > DISAGREE * abs(ref["T"])


def test_eq10_matrix_form_equals_potential_energy():
    """W = 1/2 delta^T K delta + v d_a delta - 1/2 G_a v^2 (eq. 10 with delta, not its rate),
    with K, d_a, G_a of Appendix A (Kbar at zero rotation rate is the structural K)."""
    el, d, dd, v, rigid, ref = _energy_case(24)
    _, _, K, _, da, Ga, _ = ap.compose(el.appendix(), rigid["theta"], 0.0, 0.0, 0.0, 0.0)
    W = 0.5 * d @ K @ d + v * (da @ d).item() - 0.5 * Ga.item() * v**2
    assert abs(W - ref["W"]) < AGREE * abs(ref["W"])
    W_printed = 0.5 * dd @ K @ dd + v * (da @ dd).item() - 0.5 * Ga.item() * v**2
    assert abs(W_printed - ref["W"]) > DISAGREE * abs(ref["W"])
