"""The model's output operators: linear maps from the elastic displacements ``q`` to what is
measured, at a crank angle.

* :class:`PointDisplacement` — the elastic displacement (X, Y) in the fixed frame of a point
  of a link (station ``s`` from its first node), by the Hermite interpolation of the element
  that holds it, rotated by the rigid link angle (eq. 16); the model's is the coupler
  midpoint, ``s = L/2`` of the coupler;
* :class:`SensorVoltages` — the sensor voltages ``v_s = D_s q`` (eq. 19), ``D_s`` of eq. (18)
  from the model's :class:`~native_model.assembly.Structure`.

Both depend on the mesh, the kinematics (the link angles at the crank angle) and the sensors
only, never on a propagation setting (crank speed, damping, subintervals, control): they
are part of the model (``model.outputs``, an :class:`OutputOperators`). Each gives its
matrices (n, k, N) at given crank angles (``at``) and, formed once per sampling and kept in
the operator, at the ``per`` evenly spaced angles ``2 pi j / per`` of one cycle (``sampled``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from native_model.assembly import rotation
from native_model.kinematics import FourBar
from native_model.mesh import Mesh


class _Sampled:
    """``sampled(per)``: the operator's ``at`` over one cycle, formed once per `per`."""

    def sampled(self, per: int) -> np.ndarray:
        """Matrices (per, k, N) at the crank angles ``2 pi j / per``, j = 0 .. per - 1 (kept:
        a periodic response indexes them by its sample number modulo `per`)."""
        per = int(per)
        if per not in self._by_sampling:
            self._by_sampling[per] = self.at(np.arange(per) * 2 * np.pi / per)
        return self._by_sampling[per]


@dataclass(frozen=True, eq=False)
class PointDisplacement(_Sampled):
    """The elastic displacement (X, Y) of the point at station `s` (m) of `link`.

    ``displacement(q, angles)`` interpolates displacements; ``at(angles)`` is the same map as
    matrices (n, 2, N) (the interpolation of each unit displacement).
    """

    mesh: Mesh
    fourbar: FourBar
    link: str
    s: float
    _by_sampling: dict = field(default_factory=dict, repr=False)

    def _interpolated(self, d: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """(X, Y) (n, 2, ...) from the element-frame nodal values `d` (n, 6, ...) at link angles
        `theta` (n,): linear axial, cubic Hermite transverse shape functions at the station."""
        el, x = self.mesh.element_at(self.link, self.s)
        xi, L = x / el.length, el.length
        U = (1 - xi) * d[:, 0] + xi * d[:, 3]
        h1, h2 = 1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3)
        h3, h4 = 3 * xi**2 - 2 * xi**3, L * (-xi**2 + xi**3)
        V = h1 * d[:, 1] + h2 * d[:, 2] + h3 * d[:, 4] + h4 * d[:, 5]
        c, sn = (f.reshape((-1,) + (1,) * (U.ndim - 1)) for f in (np.cos(theta), np.sin(theta)))
        return np.stack([c * U - sn * V, sn * U + c * V], axis=1)

    def _element(self, crank_angle):
        """The global DOF of the element holding the station, and the rotation R (n, 6, 6) of
        eq. (16) at the link angles of `crank_angle` with those angles."""
        th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
        el, _ = self.mesh.element_at(self.link, self.s)
        dofs = self.mesh.element_dofs[self.mesh.elements.index(el)]
        theta = self.fourbar.links(th1, 0.0)[self.link].angle
        return dofs, rotation(theta), theta

    def displacement(self, q: np.ndarray, crank_angle) -> np.ndarray:
        """Displacements (n, 2) of the displacements `q` (n, N) or (N,) at the n crank angles."""
        q = np.atleast_2d(q)
        dofs, R, theta = self._element(crank_angle)
        qe = np.concatenate([q, np.zeros((q.shape[0], 1))], axis=1)[:, dofs]
        return self._interpolated(np.einsum("nij,nj->ni", R, qe), theta)

    def at(self, crank_angle) -> np.ndarray:
        """Matrices (n, 2, N) mapping q to the displacement at the n crank angles."""
        dofs, R, theta = self._element(crank_angle)
        N = self.mesh.n_dof
        out = np.zeros((R.shape[0], 2, N + 1))        # column N: the constrained DOF's slot
        out[:, :, dofs] = self._interpolated(R, theta)
        return out[:, :, :N]


@dataclass(frozen=True, eq=False)
class SensorVoltages(_Sampled):
    """The sensor voltages ``D_s q`` (V): ``at(angles)`` the matrices (n, n_s, N)."""

    structure: object
    fourbar: FourBar
    _by_sampling: dict = field(default_factory=dict, repr=False)

    def at(self, crank_angle) -> np.ndarray:
        """``D_s`` (n, n_s, N) at the n crank angles (it depends on the link angles only)."""
        mo = self.structure.motion(self.fourbar, crank_angle, 0.0)
        return self.structure.sensor_matrices(mo)


@dataclass(frozen=True, eq=False)
class OutputOperators:
    """The output operators of a model: ``coupler_midpoint`` (X, Y of the coupler midpoint,
    m) and ``sensor_voltages`` (V)."""

    coupler_midpoint: PointDisplacement
    sensor_voltages: SensorVoltages

    @classmethod
    def of(cls, mesh: Mesh, fourbar: FourBar, structure, coupler_length: float) -> OutputOperators:
        """The operators of a model's mesh, kinematics and structure (coupler length in m)."""
        return cls(PointDisplacement(mesh, fourbar, "coupler", 0.5 * coupler_length),
                   SensorVoltages(structure, fourbar))

