"""Perception: what one robot sees at its turn of a control step.

Its point cloud is the static obstacles' sampled points followed by the sampled spheres (radius
``robot_radius``) of the other robots still present, at the positions it sees them at (fresh or
one move late, :func:`lpjax.rollout.view_positions`). From it :func:`perceive` gives the barrier
h(q) = min_p |q - p|^2 - delta^2 at the robot's position -- with derivatives from the nearest point
(``fidelity.derivatives=analytic``) or from the released code's 216-offset quadratic fit
(``quadratic_fit``) -- and the clearance to the static obstacles alone.

The cloud is never built on the fast paths: ``sim.nearest=matmul`` searches the shared static table
and the robot-sphere pattern directly (:mod:`lpjax.nearest`, :mod:`lpjax.fit_samples`), with the
same slot, distance and point as a search of the built cloud (``sim.nearest=direct``).

A sensor model plugs in here: the CBF controllers consume :class:`Perception` and never see how it
was made.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax import barrier as barrier_lib
from lpjax import fit_samples as fit_lib
from lpjax import metrics as metrics_lib
from lpjax import nearest as nearest_lib
from lpjax.barrier import BarrierInfo
from lpjax.cloud import PointCloud
from lpjax.scenario import Scenario


class Perception(NamedTuple):
    """What robot i perceives at its position q: ``barrier`` (h [m^2], its gradient and Hessian, the
    nearest point) and ``static_clearance`` [m], the distance from q to the nearest static point
    (:data:`lpjax.metrics.NO_DISTANCE` without static obstacles)."""

    barrier: BarrierInfo
    static_clearance: Array


def perceived_cloud(robot: Array, positions: Array, present: Array, scenario: Scenario, robot_radius: Array) -> PointCloud:
    """Robot ``robot``'s cloud: the static points, then each other present robot's sampled sphere."""
    num_robots = positions.shape[0]
    sphere = positions[:, None, :] + robot_radius * scenario.robot_sphere_unit[None]
    others = present & (jnp.arange(num_robots) != robot)
    points_per_robot = scenario.robot_sphere_unit.shape[0]
    robot_mask = jnp.repeat(others, points_per_robot, total_repeat_length=num_robots * points_per_robot)
    return PointCloud(
        jnp.concatenate([scenario.static_cloud.points, sphere.reshape(-1, 3)], axis=0),
        jnp.concatenate([scenario.static_cloud.mask, robot_mask], axis=0),
    )


def other_robots(robot: Array, positions: Array, present: Array) -> tuple[Array, Array]:
    """Where the robots other than ``robot`` are (k - 1, 3) and whether each is present (k - 1,), in
    index order: the spheres robot ``robot`` perceives, without its own (always masked) one, so the
    searches screen one sphere fewer. (k = 1: the robot's own sphere, masked, keeps shapes non-empty.)"""
    num_robots = positions.shape[0]
    if num_robots == 1:
        return positions, jnp.zeros((1,), bool)
    index = jnp.arange(num_robots - 1)
    index = index + (index >= robot)
    return positions[index], present[index]


def perceived_nearest(robot: Array, query: Array, positions: Array, present: Array, scenario: Scenario,
                      robot_radius: Array, search: str = "matmul") -> tuple[Array, Array, Array]:
    """Nearest point (3,) of robot ``robot``'s :func:`perceived_cloud`, its squared distance, and the
    squared distance to the nearest static point: the slot a search of the built cloud picks (XLA may
    contract c + r u into an FMA in one program and not the other, so bits can differ in the last place).

    ``search`` (static, :data:`lpjax.nearest.SEARCHES`): ``"matmul"`` screens the shared static
    table and robot-sphere pattern with one matrix product per batch (:mod:`lpjax.nearest`).
    ``query`` (3,): the robot's own position; ``positions`` (k, 3): where it sees the robots.
    """
    if scenario.static_sphere_centers is not None:  # spheres of one radius: screen only the near ones
        static = nearest_lib.nearest_on_static_spheres(
            query, scenario.static_cloud.points, scenario.static_cloud.mask, scenario.static_sphere_centers,
            scenario.static_sphere_radius, scenario.robot_sphere_unit, search)
    else:
        static = nearest_lib.nearest_in_cloud(query, scenario.static_cloud.points, scenario.static_cloud.mask, search)
    other_positions, others = other_robots(robot, positions, present)
    robots = nearest_lib.nearest_on_spheres(query, scenario.robot_sphere_unit, other_positions, robot_radius, others,
                                            search)
    # the cloud lists the static points first: a tie goes to the static point
    use_robot = robots.squared_distance < static.squared_distance
    point = jnp.where(use_robot, robots.point, static.point)
    empty = ~(jnp.any(scenario.static_cloud.mask) | jnp.any(others))
    point = jnp.where(empty, query, point)
    d2 = jnp.where(use_robot, robots.squared_distance, static.squared_distance)
    return point, d2, static.squared_distance


def perceive(robot: Array, position: Array, view_positions: Array, present: Array, scenario: Scenario,
             delta: Array, robot_radius: Array, derivatives: str = "analytic", hessian: str = "plane",
             search: str = "matmul") -> Perception:
    """Robot ``robot``'s :class:`Perception` at ``position`` (3,) [m], seeing the other robots at
    ``view_positions`` (k, 3) where ``present`` (k,).

    ``derivatives`` (static): ``"analytic"`` (grad h = 2 (q - p*), Hessian per ``hessian``) or
    ``"quadratic_fit"`` (the 216-offset fit, each offset with its own nearest point); ``search``
    (static, :data:`lpjax.nearest.SEARCHES`): ``"matmul"`` (screened and pruned, the same results) or
    ``"direct"`` (the built cloud searched).
    """
    static_count = scenario.static_cloud.points.shape[0]
    if derivatives == "analytic":
        if search == "direct":
            cloud = perceived_cloud(robot, view_positions, present, scenario, robot_radius)
            # one distance pass serves the barrier and the static clearance (static points come first)
            d2 = barrier_lib.squared_distances(position, cloud)
            point, nearest_d2 = barrier_lib.nearest_point(position, cloud, d2)
            static_d2 = jnp.min(d2[:static_count])
        else:  # the same nearest point, searched in the shared tables without building the cloud
            point, nearest_d2, static_d2 = perceived_nearest(robot, position, view_positions, present, scenario,
                                                             robot_radius, search)
        barrier = barrier_lib.barrier_from_nearest(position, point, nearest_d2, delta, hessian)
        static_clearance = jnp.sqrt(static_d2)
    elif search == "direct":
        cloud = perceived_cloud(robot, view_positions, present, scenario, robot_radius)
        d2 = barrier_lib.squared_distances(position, cloud)
        barrier = barrier_lib.barrier_quadratic_fit(position, cloud, delta, d2)
        static_clearance = jnp.sqrt(jnp.min(d2[:static_count]))
    else:  # the same samples, from the shared tables, pruned around the nearest point (lpjax.fit_samples)
        point, nearest_d2, static_d2 = perceived_nearest(robot, position, view_positions, present, scenario,
                                                         robot_radius, search)
        other_positions, others = other_robots(robot, view_positions, present)
        minima = fit_lib.fit_minima(position, point, scenario.static_cloud.points, scenario.static_cloud.mask,
                                    scenario.robot_sphere_unit, other_positions, robot_radius, others,
                                    cover_cos=scenario.robot_sphere_cover_cos,
                                    static_sphere_centers=scenario.static_sphere_centers,
                                    static_sphere_radius=scenario.static_sphere_radius)
        barrier = barrier_lib.barrier_from_fit_samples(point, nearest_d2, delta, minima - delta**2)
        static_clearance = jnp.sqrt(static_d2)
    # no static obstacles: no clearance to report (not the empty cloud's placeholder distance)
    static_clearance = jnp.where(jnp.any(scenario.static_cloud.mask), static_clearance,
                                 jnp.asarray(metrics_lib.NO_DISTANCE, static_clearance.dtype))
    return Perception(barrier, static_clearance)
