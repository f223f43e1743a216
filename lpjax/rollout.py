"""The multi-robot rollout: ``lax.scan`` over control steps of one run (batch it with vmap).

Each control step (period ``control_dt``, default 0.02 s):

1. liveness from the states at step start (pairs of robots still on their way): flagged pairs
   get their joint speed projected on the liveness set and each robot's reference speed scaled;
2. every robot still on its way, in the configured order, perceives its point cloud (static
   obstacles plus the sampled spheres of the other robots still present), computes its
   nominal force, the force-level CBF-QP and the force tracking, and integrates its plant for
   ``substeps`` RK4 sub-steps. ``order="sequential"`` (the paper's): robot i sees the robots
   before it at their new states; ``"simultaneous"``: all see the step-start states;
3. arrival (within ``arrival_radius`` of the goal: frozen and removed from the others' clouds),
   collision (centre distance below ``collision_distance``) and numerical faults are checked,
   and the metrics accumulated. A finished run is masked: its states no longer change.

Static configuration (:class:`SimConfig`, hashable) selects code paths and shapes; everything
in :class:`SimParams` is a traced array, so a sweep over it never recompiles.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax import barrier as barrier_lib
from lpjax import fit_samples as fit_lib
from lpjax import metrics as metrics_lib
from lpjax import nearest as nearest_lib
from lpjax.baselines import mpc_cbf as mpc_lib
from lpjax.baselines import orca as orca_lib
from lpjax.baselines.mpnet.reference import path_tracking_reference
from lpjax.cloud import PointCloud
from lpjax.liveness import (
    deadlock_flag,
    project_to_cone,
    project_to_liveness_set,
    speed_scale,
    velocity_state_perturbation,
)
from lpjax.nominal import NominalGains, goal_velocity_reference, nominal_force, rebuilt_cosine_reference
from lpjax.plant import PlantParams, QuadState, advance, rest_state
from lpjax.qp import solve_halfspace_qp
from lpjax.scenario import Scenario
from lpjax.tracking import TrackingGains, force_tracking

ORDERS = ("sequential", "simultaneous")
DERIVATIVES = ("analytic", "quadratic_fit")
REFERENCE_TRAJECTORIES = ("goal_velocity", "rebuilt_cosine")
PERTURBATIONS = ("speed_reference", "velocity_state")
YIELDING_ROBOTS = ("slower", "lower_index")
METHODS = ("livepoint", "orca", "mpc_cbf", "mpnet")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings: each distinct value compiles its own program."""

    num_robots: int
    steps: int = 400
    substeps: int = 20
    planar: bool = True
    order: str = "sequential"
    derivatives: str = "analytic"
    hessian: str = "plane"
    liveness: bool = True
    liveness_fold: bool = True
    liveness_approaching_only: bool = True
    normalize_y: bool = True
    record: bool = False
    reference_trajectory: str = "goal_velocity"
    stale_neighbors: bool = False
    perturbation: str = "speed_reference"
    yielding_robot: str = "slower"
    stop_at_collision: bool = True
    nearest: str = "matmul"
    early_exit: bool = True
    method: str = "livepoint"
    orca_max_neighbors: int = 10
    mpc: mpc_lib.MPCConfig = mpc_lib.MPCConfig()
    replayed_robot: int = -1

    def __post_init__(self):
        if self.order not in ORDERS:
            raise ValueError(f"sim.order: {self.order!r} is not one of {ORDERS}")
        if self.derivatives not in DERIVATIVES:
            raise ValueError(f"fidelity.derivatives: {self.derivatives!r} is not one of {DERIVATIVES}")
        if self.hessian not in barrier_lib.HESSIANS:
            raise ValueError(f"fidelity.hessian: {self.hessian!r} is not one of {barrier_lib.HESSIANS}")
        for key, value, allowed in (
            ("fidelity.reference_trajectory", self.reference_trajectory, REFERENCE_TRAJECTORIES),
            ("fidelity.perturbation", self.perturbation, PERTURBATIONS),
            ("fidelity.yielding_robot", self.yielding_robot, YIELDING_ROBOTS),
        ):
            if value not in allowed:
                raise ValueError(f"{key}: {value!r} is not one of {allowed}")
        if self.method not in METHODS:
            raise ValueError(f"controller.method: {self.method!r} is not one of {METHODS}")
        if self.nearest not in nearest_lib.SEARCHES:
            raise ValueError(f"sim.nearest: {self.nearest!r} is not one of {nearest_lib.SEARCHES}")
        if not -1 <= self.replayed_robot < self.num_robots:
            raise ValueError(f"controller.replayed_robot: {self.replayed_robot!r} is not -1 or a robot index "
                             f"in [0, {self.num_robots})")
        if self.replayed_robot >= 0 and self.method != "livepoint":
            raise ValueError(f"controller.replayed_robot: {self.replayed_robot!r} needs controller.method=livepoint")

    @property
    def replay_source(self) -> "SimConfig":
        """The run whose trajectory the replayed robot follows: the same run under LoL (LivePoint
        without liveness), simulated on after a collision, trajectories kept."""
        return dataclasses.replace(self, method="livepoint", liveness=False, replayed_robot=-1, record=True,
                                   stop_at_collision=False)


