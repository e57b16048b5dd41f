"""Mission and scenario input: what the companion is asked to drive.

* :mod:`~companion.mission.files`: mission files (QGC WPL 110 ``.waypoints``,
  QGroundControl ``.plan``, DARPA RDDF), read and written;
* :mod:`~companion.mission.items`: MAVLink mission items to a geographic route
  with corridor widths (home, waypoints, the corridor-width items);
* :mod:`~companion.mission.geodesy`: the local ENU frame around home (pymap3d);
* :mod:`~companion.mission.scenario`: scenario TOML (route, vehicle, sensor,
  noise, obstacles) for the simulator and the planner;
* :mod:`~companion.mission.fence`: the route's corridor as the autopilot's
  inclusion fence (polygon and fence items).
"""
