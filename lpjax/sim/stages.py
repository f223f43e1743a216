"""The stages of one control step of one run, each a pure function under its own ``jax.named_scope``.

In the order :func:`lpjax.sim.rollout.control_step` calls them (a profile, or the compiled program's
op names, shows each scope):

1. **plan** (:func:`plan`): the controller's joint stage, once, from the step-start states of all
   robots, with its run-level carry (``RolloutCarry.joint``);
2. **order** (:func:`order`): every robot's turn, in the configured order (``SimConfig.sim.order``:
   ``"sequential"``, the paper's, a ``fori_loop`` in which robot i sees the robots before it at their
   new states; ``"simultaneous"``, a ``vmap`` in which all see the step-start states), each turn
   (:func:`robot_turn`) being

   a. **perceive** (:func:`perceive`): the robot's :class:`~lpjax.sensing.perception.Perception`
      through the configured sensor,
   b. **command** (:func:`command`): the controller's force,
   c. **track** (:func:`track`): the force-tracking thrust and moment (the point mass: the force itself),
   d. **integrate** (:func:`integrate`): the plant's RK4 sub-steps (with the controller's sub-step
      filter), a scripted robot then taking its recorded state;

3. **score** (:func:`score`): arrival, collisions (robot-robot and body-obstacle), numerical faults,
   the contact measurements (:mod:`lpjax.sim.contact`), and what the metrics measure
   (:class:`lpjax.sim.metrics.StepScore`; the metrics' update is :func:`lpjax.sim.metrics.update_step_metrics`).

What every stage reads about the step -- who is present, moving and controlled, who flies (with
``SimConfig.relax`` that differs from who is scored), the shared clock at each robot's turn, the
run's inputs -- is one :class:`StepContext`, made first by :func:`step_context`. A stage names no
control method: it calls the controller's hooks (:class:`lpjax.controllers.base.Controller`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax import controllers
from lpjax.controllers.base import Command, Plan, RobotView, StepView
from lpjax.dynamics.geometry import safe_norm
from lpjax.dynamics.plant import QuadState, advance, point_mass_advance
from lpjax.dynamics.tracking import force_tracking
from lpjax.scenarios.scene import Scenario
from lpjax.sensing import perception
from lpjax.sensing import sensors as sensors_lib
from lpjax.sim import contact as contact_lib
from lpjax.sim import metrics as metrics_lib
from lpjax.sim import relax as relax_lib
from lpjax.sim.metrics import RobotDiagnostics, StepScore
from lpjax.sim.types import RunInputs, SimConfig, SimParams


class RolloutCarry(NamedTuple):
    """What one run carries from a control step to the next (k robots)."""

    states: QuadState  # leading axis k
    previous_positions: Array  # (k, 3): positions at the start of the previous step
    arrived: Array  # (k,) bool
    metrics: metrics_lib.RunMetrics
    step: Array
    controller: Any  # each robot's controller carry, leading axis k (e.g. a warm start; () if none)
    joint: Any = ()  # the joint stage's carry, one per run (Controller.joint_init; () if none)
    crossing: Any = ()  # SimConfig.relax: each robot's arrival-crossing time (k,) [s] (lpjax.sim.relax); else ()
    sensor: Any = ()  # lpjax.sensing.sensors.SensorCarry (the run's seed, the delay's history) if needed; else ()


class Participation(NamedTuple):
    """Who takes part in a step, (k,) bool each: ``present`` (not arrived: in the others' clouds),
    ``moving`` (present and the run going on), ``controlled`` (moving and flown by the method: not
    the replayed robot)."""

    present: Array
    moving: Array
    controlled: Array


class StepContext(NamedTuple):
    """What every stage of one control step reads about it (one run, k robots).

    ``running`` () bool: the run is running at the step's start and its plans were made;
    ``planning_failed`` () bool: a robot lacks its host-side plan (the run fails before it moves);
    ``replayed`` (k,) bool: the scripted robot (all False without one); ``scored``
    (:class:`Participation`): who takes part as the metrics count it; ``flown``: who moves and is seen
    -- ``scored`` itself, or with ``SimConfig.relax`` every robot until a numerical failure, an
    arrived one fading from the others' view (:mod:`lpjax.sim.relax`); ``flying`` () bool: the run's
    robots move (``running``, or relaxed: until a failure); ``presence`` (k,) in (0, 1] and
    ``step_start`` () [s]: the relaxation's fade and the step's start time (None without
    ``SimConfig.relax``); ``turn_clock`` (k,) [s]: the paper's shared clock at each robot's turn (one
    control period per moving robot before it); ``inputs``: the run's
    :class:`~lpjax.sim.types.RunInputs`.
    """

    running: Array
    planning_failed: Array
    replayed: Array
    scored: Participation
    flown: Participation
    flying: Array
    presence: Array | None
    step_start: Array | None
    turn_clock: Array
    inputs: RunInputs


class Turn(NamedTuple):
    """One robot's turn (a step's stacks them, leading axis k): its ``state`` after the step,
    :class:`~lpjax.sim.metrics.RobotDiagnostics`, ``finite`` () bool (its state and command stayed
    finite, or it did not move) and its next ``controller`` carry."""

    state: QuadState
    diagnostics: RobotDiagnostics
    finite: Array
    controller: Any


def _finite(tree) -> Array:
    """() bool: every entry of every leaf of ``tree`` is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


