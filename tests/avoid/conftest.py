"""Fixtures of the velocity-obstacle tests: the closed-loop helpers in ``sim.py``."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def sim(load_module):
    """The module ``tests/avoid/sim.py`` (unicycle closed loop, body overlap check)."""
    return load_module("avoid_sim", Path(__file__).with_name("sim.py"))