class SimParams(NamedTuple):
    """Dynamic parameters of one run (all traced arrays; a batch stacks them).

    delta [m]: CBF safety distance; alpha0 [1/s^2], alpha1 [1/s]: CBF gains; liveness_threshold
    [rad]; liveness_zeta: required speed ratio (>= 1); liveness_epsilon: the liveness function's
    epsilon; speed_floor [m/s]: below it a robot's speed is not scaled; preferred_speed [m/s] and
    taper_distance [m] of the goal-velocity reference; reference_end_time [s] and
    reference_horizon_divisor of the rebuilt cosine reference (Ts = (end - t) / divisor);
    control_dt [s]; arrival_radius, collision_distance, robot_radius [m]; contact_tolerance [m]: a
    contact counts as a collision only beyond it (centre distance < collision_distance - tolerance,
    obstacle clearance < robot_radius - tolerance); orca: RVO2's agent
    parameters (used by ``method="orca"``); mpc: the MPC-CBF's (``method="mpc_cbf"``);
    path_lookahead [m]: pure-pursuit lookahead along a planned path (``method="mpnet"``).
    """

    plant: PlantParams
    nominal_gains: NominalGains
    tracking_gains: TrackingGains
    delta: Array
    alpha0: Array
    alpha1: Array
    liveness_threshold: Array
    liveness_zeta: Array
    liveness_epsilon: Array
    speed_floor: Array
    preferred_speed: Array
    taper_distance: Array
    reference_end_time: Array
    reference_horizon_divisor: Array
    control_dt: Array
    arrival_radius: Array
    collision_distance: Array
    robot_radius: Array
    contact_tolerance: Array
    orca: orca_lib.ORCAParams
    mpc: mpc_lib.MPCParams
    path_lookahead: Array


class RobotDiagnostics(NamedTuple):
    """What one robot's controller saw this step: barrier value h [m^2], clearance to the static
    obstacles [m], whether the CBF constraint was active / feasible."""

    barrier_value: Array
    static_clearance: Array
    constraint_active: Array
    constraint_feasible: Array


class RolloutCarry(NamedTuple):
    states: QuadState  # leading axis k
    previous_positions: Array  # (k, 3): positions at the start of the previous step
    arrived: Array  # (k,) bool
    metrics: metrics_lib.RunMetrics
    step: Array
    warm_start: Array  # (k, N, 2): each robot's MPC warm start (N = 1 unless method="mpc_cbf")


