"""Running eigenvalues at the paper's speed: the native model against the tangent Exudyn model.

The *running* eigenvalues at a crank angle are those of the linear system the model has at
that instant, ``det(lambda^2 M + lambda C + K) = 0``; frequency ``|lambda| / 2 pi`` and damping
ratio ``-Re(lambda) / |lambda|`` of the underdamped ones, lowest first.

* Exudyn: the tangent system (:func:`exudyn_model.tangent_system`) about a state of a run at
  the crank speed: the rigid motion itself (zero elastic state), or its steady cycle
  (marched), whose deformation carries the axial forces and rotations that stiffen it.
* Native: ``M, C, K`` assembled at the same angle and speed (centrifugal, gyroscopic and
  rigid-motion terms, stiffness-proportional damping), with the geometric stiffness of its
  setting: none (the paper's KED), the quasi-static strains, or the converged strains of its
  own dynamic steady cycle.

About the rigid motion both linearise the same undeformed linkage, which isolates the
discretisations and the coordinates (native: displacements in the fixed frame; Exudyn:
absolute nodal coordinates). About the steady cycle the difference measures what the
native linear periodic system lacks of the nonlinear model's tangent dynamics. Both sides
on the same mesh (patch-end nodes on both).
"""

from __future__ import annotations

import numpy as np

from native_model.assembly import assemble, build_model
from native_model.geometric import _base, dynamic_steady_state, with_setting, with_strains
from native_model.parameters import Config, with_overrides
from native_model.simulation import Propagation

#: Underdamped: damping ratio below this (stiffness-proportional damping overdamps the
#: element and axial modes, which are then real pairs of no interest here).
UNDERDAMPED = 0.3


def underdamped_eigenvalues(M, C, K, count: int) -> np.ndarray:
    """The `count` lowest underdamped eigenvalues (``Im > 0``, increasing) of ``(M, C, K)``.

    Raises
    ------
    ValueError
        If the system has fewer than `count` underdamped eigenvalues.
    """
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    lam = np.linalg.eigvals(A)
    lam = lam[(lam.imag > 0) & (-lam.real < UNDERDAMPED * np.abs(lam))]
    if lam.size < count:
        raise ValueError(f"only {lam.size} underdamped eigenvalues, {count} asked for")
    return lam[np.argsort(lam.imag)][:count]


def frequency_hz(lam) -> np.ndarray:
    """Undamped-equivalent frequency ``|lambda| / 2 pi`` (Hz)."""
    return np.abs(lam) / (2 * np.pi)


def damping_ratio(lam) -> np.ndarray:
    """``-Re(lambda) / |lambda|``."""
    return -np.real(lam) / np.abs(lam)


def native_running(cfg: Config, mesh, angles, count: int, subintervals: int) -> np.ndarray:
    """Running eigenvalues (n_angles, count) of the native model with its geometric stiffness.

    ``"dynamic"``: the geometric stiffness of the converged strains of its steady cycle
    (:func:`native_model.geometric.dynamic_steady_state` with `subintervals`).
    """
    model = build_model(cfg, mesh)
    if cfg.model.geometric_stiffness == "dynamic":
        model = with_strains(_base(model), dynamic_steady_state(model, Propagation.of(cfg, subintervals)).strains)
    else:
        model = with_setting(model)
    s = assemble(model, np.asarray(angles, float), cfg.operation.crank_speed, cfg.model.damping,
                 cfg.model.damping_ratio)
    return np.array([underdamped_eigenvalues(s.M[i], s.C[i], s.K[i], count) for i in range(len(angles))])


def exudyn_rigid_running(cfg: Config, mesh, angles, count: int) -> np.ndarray:
    """Running eigenvalues (n_angles, count) of the Exudyn tangent system about the rigid
    motion (undeformed linkage at each angle with the rigid-body velocities)."""
    import exudyn_model as em

    beta = em.stiffness_damping_beta(cfg, mesh)
    out = []
    for th in np.asarray(angles, float):
        m = em.build_linkage(cfg, mesh, float(th), beta=beta)
        ut = np.asarray(m.mbs.systemData.GetODE2Coordinates_t(_initial()), float)
        t = em.tangent_system(m, np.zeros(m.n_coordinates), ut)
        out.append(underdamped_eigenvalues(t.M, t.D, t.K, count))
    return np.array(out)


