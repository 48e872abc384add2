"""Random test elements in the three representations: oracle inputs, Appendix A, runtime API.

One element carries a beam segment ``[0, L]``, one actuator pair and one sensor pair (each
over a random sub-span, each also a mass/stiffness segment), and end masses. The mapping
between the representations is written once, here, so the oracle, the appendix composition
and the runtime element are fed the same physics:

* the oracle (:func:`native_model.symbolic.derive.element_oracle`) adds the sensor
  stiffening ``e31^2/xi'`` itself from the sensor's material data;
* the appendix form carries it in ``K_s``;
* the runtime expects it already inside the sensor segment's ``EA``, ``EI``.

Values are of order one (dimensionless units) with ranges that keep every quantity away
from degeneracy (``xi' = xi33T - d31^2 E > 0.5``, spans at least 5 % of ``L``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.element import EndMasses, PiezoCoupling, Segment
from native_model.symbolic import appendix as ap
from native_model.symbolic.derive import MOTION_FIELDS


@dataclass(frozen=True)
class SampleElement:
    """An element with one beam, one actuator and one sensor pair, and end masses."""

    L: float
    beam: Segment
    act_layer: Segment
    sen_layer: Segment  # elastic part only (E_eff A, E_eff I), no eq. (4c) stiffening
    masses: EndMasses
    act: PiezoCoupling  # permittivity = xi33T
    sen: PiezoCoupling  # permittivity = xi33T - d31^2 E
    sen_xi33T: float
    sen_d31: float
    sen_E: float

    @property
    def sensor_I(self) -> float:
        """Second moment of area of the sensor pair about the mid-plane."""
        y1, y2 = self.sen.y_inner, self.sen.y_outer
        return self.sen.area * (y1 * y1 + y1 * y2 + y2 * y2) / 3.0

    def oracle_inputs(self) -> dict:
        """Keyword inputs of the oracle Function (without the motion)."""
        segs = [self.beam, self.act_layer, self.sen_layer]
        a, s, m = self.act, self.sen, self.masses
        return {
            "L": self.L,
            "seg": np.array([[g.x1, g.x2, g.rhoA, g.rhoI, g.EA, g.EI] for g in segs]).T,
            "masses": [m.m_left, m.m_right, m.I_left, m.I_right],
            "act": [a.x1, a.x2, a.e31, a.area, a.thickness, a.y_inner, a.y_outer, a.permittivity],
            "sen": [s.x1, s.x2, s.patch_length, s.e31, s.area, s.thickness, s.y_inner, s.y_outer,
                    self.sen_xi33T, self.sen_d31, self.sen_E],
        }

    def appendix(self, printed=frozenset()) -> ap.AppendixElement:
        """The same element for :func:`native_model.symbolic.appendix.compose`."""
        b, al, sl, a, s, m = self.beam, self.act_layer, self.sen_layer, self.act, self.sen, self.masses
        E_eff = sl.EA / s.area
        actuator = ap.Actuator(al, a.e31, a.area,
                               a.thickness, a.y_inner, a.y_outer, a.permittivity, a.poling)
        sensor = ap.Sensor(sl.x1, sl.x2, sl.rhoA, sl.rhoI, E_eff, s.patch_length, s.e31, s.area,
                           s.thickness, s.y_inner, s.y_outer, self.sen_xi33T, self.sen_d31,
                           self.sen_E, s.poling)
        return ap.AppendixElement(self.L, b,
                                  (actuator,), (sensor,),
                                  (m.m_left, m.m_right, m.I_left, m.I_right), frozenset(printed))

    def runtime_args(self) -> tuple:
        """``(L, segments, masses, actuators, sensors)`` for :func:`native_model.element.element_constants`."""
        k = self.sen.e31**2 / self.sen.permittivity
        sl = self.sen_layer
        stiffened = Segment(sl.x1, sl.x2, sl.rhoA, sl.rhoI, sl.EA + k * self.sen.area,
                            sl.EI + k * self.sensor_I)
        return self.L, (self.beam, self.act_layer, stiffened), self.masses, (self.act,), (self.sen,)


def _span(rng, L):
    x1, x2 = np.sort(rng.uniform(0.0, L, 2))
    if x2 - x1 < 0.05 * L:
        x1, x2 = max(0.0, x1 - 0.05 * L), min(L, x2 + 0.05 * L)
    return float(x1), float(x2)


def random_element(rng, actuator_poling="reverse", sensor_poling="reverse") -> SampleElement:
    """A random :class:`SampleElement` drawn from `rng` (a ``numpy.random.Generator``)."""
    u = lambda lo=0.5, hi=1.5: float(rng.uniform(lo, hi))  # noqa: E731
    L = u()
    beam = Segment(0.0, L, u(), u(0.01, 0.05), u(5, 15), u())
    xa, xs = _span(rng, L), _span(rng, L)
    act_layer = Segment(*xa, u(), u(0.01, 0.05), u(), u())
    h_a, y_a = u(0.05, 0.15), u(0.1, 0.3)
    act = PiezoCoupling(*xa, e31=u(), area=u(), thickness=h_a, y_inner=y_a, y_outer=y_a + h_a,
                        poling=actuator_poling, permittivity=u())
    h_s, y_s = u(0.05, 0.15), u(0.1, 0.3)
    xi33T, d31, E = u(4.0, 5.0), u(), u()
    area_s = u()
    I_s = area_s * (y_s**2 + y_s * (y_s + h_s) + (y_s + h_s) ** 2) / 3.0
    E_eff = u()
    sen_layer = Segment(*xs, u(), u(0.01, 0.05), E_eff * area_s, E_eff * I_s)
    sen = PiezoCoupling(*xs, e31=u(), area=area_s, thickness=h_s, y_inner=y_s, y_outer=y_s + h_s,
                        poling=sensor_poling, patch_length=u(1.5, 2.5),
                        permittivity=xi33T - d31**2 * E)
    masses = EndMasses(u(), u(), u(0.01, 0.1), u(0.01, 0.1))
    return SampleElement(L, beam, act_layer, sen_layer, masses, act, sen, xi33T, d31, E)


def random_motion(rng) -> dict:
    """Random rigid motion ``{theta, dtheta, ddtheta, dX0, dY0, ddX0, ddY0}`` of order one,
    with ``theta``, ``dtheta`` and ``ddtheta`` kept distinct and away from zero."""
    vals = dict(zip(MOTION_FIELDS, rng.uniform(0.5, 1.5, len(MOTION_FIELDS))))
    vals["dtheta"] += 1.0  # dtheta in [1.5, 2.5], ddtheta in [0.5, 1.5]: never equal
    return {k: float(v) for k, v in vals.items()}
