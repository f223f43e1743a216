"""A run's result depends only on its config and seed: the same bits whatever the number of runs,
the chunk size, the other grid points of the sweep, or the shard split (merged back).

Sweeps run in-process with JAX's default precision (x64 off, as ``python -m lpjax.sweep`` runs;
the test session turns x64 on for its float64 oracles)."""

import jax
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from lpjax.sweep import merge
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)

BASE = ["scenario=forest", "sim.steps=20", "mc.init_noise=0.1"]  # the jitter makes runs differ
KEY = ["run", "seed", "nominal"]


def run(tmp_path, name, *overrides):
    _, points = sweep.expand_overrides([*BASE, *overrides])
    with jax.enable_x64(False):
        return sweep.execute(points, output_dir=str(tmp_path / name), quiet=True)["runs"]


def metrics_only(frame):
    """Drop the grid columns and the point index (they name the grid point, not the result)."""
    return frame.drop(columns=[c for c in frame.columns if "." in c or c == "point"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("det")


@pytest.fixture(scope="module")
def reference(workdir):
    return run(workdir, "ref", "mc.runs=9", "mc.chunk=4")


@pytest.fixture(scope="module")
def shard_dirs(workdir):
    dirs = []
    for i in range(3):
        shard = run(workdir, f"s{i}", "mc.runs=9", "mc.chunk=4", f"mc.shard={i}/3")
        assert shard.run.tolist() == list(range(i, 10, 3))
        dirs.append(workdir / f"s{i}")
    return dirs


def test_runs_differ_so_the_comparisons_mean_something(reference):
    assert reference.min_obstacle_clearance.nunique() > 5


def test_same_bits_whatever_the_number_of_runs(reference, tmp_path):
    fewer = run(tmp_path, "fewer", "mc.runs=3", "mc.chunk=4")
    assert_frame_equal(fewer, reference.iloc[:4], check_exact=True)


def test_same_bits_whatever_the_chunk_size(reference, tmp_path):
    one_chunk = run(tmp_path, "one", "mc.runs=9", "mc.chunk=10")  # a single chunk of 10: another program
    assert_frame_equal(one_chunk, reference, check_exact=True)


def test_same_bits_whatever_the_other_grid_points(reference, workdir):
    grid = run(workdir, "grid", "mc.runs=9", "mc.chunk=4", "cbf.delta=0.08,0.1,0.12")
    assert grid["cbf.delta"].tolist() == [0.08] * 10 + [0.1] * 10 + [0.12] * 10
    middle = grid[grid["cbf.delta"] == 0.1]
    assert_frame_equal(metrics_only(middle), metrics_only(reference), check_exact=True)
    assert not metrics_only(grid[grid["cbf.delta"] == 0.08]).equals(metrics_only(reference))


def test_shards_merge_to_the_unsharded_bits(reference, shard_dirs, workdir, tmp_path):
    merged = merge.merge([str(d) for d in shard_dirs[::-1]], str(tmp_path / "merged"))  # any order of the dirs
    assert_frame_equal(merged["runs"], reference, check_exact=True)
    assert_frame_equal(pd.read_parquet(tmp_path / "merged" / "runs.parquet"), reference, check_exact=True)
    for name in ("runs.parquet", "summary.csv", "config.yaml"):
        assert (tmp_path / "merged" / name).read_bytes() == (workdir / "ref" / name).read_bytes(), name


def test_merge_refuses_incomplete_foreign_or_changed_shards(reference, shard_dirs, workdir, tmp_path, capsys):
    import shutil

    out = tmp_path / "out"
    assert merge.main([str(shard_dirs[0]), str(shard_dirs[2]), "--out", str(out)]) == 2
    assert "missing ['1/3']" in capsys.readouterr().err
    assert merge.main([str(shard_dirs[0]), str(shard_dirs[0]), str(shard_dirs[2]), "--out", str(out)]) == 2
    assert "repeated ['0/3']" in capsys.readouterr().err
    assert merge.main([str(shard_dirs[0]), str(workdir / "ref"), "--out", str(out)]) == 2
    assert "split the sweep differently" in capsys.readouterr().err
    grid = workdir / "grid"  # another sweep (written by the grid test, or made here)
    if not grid.exists():
        run(workdir, "grid", "mc.runs=9", "mc.chunk=4", "cbf.delta=0.08,0.1,0.12")
    assert merge.main([str(shard_dirs[0]), str(grid), "--out", str(out)]) == 2
    assert "another sweep" in capsys.readouterr().err
    changed = tmp_path / "changed"
    shutil.copytree(shard_dirs[1], changed)
    (changed / "runs.parquet").write_bytes(b"not parquet")
    assert merge.main([str(shard_dirs[0]), str(changed), str(shard_dirs[2]), "--out", str(out)]) == 2
    assert "changed since the shard finished" in capsys.readouterr().err
    assert not out.exists()


# ----- the two-robot doorway with default flags, as a user runs it -----

DOORWAY_SCRIPT = """
import json, sys, tempfile
from lpjax import runtime
runtime.configure(devices=2, compile_cache=None)
import jax
from lpjax import batching, sweep
assert jax.device_count() == 2, jax.devices()
BASE = ["scenario=doorway", "fidelity.stop_at_collision=false", "sim.steps=400", "mc.seed=7", "mc.compile_cache=null"]
for name, extra in json.loads(sys.argv[1]).items():
    _, points = sweep.expand_overrides(BASE + extra)
    with tempfile.TemporaryDirectory() as tmp:
        sweep.execute(points, output_dir=tmp, quiet=True)["runs"].to_parquet(f"{sys.argv[2]}/{name}.parquet")
"""

VARIANTS = {
    "reference": ["mc.runs=16"],                       # 17 runs, 2 devices: shares of 16
    "more_runs": ["mc.runs=40"],                       # 41 runs: shares of 32, another program
    "chunk": ["mc.runs=40", "mc.chunk=7"],             # chunks of 7: shares of 16
    "one_device": ["mc.runs=16", "mc.devices=1"],      # one share of 32
    "shard": ["mc.runs=16", "mc.shard=1/3"],           # runs 1, 4, ..., 16
}


def test_doorway_rows_do_not_depend_on_runs_chunk_devices_or_shards(tmp_path):
    """The two-robot doorway (``sim.steps=400``; runs go on after contact until both robots arrive,
    185-191 steps, so small differences grow), default XLA flags: the rows of runs 0..16 are the same bits whatever ``mc.runs``, ``mc.chunk``, the device
    count or the shard split. (Before the shares were padded to whole vector widths, ``mc.runs=40``
    moved ``min_robot_distance`` of 11 of these 17 runs by up to 2.9 cm.)"""
    import json
    import os
    import subprocess
    import sys

    from lpjax.engine.batching import device_shares

    # the variants compile different programs (shares of 16 and 32 runs), so equality means something
    assert {device_shares(256, 17, 2)[1], device_shares(256, 41, 2)[1], device_shares(256, 17, 1)[1]} == {16, 32}
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    result = subprocess.run([sys.executable, "-c", DOORWAY_SCRIPT, json.dumps(VARIANTS), str(tmp_path)],
                            capture_output=True, text=True, env=env, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    tables = {name: pd.read_parquet(tmp_path / f"{name}.parquet") for name in VARIANTS}
    reference = tables.pop("reference").set_index("run")
    assert reference.min_robot_distance.nunique() > 10 and reference.steps_run.min() > 150
    columns = [c for c in reference.columns if not c.startswith("mc.")]
    for name, table in tables.items():
        table = table.set_index("run")
        common = [run for run in table.index if run in reference.index]
        assert len(common) == (6 if name == "shard" else 17), name
        assert_frame_equal(table.loc[common, columns], reference.loc[common, columns], check_exact=True, obj=name)
