"""Scenarios as data: where robots start and go, the static obstacles, the constrained region.

A scenario is a YAML file in ``conf/scenario/`` (see ``doorway.yaml``); :func:`make_scenario`
turns it into a :class:`Scenario` pytree of arrays. Obstacles are spheres; robots perceive
them, and each other, only through the sensor's point cloud.

Monte-Carlo runs differ by a seeded jitter of the start positions (planar: x and y only);
:func:`initial_positions` gives run ``i`` of seed ``s`` the same jitter whatever the batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.sensing.cloud import (
    PointCloud, sphere_grid_size, sphere_surface_cloud, unit_sphere_grid, unit_sphere_grid_cover_cos,
)


class Scenario(NamedTuple):
    """Arrays of one scenario (shared by all its runs).

    starts, goals (k, 3) [m]; static_cloud: the sampled static obstacles (Ns points);
    robot_sphere_unit (M, 3): unit-sphere sample pattern of a robot's cloud, scaled by the robot
    radius; region_lower, region_upper (3,) [m]: the constrained region (an axis-aligned box,
    +-inf for an unbounded axis) where speed metrics are taken; method: the control method's own
    view of the scenario, from its ``Controller.scenario_setup`` hook (ORCA's polygons, the MPC's
    discs; ``()`` for a method that reads only the shared fields).
    """

    starts: Array
    goals: Array
    static_cloud: PointCloud
    robot_sphere_unit: Array
    region_lower: Array
    region_upper: Array
    method: Any = ()  # the method's pytree (lpjax.controllers.base.Controller.scenario_setup)
    static_sphere_centers: Any = None  # (S, 3): the static spheres when they share one radius (else None)
    static_sphere_radius: Any = None  # (): that radius; static_cloud is then sphere-major on robot_sphere_unit
    # (): lower bound of cos(angle) from any direction to its nearest robot_sphere_unit direction
    # (cloud.unit_sphere_grid_cover_cos; None: unknown, the pruned fit then does not use it)
    robot_sphere_cover_cos: Any = None
    # (centres (S, 3), radii (S,)) [m]: the static spheres themselves, for a ray sensor
    # (lpjax.sensing.sensors; sensor=lidar|depth_camera; else None)
    sensor_spheres: Any = None


def _as_points(value, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 1:
        array = array[None]
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        raise ValueError(f"{name}: shape {array.shape} is not (n, 2) or (n, 3)")
    if array.shape[1] == 2:
        array = np.concatenate([array, np.zeros((array.shape[0], 1))], axis=1)
    return array


def obstacle_spheres(obstacle_centers, obstacle_radii) -> tuple[np.ndarray, np.ndarray]:
    """The static spheres from plain lists: centres (M, 3) [m] (2-D points get z = 0) and radii (M,)."""
    centers = _as_points(obstacle_centers, "scenario.obstacles.centers") if len(obstacle_centers) else np.zeros((0, 3))
    return centers, np.broadcast_to(np.asarray(obstacle_radii, dtype=np.float64), (centers.shape[0],))


def make_scenario(
    starts,
    goals,
    obstacle_centers,
    obstacle_radii,
    region_lower=(-np.inf, -np.inf, -np.inf),
    region_upper=(np.inf, np.inf, np.inf),
    point_budget: int = 10_000,
    dtype=jnp.float32,
) -> Scenario:
    """Build a :class:`Scenario` from plain lists; points may be 2-D (z = 0 is added).

    Every sphere, static or another robot, gets the same sampling grid, sized as in the released
    code for the number of spheres one robot sees (the static ones plus the k - 1 other robots).
    """
    starts = _as_points(starts, "scenario.starts")
    goals = _as_points(goals, "scenario.goals")
    if starts.shape != goals.shape:
        raise ValueError(f"scenario.goals: shape {goals.shape} does not match scenario.starts {starts.shape}")
    centers, radii = obstacle_spheres(obstacle_centers, obstacle_radii)
    number_of_spheres = centers.shape[0] + starts.shape[0] - 1
    grid = sphere_grid_size(max(number_of_spheres, 1), point_budget)
    if centers.shape[0]:
        static_cloud = sphere_surface_cloud(jnp.asarray(centers, dtype), jnp.asarray(radii, dtype), grid)
    else:  # one masked slot keeps shapes non-empty
        static_cloud = PointCloud(jnp.zeros((1, 3), dtype), jnp.zeros((1,), bool))
    one_radius = bool(len(centers)) and bool(np.all(radii == radii[0]))
    return Scenario(
        starts=jnp.asarray(starts, dtype),
        goals=jnp.asarray(goals, dtype),
        static_cloud=static_cloud,
        robot_sphere_unit=jnp.asarray(unit_sphere_grid(grid), dtype),
        region_lower=jnp.asarray(region_lower, dtype),
        region_upper=jnp.asarray(region_upper, dtype),
        # one radius: the static cloud is c_s + r u on the shared pattern (nearest.nearest_on_static_spheres)
        static_sphere_centers=jnp.asarray(centers, dtype) if one_radius else None,
        static_sphere_radius=jnp.asarray(radii[0], dtype) if one_radius else None,
        robot_sphere_cover_cos=jnp.asarray(unit_sphere_grid_cover_cos(grid), dtype),
    )


def run_seed(base_seed: int, run_index: int) -> int:
    """The run's own seed (uint32): depends only on the sweep's seed and the run's index."""
    return int(np.random.SeedSequence([int(base_seed), int(run_index)]).generate_state(1)[0])


def initial_positions(starts: Array, seed: Array, noise: Array, nominal: Array) -> Array:
    """Start positions (k, 3) of one run: ``starts`` + N(0, noise^2) jitter in x, y (none if nominal)."""
    key = jax.random.key(seed)
    jitter = noise * jax.random.normal(key, starts.shape[:1] + (2,), starts.dtype)
    jitter = jnp.concatenate([jitter, jnp.zeros(starts.shape[:1] + (1,), starts.dtype)], axis=1)
    return starts + jnp.where(nominal, 0.0, jitter)
