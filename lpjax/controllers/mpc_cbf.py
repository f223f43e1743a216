"""MPC-CBF (Zeng, Zhang, Sreenath, ACC 2021; :mod:`lpjax.baselines.mpc_cbf`): each robot solves a
DCBF MPC on the planar double integrator (the static spheres and the other robots as discs, the
others predicted at constant velocity) by a fixed number of SQP iterations, warm-started from its
previous solution (the controller carry); u_0 is flown as the force F = m (u_0, 0) + m g e3.

Its data (``mpc.*``): :class:`lpjax.baselines.mpc_cbf.MPCConfig` (static: horizon, iteration
counts; ``SimConfig.method_config``), :class:`lpjax.baselines.mpc_cbf.MPCParams` (the weights,
limits and radii; ``SimParams.method_params``) and the static spheres as discs (``Scenario.method``).
It plans in the plane z = 0."""

from __future__ import annotations

import jax.numpy as jnp

from lpjax.baselines import mpc_cbf as mpc_lib
from lpjax.controllers.base import Command, Controller, RobotView
from lpjax.dynamics.plant import QuadState
from lpjax.scenarios.scene import Scenario
from lpjax.sim.types import SimConfig, SimParams


def static_config(cfg) -> mpc_lib.MPCConfig:
    """The MPC-CBF's static settings (horizon, iteration counts)."""
    m = cfg.mpc
    return mpc_lib.MPCConfig(horizon=int(m.horizon), sqp_iterations=int(m.sqp_iterations),
                             qp_iterations=int(m.qp_iterations))


def dynamic_params(cfg, dtype) -> mpc_lib.MPCParams:
    """The MPC-CBF's dynamic parameters; the robot and the other robots are discs of ``sensor.robot_radius``."""
    m = cfg.mpc
    return mpc_lib.make_mpc_params(
        dt=float(m.dt), gamma=float(m.gamma), state_weight=float(m.state_weight),
        terminal_weight=float(m.terminal_weight), input_weight=float(m.input_weight),
        max_acceleration=float(m.max_acceleration), max_speed=float(m.max_speed),
        robot_radius=float(cfg.sensor.robot_radius), other_radius=float(cfg.sensor.robot_radius),
        slack_linear=float(m.slack_linear), slack_quadratic=float(m.slack_quadratic), dtype=dtype)


def mpc_command(robot, state: QuadState, view_positions, velocities, present, warm_start, scenario: Scenario,
                params: SimParams, config: SimConfig):
    """MPC-CBF's force (3,) [N] for robot ``robot``, the next warm start (N, 2), and whether the
    DCBF held without relaxation. The other present robots are discs at ``view_positions``
    (k, 3), predicted at their ``velocities`` (k, 3); the static spheres are the discs of
    ``scenario.method`` (:func:`scenario_setup`)."""
    others = present & (jnp.arange(config.num_robots) != robot)
    force, next_warm_start, solution = mpc_lib.mpc_force_command(
        state, scenario.goals[robot], view_positions, velocities, others, scenario.method, params.method_params,
        config.method_config, warm_start, params.plant.mass, params.plant.gravity, params.sim.control_dt)
    feasible = (solution.status != mpc_lib.CBF_RELAXED) & (solution.status != mpc_lib.FAILED)
    return force.astype(state.position.dtype), next_warm_start.astype(warm_start.dtype), feasible


def command(view: RobotView, seen, plan, carry, scenario, params, config, inputs=None) -> Command:
    force, warm_start, feasible = mpc_command(view.robot, view.state, view.positions, view.velocities, view.present,
                                              carry, scenario, params, config)
    return Command(force, jnp.asarray(False), jnp.asarray(feasible), warm_start)


def init(config: SimConfig, dtype):
    """Every robot's warm start (k, N, 2): zero input."""
    return jnp.zeros((config.num_robots, config.method_config.horizon, 2), dtype)


def scenario_setup(cfg, scenario, centers, radii, dtype) -> mpc_lib.DiscObstacles:
    """The static spheres as the MPC's discs (their cut by the flight plane)."""
    return mpc_lib.make_disc_obstacles(centers[:, :2], radii, dtype=dtype)


CONTROLLER = Controller(name="mpc_cbf", command=command, init=init, static_config=static_config,
                        dynamic_params=dynamic_params, scenario_setup=scenario_setup, planar_only=True,
                        doc="the DCBF MPC of Zeng et al.")
