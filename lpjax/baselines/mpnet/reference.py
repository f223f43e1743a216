"""From a planned path to the low-level controller's reference: pure pursuit at a preferred speed.

The rollout flies MPNet's robots with the same nominal force controller and force tracking as the
other methods; this module replaces the goal-velocity reference by one that follows the path. A
path is padded to a fixed number of states with a mask (:func:`pad_path`) so that the reference is
pure JAX and vmaps over runs.

Pure pursuit: project the robot's position on the path (closest point over all segments), walk
``lookahead`` metres further along the path (clamped at the goal) to the carrot, and command
``preferred_speed * min(1, remaining / taper_distance)`` toward the carrot, where ``remaining``
is the distance to the path plus the path length left after the projection, so that the reference
tapers to zero at the goal like :func:`lpjax.dynamics.nominal.goal_velocity_reference`. Stateless: on a
path that comes back close to itself the projection may jump to a later part.

:func:`path_tracking_reference` also returns the projection itself: the rollout gives the nominal
LQR (position and velocity feedback) that point and the pure-pursuit velocity, so the robot is
pulled back onto the path across it instead of only steering toward the carrot through the
velocity loop's lag.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.dynamics.geometry import safe_norm


def pad_path(
    path: np.ndarray, max_states: int, dimension: int = 2, altitude: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(states (max_states, dimension), mask (max_states,)): ``path`` (n, 2) padded with its last
    state; with ``dimension`` 3 a constant ``altitude`` is added as z."""
    path = np.asarray(path, np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1:
        raise ValueError(f"path: shape {path.shape} is not (n >= 1, 2)")
    if path.shape[0] > max_states:
        raise ValueError(f"path: {path.shape[0]} states, more than max_states={max_states}")
    if dimension not in (2, 3):
        raise ValueError(f"dimension: {dimension} is not 2 or 3")
    states = np.concatenate([path, np.repeat(path[-1:], max_states - path.shape[0], 0)])
    if dimension == 3:
        states = np.concatenate([states, np.full((max_states, 1), altitude)], axis=1)
    mask = np.arange(max_states) < path.shape[0]
    return states, mask


def path_velocity_reference(
    position: Array, states: Array, mask: Array, preferred_speed: Array, taper_distance: Array, lookahead: Array
) -> Array:
    """Velocity reference (d,) [m/s] for a robot at ``position`` (d,) following ``states`` (P, d)
    with ``mask`` (P,) (the first states real, at least one). Units: metres, m/s."""
    return path_tracking_reference(position, states, mask, preferred_speed, taper_distance, lookahead)[1]


def path_tracking_reference(
    position: Array, states: Array, mask: Array, preferred_speed: Array, taper_distance: Array, lookahead: Array
) -> tuple[Array, Array]:
    """(the closest point of the path (d,) [m], the pure-pursuit velocity reference (d,) [m/s]) for a
    robot at ``position`` (d,) following ``states`` (P, d) with ``mask`` (P,); see the module docstring.
    A one-state path gives that state and zero velocity."""
    states = jnp.asarray(states)
    mask = jnp.asarray(mask)
    a, b = states[:-1], states[1:]
    segment_real = mask[1:]
    direction = b - a
    length = safe_norm(direction)
    length = jnp.where(segment_real, length, 0.0)
    t = jnp.clip(jnp.sum((position - a) * direction, axis=-1) / jnp.where(length > 0, length**2, 1.0), 0.0, 1.0)
    closest = a + t[:, None] * direction
    distance = jnp.where(segment_real, safe_norm(closest - position), jnp.inf)
    start_of = jnp.concatenate([jnp.zeros(1, length.dtype), jnp.cumsum(length)[:-1]])
    total = jnp.sum(length)
    nearest = jnp.argmin(distance)
    progress = jnp.where(jnp.any(segment_real), start_of[nearest] + t[nearest] * length[nearest], 0.0)
    to_path = jnp.where(jnp.any(segment_real), distance[nearest], 0.0)
    carrot_arc = jnp.minimum(progress + lookahead, total)
    # the segment holding the carrot: the last real segment whose start is at or before it
    holds = segment_real & (start_of <= carrot_arc)
    carrot_segment = jnp.max(jnp.where(holds, jnp.arange(length.shape[0]), 0))
    carrot_length = length[carrot_segment]
    along = (carrot_arc - start_of[carrot_segment]) / jnp.where(carrot_length > 0, carrot_length, 1.0)
    along = jnp.clip(along, 0.0, 1.0)
    last = states[jnp.sum(mask) - 1]
    carrot = jnp.where(jnp.any(segment_real), a[carrot_segment] + along * direction[carrot_segment], last)
    offset = carrot - position
    gap = safe_norm(offset)
    remaining = to_path + (total - progress)
    remaining = jnp.where(jnp.any(segment_real), remaining, gap)
    speed = preferred_speed * jnp.minimum(1.0, remaining / taper_distance)
    on_path = jnp.where(jnp.any(segment_real), closest[nearest], last)
    return on_path, speed * offset / jnp.where(gap > 0, gap, 1.0)
