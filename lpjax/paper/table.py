"""``python -m lpjax.table`` -- the paper's Table I, regenerated: every method x scenario.

Usage::

    python -m lpjax.table                                # all controllers, doorway + intersection, 50 runs
    python -m lpjax.table fidelity=reference mc.runs=20  # any sweep override
    python -m lpjax.table controller=livepoint,lol hydra.run.dir=out/table

Each cell is ``mc.runs`` perturbed runs plus the nominal run, through the same batched
simulator as ``lpjax.sweep``. Columns as in the paper: collisions, deadlocks, success % (with
Wilson 95% intervals), time R1 / R2 (the shared clock, mean over successful runs, as the paper
reports N/A without success), speed and |change of speed| R1 / R2 in the constrained region,
plus numerical and planning failures and the compute time per control step (one run, all its robots,
amortised over a batch on this machine). The paper's published row follows each of ours. A cell of
more than two robots (``scenario=circle_swap``, docs/scenarios.md) adds the per-agent success (GCBF+'s),
the mean makespan, throughput through the constrained region and path-length ratio.
Written as ``table.md``, ``table.csv`` and ``table.tex`` next to the sweep's outputs.
"""

from __future__ import annotations

import math
import os
import sys
from importlib import resources

import numpy as np
import pandas as pd

from lpjax.config.compose import override_key
from lpjax.paper.published import METHOD_NAMES, PAPER_RUNS, paper_row
from lpjax.sweep.results import agent_summary, atomic_write, wilson_interval
from lpjax.sweep.command import run_command
from lpjax.sweep.executor import execute, expand_overrides

DEFAULT_SCENARIOS = ("doorway", "intersection")
DEFAULT_RUNS = 50


def available_controllers() -> list[str]:
    """Controller names of the config group ``controller`` (one YAML each), in the paper's order."""
    names = [p.name[: -len(".yaml")] for p in resources.files("lpjax.conf").joinpath("controller").iterdir()
             if p.name.endswith(".yaml")]
    order = list(METHOD_NAMES)
    return sorted(names, key=lambda n: (order.index(n) if n in order else len(order), n))


def table_overrides(argv: list[str]) -> list[str]:
    """The user's overrides with the table's defaults for the keys they leave out."""
    keys = {override_key(a) for a in argv if "=" in a}
    defaults = {
        "scenario": "scenario=" + ",".join(DEFAULT_SCENARIOS),
        "controller": "controller=" + ",".join(available_controllers()),
        "mc.runs": f"mc.runs={DEFAULT_RUNS}",
    }
    extra = [value for key, value in defaults.items() if key not in keys]
    if "mc.chunk" not in keys:
        runs = next((int(a.split("=", 1)[1]) for a in argv if a.startswith("mc.runs=") and "," not in a), DEFAULT_RUNS)
        # two chunks per cell: the second one's time is the compute time without the compile
        extra.append(f"mc.chunk={max(1, math.ceil((runs + 1) / 2))}")
    return extra + list(argv)


def _mean(series: pd.Series) -> float:
    values = series.dropna()
    return float(values.mean()) if len(values) else math.nan


def step_times(meta: dict) -> list[tuple[dict, float]]:
    """(static group signature, compute time per control step of one run [s]) for each group."""
    out = []
    for group in meta["groups"]:
        chunks = group["chunk_s"]
        if len(chunks) < 2:
            continue
        chunk_runs = math.ceil(group["runs"] / len(chunks))
        out.append((dict(group["group"]), float(np.min(chunks[1:])) / (chunk_runs * group["steps"])))
    return out


def _group_time(step_time: list[tuple[dict, float]], values: dict) -> float:
    for signature, seconds in step_time:
        if all(str(values.get(k, v)) == str(v) for k, v in signature.items()):
            return seconds
    return math.nan


def build_table(runs: pd.DataFrame, summary_keys: list[str], labels: dict[str, list[str]],
                step_time: list[tuple[dict, float]]) -> pd.DataFrame:
    """One row per cell (ours) followed by the paper's row for the same cell."""
    rows = []
    for key, frame in runs.groupby(summary_keys, sort=False, dropna=False):
        values = dict(zip(summary_keys, key if isinstance(key, tuple) else (key,)))
        scenario, controller = values["scenario"], values["controller"]
        robot_of = {label: i for i, label in enumerate(labels[scenario])}
        n = len(frame)
        counts = {s: int((frame.status == s).sum())
                  for s in ("success", "collision", "deadlock", "numerical_failure", "planning_failure")}
        low, high = wilson_interval(counts["success"], n)
        success = frame[frame.status == "success"]
        row = {
            **values,
            "method": METHOD_NAMES.get(controller, controller),
            "source": "lpjax",
            "runs": n,
            "collisions": counts["collision"],
            "deadlocks": counts["deadlock"],
            "numerical_failures": counts["numerical_failure"],
            "planning_failures": counts["planning_failure"],
            "success_pct": 100.0 * counts["success"] / n,
            "success_ci": f"[{100 * low:.1f}, {100 * high:.1f}]",
            "collision_ci": "[{:.1f}, {:.1f}]".format(*(100 * x for x in wilson_interval(counts["collision"], n))),
            "nominal": frame[frame.nominal].status.iloc[0] if frame.nominal.any() else "",
        }
        for label in ("R1", "R2"):
            i = robot_of[label]
            row[f"time_{label}"] = _mean(success[f"arrival_clock_{i}"])
            row[f"vel_{label}"] = _mean(frame[f"region_speed_{i}"])
            row[f"dv_{label}"] = _mean(frame[f"region_dspeed_{i}"])
        row["step_ms"] = 1e3 * _group_time(step_time, values)
        if "agents" in frame.columns and frame.agents.max() > 2:  # many robots (docs/scenarios.md): per agent
            summary = agent_summary(frame, [c for c in frame.columns if c.startswith("path_ratio_")])
            row.update(agent_success_pct=summary["agent_success_pct"], makespan=summary["mean_makespan"],
                       throughput=summary["mean_throughput"], path_ratio=summary["mean_path_ratio"])
        rows.append(row)
        paper = paper_row(scenario, controller)
        if paper is not None:
            rows.append({**values, "method": row["method"], "source": "paper", "runs": PAPER_RUNS,
                         **{k: (math.nan if v is None else v) for k, v in paper.items()}})
    return pd.DataFrame(rows)


