"""Numerical faults stay in their run: a non-finite input or a diverging integration in exactly one
run of a batch marks that run numerical_failure at the step it happened; every other run of the
batch is bit-identical to the clean batch; the summary counts failures apart; the CLI exits 0."""

import dataclasses

import jax
import numpy as np
import pandas as pd
import pytest

from helpers import compose_config
from lpjax.engine import batching
from lpjax.sim import metrics as metrics_lib
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)
from lpjax.sim.from_config import scenario_from_config, sim_config_from_config, sim_params_from_config
from lpjax.sweep.results import summarize
from lpjax.scenarios.scene import run_seed

BATCH = 4  # the chunk shape of the other forest tests: one compiled program
FAULTY = 2


@pytest.fixture(autouse=True)
def default_precision():
    """Run as ``python -m lpjax.sweep`` does, with x64 off (the session turns it on for oracles)."""
    with jax.enable_x64(False):
        yield


@pytest.fixture(scope="module")
def batch():
    seeds = np.array([run_seed(0, i) for i in range(BATCH)], np.uint32)
    noises = np.full(BATCH, 0.02, np.float32)
    nominal = np.arange(BATCH) == 0
    with jax.enable_x64(False):
        cfg = compose_config("scenario=forest", "sim.steps=20")
        scenario = scenario_from_config(cfg)
        config = sim_config_from_config(cfg)
        params = batching.stack_params([sim_params_from_config(cfg)], [BATCH])
        clean = batching.simulate_chunk(seeds, noises, nominal, scenario, params, config)[0]
    return scenario, config, params, seeds, noises, nominal, jax.tree.map(np.asarray, clean)


def _non_finite_start(noises, params):
    # the run's start jitter std is NaN: its initial position is NaN (a fault below the config layer)
    return noises.copy().astype(np.float32) * np.where(np.arange(BATCH) == FAULTY, np.nan, 1.0).astype(np.float32), params


def _diverging_integrator(noises, params):
    # the run's RK4 sub-step is 0.02 s instead of control_dt / substeps = 0.001 s (the config
    # cannot say this): 20 such steps per control step make the attitude loop unstable and the
    # state overflows a few control steps in
    plant = params.plant._replace(substep_dt=params.plant.substep_dt.at[FAULTY].set(0.02))
    return noises, params._replace(plant=plant)


@pytest.mark.parametrize("inject", [_non_finite_start, _diverging_integrator])
def test_fault_in_one_run_leaves_the_others_bit_identical(batch, inject):
    scenario, config, params, seeds, noises, nominal, clean = batch
    faulty_noises, faulty_params = inject(noises, params)
    out = jax.tree.map(np.asarray, batching.simulate_chunk(seeds, faulty_noises, nominal, scenario, faulty_params,
                                                           config)[0])
    assert int(out.status[FAULTY]) == metrics_lib.NUMERICAL_FAILURE
    others = np.arange(BATCH) != FAULTY
    for (path, got), want in zip(jax.tree_util.tree_leaves_with_path(out), jax.tree.leaves(clean)):
        np.testing.assert_array_equal(got[others], want[others], err_msg=jax.tree_util.keystr(path))  # NaN == NaN
    assert np.all(clean.status != metrics_lib.NUMERICAL_FAILURE)

    # the step: the recorded run is running before event_step and failed from it on; its state is
    # held (finite) from the faulty step on, never written with the non-finite values
    _, records = batching.simulate_chunk(seeds, faulty_noises, nominal, scenario, faulty_params,
                                         dataclasses.replace(config, record=True))
    status = np.asarray(records.status[FAULTY])
    step = int(out.event_step[FAULTY])
    assert np.all(status[:step] == metrics_lib.RUNNING) and np.all(status[step:] == metrics_lib.NUMERICAL_FAILURE)
    position = np.asarray(records.position[FAULTY])
    if inject is _diverging_integrator:
        assert step > 0 and np.all(np.isfinite(position))
        assert np.all(position[step:] == position[step - 1])  # frozen at the last finite state


def test_summary_counts_numerical_failures_apart():
    runs = pd.DataFrame({"status": ["success", "numerical_failure", "collision", "numerical_failure", "deadlock"],
                         "nominal": [True, False, False, False, False], "robot_collision": [False] * 5,
                         "obstacle_collision": [False, False, True, False, False],
                         "arrival_time_0": [1.0] + [np.nan] * 4, "arrival_clock_0": [1.0] + [np.nan] * 4,
                         "region_speed_0": [0.5] * 5, "region_dspeed_0": [0.1] * 5,
                         "min_robot_distance": [np.nan] * 5, "min_obstacle_clearance": [0.3] * 5,
                         "h_negative_steps": [0] * 5, "liveness_activations": [0] * 5})
    row = summarize(runs, [], 1, None).iloc[0]
    assert (row.success, row.collision, row.deadlock, row.numerical_failure) == (1, 1, 1, 2)
    assert row.success_pct == pytest.approx(20.0) and row.numerical_failure_pct == pytest.approx(40.0)


def test_failure_lines_name_numerical_and_planning_failures():
    """The lines printed after a sweep's (and a merge's) table: one per kind of failed run, summed
    over the grid points; none when no run failed."""
    summary = pd.DataFrame({"numerical_failure": [2, 1], "planning_failure": [0, 4], "success": [5, 5]})
    assert sweep.failure_lines(summary) == ["3 run(s) ended in numerical failure (status numerical_failure)",
                                            "4 run(s) ended in planning failure (status planning_failure)"]
    assert sweep.failure_lines(summary.assign(numerical_failure=0, planning_failure=0)) == []


def test_cli_exits_0_and_says_how_many_failed(tmp_path, capsys):
    """A valid but diverging setting (1 s control period, one RK4 step): every run fails, none is
    counted a success, the process still exits 0 and says so."""
    out = tmp_path / "out"
    code = sweep.main(["scenario=forest", "sim.steps=6", "mc.runs=2", "sim.control_dt=1", "sim.substeps=1",
                       f"hydra.run.dir={out}"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "3 run(s) ended in numerical failure" in printed
    runs = pd.read_parquet(out / "runs.parquet")
    summary = pd.read_csv(out / "summary.csv")
    assert (runs.status == "numerical_failure").all() and (runs.event_step >= 0).all()
    assert int(summary.numerical_failure.iloc[0]) == 3 and int(summary.success.iloc[0]) == 0
