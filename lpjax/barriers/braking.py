"""The stopping-segment barrier (``cbf.barrier=braking``): rows that braking always satisfies.

Why. The force-level rows of the other barriers are each a CBF on its own, but together they can
conflict: a robot between two neighbours that close on it from opposite sides, or pushed towards a wall
by a neighbour, is asked to accelerate both ways at once, and the QP has no solution (circle_swap with 8
robots: 2,000 infeasible steps in 32 runs, contacts in 29). This barrier is built so that one action
satisfies every row at once -- braking, a = -beta v -- which keeps the decentralised QP feasible as
long as every h >= 0 (for the double integrator, in continuous time).

The barrier. Under braking at rate beta [1/s] (a = -beta v), a robot's path is the straight segment
from its position p to its stopping point p + v / beta. For a pair (i, j) both braking, the relative
position moves along the segment from dp = p_i - p_j to dp + dv / beta (dv = v_i - v_j), never
leaving it. With C the point of that segment nearest the origin (parameter s* in [0, 1]),

    h = |C|^2 - D^2,     D = r_j + delta   (r_j: the other body's radius; delta: cbf.delta),

h >= 0 says the pair would not touch even if both braked from now on. By the envelope theorem
(h is a minimum over s of |dp + s dv / beta|^2 - D^2), dh/d(dp) = 2 C and dh/d(dv) = 2 s* C / beta, so

    h' = 2 C . dv + (2 s* C / beta) . (a_i - a_j)
       = (2 s* C / beta) . [(a_i + beta v_i) - (a_j + beta v_j)] + 2 (1 - s*) C . dv.

The last term is >= 0: inside the segment (0 < s* < 1) C is orthogonal to dv, at s* = 0 the pair is
not approaching (dp . dv >= 0), at s* = 1 it vanishes. So braking never lowers h. Robot i's row keeps
its half of h' + alpha h >= 0 (alpha: cbf.alpha1, a first-order condition; the reciprocal split of
``cbf.neighbor_motion=reciprocal``):

    (2 s* C / beta) . (a_i + beta v_i) + (1 - s*) C . dv + (alpha / 2) h >= 0,

and the two robots' rows add up to the pair's condition, each using only its own acceleration. A static
sphere (centre c, radius r_s, fixed) keeps the whole condition, dv = v_i:
(2 s* C / beta) . (a_i + beta v_i) + 2 (1 - s*) C . v_i + alpha h >= 0. With a_i = -beta v_i every row
reads (non-negative) + (alpha / 2 or alpha) h >= 0: satisfied whenever h >= 0, whatever the neighbours.

The acceleration is a_i = F / m - g e3 with the commanded force F (the point mass; the quadrotor tracks
F through its attitude loop, which delta's margin over the body radius covers, docs/barriers.md), so
each row is a half-space A F + b >= 0 of the force QP. A row whose s* = 0 has A = 0: it holds with no
force (the pair is separating) and never binds.

Rows: the ``count`` static spheres of least h, then (``robot_rows`` > 0) the ``robot_rows`` other robots
of least h; with ``robot_rows`` = 0 robots and static spheres share the ``count`` rows. A static cloud
without stored sphere centres is one row on its nearest point (radius 0). Fewer obstacles than rows:
padded rows (0, 1), always satisfied.

When the rows cannot all hold -- some h < 0 already, after a sampled step or the quadrotor's tracking
lag let a pair creep past the boundary in a jam -- no force meets them, and the command is braking
itself (:func:`braking_force`): under it no h falls, and each neighbour's own row for the pair, whose
right side (alpha / 2) h is now negative, pushes it away until h >= 0 again.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.barriers import composite
from lpjax.barriers.point_cloud import EMPTY_CLOUD_SQUARED_DISTANCE, squared_distances, sum_of_squares


class SegmentBarrier(NamedTuple):
    """The stopping-segment barrier of one robot against S bodies (leading axis S): value h (S,) [m^2];
    nearest (S, 3) [m]: C, the relative stopping segment's point nearest the origin; s (S,): its parameter
    s* in [0, 1]."""

    value: Array
    nearest: Array
    s: Array


def segment_barrier(relative_position: Array, relative_velocity: Array, reach: Array, braking_rate: Array
                    ) -> SegmentBarrier:
    """h = |C|^2 - reach^2 of the segment from ``relative_position`` (S, 3) [m] to relative_position +
    relative_velocity (S, 3) [m/s] / ``braking_rate`` [1/s]; ``reach`` (S,) [m]: the contact distance kept."""
    span = relative_velocity / braking_rate
    span_sq = sum_of_squares(span)
    moving = span_sq > 0
    s = jnp.where(moving, -jnp.sum(relative_position * span, axis=-1) / jnp.where(moving, span_sq, 1.0), 0.0)
    s = jnp.clip(s, 0.0, 1.0)
    nearest = relative_position + s[..., None] * span
    return SegmentBarrier(sum_of_squares(nearest) - reach**2, nearest, s)


class BrakingRows(NamedTuple):
    """The force QP's rows A F + b >= 0: normals (m, 3) [1/kg ...], offsets (m,), and per row its value h
    (m,) [m^2], owner (m,) int (a robot's index, k for the static obstacles) and valid (m,) bool."""

    normals: Array
    offsets: Array
    value: Array
    owner: Array
    valid: Array


def braking_rows(robot: Array, position: Array, velocity: Array, positions: Array, velocities: Array,
                 present: Array, scenario, delta: Array, robot_radius: Array, braking_rate: Array, alpha: Array,
                 mass: Array, gravity: Array, count: int, robot_rows: int = 0) -> BrakingRows:
    """Robot ``robot``'s rows (module docstring) at ``position``, ``velocity`` (3,), seeing the robots at
    ``positions``, ``velocities`` (k, 3) where ``present`` (k,); ``delta`` [m], ``robot_radius`` [m],
    ``braking_rate`` beta [1/s], ``alpha`` [1/s], ``mass`` [kg], ``gravity`` [m/s^2] traced; ``count`` and
    ``robot_rows`` static."""
    k = positions.shape[0]
    dtype = position.dtype
    spheres, loose = composite.perceived_spheres(robot, positions, present, scenario, robot_radius)
    is_robot = spheres.owner < k
    body_velocity = jnp.where(is_robot[:, None], velocities[jnp.minimum(spheres.owner, k - 1)], 0.0)
    centres, radii, owner, valid = spheres.center, spheres.radius, spheres.owner, spheres.valid
    if loose is not None:  # static points without sphere centres: the nearest one, a sphere of radius 0
        d2 = squared_distances(position, loose)
        nearest_point = loose.points[jnp.argmin(d2)]
        centres = jnp.concatenate([centres, nearest_point[None]])
        radii = jnp.concatenate([radii, jnp.zeros((1,), dtype)])
        owner = jnp.concatenate([owner, jnp.full((1,), k, jnp.int32)])
        valid = jnp.concatenate([valid, jnp.any(loose.mask)[None]])
        body_velocity = jnp.concatenate([body_velocity, jnp.zeros((1, 3), dtype)])
        is_robot = jnp.concatenate([is_robot, jnp.zeros((1,), bool)])
    relative_velocity = velocity[None, :] - body_velocity
    barrier = segment_barrier(position[None, :] - centres, relative_velocity, radii + delta, braking_rate)
    gradient_a = 2.0 * barrier.s[:, None] * barrier.nearest / braking_rate  # dh/da_i
    share = jnp.where(is_robot, 0.5, 1.0)  # reciprocal: a robot pair's condition split in halves
    drift = (gradient_a @ (braking_rate * velocity - gravity * jnp.array([0.0, 0.0, 1.0], dtype))
             + 2.0 * share * (1.0 - barrier.s) * jnp.sum(barrier.nearest * relative_velocity, axis=-1)
             + share * alpha * barrier.value)
    normals = gradient_a / mass
    value = jnp.where(valid, barrier.value, EMPTY_CLOUD_SQUARED_DISTANCE)
    if robot_rows == 0:
        chosen, filled = _least(value, count)
    else:  # a static slot holds a static sphere, a robot slot a robot
        static_chosen, static_filled = _least(jnp.where(is_robot, EMPTY_CLOUD_SQUARED_DISTANCE, value), count)
        robot_chosen, robot_filled = _least(jnp.where(is_robot, value, EMPTY_CLOUD_SQUARED_DISTANCE), robot_rows)
        chosen = jnp.concatenate([static_chosen, robot_chosen])
        filled = jnp.concatenate([static_filled & ~is_robot[static_chosen], robot_filled & is_robot[robot_chosen]])
    row_valid = filled & (value[chosen] < EMPTY_CLOUD_SQUARED_DISTANCE) & valid[chosen]
    return BrakingRows(jnp.where(row_valid[:, None], normals[chosen], 0.0), jnp.where(row_valid, drift[chosen], 1.0),
                       jnp.where(row_valid, barrier.value[chosen], EMPTY_CLOUD_SQUARED_DISTANCE), owner[chosen],
                       row_valid)


def braking_force(velocity: Array, braking_rate: Array, mass: Array, gravity: Array) -> Array:
    """The force (3,) [N] of braking, a = -beta v: m (-beta v + g e3)."""
    return mass * (-braking_rate * velocity + gravity * jnp.array([0.0, 0.0, 1.0], velocity.dtype))


def _least(value: Array, count: int) -> tuple[Array, Array]:
    """Indices (count,) of the ``count`` smallest of ``value`` (S,) and which of them are real (False: a
    pad, when S < count)."""
    total = value.shape[0]
    order = jnp.argsort(value)[:min(count, total)]
    filled = jnp.ones(order.shape, bool)
    if total < count:
        order = jnp.concatenate([order, jnp.zeros((count - total,), order.dtype)])
        filled = jnp.concatenate([filled, jnp.zeros((count - total,), bool)])
    return order, filled
