"""Perception: what one robot sees at its turn of a control step.

Its point cloud is the static obstacles' sampled points followed by the sampled spheres (radius
``robot_radius``) of the other robots still present, at the positions it sees them at (fresh or
one move late, :func:`lpjax.sim.rollout.view_positions`). From it :func:`perceive` gives the barrier
h(q) = min_p |q - p|^2 - delta^2 at the robot's position -- with derivatives from the nearest point
(``fidelity.derivatives=analytic``) or from the released code's 216-offset quadratic fit
(``quadratic_fit``) -- and the clearance to the static obstacles alone.

The cloud is never built on the fast paths: ``sim.nearest=matmul`` searches the shared static table
and the robot-sphere pattern directly (:mod:`lpjax.sensing.nearest`, :mod:`lpjax.barriers.fit_samples`), with the
same slot, distance and point as a search of the built cloud (``sim.nearest=direct``).

``cbf.barrier`` chooses what the CBF constraint is built from (:mod:`lpjax.barriers.composite`): the
nearest point (the paper's), the composite soft-min over the cloud, or one row per nearest obstacle;
with ``cbf.neighbor_motion=velocity`` the rows name each point's owner so the command can use the other
robots' velocities.

A sensor model plugs in here (:mod:`lpjax.sensing.sensors`, ``sensor=``): :func:`sense_and_perceive` runs
the configured one -- the exact sampled spheres above (with the other robots where they were
``sensor.delay`` steps ago), or a ray sensor's cloud searched directly (:mod:`lpjax.barriers.sensed`).
The CBF controllers consume :class:`Perception` and never see how it was made; the metrics keep
measuring the true scene (``scored_value``, ``static_clearance``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.barriers import point_cloud as barrier_lib
from lpjax.barriers import composite as composite_lib
from lpjax.barriers import fit_samples as fit_lib
from lpjax.sensing import nearest as nearest_lib
from lpjax.barriers import sensed as sensed_lib
from lpjax.sensing import sensors as sensors_lib
from lpjax.barriers.point_cloud import BARRIERS, ROW_BARRIERS, BarrierInfo, BarrierRows
from lpjax.dynamics.geometry import NO_DISTANCE
from lpjax.sensing.cloud import PointCloud
from lpjax.scenarios.scene import Scenario


class Perception(NamedTuple):
    """What robot i perceives at its position q: ``barrier`` (h [m^2], its gradient and Hessian, the
    nearest point) and ``static_clearance`` [m], the distance from q to the nearest static point
    (:data:`lpjax.dynamics.geometry.NO_DISTANCE` without static obstacles); ``rows``: the
    :class:`~lpjax.barriers.point_cloud.BarrierRows` the CBF constraint is built from when it is not the nearest
    point's alone (``cbf.barrier`` softmin or multi, or ``cbf.neighbor_motion=velocity``), else None.
    ``barrier`` stays the nearest-point barrier whatever ``cbf.barrier`` is: the metrics (h < 0,
    clearances) measure the same geometry for every barrier. ``scored_value`` [m^2]: with a sensor
    other than the exact one seeing the present (``sensor=lidar|depth_camera``, or ``sensor.delay``),
    the h the exact sensor would give at the true positions, which the metrics count (None: it is
    ``barrier.value``); ``static_clearance`` is always the true scene's."""

    barrier: BarrierInfo
    static_clearance: Array
    rows: BarrierRows | None = None
    scored_value: Array | None = None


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
                      robot_radius: Array, search: str = "matmul", with_owner: bool = False):
    """Nearest point (3,) of robot ``robot``'s :func:`perceived_cloud`, its squared distance, and the
    squared distance to the nearest static point: the slot a search of the built cloud picks (XLA may
    contract c + r u into an FMA in one program and not the other, so bits can differ in the last place).

    ``search`` (static, :data:`lpjax.sensing.nearest.SEARCHES`): ``"matmul"`` screens the shared static
    table and robot-sphere pattern with one matrix product per batch (:mod:`lpjax.sensing.nearest`).
    ``query`` (3,): the robot's own position; ``positions`` (k, 3): where it sees the robots.
    ``with_owner`` (static): also return whose point it is, () int32: the robot's index, or k for a
    static point (also for an empty cloud).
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
    if not with_owner:
        return point, d2, static.squared_distance
    num_robots = positions.shape[0]
    other = robots.index // scenario.robot_sphere_unit.shape[0]  # in other_robots' order
    robot_index = (other + (other >= robot)).astype(jnp.int32)
    owner = jnp.where(use_robot & ~empty, robot_index, jnp.int32(num_robots))
    return point, d2, static.squared_distance, owner


def _nearest_and_owner(robot, query, positions, present, scenario, robot_radius, search, want_owner: bool):
    """:func:`perceived_nearest`'s point, squared distance and static squared distance, and the point's
    owner where ``want_owner`` (static; else None)."""
    found = perceived_nearest(robot, query, positions, present, scenario, robot_radius, search, with_owner=want_owner)
    return (*found, None) if not want_owner else found


def _slot_owner(d2: Array, cloud: PointCloud, scenario: Scenario, num_robots: int) -> Array:
    """Whose point the nearest slot of the built cloud is (the slot :func:`lpjax.barriers.point_cloud.nearest_point`
    takes, ties to the lowest index): a robot's index, or ``num_robots`` for a static point or an empty cloud."""
    static_count = scenario.static_cloud.points.shape[0]
    slot = jnp.argmin(d2)
    robot_slot = (slot >= static_count) & jnp.any(cloud.mask)
    return jnp.where(robot_slot, (slot - static_count) // scenario.robot_sphere_unit.shape[0],
                     num_robots).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class PerceptionSettings:
    """How perception computes what a robot sees (static: each distinct value compiles its own program).

    ``derivatives``: ``"analytic"`` (grad h = 2 (q - p*), Hessian per ``hessian``) or
    ``"quadratic_fit"`` (the released code's 216-offset fit, each offset with its own nearest point);
    ``hessian`` (:data:`lpjax.barriers.point_cloud.HESSIANS`): the nearest-point rows' Hessian;
    ``search`` (:data:`lpjax.sensing.nearest.SEARCHES`, ``sim.nearest``): ``"matmul"`` (screened and
    pruned, the same results) or ``"direct"`` (the built cloud searched).

    The constraint's rows (``cbf.*``): ``barrier`` (:data:`lpjax.barriers.point_cloud.BARRIERS`):
    ``"nearest"`` (the paper's; no rows unless ``neighbor_motion="velocity"``, then one row that names
    the nearest point's owner), ``"softmin"`` (one composite row,
    :func:`lpjax.barriers.composite.softmin_rows`, its Hessian per ``softmin_hessian``; each point's
    own Hessian is the exact 2 I -- ``hessian`` is the nearest-point rows' choice, the soft-min carries
    its sliding itself) or ``"multi"`` (``multi_count`` rows, one per nearest obstacle,
    :func:`lpjax.barriers.composite.multi_rows`; with ``multi_order="urgency"`` the
    ``multi_count + MULTI_EXTRA_SPHERES`` nearest, for the command to rank by urgency,
    :func:`lpjax.barriers.point_cloud.most_urgent_rows`; ``sampling_margin`` its rows' delta,
    :func:`lpjax.barriers.composite.cover_delta`; ``robot_rows`` more rows for the other robots
    alone) or ``"body"`` (the same rows on the known spheres
    themselves, ``surface="body"``; the exact sensor only); softmin, multi and body need
    ``derivatives="analytic"``.
    """

    derivatives: str = "analytic"
    hessian: str = "plane"
    search: str = "matmul"
    barrier: str = "nearest"
    neighbor_motion: str = "none"
    multi_count: int = 2
    robot_rows: int = 0
    multi_order: str = "distance"
    sampling_margin: str = "none"
    softmin_hessian: str = "obstacle"

    def __post_init__(self):
        if self.barrier not in BARRIERS:
            raise ValueError(f"cbf.barrier: {self.barrier!r} is not one of {BARRIERS}")
        barrier_lib.check_barrier_derivatives(self.barrier, self.derivatives)

    @property
    def candidates(self) -> int:
        """How many rows ``barrier="multi"`` (or ``"body"``) builds: ``multi_count``, and the extra spheres the urgency
        ranking chooses among."""
        return self.multi_count + (composite_lib.MULTI_EXTRA_SPHERES if self.multi_order == "urgency" else 0)


