"""Generated worlds: seeded moving-obstacle scenarios and the checks that keep them honest.

* :mod:`companion.worlds.check`: :func:`~companion.worlds.check.solvable` (a plan
  exists with full knowledge, by path-velocity decomposition) and
  :func:`~companion.worlds.check.fair` (every mover that meets centre-line
  driving is in the sensor's sector at least 3 s before).
* :mod:`companion.worlds.generate`: classes of moving-obstacle situations and the
  command ``python -m companion.worlds.generate --out DIR --count N --seed S``
  that writes the kept scenarios as TOML.

Both import only :mod:`companion.mission.scenario`, :mod:`companion.settings`, numpy and
the standard library: not the planner, so a world is judged independently of
the code it is meant to test.
"""
