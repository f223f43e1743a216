"""Per-run metrics, accumulated inside the rollout's scan (nothing grows with the number of steps).

Status codes (``STATUS_NAMES``): a run is ``running`` until every robot arrives (``success``),
two robots come closer than the collision distance or a robot's body (a sphere of the robot
radius) reaches into the static obstacles' cloud (``collision``; which of the two is recorded in
``robot_collision`` / ``obstacle_collision``), or a state or command turns
non-finite (``numerical_failure``, with the step); a run still running after the last step is a
``deadlock`` (timeout). A planner-based method (``controller=mpnet``) that found no path for some
robot ends the run at step 0 as ``planning_failure``: a failure, never counted as a success.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.dynamics.geometry import NO_DISTANCE  # noqa: F401 (the metrics' empty minimum; re-exported)
from lpjax.sim.contact import ContactRecord, ContactStep, initial_contact, update_contact

RUNNING, SUCCESS, COLLISION, DEADLOCK, NUMERICAL_FAILURE, PLANNING_FAILURE = 0, 1, 2, 3, 4, 5
STATUS_NAMES = ("running", "success", "collision", "deadlock", "numerical_failure", "planning_failure")



class RunMetrics(NamedTuple):
    """Accumulated metrics of one run (k robots). Times in s, distances in m, speeds in m/s.

    status; robot_collision, obstacle_collision (which collisions happened); event_step (step of the
    status change or, when runs go on after a collision, of the first collision; -1 if none); arrival_step (k,) (-1: never);
    arrival_clock (k,): the paper's shared clock at arrival; clock: that clock now (it advances
    one control period per moving robot, 0.04 s per two-robot step); region_* (k,): sums and
    counts of speed and |change of speed| inside the constrained region; previous_speed,
    previous_in_region (k,); min_robot_distance, min_obstacle_clearance; h_negative_steps;
    liveness_activations; qp_infeasible_steps; steps_run: control steps simulated while the run was
    running (with ``sim.early_exit`` a batch's loop ends when every run has ended).

    Many-robot metrics (all (k,); docs/scenarios.md): agent: the robot is controlled (False for a
    replayed robot, which is scored as an obstacle); robot_collided: the robot took part in a collision
    (with a robot or its body into the static cloud) while the run was running; path_length [m]: the
    length flown, summed over control steps while the robot was on its way (the polyline through its
    positions at the control steps); straight_distance [m]: |goal - start|; arrival_offset [m]: its
    distance to the goal when it arrived (0 before); region_entry_step, region_last_step: the first and
    the last control step at whose end it was in the constrained region (-1: never).

    ``contact``: the run's first contact as measured where it happened (:class:`lpjax.sim.contact.ContactRecord`).
    """

    status: Array
    robot_collision: Array
    obstacle_collision: Array
    event_step: Array
    arrival_step: Array
    arrival_clock: Array
    clock: Array
    region_speed_sum: Array
    region_speed_count: Array
    region_dspeed_sum: Array
    region_dspeed_count: Array
    previous_speed: Array
    previous_in_region: Array
    min_robot_distance: Array
    min_obstacle_clearance: Array
    h_negative_steps: Array
    liveness_activations: Array
    qp_infeasible_steps: Array
    steps_run: Array
    agent: Array
    robot_collided: Array
    path_length: Array
    straight_distance: Array
    arrival_offset: Array
    region_entry_step: Array
    region_last_step: Array
    contact: ContactRecord


def initial_metrics(num_robots: int, dtype, straight_distance: Array | None = None,
                    agent: Array | None = None) -> RunMetrics:
    """Metrics before the first step; ``straight_distance`` (k,) [m] |goal - start| (default 0),
    ``agent`` (k,) which robots are controlled (default all)."""
    zeros_f = jnp.zeros((num_robots,), dtype)
    zeros_i = jnp.zeros((num_robots,), jnp.int32)
    never = jnp.full((num_robots,), -1, jnp.int32)
    return RunMetrics(
        status=jnp.asarray(RUNNING, jnp.int32),
        robot_collision=jnp.asarray(False),
        obstacle_collision=jnp.asarray(False),
        event_step=jnp.asarray(-1, jnp.int32),
        arrival_step=jnp.full((num_robots,), -1, jnp.int32),
        arrival_clock=jnp.full((num_robots,), jnp.nan, dtype),
        clock=jnp.asarray(0.0, dtype),
        region_speed_sum=zeros_f,
        region_speed_count=zeros_i,
        region_dspeed_sum=zeros_f,
        region_dspeed_count=zeros_i,
        previous_speed=zeros_f,
        previous_in_region=jnp.zeros((num_robots,), bool),
        min_robot_distance=jnp.asarray(NO_DISTANCE, dtype),
        min_obstacle_clearance=jnp.asarray(NO_DISTANCE, dtype),
        h_negative_steps=jnp.asarray(0, jnp.int32),
        liveness_activations=jnp.asarray(0, jnp.int32),
        qp_infeasible_steps=jnp.asarray(0, jnp.int32),
        steps_run=jnp.asarray(0, jnp.int32),
        agent=jnp.ones((num_robots,), bool) if agent is None else jnp.asarray(agent, bool),
        robot_collided=jnp.zeros((num_robots,), bool),
        path_length=zeros_f,
        straight_distance=zeros_f if straight_distance is None else jnp.asarray(straight_distance, dtype),
        arrival_offset=zeros_f,
        region_entry_step=never,
        region_last_step=never,
        contact=initial_contact(num_robots, dtype),
    )


def in_box(position: Array, lower: Array, upper: Array) -> Array:
    """True where ``position`` (..., 3) lies in the closed box [lower, upper]."""
    return jnp.all((position >= lower) & (position <= upper), axis=-1)


def update_region_metrics(metrics: RunMetrics, speed: Array, in_region: Array, moving: Array) -> RunMetrics:
    """Add one step's speeds (k,) of the robots that moved to the constrained-region sums."""
    counted = moving & in_region
    consecutive = counted & metrics.previous_in_region
    return metrics._replace(
        region_speed_sum=metrics.region_speed_sum + jnp.where(counted, speed, 0.0),
        region_speed_count=metrics.region_speed_count + counted.astype(jnp.int32),
        region_dspeed_sum=metrics.region_dspeed_sum
        + jnp.where(consecutive, jnp.abs(speed - metrics.previous_speed), 0.0),
        region_dspeed_count=metrics.region_dspeed_count + consecutive.astype(jnp.int32),
        previous_speed=jnp.where(moving, speed, metrics.previous_speed),
        previous_in_region=jnp.where(moving, in_region, metrics.previous_in_region),
    )


def update_robot_metrics(metrics: RunMetrics, step: Array, displacement: Array, moving: Array, in_region: Array,
                         newly_arrived: Array, goal_distance: Array, collided: Array) -> RunMetrics:
    """Add one control step to the many-robot metrics (all arguments (k,) but ``step`` ()):
    ``displacement`` [m] each robot's move over the step, counted where ``moving``; ``in_region`` at
    the step's end (counted where ``moving``); ``newly_arrived`` with its ``goal_distance`` [m];
    ``collided``: the robots in a collision this step (already masked by the run running)."""
    counted = moving & in_region
    return metrics._replace(
        robot_collided=metrics.robot_collided | collided,
        path_length=metrics.path_length + jnp.where(moving, displacement, 0.0),
        arrival_offset=jnp.where(newly_arrived, goal_distance, metrics.arrival_offset),
        region_entry_step=jnp.where(counted & (metrics.region_entry_step < 0), step, metrics.region_entry_step),
        region_last_step=jnp.where(counted, step, metrics.region_last_step),
    )


class RobotDiagnostics(NamedTuple):
    """What one robot's turn produced for the metrics (a step's stacks them, leading axis k): barrier
    value h [m^2] (the true scene's, whatever the sensor gave the controller), clearance to the static
    obstacles [m], whether the method's constraint was active / feasible (bool), the commanded force
    (3,) [N], the h the controller perceived [m^2] and its nearest point (3,) [m]."""

    barrier_value: Array
    static_clearance: Array
    constraint_active: Array
    constraint_feasible: Array
    force: Array
    perceived_value: Array
    nearest_point: Array


class StepScore(NamedTuple):
    """One control step of one run (k robots) as the rollout's score stage measures it at the step's end.

    Who took part: ``step`` () int32, the step's index; ``running`` () bool, the run was running at the
    step's start (and its plans were made); ``planning_failed`` (); ``moving`` (k,): on its way this step;
    ``controlled`` (k,): moving and flown by the method; ``replayed`` (k,): the scripted robot.
    What happened: ``non_finite`` () a state or command turned non-finite while the run was running;
    ``goal_distance`` (k,) [m]; ``newly_arrived``, ``arrived`` (k,); ``pair_distance`` (k, k) [m], the
    centre distances of the pairs of robots present (:data:`NO_DISTANCE` elsewhere); ``robot_collision``,
    ``obstacle_collision`` () (not yet masked by ``running``); ``robot_collided`` (k,), each robot of a
    colliding pair and each body into the static cloud (not yet masked); ``speed`` (k,) [m/s],
    ``in_region`` (k,) (in the constrained region), ``displacement`` (k,) [m], its move over the step;
    ``contact``: the step's :class:`lpjax.sim.contact.ContactStep` (tracking gaps, contact partners).
    """

    step: Array
    running: Array
    planning_failed: Array
    moving: Array
    controlled: Array
    replayed: Array
    non_finite: Array
    goal_distance: Array
    newly_arrived: Array
    arrived: Array
    pair_distance: Array
    robot_collision: Array
    obstacle_collision: Array
    robot_collided: Array
    speed: Array
    in_region: Array
    displacement: Array
    contact: ContactStep


def update_step_metrics(metrics: RunMetrics, score: StepScore, diagnostics: RobotDiagnostics, activated: Array,
                        control_dt: Array, stop_at_collision: bool) -> RunMetrics:
    """The run's metrics after one control step: ``score`` (:class:`StepScore`), the robots'
    ``diagnostics`` (:class:`RobotDiagnostics`, leading axis k), whether the controller's joint stage
    intervened (``activated`` (), counted in ``liveness_activations``), the control period
    ``control_dt`` [s]; ``stop_at_collision`` (static): a collision ends the run (else the run goes on
    and :func:`finalize` turns it into a collision, as the released code judged it afterwards)."""
    running, moving, controlled = score.running, score.moving, score.controlled
    collided = (score.robot_collision | score.obstacle_collision) & running
    first_collision = collided & ~(metrics.robot_collision | metrics.obstacle_collision)
    # the shared clock advances one control period per moving robot, in order
    order_rank = jnp.cumsum(moving.astype(metrics.clock.dtype))
    arrival_clock = metrics.clock + control_dt * order_rank
    agent_arrived = score.newly_arrived & ~score.replayed
    updated = update_region_metrics(metrics, score.speed, score.in_region, controlled)
    updated = update_robot_metrics(updated, score.step, score.displacement, controlled, score.in_region, agent_arrived,
                                   score.goal_distance, score.robot_collided & running)
    stopping = collided if stop_at_collision else jnp.asarray(False)
    status = next_status(metrics.status, score.non_finite, stopping, jnp.all(score.arrived | score.replayed),
                         score.planning_failed)
    collided_before = metrics.robot_collision | metrics.obstacle_collision
    status_event = (status != metrics.status) & ~collided_before
    return updated._replace(
        status=status,
        robot_collision=metrics.robot_collision | (score.robot_collision & running),
        obstacle_collision=metrics.obstacle_collision | (score.obstacle_collision & running),
        event_step=jnp.where(status_event | first_collision, score.step, metrics.event_step),
        arrival_step=jnp.where(agent_arrived, score.step, metrics.arrival_step),
        arrival_clock=jnp.where(agent_arrived, arrival_clock, metrics.arrival_clock),
        clock=metrics.clock + control_dt * jnp.sum(moving),
        min_robot_distance=jnp.where(
            running, jnp.minimum(metrics.min_robot_distance, jnp.min(score.pair_distance)), metrics.min_robot_distance
        ),
        min_obstacle_clearance=jnp.minimum(
            metrics.min_obstacle_clearance,
            jnp.min(jnp.where(controlled, diagnostics.static_clearance, NO_DISTANCE)),
        ),
        h_negative_steps=metrics.h_negative_steps
        + jnp.any(controlled & (diagnostics.barrier_value < 0)).astype(jnp.int32),
        liveness_activations=metrics.liveness_activations + activated.astype(jnp.int32),
        qp_infeasible_steps=metrics.qp_infeasible_steps
        + jnp.any(controlled & ~diagnostics.constraint_feasible).astype(jnp.int32),
        steps_run=metrics.steps_run + running.astype(jnp.int32),
        contact=update_contact(metrics.contact, score.step, score.contact, diagnostics.barrier_value,
                               diagnostics.constraint_feasible, diagnostics.constraint_active, controlled,
                               score.robot_collided & running, first_collision,
                               diagnostics.perceived_value, diagnostics.nearest_point),
    )


def next_status(status: Array, non_finite: Array, collided: Array, all_arrived: Array,
                planning_failed: Array | bool = False) -> Array:
    """Status after a step; only a running run changes, planning failure, then numerical failure first."""
    new = jnp.where(
        non_finite, NUMERICAL_FAILURE, jnp.where(collided, COLLISION, jnp.where(all_arrived, SUCCESS, RUNNING))
    )
    new = jnp.where(planning_failed, PLANNING_FAILURE, new)
    return jnp.where(status == RUNNING, new, status).astype(jnp.int32)


def finalize(metrics: RunMetrics) -> RunMetrics:
    """Close a run after the last step: still running means deadlock (timeout); a run that
    collided but was simulated on (no stop at collision) is a collision whatever came after,
    unless it failed numerically."""
    status = jnp.where(metrics.status == RUNNING, DEADLOCK, metrics.status)
    collided = metrics.robot_collision | metrics.obstacle_collision
    status = jnp.where(collided & ((status == SUCCESS) | (status == DEADLOCK)), COLLISION, status)
    return metrics._replace(status=status.astype(jnp.int32))
