"""Shared fixtures."""

import pytest

from native_model.parameters import load_config


@pytest.fixture(scope="session")
def paper_cfg():
    """The paper's four-bar (data/paper_fourbar.toml)."""
    return load_config()
