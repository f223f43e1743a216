"""The multi-robot rollout: ``lax.scan`` over control steps of one run (batch it with vmap).

Each control step (period ``control_dt``, default 0.02 s) is the same list of stages whatever
the method (``config.method``, a :class:`lpjax.controllers.base.Controller`):

1. **plan**: the controller's joint stage from the step-start states of all robots (for
   example a liveness step over all pairs, or velocities planned for all robots at once), with
   its run-level carry (``RolloutCarry.joint``, from the controller's ``joint_init``);
2. **per robot**, every robot still on its way in the configured order (``order="sequential"``,
   the paper's: robot i sees the robots before it at their new states; ``"simultaneous"``: all
   see the step-start states; ``stale_neighbors``: each other robot one move late):
   **perceive** (:func:`lpjax.sensing.perception.perceive`: the barrier from its point cloud and the
   static clearance), **command** (the controller's force), **track** (the force-tracking
   thrust and moment) and **integrate** the plant for ``substeps`` RK4 sub-steps; a scripted
   robot (``replayed_robot``) then takes its recorded state;
3. **score**: arrival (within ``arrival_radius`` of the goal: frozen and removed from the others'
   clouds), collision (centre distance below ``collision_distance``, or a body reaching into the
   static obstacles) and numerical faults, and the metrics accumulated. A finished run is masked:
   its states no longer change.

With ``SimConfig.relax`` (``sensitivity.relax``, the gradient mode's: :mod:`lpjax.sim.relax`) what moves
is decoupled from what is scored: the robots fly on after arrival (fading from the others' view) and
after the run's end, the liveness threshold is a sigmoid; arrival, collisions and the metrics are
scored as without it. Off (the default), none of that code is traced.

Static configuration (:class:`~lpjax.sim.types.SimConfig`, hashable) selects code paths and shapes;
everything in :class:`~lpjax.sim.types.SimParams` is a traced array, so a sweep over it never recompiles.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax import controllers
from lpjax.sim import metrics as metrics_lib
from lpjax.sensing import perception
from lpjax.sim import relax as relax_lib
from lpjax.sensing import sensors as sensors_lib
from lpjax.controllers.base import Plan, RobotView, StepView
from lpjax.dynamics.geometry import safe_norm
from lpjax.dynamics.plant import QuadState, advance, rest_state
from lpjax.scenarios.scene import Scenario
from lpjax.dynamics.tracking import force_tracking
from lpjax.sim.types import RunInputs, SimConfig, SimParams, empty_inputs  # noqa: F401 (re-exported)


class RobotDiagnostics(NamedTuple):
    """What one robot's turn produced for the metrics: barrier value h [m^2], clearance to the
    static obstacles [m], whether the method's constraint was active / feasible."""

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
    controller: Any  # each robot's controller carry, leading axis k (e.g. a warm start; () if none)
    joint: Any = ()  # the joint stage's carry, one per run (Controller.joint_init; () if none)
    crossing: Any = ()  # SimConfig.relax: each robot's arrival-crossing time (k,) [s] (lpjax.sim.relax); else ()
    sensor: Any = ()  # lpjax.sensing.sensors.SensorCarry (the run's seed, the delay's history) when the sensor needs one; else ()


class StepRecord(NamedTuple):
    """Per-step output, kept only when ``SimConfig.record``: positions, velocities (k, 3),
    barrier values (k,), liveness flag (), arrived (k,), status ()."""

    position: Array
    velocity: Array
    barrier_value: Array
    liveness_flag: Array
    arrived: Array
    status: Array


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