def step_context(carry: RolloutCarry, params: SimParams, config: SimConfig, inputs: RunInputs) -> StepContext:
    """The :class:`StepContext` of the control step that starts from ``carry``."""
    k = config.num_robots
    metrics = carry.metrics
    running = metrics.status == metrics_lib.RUNNING
    # a run with a robot its method could not prepare (no planned path) fails before it moves
    planning_failed = ~jnp.all(inputs.planned) & running
    running = running & ~planning_failed
    present = ~carry.arrived
    moving = present & running
    replayed = jnp.arange(k) == config.replayed_robot  # (k,) all False without a replayed robot
    # the replayed robot is a pre-programmed obstacle: not controlled, scored only as an obstacle
    scored = Participation(present, moving, moving & ~replayed)
    dtype = carry.states.position.dtype
    flown, flying, presence, step_start = scored, running, None, None
    if config.relax:
        step_start = carry.step.astype(dtype) * params.sim.control_dt
        flying = relax_lib.flying(metrics.status, planning_failed)
        flying_moving = jnp.broadcast_to(flying, present.shape)
        flown = Participation(jnp.ones_like(present), flying_moving, flying_moving & ~replayed)
        presence = relax_lib.presence(carry.crossing, step_start, params.sensitivity.fade_time)
    # the shared clock at each robot's turn: one control period per moving robot before it
    turn_clock = metrics.clock + params.sim.control_dt * (jnp.cumsum(moving.astype(dtype)) - 1)
    return StepContext(running, planning_failed, replayed, scored, flown, flying, presence, step_start, turn_clock,
                       inputs)


def plan(carry: RolloutCarry, context: StepContext, scenario: Scenario, params: SimParams, config: SimConfig) -> Plan:
    """Stage 1: the controller's joint stage from the step-start states of all robots."""
    with jax.named_scope("plan"):
        view = StepView(carry.states, context.flown.moving, context.flown.controlled, context.running, carry.step,
                        carry.joint, context.presence)
        return controllers.get(config.method).joint(view, scenario, params, config)


def view_positions(robot: Array, loop_positions: Array, carry: RolloutCarry, config: SimConfig) -> Array:
    """Where robot ``robot`` sees the others (k, 3) when it moves.

    Fresh (``stale_neighbors=False``): their current positions, ``loop_positions`` (in
    sequential order the robots before it have already moved). Stale (the released code): each
    other robot one move late -- the robots before it at their step-start positions, the robots
    after it at their positions from the start of the previous step (simultaneous order: all at
    the previous step's).
    """
    if not config.fidelity.stale_neighbors:
        return loop_positions
    if config.sim.order == "simultaneous":
        return carry.previous_positions
    before = jnp.arange(config.num_robots) < robot
    return jnp.where(before[:, None], carry.states.position, carry.previous_positions)


