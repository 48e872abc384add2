"""Time response over crank cycles: per-step affine maps of the periodic system.

The cycle is cut into ``S`` subintervals (sec. 2.2); the controller's gains are constant over
each. Two time schemes give the step maps ``x_{k+1} = Phi_k x_k + g_k + G_k v``:

* ``radau`` (default) — Radau IIA collocation of the time-varying second-order system
  (:mod:`native_model.collocation`: order 5, L-stable), ``steps_per_subinterval`` steps per
  subinterval; responses are sampled from the collocation polynomial at a fixed angular
  resolution (default 1 degree), independent of the step;
* ``paper`` — the paper's: matrices frozen at each subinterval's mid-angle and the affine
  system ``x' = Ssys x + A^-1 (Q + D v)`` propagated exactly by the matrix exponential of the
  augmented matrix (2nd order in the step); responses at the subinterval boundaries.

The system is periodic: the propagator of one cycle is built once (:func:`precompute`) and
reused for every cycle. There is one propagator type per loop and path (the closed-loop types
carry the open-loop plant as ``plant``): :class:`FactoredOpenLoop` / :class:`FactoredClosedLoop`
(full path, Radau steps as banded factors, sparse damping), :class:`MapOpenLoop` /
:class:`MapClosedLoop` (full path, explicit step maps of either scheme) and
:class:`ModalOpenLoop` / :class:`ModalClosedLoop` (the modal path). :func:`march` and
:func:`steady_state` work on any of them; ``controlled`` is a property of the type.

Two paths:

* ``full`` — the physical state ``x = {q', q}`` without truncation (the reference);
* ``modal`` — the paper's truncated path: the retained complex modes only (5 modes = 10
  complex states in the example), diagonal modal equations (24), projected with the left
  eigenvectors at each subinterval boundary ``z_{k+1} = W_{k+1} A_{k+1} X_k z_k``; the
  diagonal modal equations are propagated exactly (the paper's scheme by construction).

Control ``v_a = F z_c + v_2`` (sec. 3.2) enters continuously (the closed loop is propagated
exactly). When the unsaturated voltage at a subinterval's start exceeds the actuator limit,
that subinterval is propagated open-loop with the saturated voltage held constant over it
(reported as ``saturated_fraction``).

Periodic steady state from the one-cycle transition (monodromy) matrix ``Phi`` and the
particular response ``x_p`` from a zero start: ``x0 = (I - Phi)^-1 x_p``; the Floquet
multipliers are the eigenvalues of ``Phi`` (stable iff all ``|mu| < 1``).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from native_model.assembly import (
    DAMPING_MODELS,
    LinkageModel,
    assemble,
    stiffness_damping_coefficient,
)
from native_model.collocation import (
    RADAU_C,
    FactoredSteps,
    StateFeedback,
    closed_loop_maps,
    lagrange_weights,
)
from native_model.control import ModalController, design_at, subinterval_midpoints
from native_model.errors import InputError, NumericalError
from native_model.modes import ComplexModes, continued_modes, state_space
from native_model.parameters import Config
from native_model.stage_systems import model_step_maps
from native_model.subinterval_maps import pieces_per_subinterval, subinterval_maps


class _Cycle:
    """What every propagator of one crank cycle offers (the protocol of :func:`march` and
    :func:`steady_state`).

    ``subintervals`` counts the steps of one cycle (``steps_per_subinterval`` per control
    subinterval for the Radau scheme), ``dt`` is the step; boundary k sits at angle
    ``k * 2 pi / subintervals`` and step k spans boundaries k..k+1. The propagated state is
    the physical ``x = {q', q}`` (full path) or the retained modal coordinates (modal path).
    Dense output (Radau): the response is sampled at ``sample_step`` (the step of each sample
    of one cycle) with Lagrange weights ``sample_weights`` (n_s, 4) on the nodes (start,
    stage 1, stage 2, end); without it (``sample_step`` None) every boundary is a sample.
    """

    #: Whether the propagation includes a control law (the closed-loop types).
    controlled = False
    #: Whether the propagated state is the physical ``x = {q', q}`` (not modal coordinates).
    physical = True

    @property
    def samples_per_cycle(self) -> int:
        """Response samples per crank cycle."""
        return self.subintervals if self.sample_step is None else len(self.sample_step)

    @property
    def open_loop(self):
        """The same propagation without the control law."""
        return self

    @property
    def n_states(self) -> int:
        """Dimension of the propagated state."""
        return 2 * self.n_dof

    def initial_state(self, x0: np.ndarray | None) -> np.ndarray:
        """The propagated state at angle 0 of the physical state `x0` (None: zero)."""
        return np.zeros(self.n_states) if x0 is None else np.asarray(x0, float).copy()

    def physical_state(self, y0: np.ndarray) -> np.ndarray:
        """The physical state ``{q', q}`` at angle 0 of the propagated state `y0`."""
        return y0

    def entering(self, k: int, y: np.ndarray) -> np.ndarray:
        """The propagated state (or columns of states) `y` at boundary ``k > 0`` in step k's
        coordinates (re-projected on the modal path)."""
        return y

    def leaving(self, y: np.ndarray) -> np.ndarray:
        """`y` at the end of a cycle in the coordinates of step 0."""
        return y


class _ClosedLoop(_Cycle):
    """A plant (``plant``, an open-loop propagator) with the control law ``v = Fy[k] y + v2[k]``
    held over each control subinterval (``steps_per_subinterval`` steps). Where the
    unsaturated voltage at a subinterval's start exceeds the limit, :func:`march` propagates
    that subinterval open loop with the clipped voltage held."""

    controlled = True

    @property
    def open_loop(self):
        """The plant, without the control law."""
        return self.plant

    @property
    def physical(self) -> bool:
        """As the plant's."""
        return self.plant.physical

    @property
    def subintervals(self) -> int:
        """Steps per cycle."""
        return self.plant.subintervals

    @property
    def dt(self) -> float:
        """The step."""
        return self.plant.dt

    @property
    def n_dof(self) -> int:
        """Elastic degrees of freedom N."""
        return self.plant.n_dof

    @property
    def n_inputs(self) -> int:
        """Actuators n_a."""
        return self.plant.n_inputs

    @property
    def n_states(self) -> int:
        """Dimension of the propagated state."""
        return self.plant.n_states

    @property
    def sample_step(self):
        """Step of each dense-output sample, or None."""
        return self.plant.sample_step

    @property
    def sample_weights(self):
        """Lagrange weights of the dense-output samples, or None."""
        return self.plant.sample_weights

    def initial_state(self, x0):
        """As the plant's."""
        return self.plant.initial_state(x0)

    def physical_state(self, y0):
        """As the plant's."""
        return self.plant.physical_state(y0)

    def entering(self, k, y):
        """As the plant's."""
        return self.plant.entering(k, y)

    def leaving(self, y):
        """As the plant's."""
        return self.plant.leaving(y)

    def _held(self, k: int, y: np.ndarray, limit: float | None, hold: dict):
        """``(v, held)``: the law's voltage at step k, or the clipped one held since the start
        of the control subinterval when that saturated (decided there, so the saturating law
        does not change with the step)."""
        v = (self.Fy[k] @ y).real + self.v2[k]
        if k % self.steps_per_subinterval == 0:    # (array methods: a step costs microseconds)
            hold["v"] = v.clip(-limit, limit) if limit is not None and abs(v).max() > limit else None
        return (hold["v"], True) if hold["v"] is not None else (v, False)


class _FactoredCycle(_Cycle):
    """Banded Radau steps: the monodromy matrix column by column."""

    #: The periodic state by Newton-Krylov shooting (:func:`krylov_periodic`).
    dense_periodic = False

    def monodromy(self):
        """One-cycle transition ``Phi`` and particular response ``y_p`` (from a zero start),
        formed column by column (2N cycles: tests and small meshes only; :func:`steady_state`
        does not need it)."""
        n = self.n_states
        Phi = np.stack([self.cycle(e, homogeneous=True) for e in np.eye(n)], axis=1)
        return Phi, self.cycle(np.zeros(n))


@dataclass(frozen=True, kw_only=True)
class FactoredOpenLoop(_FactoredCycle):
    """Radau steps of one cycle of the full path as banded LU factors (no dense step maps).

    The propagator of the full path with sparse (``none`` or ``stiffness``) damping: a step
    costs one banded solve (:class:`~native_model.collocation.FactoredSteps`), so a cycle
    costs O(N). Sampling as in :class:`_Cycle`.
    """

    subintervals: int
    dt: float
    steps: FactoredSteps
    n_dof: int
    n_inputs: int
    sample_step: np.ndarray
    sample_weights: np.ndarray

    def cycle(self, x: np.ndarray, homogeneous: bool = False) -> np.ndarray:
        """The state one cycle after `x` (``homogeneous``: without the load)."""
        return self.steps.cycle(x, homogeneous)

    def stepper(self, limit: float | None = None, loads: np.ndarray | None = None):
        """``step(k, y) -> (y_next, stage states, v, held)``, with extra stage forces
        ``loads[k]`` (3N, stage-major) if given (`limit` is unused: no control)."""
        zero = np.zeros(self.n_inputs)

        def step(k, y):
            y_new, st = self.steps.advance(k, y, load=None if loads is None else loads[k])
            return y_new, st, zero, False
        return step

    def closed(self, Fy: np.ndarray, v2: np.ndarray, steps_per_subinterval: int) -> FactoredClosedLoop:
        """The plant closed by the held-gain law ``v = Fy[k] x + v2[k]`` over step k."""
        return FactoredClosedLoop(plant=self, feedback=self.steps.feedback(Fy, v2), Fy=Fy, v2=v2,
                                  steps_per_subinterval=steps_per_subinterval)


@dataclass(frozen=True, kw_only=True)
class FactoredClosedLoop(_ClosedLoop, _FactoredCycle):
    """:class:`FactoredOpenLoop` closed by given gains: the held-gain law ``v = Fy[k] x +
    v2[k]`` over step k in Woodbury form (``feedback``,
    :class:`~native_model.collocation.StateFeedback`): still one banded solve per step."""

    plant: FactoredOpenLoop
    feedback: StateFeedback
    Fy: np.ndarray
    v2: np.ndarray
    steps_per_subinterval: int = 1

    def cycle(self, x: np.ndarray, homogeneous: bool = False) -> np.ndarray:
        """The state one cycle after `x` by the unsaturated loop (``homogeneous``: without
        the load and the offsets ``v2``)."""
        for k in range(self.subintervals):
            x, _ = self.plant.steps.advance(k, x, homogeneous=homogeneous, stages=False, feedback=self.feedback)
        return x

    def stepper(self, limit: float | None = None, loads: np.ndarray | None = None):
        """``step(k, y) -> (y_next, stage states, v, held)`` saturating at `limit`, with extra
        stage forces ``loads[k]`` if given."""
        steps, hold = self.plant.steps, {"v": None}

        def step(k, y):
            v, held = self._held(k, y, limit, hold)
            load = None if loads is None else loads[k]
            if held:
                y_new, st = steps.advance(k, y, v=v, load=load)
            else:
                y_new, st = steps.advance(k, y, feedback=self.feedback, load=load)
            return y_new, st, v, held
        return step


class _MapCycle(_Cycle):
    """Explicit affine step maps ``y_{k+1} = Phi_k y_k + g_k`` of the (open or closed) loop:
    ``transitions()`` gives ``(Phi, g)`` (S, n, n) and (S, n)."""

    def cycle(self, y: np.ndarray, homogeneous: bool = False) -> np.ndarray:
        """The state one cycle after `y` by the explicit step maps (unsaturated loop;
        ``homogeneous``: without the load)."""
        Phis, gs = self.transitions()
        if self.physical:                    # no re-projection at the boundaries
            if homogeneous:
                for P in Phis:
                    y = P @ y
            else:
                for P, g in zip(Phis, gs):
                    y = P @ y + g
            return y
        for k in range(self.subintervals):
            if k > 0:
                y = self.entering(k, y)
            y = Phis[k] @ y if homogeneous else Phis[k] @ y + gs[k]
        return self.leaving(y)

    def monodromy(self):
        """One-cycle transition ``Phi`` and particular response ``y_p`` (from a zero start)."""
        Phis, gs = self.transitions()
        n = Phis.shape[-1]
        Phi = np.eye(n, dtype=Phis.dtype)
        yp = np.zeros(n, dtype=Phis.dtype)
        for k in range(self.subintervals):
            if k > 0:
                Phi, yp = self.entering(k, Phi), self.entering(k, yp)
            Phi, yp = Phis[k] @ Phi, Phis[k] @ yp + gs[k]
        return self.leaving(Phi), self.leaving(yp)


@dataclass(frozen=True, kw_only=True)
class _Maps(_MapCycle):
    """Open-loop step maps ``y_{k+1} = Phi_k y_k + gQ_k + GD_k v`` (v held), per step k
    (leading axis S): ``Phi`` (S, n, n), ``gQ`` (S, n), ``GD`` (S, n, n_a). ``out_q``
    (S+1, N, n) maps y at each boundary to q, ``out_dq`` likewise to q'. ``Ssys`` (S, 2N, 2N)
    and ``Ainv_D`` (S, 2N, n_a): the physical first-order system frozen at each control
    subinterval's mid-angle (None for the Radau open loop, which does not use it);
    ``modes``: its complex modes where they were computed."""

    subintervals: int
    dt: float
    Phi: np.ndarray
    gQ: np.ndarray
    GD: np.ndarray
    out_q: np.ndarray
    out_dq: np.ndarray
    Ssys: np.ndarray | None
    Ainv_D: np.ndarray | None
    modes: ComplexModes | None = None

    @property
    def n_dof(self) -> int:
        """Elastic degrees of freedom N."""
        return self.out_q.shape[1]

    @property
    def n_inputs(self) -> int:
        """Actuators n_a."""
        return self.GD.shape[-1]

    @property
    def n_states(self) -> int:
        """Dimension of the propagated state."""
        return self.Phi.shape[-1]

    def transitions(self):
        """``(Phi, gQ)``."""
        return self.Phi, self.gQ

    def stepper(self, limit: float | None = None, loads: np.ndarray | None = None):
        """``step(k, y) -> (y_next, stage states or None, v, held)`` (no control: `limit`
        unused; `loads` need the factored steps)."""
        zero = np.zeros(self.n_inputs)
        dense = self.sample_step is not None

        def step(k, y):
            st = self.stage[k] @ y + self.stage_g[k] if dense else None
            return self.Phi[k] @ y + self.gQ[k], st, zero, False
        return step


@dataclass(frozen=True, kw_only=True)
class MapOpenLoop(_Maps):
    """Explicit step maps of the full path (physical state ``x = {q', q}``), open loop.

    ``scheme`` "paper": the matrices frozen at each subinterval's mid-angle, the affine system
    propagated exactly by the augmented matrix exponential, responses at the boundaries;
    "radau": the Radau IIA step maps with dense output (``stage`` (S, 2, n, n), ``stage_g``
    (S, 2, n), ``stage_G`` (S, 2, n, n_a) map the step start to the states at the first two
    stages), or maps of ``steps_per_map`` Radau steps each with every boundary a sample
    (:mod:`native_model.subinterval_maps`). The held-input discrete-time plant of the
    controller design."""

    scheme: str = "paper"
    stage: np.ndarray | None = None
    stage_g: np.ndarray | None = None
    stage_G: np.ndarray | None = None
    sample_step: np.ndarray | None = None
    sample_weights: np.ndarray | None = None
    steps_per_map: int = 1

    @property
    def dense_periodic(self) -> bool:
        """The periodic state from the dense monodromy matrix (the paper's scheme)."""
        return self.scheme == "paper"


@dataclass(frozen=True, kw_only=True)
class ModalOpenLoop(_Maps):
    """The paper's truncated modal path, open loop: the retained complex modes only (``y`` the
    2 n_r complex modal coordinates), diagonal modal equations (24) propagated exactly, and at
    each boundary k > 0 the re-projection ``project[k] = W_k A_k X_{k-1}`` onto subinterval
    k's modes (``project[0]`` closes the cycle). Responses at the boundaries."""

    project: np.ndarray
    modes: ComplexModes
    sample_step: None = None
    sample_weights: None = None
    #: The periodic state from the dense monodromy matrix (as the paper does).
    dense_periodic = True
    #: The retained modal coordinates are propagated.
    physical = False

    def initial_state(self, x0):
        """The modal coordinates at angle 0 of the physical state `x0` (left eigenvectors)."""
        n = self.n_states
        if x0 is None:
            return np.zeros(n, complex)
        cm = self.modes
        W0 = np.swapaxes(cm.Xl[0, :, :n] / cm.a[0, None, :n], 0, 1) @ cm.A[0]
        return W0 @ x0

    def physical_state(self, y0):
        """The physical state at angle 0 of the modal coordinates `y0`."""
        return (self.modes.X[0][:, : y0.shape[0]] @ y0).real

    def entering(self, k, y):
        """`y` re-projected onto step k's modes."""
        return self.project[k] @ y

    def leaving(self, y):
        """`y` re-projected onto step 0's modes."""
        return self.project[0] @ y


@dataclass(frozen=True, kw_only=True)
class _ClosedMaps(_ClosedLoop, _MapCycle):
    """A map plant closed by ``v = Fy[k] y + v2[k]``: ``Phi_cl`` (S, n, n), ``g_cl`` (S, n) its
    step maps (the law enters continuously, propagated exactly); ``stage_cl``, ``stage_g_cl``
    the closed loop's stage maps (dense output); ``controller`` the modal controller designed
    on the model, None for given gains."""

    plant: _Maps
    Phi_cl: np.ndarray
    g_cl: np.ndarray
    Fy: np.ndarray
    v2: np.ndarray
    controller: ModalController | None = None
    stage_cl: np.ndarray | None = None
    stage_g_cl: np.ndarray | None = None
    steps_per_subinterval: int = 1

    @property
    def dense_periodic(self) -> bool:
        """As the plant's."""
        return self.plant.dense_periodic

    def transitions(self):
        """``(Phi_cl, g_cl)``."""
        return self.Phi_cl, self.g_cl

    def stepper(self, limit: float | None = None, loads: np.ndarray | None = None):
        """``step(k, y) -> (y_next, stage states or None, v, held)`` saturating at `limit`."""
        p, hold = self.plant, {"v": None}
        dense = p.sample_step is not None

        def step(k, y):
            v, held = self._held(k, y, limit, hold)
            if held:
                y_new = p.Phi[k] @ y + p.gQ[k] + p.GD[k] @ v
                st = p.stage[k] @ y + p.stage_g[k] + p.stage_G[k] @ v if dense else None
            else:
                y_new = self.Phi_cl[k] @ y + self.g_cl[k]
                st = self.stage_cl[k] @ y + self.stage_g_cl[k] if dense else None
            return y_new, st, v, held
        return step


@dataclass(frozen=True, kw_only=True)
class MapClosedLoop(_ClosedMaps):
    """:class:`MapOpenLoop` (``plant``) closed by the control law (designed or given gains on
    the physical state)."""

    plant: MapOpenLoop


@dataclass(frozen=True, kw_only=True)
class ModalClosedLoop(_ClosedMaps):
    """:class:`ModalOpenLoop` (``plant``) closed by the modal controller ``v = F z_c + v2``."""

    plant: ModalOpenLoop


#: Every propagator type :func:`precompute` returns.
Propagator = FactoredOpenLoop | FactoredClosedLoop | MapOpenLoop | MapClosedLoop | ModalOpenLoop | ModalClosedLoop


def _augmented_expm(Amat: np.ndarray, inputs: np.ndarray, dt: float):
    """exp([[A, U], [0, 0]] dt) -> (Phi, Gamma) with Gamma = int_0^dt e^{A s} ds U (batched)."""
    n, m = Amat.shape[-1], inputs.shape[-1]
    S = Amat.shape[0]
    Z = np.zeros((S, n + m, n + m), dtype=np.result_type(Amat, inputs))
    Z[:, :n, :n] = Amat * dt
    Z[:, :n, n:] = inputs * dt
    E = scipy.linalg.expm(Z)
    return E[:, :n, :n], E[:, :n, n:]


#: Time schemes of :func:`precompute`.
SCHEMES = ("radau", "paper")
#: Paths of :func:`precompute`: the full physical state, or the paper's truncated modal path.
PATHS = ("full", "modal")
#: Default angular resolution of the dense output (degrees of crank angle).
OUTPUT_RESOLUTION_DEG = 1.0


@dataclass(frozen=True)
class DesignedControl:
    """Close the loop by the modal controller designed on the model (sec. 3.2): the
    `controlled_modes` lowest retained modes moved to `target_damping_ratio`, the offsets
    ``v2`` from `reference_fraction` of the load."""

    controlled_modes: int
    target_damping_ratio: float
    reference_fraction: float

    @classmethod
    def of(cls, cfg: Config) -> DesignedControl:
        """The controller the configuration's ``control`` section asks for."""
        c = cfg.control
        return cls(c.controlled_modes, c.target_damping_ratio, c.reference_fraction)


@dataclass(frozen=True, eq=False)
class GivenGains:
    """Close the loop by a given physical-state law ``v = Fx[k] x + v2[k]`` over control
    subinterval k (``Fx`` (S, n_a, 2N), ``v2`` (S, n_a)), e.g. a controller designed on a
    coarser mesh and mapped onto this one (full path only)."""

    Fx: np.ndarray
    v2: np.ndarray


@dataclass(frozen=True, eq=False)
class Propagation:
    """The settings of one propagation, apart from the model; checked once, when made.

    A model (:class:`~native_model.assembly.LinkageModel`) is built once and serves every
    setting: a speed sweep is ``precompute(model, replace(settings, crank_speed=w))``.
    :meth:`of` takes the defaults from a configuration.

    Attributes
    ----------
    subintervals : int
        Control subintervals S per cycle (the gains are constant over each; at least 4).
    crank_speed : float
        Crank speed, rad/s (positive).
    damping : {"none", "stiffness", "modal"}
        Physical damping model.
    damping_ratio : float
        Its damping ratio.
    scheme : {"radau", "paper"}
        Time scheme of the full path; the modal path is always the paper's.
    path : {"full", "modal"}
        The full physical state, or the paper's truncated modal path.
    retained : int
        Complex modes retained (modal path, controller design).
    control : DesignedControl, GivenGains or None
        The control law, None for the open loop.
    steps_per_subinterval : int
        Radau steps per control subinterval.
    resolution_deg : float
        Angular spacing of the dense-output samples (Radau), degrees.
    explicit_maps : bool
        Always explicit step maps (``Phi``, ``gQ``, ``GD`` per step: the held-input
        discrete-time plant), never the factored steps.
    """

    subintervals: int
    crank_speed: float
    damping: str
    damping_ratio: float
    retained: int
    scheme: str = "radau"
    path: str = "full"
    control: DesignedControl | GivenGains | None = None
    steps_per_subinterval: int = 1
    resolution_deg: float = OUTPUT_RESOLUTION_DEG
    explicit_maps: bool = False

    def __post_init__(self):
        """Check the settings (:class:`~native_model.errors.InputError` naming the bad one)."""
        if self.subintervals < 4:
            raise InputError(f"expected at least 4, got {self.subintervals}", "subintervals")
        if self.path not in PATHS:
            raise InputError(f"expected modal or full, got {self.path!r}", "path")
        if self.scheme not in SCHEMES:
            raise InputError(f"expected one of {', '.join(SCHEMES)}, got {self.scheme!r}", "scheme")
        if self.steps_per_subinterval < 1:
            raise InputError(f"expected a positive integer, got {self.steps_per_subinterval}",
                             "steps_per_subinterval")
        if not 0 < self.resolution_deg <= 90:
            raise InputError(f"expected 0 < degrees <= 90, got {self.resolution_deg}", "resolution_deg")
        if self.retained < 1:
            raise InputError(f"retained modes must be at least 1, got {self.retained}")
        if self.control is not None and not isinstance(self.control, DesignedControl | GivenGains):
            raise InputError(f"expected DesignedControl, GivenGains or None, got {self.control!r}", "control")
        nc = getattr(self.control, "controlled_modes", 0)
        if nc > self.retained:
            raise InputError(f"controlled_modes ({nc}) exceeds the retained modes ({self.retained})")
        if not self.crank_speed > 0:
            raise InputError(f"expected a positive crank speed, got {self.crank_speed}", "crank_speed")
        if self.damping not in DAMPING_MODELS:
            raise InputError(f"damping: expected none, modal or stiffness, got {self.damping!r}")
        if isinstance(self.control, GivenGains) and self.path != "full":
            raise InputError("gains need control=True and the full path")

    @classmethod
    def of(cls, cfg: Config, subintervals: int | None = None, control: bool = False,
           gains: tuple | None = None, **settings) -> Propagation:
        """The settings of `cfg` (``simulation.subintervals``, ``operation.crank_speed``,
        ``model.damping`` and ``damping_ratio``, ``control.retained_modes``), with
        `subintervals` and `settings` (fields of :class:`Propagation`; None keeps the
        configuration's) in their place. `control`: the designed controller of ``cfg.control``,
        or with ``gains = (Fx, v2)`` those gains."""
        if gains is not None and not control:
            raise InputError("gains need control=True and the full path")
        law = (GivenGains(np.asarray(gains[0], float), np.asarray(gains[1], float)) if gains is not None
               else DesignedControl.of(cfg) if control else None)
        base = {"subintervals": cfg.simulation.subintervals if subintervals is None else int(subintervals),
                "crank_speed": cfg.operation.crank_speed, "damping": cfg.model.damping,
                "damping_ratio": cfg.model.damping_ratio, "retained": cfg.control.retained_modes,
                "control": law}
        return cls(**{**base, **{k: v for k, v in settings.items() if v is not None}})


def precompute(model: LinkageModel, settings: Propagation, design: tuple | None = None) -> Propagator:
    """Build the propagator of one crank cycle of `model` with `settings`.

    Parameters
    ----------
    model : LinkageModel
        Built once; nothing here depends on a setting, so one model serves every speed,
        damping and step.
    settings : Propagation
        Crank speed, damping, subintervals, scheme, path, control and output resolution.
    design : tuple or None
        ``(modes, controller)`` of an earlier call with the same model, speed, damping and
        ``subintervals`` (e.g. ``(prop.plant.modes, prop.controller)``): reused instead of
        designed again.

    Returns
    -------
    FactoredOpenLoop, FactoredClosedLoop, MapOpenLoop, MapClosedLoop, ModalOpenLoop or ModalClosedLoop
        One type per loop and path: the full path with the Radau scheme and sparse damping
        (``none``, ``stiffness``), open or closed by given gains, gets the factored steps;
        every other full-path case explicit step maps; the modal path its modal maps.
    """
    st, law = settings, settings.control
    if st.retained > model.n_dof:
        raise InputError(f"retained modes must be within 1..{model.n_dof}, got {st.retained}")
    designed = isinstance(law, DesignedControl)
    if (st.path == "full" and st.scheme == "radau" and not designed and not st.explicit_maps
            and st.damping != "modal"):
        return _factored_propagators(model, st)
    if st.path == "full" and st.scheme == "radau" and law is None:
        # the Radau open loop needs neither the frozen midpoint systems nor their modes
        return _radau_propagators(model, st, None, None, None, None, None, None)
    cm, ctrl = design if design is not None else (None, None)
    sys_mid = cm.system if cm is not None else assemble(   # an earlier call's midpoint systems
        model, subinterval_midpoints(st.subintervals), st.crank_speed, damping=st.damping, ratio=st.damping_ratio)
    # complex modes only where they are used (modal path, controller): the uncontrolled full
    # path needs no eigen-decomposition
    if designed and ctrl is None:
        cm, ctrl = design_at(sys_mid, law, st.retained)
    elif cm is None and st.path == "modal":
        cm = continued_modes(sys_mid, st.retained)[0]
    first_order = _midpoint_state_space(model, sys_mid) if cm is not None else state_space(sys_mid)
    if st.path == "modal":
        return _modal_propagators(st, cm, ctrl, first_order)
    Fy, v2 = (None, None) if law is None else (ctrl.Fx, ctrl.v2) if designed else (law.Fx, law.v2)
    if st.scheme == "radau":
        Ssys, _, Ainv_D = first_order
        return _radau_propagators(model, st, Fy, v2, cm, ctrl, Ssys, Ainv_D)
    return _paper_propagators(st, Fy, v2, cm, ctrl, first_order)


def _midpoint_state_space(model: LinkageModel, sys_mid) -> tuple:
    """:func:`~native_model.modes.state_space` of the midpoint systems of a design (its modes'
    ``system``), kept for the latest design only: the steps of a ladder share it."""
    held = model.cache.get("midpoint_state_space")
    if held is None or held[0] is not sys_mid:
        held = model.cache["midpoint_state_space"] = (sys_mid, state_space(sys_mid))
    return held[1]


def _factored_propagators(model: LinkageModel, st: Propagation) -> FactoredOpenLoop | FactoredClosedLoop:
    """The full path's banded Radau steps, open or closed by given gains."""
    m = st.steps_per_subinterval
    prop = _factored_cycle(model, st.subintervals * m, st)
    law = st.control
    if law is None:
        return prop
    Fy, v2 = np.repeat(law.Fx, m, axis=0), np.repeat(law.v2, m, axis=0)
    n = st.subintervals * m
    if Fy.shape != (n, prop.n_inputs, 2 * model.n_dof) or v2.shape != (n, prop.n_inputs):
        raise InputError(f"gains must be (S, n_a, 2N) and (S, n_a) with S = {st.subintervals}, got "
                         f"{Fy.shape[1:]} and {v2.shape[1:]} per step", "gains")
    return prop.closed(Fy, v2, m)


def _paper_propagators(st: Propagation, Fy, v2, cm, ctrl, first_order) -> MapOpenLoop | MapClosedLoop:
    """The paper's scheme on the full path: each subinterval's affine system ``x' = Ssys x +
    A^-1 (Q + D v)`` (frozen at its mid-angle) propagated exactly; closed by ``v = Fy x + v2``
    if given."""
    Ssys, f, Ainv_D = first_order
    S = st.subintervals
    dt = 2 * np.pi / st.crank_speed / S
    Ainv_Q = f[..., None]
    with ThreadPoolExecutor(max_workers=2) as pool:  # open and closed loop in parallel
        open_loop = pool.submit(_augmented_expm, Ssys, np.concatenate([Ainv_Q, Ainv_D], axis=2), dt)
        if Fy is not None:
            closed = pool.submit(_augmented_expm, Ssys + Ainv_D @ Fy, Ainv_Q + Ainv_D @ v2[..., None], dt)
            Phi_cl, g = closed.result()
        Phi, G = open_loop.result()
    out_q, out_dq = _physical_outputs(Ssys.shape[-1] // 2, S)
    plant = MapOpenLoop(subintervals=S, dt=dt, Phi=Phi, gQ=G[:, :, 0], GD=G[:, :, 1:], out_q=out_q,
                        out_dq=out_dq, Ssys=Ssys, Ainv_D=Ainv_D, modes=cm)
    if Fy is None:
        return plant
    return MapClosedLoop(plant=plant, Phi_cl=Phi_cl, g_cl=g[:, :, 0], Fy=Fy, v2=v2, controller=ctrl)


def _modal_propagators(st: Propagation, cm: ComplexModes, ctrl, first_order) -> ModalOpenLoop | ModalClosedLoop:
    """The paper's modal path: the retained modes' diagonal equations propagated exactly over
    each subinterval, re-projected at the boundaries; closed by the modal controller if
    designed."""
    Ssys, _, Ainv_D = first_order
    S, nr = st.subintervals, st.retained
    N = Ssys.shape[-1] // 2
    dt = 2 * np.pi / st.crank_speed / S
    if np.any(cm.n_pairs < nr):
        raise NumericalError(f"fewer than {nr} underdamped modes at some crank angle: "
                             "the modal path retains pairs only")
    r = slice(0, 2 * nr)
    lam = cm.lam[:, r]
    Pi, wv = cm.Pi[:, r, :], cm.w[:, r]
    L = lam[:, :, None] * np.eye(2 * nr)
    Phi, G = _augmented_expm(L, np.concatenate([wv[..., None], Pi], axis=2), dt)
    # boundary k is the end of subinterval k-1 and the start of subinterval k:
    # re-project the state of subinterval k-1's modes onto subinterval k's modes.
    Xr = cm.X[:, :, r]
    Wr = np.swapaxes(cm.Xl[:, :, r] / cm.a[:, None, r], 1, 2) @ cm.A
    project = Wr @ np.roll(Xr, 1, axis=0)     # project[k] = W_k A_k X_{k-1}
    # outputs at boundaries use the modes of the subinterval that starts there
    Xb = np.concatenate([Xr, Xr[:1]], axis=0)
    plant = ModalOpenLoop(subintervals=S, dt=dt, Phi=Phi, gQ=G[:, :, 0], GD=G[:, :, 1:], out_q=Xb[:, N:, :],
                          out_dq=Xb[:, :N, :], Ssys=Ssys, Ainv_D=Ainv_D, modes=cm, project=project)
    if st.control is None:
        return plant
    Fy = np.zeros((S, Pi.shape[2], 2 * nr), complex)
    Fy[:, :, : 2 * st.control.controlled_modes] = ctrl.F
    Phi_cl, g = _augmented_expm(L + Pi @ Fy, (wv + np.einsum("sra,sa->sr", Pi, ctrl.v2))[..., None], dt)
    return ModalClosedLoop(plant=plant, Phi_cl=Phi_cl, g_cl=g[:, :, 0], Fy=Fy, v2=ctrl.v2, controller=ctrl)


def _sampling(n_steps: int, resolution_deg: float):
    """Step of each dense-output sample of one cycle and its Lagrange weights."""
    n_out = int(round(360.0 / resolution_deg))
    pos = np.arange(n_out) * n_steps / n_out                 # sample position in steps
    k = np.minimum(np.floor(pos + 1e-9).astype(int), n_steps - 1)
    return k, lagrange_weights(np.clip(pos - k, 0.0, 1.0))


def _factored_cycle(model: LinkageModel, n_steps: int, settings: Propagation) -> FactoredOpenLoop:
    """:class:`FactoredOpenLoop` of `model` with `n_steps` Radau steps per cycle (crank speed,
    damping and output resolution of `settings`)."""
    w = settings.crank_speed
    h = 2 * np.pi / w / n_steps
    N = model.n_dof
    st = model.structure
    beta = (stiffness_damping_coefficient(model, settings.damping_ratio)
            if settings.damping == "stiffness" else 0.0)
    ang = (w * (np.arange(n_steps)[:, None] + RADAU_C[None, :]) * h).ravel()
    co = st.coefficients(st.motion(model.fourbar, ang, w), beta, stages_only=True)
    M, C, K = (co[k].reshape(n_steps, 3, -1) for k in ("M", "C", "K"))
    F = st.load.dense(co["P"])[..., 0].reshape(n_steps, 3, N)
    B = -st.actuator.dense(co["D_a"]).reshape(n_steps, 3, N, -1)
    steps = FactoredSteps.build(st.matrix, M, C, K, F, B, h)
    k, wts = _sampling(n_steps, settings.resolution_deg)
    return FactoredOpenLoop(subintervals=n_steps, dt=h, steps=steps, n_dof=N, n_inputs=B.shape[-1],
                            sample_step=k, sample_weights=wts)


def _physical_outputs(N: int, steps: int):
    """``out_q``, ``out_dq`` of the physical state ``x = {q', q}`` at every boundary."""
    eye = np.eye(2 * N)
    return (np.broadcast_to(eye[N:], (steps + 1, N, 2 * N)),
            np.broadcast_to(eye[:N], (steps + 1, N, 2 * N)))


def _radau_propagators(model, settings: Propagation, Fy, v2, cm, ctrl, Ssys, Ainv_D):
    """Full-path propagators by Radau IIA collocation, ``steps_per_subinterval`` steps per
    subinterval: maps of whole pieces where every sample is a piece boundary
    (:mod:`native_model.subinterval_maps`; the open loop also at one step per piece, whose
    samples are then its step points), else the step maps with their dense output."""
    S, m, w = settings.subintervals, settings.steps_per_subinterval, settings.crank_speed
    n_steps = S * m
    h = 2 * np.pi / w / n_steps
    N = model.n_dof
    p = pieces_per_subinterval(S, m, int(round(360.0 / settings.resolution_deg))) if m > 1 or Fy is None else None
    if p is not None:
        pm = subinterval_maps(model, S, m, p, w, Fy, v2, damping=settings.damping, ratio=settings.damping_ratio)
        out_q, out_dq = _physical_outputs(N, S * p)
        plant = MapOpenLoop(subintervals=S * p, dt=pm.h, Phi=pm.Phi, gQ=pm.g, GD=pm.G, out_q=out_q,
                            out_dq=out_dq, Ssys=Ssys, Ainv_D=Ainv_D, modes=cm, scheme="radau",
                            steps_per_map=pm.steps_per_piece)
        if Fy is None:
            return plant
        return MapClosedLoop(plant=plant, Phi_cl=pm.Phi_cl, g_cl=pm.g_cl, Fy=np.repeat(Fy, p, axis=0),
                             v2=np.repeat(v2, p, axis=0), controller=ctrl, steps_per_subinterval=p)
    op = model_step_maps(model, n_steps, w, damping=settings.damping, ratio=settings.damping_ratio)
    k, wts = _sampling(n_steps, settings.resolution_deg)
    out_q, out_dq = _physical_outputs(N, n_steps)
    plant = MapOpenLoop(subintervals=n_steps, dt=h, Phi=op.Phi, gQ=op.g, GD=op.G, out_q=out_q, out_dq=out_dq,
                        Ssys=Ssys, Ainv_D=Ainv_D, modes=cm, scheme="radau", stage=op.stage, stage_g=op.stage_g,
                        stage_G=op.stage_G, sample_step=k, sample_weights=wts)
    if Fy is None:
        return plant
    Fy, v2 = np.repeat(Fy, m, axis=0), np.repeat(v2, m, axis=0)
    cl = closed_loop_maps(op, Fy, v2)
    return MapClosedLoop(plant=plant, Phi_cl=cl.Phi, g_cl=cl.g, Fy=Fy, v2=v2, controller=ctrl,
                         stage_cl=cl.stage, stage_g_cl=cl.stage_g, steps_per_subinterval=m)


@dataclass(frozen=True)
class Response:
    """Time series at the response samples (subinterval boundaries, or the dense-output grid):
    ``time`` (n,), ``crank_angle`` (n,), ``q`` (n, N), ``dq`` (n, N), ``voltages`` (n, n_a)
    applied at each sample (held or feedback value at that instant), ``saturated`` (n,) bool,
    true where the step holding the sample was propagated saturated. The last sample is the
    end of the last cycle. ``stage_q`` (cycles x steps, 3, N): the displacements at the three
    collocation stages of every step, when asked for (``march(stages=True)``)."""

    time: np.ndarray
    crank_angle: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    voltages: np.ndarray
    saturated: np.ndarray
    stage_q: np.ndarray | None = None


def march(prop: Propagator, cycles: int, limit: float | None = None,
          y0: np.ndarray | None = None, progress=None, loads: np.ndarray | None = None,
          stages: bool = False) -> Response:
    """March `cycles` crank cycles from state `y0` (default zero elastic state at angle 0).

    `y0` is the physical state ``{q', q}`` (both paths); the modal path projects it onto
    the retained modes of subinterval 0. A closed loop saturates at `limit` (the clipped
    voltage held over the control subinterval). Factored steps only: `loads` (S, 3N) are extra
    forces at the stages of each step of a cycle (stage-major), repeated every cycle;
    `stages` records the stage displacements (``Response.stage_q``).
    """
    if cycles < 1:
        raise InputError(f"expected a positive integer, got {cycles}", "cycles")
    S = prop.subintervals
    factored = isinstance(prop, FactoredOpenLoop | FactoredClosedLoop)
    if (loads is not None or stages) and not factored:
        raise InputError("stage loads and stage outputs need the factored Radau steps", "loads")
    N, na = prop.n_dof, prop.n_inputs
    y = prop.initial_state(y0)
    dense = prop.sample_step is not None
    step = prop.stepper(limit, loads)
    stage_q = np.empty((cycles * S, 3, N)) if stages else None
    per = prop.samples_per_cycle
    total = cycles * per
    qs, dqs = np.empty((total + 1, N)), np.empty((total + 1, N))
    vs = np.zeros((total + 1, na))
    sat = np.zeros(total + 1, bool)
    controlled, physical = prop.controlled, prop.physical
    if dense:  # each step's start, two inner stages and end (the nodes of its dense output)
        nodes = np.empty((S, 4, prop.n_states), dtype=y.dtype)
        held_k, v_k = np.zeros(S, bool), np.zeros((S, na))
    for c in range(cycles):
        for k in range(S):
            i = c * S + k
            if i > 0:
                y = prop.entering(k, y)
            y_new, st, v, held = step(k, y)
            if stages:
                stage_q[i] = st[0][N:], st[1][N:], y_new[N:]
            if dense:
                nodes[k, 0], nodes[k, 1:3], nodes[k, 3] = y, st, y_new
                held_k[k], v_k[k] = held, v
            else:
                if physical:
                    qs[i], dqs[i] = y[N:], y[:N]
                else:
                    qs[i] = (prop.open_loop.out_q[k] @ y).real
                    dqs[i] = (prop.open_loop.out_dq[k] @ y).real
                vs[i], sat[i] = v, held
            y = y_new
            if not np.isfinite(y).all():
                raise NumericalError(f"state became non-finite at step {i}")
        if dense:  # the cycle's samples at once
            j, ks = slice(c * per, (c + 1) * per), prop.sample_step
            x = np.einsum("jm,jmn->jn", prop.sample_weights, nodes[ks])
            qs[j], dqs[j], sat[j] = x[:, N:], x[:, :N], held_k[ks]
            vs[j] = v_k[ks]
            if controlled:
                fb = ~held_k[ks]
                vs[j][fb] = np.einsum("jn,jan->ja", x[fb], prop.Fy[ks[fb]]) + prop.v2[ks[fb]]
        if progress is not None:
            progress.update(1)
    y = prop.leaving(y)
    if physical:
        qs[total], dqs[total] = y[N:], y[:N]
    else:
        qs[total] = (prop.open_loop.out_q[S] @ y).real
        dqs[total] = (prop.open_loop.out_dq[S] @ y).real
    if controlled:
        vs[total] = (prop.Fy[0] @ y).real + prop.v2[0]
        if limit is not None:
            vs[total] = np.clip(vs[total], -limit, limit)
    T = prop.dt * S
    t = np.arange(total + 1) * T / per
    ang = np.arange(total + 1) * 2 * np.pi / per
    return Response(t, ang, qs, dqs, vs, sat, stage_q)


@dataclass(frozen=True)
class SteadyState:
    """Periodic steady state: the state at angle 0, the (dominant) Floquet multipliers, and
    one cycle of response from that state."""

    y0: np.ndarray
    floquet: np.ndarray
    response: Response

    @property
    def floquet_max_abs(self) -> float:
        """Largest Floquet multiplier modulus (stable iff < 1)."""
        return float(np.max(np.abs(self.floquet)))


#: Relative residual of the Newton-Krylov (GMRES) periodic solve: far below the time
#: discretisation errors it serves (>= 1e-6 of the peak).
SHOOTING_RTOL = 1e-10
#: Largest Krylov dimension of the periodic solve (one cycle of stepping per dimension).
SHOOTING_MAX_DIM = 200


#: Convergence of the dominant Ritz pair (largest Floquet multiplier modulus): its Arnoldi
#: residual ``|h_{m+1,m} s_m|`` relative to the modulus (ARPACK's test). The Arnoldi process
#: goes on past the GMRES solve until it holds.
RITZ_RTOL = 1e-10


def krylov_periodic(apply_Phi, yp: np.ndarray, rtol: float = SHOOTING_RTOL,
                    max_dim: int = SHOOTING_MAX_DIM):
    """Solve ``(I - Phi) y0 = y_p`` by GMRES on the Arnoldi basis of ``Phi``; Ritz values.

    ``apply_Phi(y)`` is one cycle of homogeneous stepping. Because the Krylov spaces of
    ``Phi`` and ``I - Phi`` coincide, one Arnoldi process gives both the periodic state (GMRES:
    ``(I - Phi) V_m = V_{m+1} (I - H_m)``) and the dominant Floquet multipliers (the Ritz
    values, eigenvalues of the square ``H_m``). It stops when the GMRES residual is below
    `rtol` and the Ritz pair of the largest modulus has converged: with ``H_m s = theta s``,
    ``|s| = 1``, ``Phi V_m s - theta V_m s = h_{m+1,m} s_m v_{m+1}``, so its residual
    ``|h_{m+1,m} s_m|`` is below :data:`RITZ_RTOL` ``|theta|``; or when the space is invariant
    (``h_{j+1,j}`` below 1e-14 of ``|Phi v_j|``: scale-free like ``V`` and ``H``, whatever ``|y_p|``).

    Returns
    -------
    y0 : ndarray
    ritz : ndarray
        Eigenvalues of ``H_m``: the dominant multipliers (the damped ones are not resolved).
    dim : int
        Krylov dimension used (cycles of stepping).

    Raises
    ------
    NumericalError
        If the relative residual does not reach `rtol` within `max_dim`.
    """
    n = yp.shape[0]
    beta = np.linalg.norm(yp)
    if beta == 0.0:
        return np.zeros_like(yp), np.zeros(1), 0
    m = min(max_dim, n)
    V = np.zeros((m + 1, n))
    H = np.zeros((m + 1, m))
    R = np.zeros((m + 1, m))                    # I - H, rotated to upper triangular (Givens)
    rot = np.zeros((m, 2))
    g = np.zeros(m + 1)                         # beta e_1, rotated alike
    g[0] = beta
    V[0] = yp / beta
    res = 1.0
    for j in range(m):
        w = apply_Phi(V[j])
        w_norm = np.linalg.norm(w)              # |Phi v_j|: the scale of the breakdown test
        for _ in range(2):                      # classical Gram-Schmidt, twice (re-orthogonalised)
            c = V[:j + 1] @ w
            H[:j + 1, j] += c
            w -= c @ V[:j + 1]
        H[j + 1, j] = np.linalg.norm(w)
        r = -H[:j + 2, j]
        r[j] += 1.0
        for i in range(j):                      # the earlier rotations on the new column
            r[i], r[i + 1] = rot[i, 0] * r[i] + rot[i, 1] * r[i + 1], rot[i, 0] * r[i + 1] - rot[i, 1] * r[i]
        rot[j] = r[j:j + 2] / np.hypot(r[j], r[j + 1])
        r[j], r[j + 1] = np.hypot(r[j], r[j + 1]), 0.0
        R[:j + 2, j] = r
        g[j], g[j + 1] = rot[j, 0] * g[j], -rot[j, 1] * g[j]
        res = abs(g[j + 1]) / beta              # the GMRES residual, relative
        invariant, last = H[j + 1, j] <= 1e-14 * w_norm, j == m - 1
        if res <= rtol or invariant or last:    # the Ritz values only once they can end it
            ritz, s = np.linalg.eig(H[:j + 1, :j + 1])
            top = np.argmax(np.abs(ritz))
            converged = H[j + 1, j] * abs(s[j, top]) <= RITZ_RTOL * abs(ritz[top])      # |s| = 1 (eig)
            if invariant or (res <= rtol and (converged or last)):
                y = scipy.linalg.solve_triangular(R[:j + 1, :j + 1], g[:j + 1])
                return V[:j + 1].T @ y, ritz, j + 1
            if last:
                break
        V[j + 1] = w / H[j + 1, j]
    raise NumericalError(f"periodic solve (GMRES) did not converge: relative residual {res:.2e} "
                         f"after {m} cycles")


def steady_state(prop: Propagator) -> SteadyState:
    """Periodic steady state ``y0 = (I - Phi)^-1 y_p`` and the Floquet multipliers.

    The Radau scheme: by Newton-Krylov shooting (:func:`krylov_periodic`, one cycle of
    stepping per Krylov vector, no monodromy matrix) with the dominant multipliers as the Ritz
    values of the same Arnoldi basis. The paper's scheme (full and modal path): from the
    dense monodromy matrix (all multipliers), as the paper does. A closed loop's steady state
    is the unsaturated loop's; ``prop.open_loop`` gives the uncontrolled one.
    """
    if prop.dense_periodic:
        Phi, yp = prop.monodromy()
        mu = np.linalg.eigvals(Phi)
    else:
        y0, mu, _ = krylov_periodic(lambda y: prop.cycle(y, True), prop.cycle(np.zeros(prop.n_states)))
    if np.max(np.abs(mu)) >= 1.0:
        raise NumericalError(f"the {'closed' if prop.controlled else 'open'} loop is unstable: "
                             f"largest Floquet multiplier |mu| = {np.max(np.abs(mu)):.6f}")
    if prop.dense_periodic:
        y0 = np.linalg.solve(np.eye(Phi.shape[0]) - Phi, yp)
    resp = march(prop, 1, None, y0=prop.physical_state(y0))
    return SteadyState(y0, mu, resp)


def closed_loop_poles(prop: MapClosedLoop | ModalClosedLoop) -> np.ndarray:
    """Closed-loop poles of the propagated modes per subinterval, ordered like the open-loop
    modes, (S, 2 n_r).

    The feedback ``F_x = F W_c`` acts through the controlled modes' left vectors, which are
    orthogonal to every other mode's right vector (eq. 21): those stay closed-loop eigenvectors
    with their open-loop eigenvalues, and the closed-loop matrix is block triangular in the
    modal basis. So the full physical closed loop ``-A^-1 B + A^-1 D F_x`` has the eigenvalues
    of ``Lambda_c + Pi_c F`` (the controller's) and the open-loop eigenvalues of all other
    modes; no full eigen-decomposition is needed (the test compares with one).
    """
    ctrl = getattr(prop, "controller", None)
    if ctrl is None:
        raise InputError("closed_loop_poles needs propagators with a designed controller")
    out = prop.plant.modes.lam.copy()
    for k in range(out.shape[0]):
        r, col = linear_sum_assignment(np.abs(ctrl.open_poles[k][:, None] - ctrl.closed_poles[k][None, :]))
        out[k, r] = ctrl.closed_poles[k, col]
    return out


#: Subintervals between two full open-loop spectra of :func:`min_uncontrolled_damping` (every
#: 10 degrees at S = 360; the damping ratios vary by < 1e-4 between them on the paper mesh).
SPECTRUM_EVERY = 10


def min_uncontrolled_damping(prop: MapClosedLoop | ModalClosedLoop, every: int = SPECTRUM_EVERY) -> float:
    """Smallest damping ratio of any mode but the controlled ones under control.

    By the block-triangular structure (:func:`closed_loop_poles`) those are open-loop
    eigenvalues: taken from the full open-loop spectrum at every `every`-th subinterval
    (eigenvalues only), less the controlled modes' (matched by eigenvalue)."""
    ctrl = getattr(prop, "controller", None)
    if ctrl is None:
        raise InputError("min_uncontrolled_damping needs propagators with a designed controller")
    Ssys = prop.plant.Ssys
    idx = np.arange(0, Ssys.shape[0], max(1, int(every)))
    lam = np.linalg.eigvals(Ssys[idx])
    ctl = ctrl.open_poles[idx]
    out = np.inf
    for k in range(len(idx)):
        _, col = linear_sum_assignment(np.abs(ctl[k][:, None] - lam[k][None, :]))
        rest = np.delete(lam[k], col)
        out = min(out, float(np.min(-rest.real / np.abs(rest))))
    return out

