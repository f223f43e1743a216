"""Crash safety: a sweep killed with SIGKILL mid-run resumes in the same directory, skips its
finished chunks, and ends with the tables of an uninterrupted run; truncated, corrupted or
unrecorded chunk files are recomputed, never read; another command in the same directory is refused."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)

RUNS, CHUNK = 95, 4  # 96 runs in 24 chunks: a kill lands mid-sweep
TOTAL_CHUNKS = 24
ARGS = ["scenario=forest", "sim.steps=20", f"mc.runs={RUNS}", f"mc.chunk={CHUNK}", "mc.init_noise=0.1"]


@pytest.fixture(scope="session")
def sweep_env(tmp_path_factory):
    """Subprocess environment: CPU, and one persistent compilation cache shared by the test's
    processes (the later ones load the program the first compiled: the same executable)."""
    cache = tmp_path_factory.mktemp("jax-cache")
    return {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_COMPILATION_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}


def command(out, *extra):
    return [sys.executable, "-m", "lpjax.sweep", *ARGS, *extra, f"hydra.run.dir={out}"]


def finished_chunks(out):
    chunks = out / "chunks"
    return sorted(p.stem for p in chunks.glob("g*.json")) if chunks.exists() else []


def meta(out):
    return json.loads((out / "meta.json").read_text())


def run_in_process(out, *extra):
    """The same sweep in this process, at the CLI's precision (x64 off; the session turns it on)."""
    _, points = sweep.expand_overrides([*ARGS, *extra])
    with jax.enable_x64(False):
        return sweep.execute(points, output_dir=str(out), quiet=True)


@pytest.fixture(scope="session")
def uninterrupted(tmp_path_factory):
    """The uninterrupted run (in this process: its bits equal a subprocess's, which the
    comparisons below also check)."""
    out = tmp_path_factory.mktemp("resume") / "clean"
    run_in_process(out)
    return out


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory, sweep_env):
    out = tmp_path_factory.mktemp("resume") / "killed"
    process = subprocess.Popen(command(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=sweep_env)
    deadline = time.monotonic() + 300
    while len(finished_chunks(out)) < 3 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert process.poll() is None, "the sweep ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    done_at_kill = finished_chunks(out)
    assert 3 <= len(done_at_kill) < TOTAL_CHUNKS and not (out / "runs.parquet").exists()
    result = subprocess.run(command(out), capture_output=True, text=True, env=sweep_env, timeout=600)
    assert result.returncode == 0, result.stderr
    return out, done_at_kill, result.stdout


def test_sigkill_then_resume_equals_an_uninterrupted_run(killed_and_resumed, uninterrupted):
    out, done_at_kill, stdout = killed_and_resumed
    info = meta(out)
    # every chunk finished before the kill was reused, the rest computed
    assert info["chunks_reused"] == len(done_at_kill) and info["chunks_computed"] == TOTAL_CHUNKS - len(done_at_kill)
    assert f"resumed: {len(done_at_kill)} finished chunk(s) reused" in stdout
    print(f"\nkilled after {len(done_at_kill)}/{TOTAL_CHUNKS} chunks; resume reused {info['chunks_reused']}, "
          f"computed {info['chunks_computed']}", file=sys.__stdout__)
    assert_frame_equal(pd.read_parquet(out / "runs.parquet"), pd.read_parquet(uninterrupted / "runs.parquet"),
                       check_exact=True)
    assert (out / "summary.csv").read_bytes() == (uninterrupted / "summary.csv").read_bytes()
    assert meta(uninterrupted)["chunks_computed"] == TOTAL_CHUNKS


def test_truncated_corrupted_or_unrecorded_chunks_are_recomputed(killed_and_resumed, uninterrupted):
    out, _, _ = killed_and_resumed
    chunks = out / "chunks"
    truncated, flipped, unrecorded = "g000-00000000", "g000-00000048", "g000-00000092"
    data = (chunks / f"{truncated}.parquet").read_bytes()
    (chunks / f"{truncated}.parquet").write_bytes(data[: len(data) // 2])
    data = bytearray((chunks / f"{flipped}.parquet").read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte in the middle: same size, parquet may even read it
    (chunks / f"{flipped}.parquet").write_bytes(bytes(data))
    (chunks / f"{unrecorded}.json").unlink()  # as if killed between the data file and its record
    run_in_process(out)
    assert (meta(out)["chunks_computed"], meta(out)["chunks_reused"]) == (3, TOTAL_CHUNKS - 3)
    assert_frame_equal(pd.read_parquet(out / "runs.parquet"), pd.read_parquet(uninterrupted / "runs.parquet"),
                       check_exact=True)


def test_another_command_in_the_same_directory_is_refused(uninterrupted, capsys):
    before = {p: p.stat().st_mtime_ns for p in uninterrupted.rglob("*")}
    argv = [a if not a.startswith("mc.runs=") else "mc.runs=5" for a in ARGS]
    code = sweep.main([*argv, f"hydra.run.dir={uninterrupted}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "another sweep" in err[0] and f"mc.runs: {RUNS} there, 5 here" in err[0], err
    assert {p: p.stat().st_mtime_ns for p in uninterrupted.rglob("*")} == before