class RunInputs(NamedTuple):
    """Per-run inputs computed before the rollout (a batch stacks them; see :func:`empty_inputs`).

    path_states (k, P, 3) [m], path_mask (k, P) bool, path_planned (k,) bool: each robot's planned
    path, padded (``method="mpnet"``; planned False: no path was found); replay_position,
    replay_velocity (T, k, 3): the recorded trajectory the replayed robot follows, state after each
    control step (``replayed_robot`` >= 0; filled in by :func:`rollout` from the LoL run).
    """

    path_states: Array
    path_mask: Array
    path_planned: Array
    replay_position: Array
    replay_velocity: Array


def empty_inputs(positions: Array) -> RunInputs:
    """Inputs of a run that needs none: one-state paths at the start, planned, no replay."""
    k = positions.shape[0]
    return RunInputs(positions[:, None, :], jnp.ones((k, 1), bool), jnp.ones((k,), bool),
                     jnp.zeros((1, k, 3), positions.dtype), jnp.zeros((1, k, 3), positions.dtype))


class LivenessDecision(NamedTuple):
    """The liveness step's outcome for one control step of one run (k robots).

    flagged (): any pair flagged; speed_factor (k,): factor on each robot's reference speed
    (``perturbation="speed_reference"``); yields (k,) bool: the robot yields in a flagged pair;
    partner (k,) int: the partner it yields to (the slowest such one), whose current speed the
    velocity-state perturbation reads.
    """

    flagged: Array
    speed_factor: Array
    yields: Array
    partner: Array


class StepRecord(NamedTuple):
    """Per-step output, kept only when ``SimConfig.record``: positions, velocities (k, 3),
    barrier values (k,), liveness flag (), arrived (k,), status ()."""

    position: Array
    velocity: Array
    barrier_value: Array
    liveness_flag: Array
    arrived: Array
    status: Array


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


