"""The configured target damping is checked against the controlled modes' open-loop damping
(``control.check_target_damping``) exactly when every controlled mode is an underdamped pair."""

import numpy as np
import pytest

from native_model.assembly import System
from native_model.control import check_target_damping
from native_model.errors import InputError
from native_model.modes import complex_modes


def _two_dof(zetas):
    """Two uncoupled unit-mass DOFs at 10 and 20 rad/s with damping ratios `zetas`."""
    w = np.array([10.0, 20.0])
    M, K, C = np.eye(2), np.diag(w**2), np.diag(2 * np.asarray(zetas) * w)
    z = np.zeros
    return System(np.zeros(1), 0.0, M[None], C[None], K[None], z((1, 2)), z((1, 2, 1)), z((1, 1, 2)), K[None],
                  "test", ("a", "b"))


def test_a_target_below_the_open_loop_damping_is_refused_with_exactly_the_controlled_pairs():
    """Two pairs, both controlled, open-loop ratios 0.05 and 0.03: a target of 0.01 would lower
    them (refused, naming the setting); 0.06 is accepted."""
    cm = complex_modes(_two_dof([0.05, 0.03]), track=False)
    assert cm.n_pairs[0] == 2
    with pytest.raises(InputError, match="target_damping_ratio"):
        check_target_damping(cm, 2, 0.01)
    assert check_target_damping(cm, 2, 0.06) is None


@pytest.mark.parametrize("zetas, mode", [([0.05, 0.03], 1), ([0.03, 0.05], 2)])
def test_the_refusal_names_the_controlled_mode_with_the_largest_open_loop_damping(zetas, mode):
    """The message names the mode (1-based, pairs counted once) whose open-loop ratio is the
    largest, and that ratio: the mode at 10 rad/s is mode 1, the one at 20 rad/s mode 2."""
    cm = complex_modes(_two_dof(zetas), track=False)
    with pytest.raises(InputError, match=rf"controlled mode {mode} \(up to 0\.05\)"):
        check_target_damping(cm, 2, 0.01)


def test_an_overdamped_controlled_mode_is_left_to_the_design():
    """The second mode overdamped (ratio 2: two real eigenvalues): fewer pairs than controlled
    modes, which the design reports; the damping check does not judge real eigenvalues (whose
    ratio 1 is above any target)."""
    cm = complex_modes(_two_dof([0.05, 2.0]), track=False)
    assert cm.n_pairs[0] == 1
    assert check_target_damping(cm, 2, 0.1) is None
