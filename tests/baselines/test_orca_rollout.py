"""controller=orca: RVO2's ORCA velocity, from the scenario's spheres as polygons, flown by the
nominal velocity law through the same force tracking."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from helpers import compose_config, robot_command
from lpjax.sim import from_config as config_lib
from lpjax.baselines import orca
from lpjax.sim.rollout import initial_carry, rollout
from lpjax.dynamics.tracking import force_tracking


def build(*overrides):
    cfg = compose_config("controller=orca", *overrides)
    return cfg, config_lib.scenario_from_config(cfg), config_lib.sim_config_from_config(cfg), \
        config_lib.sim_params_from_config(cfg)


def test_scenario_obstacles_are_the_spheres_as_rvo2_polygons():
    cfg, scenario, sim, params = build("scenario=doorway")
    assert sim.method == "orca" and not sim.controller.liveness
    centers = np.asarray(cfg.scenario.obstacles.centers, np.float64)
    expected = orca.process_obstacles(orca.disc_polygons(centers, np.full(len(centers), 0.25), 16))
    assert isinstance(scenario.method, orca.Obstacles)
    for a, b in zip(jax.tree.leaves(scenario.method), jax.tree.leaves(expected), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert sim.method_config.max_neighbors == cfg.orca.max_neighbors
    assert isinstance(params.method_params, orca.ORCAParams)
    lp = compose_config("controller=livepoint")
    assert config_lib.scenario_from_config(lp).method == ()


def test_robot_command_flies_the_orca_velocity_with_the_nominal_velocity_law():
    cfg, scenario, sim, params = build("scenario=intersection", "sim.dtype=float64")
    carry = initial_carry(scenario.starts, sim)
    state = jax.tree.map(lambda x: x[1], carry.states)._replace(velocity=jnp.array([0.4, 0.1, 0.0]))
    command = jnp.array([0.7, -0.2])
    thrust, moment, diag = robot_command(1, state, carry.states.position, jnp.array([True, True]), 1.0, 0.0,
                                         state.position, scenario, params, sim, command)
    force = orca.velocity_tracking_force(command, state.velocity, params.nominal_gains, params.plant.mass,
                                         params.plant.gravity)
    expected = force_tracking(state, force, params.tracking_gains, params.plant.inertia,
                              sim.fidelity.normalize_desired_y)
    np.testing.assert_allclose(thrust, expected[0], rtol=1e-12)
    np.testing.assert_allclose(moment, expected[1], rtol=1e-12, atol=1e-15)
    assert not bool(diag.constraint_active)


def test_orca_run_moves_the_robot_toward_its_goal_without_faults():
    cfg, scenario, sim, params = build("scenario=forest", "sim.steps=60")
    metrics, final, _ = jax.jit(lambda p: rollout(p, scenario, params, dataclasses.replace(sim)))(scenario.starts)
    progress = np.linalg.norm(np.asarray(scenario.starts - scenario.goals), axis=1) - np.linalg.norm(
        np.asarray(final.position - scenario.goals), axis=1)
    # ORCA with tau_obst = 5 s commands only ~0.13 m/s at the start (the first row of spheres is ~1 m
    # ahead), and the velocity loop lags: 0.09 m in 1.2 s was measured; toward the goal is what counts
    assert np.all(progress > 0.05), progress
    assert int(metrics.status) != 4  # not a numerical failure
    assert np.all(np.isfinite(np.asarray(final.position)))
