"""A right-hand detour of the reference velocity around robots ahead (``liveness.detour=right``).

Why. With rows that each robot can always meet by braking (``cbf.neighbor_motion=reciprocal_braking``)
no robot pushes another, so a symmetric meeting -- a circle swap, robots converging on one door -- ends
with every robot stopped at the barrier's boundary: safe, and stuck (circle_swap with 8 robots: 32 of 32
runs deadlocked). The pairwise liveness step slows one robot of a flagged pair but does not break the
symmetry of a crowd. Turning every robot's reference to its right as it nears a robot ahead, the same way
for all, makes the crowd circulate like a roundabout (the right-hand rule of traffic and of many
multi-robot CBF studies).

The rule. For robot i with reference velocity v_ref (its planar part; z is left as it is), each other
robot j present at offset r = p_j - p_i, distance d, weighs w_j = clip(1 - d / L, 0, 1) max(0, r . v_ref) /
(d |v_ref|) (near and ahead). The reference turns clockwise, seen from +z, by theta = theta_max max_j w_j
(L: ``liveness.detour_distance`` [m]; theta_max: ``liveness.detour_angle`` [rad]). The CBF-QP still
filters the force: the detour changes only what the robot would like to do.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from lpjax.config.choices import DETOURS  # noqa: F401 (liveness.detour's choices, declared there)


def detour_angle(robot: Array, position: Array, reference_velocity: Array, positions: Array, present: Array,
                 distance: Array, max_angle: Array) -> Array:
    """theta () [rad] of the module's rule for robot ``robot`` at ``position`` (3,) with ``reference_velocity``
    (3,), the robots at ``positions`` (k, 3) where ``present`` (k,)."""
    k = positions.shape[0]
    offset = (positions - position)[:, :2]
    d = jnp.sqrt(jnp.sum(offset * offset, axis=-1))
    v = reference_velocity[:2]
    speed = jnp.sqrt(v @ v)
    ahead = jnp.maximum(offset @ v, 0.0) / jnp.maximum(d * speed, jnp.finfo(position.dtype).tiny)
    near = jnp.clip(1.0 - d / distance, 0.0, 1.0)
    others = present & (jnp.arange(k) != robot)
    weight = jnp.max(jnp.where(others, near * ahead, 0.0))
    return max_angle * weight


def turn_right(velocity: Array, angle: Array) -> Array:
    """``velocity`` (3,) turned clockwise about +z by ``angle`` [rad]."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y = velocity[0], velocity[1]
    return jnp.stack([c * x + s * y, -s * x + c * y, velocity[2]])
