"""ORCA exactly as RVO2 computes it (:mod:`lpjax.baselines.orca`): every robot's ORCA velocity from
the step-start states (RVO2's simultaneous update; the static spheres as RVO2 polygon obstacles),
then each robot flies its velocity with the nominal velocity law F = Kd (v_orca - v) + m g e3. No
CBF: the barrier is still perceived, for the metrics.

Its data (``orca.*``): :class:`ORCAConfig` (static, ``SimConfig.method_config``), RVO2's agent
parameters :class:`lpjax.baselines.orca.ORCAParams` (``SimParams.method_params``) and the static
spheres as RVO2 polygon obstacles (``Scenario.method``). It plans in the plane z = 0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from lpjax.baselines import orca as orca_lib
from lpjax.controllers.base import Command, Controller, Plan, RobotView, StepView


@dataclasses.dataclass(frozen=True)
class ORCAConfig:
    """ORCA's static settings: ``max_neighbors``, the agent-line slots of each robot (``orca.max_neighbors``)."""

    max_neighbors: int = 10


def static_config(cfg) -> ORCAConfig:
    return ORCAConfig(max_neighbors=int(cfg.orca.max_neighbors))


def dynamic_params(cfg, dtype) -> orca_lib.ORCAParams:
    """RVO2's agent parameters (``orca.*``; the colliding-pair horizon is the control period)."""
    o = cfg.orca
    return orca_lib.make_params(len(cfg.scenario.starts), radius=float(o.radius), max_speed=float(o.max_speed),
                                neighbor_dist=float(o.neighbor_dist), time_horizon=float(o.time_horizon),
                                time_step=float(cfg.sim.control_dt), time_horizon_obst=float(o.time_horizon_obst),
                                dtype=dtype)


def joint(step: StepView, scenario, params, config) -> Plan:
    """The ORCA velocities (k, 2) [m/s] of the moving robots."""
    velocity = orca_lib.orca_velocity_command(
        step.states.position, step.states.velocity, scenario.goals, step.moving, scenario.method,
        params.method_params, params.nominal.preferred_speed, params.nominal.taper_distance,
        config.method_config.max_neighbors,
    ).velocity
    return Plan(velocity, jnp.asarray(False))


def command(view: RobotView, seen, plan: Plan, carry, scenario, params, config, inputs=None) -> Command:
    plant = params.plant
    force = orca_lib.velocity_tracking_force(plan.data[view.robot], view.state.velocity, params.nominal_gains,
                                             plant.mass, plant.gravity)
    return Command(force, jnp.asarray(False), jnp.asarray(True), carry)


def scenario_setup(cfg, scenario, centers: np.ndarray, radii: np.ndarray, dtype) -> orca_lib.Obstacles:
    """The static spheres (centres (M, 3), radii (M,) [m]) as RVO2 polygons of ``orca.polygon_sides``."""
    polygons = orca_lib.disc_polygons(centers[:, :2], radii, int(cfg.orca.polygon_sides)) if len(centers) else []
    obstacles = orca_lib.process_obstacles(polygons, dtype=np.dtype(dtype))
    return jax.tree.map(jnp.asarray, obstacles)


CONTROLLER = Controller(name="orca", command=command, joint=joint, static_config=static_config,
                        dynamic_params=dynamic_params, scenario_setup=scenario_setup, planar_only=True,
                        doc="RVO2's ORCA velocity planner, flown by the nominal velocity law")
