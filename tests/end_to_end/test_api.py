"""The Python API (lpjax.run, lpjax.run_points): the command line's rows, files and error messages,
one compiled program per static signature over arbitrary point sets, labelled records.

One command-line sweep (a subprocess, as a user runs it) is the reference; the API's calls of the
same static configuration reuse its program (JAX's persistent compile cache, then the in-process
one), so the module costs about two compiles (the sweep's and its recording's) with a cold cache.
"""

import os
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf
from pandas.testing import assert_frame_equal

import lpjax
from lpjax.engine import batching
from lpjax.liveness.pairwise import threshold_from_zeta
from lpjax.sim.metrics import STATUS_NAMES
from lpjax.config.schema import ConfigError

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}
BASE = ["scenario=intersection", "sim.steps=120"]
GRID = ["cbf.delta=0.08,0.1"]
RECORD = [0, 2]


def sweep(*args, cwd=None):
    return subprocess.Popen([sys.executable, "-m", "lpjax.sweep", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, cwd=cwd)


def metrics_only(frame):
    """A run's results: without the grid columns (dotted names) and the point index."""
    return frame.drop(columns=[c for c in frame.columns if "." in c or c == "point"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def cli_dir(tmp_path_factory):
    """``python -m lpjax.sweep`` of a 2-point grid, 4 runs each, runs 0 and 2 recorded."""
    out = tmp_path_factory.mktemp("cli") / "out"
    process = sweep(*BASE, *GRID, "mc.runs=3", f"record=[{','.join(map(str, RECORD))}]", f"hydra.run.dir={out}")
    stdout, stderr = process.communicate(timeout=900)
    assert process.returncode == 0, stderr
    return out


@pytest.fixture(scope="module")
def api(cli_dir, tmp_path_factory):
    """The same sweep through lpjax.run, from an empty working directory (nothing may be written)."""
    cwd = tmp_path_factory.mktemp("cwd")
    before = os.getcwd()
    os.chdir(cwd)
    try:
        results = lpjax.run([*BASE, *GRID], runs=3, record=RECORD)
    finally:
        os.chdir(before)
    assert os.listdir(cwd) == []  # not even Hydra's default run directory
    return results


def test_run_rows_are_the_command_lines_rows(cli_dir, api):
    runs = pd.read_parquet(cli_dir / "runs.parquet")
    assert len(runs) == 8 and runs["cbf.delta"].tolist() == [0.08] * 4 + [0.1] * 4
    assert_frame_equal(api.runs, runs, check_exact=True)  # columns, dtypes, every value's bits
    assert api.runs.point.tolist() == [0] * 4 + [1] * 4 and api.runs.run.tolist() == [0, 1, 2, 3] * 2
    assert not metrics_only(api.runs[api.runs.point == 0]).equals(metrics_only(api.runs[api.runs.point == 1]))
    # the summary is the frame summary.csv was written from
    assert api.summary.to_csv(index=False) == (cli_dir / "summary.csv").read_text()
    assert api.summary["cbf.delta"].tolist() == [0.08, 0.1] and api.summary.runs.tolist() == [4, 4]
    assert api.points["cbf.delta"].tolist() == [0.08, 0.1] and api.points.index.name == "point"
    written = OmegaConf.to_container(OmegaConf.load(cli_dir / "config.yaml"))
    assert [p["config"] for p in written["points"]] == list(api.config)
    assert api.meta["total_runs"] == 8 and api.meta["outputs"] == [] and api.output_dir is None
    assert api.meta["command"].startswith("lpjax.run([")


def test_records_are_the_command_lines_trajectories_labelled(cli_dir, api):
    (records,) = api.records
    with np.load(cli_dir / "trajectories.npz") as npz:
        assert records.run.tolist() == npz["group0_run"].tolist()
        for name in ("position", "velocity", "barrier_value", "liveness_flag", "arrived"):
            assert np.array_equal(getattr(records, name), npz[f"group0_{name}"]), name
        assert np.array_equal(records.status, np.asarray(STATUS_NAMES)[npz["group0_status"]])
    # axis run: the recorded runs of both points; the rows, point, run and seed say which is which
    assert records.point.tolist() == [0, 0, 1, 1] and records.run.tolist() == RECORD * 2
    rows = api.runs.set_index(["point", "run"]).loc[list(zip(records.point, records.run))].reset_index()
    assert_frame_equal(records.rows[rows.columns], rows, check_exact=True)
    assert records.seed.tolist() == rows.seed.tolist()
    # axes as DIMS names them, of the sizes they label
    sizes = {"run": 4, "step": 120, "robot": 2, "xyz": 3}
    assert len(records.time) == sizes["step"] and len(records.robot) == sizes["robot"]
    for name, dims in records.DIMS.items():
        shape = np.shape(getattr(records, name))
        assert shape == tuple(sizes[d] for d in dims), (name, shape, dims)
    assert records.XYZ == ("x", "y", "z") and records.robot == ("robot 0 (R2)", "robot 1 (R1)")
    assert records.time[0] == pytest.approx(0.02) and records.time[-1] == pytest.approx(120 * 0.02)
    # step 0 is the state after the first control step: within one step's motion of the run's start
    # columns, robot by robot and axis by axis (far closer than the robots are to each other)
    starts = np.stack([rows[[f"start_{a}_{i}" for a in records.XYZ]].to_numpy() for i in range(2)], axis=1)
    assert np.abs(records.position[:, 0] - starts).max() < 1e-3
    # arrivals: the first step with arrived set is the row's arrival time; the last status is the row's
    for j in range(4):
        for i in range(2):
            steps = np.flatnonzero(records.arrived[j, :, i])
            arrival = rows[f"arrival_time_{i}"].iloc[j]
            assert (len(steps) > 0) == np.isfinite(arrival)
            if len(steps):
                assert records.time[steps[0]] == pytest.approx(arrival, abs=1e-6)
        final = records.status[j, -1]
        assert (final if final != "running" else "deadlock") == rows.status.iloc[j]
    one = records.trajectory(point=1, run=2)
    assert np.array_equal(one["position"], records.position[3]) and one["position"].shape == (120, 2, 3)
    with pytest.raises(KeyError):
        records.index(point=0, run=1)  # not recorded


def test_out_dir_writes_the_command_lines_files_and_resumes_them(cli_dir, api, tmp_path):
    out = tmp_path / "api"
    written = lpjax.run([*BASE, *GRID], runs=3, record=RECORD, out_dir=str(out))
    assert_frame_equal(pd.read_parquet(out / "runs.parquet"), pd.read_parquet(cli_dir / "runs.parquet"),
                       check_exact=True)
    for name in ("summary.csv", "config.yaml"):
        assert (out / name).read_bytes() == (cli_dir / name).read_bytes(), name
    with np.load(out / "trajectories.npz") as mine, np.load(cli_dir / "trajectories.npz") as theirs:
        assert sorted(mine.files) == sorted(theirs.files)
        assert all(np.array_equal(mine[f], theirs[f]) for f in mine.files)
    assert (out / "trajectories.png").exists() and written.output_dir == str(out)
    assert {"runs.parquet", "summary.csv", "meta.json", "trajectories.npz"} <= set(written.meta["outputs"])
    # the command's directory is the same sweep to the API: a rerun there reuses every chunk
    again = tmp_path / "again"
    shutil.copytree(cli_dir, again)
    resumed = lpjax.run([*BASE, *GRID], runs=3, record=RECORD, out_dir=str(again))
    assert resumed.meta["chunks_computed"] == 0 and resumed.meta["chunks_reused"] == 1  # 8 runs: one chunk
    assert_frame_equal(resumed.runs, api.runs, check_exact=True)


# bad inputs: the command line's arguments, the same input through the API, and whether to run the
# command as a subprocess (else its main() in this process, what ``python -m lpjax.sweep`` calls)
BAD = [
    (["liveness.thresh=0.1,-1", "sim.steps=5"], lambda: lpjax.run(["liveness.thresh=0.1,-1", "sim.steps=5"]), True),
    (["scenario=doorwy"], lambda: lpjax.run(["scenario=doorwy"]), True),
    (["cbf.delt=0.1"], lambda: lpjax.run_points(BASE, pd.DataFrame({"cbf.delt": [0.1, 0.2]}), runs=1), True),
    (["mc.runs=3", "record=[0,9]"], lambda: lpjax.run(BASE, runs=3, record=[0, 9]), True),
    (["mc.runs=0"], lambda: lpjax.run(BASE, runs=0), False),
    (["liveness.zeta=0.5"], lambda: lpjax.run_points(BASE, pd.DataFrame({"liveness.zeta": [2.0, 0.5]}), runs=1), False),
    (["cbf.delta=[0.1"], lambda: lpjax.run(["cbf.delta=[0.1"]), False),
]


def test_bad_values_raise_the_command_lines_message(tmp_path, capsys):
    from lpjax.sweep import command

    processes = {i: sweep(*args, f"hydra.run.dir={tmp_path / str(i)}") for i, (args, _, sub) in enumerate(BAD) if sub}
    for i, (args, call, _) in enumerate(BAD):
        if i in processes:
            _, stderr = processes[i].communicate(timeout=300)
            code = processes[i].returncode
        else:
            code = command.main([*args, f"hydra.run.dir={tmp_path / str(i)}"])
            stderr = capsys.readouterr().err
        lines = stderr.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("lpjax.sweep: error: "), stderr
        with pytest.raises(ConfigError) as error:
            call()
        assert str(error.value) == lines[0].removeprefix("lpjax.sweep: error: "), args
        assert not (tmp_path / str(i)).exists()


def test_api_refuses_what_it_cannot_mean():
    with pytest.raises(ConfigError, match="mc.runs: given twice"):
        lpjax.run([*BASE, "mc.runs=3"], runs=4)
    with pytest.raises(ConfigError, match="record: given twice"):
        lpjax.run([*BASE, "record=[0]"], record=[1])
    with pytest.raises(TypeError):
        lpjax.run("scenario=intersection")
    pairs = pd.DataFrame({"cbf.delta": [0.08, 0.1]})
    with pytest.raises(ConfigError, match="cbf.alpha0: swept in run_points' base"):
        lpjax.run_points([*BASE, "cbf.alpha0=1,2"], pairs, runs=1)
    with pytest.raises(ConfigError, match="column mc.runs cannot vary per point"):
        lpjax.run_points(BASE, pairs.assign(**{"mc.runs": 3}), runs=1)
    with pytest.raises(ConfigError, match="column hydra.run.dir is Hydra's"):
        lpjax.run_points(BASE, pairs.assign(**{"hydra.run.dir": "x"}), runs=1)
    with pytest.raises(ConfigError, match="mc.seed: given twice"):
        lpjax.run_points(BASE, pairs.assign(**{"mc.seed": [1, 2]}), runs=1, seed=3)
    with pytest.raises(ConfigError, match="rows 0 and 2 are the same point"):
        lpjax.run_points(BASE, pd.DataFrame({"cbf.delta": [0.08, 0.1, 0.08]}), runs=1)
    with pytest.raises(ConfigError, match="needs at least one row"):
        lpjax.run_points(BASE, pairs.iloc[:0], runs=1)
    with pytest.raises(ConfigError, match="mc.runs: given twice"):
        lpjax.run_points([*BASE, "mc.runs=2"], pairs, runs=1)


def test_override_values_round_trip():
    from lpjax.api import override_value
    from lpjax.config.compose import compose_points, expand_overrides

    assert [override_value(v) for v in (0.1, np.float32(0.5), np.int64(3), True, None, [0, 2], "doorway")] == \
        ["0.1", "0.5", "3", "true", "null", "[0,2]", "doorway"]
    (cfg, _), = compose_points(expand_overrides([f"cbf.delta={override_value(1e-8 + 0.1)}",
                                                 f"liveness.epsilon={override_value(1e-08)}"])[1])
    assert cfg.cbf.delta == 1e-8 + 0.1 and cfg.liveness.epsilon == 1e-08


def test_run_points_compiles_once_per_static_signature_and_equals_run(cli_dir, api):
    """(cbf.delta, liveness.zeta) pairs that are not a grid: one static signature, one program
    (traced once, after the in-process cache is emptied), each point's rows those of lpjax.run on it."""
    pairs = pd.DataFrame({"cbf.delta": [0.08, 0.12, 0.1], "liveness.zeta": [3.0, 2.5, 2.0]})
    batching.clear_cache()
    traces = batching.TRACE_COUNT["rollout"]
    results = lpjax.run_points(BASE, pairs, runs=3)
    assert batching.TRACE_COUNT["rollout"] - traces == 1 and len(results.meta["groups"]) == 1
    assert len(results.runs) == 12 and results.runs.point.tolist() == [0] * 4 + [1] * 4 + [2] * 4
    assert_frame_equal(results.points, pairs.rename_axis("point"), check_exact=True)
    assert [c["liveness"]["thresh"] for c in results.config] == [threshold_from_zeta(z) for z in pairs["liveness.zeta"]]
    traces = batching.TRACE_COUNT["rollout"]
    for i, (delta, zeta) in enumerate(zip(pairs["cbf.delta"], pairs["liveness.zeta"])):
        rows = results.runs[results.runs.point == i]
        assert rows["cbf.delta"].eq(delta).all() and rows["liveness.zeta"].eq(zeta).all()
        single = lpjax.run([*BASE, f"cbf.delta={delta}", f"liveness.zeta={zeta}"], runs=3)
        assert_frame_equal(metrics_only(rows), metrics_only(single.runs), check_exact=True)
    assert batching.TRACE_COUNT["rollout"] == traces  # the same program served every call
    # (0.1, 2.0) is the command line's point 1 (zeta's default); zeta reaches the program: (0.08, 3.0)
    # is not its point 0 (0.08, 2.0)
    assert_frame_equal(metrics_only(results.runs[results.runs.point == 2]), metrics_only(api.runs[api.runs.point == 1]),
                       check_exact=True)
    assert not metrics_only(results.runs[results.runs.point == 0]).equals(metrics_only(api.runs[api.runs.point == 0]))


def test_run_points_groups_a_static_column_as_the_sweep_does(api):
    """A static key as a column: its distinct values are static groups (here fidelity.name, a label
    that changes no program), rows group by group as the command orders them."""
    points = pd.DataFrame({"fidelity.name": ["paper", "renamed", "paper"], "cbf.delta": [0.08, 0.08, 0.1]})
    results = lpjax.run_points(BASE, points, runs=3)
    assert [g["runs"] for g in results.meta["groups"]] == [8, 4]
    assert [g["group"] for g in results.meta["groups"]] == [{"fidelity.name": "paper"}, {"fidelity.name": "renamed"}]
    assert results.runs.point.tolist() == [0] * 4 + [2] * 4 + [1] * 4
    assert results.runs.fidelity.tolist() == ["paper"] * 8 + ["renamed"] * 4
    by_delta = {0.08: api.runs[api.runs.point == 0], 0.1: api.runs[api.runs.point == 1]}
    for i, delta in enumerate(points["cbf.delta"]):
        rows = results.runs[results.runs.point == i]
        assert_frame_equal(metrics_only(rows).drop(columns="fidelity"),
                           metrics_only(by_delta[delta]).drop(columns="fidelity"), check_exact=True)
    assert results.summary.fidelity.tolist() == ["paper", "paper", "renamed"]


@pytest.mark.slow
def test_run_points_with_two_programs_compiles_each_once(api):
    """A static column that changes the program (sim.steps): two static groups, two traces."""
    points = pd.DataFrame({"sim.steps": [60, 120, 60], "cbf.delta": [0.08, 0.1, 0.1]})
    batching.clear_cache()
    traces = batching.TRACE_COUNT["rollout"]
    results = lpjax.run_points(["scenario=intersection"], points, runs=3)
    assert batching.TRACE_COUNT["rollout"] - traces == 2 and len(results.meta["groups"]) == 2
    assert results.runs.groupby("point").steps_run.max().tolist() == [60, 120, 60]
    assert_frame_equal(metrics_only(results.runs[results.runs.point == 1]),
                       metrics_only(api.runs[api.runs.point == 1]), check_exact=True)
