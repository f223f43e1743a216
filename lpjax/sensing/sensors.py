"""Sensor models: how a robot's point cloud is made (``sensor=exact|lidar|depth_camera``).

``exact`` is the released code's: every sphere (static, and each other robot's of
``sensor.robot_radius``) sampled on the shared grid, seen through walls (:mod:`lpjax.sensing.cloud`; the
fast nearest-point paths never build that cloud). The other two cast rays from the robot's
position against the same spheres (:mod:`lpjax.sensing.raycast`), one cloud slot per ray:

- ``lidar``: a spinning scanner, ``sensor.horizontal_beams`` azimuths times ``sensor.channels``
  elevations spread over ``sensor.vertical_fov`` [deg], yaw fixed to the world's x axis; what it
  measures is the range along the beam.
- ``depth_camera``: a pinhole camera of ``sensor.width`` x ``sensor.height`` square pixels and a
  horizontal field of view ``sensor.fov`` [deg], looking along the robot's velocity, or toward its
  goal while its speed is below :data:`STILL_SPEED` (at rest, at the start); level (its right axis
  horizontal). What it measures is the depth along the optical axis.

Imperfections, on the ray sensors (each ray independently, :func:`sense`): a return exists only
for a hit whose true range (depth) is at most ``sensor.range`` [m]; it is dropped with probability
``sensor.dropout``; its range (depth) gets N(0, ``sensor.noise``^2) [m] added, the point moving
along its ray (a return pushed to range <= 0 is lost). And on every sensor, ``sensor.delay``
(static, whole control steps): the other robots are seen where they were at the start of the
control step ``delay`` steps before the current one (the run's start before that); the static
obstacles are where they are. Noise, dropout and range are dynamic (:class:`SensorParams`): a sweep
over them shares one compile.

Randomness: robot i at step s of the run of seed ``seed`` draws from :func:`sensor_key` (seed, s,
i), so a run's draws depend only on its own seed, never on the batch it is in.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.config.choices import SENSORS  # noqa: F401 (sensor.model's choices, declared there)
from lpjax.sensing import raycast


#: [m/s] below this speed the depth camera looks toward the goal instead of along the velocity.
STILL_SPEED = 1e-3

#: Folded into the run's seed before the step and the robot, so the sensor's stream is not the
#: start jitter's (:func:`lpjax.scenarios.scene.initial_positions` uses the seed's own key).
SENSOR_STREAM = 0x5E2505


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Static sensor settings (``sensor.*``; each distinct value compiles its own program).

    model: one of :data:`SENSORS`; horizontal_beams, channels, vertical_fov [deg]: the lidar's;
    width, height [pixels], fov [deg, horizontal]: the depth camera's; delay: whole control steps.
    """

    model: str = "exact"
    horizontal_beams: int = 360
    channels: int = 1
    vertical_fov: float = 30.0
    width: int = 64
    height: int = 16
    fov: float = 90.0
    delay: int = 0

    def __post_init__(self):
        if self.model not in SENSORS:
            raise ValueError(f"sensor.model: {self.model!r} is not one of {SENSORS}")
        if self.delay < 0:
            raise ValueError(f"sensor.delay: {self.delay!r} is not >= 0")

    @property
    def casts_rays(self) -> bool:
        return self.model != "exact"

    @property
    def slots(self) -> int:
        """Cloud slots (rays) of a ray sensor."""
        if self.model == "lidar":
            return self.horizontal_beams * self.channels
        return self.width * self.height


class SensorParams(NamedTuple):
    """Dynamic sensor parameters (``sensor.*``'s dynamic keys, each leaf the key's name): robot_radius [m]
    (the sphere by which robots see each other, and the body in the obstacle-contact test; every sensor),
    range [m] (longest range / depth returned; ``inf``: unlimited), noise [m] (std of the range / depth
    error), dropout (probability a return is lost); the last three the ray sensors'."""

    robot_radius: Array
    range: Array
    noise: Array
    dropout: Array


class SensedCloud(NamedTuple):
    """A ray sensor's cloud: points (R, 3) [m], mask (R,) bool (a return), obstacle (R,) int32: what
    each point lies on -- robot j (0 <= j < k), static sphere s (k + s), or -1 (no return)."""

    points: Array
    mask: Array
    obstacle: Array


class SensorCarry(NamedTuple):
    """The run's sensor state: seed () uint32 (the run's own), history (delay, k, 3) [m]: the robots'
    step-start positions of the last ``delay`` steps, oldest first ((0, k, 3) without a delay)."""

    seed: Array
    history: Array


def needs_carry(config: SensorConfig) -> bool:
    """Whether the rollout keeps a :class:`SensorCarry` (a delay or random draws)."""
    return config.casts_rays or config.delay > 0


def initial_carry(positions: Array, seed, config: SensorConfig) -> SensorCarry:
    """Start of a run at ``positions`` (k, 3): the history filled with them."""
    history = jnp.broadcast_to(positions, (config.delay,) + positions.shape)
    return SensorCarry(jnp.asarray(seed, jnp.uint32), history)


