"""The tangent (linearised) Exudyn model at a state of a run.

At a state ``(u, u_t)`` of the ODE2 coordinates the equations of motion
``M u'' = f(u, u_t, t)`` (plus the constraints) linearise to
``M du'' + D du' + K du = 0`` with ``K = -df/du`` and ``D = -df/du_t`` (Exudyn's
``ComputeLinearizedSystem``). Every constraint of the linkage (revolute joints on node
positions, the crank's coordinate constraints) is linear in the coordinates, so the
constraint Jacobian is constant and the motions it allows are ``du = N z`` with ``N`` an
orthonormal basis of its null space. The projected ``N^T M N``, ``N^T D N``, ``N^T K N`` hold
everything of the tangent dynamics: the elastic and geometric stiffness of the deformed
state (axial forces, the large-rotation terms of the ANCF strains) and the damping.
Absolute nodal coordinates have a constant mass matrix and no gyroscopic terms; the rigid
motion enters only through the state.
"""

from __future__ import annotations

from dataclasses import dataclass

import exudyn as exu
import numpy as np

from exudyn_model.model import ExudynModel
from native_model.errors import NumericalError


@dataclass(frozen=True)
class TangentSystem:
    """The tangent system at one state, projected onto the constraints' null space.

    Attributes
    ----------
    M, D, K : numpy.ndarray
        ``(m, m)`` projected mass, damping and tangent stiffness.
    nullspace : numpy.ndarray
        ``(n_coordinates, m)`` orthonormal basis ``N`` of the allowed coordinate motions.
    """

    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    nullspace: np.ndarray


def tangent_system(model: ExudynModel, u, u_t) -> TangentSystem:
    """Linearise `model` about the ODE2 coordinates `u` and velocities `u_t`.

    The state is set as the system's initial state for Exudyn's linearisation and the
    initial state the model had is restored afterwards.

    Raises
    ------
    NumericalError
        If Exudyn's linearisation fails or returns non-finite matrices.
    """
    sd = model.mbs.systemData
    initial = exu.ConfigurationType.Initial
    keep = (np.array(sd.GetODE2Coordinates(initial)), np.array(sd.GetODE2Coordinates_t(initial)))
    try:
        sd.SetODE2Coordinates(np.asarray(u, float), configuration=initial)
        sd.SetODE2Coordinates_t(np.asarray(u_t, float), configuration=initial)
        M, K, D, _C, N = model.mbs.ComputeLinearizedSystem(returnConstraintNullspace=True)
    except Exception as exc:  # Exudyn raises plain exceptions on solver failure
        raise NumericalError(f"Exudyn linearisation failed: {exc}") from exc
    finally:
        sd.SetODE2Coordinates(keep[0], configuration=initial)
        sd.SetODE2Coordinates_t(keep[1], configuration=initial)
    N = np.asarray(N, float).T  # Exudyn returns the basis as rows
    M, K, D = (N.T @ np.asarray(a, float) @ N for a in (M, K, D))
    if not all(np.all(np.isfinite(a)) for a in (M, K, D)):
        raise NumericalError("Exudyn linearisation returned non-finite matrices")
    return TangentSystem(M, D, K, N)
