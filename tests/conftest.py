"""Shared fixtures."""

import os

# small dense matrices: BLAS threads only oversubscribe the 2 cores (set before numpy loads)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

from native_model.parameters import load_config


@pytest.fixture(scope="session")
def paper_cfg():
    """The paper's four-bar (native_model/data/paper_fourbar.toml)."""
    return load_config()