def robot_command(
    robot: Array,
    state: QuadState,
    view_positions: Array,
    present: Array,
    speed_factor: Array,
    reference_time: Array,
    stale_start: Array,
    scenario: Scenario,
    params: SimParams,
    config: SimConfig,
    velocity_command: Array | None = None,
    force_command: Array | None = None,
    command_feasible: Array | bool = True,
):
    """Thrust, moment and diagnostics of robot ``robot`` in ``state``.

    ``method="livepoint"``: the nominal force filtered by the point-cloud CBF-QP; ``"orca"``: the
    force that tracks ``velocity_command`` (2,) (the robot's ORCA velocity) with the nominal
    velocity law, no CBF (the barrier is still evaluated, for the metrics); ``"mpc_cbf"`` and
    ``"mpnet"``: ``force_command`` (3,) [N] -- the MPC's (:func:`mpc_command`; ``command_feasible``
    False when its DCBF had to be relaxed), or the nominal LQR's toward the planned path.

    ``view_positions`` (k, 3): where it sees the other robots (their spheres enter its cloud);
    ``speed_factor``: the liveness factor on its reference speed; ``reference_time`` [s]: the
    shared clock at its turn and ``stale_start`` (3,): its position one step earlier (both only
    used by the rebuilt cosine reference).
    """
    # only LivePoint's CBF reads the derivatives; the other methods use h and the clearance for the
    # metrics, which are the nearest point's either way
    if config.derivatives == "analytic" or config.method != "livepoint":
        if config.nearest == "direct":
            cloud = perceived_cloud(robot, view_positions, present, scenario, params.robot_radius)
            # one distance pass serves the barrier and the static clearance (static points come first)
            d2 = barrier_lib.squared_distances(state.position, cloud)
            point, nearest_d2 = barrier_lib.nearest_point(state.position, cloud, d2)
            static_d2 = jnp.min(d2[: scenario.static_cloud.points.shape[0]])
        else:  # the same nearest point, searched in the shared tables without building the cloud
            point, nearest_d2, static_d2 = perceived_nearest(robot, state.position, view_positions, present,
                                                             scenario, params.robot_radius, config.nearest)
        barrier = barrier_lib.barrier_from_nearest(state.position, point, nearest_d2, params.delta, config.hessian)
        static_clearance = jnp.sqrt(static_d2)
    elif config.nearest == "direct":
        cloud = perceived_cloud(robot, view_positions, present, scenario, params.robot_radius)
        d2 = barrier_lib.squared_distances(state.position, cloud)
        barrier = barrier_lib.barrier_quadratic_fit(state.position, cloud, params.delta, d2)
        static_clearance = jnp.sqrt(jnp.min(d2[: scenario.static_cloud.points.shape[0]]))
    else:  # the same samples, from the shared tables, pruned around the nearest point (lpjax.fit_samples)
        point, nearest_d2, static_d2 = perceived_nearest(robot, state.position, view_positions, present, scenario,
                                                         params.robot_radius, config.nearest)
        other_positions, others = other_robots(robot, view_positions, present)
        minima = fit_lib.fit_minima(state.position, point, scenario.static_cloud.points, scenario.static_cloud.mask,
                                    scenario.robot_sphere_unit, other_positions, params.robot_radius, others,
                                    cover_cos=scenario.robot_sphere_cover_cos,
                                    static_sphere_centers=scenario.static_sphere_centers,
                                    static_sphere_radius=scenario.static_sphere_radius)
        barrier = barrier_lib.barrier_from_fit_samples(point, nearest_d2, params.delta, minima - params.delta**2)
        static_clearance = jnp.sqrt(static_d2)

    # no static obstacles: no clearance to report (not the empty cloud's placeholder distance)
    static_clearance = jnp.where(jnp.any(scenario.static_cloud.mask), static_clearance,
                                 jnp.asarray(metrics_lib.NO_DISTANCE, static_clearance.dtype))
    plant = params.plant
    if config.method == "orca":  # the ORCA velocity, tracked with the nominal velocity law; no CBF
        force = orca_lib.velocity_tracking_force(velocity_command, state.velocity, params.nominal_gains, plant.mass,
                                                 plant.gravity)
        active, feasible = jnp.asarray(False), jnp.asarray(True)
    elif config.method in ("mpc_cbf", "mpnet"):
        force, active, feasible = force_command, jnp.asarray(False), jnp.asarray(command_feasible)
    else:
        force_nominal = livepoint_nominal_force(robot, state, speed_factor, reference_time, stale_start, scenario,
                                                params, config)
        normal, offset = barrier_lib.force_cbf_constraint(
            barrier, state.velocity, plant.mass, plant.gravity, params.alpha0, params.alpha1
        )
        qp = solve_halfspace_qp(force_nominal, normal, offset)
        force, active, feasible = qp.solution, qp.active, qp.feasible
    thrust, moment = force_tracking(state, force, params.tracking_gains, plant.inertia, config.normalize_y)
    return thrust, moment, RobotDiagnostics(barrier.value, static_clearance, active, feasible)


def mpc_command(robot, state: QuadState, view_positions: Array, velocities: Array, present: Array,
                warm_start: Array, scenario: Scenario, params: SimParams, config: SimConfig):
    """MPC-CBF's force (3,) [N] for robot ``robot``, the next warm start (N, 2), and whether the
    DCBF held without relaxation. The other present robots are discs at ``view_positions``
    (k, 3), predicted at their ``velocities`` (k, 3); the static spheres are
    ``scenario.mpc_obstacles``."""
    others = present & (jnp.arange(config.num_robots) != robot)
    force, next_warm_start, solution = mpc_lib.mpc_force_command(
        state, scenario.goals[robot], view_positions, velocities, others, scenario.mpc_obstacles, params.mpc,
        config.mpc, warm_start, params.plant.mass, params.plant.gravity, params.control_dt)
    feasible = (solution.status != mpc_lib.CBF_RELAXED) & (solution.status != mpc_lib.FAILED)
    return force.astype(state.position.dtype), next_warm_start.astype(warm_start.dtype), feasible


