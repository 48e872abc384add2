"""Equivalent loads of the piezo actuators and output gains of the piezo sensors.

Actuator (a bonded layer pair of thickness ``h_act`` each on a link of thickness ``h_beam``,
width ``b``). Reverse poling (a bending pair): the voltage ``V`` is equivalent to a couple
``+M`` at the patch's second end (the end farther from the link's first node) and ``-M`` at
its first end,

    M = e31 b (h_beam + h_act) V,

counter-clockwise positive (the couple of the paper's ``d_a`` vector: the integrated
moment of the layer stresses ``e31 V / h_act`` about the mid-plane, arm
``(h_beam + h_act) / 2``, two layers). Same poling (an extensional pair): axial forces
``+-F`` with ``F = e31 b 2 h_act V`` (not used by the paper's example; not applied by the
Exudyn loads here).

Sensor (layer thickness ``h_s``, faces ``y1, y2`` of the upper layer, length ``L_s``).
Reverse poling: ``v_s = -e31_s h_s y_m / (xi' L_s) (phi(x2) - phi(x1))`` with
``y_m = (y1 + y2) / 2`` and ``phi`` the elastic slope angle; same poling:
``v_s = e31_s h_s / (xi' L_s) (U(x2) - U(x1))`` with ``U`` the axial elastic displacement;
``xi' = xi33 - d31^2 E`` (eq. (4c)).
"""

from __future__ import annotations

from native_model.errors import InputError
from native_model.parameters import Config, Patch, layer_faces


def actuator_moment_per_volt(cfg: Config, patch: Patch) -> float:
    """Couple per volt ``M / V = e31 b (h_beam + h_act)`` of a reverse-poled actuator, N m/V.

    Raises
    ------
    InputError
        If `patch` is not an actuator or not reverse poled (the extensional pair is not
        modelled as an Exudyn load).
    """
    if patch.kind != "actuator":
        raise InputError(f"patch on the {patch.link} is a {patch.kind}, not an actuator")
    if patch.poling != "reverse":
        raise InputError(
            f"actuator on the {patch.link}: poling 'same' (axial force pair) is not "
            "implemented in the Exudyn model"
        )
    e31 = cfg.e31(cfg.materials.actuator)
    return e31 * patch.width * (cfg.links[patch.link].thickness + patch.layer_thickness)


def sensor_gains(cfg: Config, patch: Patch) -> float:
    """Gain from the end-difference of slope angle (reverse) or axial displacement (same).

    Returns ``-e31_s h_s y_m / (xi' L_s)`` (V/rad) for reverse poling and
    ``e31_s h_s / (xi' L_s)`` (V/m) for same poling.
    """
    if patch.kind != "sensor":
        raise InputError(f"patch on the {patch.link} is a {patch.kind}, not a sensor")
    e31 = cfg.e31(cfg.materials.sensor)
    xi = cfg.sensor_permittivity()
    h = patch.layer_thickness
    if patch.poling == "reverse":
        y1, y2 = layer_faces(cfg, patch)
        return -e31 * h * 0.5 * (y1 + y2) / (xi * patch.length)
    return e31 * h / (xi * patch.length)