def robot_command(view: RobotView, plan: Plan, carry: Any, scenario: Scenario, params: SimParams, config: SimConfig,
                  inputs: RunInputs | None = None, sensing: perception.Sensing | None = None):
    """One robot's turn up to the plant: perceive, command, track.

    ``view``: what the robot knows (:class:`~lpjax.controllers.base.RobotView`); ``plan``: the
    controller's joint plan of this step; ``carry``: the robot's controller carry; ``sensing``: the
    sensor's delayed positions and random key (:class:`lpjax.sensing.perception.Sensing`; None: the exact
    sensor, no delay). Returns thrust () [N], moment (3,) [N m], :class:`RobotDiagnostics` and the
    robot's next controller carry.
    """
    controller = controllers.get(config.method)
    # the CBF's rows (cbf.barrier, cbf.neighbor_motion) only for a method that builds its constraint from them
    reads = controller.reads_barrier_derivatives
    seen = perception.sense_and_perceive(
        config.sensor, params.sensor, sensing, view.robot, view.state.position, view.positions, view.present,
        scenario, params.delta, params.robot_radius, controller.perception_derivatives(config), config.hessian,
        config.nearest, barrier=config.barrier if reads else "nearest",
        neighbor_motion=config.neighbor_motion if reads else "none", softmin_kappa=params.softmin_kappa,
        multi_count=config.multi_count, multi_order=config.multi_order, sampling_margin=config.sampling_margin,
        softmin_hessian=config.softmin_hessian)
    command = controller.command(view, seen, plan, carry, scenario, params, config, inputs)
    thrust, moment = force_tracking(view.state, command.force, params.tracking_gains, params.plant.inertia,
                                    config.normalize_y)
    # the metrics score the true scene's h, whatever the sensor gave the controller
    scored = seen.barrier.value if seen.scored_value is None else seen.scored_value
    diagnostics = RobotDiagnostics(scored, seen.static_clearance, command.constraint_active,
                                   command.constraint_feasible)
    return thrust, moment, diagnostics, command.carry


