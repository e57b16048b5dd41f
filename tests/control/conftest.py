"""Fixtures of the control tests: the path and vehicle helpers in ``paths.py``."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def paths(load_module):
    """The module ``tests/control/paths.py`` (trajectories, a lagged unicycle)."""
    return load_module("h6_control_paths", Path(__file__).with_name("paths.py"))