COLUMN_TITLES = {
    "scenario": "Scenario", "method": "Method", "source": "Source", "runs": "Runs",
    "collisions": "Collisions", "deadlocks": "Deadlocks", "numerical_failures": "Num. fail.",
    "planning_failures": "Plan. fail.",
    "success_pct": "Success (%)", "success_ci": "Success 95% CI", "time_R1": "Time R1 (s)",
    "time_R2": "Time R2 (s)", "vel_R1": "Vel R1", "vel_R2": "Vel R2", "dv_R1": "|ΔV| R1",
    "dv_R2": "|ΔV| R2", "step_ms": "ms / step",
    "agent_success_pct": "Agent success (%)", "makespan": "Makespan (s)", "throughput": "Throughput (1/s)",
    "path_ratio": "Path ratio",
}


def _cell(value) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "N/A"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if abs(value) >= 100 or value == int(value):
        return f"{value:.0f}" if abs(value) >= 100 else f"{value:.4g}"
    return f"{value:.4g}"


def display_columns(table: pd.DataFrame) -> list[str]:
    extra = [c for c in table.columns if c not in COLUMN_TITLES and c not in ("controller", "collision_ci", "nominal")]
    return [c for c in ("scenario", *extra, "method", "source", "runs", "collisions", "deadlocks",
                        "numerical_failures", "planning_failures", "success_pct", "success_ci", "time_R1", "time_R2", "vel_R1",
                        "vel_R2", "dv_R1", "dv_R2", "step_ms", "agent_success_pct", "makespan", "throughput",
                        "path_ratio") if c in table.columns]


def to_markdown(table: pd.DataFrame) -> str:
    columns = display_columns(table)
    lines = ["| " + " | ".join(COLUMN_TITLES.get(c, c) for c in columns) + " |",
             "|" + "---|" * len(columns)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(_cell(row.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def to_latex(table: pd.DataFrame) -> str:
    columns = display_columns(table)

    def escape(text: str) -> str:
        for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                     ("|ΔV|", r"$|\Delta V|$")):
            text = text.replace(a, b)
        return text

    lines = [r"\begin{tabular}{" + "l" * 3 + "r" * (len(columns) - 3) + "}", r"\toprule",
             " & ".join(escape(COLUMN_TITLES.get(c, c)) for c in columns) + r" \\", r"\midrule"]
    for _, row in table.iterrows():
        lines.append(" & ".join(escape(_cell(row.get(c))) for c in columns) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:

    return run_command("lpjax.table", __doc__, argv, _table)


def _table(argv: list[str]) -> int:

    _, points = expand_overrides(table_overrides(argv))
    result = execute(points)
    runs = result["runs"]
    grid_keys = [k for k in points[0].values] if points else []
    summary_keys = ["scenario", "controller"] + [k for k in grid_keys if k not in ("scenario", "controller")]
    labels = {}
    configs = result["configs"]  # the composed grid points (cfg, hydra cfg), in order
    for cfg, _ in configs:
        labels.setdefault(cfg.scenario.name, list(cfg.scenario.get("paper_labels", [])) or ["R1", "R2"])
    for key in ("scenario", "controller"):  # a single value is not a grid key: add it as a column
        if key not in runs.columns:
            runs[key] = configs[0][0][key].name
    table = build_table(runs, summary_keys, labels, step_times(result["meta"]))
    out = result["output_dir"]
    atomic_write(os.path.join(out, "table.csv"), lambda p: table.to_csv(p, index=False))
    atomic_write(os.path.join(out, "table.md"), lambda p: open(p, "w").write(to_markdown(table)))
    atomic_write(os.path.join(out, "table.tex"), lambda p: open(p, "w").write(to_latex(table)))
    print(to_markdown(table))
    print(f"results in {out} (table.md, table.csv, table.tex, runs.parquet, summary.csv)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
