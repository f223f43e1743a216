"""Results: per-run rows (one per run) and per-grid-point summaries, as pandas tables.

Per-run columns (stable names scripts may rely on; docs/sweeps.md describes each): ``scenario``,
``controller``, ``fidelity`` (what ran, in every table), the other swept keys under their dotted
names, ``point`` (index of the grid point, as in config.yaml), ``run`` (index within its grid
point; 0 is the nominal run), ``seed`` (the run's own seed), ``nominal``, ``start_x_<i>``,
``start_y_<i>``, ``start_z_<i>`` [m] (robot i's initial position: the run's start jitter),
``status``, ``event_step``, ``robot_collision``, ``obstacle_collision``, for each robot i (scenario
order) ``arrival_time_<i>`` [s, physical], ``arrival_clock_<i>`` [s, the paper's shared clock],
``region_speed_<i>``, ``region_dspeed_<i>`` [m/s] (empty when never measured), then
``min_robot_distance``, ``min_obstacle_clearance`` [m], ``h_negative_steps``,
``liveness_activations``, ``qp_infeasible_steps``, ``steps_run`` (control steps simulated while the
run was running). Every float column is float64, whatever ``sim.dtype``.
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
        # float64 like every time column, whatever sim.dtype (the float32 clock's values are exact in it)
        rows[f"arrival_clock_{i}"] = np.where(arrived, np.asarray(m.arrival_clock)[:, i].astype(np.float64), np.nan)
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


#: Columns that name what ran, in every table (runs.parquet, summary.csv) whether swept or not.
IDENTITY_COLUMNS = ("scenario", "controller", "fidelity")

#: The statuses whose rates summary.csv gives (percent, with Wilson 95 % intervals).
RATE_STATUSES = ("success", "collision", "deadlock", "numerical_failure", "planning_failure")


def summary_keys(runs: pd.DataFrame, grid_keys: list[str]) -> list[str]:
    """The columns a summary groups by: the identity columns present, then the other swept keys."""
    return [c for c in IDENTITY_COLUMNS if c in runs.columns] + [k for k in grid_keys if k not in IDENTITY_COLUMNS]


def summarize(runs: pd.DataFrame, grid_keys: list[str], num_robots: int, paper_labels: list[str] | None) -> pd.DataFrame:
    """One row per grid point: status counts, rates with Wilson 95% intervals, Table-I columns.

    Rates are percent (``<status>_pct``, ``<status>_ci_low``, ``<status>_ci_high``). Robots are
    numbered as in runs.parquet (``..._<i>``, scenario order); ``paper_labels`` (or None) gives each
    robot's label in the paper's table, as the column ``paper_label_<i>``. Times and speeds are
    means over the runs where they are defined (arrival times over runs where that robot arrived).
    """
    keys = summary_keys(runs, grid_keys)
    groups = runs.groupby(keys, sort=False, dropna=False) if keys else [((), runs)]
    out = []
    for key, frame in groups:
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,)))
        n = len(frame)
        row["runs"] = n
        for status in STATUS_NAMES[1:]:
            row[status] = int((frame.status == status).sum())
        row["robot_collisions"] = int(frame.robot_collision.sum())
        row["obstacle_collisions"] = int(frame.obstacle_collision.sum())
        for name in RATE_STATUSES:
            low, high = wilson_interval(row[name], n)
            row[f"{name}_pct"] = 100.0 * row[name] / n
            row[f"{name}_ci_low"], row[f"{name}_ci_high"] = 100.0 * low, 100.0 * high
        nominal = frame[frame.nominal]
        row["nominal_status"] = nominal.status.iloc[0] if len(nominal) else ""
        for i in range(num_robots):
            if paper_labels:
                row[f"paper_label_{i}"] = paper_labels[i]
            row[f"mean_arrival_time_{i}"] = frame[f"arrival_time_{i}"].mean()
            row[f"mean_arrival_clock_{i}"] = frame[f"arrival_clock_{i}"].mean()
            row[f"mean_region_speed_{i}"] = frame[f"region_speed_{i}"].mean()
            row[f"mean_region_dspeed_{i}"] = frame[f"region_dspeed_{i}"].mean()
        row["min_robot_distance"] = frame.min_robot_distance.min()
        row["min_obstacle_clearance"] = frame.min_obstacle_clearance.min()
        row["h_negative_runs"] = int((frame.h_negative_steps > 0).sum())
        row["mean_liveness_activations"] = frame.liveness_activations.mean()
        out.append(row)
    return pd.DataFrame(out)