def delayed_positions(carry: SensorCarry) -> Array:
    """Where the robots were ``delay`` steps ago (k, 3): the history's oldest entry."""
    return carry.history[0]


def advance_carry(carry: SensorCarry, step_start_positions: Array) -> SensorCarry:
    """The history after a step that started at ``step_start_positions`` (k, 3)."""
    if carry.history.shape[0] == 0:
        return carry
    return carry._replace(history=jnp.concatenate([carry.history[1:], step_start_positions[None]], axis=0))


def sensor_key(seed: Array, step: Array, robot: Array) -> Array:
    """The key of robot ``robot``'s reading at control step ``step`` of the run of seed ``seed``."""
    key = jax.random.fold_in(jax.random.key(seed), SENSOR_STREAM)
    return jax.random.fold_in(jax.random.fold_in(key, step), robot)


def scene_spheres(robot: Array, positions: Array, present: Array, static_centers: Array, static_radii: Array,
                  robot_radius: Array) -> tuple[Array, Array, Array]:
    """The spheres robot ``robot`` can see: centres (k + S, 3), radii (k + S,), mask (k + S,) -- the k
    robots at ``positions`` (radius ``robot_radius``; itself and the arrived ones masked), then the S
    static spheres."""
    k = positions.shape[0]
    others = present & (jnp.arange(k) != robot)
    centers = jnp.concatenate([positions, static_centers], axis=0)
    radii = jnp.concatenate([jnp.broadcast_to(robot_radius, (k,)).astype(positions.dtype), static_radii])
    mask = jnp.concatenate([others, jnp.ones(static_radii.shape, bool)])
    return centers, radii, mask


def view_direction(velocity: Array, position: Array, goal: Array) -> Array:
    """The depth camera's axis (3,): along ``velocity`` when faster than :data:`STILL_SPEED`, else
    toward ``goal`` (at the goal: e_x)."""
    speed = jnp.linalg.norm(velocity)
    to_goal = goal - position
    fallback = jnp.where(jnp.linalg.norm(to_goal) > 0, to_goal, jnp.asarray([1.0, 0.0, 0.0], position.dtype))
    return jnp.where(speed > STILL_SPEED, velocity, fallback)


def rays(config: SensorConfig, velocity: Array, position: Array, goal: Array, dtype) -> tuple[Array, Array]:
    """The sensor's unit ray directions (R, 3) and the factor (R,) from a ray's distance to what the
    sensor measures (1 for the lidar's range; the cosine to the axis for the camera's depth)."""
    if config.model == "lidar":
        directions = jnp.asarray(raycast.lidar_directions(config.horizontal_beams, config.channels,
                                                          math.radians(config.vertical_fov)), dtype)
        return directions, jnp.ones(directions.shape[:1], dtype)
    if config.model == "depth_camera":
        pixels = jnp.asarray(raycast.camera_pixels(config.width, config.height, math.radians(config.fov)), dtype)
        return raycast.camera_directions(view_direction(velocity, position, goal), pixels)
    raise ValueError(f"sensor.model={config.model}: casts no rays")


def sense(config: SensorConfig, robot: Array, position: Array, velocity: Array, goal: Array, positions: Array,
          present: Array, static_centers: Array, static_radii: Array, robot_radius: Array, params: SensorParams,
          key: Array) -> SensedCloud:
    """Robot ``robot``'s reading from ``position`` (3,) [m] (moving at ``velocity``, bound for ``goal``),
    the robots at ``positions`` (k, 3) where ``present`` (k,), the static spheres ``static_centers``
    (S, 3), ``static_radii`` (S,): one slot per ray (:class:`SensedCloud`)."""
    dtype = position.dtype
    directions, scale = rays(config, velocity, position, goal, dtype)
    centers, radii, mask = scene_spheres(robot, positions, present, static_centers, static_radii, robot_radius)
    hits = raycast.first_hits(position, directions, centers, radii, mask)
    measured = hits.distance * scale  # range or depth; inf: no hit
    noise_key, dropout_key = jax.random.split(key)
    noisy = measured + params.noise * jax.random.normal(noise_key, measured.shape, dtype)
    kept = jax.random.uniform(dropout_key, measured.shape, dtype) >= params.dropout
    valid = jnp.isfinite(hits.distance) & (measured <= params.range) & kept & (noisy > 0)
    along = jnp.where(valid, noisy / scale, 0.0)
    points = position[None, :] + along[:, None] * directions
    return SensedCloud(points, valid, jnp.where(valid, hits.sphere, jnp.int32(-1)))


def owners(obstacle: Array, num_robots: int) -> Array:
    """:class:`lpjax.barriers.point_cloud.BarrierRows`' owner of each point: the robot's index, or ``num_robots``
    for a static sphere (and for no return)."""
    return jnp.where((obstacle >= 0) & (obstacle < num_robots), obstacle, num_robots).astype(jnp.int32)
