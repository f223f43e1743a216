"""MPNet (Qureshi et al., T-RO 2020; :mod:`lpjax.baselines.mpnet`): each robot's path is planned on
the host before the rollout (:func:`host_inputs`: bidirectional neural growth, lazy contraction,
replanning; the other robots as static discs at their starts) and flown by pure pursuit through
the nominal LQR. A run with a robot that has no path ends at step 0 as ``planning_failure``."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from lpjax.baselines.mpnet.reference import path_tracking_reference
from lpjax.controllers.base import Command, Controller, RobotView
from lpjax.dynamics.nominal import nominal_force
from lpjax.sim.types import RunInputs


def command(view: RobotView, seen, plan, carry, scenario, params, config, inputs: RunInputs) -> Command:
    """The nominal LQR toward the path: its closest point, the pure-pursuit velocity along it."""
    robot, state = view.robot, view.state
    on_path, path_velocity = path_tracking_reference(
        state.position, inputs.path_states[robot], inputs.path_mask[robot], params.preferred_speed,
        params.taper_distance, params.path_lookahead)
    force = nominal_force(state.position, state.velocity, on_path, path_velocity, jnp.zeros_like(on_path),
                          params.nominal_gains, params.plant.mass, params.plant.gravity)
    return Command(force, jnp.asarray(False), jnp.asarray(True), carry)


def host_inputs(cfg, scenario, centers: np.ndarray, radii: np.ndarray):
    """A callable (seeds, noises, nominal) -> :class:`~lpjax.sim.types.RunInputs` planning every robot of
    every run (:func:`lpjax.baselines.mpnet.run_plans.plan_runs`: the static spheres, centres (M, 3)
    and radii (M,) [m], cut by the flight plane; the other robots as static discs at their starts).
    Its ``stats`` dict accumulates ``plan_s`` (seconds spent planning), ``plans`` and ``failed``
    (robots; the runs that pad a chunk included)."""
    from lpjax.baselines.mpnet.planner import PlannerConfig, load_weights
    from lpjax.baselines.mpnet.run_plans import disc_map_from_spheres, plan_runs, start_positions
    from lpjax.config.schema import ConfigError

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
        return RunInputs(plans.states.astype(dtype), plans.mask, plans.planned, no_replay, no_replay)

    plan.stats = stats
    return plan


CONTROLLER = Controller(name="mpnet", command=command, host_inputs=host_inputs,
                        doc="MPNet paths planned at t = 0, flown by pure pursuit")
