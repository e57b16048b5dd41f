"""Fixtures of the estimation tests: the synthetic-data helpers in ``synthetic.py``."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def synth(load_module):
    """The module ``tests/estimate/synthetic.py`` (drives, measurements, ray casting)."""
    return load_module("h6_estimate_synthetic", Path(__file__).with_name("synthetic.py"))
