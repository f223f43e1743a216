"""Shards as Hydra launcher jobs: `-m mc.shard=0/2,1/2 hydra/launcher=joblib` runs two fresh local
processes; `python -m lpjax.merge` combines their outputs into the unsharded run's tables."""

import json
import subprocess
import sys

import pandas as pd
from pandas.testing import assert_frame_equal

from lpjax.sweep import merge
from test_resume import ARGS, sweep_env, uninterrupted  # noqa: F401 (session fixtures)


def test_joblib_shards_merge_to_the_unsharded_run(tmp_path, sweep_env, uninterrupted):  # noqa: F811
    sweep_dir = tmp_path / "multi"
    launch = subprocess.run([sys.executable, "-m", "lpjax.sweep", "-m", "mc.shard=0/2,1/2", *ARGS,
                             "hydra/launcher=lpjax_local", f"hydra.sweep.dir={sweep_dir}"],
                            capture_output=True, text=True, env=sweep_env, timeout=600, cwd=tmp_path)
    assert launch.returncode == 0, launch.stderr
    shard_runs = [pd.read_parquet(sweep_dir / str(job) / "runs.parquet") for job in (0, 1)]
    assert [set(r.run % 2) for r in shard_runs] == [{0}, {1}]
    # the launcher ran them as jobs 0 and 1, in two processes of their own
    assert "#0 : mc.shard=0/2" in launch.stdout + launch.stderr and "#1 : mc.shard=1/2" in launch.stdout + launch.stderr
    pids = [json.loads((sweep_dir / str(job) / "meta.json").read_text())["pid"] for job in (0, 1)]
    assert pids[0] != pids[1]
    out = tmp_path / "merged"
    assert merge.main([str(sweep_dir / "0"), str(sweep_dir / "1"), "--out", str(out)]) == 0
    assert_frame_equal(pd.read_parquet(out / "runs.parquet"), pd.read_parquet(uninterrupted / "runs.parquet"),
                       check_exact=True)
    for name in ("runs.parquet", "summary.csv", "config.yaml"):
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name


def test_multirun_parent_does_not_start_jax(tmp_path, sweep_env):  # noqa: F811
    """The -m parent validates every job with the schema alone: JAX's backend is not started
    before the launcher makes its processes."""
    code = ("import sys; from lpjax import sweep; from jax._src import xla_bridge;"
            "_, jobs = sweep.expand_overrides(['mc.shard=0/2,1/2', 'scenario=forest', 'hydra/launcher=lpjax_local']);"
            "sweep.compose_points(jobs); print('backends', len(xla_bridge._backends))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=sweep_env, timeout=300,
                            cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "backends 0" in result.stdout


def test_launcher_examples_compose():
    """The shipped launcher configs select the joblib (loky) and Slurm launchers."""
    from hydra import compose, initialize_config_module

    import lpjax.config.schema  # noqa: F401 (registers the schema)

    with initialize_config_module("lpjax.conf", version_base=None):
        local = compose("config", overrides=["hydra/launcher=lpjax_local"], return_hydra_config=True).hydra.launcher
        slurm = compose("config", overrides=["hydra/launcher=lpjax_slurm", "hydra.launcher.partition=cpu"],
                        return_hydra_config=True).hydra.launcher
    assert local._target_.endswith("JoblibLauncher") and local.backend == "loky" and local.n_jobs == 2
    assert slurm._target_.endswith("SlurmLauncher") and slurm.partition == "cpu"