def robot_view(robot: Array, state: QuadState, loop_states: QuadState, carry: RolloutCarry, context: StepContext,
               params: SimParams, config: SimConfig) -> RobotView:
    """What robot ``robot`` (in ``state``) knows at its turn; ``loop_states``: every robot's state so far
    this step (in sequential order the robots before it have moved)."""
    seen = view_positions(robot, loop_states.position, carry, config)
    if config.relax:
        seen = relax_lib.seen_positions(seen, state.position, carry.crossing, context.step_start,
                                        params.sensitivity.fade_time, params.metrics.collision_distance)
    return RobotView(robot, state, seen, loop_states.velocity, context.flown.present, context.turn_clock[robot],
                     carry.previous_positions[robot])


def robot_sensing(robot: Array, state: QuadState, carry: RolloutCarry, scenario: Scenario,
                  config: SimConfig) -> perception.Sensing | None:
    """What the sensor needs at robot ``robot``'s turn beyond its view (:class:`lpjax.sensing.perception.Sensing`:
    the delayed positions, this reading's random key); None for the exact sensor without a delay."""
    if not sensors_lib.needs_carry(config.sensor):
        return None
    return perception.Sensing(
        sensors_lib.delayed_positions(carry.sensor) if config.sensor.delay > 0 else None,
        sensors_lib.sensor_key(carry.sensor.seed, carry.step, robot) if config.sensor.casts_rays else None,
        state.velocity, scenario.goals[robot])


def perception_settings(config: SimConfig) -> perception.PerceptionSettings:
    """How perception works for the configured method (static): the barrier's derivatives as the method
    needs them, and the constraint's rows (``cbf.barrier``, ``cbf.neighbor_motion``) only for a method
    that builds its constraint from them (else the nearest point alone, for the metrics)."""
    controller = controllers.get(config.method)
    reads = controller.reads_barrier_derivatives
    return perception.PerceptionSettings(
        derivatives=controller.perception_derivatives(config), hessian=config.fidelity.hessian,
        search=config.sim.nearest, barrier=config.cbf.barrier if reads else "nearest",
        neighbor_motion=config.cbf.neighbor_motion if reads else "none", multi_count=config.cbf.multi_count,
        robot_rows=config.cbf.robot_rows,
        multi_order=config.cbf.multi_order, sampling_margin=config.cbf.sampling_margin,
        softmin_hessian=config.cbf.softmin_hessian)


def perceive(view: RobotView, sensing: perception.Sensing | None, scenario: Scenario, params: SimParams,
             config: SimConfig) -> perception.Perception:
    """Stage 2a: what the robot of ``view`` sees, through the configured sensor."""
    with jax.named_scope("perceive"):
        return perception.sense_and_perceive(
            config.sensor, params.sensor, sensing, view.robot, view.state.position, view.positions, view.present,
            scenario, params.cbf.delta, params.sensor.robot_radius, perception_settings(config),
            params.cbf.softmin_kappa)


def command(view: RobotView, seen: perception.Perception, plan: Plan, carry: Any, scenario: Scenario,
            params: SimParams, config: SimConfig, inputs: RunInputs | None) -> Command:
    """Stage 2b: the controller's command (force (3,) [N], constraint flags, the robot's next carry)."""
    with jax.named_scope("command"):
        return controllers.get(config.method).command(view, seen, plan, carry, scenario, params, config, inputs)


class PlantInput(NamedTuple):
    """What the plant takes over one control step: the commanded ``force`` (3,) [N] (world frame), and for
    the quadrotor the ``thrust`` () [N] and body ``moment`` (3,) [N m] that track it (None for
    ``plant.model=point_mass``, which takes the force itself)."""

    force: Array
    thrust: Array | None
    moment: Array | None


def track(state: QuadState, force: Array, params: SimParams, config: SimConfig) -> PlantInput:
    """Stage 2c: the :class:`PlantInput` that realises ``force`` (3,) [N] from ``state``: the force
    tracking's thrust and moment, or the force itself for the point mass."""
    with jax.named_scope("track"):
        if config.plant.model == "point_mass":
            return PlantInput(force, None, None)
        thrust, moment = force_tracking(state, force, params.tracking_gains, params.plant.inertia,
                                        config.fidelity.normalize_desired_y)
        return PlantInput(force, thrust, moment)


