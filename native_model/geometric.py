"""Geometric stiffness of the linkage by the axial forces (``model.geometric_stiffness``).

The paper's KED model (``"none"``) leaves out the stiffening of the links by their axial
forces. With the nonlinear strain ``U' + 1/2 V'^2`` each element adds ``eps0_e(t) K_geo_e``
in its frame (:func:`native_model.element.geometric_stiffness`; composite section, beam and
layers), ``eps0_e = (u2 - u1)/L`` the element's mid-plane axial strain, transformed like the
structural stiffness (an extra term of the model's :class:`~native_model.assembly.Structure`).
Where the axial strain comes from:

* ``"quasi_static"`` — the elastic response to the rigid-body inertia loads at each crank
  angle, ``K_structural q = P`` (no elastic inertia): a known function of the angle, so the
  system stays linear and periodic.
* ``"dynamic"`` — the elastic solution itself. The strain then depends on the response it
  stiffens: the steady cycle is the fixed point of ``strains -> response -> strains``
  (:func:`dynamic_steady_state`), iterated from the quasi-static strains until they change by
  less than :data:`FIXED_POINT_TOL` of their peak; a transient gets the same iteration cycle
  by cycle (:func:`dynamic_march`). The propagators are built once, for the quasi-static
  model; the rest of the geometric stiffness, ``(K_G(eps) - K_G(eps_qs)) q``, enters each
  iteration as a force from the previous iterate held over each subinterval (exactly
  integrated, ``A^-1 (Phi - I)``), so an iteration costs one march of a cycle. The strain
  history of a cycle is tabulated at its subinterval boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from native_model.assembly import (
    LinkageModel,
    StiffnessTerm,
    assemble,
    build_structure,
    rotation,
)
from native_model.collocation import RADAU_C
from native_model.errors import InputError, NumericalError
from native_model.simulation import (
    FactoredClosedLoop,
    FactoredOpenLoop,
    MapClosedLoop,
    MapOpenLoop,
    Propagation,
    Propagator,
    Response,
    SteadyState,
    march,
    precompute,
    steady_state,
)

#: The settings of ``model.geometric_stiffness``.
SETTINGS = ("none", "quasi_static", "dynamic")
#: The dynamic fixed point stops when the element strains change by less than this fraction
#: of their largest value over the cycle between two iterations. An iteration is one march
#: of a cycle, so the tolerance can be far below every discretisation error (> 1e-3 in the
#: responses): the responses then change by less than ~1e-6 (the whole geometric term is a
#: 10-100 % correction at 398-600 rpm). Measured: 4-10 iterations at 100-600 rpm.
FIXED_POINT_TOL = 1e-6
#: Iterations at most before the fixed point is reported as not converging.
FIXED_POINT_MAX = 40


def element_strains(model: LinkageModel, q: np.ndarray, crank_angle) -> np.ndarray:
    """Mid-plane axial strain ``(u2 - u1)/L`` of every element, shape (n, n_e).

    ``q`` (n, N): elastic displacements in the fixed frame at the n crank angles (the rigid
    link angles rotate them into each element's frame, eq. 16).
    """
    q = np.atleast_2d(q)
    th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
    qe = np.concatenate([q, np.zeros((q.shape[0], 1))], axis=1)[:, model.mesh.element_dofs]
    links = model.fourbar.links(th1, 0.0)
    out = np.empty((q.shape[0], len(model.mesh.elements)))
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        R = rotation(links[el.link].angle)
        ax = R[:, [0, 3], :] @ qe[:, e, :, None]     # local u1, u2
        out[:, e] = (ax[:, 1, 0] - ax[:, 0, 0]) / const.L
    return out


def quasi_static_strains(model: LinkageModel, crank_angle, omega: float) -> np.ndarray:
    """Element strains (n, n_e) of the static elastic response ``K_structural q = P`` to the
    rigid-body inertia loads at each crank angle (`model` without geometric stiffness)."""
    sys_ = assemble(model, crank_angle, omega, damping="none")
    q = np.linalg.solve(sys_.K_structural, sys_.P[..., None])[..., 0]
    return element_strains(model, q, sys_.crank_angle)


@dataclass(frozen=True)
class StrainTable:
    """Element strains (n, n_e) at increasing crank angles (n,) over one cycle, interpolated
    linearly in the angle (the angle taken modulo 2 pi when the table is periodic)."""

    angles: np.ndarray
    strains: np.ndarray
    periodic: bool = True

    def __call__(self, motion) -> np.ndarray:
        """The tabulated strains interpolated at the crank angles of `motion`."""
        th = np.asarray(motion.crank_angle, float)
        th = np.mod(th, 2 * np.pi) if self.periodic else th
        kw = {"period": 2 * np.pi} if self.periodic else {}
        return np.stack([np.interp(th, self.angles, self.strains[:, e], **kw)
                         for e in range(self.strains.shape[1])], axis=1)


def _base(model: LinkageModel) -> LinkageModel:
    """`model` without extra stiffness terms (its structure rebuilt if it had any)."""
    if not model.structure.extra_terms:
        return model
    return _with_terms(model, ())


def _with_terms(model: LinkageModel, terms: tuple) -> LinkageModel:
    cfg = model.cfg
    st = build_structure(model.mesh, model.constants, model.actuator_of, model.sensor_of,
                         len(cfg.actuators), len(cfg.sensors), stiffness_terms=terms)
    return replace(model, structure=st)


def with_strains(model: LinkageModel, strains) -> LinkageModel:
    """`model` with the geometric stiffness ``eps0_e K_geo_e`` for the element strains given
    by ``strains(motion) -> (n, n_e)`` (replacing any geometric stiffness it had)."""
    K_geo = np.stack([c.K_geo for c in model.constants])
    return _with_terms(_base(model), (StiffnessTerm(K_geo, strains),))


def with_setting(model: LinkageModel) -> LinkageModel:
    """`model` with the geometric stiffness its ``cfg.model.geometric_stiffness`` asks for.

    ``"none"``: unchanged. ``"quasi_static"``: the strains of :func:`quasi_static_strains`.
    ``"dynamic"``: the same as the starting point of the fixed point; the dynamic strains
    come from :func:`dynamic_steady_state` / :func:`dynamic_march`.
    """
    setting = model.cfg.model.geometric_stiffness
    if setting not in SETTINGS:
        raise InputError(f"expected one of {SETTINGS}, got {setting!r}", "model.geometric_stiffness")
    if setting == "none":
        return model
    base = _base(model)
    return with_strains(base, lambda mo: quasi_static_strains(base, mo.crank_angle, mo.omega))


@dataclass(frozen=True)
class DynamicSolution:
    """A response with geometric stiffness from its own axial strains.

    ``propagators``: those of the quasi-static linearisation the iteration starts from;
    ``result``: the steady state or the marched response; ``strains``: the converged
    :class:`StrainTable` (a list, one per cycle, for a transient); ``iterations`` and
    ``change`` (last relative strain change) per cycle.
    """

    propagators: Propagator
    result: object
    strains: object
    iterations: list
    change: list


def _boundary_angles(S: int) -> np.ndarray:
    return np.arange(S + 1) * 2 * np.pi / S


def _relative_change(new: np.ndarray, old: np.ndarray) -> float:
    return float(np.max(np.abs(new - old)) / max(np.max(np.abs(new)), 1e-300))


def geometric_force(model: LinkageModel, q: np.ndarray, crank_angle, strains: np.ndarray) -> np.ndarray:
    """``sum_e R^T (eps_e K_geo_e) R q_e`` (n, N): the geometric stiffness of the element
    strains `strains` (n, n_e) applied to the displacements `q` (n, N) at the crank angles."""
    q = np.atleast_2d(q)
    n, N = q.shape
    th1 = np.atleast_1d(np.asarray(crank_angle, dtype=float))
    dofs = model.mesh.element_dofs
    qe = np.concatenate([q, np.zeros((n, 1))], axis=1)[:, dofs]
    links = model.fourbar.links(th1, 0.0)
    out = np.zeros((n, N + 1))
    for e, (el, const) in enumerate(zip(model.mesh.elements, model.constants)):
        R = rotation(links[el.link].angle)
        local = strains[:, e, None] * (const.K_geo @ (R @ qe[:, e, :, None])[..., 0].T).T
        np.add.at(out, (slice(None), dofs[e]), np.einsum("nji,nj->ni", R, local))
    return out[:, :N]


@dataclass(frozen=True)
class _Correction:
    """Maps of a force held over each subinterval into the state at its end, for the
    propagators of the quasi-static model: ``Gamma_k {M_k^-1 f, 0}`` with the exact
    ``Gamma_k = A_k^-1 (Phi_k - I)`` of the constant-matrix subinterval, open and closed loop."""

    base: LinkageModel
    mid: np.ndarray
    qs_mid: np.ndarray
    open_loop: np.ndarray
    closed_loop: np.ndarray | None

    @classmethod
    def of(cls, base: LinkageModel, prop: MapOpenLoop | MapClosedLoop, qs: StrainTable):
        S, N = prop.subintervals, base.n_dof
        mid = (np.arange(S) + 0.5) * 2 * np.pi / S
        Minv = np.linalg.inv(assemble(base, mid, 0.0, damping="none").M)   # M: the link angles only
        eye = np.eye(2 * N)

        def held(A, Phi):
            return np.linalg.solve(A, (Phi - eye)[:, :, :N]) @ Minv
        plant = prop.open_loop
        cl = held(plant.Ssys + plant.Ainv_D @ prop.Fy, prop.Phi_cl) if prop.controlled else None
        return cls(base, mid, qs(_Angles(mid)), held(plant.Ssys, plant.Phi), cl)

    def applied(self, prop: MapOpenLoop | MapClosedLoop, q_boundaries: np.ndarray,
                strains: np.ndarray) -> MapOpenLoop | MapClosedLoop:
        """`prop` with the affine terms of the force ``-(K_G(strains) - K_G(quasi-static)) q``
        held over each subinterval at its mid values (boundary averages of the previous
        iterate's `q_boundaries` (S + 1, N) and `strains` (S + 1, n_e))."""
        q_mid = 0.5 * (q_boundaries[:-1] + q_boundaries[1:])
        d_mid = 0.5 * (strains[:-1] + strains[1:]) - self.qs_mid
        f = -geometric_force(self.base, q_mid, self.mid, d_mid)
        plant = prop.open_loop
        plant = replace(plant, gQ=plant.gQ + np.einsum("kij,kj->ki", self.open_loop, f))
        if self.closed_loop is None:
            return plant
        return replace(prop, plant=plant, g_cl=prop.g_cl + np.einsum("kij,kj->ki", self.closed_loop, f))


@dataclass(frozen=True)
class _Angles:
    """The crank angles of a motion (what :class:`StrainTable` reads)."""

    crank_angle: np.ndarray


def _quasi_static_start(model: LinkageModel, settings: Propagation):
    base = _base(model)
    # the fixed point works on the paper scheme's per-subinterval maps (held force per subinterval)
    st = replace(settings, scheme="paper")
    ang = _boundary_angles(st.subintervals)
    table = StrainTable(ang[:-1], quasi_static_strains(base, ang[:-1], st.crank_speed))
    prop = precompute(with_strains(base, table), st)
    return base, ang, table, prop, _Correction.of(base, prop, table)


def dynamic_steady_state(model: LinkageModel, settings: Propagation,
                         tol: float = FIXED_POINT_TOL) -> DynamicSolution:
    """Steady cycle with the geometric stiffness of its own strains (the fixed point).

    The propagators are those of the quasi-static model (built once); the difference of the
    geometric stiffness of the current strains from the quasi-static one enters as a force
    ``-(K_G(eps) - K_G(eps_qs)) q`` from the previous iterate, held over each subinterval. At
    the fixed point this is the dynamic model (to the O(dt^2) of the subinterval scheme).
    Each iteration is a periodic solve with the fixed monodromy matrix; it stops when the
    boundary strains change by less than `tol` of their peak. `settings`: the propagation's
    (its ``subintervals``, always on the paper scheme; given gains: the unsaturated
    closed loop).

    Raises
    ------
    NumericalError
        If the strains change by more than `tol` after :data:`FIXED_POINT_MAX` iterations.
    """
    base, ang, qs, prop, corr = _quasi_static_start(model, settings)
    Phi_T, _ = prop.monodromy()
    mu = np.linalg.eigvals(Phi_T)
    if np.max(np.abs(mu)) >= 1.0:
        raise NumericalError(f"the quasi-static geometric-stiffness loop is unstable: |mu| = {np.max(np.abs(mu)):.6f}")
    lu = scipy.linalg.lu_factor(np.eye(Phi_T.shape[0]) - Phi_T)
    p, table = prop, None
    strains = qs.strains[np.arange(ang.size) % qs.strains.shape[0]]
    for it in range(1, FIXED_POINT_MAX + 1):
        _, yp = p.monodromy()
        y0 = scipy.linalg.lu_solve(lu, yp, check_finite=False)
        if not np.all(np.isfinite(y0)):
            raise NumericalError(f"dynamic geometric stiffness: the fixed point diverges (iteration {it})")
        resp = march(p, 1, None, y0=y0)
        new = element_strains(base, resp.q, ang)
        change = _relative_change(new, strains)
        strains = new
        if change < tol:
            table = StrainTable(ang[:-1], new[:-1])
            return DynamicSolution(prop, SteadyState(y0, mu, resp), table, [it], [change])
        p = corr.applied(prop, resp.q, new)
    raise NumericalError(f"dynamic geometric stiffness: the strains still change by {change:.1e} "
                         f"(> {tol:g}) after {FIXED_POINT_MAX} fixed-point iterations")


def _stage_displacements(prop: FactoredOpenLoop, y0: np.ndarray) -> np.ndarray:
    """Displacements (3 S, N) at the three stages of every step of one cycle from `y0`."""
    N = prop.n_dof
    out = np.empty((prop.subintervals, 3, N))
    x = y0
    for k in range(prop.subintervals):
        x_next, st = prop.steps.advance(k, x)
        out[k, 0], out[k, 1], out[k, 2] = st[0][N:], st[1][N:], x_next[N:]
        x = x_next
    return out.reshape(-1, N)


def dynamic_steady_cycle(model: LinkageModel, settings: Propagation, tol: float = FIXED_POINT_TOL) -> DynamicSolution:
    """Uncontrolled steady cycle of the dynamic model by Radau IIA collocation with `settings`
    (``subintervals`` steps per cycle).

    The fixed point of :func:`dynamic_steady_state` on the Radau scheme: the element strains
    are tabulated at the stage angles of every step (the angles at which the collocation
    evaluates its matrices), so at the fixed point each stage equation carries the geometric
    stiffness of its own stage state, i.e. this is the collocation solution of the dynamic
    model itself (order 5, no held force). Each iteration rebuilds the banded step factors
    with the previous iterate's strains (cheap: O(N) per step) and solves the periodic state
    by Newton-Krylov shooting; it starts from the quasi-static strains and stops when the
    strains change by less than `tol` of their peak.

    Raises
    ------
    NumericalError
        If the strains change by more than `tol` after :data:`FIXED_POINT_MAX` iterations,
        or the loop is unstable.
    """
    base = _base(model)
    n = settings.subintervals
    ang = ((np.arange(n)[:, None] + RADAU_C[None, :]) * 2 * np.pi / n).ravel()
    table = [StrainTable(ang, quasi_static_strains(base, ang, settings.crank_speed))]
    current = with_strains(base, lambda motion: table[0](motion))
    for it in range(1, FIXED_POINT_MAX + 1):
        prop = precompute(current, settings)
        if not isinstance(prop, FactoredOpenLoop):
            raise InputError("the Radau dynamic steady cycle needs sparse damping (none or stiffness), "
                             f"got {settings.damping!r}", "model.damping")
        ss = steady_state(prop)
        new = element_strains(base, _stage_displacements(prop, ss.y0), ang)
        change = _relative_change(new, table[0].strains)
        table[0] = StrainTable(ang, new)
        if change < tol:
            return DynamicSolution(prop, ss, table[0], [it], [change])
    raise NumericalError(f"dynamic geometric stiffness: the strains still change by {change:.1e} "
                         f"(> {tol:g}) after {FIXED_POINT_MAX} fixed-point iterations")


@dataclass(frozen=True)
class QuasiStaticSteps:
    """Factored Radau steps of the quasi-static model, the start of :func:`dynamic_transient`.

    ``base``: the model without geometric stiffness; ``angles`` (3 S): the stage angles of
    one cycle; ``strains`` (3 S, n_e): the quasi-static strains there (interpolated from
    every degree: they only start the fixed point, whose limit does not depend on them);
    ``propagators``: the steps with those strains (closed loop if built with gains).
    """

    base: LinkageModel
    angles: np.ndarray
    strains: np.ndarray
    propagators: FactoredOpenLoop | FactoredClosedLoop

    @classmethod
    def of(cls, model: LinkageModel, settings: Propagation) -> QuasiStaticSteps:
        """The steps of `model`'s quasi-static linearisation with `settings` (``subintervals``
        steps per cycle; closed loop with given gains)."""
        base = _base(model)
        n = settings.subintervals
        ang = ((np.arange(n)[:, None] + RADAU_C[None, :]) * 2 * np.pi / n).ravel()
        deg = np.arange(360) * 2 * np.pi / 360
        table = StrainTable(deg, quasi_static_strains(base, deg, settings.crank_speed))
        eps = table(_Angles(ang))
        prop = precompute(with_strains(base, StrainTable(ang, eps)), settings)
        if not isinstance(prop, FactoredOpenLoop | FactoredClosedLoop):
            raise InputError("the Radau dynamic transient needs sparse damping (none or stiffness), "
                             f"got {settings.damping!r}", "model.damping")
        return cls(base, ang, eps, prop)

    @property
    def open_loop(self) -> QuasiStaticSteps:
        """The same steps, open loop."""
        return replace(self, propagators=self.propagators.open_loop)


def dynamic_transient(qs: QuasiStaticSteps, cycles: int, limit: float | None = None,
                      tol: float = FIXED_POINT_TOL) -> DynamicSolution:
    """March `cycles` cycles from the zero elastic state with the geometric stiffness of the
    response's own strains, by Radau collocation (factored steps, :class:`QuasiStaticSteps`).

    The steps are those of the quasi-static model, built once; the rest of the geometric
    stiffness, ``-(K_G(eps) - K_G(eps_qs)) q``, enters as a force at the collocation stages,
    from the previous iterate's stage displacements and strains. Each cycle is marched from
    its start state until its stage strains change by less than `tol` of their peak (the
    first pass of a cycle uses the previous cycle's forces, the first cycle none); at that
    fixed point each stage equation has the geometric stiffness of its own state: the
    collocation solution of the dynamic model, with no held force (:func:`dynamic_march`
    does the same on the paper scheme's maps). Closed loop if `qs` was built with gains
    (saturating at `limit`).

    Raises
    ------
    NumericalError
        If a cycle's strains still change by more than `tol` after :data:`FIXED_POINT_MAX`
        iterations.
    """
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    base, ang, eps_qs, prop = qs.base, qs.angles, qs.strains, qs.propagators
    n, N = prop.subintervals, base.n_dof

    def one_pass(y0, loads):
        r = march(prop, 1, limit, y0=y0, loads=loads, stages=True)
        Q = r.stage_q.reshape(-1, N)
        new = element_strains(base, Q, ang)
        return r, new, -geometric_force(base, Q, ang, new - eps_qs).reshape(n, 3 * N)

    parts, tables, its, changes = _cycle_by_cycle(cycles, tol, ang, eps_qs, None, one_pass)
    return DynamicSolution(prop, _joined(parts, prop.dt * n), tables, its, changes)


def dynamic_march(model: LinkageModel, settings: Propagation, cycles: int, limit: float | None = None,
                  tol: float = FIXED_POINT_TOL) -> DynamicSolution:
    """March `cycles` cycles from the zero elastic state with the geometric stiffness of the
    response's own strains, cycle by cycle.

    As :func:`dynamic_steady_state`, on the quasi-static propagators: each cycle is marched
    from its start state, its strains re-tabulated at the S + 1 boundaries and the cycle
    marched again with the corresponding held force until the strains change by less than
    `tol` of their peak (the first pass of a cycle uses the previous cycle's strains and
    displacements, the first cycle's the quasi-static ones). `limit` clips the control
    voltages as in :func:`native_model.simulation.march`. The result is the concatenated
    response.
    """
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    base, ang, qs, prop, corr = _quasi_static_start(model, settings)
    S = prop.subintervals

    def one_pass(y0, p):
        r = march(p, 1, limit, y0=y0)
        new = element_strains(base, r.q, ang)
        return r, new, corr.applied(prop, r.q, new)

    strains = qs.strains[np.arange(ang.size) % qs.strains.shape[0]]
    parts, tables, its, changes = _cycle_by_cycle(cycles, tol, ang, strains, prop, one_pass)
    return DynamicSolution(prop, _joined(parts, prop.dt * S), tables, its, changes)


def _cycle_by_cycle(cycles: int, tol: float, ang: np.ndarray, strains: np.ndarray, carry, one_pass):
    """The transient fixed point, cycle by cycle: ``one_pass(y0, carry)`` marches one cycle from
    `y0` and returns the response, its strains and the next pass's `carry` (its force or
    propagators); each cycle is passed again until its strains change by less than `tol`, and
    the next cycle starts from its end state with the last `carry` as predictor.

    Returns the per-cycle responses, strain tables, iteration counts and last changes.
    """
    y0, parts, tables, its, changes = None, [], [], [], []
    for _ in range(cycles):
        for it in range(1, FIXED_POINT_MAX + 1):
            r, new, carry = one_pass(y0, carry)
            change = _relative_change(new, strains)
            strains = new
            if change < tol:
                break
        else:
            raise NumericalError(f"dynamic geometric stiffness: a transient cycle's strains still change "
                                 f"by {change:.1e} (> {tol:g}) after {FIXED_POINT_MAX} iterations")
        parts.append(r)
        tables.append(StrainTable(ang, new, periodic=False))
        its.append(it)
        changes.append(change)
        y0 = np.concatenate([r.dq[-1], r.q[-1]])
    return parts, tables, its, changes


def _joined(parts: list, period: float) -> Response:
    """One :class:`Response` of consecutive one-cycle responses (shared boundaries once)."""
    def cat(name, shift=None):
        arrays = [getattr(r, name)[:-1] + (0 if shift is None else c * shift) for c, r in enumerate(parts)]
        last = getattr(parts[-1], name)[-1:] + (0 if shift is None else (len(parts) - 1) * shift)
        return np.concatenate(arrays + [last])
    return Response(cat("time", period), cat("crank_angle", 2 * np.pi), cat("q"), cat("dq"),
                    cat("voltages"), cat("saturated"))