#: The paper's perception: the nearest-point barrier with analytic derivatives, the screened search.
DEFAULT_SETTINGS = PerceptionSettings()


def _nearest_barrier(robot: Array, position: Array, view_positions: Array, present: Array, scenario: Scenario,
                     delta: Array, robot_radius: Array, settings: PerceptionSettings, want_owner: bool):
    """The nearest-point barrier (:class:`~lpjax.barriers.point_cloud.BarrierInfo`, its derivatives as
    ``settings`` says), the clearance to the static points [m] and, where ``want_owner`` (static), the
    nearest point's owner (else None)."""
    derivatives, search, hessian = settings.derivatives, settings.search, settings.hessian
    owner = None
    static_count = scenario.static_cloud.points.shape[0]
    if derivatives == "analytic":
        if search == "direct":
            cloud = perceived_cloud(robot, view_positions, present, scenario, robot_radius)
            # one distance pass serves the barrier and the static clearance (static points come first)
            d2 = barrier_lib.squared_distances(position, cloud)
            point, nearest_d2 = barrier_lib.nearest_point(position, cloud, d2)
            static_d2 = jnp.min(d2[:static_count])
            if want_owner:
                owner = _slot_owner(d2, cloud, scenario, view_positions.shape[0])
        else:  # the same nearest point, searched in the shared tables without building the cloud
            point, nearest_d2, static_d2, owner = _nearest_and_owner(robot, position, view_positions, present,
                                                                     scenario, robot_radius, search, want_owner)
        nearest_barrier = barrier_lib.barrier_from_nearest(position, point, nearest_d2, delta, hessian)
        static_clearance = jnp.sqrt(static_d2)
    elif search == "direct":
        cloud = perceived_cloud(robot, view_positions, present, scenario, robot_radius)
        d2 = barrier_lib.squared_distances(position, cloud)
        nearest_barrier = barrier_lib.barrier_quadratic_fit(position, cloud, delta, d2)
        static_clearance = jnp.sqrt(jnp.min(d2[:static_count]))
        if want_owner:
            owner = _slot_owner(d2, cloud, scenario, view_positions.shape[0])
    else:  # the same samples, from the shared tables, pruned around the nearest point (lpjax.barriers.fit_samples)
        point, nearest_d2, static_d2, owner = _nearest_and_owner(robot, position, view_positions, present, scenario,
                                                                 robot_radius, search, want_owner)
        other_positions, others = other_robots(robot, view_positions, present)
        minima = fit_lib.fit_minima(position, point, scenario.static_cloud.points, scenario.static_cloud.mask,
                                    scenario.robot_sphere_unit, other_positions, robot_radius, others,
                                    cover_cos=scenario.robot_sphere_cover_cos,
                                    static_sphere_centers=scenario.static_sphere_centers,
                                    static_sphere_radius=scenario.static_sphere_radius)
        nearest_barrier = barrier_lib.barrier_from_fit_samples(point, nearest_d2, delta, minima - delta**2)
        static_clearance = jnp.sqrt(static_d2)
    return nearest_barrier, static_clearance, owner