def integrate(view: RobotView, plan: Plan, plant_input: PlantInput, step: Array, context: StepContext,
              params: SimParams, config: SimConfig) -> QuadState:
    """Stage 2d: the robot's state after ``config.sim.substeps`` RK4 sub-steps under ``plant_input`` (the
    quadrotor's thrust and moment, or the point mass's force; with the controller's sub-step filter, where
    it has one); the replayed robot then goes where its recording went at control step ``step``."""
    with jax.named_scope("integrate"):
        controller = controllers.get(config.method)
        after_substep = None if controller.substep_filter is None else controller.substep_filter(
            view, plan, params, config)
        if config.plant.model == "point_mass":
            new_state = point_mass_advance(view.state, plant_input.force, params.plant, config.sim.substeps,
                                           config.fidelity.planar_clamp, after_substep=after_substep)
        else:
            new_state = advance(view.state, plant_input.thrust, plant_input.moment, params.plant, config.sim.substeps,
                                config.fidelity.planar_clamp, after_substep=after_substep)
        if config.replayed_robot >= 0:
            inputs = context.inputs
            step_index = jnp.minimum(step, inputs.replay_position.shape[0] - 1)
            replay = new_state._replace(position=inputs.replay_position[step_index, view.robot],
                                        velocity=inputs.replay_velocity[step_index, view.robot])
            new_state = jax.tree.map(lambda r, n: jnp.where(context.replayed[view.robot], r, n), replay, new_state)
        return new_state


def robot_command(view: RobotView, plan: Plan, carry: Any, scenario: Scenario, params: SimParams, config: SimConfig,
                  inputs: RunInputs | None = None, sensing: perception.Sensing | None = None):
    """One robot's turn up to the plant: :func:`perceive`, :func:`command`, :func:`track`.

    ``view``: what the robot knows (:class:`~lpjax.controllers.base.RobotView`); ``plan``: the
    controller's joint plan of this step; ``carry``: the robot's controller carry; ``sensing``: the
    sensor's delayed positions and random key (:class:`lpjax.sensing.perception.Sensing`; None: the exact
    sensor, no delay). Returns the :class:`PlantInput`, :class:`~lpjax.sim.metrics.RobotDiagnostics`
    and the robot's next controller carry.
    """
    seen = perceive(view, sensing, scenario, params, config)
    commanded = command(view, seen, plan, carry, scenario, params, config, inputs)
    plant_input = track(view.state, commanded.force, params, config)
    # the metrics score the true scene's h, whatever the sensor gave the controller
    scored = seen.barrier.value if seen.scored_value is None else seen.scored_value
    diagnostics = RobotDiagnostics(scored, seen.static_clearance, commanded.constraint_active,
                                   commanded.constraint_feasible, commanded.force, seen.barrier.value,
                                   seen.barrier.nearest_point)
    return plant_input, diagnostics, commanded.carry


def robot_turn(robot: Array, loop_states: QuadState, carry: RolloutCarry, plan: Plan, context: StepContext,
               scenario: Scenario, params: SimParams, config: SimConfig) -> Turn:
    """Robot ``robot``'s turn: perceive, command, track, integrate. A robot that does not move, or whose
    new state or command is not finite, keeps its state and controller carry."""
    state = jax.tree.map(lambda x: x[robot], loop_states)
    robot_carry = jax.tree.map(lambda x: x[robot], carry.controller)
    view = robot_view(robot, state, loop_states, carry, context, params, config)
    sensing = robot_sensing(robot, state, carry, scenario, config)
    plant_input, diagnostics, next_carry = robot_command(view, plan, robot_carry, scenario, params, config,
                                                         context.inputs, sensing)
    new_state = integrate(view, plan, plant_input, carry.step, context, params, config)
    finite = _finite((new_state, plant_input))
    moving = context.flown.moving[robot]
    keep = moving & finite
    new_state = jax.tree.map(lambda n, o: jnp.where(keep, n, o), new_state, state)
    next_carry = jax.tree.map(lambda n, o: jnp.where(keep, n, o), next_carry, robot_carry)
    return Turn(new_state, diagnostics, finite | ~moving, next_carry)


