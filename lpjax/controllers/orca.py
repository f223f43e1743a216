"""ORCA exactly as RVO2 computes it (:mod:`lpjax.baselines.orca`): every robot's ORCA velocity from
the step-start states (RVO2's simultaneous update; the static spheres as RVO2 polygon obstacles),
then each robot flies its velocity with the nominal velocity law F = Kd (v_orca - v) + m g e3. No
CBF: the barrier is still perceived, for the metrics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lpjax.baselines import orca as orca_lib
from lpjax.controllers.base import Command, Controller, Plan, RobotView, StepView


def joint(step: StepView, scenario, params, config) -> Plan:
    """The ORCA velocities (k, 2) [m/s] of the moving robots."""
    velocity = orca_lib.orca_velocity_command(
        step.states.position, step.states.velocity, scenario.goals, step.moving, scenario.orca_obstacles,
        params.orca, params.preferred_speed, params.taper_distance, config.orca_max_neighbors,
    ).velocity
    return Plan(velocity, jnp.asarray(False))


def command(view: RobotView, seen, plan: Plan, carry, scenario, params, config, inputs=None) -> Command:
    plant = params.plant
    force = orca_lib.velocity_tracking_force(plan.data[view.robot], view.state.velocity, params.nominal_gains,
                                             plant.mass, plant.gravity)
    return Command(force, jnp.asarray(False), jnp.asarray(True), carry)


def scenario_setup(cfg, scenario, centers: np.ndarray, radii: np.ndarray, dtype):
    """The static spheres (centres (M, 3), radii (M,) [m]) as RVO2 polygons of ``orca.polygon_sides``."""
    polygons = orca_lib.disc_polygons(centers[:, :2], radii, int(cfg.orca.polygon_sides)) if len(centers) else []
    obstacles = orca_lib.process_obstacles(polygons, dtype=np.dtype(dtype))
    return scenario._replace(orca_obstacles=jax.tree.map(jnp.asarray, obstacles))


CONTROLLER = Controller(name="orca", command=command, joint=joint, scenario_setup=scenario_setup,
                        doc="RVO2's ORCA velocity planner, flown by the nominal velocity law")
