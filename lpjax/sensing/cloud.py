"""Point clouds: fixed-size arrays of points with a validity mask, and sensor models.

A robot knows its obstacles only through a :class:`PointCloud`. Shapes are fixed so that
clouds batch and scan: unused slots are masked out (``mask == False``), never removed.

The first sensor model is the released code's: every obstacle (static sphere or another robot)
is a sphere surface sampled on a (theta, phi) grid with theta_j = phi_j = 2 pi j / G,
j = 0..G-1, p = c + r [sin theta cos phi, sin theta sin phi, cos theta] (theta spans the full
circle, so the sphere is covered twice), with G = int(sqrt(budget // number_of_spheres)) for a
point budget of 10,000 -- about 9,500 points for a robot that sees 7 spheres.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array


class PointCloud(NamedTuple):
    """points (N, 3) [m] and mask (N,) bool: which slots hold real points."""

    points: Array
    mask: Array


def sphere_grid_size(number_of_spheres: int, point_budget: int = 10_000) -> int:
    """Grid size G of the released code: ``int(sqrt(point_budget // number_of_spheres))``."""
    if number_of_spheres < 1:
        raise ValueError(f"number_of_spheres: {number_of_spheres} is not >= 1")
    return int(math.isqrt(point_budget // number_of_spheres))


def unit_sphere_grid(grid_size: int) -> np.ndarray:
    """The (theta, phi) grid on the unit sphere, shape (grid_size**2, 3), float64."""
    angles = 2 * np.pi * np.arange(grid_size) / grid_size
    theta, phi = np.meshgrid(angles, angles, indexing="ij")
    theta, phi = theta.ravel(), phi.ravel()
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def unit_sphere_grid_cover_cos(grid_size: int) -> float:
    """A lower bound of cos(angle) between any unit direction and the direction of the nearest
    point of :func:`unit_sphere_grid` (its float32 rounding included).

    Any direction (theta, phi), theta in [0, pi], lies within D/2 = pi/G of a grid theta (the grid
    covers [0, 2 pi): theta > pi is the double cover (2 pi - theta, phi + pi)) and within D/2 of a
    grid phi. By the spherical law of cosines, 1 - cos(angle) = (1 - cos dtheta) +
    sin(theta) sin(theta_a) (1 - cos dphi) <= 2 (1 - cos(D/2)), i.e. cos(angle) >= 2 cos(pi/G) - 1
    (about 0.12 rad for G = 37). The margin covers the float32 pattern's direction (< 1e-6 rad).
    G <= 2: -1 (no bound: the pattern may be a single point).
    """
    if grid_size < 1:
        raise ValueError(f"grid_size: {grid_size} is not >= 1")
    return float(max(-1.0, 2.0 * np.cos(np.pi / grid_size) - 1.0 - 1e-5))


#: Angular slack [rad] of :func:`unit_sphere_grid_window`: covers the float rounding of the
#: direction's angles, of the window's bounds and of the float pattern's directions (each < 1e-5).
GRID_WINDOW_SLACK = 1e-4


def unit_sphere_grid_window(direction: Array, half_angle: Array, grid_size: int, rows: int, columns: int):
    """Indices into :func:`unit_sphere_grid` of a window that holds every grid point within
    ``half_angle`` of ``direction``: (index (..., 2 rows columns) int32, fits (...) bool).

    direction (..., 3) (any length > 0), half_angle (...) [rad]. ``fits`` False: the cap touches a
    pole (or the direction is not finite), or needs more than ``rows`` polar rows or ``columns``
    azimuth columns; the indices are then some grid points. Why it holds: a direction at polar
    angle t and azimuth f is within a of (T, F) only if |t - T| <= a, and, when a < T < pi - a,
    |f - F| <= asin(sin a / sin T) (mod 2 pi; the azimuth half-width of a cap clear of the poles).
    Grid point (j, k), theta_j = j D, phi_k = k D (D = 2 pi / G), is at polar j D, azimuth k D for
    j D <= pi and, the double cover, at polar 2 pi - j D, azimuth k D + pi otherwise: so the first
    cover needs the rows j in [(T - a) / D, (T + a) / D], the second the rows G - j of those, each
    with the columns of its azimuths. Every angle is widened by ``GRID_WINDOW_SLACK``.
    """
    step = 2.0 * np.pi / grid_size
    alpha = half_angle + GRID_WINDOW_SLACK
    horizontal = jnp.sqrt(direction[..., 0] * direction[..., 0] + direction[..., 1] * direction[..., 1])
    polar = jnp.arctan2(horizontal, direction[..., 2])  # [0, pi]
    azimuth = jnp.arctan2(direction[..., 1], direction[..., 0])  # [-pi, pi]
    clear = ((polar - alpha > GRID_WINDOW_SLACK) & (polar + alpha < np.pi - GRID_WINDOW_SLACK)
             & (alpha < 0.5 * np.pi) & jnp.all(jnp.isfinite(direction), axis=-1) & jnp.isfinite(alpha))
    ratio = jnp.sin(jnp.where(clear, alpha, 0.0)) / jnp.where(clear, jnp.sin(polar), 1.0)
    width = jnp.arcsin(jnp.clip(ratio, 0.0, 1.0)) + GRID_WINDOW_SLACK
    # the first and last grid row (column) inside each widened interval, which holds the exact
    # interval whatever the rounding of its bounds (the slack is far above it)
    first_row = jnp.ceil((polar - alpha) / step)
    rows_fit = jnp.floor((polar + alpha) / step) - first_row < rows
    row = jnp.where(clear, first_row, 0.0).astype(jnp.int32)[..., None] + jnp.arange(rows)  # (..., rows)
    index, fits = [], clear & rows_fit
    for cover_rows, shift in ((row, 0.0), (grid_size - row, np.pi)):
        first_column = jnp.ceil((azimuth - shift - width) / step)
        fits = fits & (jnp.floor((azimuth - shift + width) / step) - first_column < columns)
        column = jnp.where(clear, first_column, 0.0).astype(jnp.int32)[..., None] + jnp.arange(columns)
        cell = (cover_rows % grid_size)[..., :, None] * grid_size + (column % grid_size)[..., None, :]
        index.append(cell.reshape(cell.shape[:-2] + (rows * columns,)))
    return jnp.concatenate(index, axis=-1).astype(jnp.int32), fits


def sphere_surface_points(centers: Array, radii: Array, grid_size: int) -> Array:
    """Sampled surfaces of spheres: centers (S, 3), radii (S,) -> points (S * grid_size**2, 3)."""
    centers = jnp.asarray(centers)
    unit = jnp.asarray(unit_sphere_grid(grid_size), centers.dtype)
    points = centers[:, None, :] + jnp.asarray(radii, centers.dtype)[:, None, None] * unit[None]
    return points.reshape(-1, 3)


def sphere_surface_cloud(centers: Array, radii: Array, grid_size: int, sphere_mask: Array | None = None) -> PointCloud:
    """:func:`sphere_surface_points` as a :class:`PointCloud`; ``sphere_mask`` (S,) drops whole spheres."""
    points = sphere_surface_points(centers, radii, grid_size)
    count = grid_size * grid_size
    if sphere_mask is None:
        mask = jnp.ones(points.shape[0], dtype=bool)
    else:
        mask = jnp.repeat(jnp.asarray(sphere_mask, bool), count, total_repeat_length=points.shape[0])
    return PointCloud(points, mask)


def concatenate(*clouds: PointCloud) -> PointCloud:
    """One cloud holding the points of several (order kept)."""
    return PointCloud(
        jnp.concatenate([c.points for c in clouds], axis=0), jnp.concatenate([c.mask for c in clouds], axis=0)
    )
