"""The multi-robot rollout: one run's control steps in one loop (batch it with vmap).

Each control step (period ``control_dt``, default 0.02 s) is the same list of stages whatever
the method (``config.method``, a :class:`lpjax.controllers.base.Controller`), each a function of
:mod:`lpjax.sim.stages` under its own ``jax.named_scope``:

1. **plan** (:func:`lpjax.sim.stages.plan`): the controller's joint stage from the step-start states of
   all robots (for example a liveness step over all pairs, or velocities planned for all robots at
   once), with its run-level carry (``RolloutCarry.joint``, from the controller's ``joint_init``);
2. **per robot** (:func:`lpjax.sim.stages.order`), every robot still on its way in the configured order
   (``order="sequential"``, the paper's: robot i sees the robots before it at their new states;
   ``"simultaneous"``: all see the step-start states; ``stale_neighbors``: each other robot one move
   late): **perceive** (:func:`lpjax.sim.stages.perceive`, :func:`lpjax.sensing.perception.perceive`:
   the barrier from its point cloud and the static clearance), **command** (the controller's force),
   **track** (the force-tracking thrust and moment) and **integrate** the plant for ``substeps`` RK4
   sub-steps; a scripted robot (``replayed_robot``) then takes its recorded state;
3. **score** (:func:`lpjax.sim.stages.score`): arrival (within ``arrival_radius`` of the goal: frozen and
   removed from the others' clouds), collision (centre distance below ``collision_distance``, or a body
   reaching into the static obstacles) and numerical faults; then the metrics accumulate
   (:func:`lpjax.sim.metrics.update_step_metrics`). A finished run is masked: its states no longer change.

One loop driver, :func:`drive`, runs the steps for every use: the rollout (a ``while_loop`` that exits
when the run has ended, or a fixed-length ``scan``), the recorder (``SimConfig.record``: the scan keeps
a :class:`StepRecord` per step) and the gradient mode (:func:`lpjax.studies.sensitivity.traced_rollout`:
the scan with each step under ``jax.checkpoint`` and its own per-step output).

With ``SimConfig.relax`` (``sensitivity.relax``, the gradient mode's: :mod:`lpjax.sim.relax`) what moves
is decoupled from what is scored: the robots fly on after arrival (fading from the others' view) and
after the run's end, the liveness threshold is a sigmoid; arrival, collisions and the metrics are
scored as without it. Off (the default), none of that code is traced.

Static configuration (:class:`~lpjax.sim.types.SimConfig`, hashable) selects code paths and shapes;
everything in :class:`~lpjax.sim.types.SimParams` is a traced array, so a sweep over it never recompiles.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax import controllers
from lpjax.dynamics.geometry import safe_norm
from lpjax.dynamics.plant import rest_state
from lpjax.scenarios.scene import Scenario
from lpjax.sensing import sensors as sensors_lib
from lpjax.sim import metrics as metrics_lib
from lpjax.sim import relax as relax_lib
from lpjax.sim import stages
from lpjax.sim.metrics import RobotDiagnostics  # noqa: F401 (re-exported)
from lpjax.sim.stages import RolloutCarry, robot_command, view_positions  # noqa: F401 (re-exported)
from lpjax.sim.types import RunInputs, SimConfig, SimParams, empty_inputs  # noqa: F401 (re-exported)


class StepRecord(NamedTuple):
    """Per-step output, kept only when ``SimConfig.record``: positions, velocities (k, 3),
    barrier values (k,), liveness flag (), arrived (k,), status ()."""

    position: Array
    velocity: Array
    barrier_value: Array
    liveness_flag: Array
    arrived: Array
    status: Array


def control_step(carry: RolloutCarry, scenario: Scenario, params: SimParams, config: SimConfig,
                 inputs: RunInputs | None = None):
    """One control step of one run: :mod:`lpjax.sim.stages` in order; returns the new carry and the
    step's :class:`StepRecord` (None unless ``config.record``).

    ``inputs``: the run's :class:`~lpjax.sim.types.RunInputs` (what the method prepared on the host, the replayed trajectory).
    """
    if inputs is None:
        inputs = empty_inputs(carry.states.position)
    context = stages.step_context(carry, params, config, inputs)
    plan = stages.plan(carry, context, scenario, params, config)
    turns = stages.order(carry, plan, context, scenario, params, config)
    scored = stages.score(carry, turns, context, scenario, params, config)
    with jax.named_scope("metrics"):
        metrics = metrics_lib.update_step_metrics(carry.metrics, scored, turns.diagnostics, plan.activated,
                                                  params.sim.control_dt, config.fidelity.stop_at_collision)
    # like the states, an ended run's joint carry no longer changes
    joint_carry = jax.tree.map(lambda n, o: jnp.where(context.flying, n, o), plan.carry, carry.joint)
    crossing = carry.crossing
    if config.relax:
        previous_distance = jnp.linalg.norm(carry.states.position - scenario.goals, axis=-1)
        crossing = relax_lib.update_crossing(crossing, previous_distance, scored.goal_distance,
                                             params.metrics.arrival_radius, context.step_start, params.sim.control_dt)
    sensor_carry = carry.sensor
    if sensors_lib.needs_carry(config.sensor):  # the history moves on by this step's start positions
        sensor_carry = sensors_lib.advance_carry(sensor_carry, carry.states.position)
    new_carry = RolloutCarry(turns.state, carry.states.position, scored.arrived, metrics, carry.step + 1,
                             turns.controller, joint_carry, crossing, sensor_carry)
    record = None
    if config.record:
        record = StepRecord(turns.state.position, turns.state.velocity, turns.diagnostics.barrier_value,
                            plan.activated, scored.arrived, metrics.status)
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


def drive(carry: RolloutCarry, step: Callable[[RolloutCarry], tuple[RolloutCarry, Any]], config: SimConfig,
          per_step: Callable[[RolloutCarry, RolloutCarry], Any] | None = None,
          checkpoint_policy: Callable | None = None) -> tuple[RolloutCarry, Any]:
    """The one loop over a run's control steps: ``step`` (carry -> (next carry, the step's record or
    None), e.g. :func:`control_step` with its other arguments bound) from ``carry`` for ``config.sim.steps``
    steps. Returns the last carry and the per-step outputs stacked over steps (leading axis
    ``config.sim.steps``; None when nothing is kept).

    Kept per step: ``per_step(carry before, carry after)`` where given (the gradient mode's trace),
    else the step's own record (:class:`StepRecord`, with ``config.record``). With nothing kept and
    ``config.sim.early_exit`` the loop is a ``while_loop`` that stops at the run's end: an ended run's
    carry no longer changes (every update is masked by its status), so stopping there gives the same
    metrics and states (with ``SimConfig.relax`` the same metrics: the relaxed robots fly on,
    unscored); batched by vmap, it runs until every run of the batch has ended -- the batch stops
    early when all its runs collide or arrive. Otherwise a fixed-length ``scan`` (per-step outputs,
    reverse-mode differentiation). ``checkpoint_policy``: each step under ``jax.checkpoint`` with this
    policy (``jax.checkpoint_policies``; the backward pass then stores one carry per step and
    recomputes the step's inside from it); None: no checkpoint.
    """
    if checkpoint_policy is not None:
        step = jax.checkpoint(step, prevent_cse=False, policy=checkpoint_policy)  # inside a loop: no CSE to prevent
    if per_step is None and config.sim.early_exit and not config.record:
        def unfinished(carry):
            return (carry.step < config.sim.steps) & (carry.metrics.status == metrics_lib.RUNNING)

        return jax.lax.while_loop(unfinished, lambda c: step(c)[0], carry), None

    def body(carry, _):
        next_carry, record = step(carry)
        return next_carry, record if per_step is None else per_step(carry, next_carry)

    return jax.lax.scan(body, carry, None, length=config.sim.steps)


def prepared_inputs(positions: Array, scenario: Scenario, params: SimParams, config: SimConfig,
                    inputs: RunInputs | None = None) -> RunInputs:
    """The run's :class:`~lpjax.sim.types.RunInputs` from rest at ``positions`` (k, 3): ``inputs``
    (default :func:`~lpjax.sim.types.empty_inputs`; a planner's paths come from the host) with what a
    controller's ``prepare`` hook fills in inside the program (a replayed robot's recording, simulated
    by :func:`rollout`)."""
    controller = controllers.get(config.method)
    inputs = empty_inputs(positions) if inputs is None else inputs
    if controller.prepare is not None:
        inputs = controller.prepare(positions, scenario, params, config, inputs, rollout)
    return inputs


def rollout(positions: Array, scenario: Scenario, params: SimParams, config: SimConfig,
            inputs: RunInputs | None = None, seed: Array | int = 0):
    """Simulate one run from rest at ``positions`` (k, 3) for ``config.sim.steps`` control steps
    (:func:`drive`: with ``config.sim.early_exit`` and nothing recorded, until the run ends).

    ``inputs``: the run's :class:`~lpjax.sim.types.RunInputs` (:func:`prepared_inputs`). ``seed``: the
    run's own seed (uint32), from which the sensor's random draws derive
    (:func:`lpjax.sensing.sensors.sensor_key`). Returns ``(metrics, final_states, records)``;
    ``records`` stacks :class:`StepRecord` over steps when ``config.record`` (else None).
    """
    inputs = prepared_inputs(positions, scenario, params, config, inputs)
    carry = initial_carry(positions, config, seed, scenario.goals)
    carry, records = drive(carry, lambda c: control_step(c, scenario, params, config, inputs), config)
    return metrics_lib.finalize(carry.metrics), carry.states, records
