"""Ray casting against spheres: the geometry of the lidar and depth-camera sensors.

A ray is o + t u (origin o (3,) [m], unit direction u (3,), t >= 0 [m]). Against a sphere of
centre c and radius r, |o + t u - c|^2 = r^2 is the quadratic t^2 - 2 b t + e = 0 with
b = u . (c - o), e = |c - o|^2 - r^2, so t = b -+ sqrt(b^2 - e) when b^2 >= e. The first surface a
ray meets is the smallest non-negative root over all spheres: the near root b - sqrt(.), or, when
the origin is inside the sphere (e < 0), the far one (from inside, a sensor sees the sphere's inner
wall). Occlusion is exactly this minimum: a sphere behind another along a beam is never the beam's
hit.

Shapes are fixed: R rays against S spheres is one (R, S) table; a sphere may be masked out (an
arrived robot, the sensing robot's own body), a ray may hit nothing (range ``inf``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array


class Hits(NamedTuple):
    """First hits of R rays: distance (R,) [m] along the ray (``inf``: no hit), sphere (R,) int32:
    the index of the sphere hit (-1: none)."""

    distance: Array
    sphere: Array


def first_hits(origin: Array, directions: Array, centers: Array, radii: Array, sphere_mask: Array) -> Hits:
    """Nearest non-negative intersection of each ray o + t u with the unmasked spheres.

    origin (3,) [m]; directions (R, 3), unit length; centers (S, 3) [m]; radii (S,) [m];
    sphere_mask (S,) bool. Ties go to the lowest sphere index.
    """
    offset = centers - origin  # (S, 3): c - o
    b = directions @ offset.T  # (R, S): u . (c - o)
    e = jnp.sum(offset * offset, axis=-1) - radii * radii  # (S,): |c - o|^2 - r^2
    disc = b * b - e[None, :]
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    near, far = b - root, b + root
    # inside a sphere (e < 0) the near root is negative and the far one the inner wall
    t = jnp.where(near >= 0.0, near, far)
    hit = (disc >= 0.0) & (t >= 0.0) & sphere_mask[None, :]
    t = jnp.where(hit, t, jnp.inf)
    sphere = jnp.argmin(t, axis=1).astype(jnp.int32)
    distance = jnp.min(t, axis=1)
    return Hits(distance, jnp.where(jnp.isfinite(distance), sphere, jnp.int32(-1)))


def lidar_directions(horizontal: int, channels: int, vertical_fov: float) -> np.ndarray:
    """Unit beam directions (channels * horizontal, 3) of a spinning scanner, float64, world frame
    (the scanner's yaw is fixed to the world's x axis).

    Azimuths 2 pi j / horizontal, j = 0..horizontal-1; elevations evenly spaced over
    [-vertical_fov / 2, vertical_fov / 2] [rad] (one channel: the horizontal plane, elevation 0).
    Channel-major: beam c * horizontal + j.
    """
    azimuth = 2.0 * np.pi * np.arange(horizontal) / horizontal
    elevation = np.zeros(1) if channels == 1 else np.linspace(-0.5 * vertical_fov, 0.5 * vertical_fov, channels)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)


def camera_pixels(width: int, height: int, horizontal_fov: float) -> np.ndarray:
    """Normalised image-plane coordinates (height * width, 2) of a pinhole camera's pixel centres,
    float64: (x, y) with x = tan(angle right of the axis), y = tan(angle above it); square pixels, so
    the vertical field of view is 2 atan(tan(horizontal_fov / 2) height / width). Row-major from the top.
    """
    half = np.tan(0.5 * horizontal_fov)
    x = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * half
    y = -(2.0 * (np.arange(height) + 0.5) / height - 1.0) * half * height / width
    yy, xx = np.meshgrid(y, x, indexing="ij")
    return np.stack([xx, yy], axis=-1).reshape(-1, 2)


def camera_frame(forward: Array) -> tuple[Array, Array, Array]:
    """Unit forward, right and up axes (each (3,)) of a camera looking along ``forward`` (3,), any
    length > 0, level: right is horizontal (forward x e_z); looking straight up or down, right is e_x."""
    f = forward / jnp.linalg.norm(forward)
    right = jnp.cross(f, jnp.asarray([0.0, 0.0, 1.0], f.dtype))
    norm = jnp.linalg.norm(right)
    level = norm > 1e-6
    right = jnp.where(level, right / jnp.where(level, norm, 1.0), jnp.asarray([1.0, 0.0, 0.0], f.dtype))
    up = jnp.cross(right, f)
    return f, right, up


def camera_directions(forward: Array, pixels: Array) -> tuple[Array, Array]:
    """Unit ray directions (P, 3) through the pixels (P, 2) (:func:`camera_pixels`) of a camera
    looking along ``forward``, and each ray's cosine to the optical axis (P,) (depth = distance x cosine)."""
    f, right, up = camera_frame(forward)
    rays = f[None, :] + pixels[:, :1] * right[None, :] + pixels[:, 1:] * up[None, :]
    length = jnp.sqrt(1.0 + jnp.sum(pixels * pixels, axis=-1))
    return rays / length[:, None], 1.0 / length
