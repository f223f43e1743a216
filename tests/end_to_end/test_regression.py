"""Per-run rows equal those recorded from the code before the controller-interface refactor.

tests/data/regression_rows_nofma.parquet holds, for every controller x doorway/intersection x both
fidelity presets, the 16 rows (``mc.runs=15``) of ``python -m lpjax.sweep`` as a user runs it,
recorded with tests/regression_rows.py from the commit before ``lpjax.controllers`` existed, with
FMA contraction off (``XLA_FLAGS=--xla_cpu_max_isa=AVX``): XLA contracts a * b + c into a fused
multiply-add depending on what it fuses, so two programs computing the same formulas may differ in
the last bit, and the two-robot games amplify that. With it off the rows must be equal bit for bit.
tests/data/regression_rows_default.parquet holds, under default flags, the first 8 runs of each case
(recorded with ``mc.runs=7 mc.chunk=8``; run i of a seed is the same run whatever ``mc.runs``): there
the statuses must be equal (the exact values are reported by the slow test's message when they
differ; the compiled batch is not the one recorded, and with FMA contraction on the bits may move).

Re-recorded since: the four mpc_cbf cases of the FMA-off table, 2026-12-18, when MPC-CBF's dense QP
moved from LAPACK (jnp.linalg.solve, jax.scipy.linalg.cho_*) to lpjax.solvers.linear_solve (the same
elimination and Cholesky, rounded differently; LAPACK's batched kernels hung two CPU devices). What
moved: 14 of 64 event steps, min_robot_distance by up to 3.3 cm, one status (mpc_cbf/intersection/
paper: one run of 16 success -> collision); tests/test_mpc_cbf.py checks the solver against proxsuite.
The default-flags table (slow test) was not re-recorded.
"""

import json
import os
import subprocess
import sys

import pandas as pd
import pytest

from regression_rows import CASES

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # tests/
NOFMA = os.path.join(HERE, "data", "regression_rows_nofma.parquet")
DEFAULT = os.path.join(HERE, "data", "regression_rows_default.parquet")
#: The default suite's share: both games, both presets, the liveness step, a replay (through LoL's
#: command), a joint planner and a controller carry; every case is in the slow test.
FAST_CASES = ["livepoint/doorway/paper", "single/intersection/reference", "orca/doorway/paper",
              "mpc_cbf/doorway/paper"]


def current_rows(tmp_path, cases, fma: bool) -> pd.DataFrame:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": HERE + os.pathsep + os.environ.get("PYTHONPATH", "")}
    if not fma:
        env["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=AVX").strip()
    out = tmp_path / "rows.parquet"
    result = subprocess.run([sys.executable, os.path.join(HERE, "regression_rows.py"), str(out), *cases],
                            capture_output=True, text=True, env=env, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    return pd.read_parquet(out)


def recorded(path, cases) -> pd.DataFrame:
    table = pd.read_parquet(path)
    assert set(cases) <= set(table.case), sorted(set(cases) - set(table.case))
    return table[table.case.isin(cases)].reset_index(drop=True)


def widened(expected: pd.DataFrame, actual: pd.DataFrame) -> pd.DataFrame:
    """The recorded float32 columns that the tables now write as float64, widened (exact): the values
    must then be the same bits."""
    out = expected.copy()
    for column in expected.columns:
        if expected[column].dtype == "float32" and actual[column].dtype == "float64":
            out[column] = expected[column].astype("float64")
    return out


def assert_rows_equal(expected: pd.DataFrame, actual: pd.DataFrame):
    """Every recorded column, of every case, equal bit for bit (columns added since may be there too)."""
    missing = [c for c in expected.columns if c not in actual.columns]
    assert not missing, missing
    actual = actual[list(expected.columns)]
    expected = widened(expected, actual)
    for case in expected.case.unique():
        pd.testing.assert_frame_equal(actual[actual.case == case].reset_index(drop=True),
                                      expected[expected.case == case].reset_index(drop=True),
                                      check_exact=True, obj=case)


def test_fixture_covers_every_controller_game_and_preset():
    table = pd.read_parquet(NOFMA)
    assert sorted(table.case.unique()) == sorted(CASES) and len(CASES) == 24
    assert (table.groupby("case").size() == 16).all()
    # not a fixture of trivial runs: the runs end in different ways across the cases
    assert {"success", "collision", "deadlock"} <= set(table.status)


def test_rows_are_bit_identical_without_fma_one_case_per_controller(tmp_path):
    assert_rows_equal(recorded(NOFMA, FAST_CASES), current_rows(tmp_path, FAST_CASES, fma=False))


@pytest.mark.slow
def test_rows_are_bit_identical_without_fma_every_case(tmp_path):
    assert_rows_equal(recorded(NOFMA, CASES), current_rows(tmp_path, CASES, fma=False))


@pytest.mark.slow
def test_statuses_are_identical_with_default_flags(tmp_path):
    expected, actual = recorded(DEFAULT, CASES), current_rows(tmp_path, CASES, fma=True)
    keys = ["case", "run"]
    actual = actual[list(expected.columns)]
    expected = widened(expected, actual)
    # every recorded run (run i of a seed is the same run whatever mc.runs) against the current one
    actual = expected[keys].merge(actual, on=keys, how="left")
    assert actual.status.notna().all()
    merged = expected.merge(actual, on=keys, suffixes=("_before", "_after"))
    moved = merged[merged.event_step_before != merged.event_step_after]
    values = [c for c in expected.columns if c not in keys]
    same = (expected[values] == actual[values]) | (expected[values].isna() & actual[values].isna())
    report = {"rows_differing": int((~same.all(axis=1)).sum()),
              "event_steps_moved": moved[keys + ["event_step_before", "event_step_after"]].to_dict("records")}
    pd.testing.assert_series_equal(merged.status_after, merged.status_before, check_names=False,
                                   obj=json.dumps(report))
