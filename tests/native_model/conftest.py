"""Fixtures of the native-model tests."""

import numpy as np
import pytest

from native_model.assembly import System


def _synthetic_system(n_act, seed=0):
    """A random 4-DOF damped gyroscopic system with n_act actuators (one angle)."""
    rng = np.random.default_rng(seed)
    N = 4
    Q = rng.normal(size=(N, N))
    M = Q @ Q.T + N * np.eye(N)
    K = np.diag([1.0, 3.0, 7.0, 12.0]) * 1e4
    G = rng.normal(size=(N, N)) * 2
    C = 0.002 * K + (G - G.T)
    Da = rng.normal(size=(N, n_act))
    return System(np.zeros(1), 0.0, M[None], C[None], K[None], rng.normal(size=(1, N)),
                  Da[None], rng.normal(size=(1, 2, N)), K[None], "test", tuple("abcd"))


@pytest.fixture(scope="session")
def synthetic_system():
    """Factory ``(n_act, seed=0) -> System``: a random 4-DOF damped gyroscopic system."""
    return _synthetic_system


def _with_constants(model, consts):
    """`model` with other element constants: the production structure rebuilt on them."""
    from dataclasses import replace

    from native_model.assembly import build_structure
    cfg = model.cfg
    st = build_structure(model.mesh, consts, model.actuator_of, model.sensor_of,
                         len(cfg.actuators), len(cfg.sensors))
    return replace(model, constants=tuple(consts), structure=st)


@pytest.fixture(scope="session")
def with_constants():
    """Factory ``(model, constants) -> LinkageModel`` rebuilt on other element constants."""
    return _with_constants
