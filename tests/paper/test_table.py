"""``python -m lpjax.table``: every cell's counts come from its runs, the paper's row follows it."""

import pandas as pd

from lpjax.paper import table
from lpjax.paper.published import TABLE_I


def test_defaults_fill_only_what_the_user_leaves_out():
    out = table.table_overrides(["mc.runs=9", "controller=lol"])
    assert "scenario=doorway,intersection" in out and "mc.chunk=5" in out
    assert not any(o.startswith("controller=") and o != "controller=lol" for o in out)
    assert {"livepoint", "lol"} <= set(table.available_controllers())


def test_table_cli_writes_three_formats_with_the_paper_rows(tmp_path):
    out = tmp_path / "t"
    assert table.main(["scenario=doorway,intersection", "controller=livepoint", "sim.steps=6", "mc.runs=2",
                       f"hydra.run.dir={out}"]) == 0
    frame = pd.read_csv(out / "table.csv")
    runs = pd.read_parquet(out / "runs.parquet")
    ours = frame[frame.source == "lpjax"]
    assert len(ours) == 2 and set(ours.scenario) == {"doorway", "intersection"}
    for _, row in ours.iterrows():
        cell = runs[runs.scenario == row.scenario]
        assert row.runs == len(cell) == 3
        assert row.collisions == (cell.status == "collision").sum()
        assert row.deadlocks == (cell.status == "deadlock").sum()  # 6 steps: nobody arrives
        assert row.step_ms > 0
    paper = frame[frame.source == "paper"].set_index("scenario")
    assert paper.loc["doorway", "time_R2"] == TABLE_I[("doorway", "livepoint")][4] == 11.68
    assert "| LivePoint | paper |" in (out / "table.md").read_text()
    assert r"\begin{tabular}" in (out / "table.tex").read_text()


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert table.main(["cbf.delta=-1", f"hydra.run.dir={tmp_path / 'bad'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cbf.delta=-1" in err[0]
    assert not (tmp_path / "bad").exists()
