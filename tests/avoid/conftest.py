"""Fixtures of the velocity-obstacle tests: the closed-loop helpers in ``sim.py``."""

import importlib.util
import sys
from pathlib import Path

import pytest


def _load(name: str, path: Path):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def sim():
    """The module ``tests/avoid/sim.py`` (unicycle closed loop, body overlap check)."""
    return _load("avoid_sim", Path(__file__).with_name("sim.py"))
