"""The README's parameter reference and the shipped config stay true to the code."""

from pathlib import Path

from companion.config import load_config
from companion.paramdoc import main as paramdoc

REPO = Path(__file__).parents[1]


def test_readme_parameter_section_is_current():
    assert paramdoc(["--check", str(REPO / "README.md")]) == 0


def test_shipped_companion_config_loads_and_sets_what_it_says():
    c = load_config(REPO / "configs" / "companion.toml")
    assert c.link.component_id == 191
    assert c.loop.rate_hz == 20.0
    assert c.planner.weights == (1.0, 1.0, 1.0)


def test_readme_starts_with_the_two_commands():
    head = (REPO / "README.md").read_text().splitlines()[:6]
    assert any(line.startswith("make demo") for line in head)
    assert any(line.startswith("make test") for line in head)


def test_fence_enable_help_names_what_it_sets():
    from companion.cli import build_parser
    from companion.mission.fence import ENABLE_PARAMS

    run = build_parser()._subparsers._group_actions[0].choices["run"]
    (action,) = [a for a in run._actions if "--fence-enable" in a.option_strings]
    for name, value, why in ENABLE_PARAMS:
        assert name in action.help and why in action.help
        if not callable(value):
            assert f"{name}={value:g}" in action.help