def livepoint_nominal_force(robot, state: QuadState, speed_factor, reference_time, stale_start, scenario: Scenario,
                            params: SimParams, config: SimConfig) -> Array:
    """LivePoint's nominal force (3,) [N]: LQR tracking of the configured reference
    (``fidelity.reference_trajectory``), its speed scaled by the liveness factor."""
    goal = scenario.goals[robot]
    if config.reference_trajectory == "goal_velocity":
        reference_position = state.position
        reference_velocity = goal_velocity_reference(
            state.position, goal, params.preferred_speed * speed_factor, params.taper_distance
        )
        reference_acceleration = jnp.zeros_like(state.position)
    else:
        reference_position, reference_velocity, reference_acceleration = rebuilt_cosine_reference(
            reference_time, stale_start, goal, params.reference_end_time, params.reference_horizon_divisor
        )
        reference_velocity = speed_factor * reference_velocity
    return nominal_force(
        state.position,
        state.velocity,
        reference_position,
        reference_velocity,
        reference_acceleration,
        params.nominal_gains,
        params.plant.mass,
        params.plant.gravity,
    )


def liveness_decision(states: QuadState, moving: Array, params: SimParams, config: SimConfig) -> LivenessDecision:
    """The liveness step from the states at step start, for all pairs of moving robots.

    A flagged pair's joint speed is projected on the liveness set; which robot yields is
    ``config.yielding_robot``: ``"slower"`` (the nearest point of either cone; ties -> lower
    index) or ``"lower_index"`` (the released code: the lower index always yields). A robot in
    several flagged pairs takes the smallest factor (it yields to anyone it must yield to).
    """
    k = states.position.shape[0]
    relative_position = states.position[None, :, :] - states.position[:, None, :]  # [i, j] = p_j - p_i
    relative_velocity = states.velocity[None, :, :] - states.velocity[:, None, :]
    flag = jax.vmap(
        jax.vmap(
            lambda dp, dv: deadlock_flag(
                dp,
                dv,
                params.liveness_threshold,
                params.liveness_epsilon,
                config.liveness_fold,
                config.liveness_approaching_only,
            )
        )
    )(relative_position, relative_velocity)
    index = jnp.arange(k)
    pair = moving[:, None] & moving[None, :] & (index[:, None] != index[None, :])
    flag = flag & pair
    speed = jnp.linalg.norm(states.velocity, axis=-1)
    low = jnp.minimum(index[:, None], index[None, :])
    high = jnp.maximum(index[:, None], index[None, :])
    is_low = index[:, None] == low
    if config.yielding_robot == "slower":
        projection = project_to_liveness_set(speed[low], speed[high], params.liveness_zeta)
        new_low, new_high = projection.speeds[0], projection.speeds[1]
        low_yields = projection.yielding == 0
    else:
        new_high, new_low = project_to_cone(speed[high], speed[low], params.liveness_zeta)
        low_yields = jnp.ones_like(flag)
    new_speed = jnp.where(is_low, new_low, new_high)
    factor = speed_scale(new_speed, speed[:, None], params.speed_floor)
    factor = jnp.min(jnp.where(flag, factor, jnp.inf), axis=1)
    factor = jnp.where(jnp.isfinite(factor), factor, 1.0)
    yields_to = flag & (is_low == low_yields)
    partner = jnp.argmin(jnp.where(yields_to, speed[None, :], jnp.inf), axis=1)
    return LivenessDecision(jnp.any(flag), factor, jnp.any(yields_to, axis=1), partner)


def _finite(tree) -> Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def view_positions(robot: Array, loop_positions: Array, carry: RolloutCarry, config: SimConfig) -> Array:
    """Where robot ``robot`` sees the others (k, 3) when it moves.

    Fresh (``stale_neighbors=False``): their current positions, ``loop_positions`` (in
    sequential order the robots before it have already moved). Stale (the released code): each
    other robot one move late -- the robots before it at their step-start positions, the robots
    after it at their positions from the start of the previous step (simultaneous order: all at
    the previous step's).
    """
    if not config.stale_neighbors:
        return loop_positions
    if config.order == "simultaneous":
        return carry.previous_positions
    before = jnp.arange(config.num_robots) < robot
    return jnp.where(before[:, None], carry.states.position, carry.previous_positions)


