"""Shared test fixtures."""

import pytest

from rov_depth_control.core import params


@pytest.fixture
def scenario():
    """The default scenario (config/default.yaml) as a fresh dict."""
    return params.load_scenario()
