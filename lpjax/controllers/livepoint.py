"""LivePoint (the paper's method): the point-cloud CBF-QP on the force, with the liveness step.

Each control step, from the step-start states (:func:`joint`): every pair of controlled robots is
tested for a deadlock-prone approach (the liveness measure below ``liveness.thresh``); a flagged
pair's joint speed is projected on the liveness set, and each robot's reference speed is scaled by
the factor that takes it there (``fidelity.perturbation=speed_reference``) or, in the released
code's way, its velocity is rescaled after every plant sub-step (``velocity_state``,
:func:`substep_filter`). With ``liveness.hold`` (:mod:`lpjax.liveness.hold`) a flagged pair goes
on acting, with the same yielder, until a release rule holds; the held pairs are the joint
stage's carry (:func:`joint_init`). With ``liveness.rule=set`` the flagged pairs' joint speed is
projected at once on the k-robot liveness set's cone of one ordering (:mod:`lpjax.liveness.robot_set`,
:func:`set_liveness_decision`) instead of pair by pair.

Each robot at its turn (:func:`command`): the nominal force of an LQR tracking the configured
reference (``fidelity.reference_trajectory``), then the closed-form QP min |F - F_nom|^2 subject to
the second-order CBF constraint of the perceived barrier (:func:`lpjax.barriers.point_cloud.force_cbf_constraint`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.barriers import braking as braking_lib
from lpjax.barriers import point_cloud as barrier_lib
from lpjax.barriers.composite import MULTI_EXTRA_SPHERES, concatenate_rows, slice_rows
from lpjax.liveness import detour as detour_lib
from lpjax.liveness import hold as liveness_hold
from lpjax.liveness import robot_set as liveness_set
from lpjax.controllers.base import Command, Controller, Plan, RobotView, StepView, no_carry
from lpjax.liveness.pairwise import (
    deadlock_flag, project_to_cone, project_to_liveness_set, speed_scale, velocity_state_perturbation,
)
from lpjax.dynamics.nominal import goal_velocity_reference, nominal_force, rebuilt_cosine_reference
from lpjax.sensing.perception import Perception
from lpjax.dynamics.plant import QuadState
from lpjax.solvers.active_set import solve_active_set_qp
from lpjax.solvers.closed_form import solve_halfspace_qp
from lpjax.scenarios.scene import Scenario
from lpjax.sim.types import SimConfig, SimParams


class LivenessDecision(NamedTuple):
    """The liveness step's outcome for one control step of one run (k robots).

    flagged (): any pair flagged; speed_factor (k,): factor on each robot's reference speed
    (``perturbation="speed_reference"``); yields (k,) bool: the robot yields in a flagged pair;
    partner (k,) int: the partner it yields to (the slowest such one), whose current speed the
    velocity-state perturbation reads; yield_weight (k,) in [0, 1]: with ``SimConfig.relax`` how much
    the robot yields (:func:`relaxed_liveness_decision`), else None.
    """

    flagged: Array
    speed_factor: Array
    yields: Array
    partner: Array
    yield_weight: Array | None = None


def nominal_force_command(robot, state: QuadState, speed_factor, reference_time, stale_start, scenario: Scenario,
                            params: SimParams, config: SimConfig, positions=None, present=None) -> Array:
    """LivePoint's nominal force (3,) [N]: LQR tracking of the configured reference
    (``fidelity.reference_trajectory``), its speed scaled by the liveness factor; with
    ``liveness.detour=right`` the goal-velocity reference turned right around robots ahead
    (:mod:`lpjax.liveness.detour`; ``positions`` (k, 3), ``present`` (k,): where the robot sees the others)."""
    goal = scenario.goals[robot]
    if config.fidelity.reference_trajectory == "goal_velocity":
        reference_position = state.position
        reference_velocity = goal_velocity_reference(
            state.position, goal, params.nominal.preferred_speed * speed_factor, params.nominal.taper_distance
        )
        if config.liveness.detour == "right" and positions is not None:
            angle = detour_lib.detour_angle(robot, state.position, reference_velocity, positions, present,
                                            params.liveness.detour_distance, params.liveness.detour_angle)
            reference_velocity = detour_lib.turn_right(reference_velocity, angle)
        reference_acceleration = jnp.zeros_like(state.position)
    else:
        reference_position, reference_velocity, reference_acceleration = rebuilt_cosine_reference(
            reference_time, stale_start, goal, params.nominal.reference_end_time,
            params.nominal.reference_horizon_divisor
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


def _flags_and_roles(states: QuadState, moving: Array, params: SimParams, config: SimConfig):
    """The detection over all pairs and the paper's roles: flag (k, k) bool (flagged valid pairs),
    pair (k, k) bool (both moving, i != j), roles (k, k) bool ([i, j]: i would yield to j), speed
    (k,) [m/s], new_speed (k, k) [m/s] (robot i's projected speed in pair [i, j])."""
    k = states.position.shape[0]
    relative_position = states.position[None, :, :] - states.position[:, None, :]  # [i, j] = p_j - p_i
    relative_velocity = states.velocity[None, :, :] - states.velocity[:, None, :]
    flag = jax.vmap(
        jax.vmap(
            lambda dp, dv: deadlock_flag(
                dp,
                dv,
                params.liveness.thresh,
                params.liveness.epsilon,
                config.fidelity.liveness_fold,
                config.fidelity.liveness_approaching_only,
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
    if config.fidelity.yielding_robot == "slower":
        projection = project_to_liveness_set(speed[low], speed[high], params.liveness.zeta)
        new_low, new_high = projection.speeds[0], projection.speeds[1]
        low_yields = projection.yielding == 0
    else:
        new_high, new_low = project_to_cone(speed[high], speed[low], params.liveness.zeta)
        low_yields = jnp.ones_like(flag)
    new_speed = jnp.where(is_low, new_low, new_high)
    return flag, pair, is_low == low_yields, speed, new_speed


def liveness_decision(states: QuadState, moving: Array, params: SimParams, config: SimConfig) -> LivenessDecision:
    """The paper's liveness step from the states at step start, for all pairs of moving robots.

    A flagged pair's joint speed is projected on the liveness set; which robot yields is
    ``config.fidelity.yielding_robot``: ``"slower"`` (the nearest point of either cone; ties -> lower
    index) or ``"lower_index"`` (the released code: the lower index always yields). A robot in
    several flagged pairs takes the smallest factor (it yields to anyone it must yield to).
    Memoryless: ``liveness.hold`` is :func:`liveness_step`'s.
    """
    flag, _, roles, speed, new_speed = _flags_and_roles(states, moving, params, config)
    factor = speed_scale(new_speed, speed[:, None], params.liveness.speed_floor)
    factor = jnp.min(jnp.where(flag, factor, jnp.inf), axis=1)
    factor = jnp.where(jnp.isfinite(factor), factor, 1.0)
    yields_to = flag & roles
    partner = jnp.argmin(jnp.where(yields_to, speed[None, :], jnp.inf), axis=1)
    return LivenessDecision(jnp.any(flag), factor, jnp.any(yields_to, axis=1), partner)


def set_liveness_decision(states: QuadState, moving: Array, params: SimParams, config: SimConfig) -> LivenessDecision:
    """``liveness.rule=set``: the same flags as :func:`liveness_decision`; the joint speed (k,) of all
    robots is projected on the cone of the k-robot liveness set that orders them faster first (ties:
    the lower index yields; ``fidelity.yielding_robot=lower_index``: by index), exactly
    (:func:`lpjax.liveness.robot_set.project`). Each robot in a flagged pair scales its reference speed by
    s'_i / s_i (:func:`lpjax.liveness.pairwise.speed_scale`), the others by 1; ``yields``: the robot is after
    a flagged partner in the ordering, ``partner``: the slowest such partner.
    """
    flag, _, _, speed, _ = _flags_and_roles(states, moving, params, config)
    by = "speed" if config.fidelity.yielding_robot == "slower" else "index"
    projection = liveness_set.project(speed, flag, params.liveness.zeta, by)
    factor = speed_scale(projection.speeds, speed, params.liveness.speed_floor)
    factor = jnp.where(jnp.any(flag, axis=1), factor, 1.0)
    yields_to = projection.leads.T  # [i, j]: j before i in a flagged pair
    partner = jnp.argmin(jnp.where(yields_to, speed[None, :], jnp.inf), axis=1)
    return LivenessDecision(jnp.any(flag), factor, jnp.any(yields_to, axis=1), partner)


def relaxed_liveness_decision(states: QuadState, moving: Array, presence: Array | None, params: SimParams,
                              config: SimConfig) -> LivenessDecision:
    """The liveness step with the threshold relaxed (``SimConfig.relax``, :mod:`lpjax.sim.relax`).

    Pair (i, j) acts with weight w = sigmoid((ell_thresh - ell) / T) (T = ``params.sensitivity.liveness_temperature``
    [rad]; times the hard approach test with ``liveness_approaching_only``, which switches where
    ell = pi/2, w ~ 0 there; times both robots' ``presence`` (k,), or 1 if None) instead of the flag
    ell <= ell_thresh. Robot i's reference-speed factor is prod_j (1 + w_ij (f_ij - 1)), f_ij the
    hard step's factor in pair (i, j) (its roles, hence who yields, stay the hard rule's);
    ``yield_weight`` 1 - prod_j (1 - w_ij [i yields to j]) blends the velocity-state perturbation.
    ``flagged``, ``yields`` and ``partner`` are the hard step's (the metrics count its activations).
    """
    flag, pair, roles, speed, new_speed = _flags_and_roles(states, moving, params, config)
    geometry = liveness_hold.pair_geometry(states.position, states.velocity, params.liveness.epsilon,
                                           config.fidelity.liveness_fold)
    weight = jax.nn.sigmoid((params.liveness.thresh - geometry.angle) / params.sensitivity.liveness_temperature)
    if config.fidelity.liveness_approaching_only:
        weight = jnp.where(geometry.approach < 0, weight, 0.0)
    weight = jnp.where(pair, weight, 0.0)
    if presence is not None:
        weight = weight * presence[:, None] * presence[None, :]
    factor = speed_scale(new_speed, speed[:, None], params.liveness.speed_floor)
    speed_factor = jnp.prod(1.0 + weight * (factor - 1.0), axis=1)
    yield_weight = 1.0 - jnp.prod(1.0 - jnp.where(roles, weight, 0.0), axis=1)
    yields_to = flag & roles
    # the partner of the velocity-state perturbation: the heaviest pair it yields in (hard: the slowest flagged)
    partner = jnp.argmax(jnp.where(roles & pair, weight, -1.0), axis=1)
    return LivenessDecision(jnp.any(flag), speed_factor, jnp.any(yields_to, axis=1), partner, yield_weight)


def liveness_step(states: QuadState, moving: Array, held, params: SimParams, config: SimConfig):
    """The liveness step with ``config.liveness.hold``: (:class:`LivenessDecision`, the next held state).

    ``held``: the joint-stage carry, a :class:`lpjax.liveness.hold.HoldState` ((k, k) roles of the
    held pairs), or ``()`` with ``liveness_hold="none"``, where this is :func:`liveness_decision`
    (:func:`set_liveness_decision` with ``liveness_rule="set"``) and ``held`` is passed on
    unchanged. Otherwise the pairs held from earlier steps keep acting, with their roles, until ``liveness.hold``'s release rule holds; the factors of every acting
    pair are recomputed from the current speeds with its roles (:mod:`lpjax.liveness.hold`).
    ``flagged``: any pair acts (flagged now or held).
    """
    if config.liveness.hold == "none":
        decide = set_liveness_decision if config.liveness.rule == "set" else liveness_decision
        return decide(states, moving, params, config), held
    flag, pair, roles, speed, _ = _flags_and_roles(states, moving, params, config)
    geometry = liveness_hold.pair_geometry(states.position, states.velocity, params.liveness.epsilon,
                                           config.fidelity.liveness_fold)
    pairs, factor, partner, next_held = liveness_hold.hold_step(
        held, flag, roles, pair, geometry, speed, config.liveness.hold, params.liveness.zeta,
        params.liveness.speed_floor, params.liveness.release_thresh, params.liveness.release_distance,
        config.fidelity.liveness_approaching_only)
    decision = LivenessDecision(jnp.any(pairs.active), factor, jnp.any(pairs.active & pairs.yields, axis=1), partner)
    return decision, next_held


def joint_init(config: SimConfig, dtype):
    """The joint stage's carry: the held pairs (:class:`lpjax.liveness.hold.HoldState`) with a
    liveness hold, else ``()`` (the paper's step keeps no state)."""
    if config.controller.liveness and config.liveness.hold != "none":
        return liveness_hold.initial_state(config.num_robots)
    return no_carry(config, dtype)


def no_liveness(k: int, dtype) -> LivenessDecision:
    """The decision of a step without a liveness step: nothing flagged, every factor 1."""
    return LivenessDecision(jnp.asarray(False), jnp.ones((k,), dtype), jnp.zeros((k,), bool), jnp.zeros((k,), jnp.int32))


def joint(step: StepView, scenario: Scenario, params: SimParams, config: SimConfig) -> Plan:
    """The liveness step (``config.controller.liveness``, with ``config.liveness.hold``) for the controlled
    robots; data: a :class:`LivenessDecision` whose ``speed_factor`` is 1 unless the perturbation
    acts on the speed reference; carry: the held pairs (``step.carry`` in, see :func:`joint_init`)."""
    k = config.num_robots
    dtype = step.states.position.dtype
    held = step.carry
    # lpjax.sim.relax's smooth threshold
    if config.controller.liveness and config.relax and config.liveness.hold == "none":
        decision = relaxed_liveness_decision(step.states, step.controlled, step.presence, params, config)
        decision = decision._replace(flagged=decision.flagged & step.running)
    elif config.controller.liveness:
        decision, held = liveness_step(step.states, step.controlled, held, params, config)
        decision = decision._replace(flagged=decision.flagged & step.running)
    else:
        decision = no_liveness(k, dtype)
    if config.fidelity.perturbation != "speed_reference":
        decision = decision._replace(speed_factor=jnp.ones((k,), dtype))
    return Plan(decision, decision.flagged, held)


def joint_without_liveness(step: StepView, scenario: Scenario, params: SimParams, config: SimConfig) -> Plan:
    """LoL's joint stage: no liveness step whatever ``config.controller.liveness`` says."""
    decision = no_liveness(config.num_robots, step.states.position.dtype)
    return Plan(decision, decision.flagged, step.carry)


def command(view: RobotView, seen: Perception, plan: Plan, carry, scenario: Scenario, params: SimParams,
            config: SimConfig, inputs=None) -> Command:
    """The nominal force, its reference speed scaled by the liveness factor, filtered by the CBF-QP.

    The constraint: the nearest-point barrier's one row (``cbf.barrier=nearest``, the paper's), or the
    rows perception built (``seen.rows``: the soft-min's one row, or ``multi``'s m rows), with the other
    robots' velocities in h' and h'' under ``cbf.neighbor_motion=velocity`` (or their approach over a
    step added to delta under ``margin``)
    (:func:`lpjax.barriers.point_cloud.force_cbf_rows`). One row: the closed-form QP; several: the exact active-set QP
    (:mod:`lpjax.solvers.active_set`), whose infeasible steps count in ``qp_infeasible_steps``."""
    plant = params.plant
    if config.cbf.in_plane:  # the derivatives of h on the clamped plane z = 0
        seen = seen._replace(barrier=barrier_lib.barrier_in_plane(seen.barrier),
                             rows=None if seen.rows is None else barrier_lib.rows_in_plane(seen.rows))
    force_nominal = nominal_force_command(view.robot, view.state, plan.data.speed_factor[view.robot], view.clock,
                                          view.previous_position, scenario, params, config, view.positions,
                                          view.present)
    if config.cbf.barrier == "braking":  # first-order rows on the stopping segments (lpjax.barriers.braking)
        rows = braking_lib.braking_rows(view.robot, view.state.position, view.state.velocity, view.positions,
                                        view.velocities, view.present, scenario, params.cbf.delta,
                                        params.sensor.robot_radius, params.cbf.braking_rate, params.cbf.alpha1,
                                        plant.mass, plant.gravity, config.cbf.multi_count, config.cbf.robot_rows)
        normals, offsets = rows.normals, rows.offsets
        if config.cbf.in_plane:
            normals = normals * jnp.array([1.0, 1.0, 0.0], normals.dtype)
        qp = solve_active_set_qp(force_nominal, normals, offsets)
        # no force meets every row (some h < 0 already): brake, the action that lowers no h
        braking = braking_lib.braking_force(view.state.velocity, params.cbf.braking_rate, plant.mass, plant.gravity)
        return Command(jnp.where(qp.feasible, qp.solution, braking), qp.active, qp.feasible, carry)
    if seen.rows is None:
        normal, offset = barrier_lib.force_cbf_constraint(seen.barrier, view.state.velocity, plant.mass,
                                                          plant.gravity, params.cbf.alpha0, params.cbf.alpha1)
        qp = solve_halfspace_qp(force_nominal, normal, offset)
        return Command(qp.solution, qp.active, qp.feasible, carry)
    owner_velocities = None
    rows = seen.rows
    if config.cbf.neighbor_motion == "margin":  # points fixed, delta grown by the neighbour's approach
        rows = barrier_lib.neighbor_margin_rows(rows, view.velocities, params.cbf.delta, params.sim.control_dt)
    elif config.cbf.neighbor_motion != "none":  # the robots' velocities, then the static obstacles' (zero)
        owner_velocities = jnp.concatenate([view.velocities, jnp.zeros((1, 3), view.velocities.dtype)])
    if config.cbf.barrier in barrier_lib.ROW_BARRIERS and config.cbf.multi_order == "urgency":  # perception built m + extra candidates
        candidates = config.cbf.multi_count + MULTI_EXTRA_SPHERES
        ranked = barrier_lib.most_urgent_rows(slice_rows(rows, 0, candidates), view.state.velocity, owner_velocities,
                                              params.cbf.alpha1, config.cbf.multi_count)
        # the robots' own rows (cbf.robot_rows) follow the ranked ones, all kept
        rows = concatenate_rows(ranked, slice_rows(rows, candidates, candidates + config.cbf.robot_rows))
    normals, offsets = barrier_lib.force_cbf_rows(rows, view.state.velocity, owner_velocities, plant.mass,
                                                  plant.gravity, params.cbf.alpha0, params.cbf.alpha1,
                                                  reciprocal=config.cbf.neighbor_motion == "reciprocal",
                                                  braking_split=config.cbf.neighbor_motion == "reciprocal_braking")
    if normals.shape[0] == 1:
        qp = solve_halfspace_qp(force_nominal, normals[0], offsets[0])
    else:
        qp = solve_active_set_qp(force_nominal, normals, offsets)
    force, feasible = qp.solution, qp.feasible
    if config.cbf.infeasible == "braking_split" and config.cbf.neighbor_motion == "reciprocal":
        # rows in conflict: the same rows with the braking split, which braking meets while every h >= 0
        split_normals, split_offsets = barrier_lib.force_cbf_rows(
            rows, view.state.velocity, owner_velocities, plant.mass, plant.gravity, params.cbf.alpha0,
            params.cbf.alpha1, braking_split=True)
        split = solve_active_set_qp(force_nominal, split_normals, split_offsets)
        force = jnp.where(feasible, force, split.solution)
        feasible = feasible | split.feasible
    if config.cbf.neighbor_motion == "reciprocal_braking" or config.cbf.infeasible == "braking_split":
        # rows in conflict (some h < 0): brake at alpha1, which lowers no h
        braking = braking_lib.braking_force(view.state.velocity, params.cbf.alpha1, plant.mass, plant.gravity)
        force = jnp.where(feasible, force, braking)
    return Command(force, qp.active, feasible, carry)


def substep_filter(view: RobotView, plan: Plan, params: SimParams, config: SimConfig):
    """The released code's perturbation (``fidelity.perturbation=velocity_state``): a yielding robot's
    velocity is rescaled to 1/zeta of its partner's speed after every sub-step. None otherwise."""
    if config.fidelity.perturbation != "velocity_state" or not config.controller.liveness:
        return None
    decision = plan.data
    perturbed = decision.yields[view.robot]
    partner_speed = jnp.linalg.norm(view.velocities[decision.partner[view.robot]])

    def after_substep(sub: QuadState) -> QuadState:
        scaled = velocity_state_perturbation(sub.velocity, partner_speed, params.liveness.zeta)
        if decision.yield_weight is not None:  # SimConfig.relax: blended by how much the robot yields
            return sub._replace(velocity=sub.velocity + decision.yield_weight[view.robot] * (scaled - sub.velocity))
        return sub._replace(velocity=jnp.where(perturbed, scaled, sub.velocity))

    return after_substep


CONTROLLER = Controller(
    name="livepoint", command=command, joint=joint, joint_init=joint_init, reads_barrier_derivatives=True,
    reads_point_cloud=True, point_cloud_cbf=True, liveness_step="optional", substep_filter=substep_filter,
    doc="point-cloud CBF-QP with the liveness step (LivePoint)")
