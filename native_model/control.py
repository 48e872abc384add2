"""Independent modal controller of section 3.2: pole-shift state feedback + feedforward.

Modal equations (26): ``z_c' = Lambda_c z_c + Pi_c v_a + w_c``. Control (27):
``v_a = F z_c + v_2``. The pole shift (29)-(30) and the feedforward (31)-(32) are solved in
the least-squares sense with the **conjugate transpose** (ERRATA: the plain transpose makes
the gains depend on the arbitrary phase of each eigenvector):

``F = (Pi_c^H Pi_c)^-1 Pi_c^H dLambda_c``,
``v_2 = (Pi_c^H Pi_c)^-1 Pi_c^H (-w_c + f_re)``, ``f_re = reference_fraction * w_c``.

The requested poles keep each controlled mode's natural frequency ``|lambda|`` and raise
its damping ratio to ``target_damping_ratio``. With conjugate pairs in ``z_c`` the
voltages are real; the imaginary part is asserted to be round-off. Since ``Pi_c`` is
``2 n_c x n_a`` (6 x 3 in the paper) the pole shift is only least-squares: the damping
actually reached is reported from the eigenvalues of ``Lambda_c + Pi_c F``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from native_model.assembly import System
from native_model.errors import InputError, NumericalError
from native_model.modes import ComplexModes, continued_modes
from native_model.parameters import Control

#: Relative size of an imaginary part that is round-off (voltages, gains): the modal
#: matrices are accurate to ~1e-13 relative, so 1e-8 leaves margin and still catches a
#: broken conjugate pairing (which gives O(1) imaginary parts).
IMAG_TOL = 1e-8


def target_poles(lam: np.ndarray, zeta: float) -> np.ndarray:
    """Poles with the natural frequency of `lam` and damping ratio `zeta` (same sign of Im)."""
    wn = np.abs(lam)
    return wn * (-zeta + 1j * np.sign(lam.imag) * np.sqrt(1.0 - zeta**2))


def least_squares_gain(Pi_c: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``(Pi_c^H Pi_c)^-1 Pi_c^H rhs`` batched over a leading axis."""
    PH = np.conj(np.swapaxes(Pi_c, -1, -2))
    G = PH @ Pi_c
    if np.any(np.linalg.cond(G) > 1e12):
        raise NumericalError("Pi_c^H Pi_c is singular: a controlled mode is uncontrollable")
    return np.linalg.solve(G, PH @ rhs)


def real_part_checked(x: np.ndarray, what: str) -> np.ndarray:
    """Real part of `x` after checking its imaginary part is round-off."""
    scale = max(np.max(np.abs(x)), 1e-300)
    if np.max(np.abs(x.imag)) > IMAG_TOL * scale:
        raise NumericalError(f"{what} is not real (|imag|/|x| = {np.max(np.abs(x.imag)) / scale:.2e})")
    return x.real


@dataclass(frozen=True)
class ModalController:
    """Gains per subinterval (leading axis n). ``F`` (n, n_a, 2n_c) on the modal state,
    ``Fx`` (n, n_a, 2N) the same on the physical state ``x`` (real), ``v2`` (n, n_a)."""

    n_controlled: int
    target_damping: float
    F: np.ndarray
    Fx: np.ndarray
    v2: np.ndarray
    closed_poles: np.ndarray
    open_poles: np.ndarray

    @property
    def achieved_damping(self) -> np.ndarray:
        """Damping ratios reached by ``Lambda_c + Pi_c F`` (n, n_c), pair members merged."""
        lam = self.closed_poles
        z = -lam.real / np.abs(lam)
        return np.sort(z, axis=1)[:, ::2]


