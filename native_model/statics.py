"""Static response of the frozen linkage (crank locked, at rest) to actuator voltages."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from native_model.assembly import LinkageModel, assemble, build_model
from native_model.errors import InputError


def static_displacement(model: LinkageModel, crank_angle: float, volts: np.ndarray) -> np.ndarray:
    """Nodal displacements q of ``K q = -D_a v_a`` (eq. 19 with no motion, no inertia load)."""
    v = np.asarray(volts, dtype=float)
    if v.shape != (len(model.cfg.actuators),):
        raise InputError(f"volts: expected {len(model.cfg.actuators)} actuator voltages, got shape {v.shape}")
    s = assemble(model, [crank_angle], 0.0, damping="none")
    return scipy.linalg.solve(s.K_structural[0], -s.D_a[0] @ v, assume_a="sym")


def static_response(cfg, crank_angle: float, actuator: str, volts: float, mesh="paper") -> dict:
    """Coupler-midpoint response to `volts` on the actuator of link `actuator`.

    Returns ``coupler_midpoint_displacement_m`` (dX, dY) and ``coupler_midpoint_transverse_m``
    (in the coupler frame, + to the left of A->B).
    """
    model = build_model(cfg, mesh)
    v = np.zeros(len(cfg.actuators))
    idx = [i for i, p in enumerate(cfg.actuators) if p.link == actuator]
    if not idx:
        raise InputError(f"the {actuator} has no actuator patch", "actuator")
    v[idx] = volts
    q = static_displacement(model, crank_angle, v)
    d = model.outputs.coupler_midpoint.displacement(q, [crank_angle])[0]
    th2 = model.fourbar.links([crank_angle], 0.0)["coupler"].angle[0]
    dn = -np.sin(th2) * d[0] + np.cos(th2) * d[1]
    return {"coupler_midpoint_displacement_m": d, "coupler_midpoint_transverse_m": dn, "q": q}
