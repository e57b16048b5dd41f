"""The parameter reference of the README, generated from the dataclasses themselves.

``python -m companion.paramdoc`` prints the markdown; ``--write README.md``
replaces the section between ``<!-- BEGIN PARAMETERS -->`` and
``<!-- END PARAMETERS -->``; ``--check README.md`` exits 1 when that section
is out of date (a test runs it), so the documented units, defaults and ranges
are always the ones the code enforces.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from companion.settings import describe

BEGIN, END = "<!-- BEGIN PARAMETERS -->", "<!-- END PARAMETERS -->"


def _tables() -> list[tuple[str, str, type]]:
    from companion.avoid.backend import VOBackendParams
    from companion.avoid.orbits import OrbitParams
    from companion.avoid.params import VOParams
    from companion.config import LoopParams, MissionDefaults
    from companion.control.progress import ProgressParams
    from companion.control.pure_pursuit import PurePursuitParams
    from companion.estimate.obstacles import ObstacleMapParams
    from companion.estimate.pose import PoseFilterParams
    from companion.estimate.seen import SeenSpaceParams
    from companion.link.client import LinkParams
    from companion.mission.fence import FenceParams
    from companion.mission.scenario import (
        MissionSpec,
        NoiseSpec,
        ObstacleSpec,
        Origin,
        Scenario,
        SensorSpec,
        VehicleSpec,
    )
    from companion.plan.params import PlannerParams
    from companion.supervisor import SupervisorParams
    from sitl.options import SimOptions

    return [
        ("Companion config (`--config FILE`)", "[vehicle]", VehicleSpec),
        ("Companion config (`--config FILE`)", "[planner]", PlannerParams),
        ("Companion config (`--config FILE`)", "[mission]", MissionDefaults),
        ("Companion config (`--config FILE`)", "[control]", PurePursuitParams),
        ("Companion config (`--config FILE`)", "[progress]", ProgressParams),
        ("Companion config (`--config FILE`)", "[estimator]", PoseFilterParams),
        ("Companion config (`--config FILE`)", "[obstacles]", ObstacleMapParams),
        ("Companion config (`--config FILE`)", "[seen]", SeenSpaceParams),
        ("Companion config (`--config FILE`)", "[supervisor]", SupervisorParams),
        ("Companion config (`--config FILE`)", "[avoid]", VOParams),
        ("Companion config (`--config FILE`)", "[avoid_switching]", VOBackendParams),
        ("Companion config (`--config FILE`)", "[avoid_orbits]", OrbitParams),
        ("Companion config (`--config FILE`)", "[link]", LinkParams),
        ("Companion config (`--config FILE`)", "[loop]", LoopParams),
        ("Companion config (`--config FILE`)", "[fence]", FenceParams),
        ("Scenario files (`configs/scenarios/*.toml`)", "top level", Scenario),
        ("Scenario files (`configs/scenarios/*.toml`)", "[origin]", Origin),
        ("Scenario files (`configs/scenarios/*.toml`)", "[mission]", MissionSpec),
        ("Scenario files (`configs/scenarios/*.toml`)", "[vehicle]", VehicleSpec),
        ("Scenario files (`configs/scenarios/*.toml`)", "[sensor]", SensorSpec),
        ("Scenario files (`configs/scenarios/*.toml`)", "[noise]", NoiseSpec),
        ("Scenario files (`configs/scenarios/*.toml`)", "[[obstacles]]", ObstacleSpec),
        ("Simulator options (`sitl.SimOptions`, `python -m sitl`)", "options", SimOptions),
    ]


def render() -> str:
    """The markdown of every parameter table."""
    out: list[str] = []
    group = None
    for title, table, cls in _tables():
        if title != group:
            out.append(f"\n#### {title}\n")
            group = title
        out.append(f"`{table}`\n")
        out.append("| name | unit | default | range | meaning |")
        out.append("|---|---|---|---|---|")
        for name, unit, default, rng, doc in describe(cls):
            if default == "(table)":
                continue
            doc = doc.replace("|", "\\|")
            out.append(f"| `{name}` | {unit} | {default} | {rng} | {doc} |")
        out.append("")
    return "\n".join(out).strip() + "\n"


def _replace(text: str, body: str) -> str:
    block = f"{BEGIN}\n{body}{END}"
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise SystemExit(f"no {BEGIN} ... {END} section to replace")
    return pattern.sub(lambda _m: block, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m companion.paramdoc", description=__doc__)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="README", help="replace the section in this file")
    g.add_argument("--check", metavar="README", help="exit 1 if the section is out of date")
    args = ap.parse_args(argv)
    body = render()
    if args.write:
        p = Path(args.write)
        p.write_text(_replace(p.read_text(), body))
        return 0
    if args.check:
        p = Path(args.check)
        text = p.read_text()
        if _replace(text, body) != text:
            print(
                f"{p}: the parameter section is out of date; run "
                f"python -m companion.paramdoc --write {p}",
                file=sys.stderr,
            )
            return 1
        return 0
    sys.stdout.write(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
