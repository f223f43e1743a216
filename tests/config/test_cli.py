"""The command line: the sweep exactly as written, its outputs, errors, and a non-editable install."""

import os
import subprocess
import sys

import pandas as pd
import pytest

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}


def sweep(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "lpjax.sweep", *args], capture_output=True, text=True,
                          env=ENV, cwd=cwd, timeout=600)


def test_sweep_exactly_as_written(tmp_path):
    out = tmp_path / "out"
    result = sweep("liveness.thresh=0.1,0.3,0.5", "sim.steps=10", "mc.runs=3", "mc.chunk=4", f"hydra.run.dir={out}")
    assert result.returncode == 0, result.stderr
    runs = pd.read_parquet(out / "runs.parquet")
    summary = pd.read_csv(out / "summary.csv")
    assert len(runs) == 12 and len(summary) == 3
    assert sorted(runs["liveness.thresh"].unique()) == [0.1, 0.3, 0.5]
    for column in ("status", "nominal", "run", "seed", "arrival_time_0", "arrival_clock_1", "region_speed_0",
                   "region_dspeed_1", "min_robot_distance", "min_obstacle_clearance", "h_negative_steps",
                   "liveness_activations"):
        assert column in runs.columns, column
    assert runs.groupby("liveness.thresh").nominal.sum().tolist() == [1, 1, 1]
    assert (out / "config.yaml").exists() and (out / "meta.json").exists()
    # one table line per grid point, then each point's explanation, the times and the files written
    assert "success %" in result.stdout and "point 2 (liveness.thresh=0.5): 4 of 4 runs" in result.stdout
    assert "compile" in result.stdout and f"wrote {out}" in result.stdout
    assert max(len(line) for line in result.stdout.splitlines()) <= 100


def test_bad_value_is_one_line_exit_2_and_writes_nothing(tmp_path):
    out = tmp_path / "bad"
    result = sweep("liveness.thresh=0.1,-1", "sim.steps=5", f"hydra.run.dir={out}")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "liveness.thresh" in lines[0] and "-1" in lines[0], result.stderr
    assert not out.exists()
    result = sweep("scenario=nowhere", f"hydra.run.dir={out}")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not out.exists()


def test_non_editable_install_finds_its_configs(tmp_path):
    """`pip install .` (here into a target folder) ships conf/ as the package data lpjax.conf."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    target = tmp_path / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                              "--target", str(target), root], capture_output=True, text=True, timeout=600)
    if install.returncode != 0:
        pytest.fail(install.stderr)
    env = {**ENV, "PYTHONPATH": str(target)}
    result = subprocess.run([sys.executable, "-c", "import lpjax, lpjax.sweep as s; print(lpjax.__file__);"
                             "from lpjax.sweep import expand_overrides, compose_points;"
                             "print(compose_points(expand_overrides(['scenario=intersection'])[1])[0][0].scenario.name)"],
                            capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=300)
    assert result.returncode == 0, result.stderr
    assert str(target) in result.stdout and "intersection" in result.stdout


def test_recorded_groups_get_one_panel_each_with_their_own_scenario(tmp_path):
    """Two static groups recorded (doorway, intersection): the npz holds both, and the plot has one
    panel per group (before, every group was drawn into one panel over the first group's scenario)."""
    import numpy as np
    from PIL import Image

    from lpjax.sweep.executor import GridPoint, execute

    result = execute([GridPoint(["scenario=doorway", "sim.steps=5", "mc.runs=1", "record=[0,1]",
                                 f"hydra.run.dir={tmp_path / 'one'}"], {})], quiet=True)
    one = Image.open(os.path.join(result["output_dir"], "trajectories.png")).size
    # runs.parquet's start columns are where the rollout started: the first recorded step is within
    # one step's motion of them (1e-3 m), far closer than the start jitter that tells the runs apart
    runs = result["runs"]
    with np.load(os.path.join(result["output_dir"], "trajectories.npz")) as arrays:
        first = arrays["group0_position"][:, 0]  # (runs, robots, 3) after the first control step
    starts = np.stack([runs[[f"start_{a}_{i}" for a in "xyz"]].to_numpy() for i in range(2)], axis=1)
    assert np.abs(first - starts).max() < 1e-3
    assert np.abs(starts[1] - starts[0]).max() > 5e-3  # run 1's jitter
    assert "trajectories.png" in result["written"] and "trajectories.npz" in result["meta"]["outputs"]
    result = execute([GridPoint(["scenario=doorway", "sim.steps=5", "mc.runs=1", "record=[0,1]",
                                 f"hydra.run.dir={tmp_path / 'two'}", "scenario=intersection"], {"scenario": "intersection"}),
                      GridPoint(["scenario=doorway", "sim.steps=5", "mc.runs=1", "record=[0,1]",
                                 f"hydra.run.dir={tmp_path / 'two'}"], {"scenario": "doorway"})], quiet=True)
    with np.load(os.path.join(result["output_dir"], "trajectories.npz")) as arrays:
        assert {"group0_position", "group1_position"} <= set(arrays.files)
        assert arrays["group0_position"].shape[0] == 2
    two = Image.open(os.path.join(result["output_dir"], "trajectories.png")).size
    assert two[0] > 1.6 * one[0]  # two panels side by side


def test_compile_cache_location_comes_from_lpjax_compile_cache(monkeypatch, tmp_path):
    """mc.compile_cache defaults to $LPJAX_COMPILE_CACHE when it is set, else ~/.cache/lpjax/jax-cache;
    an explicit mc.compile_cache wins."""
    from lpjax.config.compose import compose_points, expand_overrides

    def cache(*overrides):
        return compose_points(expand_overrides(list(overrides))[1])[0][0].mc.compile_cache

    monkeypatch.delenv("LPJAX_COMPILE_CACHE", raising=False)
    assert cache() == "~/.cache/lpjax/jax-cache"
    monkeypatch.setenv("LPJAX_COMPILE_CACHE", str(tmp_path / "cache"))
    assert cache() == str(tmp_path / "cache")
    assert cache("mc.compile_cache=null") is None
