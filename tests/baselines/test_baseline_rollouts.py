"""The baselines as rollout controllers: controller=single (a replayed LoL robot), controller=mpc_cbf
(the DCBF MPC flown by the force tracking) and their scoring."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import compose_config
from lpjax.engine import batching
from lpjax.sim import metrics
from lpjax.sim import from_config as config_lib
from lpjax.baselines import mpc_cbf
from lpjax.controllers.mpc_cbf import mpc_command
from lpjax.sim.rollout import initial_carry, rollout
from lpjax.config.schema import ConfigError


def build(*overrides):
    cfg = compose_config(*overrides)
    return cfg, config_lib.scenario_from_config(cfg), config_lib.sim_config_from_config(cfg), \
        config_lib.sim_params_from_config(cfg)


def simulate(scenario, params, config, runs):
    seeds = np.arange(runs, dtype=np.uint32) + 11
    noises = np.full(runs, 0.02, np.asarray(scenario.starts).dtype)
    nominal = np.arange(runs) == 0
    stacked = batching.stack_params([params], [runs])
    return jax.tree.map(np.asarray, batching.simulate_chunk(seeds, noises, nominal, scenario, stacked, config))


@pytest.mark.parametrize("name", ["doorway", "intersection"])
def test_single_replays_the_lol_robot_and_flies_the_other_exactly_as_lol(name):
    """The replayed robot follows its LoL trajectory, so the controlled robot, running LoL's controller,
    sees what it saw under LoL: both trajectories equal LoL's (an independent check of the replay, the
    ordering of the sequential step and the removal at arrival). Two programs may round differently
    in the last place (XLA's FMA contraction), so the comparison is in float64 to 1e-9: a replay one
    step off or a robot seen at the wrong time differs by ~1e-3 m."""
    overrides = (f"scenario={name}", "sim.steps=160", "fidelity.stop_at_collision=false", "sim.dtype=float64")
    _, scenario, single, params = build("controller=single", *overrides)
    _, _, lol, _ = build("controller=lol", *overrides)
    assert single.replayed_robot == 0 and not single.controller.liveness
    single_metrics, single_records = simulate(scenario, params, dataclasses.replace(single, record=True), 3)
    lol_metrics, lol_records = simulate(scenario, params, dataclasses.replace(lol, record=True), 3)
    np.testing.assert_allclose(single_records.position, lol_records.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(single_records.velocity, lol_records.velocity, rtol=0, atol=1e-9)
    np.testing.assert_allclose(single_metrics.min_robot_distance, lol_metrics.min_robot_distance, rtol=1e-9)
    # only robot 1 is scored: the replayed sphere has no arrival or speed metrics of its own
    assert np.all(single_metrics.arrival_step[:, 0] == -1)
    assert np.all(single_metrics.region_speed_count[:, 0] == 0)
    np.testing.assert_array_equal(single_metrics.arrival_step[:, 1], lol_metrics.arrival_step[:, 1])
    np.testing.assert_allclose(single_metrics.region_speed_sum[:, 1], lol_metrics.region_speed_sum[:, 1], rtol=1e-9)


def test_single_counts_contact_with_the_replayed_sphere_as_a_collision():
    # the robots start 0.15 m apart (< collision distance 0.2): a collision at the first step
    _, scenario, single, params = build("controller=single", "scenario.starts=[[0.4,0.0],[0.55,0.0]]",
                                        "sim.steps=5")
    out = jax.jit(lambda p: rollout(p, scenario, params, single)[0])(scenario.starts)
    assert int(out.status) == metrics.COLLISION and bool(out.robot_collision) and int(out.event_step) == 0


def test_replayed_robot_is_checked_against_the_scenario():
    with pytest.raises(ConfigError, match=r"controller.replayed_robot=2: .*\[0, 2\)"):
        compose_config("controller=single", "controller.replayed_robot=2")
    with pytest.raises(ConfigError, match="controller.replayed_robot=0: .*one robot"):
        compose_config("controller=single", "scenario=forest")
    with pytest.raises(ConfigError, match="controller.replayed_robot=0: .*method=orca"):
        compose_config("controller=orca", "controller.replayed_robot=0")


def test_mpc_rollout_command_is_the_mpc_solution_on_the_scenario_discs():
    """The rollout's MPC force for a robot equals solve_mpc on the scenario's spheres (from the YAML) and
    the other robot as a disc at its seen position and velocity; the warm start is the shifted solution."""
    cfg, scenario, sim, params = build("controller=mpc_cbf", "scenario=doorway", "sim.dtype=float64")
    carry = initial_carry(scenario.starts, sim)
    velocities = jnp.array([[0.3, 0.5, 0.0], [-0.2, 0.6, 0.0]])
    positions = scenario.starts + jnp.array([[0.0, 1.2, 0.0], [0.0, 1.3, 0.0]])
    state = jax.tree.map(lambda x: x[1], carry.states)._replace(position=positions[1], velocity=velocities[1])
    force, warm, feasible = jax.jit(lambda s: mpc_command(1, s, positions, velocities, jnp.array([True, True]),
                                                          carry.controller[1], scenario, params, sim))(state)
    centers = np.asarray(cfg.scenario.obstacles.centers, np.float64)
    discs = mpc_cbf.make_disc_obstacles(centers, cfg.scenario.obstacles.radii, dtype=jnp.float64)
    mpc_params = mpc_cbf.make_mpc_params(dtype=jnp.float64)
    solution = jax.jit(lambda: mpc_cbf.solve_mpc(
        positions[1], velocities[1], scenario.goals[1], positions[0], velocities[0], True, discs, mpc_params,
        mpc_cbf.MPCConfig(), mpc_cbf.initial_warm_start(sim.method_config, jnp.float64)))()
    mass, gravity = float(cfg.plant.mass), float(cfg.plant.gravity)
    expected = np.concatenate([mass * np.asarray(solution.inputs[0]), [mass * gravity]])
    np.testing.assert_allclose(np.asarray(force), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(warm), np.asarray(mpc_cbf.shift_inputs(solution.inputs, 0.1)), atol=1e-15)
    assert bool(feasible) == (int(solution.status) not in (mpc_cbf.CBF_RELAXED, mpc_cbf.FAILED))


def test_mpc_flies_around_a_disc_to_its_goal_without_contact():
    """One robot, one sphere just off the straight line to the goal: the MPC-CBF steers around it
    (clearance to the sphere above the robot radius all along) and arrives (a physical check of the
    closed loop on the quadrotor plant, not of the MPC in its own model)."""
    _, scenario, sim, params = build(
        "controller=mpc_cbf", "scenario=forest", "scenario.starts=[[0.0,0.0]]", "scenario.goals=[[0.0,3.0]]",
        "scenario.obstacles.centers=[[0.05,1.5]]", "scenario.obstacles.radii=0.25", "sim.steps=500")
    out = jax.jit(lambda p: rollout(p, scenario, params, sim)[0])(scenario.starts)
    assert int(out.status) == metrics.SUCCESS, metrics.STATUS_NAMES[int(out.status)]
    assert float(out.min_obstacle_clearance) > 0.1


def path_inputs(scenario, path_xy, planned=True):
    """RunInputs of a one-robot run that follows ``path_xy`` (n, 2) at z = 0."""
    from lpjax.baselines.mpnet.reference import pad_path
    from lpjax.controllers.mpnet import PlannedPaths
    from lpjax.sim.types import RunInputs

    states, mask = pad_path(np.asarray(path_xy, float), 8, dimension=3, altitude=0.0)
    zeros = jnp.zeros((1, 1, 3), scenario.starts.dtype)
    return RunInputs(jnp.asarray([planned]), zeros, zeros,
                     PlannedPaths(jnp.asarray(states[None], scenario.starts.dtype), jnp.asarray(mask[None])))


def test_mpnet_robot_flies_its_planned_path_through_the_corner():
    """An L-shaped path (0,0) -> (1.5,0) -> (1.5,2): the robot follows it (passes within 0.15 m of the
    corner, which the straight line to the goal misses by 0.9 m) and arrives; no obstacles, so only the
    tracking counts. At 1 m/s through the velocity loop's 0.55 s lag a 90-degree corner overshoots:
    0.34 m was measured with the default 0.4 m lookahead, hence the 0.5 m bound off the L."""
    _, scenario, sim, params = build("controller=mpnet", "scenario=forest", "scenario.starts=[[0.0,0.0]]",
                                     "scenario.goals=[[1.5,2.0]]", "scenario.obstacles.centers=[]",
                                     "sim.steps=500")
    sim = dataclasses.replace(sim, record=True)
    inputs = path_inputs(scenario, [[0.0, 0.0], [1.5, 0.0], [1.5, 2.0]])
    out, _, records = jax.jit(lambda p: rollout(p, scenario, params, sim, inputs))(scenario.starts)
    assert int(out.status) == metrics.SUCCESS, metrics.STATUS_NAMES[int(out.status)]
    xy = np.asarray(records.position)[:, 0, :2]
    assert np.min(np.linalg.norm(xy - [1.5, 0.0], axis=1)) < 0.15
    # distance to the L (max over the flight) stays small: the robot is on the path, not cutting across
    to_first = np.abs(xy[:, 1]) + np.maximum(xy[:, 0] - 1.5, 0) + np.maximum(-xy[:, 0], 0)
    to_second = np.abs(xy[:, 0] - 1.5) + np.maximum(-xy[:, 1], 0)
    assert np.max(np.minimum(to_first, to_second)) < 0.5


def test_a_run_without_a_plan_is_a_planning_failure_and_nobody_moves():
    _, scenario, sim, params = build("controller=mpnet", "scenario=forest", "scenario.starts=[[0.0,0.0]]",
                                     "scenario.goals=[[1.5,2.0]]", "scenario.obstacles.centers=[]", "sim.steps=20")
    inputs = path_inputs(scenario, [[0.0, 0.0]], planned=False)
    out, final, _ = jax.jit(lambda p: rollout(p, scenario, params, sim, inputs))(scenario.starts)
    assert int(out.status) == metrics.PLANNING_FAILURE and int(out.event_step) == 0
    np.testing.assert_array_equal(np.asarray(final.position), np.asarray(scenario.starts))


def test_mpnet_sweep_plans_each_run_on_the_host_and_reports_planning(tmp_path):
    from lpjax.sweep.executor import GridPoint, execute

    result = execute([GridPoint(["controller=mpnet", "scenario=intersection", "mc.runs=3", "mc.chunk=2",
                                 "sim.steps=30", f"hydra.run.dir={tmp_path}"], {})], quiet=True)
    planning = result["meta"]["groups"][0]["planning"]
    assert planning["plans"] == 8 and planning["failed"] == 0  # 2 chunks x 2 runs x 2 robots
    assert set(result["runs"].status) <= {"running", "collision", "deadlock", "success"}


def test_contact_tolerance_moves_the_collision_threshold_inward():
    """Robots starting 0.195 m apart (5 mm inside the 0.2 m contact distance), one control step: a
    collision with the strict test, none with a 1 cm tolerance; 0.185 m apart is a collision with the
    1 cm tolerance too (in one step from rest they move well under a millimetre)."""
    def first_status(gap, tolerance):
        _, scenario, sim, params = build(
            "controller=lol", "scenario=forest", "scenario.obstacles.centers=[]",
            f"scenario.starts=[[0.0,0.0],[{gap},0.0]]", f"scenario.goals=[[0.0,-3.0],[{gap},-3.0]]",
            f"metrics.contact_tolerance={tolerance}", "sim.steps=1")
        out = jax.jit(lambda p: rollout(p, scenario, params, sim)[0])(scenario.starts)
        return bool(out.robot_collision)

    assert first_status(0.195, 0.0) and not first_status(0.195, 0.01) and first_status(0.185, 0.01)