def control_step(carry: RolloutCarry, scenario: Scenario, params: SimParams, config: SimConfig,
                 inputs: RunInputs | None = None):
    """One control step of one run; returns the new carry and the step's record (or None).

    ``inputs``: the run's :class:`RunInputs` (planned paths, the replayed trajectory), needed by
    ``method="mpnet"`` and ``replayed_robot`` >= 0.
    """
    k = config.num_robots
    metrics = carry.metrics
    running = metrics.status == metrics_lib.RUNNING
    if inputs is None:
        inputs = empty_inputs(carry.states.position)
    # a run with a robot that has no planned path fails before it moves
    planning_failed = ~jnp.all(inputs.path_planned) & running
    running = running & ~planning_failed
    present = ~carry.arrived
    moving = present & running
    replayed = jnp.arange(k) == config.replayed_robot  # (k,) all False without a replayed robot
    # the replayed robot is a pre-programmed obstacle: not controlled, scored only as an obstacle
    controlled = moving & ~replayed
    dtype = carry.states.position.dtype

    if config.liveness:
        decision = liveness_decision(carry.states, controlled, params, config)
        decision = decision._replace(flagged=decision.flagged & running)
    else:
        decision = LivenessDecision(
            jnp.asarray(False), jnp.ones((k,), dtype), jnp.zeros((k,), bool), jnp.zeros((k,), jnp.int32)
        )
    if config.perturbation == "speed_reference":
        speed_factor = decision.speed_factor
    else:
        speed_factor = jnp.ones((k,), dtype)
    if config.method == "orca":  # all robots plan from the step-start states, then all fly (RVO2)
        orca_velocity = orca_lib.orca_velocity_command(
            carry.states.position, carry.states.velocity, scenario.goals, moving, scenario.orca_obstacles,
            params.orca, params.preferred_speed, params.taper_distance, config.orca_max_neighbors,
        ).velocity
    else:
        orca_velocity = jnp.zeros((k, 2), dtype)
    # the shared clock at each robot's turn: one control period per moving robot before it
    turn_clock = metrics.clock + params.control_dt * (jnp.cumsum(moving.astype(dtype)) - 1)

    def move(robot, loop_states):
        state = jax.tree.map(lambda x: x[robot], loop_states)
        seen = view_positions(robot, loop_states.position, carry, config)
        velocity_command = orca_velocity[robot]
        force_command, command_feasible = None, True
        warm_start = carry.warm_start[robot]
        if config.method == "mpnet":  # the nominal LQR toward the path: its closest point, pure-pursuit velocity
            on_path, path_velocity = path_tracking_reference(
                state.position, inputs.path_states[robot], inputs.path_mask[robot], params.preferred_speed,
                params.taper_distance, params.path_lookahead)
            force_command = nominal_force(state.position, state.velocity, on_path, path_velocity,
                                          jnp.zeros_like(on_path), params.nominal_gains, params.plant.mass,
                                          params.plant.gravity)
        elif config.method == "mpc_cbf":
            force_command, warm_start, command_feasible = mpc_command(
                robot, state, seen, loop_states.velocity, present, warm_start, scenario, params, config)
        thrust, moment, diag = robot_command(
            robot,
            state,
            seen,
            present,
            speed_factor[robot],
            turn_clock[robot],
            carry.previous_positions[robot],
            scenario,
            params,
            config,
            velocity_command,
            force_command,
            command_feasible,
        )
        after_substep = None
        if config.perturbation == "velocity_state" and config.liveness:
            perturbed = decision.yields[robot]
            partner_speed = jnp.linalg.norm(loop_states.velocity[decision.partner[robot]])

            def after_substep(sub):
                scaled = velocity_state_perturbation(sub.velocity, partner_speed, params.liveness_zeta)
                return sub._replace(velocity=jnp.where(perturbed, scaled, sub.velocity))

        new_state = advance(
            state, thrust, moment, params.plant, config.substeps, config.planar, after_substep=after_substep
        )
        if config.replayed_robot >= 0:  # the replayed robot goes where the recording went at this step
            step_index = jnp.minimum(carry.step, inputs.replay_position.shape[0] - 1)
            replay = new_state._replace(position=inputs.replay_position[step_index, robot],
                                        velocity=inputs.replay_velocity[step_index, robot])
            new_state = jax.tree.map(lambda r, n: jnp.where(replayed[robot], r, n), replay, new_state)
        finite = _finite((new_state, thrust, moment))
        keep = moving[robot] & finite
        new_state = jax.tree.map(lambda n, o: jnp.where(keep, n, o), new_state, state)
        warm_start = jnp.where(keep, warm_start, carry.warm_start[robot])
        return new_state, diag, finite | ~moving[robot], warm_start

    if config.order == "sequential":

        def body(robot, loop):
            states, diags, finite, warm = loop
            new_state, diag, ok, warm_start = move(robot, states)
            states = jax.tree.map(lambda s, n: s.at[robot].set(n), states, new_state)
            diags = jax.tree.map(lambda d, n: d.at[robot].set(n), diags, diag)
            return states, diags, finite.at[robot].set(ok), warm.at[robot].set(warm_start)

        empty_diag = RobotDiagnostics(
            jnp.zeros((k,), dtype), jnp.zeros((k,), dtype), jnp.zeros((k,), bool), jnp.ones((k,), bool)
        )
        states, diags, finite, warm_start = jax.lax.fori_loop(
            0, k, body, (carry.states, empty_diag, jnp.ones((k,), bool), carry.warm_start)
        )
    else:
        states, diags, finite, warm_start = jax.vmap(move, in_axes=(0, None))(jnp.arange(k), carry.states)

    non_finite = ~jnp.all(finite) & running
    # arrivals
    goal_distance = jnp.linalg.norm(states.position - scenario.goals, axis=-1)
    newly_arrived = moving & (goal_distance <= params.arrival_radius)
    arrived = carry.arrived | newly_arrived
    # collisions between robots that were present this step
    diff = states.position[:, None, :] - states.position[None, :, :]
    distance = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
    index = jnp.arange(k)
    pair = present[:, None] & present[None, :] & (index[:, None] < index[None, :])
    pair_distance = jnp.where(pair, distance, metrics_lib.NO_DISTANCE)
    robot_collision = jnp.any(pair_distance < params.collision_distance - params.contact_tolerance)
    # a robot whose body (radius robot_radius) reaches into the static cloud has hit an obstacle
    obstacle_collision = jnp.any(controlled & (diags.static_clearance < params.robot_radius - params.contact_tolerance))
    collided = (robot_collision | obstacle_collision) & running
    first_collision = collided & ~(metrics.robot_collision | metrics.obstacle_collision)
    # the shared clock advances one control period per moving robot, in order
    order_rank = jnp.cumsum(moving.astype(metrics.clock.dtype))
    arrival_clock = metrics.clock + params.control_dt * order_rank
    step_time_index = carry.step

    speed = jnp.linalg.norm(states.velocity, axis=-1)
    in_region = metrics_lib.in_box(states.position, scenario.region_lower, scenario.region_upper)
    updated = metrics_lib.update_region_metrics(metrics, speed, in_region, controlled)
    # without a stop at collision (the released code: judged afterwards) the run goes on and
    # finalize() turns it into a collision
    stopping = collided if config.stop_at_collision else jnp.asarray(False)
    status = metrics_lib.next_status(metrics.status, non_finite, stopping, jnp.all(arrived | replayed),
                                     planning_failed)
    collided_before = metrics.robot_collision | metrics.obstacle_collision
    status_event = (status != metrics.status) & ~collided_before
    updated = updated._replace(
        status=status,
        robot_collision=metrics.robot_collision | (robot_collision & running),
        obstacle_collision=metrics.obstacle_collision | (obstacle_collision & running),
        event_step=jnp.where(status_event | first_collision, step_time_index, metrics.event_step),
        arrival_step=jnp.where(newly_arrived & ~replayed, step_time_index, metrics.arrival_step),
        arrival_clock=jnp.where(newly_arrived & ~replayed, arrival_clock, metrics.arrival_clock),
        clock=metrics.clock + params.control_dt * jnp.sum(moving),
        min_robot_distance=jnp.where(
            running, jnp.minimum(metrics.min_robot_distance, jnp.min(pair_distance)), metrics.min_robot_distance
        ),
        min_obstacle_clearance=jnp.minimum(
            metrics.min_obstacle_clearance,
            jnp.min(jnp.where(controlled, diags.static_clearance, metrics_lib.NO_DISTANCE)),
        ),
        h_negative_steps=metrics.h_negative_steps + jnp.any(controlled & (diags.barrier_value < 0)).astype(jnp.int32),
        liveness_activations=metrics.liveness_activations + decision.flagged.astype(jnp.int32),
        qp_infeasible_steps=metrics.qp_infeasible_steps
        + jnp.any(controlled & ~diags.constraint_feasible).astype(jnp.int32),
        steps_run=metrics.steps_run + running.astype(jnp.int32),
    )
    new_carry = RolloutCarry(states, carry.states.position, arrived, updated, carry.step + 1, warm_start)
    record = None
    if config.record:
        record = StepRecord(states.position, states.velocity, diags.barrier_value, decision.flagged, arrived, status)
    return new_carry, record


