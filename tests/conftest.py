"""Test-wide setup.

pymavlink reads MAVLINK20 and MAVLINK_DIALECT when mavutil is first imported;
set them before anything imports it (MAVProxy and mavutil-based helpers).
"""

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")


def _load_module(name: str, path):
    """Import a helper module of the tests by path (they are not a package), once."""
    import importlib.util
    import sys

    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def load_module():
    """``load_module(name, path)``: a test helper module, imported by its path."""
    return _load_module


@pytest.fixture
def processes():
    """Real processes a test starts (:class:`_e2e_helpers.Processes`): all stopped at
    the end, their output printed (pytest shows it when the test failed)."""
    from pathlib import Path

    helpers = _load_module("_e2e_helpers", Path(__file__).parent / "e2e" / "_e2e_helpers.py")
    procs = helpers.Processes()
    try:
        yield procs
    finally:
        procs.stop_all()
        print(procs.output())


def _hypothesis_profiles() -> None:
    """``ci`` (default): few examples, no deadline, derandomised (CI stays in budget);
    ``long``: ``HYPOTHESIS_PROFILE=long pytest tests/fuzz tests/plan/test_plan_properties.py``."""
    try:
        from hypothesis import HealthCheck, settings
    except ImportError:  # the test extra is not installed
        return
    common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
    settings.register_profile("ci", max_examples=60, derandomize=True, **common)
    settings.register_profile("long", max_examples=5000, **common)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


_hypothesis_profiles()
