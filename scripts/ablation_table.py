"""The barrier ablation's table (issue 16) from the run directories of sweeps/barriers_ablation.sh.

    python scripts/ablation_table.py OUT_DIR [OUT_DIR ...]

Every ``runs.parquet`` below OUT_DIR is one variant (its directory, relative to OUT_DIR, names it);
each row of the Markdown table printed is one variant x grid point x game: success / collision /
deadlock counts with the success rate's Wilson 95 % interval, robot and obstacle collisions, the
slower robot's arrival time (mean over successful runs, physical time arrival_time_i) [s], the smallest robot
distance and obstacle clearance over all runs [m], QP-infeasible steps, and the compute time per
run-step [ms] (the sweep's run time without the compile, over the control steps its runs
executed; lockstep batches on this machine's devices).
"""

from __future__ import annotations

import json
import pathlib
import sys

import pandas as pd

from lpjax.sweep.results import wilson_interval

def variant_rows(directory: pathlib.Path, name: str) -> list[dict]:
    runs = pd.read_parquet(directory / "runs.parquet")
    meta = json.loads((directory / "meta.json").read_text())
    config_points = _point_labels(directory)
    rows = []
    for (scenario, point), group in runs.groupby(["scenario", "point"]):
        n = len(group)
        success = int((group.status == "success").sum())
        low, high = wilson_interval(success, n)
        slower = group[["arrival_time_0", "arrival_time_1"]].max(axis=1)[group.status == "success"]
        label = name + (f" ({config_points[point]})" if config_points.get(point) else "")
        rows.append({
            "variant": label, "game": scenario, "runs": n,
            "success": f"{success} ({100 * success / n:.1f} % [{100 * low:.1f}, {100 * high:.1f}])",
            "collision": int((group.status == "collision").sum()),
            "robot / obstacle": f"{int(group.robot_collision.sum())} / {int(group.obstacle_collision.sum())}",
            "deadlock": int((group.status == "deadlock").sum()),
            "slower robot [s]": round(float(slower.mean()), 2) if len(slower) else None,
            "min robot dist [m]": round(float(group.min_robot_distance.min()), 4),
            "min clearance [m]": round(float(group.min_obstacle_clearance.min()), 4),
            "QP infeasible": int(group.qp_infeasible_steps.sum()),
            "_run_s": meta["run_s"], "_steps": int(runs.steps_run.sum()),
        })
    for row in rows:  # the sweep's run time is shared by its points: per executed run-step
        row["ms / run-step"] = round(1e3 * row.pop("_run_s") / row.pop("_steps"), 4)
    return rows


def _point_labels(directory: pathlib.Path) -> dict[int, str]:
    """point -> 'key=value, ...' over the sweep's grid keys (manifest.json), '' for a single point."""
    manifest = json.loads((directory / "manifest.json").read_text())
    keys = manifest.get("grid_keys", [])
    labels = {}
    for index, point in enumerate(manifest.get("points", [])):
        shown = []
        for key in keys:
            node = point["config"]
            for part in key.split("."):
                node = node.get(part, {}) if isinstance(node, dict) else {}
            if not isinstance(node, dict):  # a group (scenario, controller) is named by its own column
                shown.append(f"{key}={node}")
        labels[index] = ", ".join(shown)
    return labels


def markdown(table: pd.DataFrame) -> str:
    """A GitHub table of ``table``'s columns (no extra dependency)."""
    cells = [[("" if value is None or value != value else str(value)) for value in row] for row in table.values]
    lines = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    rows = []
    for top in map(pathlib.Path, argv):
        for parquet in sorted(top.rglob("runs.parquet")):
            rows.extend(variant_rows(parquet.parent, str(parquet.parent.relative_to(top))))
    table = pd.DataFrame(rows).sort_values(["game", "variant"], kind="stable")
    print(markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
