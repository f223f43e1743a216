"""MPNet (Qureshi et al., T-RO 2020; :mod:`lpjax.baselines.mpnet`): each robot's path is planned on
the host before the rollout (:func:`host_inputs`: bidirectional neural growth, lazy contraction,
replanning; the other robots as static discs at their starts) and flown by pure pursuit through
the nominal LQR. A run with a robot that has no path ends at step 0 as ``planning_failure``.

Its data (``mpnet.*``): :class:`PursuitParams` (the lookahead; ``SimParams.method_params``) and
each run's :class:`PlannedPaths` (``RunInputs.method``); the planner's own settings are read on the
host by :func:`host_inputs`. It plans in the plane z = 0."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.baselines.mpnet.reference import path_tracking_reference
from lpjax.controllers.base import Command, Controller, RobotView
from lpjax.dynamics.nominal import nominal_force
from lpjax.sim.types import RunInputs
from lpjax.baselines.mpnet.planner import PlannerConfig, load_weights
from lpjax.baselines.mpnet.run_plans import disc_map_from_spheres, plan_runs, start_positions
from lpjax.config.schema import ConfigError


class PursuitParams(NamedTuple):
    """MPNet's dynamic parameters: ``lookahead`` () [m], the pure-pursuit lookahead along the path
    (``mpnet.lookahead``)."""

    lookahead: Array


class PlannedPaths(NamedTuple):
    """One run's planned paths, padded: ``states`` (k, P, 3) [m] and ``mask`` (k, P) bool (a robot
    without a path has ``RunInputs.planned`` False)."""

    states: Array
    mask: Array


def dynamic_params(cfg, dtype) -> PursuitParams:
    return PursuitParams(lookahead=jnp.asarray(float(cfg.mpnet.lookahead), dtype))


def command(view: RobotView, seen, plan, carry, scenario, params, config, inputs: RunInputs) -> Command:
    """The nominal LQR toward the path: its closest point, the pure-pursuit velocity along it."""
    robot, state, paths = view.robot, view.state, inputs.method
    on_path, path_velocity = path_tracking_reference(
        state.position, paths.states[robot], paths.mask[robot], params.nominal.preferred_speed,
        params.nominal.taper_distance, params.method_params.lookahead)
    force = nominal_force(state.position, state.velocity, on_path, path_velocity, jnp.zeros_like(on_path),
                          params.nominal_gains, params.plant.mass, params.plant.gravity)
    return Command(force, jnp.asarray(False), jnp.asarray(True), carry)


def host_inputs(cfg, scenario, centers: np.ndarray, radii: np.ndarray):
    """A callable (seeds, noises, nominal) -> :class:`~lpjax.sim.types.RunInputs` planning every robot of
    every run (:func:`lpjax.baselines.mpnet.run_plans.plan_runs`: the static spheres, centres (M, 3)
    and radii (M,) [m], cut by the flight plane; the other robots as static discs at their starts).
    Its ``stats`` dict accumulates ``plan_s`` (seconds spent planning), ``plans`` and ``failed``
    (robots; the runs that pad a chunk included)."""

    m = cfg.mpnet
    try:
        weights = load_weights(m.weights)
    except (FileNotFoundError, KeyError, ValueError) as error:
        raise ConfigError(f"mpnet.weights={m.weights!r}: {error}") from None
    starts = np.asarray(scenario.starts)
    static_map = disc_map_from_spheres(centers, radii, float(starts[0, 2]))
    planner = PlannerConfig(growth_steps=int(m.growth_steps), replan_rounds=int(m.replan_rounds), margin=float(m.margin))
    goals = np.asarray(scenario.goals, np.float64)
    dtype = starts.dtype
    stats = {"plan_s": 0.0, "plans": 0, "failed": 0}

    def plan(seeds, noises, nominal):
        positions = start_positions(scenario.starts, seeds, noises, nominal)
        plans = plan_runs(weights, static_map, positions, goals, seeds, planner, int(m.max_states),
                          float(cfg.sensor.robot_radius))
        stats["plan_s"] += plans.plan_s
        stats["plans"] += plans.planned.size
        stats["failed"] += int((~plans.planned).sum())
        runs, k = plans.planned.shape
        no_replay = np.zeros((runs, 1, k, 3), dtype)
        return RunInputs(plans.planned, no_replay, no_replay, PlannedPaths(plans.states.astype(dtype), plans.mask))

    plan.stats = stats
    return plan


CONTROLLER = Controller(name="mpnet", command=command, dynamic_params=dynamic_params, host_inputs=host_inputs,
                        planar_only=True, doc="MPNet paths planned at t = 0, flown by pure pursuit")
