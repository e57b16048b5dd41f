"""Running the companion many times: command-line tooling over the lockstep simulation.

:mod:`companion.runs.sweep`
    ``companion sweep``: every scenario x seed x avoidance mode x parameter override
    through :func:`companion.simulate.run_simulation`, in local processes or on a Ray
    cluster; one CSV row per run, a JSON summary, per-mode rates with Wilson intervals.
"""
