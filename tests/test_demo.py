"""`make demo` is `companion demo`: it runs the embedded default scenario from any directory."""

import json
import subprocess
import sys
from pathlib import Path

from companion.cli.commands import DEFAULT_SCENARIO

REPO = Path(__file__).resolve().parents[1]


def test_the_embedded_default_is_the_shipped_paper_fig13():
    assert DEFAULT_SCENARIO == REPO / "configs" / "scenarios" / "paper-fig13.toml"
    assert DEFAULT_SCENARIO.is_file()


def test_companion_demo_drives_to_the_goal_and_writes_its_report_and_plot(tmp_path):
    # run from another directory: the default scenario is found by the package, not the cwd
    done = subprocess.run(
        [sys.executable, "-m", "companion", "demo"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
    )
    out = f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    assert done.returncode == 0, out
    assert "goal reached" in done.stdout and "0 collisions" in done.stdout, out
    rep = json.loads((tmp_path / "out" / "demo.json").read_text())
    assert rep["reached_goal"] and rep["collisions"] == 0
    assert (tmp_path / "out" / "demo.png").stat().st_size > 10_000