def check_target_damping(cm: ComplexModes, n_controlled: int, target_damping: float) -> None:
    """Refuse a configured target damping ratio below a controlled mode's open-loop ratio.

    A controller designed for it would lower that mode's damping; the configuration is then
    wrong, not the design (:func:`design` itself places any poles it is asked for).

    Raises
    ------
    InputError
        Naming ``control.target_damping_ratio``, the mode and its open-loop ratio.
    """
    if np.any(cm.n_pairs < n_controlled):
        return  # an overdamped controlled mode: design() reports it
    lam_c = cm.lam[:, : 2 * n_controlled]
    open_loop = -lam_c.real / np.abs(lam_c)
    if np.any(open_loop > target_damping):
        k = int(np.argmax(np.max(open_loop, axis=0))) // 2 + 1
        raise InputError(f"control.target_damping_ratio: {target_damping:g} is below the open-loop "
                         f"damping ratio of controlled mode {k} (up to {open_loop.max():.4g}): the "
                         f"controller would lower the damping")


def design(cm: ComplexModes, n_controlled: int, target_damping: float,
           reference_fraction: float) -> ModalController:
    """Design the controller at every crank angle of `cm`.

    Raises
    ------
    InputError
        If there is no actuator.
    NumericalError
        If a controlled mode is overdamped or uncontrollable.
    """
    if cm.Pi.shape[2] == 0:
        raise InputError("patches: no actuator patch, and the controller needs at least one "
                         "(run with control off)")
    if np.any(cm.n_pairs < n_controlled):
        raise NumericalError(f"fewer than {n_controlled} underdamped modes at some crank angle: "
                             "a controlled mode is overdamped")
    c = slice(0, 2 * n_controlled)
    lam_c = cm.lam[:, c]
    Pi_c = cm.Pi[:, c, :]
    if np.any(np.all(np.abs(Pi_c) < 1e-300, axis=2)):
        raise NumericalError("a controlled mode has an all-zero row in Pi_c (uncontrollable)")
    dL = target_poles(lam_c, target_damping) - lam_c
    F = least_squares_gain(Pi_c, dL[:, :, None] * np.eye(2 * n_controlled))
    w_c = cm.w[:, c]
    v2 = least_squares_gain(Pi_c, ((reference_fraction - 1.0) * w_c)[:, :, None])[..., 0]
    v2 = real_part_checked(v2, "feedforward voltage v2")
    # physical-state gain: z_c = W_c x with W_c rows chi'_r^T A / a_r
    Wc = cm.left_rows(c)
    Fx = real_part_checked(F @ Wc, "state feedback gain F W_c")
    closed = np.linalg.eigvals(lam_c[:, :, None] * np.eye(2 * n_controlled) + Pi_c @ F)
    return ModalController(n_controlled, target_damping, F, Fx, v2, closed, lam_c)


def subinterval_midpoints(subintervals: int) -> np.ndarray:
    """Crank angles (rad) of the mid-points of the `subintervals` equal control subintervals
    of one cycle, where the controller is designed and each subinterval's gain is held."""
    S = int(subintervals)
    return (np.arange(S) + 0.5) * 2 * np.pi / S


def design_at(sys_mid: System, control: Control, retained: int | None = None) -> tuple[ComplexModes, ModalController]:
    """The controller the simulation uses, on the system `sys_mid` assembled at the
    :func:`subinterval_midpoints`: the first `retained` complex mode pairs by continuation
    (:func:`~native_model.modes.continued_modes`; default ``control.retained_modes``), the
    target damping checked (:func:`check_target_damping`) and the gains (:func:`design`).
    `control` gives ``controlled_modes``, ``target_damping_ratio`` and ``reference_fraction``
    (the configuration's ``control`` section, or the simulation's designed-control setting).
    ``flexlink bench`` times this same function.

    Returns
    -------
    ComplexModes
        The retained modes at each angle of `sys_mid`.
    ModalController
    """
    nr = control.retained_modes if retained is None else int(retained)
    cm = continued_modes(sys_mid, nr)[0]
    check_target_damping(cm, control.controlled_modes, control.target_damping_ratio)
    return cm, design(cm, control.controlled_modes, control.target_damping_ratio, control.reference_fraction)
