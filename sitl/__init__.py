"""Built-in SITL rover: a simulated autopilot that speaks MAVLink like ArduPilot Rover.

The simulator holds the world of a scenario (corridor, static and moving
obstacles), drives a kinematic rover, publishes noisy telemetry and a range
sensor over MAVLink 2 (ardupilotmega, system 1 component 1), accepts
missions, commands and GUIDED setpoints as ArduPilot Rover does, and judges
the run against ground truth. It imports only the scenario format, settings,
geodesy, mission items and the MAVLink codec/transports from ``companion``.

Command line: ``python -m sitl --help`` (:mod:`sitl.__main__`).

In-process (lockstep) use, e.g. by the companion's simulate harness::

    from companion.link.transport import pipe
    from companion.mission.scenario import load_scenario
    from sitl import Mode, SimOptions, Simulator

    sim = Simulator(
        scenario=load_scenario("configs/scenarios/paper-fig20.toml"),
        options=SimOptions(physics_dt_s=0.01, preload_mission=True, arm=True, mode=Mode.GUIDED),
    )
    companion_end, sim_end = pipe("companion")
    sim.add_endpoint("companion", sim_end)    # any number of named endpoints
    while sim.t_s < 120.0 and not sim.reached_goal:
        sim.step()                            # one physics step (options.physics_dt_s)
        ...                                   # the companion reads/writes companion_end
    report = sim.report()                     # JSON-serialisable ground truth
    sim.write_trace("trace.csv")              # truth at every physics step

API
---
``Simulator(*, scenario, options=None, endpoints=None)``
    ``options`` is a :class:`SimOptions` (keyword-only, range-checked):
    ``physics_dt_s`` (0.01), ``seed`` (scenario's), ``loss`` and
    ``latency_s`` (each direction, per packet, seeded, simulated time),
    ``preload_mission`` (home + the scenario's waypoints and corridor-width
    items stored at start), ``arm`` and ``mode`` (applied when the estimate is
    ready, ``ready_after_s`` = 1 s after boot), ``gps_rate_hz`` (10),
    ``wp_speed_m_s`` (WP_SPEED, default the vehicle's top speed),
    ``wp_radius_m`` (2), mission capacities and upload timing,
    ``record_trace`` (True).
``sim.add_endpoint(name, transport, *, loss=None, latency_s=None)``
    Attach a :class:`companion.link.transport.Transport` (``pipe()`` end,
    ``open_transport(url)``); messages are routed between endpoints as
    ArduPilot routes them (by learned system/component ids).
``sim.step()``
    Reads every endpoint, handles and routes the messages, runs the mode's
    controller, integrates vehicle and obstacles by ``physics_dt_s``, runs the
    truth checks, records the trace row, and sends the telemetry now due.
    No wall-clock read anywhere.
``sim.run(duration_s, *, until_goal=False)``
    Lockstep loop of ``step()``.
``sim.t_s``, ``sim.steps``, ``sim.reached_goal``
    Simulated time (steps x physics_dt_s), step count, goal reached (cheap;
    ``report()`` builds the whole dict).
``sim.truth``
    :class:`Truth` (``t_s, x_m, y_m, heading_rad`` ENU, ``speed_m_s``,
    ``yaw_rate_rad_s``); ``sim.obstacle_positions()`` (N, 2) at ``t_s``;
    ``sim.obstacle_velocities()``; ``sim.last_fix`` the last published noisy
    :class:`Fix` (local x/y m, lat/lon, heading, velocity).
``sim.report()`` / ``sim.report_json()``
    Ground truth: ``reached_goal``, ``goal_time_s``, ``collisions`` and
    ``collision_events`` (one per contact episode: ``t_s``, ``end_t_s``,
    ``obstacle`` index, the vehicle's ``x_m, y_m, heading_rad, speed_m_s``,
    the obstacle's ``obstacle_x_m, obstacle_y_m``, ``max_penetration_m``),
    ``min_clearance_m`` (body rectangle to obstacle circle; negative =
    overlap), ``closest_approach`` (per obstacle: ``obstacle``, ``moving``,
    ``t_s``, ``clearance_m``, ``vehicle_xy_m``, ``vehicle_heading_rad``,
    ``obstacle_xy_m`` at the minimum), ``max_corridor_excursion_m``,
    ``route_cross_track_rms_m`` and ``max_route_cross_track_m`` (the centre's
    distance from the route's centre line while moving, before the goal),
    ``max_tangential_accel_m_s2``, ``max_radial_accel_m_s2``,
    ``distance_driven_m``, ``duration_s``, ``published_position_error_rms_m``,
    ``packets_dropped`` ... rounded to 6 decimals, sorted keys: byte-identical
    for the same seed and scenario in lockstep.
``sim.trace`` / ``sim.write_trace(path)``
    The truth at every physics step as CSV (:mod:`sitl.trace`).
``sim.mode``, ``sim.armed``, ``sim.set_mode(Mode.X)``, ``sim.arm()``,
``sim.mission_items(mission_type=0)``, ``sim.status_log``, ``sim.home``
    Autopilot state for harnesses and tests.

Frames: the truth is ENU (x east, y north, heading from east CCW) in the
scenario's local frame; MAVLink carries NED and compass angles as ArduPilot
does; LOCAL_POSITION_NED and LOCAL_NED setpoints are relative to the EKF
origin, which is home = the scenario's first waypoint. The vehicle starts there too,
or at the mission's ``start_m`` when the scenario gives one (home stays put).
"""

from .options import DEFAULT_RATES_HZ, Mode, SimOptions
from .simulator import Fix, Simulator, StatusText, Truth

__all__ = ["Simulator", "SimOptions", "Mode", "Truth", "Fix", "StatusText", "DEFAULT_RATES_HZ"]
