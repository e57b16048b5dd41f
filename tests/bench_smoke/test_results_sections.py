"""bench/_results.write_section: a section replaced in place, a subsection under its parent."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench._results as results  # noqa: E402


def _write(monkeypatch, tmp_path, text: str) -> Path:
    path = tmp_path / "RESULTS.md"
    path.write_text(text)
    monkeypatch.setattr(results, "RESULTS", path)
    return path


def test_a_subsection_goes_under_its_parent_and_is_replaced_in_place(monkeypatch, tmp_path):
    path = _write(monkeypatch, tmp_path, "# R\n\n## A\n\ntext a\n")
    results.write_section("fs", "Failsafes", "first", level=3, parent="Reliability")
    text = path.read_text()
    assert text.index("## A") < text.index("## Reliability") < text.index("### Failsafes")
    assert "first" in text
    # another part of the parent, written later, follows it; an update stays where it is
    results.write_section("sec", "Security", "sec body", level=3, parent="Reliability")
    results.write_section("fs", "Failsafes", "second", level=3, parent="Reliability")
    text = path.read_text()
    assert "first" not in text and text.count("### Failsafes") == 1
    assert text.count("## Reliability") == 1
    assert text.index("## Reliability") < text.index("second") < text.index("sec body")


def test_a_new_subsection_goes_before_the_next_top_level_section(monkeypatch, tmp_path):
    path = _write(monkeypatch, tmp_path, "# R\n\n## Reliability\n\n## Later\n\nlater text\n")
    results.write_section("fs", "Failsafes", "body", level=3, parent="Reliability")
    text = path.read_text()
    assert text.index("## Reliability") < text.index("### Failsafes") < text.index("## Later")
    assert text.rstrip().endswith("later text")


def test_a_level_4_section_stays_inside_its_level_3_parent(monkeypatch, tmp_path):
    path = _write(monkeypatch, tmp_path, "# R\n\n## Reliability\n\n### Bad input\n\nwhat\n")
    results.write_section("links", "Links", "links body", level=3, parent="Reliability")
    results.write_section("fuzz", "Fuzzing", "fuzz body", level=4, parent="Bad input")
    text = path.read_text()
    # the fuzz block ends the Bad input part, before the next level-3 section
    assert text.index("### Bad input") < text.index("#### Fuzzing") < text.index("### Links")
    # a parent heading is matched at its own level only, not as a deeper one
    assert text.count("## Reliability") == 1 and text.count("### Bad input") == 1
