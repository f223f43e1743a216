"""The gradient mode's relaxations (``sensitivity.relax=true``, static :attr:`SimConfig.relax`).

The simulator has steps in its parameters where a gradient sees nothing or jumps
(docs/sensitivity.md); with ``SimConfig.relax`` the rollout replaces three of them by smooth
versions, and changes nothing else (with the flag off none of this code runs, so the default
program is the one it was):

- **liveness threshold** (:func:`lpjax.controllers.livepoint.relaxed_liveness_decision`): a pair
  acts with weight w = sigmoid((ell_thresh - ell) / T), T = ``sensitivity.liveness_temperature``
  [rad], instead of the flag ell <= ell_thresh; the robot's reference-speed factor is
  prod_j (1 + w_ij (f_ij - 1)) (the hard step's min over flagged pairs when a robot is in at most one
  acting pair, always so with two robots), and the velocity-state perturbation is blended by the
  robot's yield weight;
- **arrival** (:func:`seen_positions`, :func:`presence`): a robot that reaches its arrival radius is
  no longer frozen and removed from the others' clouds at that step: it flies on (its goal-velocity
  reference brings it to rest at the goal) and, from its interpolated crossing time t* (continuous
  in the parameters, :func:`update_crossing`), the others see it recede along their line of sight at
  collision_distance / fade_time per second, and its liveness pairs fade with
  presence exp(-(t - t*)+ / fade_time), ``sensitivity.fade_time`` [s];
- **the run's end** (success, and the stop at a collision): the robots fly on to the last step; only
  a numerical failure (or a planning failure) still stops them.

Arrival, collisions and the metrics are scored as without the flag (the rows of a relaxed run are
those of the relaxed trajectories). Everything here acts on one run; arrays are per robot (k,).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from lpjax.sim import metrics as metrics_lib

#: Crossing time of a robot that has not yet reached its arrival radius [s] (finite: no inf in gradients).
NOT_CROSSED = 1e9


def initial_crossing(num_robots: int, dtype) -> Array:
    """Every robot's crossing time (k,) [s] at the start: none has crossed."""
    return jnp.full((num_robots,), NOT_CROSSED, dtype)


def flying(status: Array, planning_failed: Array) -> Array:
    """() bool: the relaxed robots still move -- until a numerical or planning failure, not at the
    run's success or collision."""
    failed = (status == metrics_lib.NUMERICAL_FAILURE) | (status == metrics_lib.PLANNING_FAILURE)
    return ~failed & ~planning_failed


def since_crossing(crossing: Array, time: Array) -> Array:
    """(t - t*)+ (k,) [s]: how long ago each robot crossed its arrival radius (0 before)."""
    return jnp.maximum(time - crossing, 0.0)


def presence(crossing: Array, time: Array, fade_time: Array) -> Array:
    """exp(-(t - t*)+ / fade_time) (k,) in (0, 1]: 1 until a robot crosses, then fading."""
    return jnp.exp(-since_crossing(crossing, time) / fade_time)


def seen_positions(positions: Array, query: Array, crossing: Array, time: Array, fade_time: Array,
                   fade_distance: Array) -> Array:
    """Where a robot at ``query`` (3,) sees the robots at ``positions`` (k, 3) [m] at ``time`` [s]:
    each moved away from it along the line of sight by fade_distance (t - t*)+ / fade_time [m]
    (0 before its crossing time t*; ``fade_distance``: the rollout passes the collision distance).
    The robot's own entry (on the query) is unchanged (it is masked out of its cloud anyway)."""
    push = fade_distance * since_crossing(crossing, time) / fade_time
    offset = positions - query
    norm_sq = jnp.sum(offset * offset, axis=-1)
    apart = norm_sq > 0
    direction = offset / jnp.sqrt(jnp.where(apart, norm_sq, 1.0))[:, None]
    return positions + jnp.where(apart, push, 0.0)[:, None] * direction


def update_crossing(crossing: Array, previous_distance: Array, distance: Array, radius: Array, step_start: Array,
                    control_dt: Array) -> Array:
    """Crossing times (k,) [s] after a step from ``step_start`` [s] of length ``control_dt`` [s] in which
    each robot's goal distance went from ``previous_distance`` to ``distance`` (k,) [m]: a robot that
    comes within ``radius`` for the first time crossed at step_start + control_dt (d0 - r) / (d0 - d1),
    the linear interpolation of its distance over the step (continuous in the parameters: as the
    crossing moves into the next step it reaches the step's end)."""
    newly = (crossing >= NOT_CROSSED) & (distance <= radius)
    drop = previous_distance - distance
    fraction = jnp.clip((previous_distance - radius) / jnp.where(drop > 0, drop, 1.0), 0.0, 1.0)
    return jnp.where(newly, step_start + control_dt * fraction, crossing)