def order(carry: RolloutCarry, plan: Plan, context: StepContext, scenario: Scenario, params: SimParams,
          config: SimConfig) -> Turn:
    """Stage 2: every robot's :func:`robot_turn` in the configured order; the turns stacked (leading axis k).

    Sequential (the paper's): a ``fori_loop`` over the robots, each seeing the ones before it at
    their new states; simultaneous: a ``vmap``, all seeing the step-start states."""
    k = config.num_robots

    def turn(robot, loop_states):
        return robot_turn(robot, loop_states, carry, plan, context, scenario, params, config)

    with jax.named_scope("order"):
        if config.sim.order == "simultaneous":
            return jax.vmap(turn, in_axes=(0, None))(jnp.arange(k), carry.states)

        def body(robot, turns):
            new = turn(robot, turns.state)
            return jax.tree.map(lambda s, n: s.at[robot].set(n), turns, new)

        dtype = carry.states.position.dtype
        no_diagnostics = RobotDiagnostics(jnp.zeros((k,), dtype), jnp.zeros((k,), dtype), jnp.zeros((k,), bool),
                                          jnp.ones((k,), bool), jnp.zeros((k, 3), dtype), jnp.zeros((k,), dtype),
                                          jnp.zeros((k, 3), dtype))
        start = Turn(carry.states, no_diagnostics, jnp.ones((k,), bool), carry.controller)
        return jax.lax.fori_loop(0, k, body, start)


def score(carry: RolloutCarry, turns: Turn, context: StepContext, scenario: Scenario,
          params: SimParams, config: SimConfig) -> StepScore:
    """Stage 3: arrival, collisions, faults and the metrics' measurements of the step's end states
    (with the contact measurements of :mod:`lpjax.sim.contact`)."""
    with jax.named_scope("score"):
        k = carry.arrived.shape[0]
        states, running = turns.state, context.running
        moving, controlled, present = context.scored.moving, context.scored.controlled, context.scored.present
        non_finite = ~jnp.all(turns.finite) & running
        goal_distance = jnp.linalg.norm(states.position - scenario.goals, axis=-1)
        newly_arrived = moving & (goal_distance <= params.metrics.arrival_radius)
        arrived = carry.arrived | newly_arrived
        # collisions between robots that were present this step
        diff = states.position[:, None, :] - states.position[None, :, :]
        distance = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
        index = jnp.arange(k)
        pair = present[:, None] & present[None, :] & (index[:, None] < index[None, :])
        pair_distance = jnp.where(pair, distance, metrics_lib.NO_DISTANCE)
        robot_collision = jnp.any(pair_distance < params.metrics.collision_distance - params.metrics.contact_tolerance)
        # a robot whose body (radius robot_radius) reaches into the static cloud has hit an obstacle
        into_obstacle = controlled & (turns.diagnostics.static_clearance < params.sensor.robot_radius
                                      - params.metrics.contact_tolerance)
        obstacle_collision = jnp.any(into_obstacle)
        # the many-robot metrics' who collided: each robot of a colliding pair, a body into the obstacles
        in_pair_collision = pair & (pair_distance < params.metrics.collision_distance
                                    - params.metrics.contact_tolerance)
        robot_collided = jnp.any(in_pair_collision, axis=0) | jnp.any(in_pair_collision, axis=1) | into_obstacle
        speed = jnp.linalg.norm(states.velocity, axis=-1)
        in_region = metrics_lib.in_box(states.position, scenario.region_lower, scenario.region_upper)
        displacement = safe_norm(states.position - carry.states.position)
        plant = params.plant
        in_contact = in_pair_collision | in_pair_collision.T
        measured = contact_lib.contact_step(carry.states.position, states.position, carry.states.velocity,
                                            states.velocity, turns.diagnostics.force, in_contact, distance,
                                            plant.acceleration_divisor, plant.mass, plant.gravity,
                                            params.sim.control_dt, config.fidelity.planar_clamp)
        return StepScore(carry.step, running, context.planning_failed, moving, controlled, context.replayed,
                         non_finite, goal_distance, newly_arrived, arrived, pair_distance, robot_collision,
                         obstacle_collision, robot_collided, speed, in_region, displacement, measured)