def control_step(carry: RolloutCarry, scenario: Scenario, params: SimParams, config: SimConfig,
                 inputs: RunInputs | None = None):
    """One control step of one run; returns the new carry and the step's record (or None).

    ``inputs``: the run's :class:`~lpjax.sim.types.RunInputs` (planned paths, the replayed trajectory).
    """
    controller = controllers.get(config.method)
    k = config.num_robots
    metrics = carry.metrics
    running = metrics.status == metrics_lib.RUNNING
    if inputs is None:
        inputs = empty_inputs(carry.states.position)
    # a run with a robot that has no planned path fails before it moves
    planning_failed = ~jnp.all(inputs.planned) & running
    running = running & ~planning_failed
    present = ~carry.arrived
    moving = present & running
    replayed = jnp.arange(k) == config.replayed_robot  # (k,) all False without a replayed robot
    # the replayed robot is a pre-programmed obstacle: not controlled, scored only as an obstacle
    controlled = moving & ~replayed
    dtype = carry.states.position.dtype
    # who moves and is seen: the robots scored as on their way, or with SimConfig.relax (lpjax.sim.relax)
    # every robot until a numerical failure, an arrived one fading from the others' view
    flying, flying_present, flying_moving, flying_controlled, presence = running, present, moving, controlled, None
    if config.relax:
        step_start = carry.step.astype(dtype) * params.control_dt
        flying = relax_lib.flying(metrics.status, planning_failed)
        flying_present = jnp.ones_like(present)
        flying_moving = jnp.broadcast_to(flying, present.shape)
        flying_controlled = flying_moving & ~replayed
        presence = relax_lib.presence(carry.crossing, step_start, params.fade_time)

    # 1. plan: the controller's joint stage from the step-start states
    plan = controller.joint(StepView(carry.states, flying_moving, flying_controlled, running, carry.step, carry.joint,
                                     presence), scenario, params, config)
    # the shared clock at each robot's turn: one control period per moving robot before it
    turn_clock = metrics.clock + params.control_dt * (jnp.cumsum(moving.astype(dtype)) - 1)

    # 2. each robot's turn: perceive, command, track, integrate
    def move(robot, loop_states):
        state = jax.tree.map(lambda x: x[robot], loop_states)
        robot_carry = jax.tree.map(lambda x: x[robot], carry.controller)
        seen = view_positions(robot, loop_states.position, carry, config)
        if config.relax:
            seen = relax_lib.seen_positions(seen, state.position, carry.crossing, step_start, params.fade_time,
                                            params.collision_distance)
        view = RobotView(robot, state, seen, loop_states.velocity, flying_present, turn_clock[robot],
                         carry.previous_positions[robot])
        sensing = None
        if sensors_lib.needs_carry(config.sensor):  # lpjax.sensing.sensors: the delayed positions, this reading's key
            sensing = perception.Sensing(
                sensors_lib.delayed_positions(carry.sensor) if config.sensor.delay > 0 else None,
                sensors_lib.sensor_key(carry.sensor.seed, carry.step, robot) if config.sensor.casts_rays else None,
                state.velocity, scenario.goals[robot])
        thrust, moment, diag, next_carry = robot_command(view, plan, robot_carry, scenario, params, config, inputs,
                                                         sensing)
        after_substep = None if controller.substep_filter is None else controller.substep_filter(
            view, plan, params, config)
        new_state = advance(
            state, thrust, moment, params.plant, config.substeps, config.planar, after_substep=after_substep
        )
        if config.replayed_robot >= 0:  # the replayed robot goes where the recording went at this step
            step_index = jnp.minimum(carry.step, inputs.replay_position.shape[0] - 1)
            replay = new_state._replace(position=inputs.replay_position[step_index, robot],
                                        velocity=inputs.replay_velocity[step_index, robot])
            new_state = jax.tree.map(lambda r, n: jnp.where(replayed[robot], r, n), replay, new_state)
        finite = _finite((new_state, thrust, moment))
        keep = flying_moving[robot] & finite
        new_state = jax.tree.map(lambda n, o: jnp.where(keep, n, o), new_state, state)
        next_carry = jax.tree.map(lambda n, o: jnp.where(keep, n, o), next_carry, robot_carry)
        return new_state, diag, finite | ~flying_moving[robot], next_carry

    if config.order == "sequential":

        def body(robot, loop):
            states, diags, finite, robot_carries = loop
            new_state, diag, ok, next_carry = move(robot, states)
            states = jax.tree.map(lambda s, n: s.at[robot].set(n), states, new_state)
            diags = jax.tree.map(lambda d, n: d.at[robot].set(n), diags, diag)
            robot_carries = jax.tree.map(lambda c, n: c.at[robot].set(n), robot_carries, next_carry)
            return states, diags, finite.at[robot].set(ok), robot_carries

        empty_diag = RobotDiagnostics(
            jnp.zeros((k,), dtype), jnp.zeros((k,), dtype), jnp.zeros((k,), bool), jnp.ones((k,), bool)
        )
        states, diags, finite, controller_carry = jax.lax.fori_loop(
            0, k, body, (carry.states, empty_diag, jnp.ones((k,), bool), carry.controller)
        )
    else:
        states, diags, finite, controller_carry = jax.vmap(move, in_axes=(0, None))(jnp.arange(k), carry.states)

    # 3. score: arrival, collisions, faults, metrics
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
    # the many-robot metrics: who collided (each robot of a colliding pair; a body into the obstacles),
    # path flown, arrival offset, when each robot was in the constrained region
    in_pair_collision = pair & (pair_distance < params.collision_distance - params.contact_tolerance)
    robot_collided = ((jnp.any(in_pair_collision, axis=0) | jnp.any(in_pair_collision, axis=1))
                      | (controlled & (diags.static_clearance < params.robot_radius - params.contact_tolerance)))
    updated = metrics_lib.update_robot_metrics(
        updated, step_time_index, safe_norm(states.position - carry.states.position), controlled, in_region,
        newly_arrived & ~replayed, goal_distance, robot_collided & running)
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
        liveness_activations=metrics.liveness_activations + plan.activated.astype(jnp.int32),
        qp_infeasible_steps=metrics.qp_infeasible_steps
        + jnp.any(controlled & ~diags.constraint_feasible).astype(jnp.int32),
        steps_run=metrics.steps_run + running.astype(jnp.int32),
    )
    # like the states, an ended run's joint carry no longer changes
    joint_carry = jax.tree.map(lambda n, o: jnp.where(flying, n, o), plan.carry, carry.joint)
    crossing = carry.crossing
    if config.relax:
        crossing = relax_lib.update_crossing(crossing, jnp.linalg.norm(carry.states.position - scenario.goals, axis=-1),
                                             goal_distance, params.arrival_radius, step_start, params.control_dt)
    sensor_carry = carry.sensor
    if sensors_lib.needs_carry(config.sensor):  # the history moves on by this step's start positions
        sensor_carry = sensors_lib.advance_carry(sensor_carry, carry.states.position)
    new_carry = RolloutCarry(states, carry.states.position, arrived, updated, carry.step + 1, controller_carry,
                             joint_carry, crossing, sensor_carry)
    record = None
    if config.record:
        record = StepRecord(states.position, states.velocity, diags.barrier_value, plan.activated, arrived, status)
    return new_carry, record


