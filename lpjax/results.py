"""Results: per-run rows (one per run) and per-grid-point summaries, as pandas tables.

Per-run columns (stable names scripts may rely on): the swept keys under their dotted names,
``point`` (index of the grid point, as in config.yaml), ``run`` (index within its grid point; 0 is the
nominal run), ``seed`` (the run's own seed),
``nominal``, ``status``, ``event_step``, ``robot_collision``, ``obstacle_collision``, for each robot i (scenario order) ``arrival_time_<i>``
[s, physical], ``arrival_clock_<i>`` [s, the paper's shared clock], ``region_speed_<i>``,
``region_dspeed_<i>`` [m/s] (empty when never measured), then ``min_robot_distance``,
``min_obstacle_clearance`` [m], ``h_negative_steps``, ``liveness_activations``,
``qp_infeasible_steps``, ``steps_run`` (control steps simulated while the run was running).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from lpjax.metrics import NO_DISTANCE, STATUS_NAMES, RunMetrics
from lpjax.store import atomic_write  # noqa: F401 (re-exported)

#: z for a two-sided 95% interval.
Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate; (nan, nan) for zero trials."""
    if trials == 0:
        return math.nan, math.nan
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def run_rows(metrics: RunMetrics, control_dt: np.ndarray) -> pd.DataFrame:
    """Per-run metric columns from a batch of :class:`RunMetrics` (numpy leaves, leading axis B)."""
    m = metrics
    rows: dict[str, np.ndarray] = {
        "status": np.array(STATUS_NAMES, dtype=object)[np.asarray(m.status)],
        "event_step": np.asarray(m.event_step),
        "robot_collision": np.asarray(m.robot_collision),
        "obstacle_collision": np.asarray(m.obstacle_collision),
    }
    arrival_step = np.asarray(m.arrival_step)
    for i in range(arrival_step.shape[1]):
        arrived = arrival_step[:, i] >= 0
        rows[f"arrival_time_{i}"] = np.where(arrived, (arrival_step[:, i] + 1) * control_dt, np.nan)
        rows[f"arrival_clock_{i}"] = np.where(arrived, np.asarray(m.arrival_clock)[:, i], np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.asarray(m.region_speed_sum) / np.asarray(m.region_speed_count)
        dspeed = np.asarray(m.region_dspeed_sum) / np.asarray(m.region_dspeed_count)
    for i in range(speed.shape[1]):
        rows[f"region_speed_{i}"] = speed[:, i]
        rows[f"region_dspeed_{i}"] = dspeed[:, i]
    for name in ("min_robot_distance", "min_obstacle_clearance"):
        value = np.asarray(getattr(m, name)).astype(np.float64)
        rows[name] = np.where(value >= NO_DISTANCE, np.nan, value)
    for name in ("h_negative_steps", "liveness_activations", "qp_infeasible_steps", "steps_run"):
        rows[name] = np.asarray(getattr(m, name))
    return pd.DataFrame(rows)


def summarize(runs: pd.DataFrame, grid_keys: list[str], num_robots: int, paper_labels: list[str] | None) -> pd.DataFrame:
    """One row per grid point: status counts, rates with Wilson 95% intervals, Table-I columns.

    Times and speeds are means over the runs where they are defined (arrival times over runs
    where that robot arrived). ``paper_labels`` names each robot as in the paper's table.
    """
    keys = grid_keys if grid_keys else None
    groups = runs.groupby(keys, sort=False, dropna=False) if keys else [((), runs)]
    out = []
    labels = paper_labels or [f"robot{i}" for i in range(num_robots)]
    for key, frame in groups:
        row = dict(zip(grid_keys, key if isinstance(key, tuple) else (key,)))
        n = len(frame)
        row["runs"] = n
        for status in STATUS_NAMES[1:]:
            row[status] = int((frame.status == status).sum())
        low, high = wilson_interval(row["success"], n)
        row["robot_collisions"] = int(frame.robot_collision.sum())
        row["obstacle_collisions"] = int(frame.obstacle_collision.sum())
        row["success_pct"] = 100.0 * row["success"] / n
        row["success_ci_low"], row["success_ci_high"] = 100.0 * low, 100.0 * high
        for name in ("collision", "deadlock", "numerical_failure"):
            low, high = wilson_interval(row[name], n)
            row[f"{name}_rate"] = row[name] / n
            row[f"{name}_ci_low"], row[f"{name}_ci_high"] = low, high
        nominal = frame[frame.nominal]
        row["nominal_status"] = nominal.status.iloc[0] if len(nominal) else ""
        for i, label in enumerate(labels):
            row[f"time_{label}"] = frame[f"arrival_time_{i}"].mean()
            row[f"clock_{label}"] = frame[f"arrival_clock_{i}"].mean()
            row[f"vel_{label}"] = frame[f"region_speed_{i}"].mean()
            row[f"dv_{label}"] = frame[f"region_dspeed_{i}"].mean()
        row["min_robot_distance"] = frame.min_robot_distance.min()
        row["min_obstacle_clearance"] = frame.min_obstacle_clearance.min()
        row["h_negative_runs"] = int((frame.h_negative_steps > 0).sum())
        row["mean_liveness_activations"] = frame.liveness_activations.mean()
        out.append(row)
    return pd.DataFrame(out)
