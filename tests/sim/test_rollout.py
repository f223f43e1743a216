"""Multi-robot rollout: CBF keeps a free-space pair apart, batch-independence, trace-once sweeps."""

import jax
import numpy as np
import pytest

from helpers import compose_config
from lpjax.engine import batching
from lpjax.sim import metrics
from lpjax.sim import from_config as config_lib
from lpjax.scenarios.scene import make_scenario, run_seed
from lpjax.sim.types import replaced


def build(cfg, scenario=None):
    scenario = scenario if scenario is not None else config_lib.scenario_from_config(cfg)
    return scenario, config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)


def run_batch(cfg, count, chunk, scenario=None, first=0):
    scenario, sim, params = build(cfg, scenario)
    seeds = np.array([run_seed(cfg.mc.seed, i) for i in range(first, first + count)], np.uint32)
    stacked = batching.stack_params([params], [count])
    outs = [m for _, _, (m, _) in batching.iterate_chunks(
        seeds, np.full(count, float(cfg.mc.init_noise)), np.zeros(count, bool), stacked, scenario, sim, chunk)]
    return jax.tree.map(lambda *x: np.concatenate(x), *outs)


@pytest.mark.parametrize("order,speed", [("sequential", 1.0), ("simultaneous", 1.0), ("sequential", 0.3)])
def test_pair_in_free_space_stays_apart(order, speed):
    """Two robots swapping places across empty space, perturbed starts: the CBF keeps them apart.

    Each robot's CBF treats the other as static for its control step, and the barrier boundary
    (delta = 0.1 from a sphere of radius 0.1) is exactly the collision distance 0.2, so the bound
    that holds is 0.2 minus what the two robots can close in one control step.
    """
    cfg = compose_config("scenario=doorway", f"sim.order={order}", "controller=lol", "sim.steps=300",
                         "mc.init_noise=0.05", f"nominal.preferred_speed={speed}")
    free = make_scenario(starts=[[0.0, 0.0], [2.0, 0.05]], goals=[[2.0, 0.0], [0.0, 0.05]],
                         obstacle_centers=[], obstacle_radii=0.25, dtype=jax.numpy.float32)
    m = run_batch(cfg, 32, 32, scenario=free)
    one_step_closing = 2 * speed * float(cfg.sim.control_dt)
    assert np.all(m.min_robot_distance >= float(cfg.metrics.collision_distance) - one_step_closing)
    assert np.all(m.min_robot_distance < float(cfg.metrics.collision_distance) + 0.05)  # they did meet
    assert np.all(m.status != metrics.NUMERICAL_FAILURE)


def test_run_alone_equals_run_inside_a_batch():
    cfg = compose_config("scenario=doorway", "sim.steps=120")
    alone = [run_batch(cfg, 1, 1, first=i) for i in (3, 7)]
    batch = run_batch(cfg, 24, 24)
    for m, i in zip(alone, (3, 7)):
        for (path, value), other in zip(jax.tree_util.tree_leaves_with_path(m), jax.tree.leaves(batch)):
            np.testing.assert_array_equal(value[0], other[i], err_msg=jax.tree_util.keystr(path))


def test_early_exit_equals_the_fixed_length_scan():
    """The batch's loop that stops when all its runs have ended (``sim.early_exit``) gives the
    fixed-length scan's metrics bit for bit: intersection runs that succeed and time out, and one whose start is NaN (numerical failure at step 0)."""
    import dataclasses

    with jax.enable_x64(False):
        cfg = compose_config("scenario=intersection", "sim.steps=139")
        scenario, sim, params = build(cfg)
        count = 12
        seeds = np.array([run_seed(0, i) for i in range(count)], np.uint32)
        noises = np.where(np.arange(count) == 5, np.nan, 0.02).astype(np.float32)
        stacked = batching.stack_params([params], [count])
        nominal = np.zeros(count, bool)
        early = batching.simulate_chunk(seeds, noises, nominal, scenario, stacked, sim)
        scan = batching.simulate_chunk(seeds, noises, nominal, scenario, stacked,
                                       replaced(sim, {"sim.early_exit": False}))
    assert sim.sim.early_exit
    for (path, value), other in zip(jax.tree_util.tree_leaves_with_path(early[0]), jax.tree.leaves(scan[0])):
        np.testing.assert_array_equal(np.asarray(value), np.asarray(other), err_msg=jax.tree_util.keystr(path))
    status = np.asarray(early[0].status)
    assert status[5] == metrics.NUMERICAL_FAILURE and np.asarray(early[0].steps_run)[5] == 1
    # ended runs stopped counting at their end (the last arrival); those still running ran all 139
    assert {metrics.SUCCESS, metrics.DEADLOCK} <= set(status.tolist()), status
    steps_run = np.asarray(early[0].steps_run)
    last_arrival = np.asarray(early[0].arrival_step).max(axis=1)
    success = status == metrics.SUCCESS
    assert np.all(steps_run[status == metrics.DEADLOCK] == 139)
    assert np.all(steps_run[success] == last_arrival[success] + 1) and np.any(steps_run[success] < 139)


def test_dynamic_key_sweep_traces_once_and_static_groups_once_each(tmp_path):
    from lpjax.sweep.executor import execute, expand_overrides

    _, points = expand_overrides(["liveness.thresh=0.1,0.3,0.5", "cbf.delta=0.1,0.12", "sim.steps=5",
                                  "mc.runs=3", "mc.chunk=8"])
    assert len(points) == 6
    batching.clear_cache()  # a program another test traced in this process would be reused
    before = batching.TRACE_COUNT["rollout"]
    result = execute(points, output_dir=str(tmp_path / "dyn"), quiet=True)
    assert batching.TRACE_COUNT["rollout"] - before == 1
    assert len(result["runs"]) == 6 * 4 and len(result["summary"]) == 6
    assert sorted(set(result["runs"]["liveness.thresh"])) == [0.1, 0.3, 0.5]

    _, points = expand_overrides(["scenario=doorway,intersection", "liveness.zeta=2,3", "sim.steps=4",
                                  "mc.runs=1", "mc.chunk=4"])
    batching.clear_cache()
    before = batching.TRACE_COUNT["rollout"]
    result = execute(points, output_dir=str(tmp_path / "static"), quiet=True)
    assert batching.TRACE_COUNT["rollout"] - before == 2
    assert set(result["runs"]["scenario"]) == {"doorway", "intersection"}


def test_nominal_run_is_unperturbed_and_runs_do_not_depend_on_mc_runs():

    cfg = compose_config("sim.steps=30")
    scenario, sim, params = build(cfg)
    from lpjax.scenarios.scene import initial_positions
    import jax.numpy as jnp

    nominal = initial_positions(scenario.starts, jnp.uint32(run_seed(0, 0)), jnp.float32(0.02), True)
    np.testing.assert_array_equal(nominal, scenario.starts)
    perturbed = initial_positions(scenario.starts, jnp.uint32(run_seed(0, 1)), jnp.float32(0.02), False)
    assert np.all(np.asarray(perturbed[:, 2]) == 0) and np.any(np.asarray(perturbed != scenario.starts))
    assert run_seed(0, 5) == run_seed(0, 5) and run_seed(0, 5) != run_seed(1, 5)
