"""The flexible four-bar as an independent Exudyn ANCF-beam multibody model.

It imports only the parameter, kinematics and error modules of :mod:`native_model` (shared
inputs), never its element, assembly or modal code, so that the cross-check compares two
independent implementations. Modules: :mod:`~exudyn_model.model` (the immutable model and
the modelling choices), :mod:`~exudyn_model.build` (builders), :mod:`~exudyn_model.measure`
(rigid motion, native state, outputs), :mod:`~exudyn_model.feedback` (voltages inside
Newton), :mod:`~exudyn_model.solve` (eigen, static, time integration),
:mod:`~exudyn_model.linearise` (the tangent model at a state of a run) and
:mod:`~exudyn_model.analysis` (the studies).
"""

from exudyn_model.analysis import (
    ExudynResponse,
    FrozenModes,
    frozen_modes,
    simulate,
    simulate_closed_loop,
    static_response,
    stiffness_damping_beta,
)
from exudyn_model.build import build_beam, build_cantilever, build_linkage
from exudyn_model.feedback import CallableFeedback, FeedbackLaw, FeedbackLoop, PeriodicStateFeedback
from exudyn_model.linearise import TangentSystem, tangent_system
from exudyn_model.measure import (
    coupler_midpoint,
    native_mode_shape,
    native_state,
    sensor_voltages,
)
from exudyn_model.mesh import link_mesh, native_dof_names
from exudyn_model.model import ExudynModel
from exudyn_model.piezo import actuator_moment_per_volt, sensor_gains
from exudyn_model.solve import eigen, integrate, linear_matrices, solve_static

__all__ = [
    "CallableFeedback",
    "ExudynModel",
    "ExudynResponse",
    "FeedbackLaw",
    "FeedbackLoop",
    "FrozenModes",
    "PeriodicStateFeedback",
    "TangentSystem",
    "actuator_moment_per_volt",
    "build_beam",
    "build_cantilever",
    "build_linkage",
    "coupler_midpoint",
    "eigen",
    "frozen_modes",
    "integrate",
    "link_mesh",
    "linear_matrices",
    "native_dof_names",
    "native_mode_shape",
    "native_state",
    "sensor_gains",
    "sensor_voltages",
    "simulate",
    "simulate_closed_loop",
    "solve_static",
    "static_response",
    "stiffness_damping_beta",
    "tangent_system",
]
