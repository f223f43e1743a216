"""Every notebook (analysis/*.py, jupytext percent format) executes top to bottom at its small size:
converted by jupytext, its ``parameters`` cell overridden by papermill, run by nbclient in the
``python3`` kernel that ipykernel provides (no kernelspec needs installing: jupyter_client finds
ipykernel's own). The kernel imports this checkout's lpjax (PYTHONPATH) and writes its figures to a
temporary folder; the test checks that each expected file is there and that no cell failed.

The small sizes share one static configuration (intersection, fidelity=paper, 150 steps; the
gradient notebooks float64), so with JAX's persistent compile cache the kernels compile each
program once. Full-size runs: ``-m slow``.
"""

import os
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "analysis"
SMALL_STEPS = 150

#: name -> (small-size parameters, files each run must write into OUT)
SMALL = {
    "liveness_sensitivity": (
        {"RUNS": 1, "STEPS": SMALL_STEPS,
         "CHANGES": {"scenario": "intersection", "fidelity": "paper", "liveness.thresh": "0.1,0.4",
                     "liveness.zeta": "1.5,3"}},
        ["rates_heatmap.png", "phase_success.png", "phase_time.png", "phase_dspeed.png", "on_curve_rates.png",
         "findings.txt", "per_point.csv"]),
    "safety_margin": (
        {"RUNS": 1, "STEPS": SMALL_STEPS,
         "CHANGES": {"scenario": "intersection", "cbf.delta": "0.08,0.12", "cbf.alpha0": "2,4", "cbf.alpha1": "2,4"}},
        ["rates_alpha_heatmap.png", "distances_time.png", "per_point.csv", "findings.txt"]),
    "gradients": (
        {"RUNS": 3, "STEPS": SMALL_STEPS, "ZETAS": [1.75, 2.0, 2.5], "SCENARIOS": ["intersection"]},
        ["gradient_vs_quotient.csv", "gradient_vs_quotient.png", "along_zeta.png", "findings.txt"]),
    "global_sensitivity": (
        {"N": 2, "RUNS": 1, "STEPS": SMALL_STEPS, "SCENARIOS": ["intersection"], "NUM_RESAMPLES": 50},
        ["sobol_indices.csv", "sobol_indices.png", "findings.txt"]),
    "tuning": (
        {"STEPS": SMALL_STEPS, "RUNS": 3, "ITERATIONS": 2, "MC_RUNS": 15},
        ["history.csv", "descent.png", "fresh_seed_check.csv", "fresh_seed_check.png", "findings.txt"]),
}


def execute(name: str, parameters: dict, out_dir: Path, timeout: int = 900) -> float:
    """Run notebook ``name`` with ``parameters`` (OUT set to ``out_dir``); the executed .ipynb is
    written beside the outputs. Returns the wall time [s]."""
    import jupytext
    import nbformat
    import papermill

    notebook = jupytext.read(NOTEBOOKS / f"{name}.py")
    source = out_dir / f"{name}.source.ipynb"
    nbformat.write(notebook, source)
    env_before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env_before] if env_before else []))
    started = time.perf_counter()
    try:
        papermill.execute_notebook(str(source), str(out_dir / f"{name}.ipynb"),
                                   parameters={**parameters, "OUT": str(out_dir)}, kernel_name="python3",
                                   cwd=str(ROOT), execution_timeout=timeout, progress_bar=False)
    finally:
        if env_before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = env_before
    return time.perf_counter() - started


@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_runs_at_small_size(name, tmp_path):
    parameters, files = SMALL[name]
    seconds = execute(name, parameters, tmp_path)
    missing = [f for f in files if not (tmp_path / f).is_file()]
    assert not missing, f"{name} did not write {missing}"
    print(f"{name}: {seconds:.0f} s", file=sys.stderr)


def is_notebook(path: Path) -> bool:
    """A jupytext percent-format notebook (the scripts beside them, e.g. rates_vs_key.py, are not)."""
    return "format_name: percent" in path.read_text().split("# ---", 2)[1] if path.read_text().startswith("# ---") else False


def test_every_notebook_is_tested_and_paired_with_its_executed_ipynb():
    import nbformat

    notebooks = sorted(p.stem for p in NOTEBOOKS.glob("*.py") if is_notebook(p))
    assert notebooks == sorted(SMALL)
    for name in notebooks:  # the paired .ipynb is committed with its outputs (figures a reader sees)
        executed = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
        assert executed.metadata["jupytext"]["formats"] == "ipynb,py:percent"
        assert any(cell.get("outputs") for cell in executed.cells if cell.cell_type == "code"), name


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SMALL))
def test_notebook_runs_at_full_size(name, tmp_path):
    """The parameter cell as committed (docs/notebooks.md: 1 to 12 minutes each on 2 CPU cores)."""
    seconds = execute(name, {}, tmp_path, timeout=3600)
    missing = [f for f in SMALL[name][1] if not (tmp_path / f).is_file()]
    assert not missing, f"{name} did not write {missing}"
    print(f"{name} (full size): {seconds:.0f} s", file=sys.stderr)
