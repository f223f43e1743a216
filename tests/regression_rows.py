"""Per-run rows of every controller x doorway/intersection x both fidelity presets, 16 runs each
(``mc.runs=15``: 15 perturbed + the nominal, one chunk of 16 on one device), through the sweep as a
user runs it. (16: the compiled batch is the same before and after each device's share was padded
to a multiple of ``lpjax.engine.batching.LANES``; batches of 8 and 16 runs can round differently.)

``python tests/regression_rows.py OUT.parquet [CASE ...]`` writes one table with a ``case`` column
(``controller/scenario/fidelity``). tests/test_regression.py compares the current code's rows with
the table recorded from the code before the controller-interface refactor
(tests/data/regression_rows_nofma.parquet, with FMA contraction off: ``XLA_FLAGS=--xla_cpu_max_isa=AVX``;
tests/data/regression_rows_default.parquet, default flags). Run it in a fresh process: the XLA
flags are read when JAX starts.
"""

from __future__ import annotations

import sys
import tempfile

CONTROLLERS = ("livepoint", "lol", "single", "orca", "mpc_cbf", "mpnet")
SCENARIOS = ("doorway", "intersection")
FIDELITIES = ("paper", "reference")
CASES = [f"{c}/{s}/{f}" for c in CONTROLLERS for s in SCENARIOS for f in FIDELITIES]


def case_rows(case: str, output_dir: str):
    from lpjax import sweep

    controller, scenario, fidelity = case.split("/")
    # sim.steps=400: the horizon the tables were recorded with (the default became 3x the straight-line time,
    # 452 and 300 steps here; this fixture is about the code paths, not the defaults)
    overrides = [f"controller={controller}", f"scenario={scenario}", f"fidelity={fidelity}", "sim.steps=400",
                 "mc.runs=15", "mc.chunk=16", "mc.compile_cache=null", "mc.devices=1"]
    _, points = sweep.expand_overrides(overrides)
    runs = sweep.execute(points, output_dir=output_dir, quiet=True)["runs"]
    runs.insert(0, "case", case)
    return runs


def main(argv: list[str]) -> None:
    import pandas as pd

    out, cases = argv[0], argv[1:] or CASES
    frames = []
    for case in cases:
        with tempfile.TemporaryDirectory() as tmp:
            frames.append(case_rows(case, tmp))
        print(case, frames[-1].status.value_counts().to_dict(), flush=True)
    pd.concat(frames, ignore_index=True).to_parquet(out)


if __name__ == "__main__":
    main(sys.argv[1:])