def exudyn_steady_running(cfg: Config, mesh, angles, count: int, cycles: int, steps_per_cycle: int) -> np.ndarray:
    """Running eigenvalues (n_angles, count) of the Exudyn tangent system about its own
    steady cycle: marched `cycles` cycles from the rigid motion (as the cross-check's
    uncontrolled response), linearised at the last cycle's steps nearest the angles."""
    import exudyn_model as em

    m = em.build_linkage(cfg, mesh, 0.0, beta=em.stiffness_damping_beta(cfg, mesh))
    T = cfg.operation.period
    _t, U, Ut, _V, _w = em.integrate(m, cycles * T, T / steps_per_cycle)
    steps = (cycles - 1) * steps_per_cycle + np.rint(np.mod(angles, 2 * np.pi) / (2 * np.pi)
                                                      * steps_per_cycle).astype(int)
    out = []
    for k in steps:
        t = em.tangent_system(m, U[k], Ut[k])
        out.append(underdamped_eigenvalues(t.M, t.D, t.K, count))
    return np.array(out)


def _initial():
    import exudyn as exu
    return exu.ConfigurationType.Initial


def relative_frequency_difference(native: np.ndarray, exudyn: np.ndarray) -> np.ndarray:
    """``f_native / f_exudyn - 1`` per angle and mode (sorted by frequency on both sides)."""
    return frequency_hz(native) / frequency_hz(exudyn) - 1.0


def running_eigenvalue_comparison(cfg: Config, rpm: float, angles_deg, *, mesh=4, count: int = 3,
                                  subintervals: int = 1440, cycles: int = 12, steps_per_cycle: int = 2000,
                                  variants=("none", "quasi_static", "dynamic")) -> dict:
    """Running eigenvalues of Exudyn's tangent system and of the native variants at `rpm`.

    Returns ``rigid`` (native none against Exudyn about the rigid motion) and ``steady``
    (every variant against Exudyn about its steady cycle): per comparison the relative
    frequency differences (n_angles, count), their largest magnitude and RMS, and the
    damping-ratio differences' largest magnitude; plus the Exudyn frequencies and ratios.
    Stiffness-proportional damping on both sides (as the cross-check's responses).
    """
    c = with_overrides(cfg, model={"damping": "stiffness"}, operation={"crank_speed_rpm": float(rpm)})
    ang = np.radians(np.asarray(angles_deg, float))

    def summary(nat, exu):
        d = relative_frequency_difference(nat, exu)
        return {"rel_freq": d, "max_abs": float(np.max(np.abs(d))), "rms": float(np.sqrt(np.mean(d**2))),
                "damping_ratio_max_abs": float(np.max(np.abs(damping_ratio(nat) - damping_ratio(exu))))}

    def variant(v):
        return with_overrides(c, model={"geometric_stiffness": v})
    ex_rigid = exudyn_rigid_running(c, mesh, ang, count)
    ex_steady = exudyn_steady_running(c, mesh, ang, count, cycles, steps_per_cycle)
    return {
        "rpm": float(rpm), "angles_deg": list(map(float, angles_deg)), "mesh": mesh, "modes": count,
        "rigid": summary(native_running(variant("none"), mesh, ang, count, subintervals), ex_rigid),
        "steady": {v: summary(native_running(variant(v), mesh, ang, count, subintervals), ex_steady)
                   for v in variants},
        "exudyn_rigid_hz": frequency_hz(ex_rigid), "exudyn_steady_hz": frequency_hz(ex_steady),
        "exudyn_steady_damping_ratio": damping_ratio(ex_steady),
    }
