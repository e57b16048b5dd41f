"""Shared by the benchmark scripts: print a table and record it in bench/RESULTS.md.

Each benchmark owns one section of RESULTS.md, delimited by
``<!-- BEGIN name -->`` and ``<!-- END name -->``; running it replaces only
that section, so the file keeps every benchmark's latest figures.
"""

from __future__ import annotations

import os
import platform
import re
import time
from pathlib import Path

RESULTS = Path(__file__).with_name("RESULTS.md")

HEADER = """# Benchmark results

Written by the scripts in `bench/` (`make bench`, or `python bench/NAME.py`).
Each section records the machine and the date it was measured on. Ratios are
measured side by side in one run; absolute times vary on shared machines.
"""


def markdown_table(headers: list[str], rows: list[list[object]]) -> str:
    """A GitHub markdown table; floats are printed with 3 significant digits."""

    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def machine_line() -> str:
    return (
        f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}."
    )


def write_section(
    name: str, title: str, body: str, *, level: int = 2, parent: str | None = None
) -> None:
    """Print ``body`` and store it as section ``name`` of bench/RESULTS.md.

    ``level``: the heading level of ``title`` (2: ``##``). ``parent``: the title of
    the heading (of any level above ``level``) the section belongs under; a new
    section goes at the end of the parent's part, which ends at the next heading of
    the parent's level or above (a missing parent is added at the end of the file,
    at level ``level - 1``). A section already in the file is replaced where it is.
    """
    text = f"{'#' * level} {title}\n\n{machine_line()}\n\n{body.strip()}\n"
    print(text)
    old = RESULTS.read_text() if RESULTS.exists() else HEADER
    block = f"<!-- BEGIN {name} -->\n{text}<!-- END {name} -->"
    pattern = re.compile(
        rf"<!-- BEGIN {re.escape(name)} -->.*?<!-- END {re.escape(name)} -->", re.S
    )
    if pattern.search(old):
        new = pattern.sub(lambda _m: block, old)
    elif parent is None:
        new = old.rstrip() + "\n\n" + block + "\n"
    else:
        head = re.search(rf"^(#{{1,{level - 1}}}) {re.escape(parent)}[ \t]*$", old, re.M)
        if head is None:
            new = old.rstrip() + f"\n\n{'#' * (level - 1)} {parent}\n\n" + block + "\n"
        else:
            # the parent's part ends at the next heading of its level or above (or a
            # block opening with one)
            up = len(head.group(1))
            nxt = re.search(rf"^(<!-- BEGIN [^>]+ -->\n)?#{{1,{up}}} ", old[head.end() :], re.M)
            cut = head.end() + nxt.start() if nxt else len(old)
            new = old[:cut].rstrip() + "\n\n" + block + "\n" + ("\n" + old[cut:] if nxt else "")
    RESULTS.write_text(new)


#: the parent heading of the issue-9 sections
RELIABILITY = "Reliability (issue 9)"