def initial_carry(positions: Array, config: SimConfig, seed: Array | int = 0, goals: Array | None = None) -> RolloutCarry:
    """All robots at rest at ``positions`` (k, 3); the controller carries from its ``init`` (per
    robot) and ``joint_init`` (the joint stage's); the sensor's (:mod:`lpjax.sensing.sensors`) from the run's
    ``seed`` () uint32 where the sensor needs one; ``goals`` (k, 3) [m] give the metrics'
    straight-line distances (None: zero)."""
    states = jax.vmap(rest_state)(positions)
    straight_distance = None if goals is None else safe_norm(goals - positions)
    controller = controllers.get(config.method)
    return RolloutCarry(
        states=states,
        previous_positions=positions,
        arrived=jnp.zeros((config.num_robots,), bool),
        metrics=metrics_lib.initial_metrics(config.num_robots, positions.dtype, straight_distance=straight_distance,
                                            agent=jnp.arange(config.num_robots) != config.replayed_robot),
        step=jnp.asarray(0, jnp.int32),
        controller=controller.init(config, positions.dtype),
        joint=controller.joint_init(config, positions.dtype),
        crossing=relax_lib.initial_crossing(config.num_robots, positions.dtype) if config.relax else (),
        sensor=sensors_lib.initial_carry(positions, seed, config.sensor) if sensors_lib.needs_carry(config.sensor)
        else (),
    )


def rollout(positions: Array, scenario: Scenario, params: SimParams, config: SimConfig,
            inputs: RunInputs | None = None, seed: Array | int = 0):
    """Simulate one run from rest at ``positions`` (k, 3) for ``config.steps`` control steps.

    ``inputs``: the run's :class:`~lpjax.sim.types.RunInputs` (default :func:`~lpjax.sim.types.empty_inputs`;
    a planner's paths come from the host); a controller with a ``prepare`` hook fills in the rest
    first (a replayed robot's recording, simulated inside the program). ``seed``: the run's own seed
    (uint32), from which the sensor's random draws derive (:func:`lpjax.sensing.sensors.sensor_key`).
    Returns ``(metrics, final_states, records)``; ``records`` stacks :class:`StepRecord` over
    steps when ``config.record`` (else None).
    """
    controller = controllers.get(config.method)
    inputs = empty_inputs(positions) if inputs is None else inputs
    if controller.prepare is not None:
        inputs = controller.prepare(positions, scenario, params, config, inputs, rollout)

    carry = initial_carry(positions, config, seed, scenario.goals)
    if config.early_exit and not config.record:
        # an ended run's carry no longer changes (every update is masked by its status), so stopping
        # at its end gives the same metrics and states (with SimConfig.relax the same metrics: the
        # relaxed robots fly on, unscored); batched by vmap, the loop runs until every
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
