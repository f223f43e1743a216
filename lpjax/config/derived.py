"""Key defaults derived from other keys' values, in plain Python (no JAX): the resolvers that
:mod:`lpjax.config.schema` registers compute them while a config is composed.

:data:`DERIVED_KEYS` names every such key with what it follows: a sweep writes each one's resolved value
as a column of runs.parquet and summary.csv wherever it was derived, and the console says when a swept key
moves one (:mod:`lpjax.sweep.keys`)."""

from __future__ import annotations

import math

#: The keys whose default is computed from other keys (an interpolation of a resolver below), each with
#: the keys it follows. Where a grid point leaves one unset, its resolved value is a column of the sweep's
#: tables (lpjax.sweep.keys); a value given explicitly (command line, preset) wins over the default.
DERIVED_KEYS = {
    "liveness.thresh": ("liveness.zeta",),
    "sim.steps": ("scenario.starts", "scenario.goals", "nominal.preferred_speed", "sim.control_dt",
                  "sim.horizon_multiple"),
}


def threshold_from_zeta(zeta: float) -> float:
    """``liveness.thresh``'s default ``${lpjax.thresh_from_zeta:${liveness.zeta}}``: the paper's
    ell_thresh = pi/4 - atan(1/zeta) [rad] (0.3218 for zeta = 2); zeta >= 1, the required speed ratio."""
    return math.pi / 4 - math.atan(1.0 / zeta)


class HorizonError(ValueError):
    """A straight-line horizon that cannot be derived (a preferred speed of 0); the message is one line."""


def straight_line_time(starts, goals, preferred_speed: float) -> float:
    """T_line [s]: the farthest robot's straight-line distance |goal - start| [m] over the preferred
    speed [m/s], inf when that speed is 0. ``starts``, ``goals``: lists of [x, y] or [x, y, z] points."""
    def padded(point):
        return [float(c) for c in point] + [0.0] * (3 - len(point))

    distance = max((math.dist(padded(s), padded(g)) for s, g in zip(starts, goals)), default=0.0)
    return distance / preferred_speed if preferred_speed > 0 else math.inf


def horizon_steps(starts, goals, preferred_speed: float, control_dt: float, multiple: float) -> int:
    """``sim.steps``' default ``${lpjax.horizon:multiple,preferred_speed,control_dt}`` (over the config's
    scenario.starts and scenario.goals): ceil(multiple * T_line / control_dt) control
    steps (at least 1), T_line from :func:`straight_line_time`: ``sim.horizon_multiple`` times the time the
    farthest robot needs at ``nominal.preferred_speed`` in a straight line. (The quotient is rounded to 9
    digits before the ceiling, so that 3 * 2 m / 1 m/s / 0.02 s is 300 steps, not 301.)"""
    line = straight_line_time(starts, goals, preferred_speed)
    if not math.isfinite(line):
        raise HorizonError(f"sim.steps: its default (sim.horizon_multiple x the straight-line time at "
                           f"nominal.preferred_speed) needs nominal.preferred_speed > 0, not {preferred_speed:g}; "
                           "set sim.steps")
    return max(1, math.ceil(round(multiple * line / control_dt, 9)))
