"""Exact collision checks of points and line segments against discs (the steer-to check).

A segment a -> b is free of a disc (c, R) when the closest point of the segment to c, the
projection of c clamped to [a, b], is at least R from c. R is the *inflated* radius: the disc's
radius plus the robot radius (plus any clearance margin), so the robot is a point here.

JAX versions act on one point / segment (vmap them); the NumPy versions (float64) batch over
segments and are what the planner's final feasibility verdict uses.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array


def segment_clearance(a: Array, b: Array, centers: Array, inflated: Array, mask: Array) -> Array:
    """min over real discs of |closest point of [a, b] to c| - R; a, b (2,), centers (D, 2) -> ()."""
    direction = b - a
    length2 = jnp.sum(direction * direction)
    t = jnp.clip(jnp.sum((centers - a) * direction, axis=-1) / jnp.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    closest = a + t[:, None] * direction
    distance = jnp.sqrt(jnp.sum((centers - closest) ** 2, axis=-1))
    return jnp.min(jnp.where(mask, distance - inflated, jnp.inf))


def in_workspace(point: Array, lower: Array, upper: Array) -> Array:
    return jnp.all((point >= lower) & (point <= upper))


def segment_free(a: Array, b: Array, centers: Array, inflated: Array, mask: Array) -> Array:
    """True when the segment [a, b] stays at least the inflated radius from every real disc."""
    return segment_clearance(a, b, centers, inflated, mask) >= 0


def segments_clearance_np(
    starts: np.ndarray, ends: np.ndarray, centers: np.ndarray, inflated: np.ndarray
) -> np.ndarray:
    """NumPy float64: clearance (S,) of segments starts[s] -> ends[s] ((S, 2) each) to discs (D, 2)."""
    starts = np.asarray(starts, np.float64)[:, None, :]
    direction = np.asarray(ends, np.float64)[:, None, :] - starts
    centers = np.asarray(centers, np.float64)[None]
    length2 = np.sum(direction * direction, axis=-1)
    t = np.sum((centers - starts) * direction, axis=-1) / np.where(length2 > 0, length2, 1.0)
    closest = starts + np.clip(t, 0.0, 1.0)[..., None] * direction
    distance = np.linalg.norm(centers - closest, axis=-1) - np.asarray(inflated, np.float64)[None]
    if distance.shape[1] == 0:
        return np.full(distance.shape[0], np.inf)
    return distance.min(axis=1)


def path_clearance_np(path: np.ndarray, centers: np.ndarray, inflated: np.ndarray) -> np.ndarray:
    """Clearance (n - 1,) of each segment of ``path`` (n, 2); a single point is one zero-length segment."""
    path = np.asarray(path, np.float64)
    if path.shape[0] == 1:
        return segments_clearance_np(path, path, centers, inflated)
    return segments_clearance_np(path[:-1], path[1:], centers, inflated)


def points_clearance_np(points: np.ndarray, centers: np.ndarray, inflated: np.ndarray) -> np.ndarray:
    """Clearance (n,) of each point (n, 2) to the discs (a point is a zero-length segment)."""
    return segments_clearance_np(points, points, centers, inflated)
