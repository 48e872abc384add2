"""The flexible four-bar as an independent Exudyn ANCF-beam multibody model.

It imports only the parameter, kinematics and error modules of :mod:`native_model` (shared
inputs), never its element, assembly or modal code, so that the cross-check compares two
independent implementations. See :mod:`exudyn_model.model` for the modelling choices.
"""

from exudyn_model.analysis import (
    ExudynResponse,
    FeedbackLoop,
    FrozenModes,
    frozen_modes,
    integrate,
    simulate,
    solve_static,
    static_response,
    stiffness_damping_beta,
)
from exudyn_model.mesh import link_mesh, native_dof_names
from exudyn_model.model import ExudynModel, build_beam, build_cantilever, build_linkage, eigen
from exudyn_model.piezo import actuator_moment_per_volt, sensor_gains

__all__ = [
    "ExudynModel",
    "ExudynResponse",
    "FeedbackLoop",
    "FrozenModes",
    "actuator_moment_per_volt",
    "build_beam",
    "build_cantilever",
    "build_linkage",
    "eigen",
    "frozen_modes",
    "integrate",
    "link_mesh",
    "native_dof_names",
    "sensor_gains",
    "simulate",
    "solve_static",
    "static_response",
    "stiffness_damping_beta",
]