def initial_carry(positions: Array, config: SimConfig) -> RolloutCarry:
    """All robots at rest at ``positions`` (k, 3); MPC warm starts at zero input."""
    states = jax.vmap(rest_state)(positions)
    horizon = config.mpc.horizon if config.method == "mpc_cbf" else 1
    return RolloutCarry(
        states=states,
        previous_positions=positions,
        arrived=jnp.zeros((config.num_robots,), bool),
        metrics=metrics_lib.initial_metrics(config.num_robots, positions.dtype),
        step=jnp.asarray(0, jnp.int32),
        warm_start=jnp.zeros((config.num_robots, horizon, 2), positions.dtype),
    )


def rollout(positions: Array, scenario: Scenario, params: SimParams, config: SimConfig,
            inputs: RunInputs | None = None):
    """Simulate one run from rest at ``positions`` (k, 3) for ``config.steps`` control steps.

    ``inputs``: the run's :class:`RunInputs` (default :func:`empty_inputs`; ``method="mpnet"``
    needs its planned paths). With ``replayed_robot`` >= 0 the run's LoL rollout
    (:attr:`SimConfig.replay_source`) is simulated first and that robot replays its trajectory.
    Returns ``(metrics, final_states, records)``; ``records`` stacks :class:`StepRecord` over
    steps when ``config.record`` (else None).
    """
    inputs = empty_inputs(positions) if inputs is None else inputs
    if config.replayed_robot >= 0:
        _, _, source = rollout(positions, scenario, params, config.replay_source, inputs)
        inputs = inputs._replace(replay_position=source.position, replay_velocity=source.velocity)

    carry = initial_carry(positions, config)
    if config.early_exit and not config.record:
        # an ended run's carry no longer changes (every update is masked by its status), so stopping
        # at its end gives the same metrics and states; batched by vmap, the loop runs until every
        # run of the batch has ended -- the batch stops early when all its runs collide or arrive
        def unfinished(carry):
            return (carry.step < config.steps) & (carry.metrics.status == metrics_lib.RUNNING)

        carry = jax.lax.while_loop(unfinished, lambda c: control_step(c, scenario, params, config, inputs)[0], carry)
        records = None
    else:  # a fixed-length scan: per-step records, reverse-mode differentiation
        def scan_step(carry, _):
            return control_step(carry, scenario, params, config, inputs)

        carry, records = jax.lax.scan(scan_step, carry, None, length=config.steps)
    return metrics_lib.finalize(carry.metrics), carry.states, records
