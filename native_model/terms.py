"""The model split into named physical terms, each computed by the production element code.

An element's constants are linear in its section properties and end masses, and the local
matrices of eq. (13) are linear in the constants. Building :class:`ElementConstants` from a
subset of the contributions and keeping a subset of its fields therefore gives that part of
``Mbar, Cbar, Kbar, Pbar`` exactly, through the same generated code and the same
:func:`~native_model.element.local_matrices` and assembly as the model itself. The terms
(:data:`TERMS`) partition the model: their sum is the model's matrices to round-off.

``beam``, ``actuator_layers``, ``sensor_layers``
    The structural part (``M`` and ``K``) of the bare link and of the layer pairs, without
    rotary inertia and (sensors) without the eq. (4c) stiffening.
``sensor_stiffening``
    The eq. (4c) part ``e31**2 / (xi33T - d31**2 E)`` of the sensor layers' modulus (``K``).
``rotary_inertia``
    Every ``rho I`` contribution of the beam and the layers: ``M2`` in ``M`` and its
    rigid-motion parts (``M_spin``, ``P_tan``).
``joint_mass``
    The joint masses, which flexlink keeps inside the element that ends at the joint (all
    their parts: ``M``, ``M_spin``, ``G``, loads).
``G``, ``theta_dot2``, ``theta_ddot``, ``frame_acceleration``
    The rigid-motion parts of the distributed (``rho A``) mass: ``G`` (in ``Cbar = 2
    theta' G`` and ``theta'' G`` of ``Kbar``); ``-theta'**2 M_spin`` and ``theta'**2 P_cf``;
    ``-theta'' P_tan``; ``-a_x P_x - a_y P_y``.

At the assembly (eqs. 17-19) each term is transformed like the whole, so an element term
also enters the global ``C`` and ``K`` through ``R'`` and ``R''``; the configured physical
damping is one more term there (:data:`ASSEMBLY_ONLY`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from dataclasses import fields as dataclass_fields

import numpy as np

from native_model.assembly import LinkageModel, assemble, build_structure, element_inputs
from native_model.element import (
    ElementConstants,
    EndMasses,
    Segment,
    element_constants_many,
    local_matrices,
)

#: The fields of :class:`ElementConstants` that mass contributes to (the joint masses'
#: term keeps all of them).
MASS_FIELDS = ("M", "M_spin", "G", "P_x", "P_y", "P_cf", "P_tan")


@dataclass(frozen=True)
class Term:
    """One named term: which contributions of the element it takes and which fields it keeps.

    Attributes
    ----------
    name : str
    source : str
        The contributions its constants are built from (a key of :func:`source_inputs`).
    fields : tuple of str
        The fields of :class:`ElementConstants` it keeps; every other one (but ``L``) is
        zeroed, the piezo matrices included.
    """

    name: str
    source: str
    fields: tuple


TERMS = (
    Term("beam", "beam", ("M", "K", "K_geo")),
    Term("actuator_layers", "actuator_layers", ("M", "K", "K_geo")),
    Term("sensor_layers", "sensor_layers", ("M", "K", "K_geo")),
    Term("sensor_stiffening", "sensor_stiffening", ("K", "K_geo")),
    Term("rotary_inertia", "rotary_inertia", ("M", "M_spin", "P_tan")),
    Term("joint_mass", "joint_mass", MASS_FIELDS),
    Term("G", "distributed_mass", ("G",)),
    Term("theta_dot2", "distributed_mass", ("M_spin", "P_cf")),
    Term("theta_ddot", "distributed_mass", ("P_tan",)),
    Term("frame_acceleration", "distributed_mass", ("P_x", "P_y")),
)
TERM_NAMES = tuple(t.name for t in TERMS)
#: Terms that exist only after assembly.
ASSEMBLY_ONLY = ("physical_damping",)


def _is_sensor(seg: Segment, sensors) -> bool:
    """A layer segment is a sensor's when a sensor coupling of the element has its span
    (the assembly builds both from the same patch span)."""
    return any(c.x1 == seg.x1 and c.x2 == seg.x2 for c in sensors)


def source_inputs(model: LinkageModel) -> dict:
    """Per contribution, the arguments of :func:`element_constants_many` for every element.

    The bare beam is the first segment of each element (``assembly.element_inputs``); the
    layer segments follow. The sensor-stiffening share of a sensor segment's ``EA``, ``EI``
    is ``1 - modulus / sensor_modulus`` (the two moduli of the parameter set).
    """
    cfg = model.cfg
    stiff = 1.0 - cfg.modulus(cfg.materials.sensor) / cfg.sensor_modulus()
    inputs, _, _ = element_inputs(cfg, model.mesh)
    out = {k: [] for k in ("beam", "actuator_layers", "sensor_layers", "sensor_stiffening",
                           "rotary_inertia", "joint_mass", "distributed_mass")}
    for L, segs, masses, _, sens in inputs:
        beam, layers = segs[0], segs[1:]
        is_s = [_is_sensor(s, sens) for s in layers]
        act = [s for s, k in zip(layers, is_s) if not k]
        sen = [s for s, k in zip(layers, is_s) if k]
        empty = [Segment(0.0, L, 0.0, 0.0, 0.0, 0.0)]
        parts = {
            "beam": [replace(beam, rhoI=0.0)],
            "actuator_layers": [replace(s, rhoI=0.0) for s in act],
            "sensor_layers": [replace(s, rhoI=0.0, EA=s.EA * (1 - stiff), EI=s.EI * (1 - stiff))
                              for s in sen],
            "sensor_stiffening": [replace(s, rhoA=0.0, rhoI=0.0, EA=s.EA * stiff, EI=s.EI * stiff)
                                  for s in sen],
            "rotary_inertia": [replace(s, rhoA=0.0, EA=0.0, EI=0.0) for s in segs],
            "distributed_mass": [replace(s, rhoI=0.0, EA=0.0, EI=0.0) for s in segs],
        }
        for k, v in parts.items():
            out[k].append((L, v or empty, EndMasses()))
        out["joint_mass"].append((L, empty, masses))
    return out


def _keep(const: ElementConstants, fields) -> ElementConstants:
    """`const` with every array field outside `fields` zeroed."""
    return replace(const, **{f.name: np.zeros_like(getattr(const, f.name))
                             for f in dataclass_fields(const) if f.name not in ("L", *fields)})


def term_constants(model: LinkageModel) -> dict:
    """Term name -> tuple of per-element :class:`ElementConstants` of that term alone."""
    by_source = {k: element_constants_many(v) for k, v in source_inputs(model).items()}
    return {t.name: tuple(_keep(c, t.fields) for c in by_source[t.source]) for t in TERMS}


def element_terms(consts: dict, e: int, state) -> dict:
    """Term name -> ``(Mbar, Cbar, Kbar, Pbar)`` of element `e` at the rigid-motion `state`.

    ``state`` is ``(theta, dtheta, ddtheta, ddX0, ddY0)`` as for ``local_matrices``.
    """
    return {name: local_matrices(c[e], *state) for name, c in consts.items()}


def assembled_terms(model: LinkageModel, consts: dict, crank_angle, omega: float, damping: str,
                    ratio: float) -> dict:
    """Term name -> ``(M, C, K, P)`` assembled at the crank angles, plus ``physical_damping``.

    Each term is assembled with the model's own assembly (no physical damping); the share of
    ``C`` and ``K`` of the physical damping model `damping` of `ratio` is the difference of the
    model assembled with and without it.
    """
    out = {}
    cfg = model.cfg
    for name, c in consts.items():
        part = replace(model, constants=c, structure=build_structure(
            model.mesh, c, model.actuator_of, model.sensor_of, len(cfg.actuators),
            len(cfg.sensors)))
        s = assemble(part, crank_angle, omega, damping="none")
        out[name] = (s.M, s.C, s.K, s.P)
    full = assemble(model, crank_angle, omega, damping=damping, ratio=ratio)
    bare = assemble(model, crank_angle, omega, damping="none")
    out["physical_damping"] = (np.zeros_like(full.M), full.C - bare.C, full.K - bare.K,
                               np.zeros_like(full.P))
    return out
