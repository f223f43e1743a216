"""End to end: one robot from start to goal through the cluttered 'forest', h >= 0 at every sub-step."""

import jax
import jax.numpy as jnp
import numpy as np

from helpers import compose_config, robot_command
from lpjax.sim import from_config as config_lib
from lpjax.barriers.point_cloud import barrier_value
from lpjax.dynamics.plant import advance, rest_state

# At this speed the single-nearest-point HOCBF stays invariant when the nearest obstacle
# switches between spheres 0.5 m apart; at 0.5-1 m/s it does not (see docs/known-behaviour.md).
OVERRIDES = ("scenario=forest", "sim.dtype=float64", "nominal.preferred_speed=0.3", "sim.steps=1000")


def test_single_robot_reaches_goal_with_h_nonnegative_at_every_substep():
    cfg = compose_config(*OVERRIDES)
    scenario = config_lib.scenario_from_config(cfg)
    sim = config_lib.sim_config_from_config(cfg)
    params = config_lib.sim_params_from_config(cfg)
    assert scenario.static_cloud.points.shape[0] > 5000  # a real cloud, 8 spheres

    @jax.jit
    def step(states):
        present = jnp.ones((1,), bool)
        state = jax.tree.map(lambda x: x[0], states)
        thrust, moment, diag = robot_command(
            0, state, states.position, present, 1.0, 0.0, state.position, scenario, params, sim
        )
        final, substeps = advance(state, thrust, moment, params.plant, sim.sim.substeps, sim.fidelity.planar_clamp,
                                  record_substeps=True)
        h = jax.vmap(lambda q: barrier_value(q, scenario.static_cloud, params.cbf.delta))(substeps.position)
        return jax.tree.map(lambda x: x[None], final), h

    states = jax.tree.map(lambda x: x[None], rest_state(scenario.starts[0]))
    min_h, arrived_at = np.inf, None
    for k in range(sim.sim.steps):
        states, h = step(states)
        min_h = min(min_h, float(jnp.min(h)))
        if float(jnp.linalg.norm(states.position[0] - scenario.goals[0])) <= float(params.metrics.arrival_radius):
            arrived_at = k
            break
    assert arrived_at is not None, "robot did not reach its goal"
    assert min_h >= 0.0, min_h


def test_batched_single_robot_runs_are_safe():
    """Perturbed float32 runs: never a collision or h < 0; the nominal run arrives. (A perturbed
    run may stall behind a sphere: the CBF-QP's known local minimum, counted as deadlock.)"""
    cfg = compose_config(*OVERRIDES, "mc.runs=7")
    from lpjax.engine import batching
    from lpjax.scenarios.scene import run_seed

    scenario = config_lib.scenario_from_config(cfg)
    sim = config_lib.sim_config_from_config(cfg)
    params = batching.stack_params([config_lib.sim_params_from_config(cfg)], [8])
    seeds = np.array([run_seed(0, i) for i in range(8)], np.uint32)
    (_, _, (metrics, _)), = list(
        batching.iterate_chunks(seeds, np.full(8, 0.02), np.arange(8) == 0, params, scenario, sim, 8)
    )
    assert metrics.status[0] == 1
    assert np.all((metrics.status == 1) | (metrics.status == 3)), metrics.status
    assert np.all(metrics.h_negative_steps == 0)
    assert np.all(metrics.min_obstacle_clearance >= 0.1)
