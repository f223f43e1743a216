"""sweeps/contact_causes.sh and scripts/contact_cause_table.py, the commands of docs/barriers.md's cause
table, run as the docs show them (one game, one variant, a short horizon)."""

import os
import pathlib
import subprocess
import sys

import pandas as pd

from lpjax.sim.contact import CAUSES

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_the_cause_table_commands_run_and_count_every_first_contact(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "GAMES": "circle_swap_4", "VARIANTS": "point_mass",
           "PATH": f"{pathlib.Path(sys.executable).parent}:{os.environ['PATH']}"}
    subprocess.run(["bash", str(ROOT / "sweeps/contact_causes.sh"), str(tmp_path), "mc.runs=1", "sim.steps=200"],
                   check=True, env=env, cwd=tmp_path, capture_output=True)
    runs = pd.read_parquet(tmp_path / "circle_swap_4-point_mass" / "runs.parquet")
    table = subprocess.run([sys.executable, str(ROOT / "scripts/contact_cause_table.py"), str(tmp_path)],
                           check=True, env=env, capture_output=True, text=True).stdout.splitlines()
    header = [cell.strip() for cell in table[0].strip("|").split("|")]
    row = dict(zip(header, (cell.strip() for cell in table[2].strip("|").split("|"))))
    assert row["game"] == "circle_swap_4" and row["variant"] == "point_mass" and int(row["runs"]) == len(runs)
    contacted = int((runs.robot_collision | runs.obstacle_collision).sum())
    assert int(row["contact"]) == contacted > 0
    # every first contact has one cause, and the table's recomputed causes are the column's
    assert sum(int(row[c]) for c in CAUSES if c != "none") == contacted
    counts = runs.contact_cause.value_counts()
    assert all(int(row[c]) == int(counts.get(c, 0)) for c in CAUSES if c != "none")