def perceive(robot: Array, position: Array, view_positions: Array, present: Array, scenario: Scenario,
             delta: Array, robot_radius: Array, settings: PerceptionSettings = DEFAULT_SETTINGS,
             softmin_kappa: Array | None = None) -> Perception:
    """Robot ``robot``'s :class:`Perception` at ``position`` (3,) [m], seeing the other robots at
    ``view_positions`` (k, 3) where ``present`` (k,), with safety distance ``delta`` [m] and robot
    radius ``robot_radius`` [m] (traced), computed as ``settings`` (static, :class:`PerceptionSettings`)
    says; ``softmin_kappa`` [1/m^2]: the soft-min barrier's sharpness (``settings.barrier="softmin"``).
    """
    barrier = settings.barrier
    # the nearest row names its point's owner only where the command uses the owners' velocities
    want_owner = barrier == "nearest" and settings.neighbor_motion != "none"
    nearest_barrier, static_clearance, owner = _nearest_barrier(robot, position, view_positions, present, scenario,
                                                                delta, robot_radius, settings, want_owner)
    # no static obstacles: no clearance to report (not the empty cloud's placeholder distance)
    static_clearance = jnp.where(jnp.any(scenario.static_cloud.mask), static_clearance,
                                 jnp.asarray(NO_DISTANCE, static_clearance.dtype))
    num_owners = view_positions.shape[0] + 1
    if barrier == "softmin":
        rows, _ = composite_lib.softmin_rows(robot, position, view_positions, present, scenario, delta, robot_radius,
                                             softmin_kappa, "point", curvature=settings.softmin_hessian)
    elif barrier in ROW_BARRIERS:  # one row per obstacle, on its samples (multi) or its body (body)
        rows = composite_lib.multi_rows(robot, position, view_positions, present, scenario, delta, robot_radius,
                                        settings.candidates, settings.hessian, settings.sampling_margin,
                                        surface="body" if barrier == "body" else "samples",
                                        robot_rows=settings.robot_rows)
    elif want_owner:
        rows = barrier_lib.rows_from_barriers(jax.tree.map(lambda x: x[None], nearest_barrier), owner[None], num_owners)
    else:
        rows = None
    return Perception(nearest_barrier, static_clearance, rows)


def perceive_sensed(robot: Array, position: Array, sensed: sensors_lib.SensedCloud, num_robots: int,
                    num_obstacles: int, delta: Array, settings: PerceptionSettings = DEFAULT_SETTINGS,
                    softmin_kappa: Array | None = None):
    """The barrier (:class:`~lpjax.barriers.point_cloud.BarrierInfo`) and the rows (or None) from a ray sensor's cloud
    ``sensed`` (:mod:`lpjax.barriers.sensed`), the choices as in :func:`perceive` but for
    ``settings.search`` (a ray sensor's cloud is searched directly) and ``settings.sampling_margin``
    (the cover margin is the sampled spheres'; refused with a ray sensor); ``num_obstacles``: the
    cloud's obstacle labels (k robots + S static spheres)."""
    d2 = barrier_lib.squared_distances(position, sensed_lib.as_cloud(sensed))
    info, slot = sensed_lib.nearest_barrier(position, sensed, delta, settings.derivatives, settings.hessian, d2)
    if settings.barrier == "softmin":
        rows = sensed_lib.softmin_rows(position, sensed, d2, num_robots, num_obstacles, delta, softmin_kappa,
                                       settings.softmin_hessian)
    elif settings.barrier == "multi":
        rows = sensed_lib.multi_rows(position, sensed, d2, num_robots, num_obstacles, delta, settings.candidates,
                                     settings.hessian)
    elif settings.neighbor_motion != "none":
        rows = sensed_lib.nearest_rows(info, sensed_lib.slot_owner(sensed, slot, num_robots), num_robots)
    else:
        rows = None
    return info, rows


class Sensing(NamedTuple):
    """What the sensor needs at a robot's turn beyond :func:`perceive`'s arguments: ``delayed`` (k, 3)
    [m], where the robots were ``sensor.delay`` steps ago (None: no delay); ``key``, the reading's
    random key (:func:`lpjax.sensing.sensors.sensor_key`; None for the exact sensor); the robot's ``velocity``
    (3,) and ``goal`` (3,) (the depth camera's axis)."""

    delayed: Array | None
    key: Array | None
    velocity: Array
    goal: Array


def sense_and_perceive(sensor: sensors_lib.SensorConfig, sensor_params: sensors_lib.SensorParams,
                       sensing: Sensing | None, robot: Array, position: Array, view_positions: Array,
                       present: Array, scenario: Scenario, delta: Array, robot_radius: Array,
                       settings: PerceptionSettings = DEFAULT_SETTINGS,
                       softmin_kappa: Array | None = None) -> Perception:
    """Robot ``robot``'s :class:`Perception` through the configured sensor (:mod:`lpjax.sensing.sensors`),
    the other arguments as in :func:`perceive`.

    ``view_positions`` (k, 3): where the robot would see the others with a perfect, instant sensor (the
    true scene the metrics score). The exact sensor without a delay is :func:`perceive` itself (the
    paper's, every fast path kept); with ``sensor.delay`` it is :func:`perceive` on the delayed
    positions, scored at the true ones. A ray sensor casts from ``position`` against the static spheres
    (``scenario.sensor_spheres``) and the other robots (delayed if so configured); its cloud is searched
    directly (:func:`perceive_sensed`), and the true h and static clearance come from the exact
    sensor's search (``settings.search``, the metrics' geometry)."""
    delayed = view_positions if sensing is None or sensing.delayed is None else sensing.delayed
    search = settings.search
    if not sensor.casts_rays:
        seen = perceive(robot, position, delayed, present, scenario, delta, robot_radius, settings, softmin_kappa)
        if sensing is None or sensing.delayed is None:
            return seen
        _, true_d2, _ = perceived_nearest(robot, position, view_positions, present, scenario, robot_radius, search)
        return seen._replace(scored_value=true_d2 - delta**2)
    centers, radii = scenario.sensor_spheres
    sensed = sensors_lib.sense(sensor, robot, position, sensing.velocity, sensing.goal, delayed, present, centers,
                               radii, robot_radius, sensor_params, sensing.key)
    info, rows = perceive_sensed(robot, position, sensed, view_positions.shape[0],
                                 view_positions.shape[0] + radii.shape[0], delta, settings, softmin_kappa)
    # the true scene, for the metrics: the exact sensor's nearest point and static clearance
    _, true_d2, static_d2 = perceived_nearest(robot, position, view_positions, present, scenario, robot_radius,
                                              search)
    static_clearance = jnp.where(jnp.any(scenario.static_cloud.mask), jnp.sqrt(static_d2),
                                 jnp.asarray(NO_DISTANCE, static_d2.dtype))
    return Perception(info, static_clearance, rows, true_d2 - delta**2)
