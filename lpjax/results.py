"""Results: per-run rows (one per run) and per-grid-point summaries, as pandas tables, and the
Python API's result types (:class:`Results`, :class:`Records`; :mod:`lpjax.api` returns them,
:func:`lpjax.plots.load_run` reads them back from a run directory).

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

import dataclasses
import math
from typing import ClassVar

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


@dataclasses.dataclass(frozen=True, repr=False)
class Records:
    """The recorded runs (``record=[...]``) of one static group, as labelled arrays.

    The leading axis ``run`` is the recorded run j (of every grid point of the group that recorded
    it): ``point[j]`` is its grid point, ``run[j]`` its index within the point (0 = nominal),
    ``seed[j]`` its seed, ``rows.iloc[j]`` its row of :attr:`Results.runs`. Axis ``step`` is the
    control step t = 0 … sim.steps − 1: each array holds the value at the *end* of step t, at
    ``time[t]`` = (t + 1) · sim.control_dt [s]. Axis ``robot`` is the scenario's order
    (``robot[i]`` its name, with the paper's label), axis ``xyz`` is (x, y, z). :attr:`DIMS` names
    each array's axes. Floats are in ``sim.dtype``, as the rollout computed them (the values
    trajectories.npz holds).
    """

    point: np.ndarray  #: (run,) int64
    run: np.ndarray  #: (run,) int64
    seed: np.ndarray  #: (run,) int64
    time: np.ndarray  #: (step,) float64 [s]
    robot: tuple  #: (robot,) str
    position: np.ndarray  #: (run, step, robot, xyz) [m]
    velocity: np.ndarray  #: (run, step, robot, xyz) [m/s]
    barrier_value: np.ndarray  #: (run, step, robot) [m^2]: h = min ||q - p||^2 - delta^2 over the robot's cloud
    liveness_flag: np.ndarray  #: (run, step) bool: the liveness step acted
    arrived: np.ndarray  #: (run, step, robot) bool
    status: np.ndarray  #: (run, step) str: running, success, collision, ... (lpjax.metrics.STATUS_NAMES)
    rows: pd.DataFrame  #: the recorded runs' rows of Results.runs, in axis-run order

    #: Each array's axes.
    DIMS: ClassVar[dict] = {
        "point": ("run",), "run": ("run",), "seed": ("run",), "time": ("step",), "robot": ("robot",),
        "position": ("run", "step", "robot", "xyz"), "velocity": ("run", "step", "robot", "xyz"),
        "barrier_value": ("run", "step", "robot"), "liveness_flag": ("run", "step"),
        "arrived": ("run", "step", "robot"), "status": ("run", "step"),
    }
    #: The labels of axis ``xyz``.
    XYZ: ClassVar[tuple] = ("x", "y", "z")
    #: The arrays with a leading ``run`` axis and a ``step`` axis.
    ARRAYS: ClassVar[tuple] = ("position", "velocity", "barrier_value", "liveness_flag", "arrived", "status")

    def index(self, point: int, run: int) -> int:
        """Position j on axis ``run`` of run ``run`` of grid point ``point`` (KeyError if not recorded)."""
        found = np.flatnonzero((self.point == point) & (self.run == run))
        if not len(found):
            raise KeyError(f"run {run} of point {point} is not recorded here (recorded: "
                           f"{list(zip(self.point.tolist(), self.run.tolist()))})")
        return int(found[0])

    def trajectory(self, point: int, run: int) -> dict:
        """One recorded run's arrays (axes as :attr:`DIMS` without ``run``), and its ``time``."""
        j = self.index(point, run)
        return {"time": self.time, **{name: getattr(self, name)[j] for name in self.ARRAYS}}

    def __repr__(self) -> str:
        runs, steps, robots = self.position.shape[:3]
        return f"Records({runs} runs x {steps} steps x {robots} robots; points {sorted(set(self.point.tolist()))})"


@dataclasses.dataclass(frozen=True, repr=False)
class Results:
    """What a sweep produced (:func:`run`, :func:`run_points`).

    ``runs``: one row per run, the frame runs.parquet holds (same columns and dtypes; docs/sweeps.md
    names every column; ``point`` indexes :attr:`points`, ``run`` 0 is the nominal run); rows in
    the command's order (static group by group, then point, then run). ``summary``: one row per grid
    point, the frame summary.csv is written from (rates in percent, Wilson 95 % intervals).
    ``records``: one :class:`Records` per static group with recorded runs (``record=[...]``; empty
    without), in the order of trajectories.npz's ``group<g>_``. ``points``: one row per grid point
    (index ``point``), a column per swept key with the value that ran. ``config``: each grid point's
    resolved config as a plain dict (config.yaml's ``points[i].config``). ``meta``: what meta.json
    holds (provenance, compile and run times per static group in ``meta["groups"]``); its
    ``outputs`` lists the files written. ``output_dir``: where they are, None when nothing was
    written.
    """

    runs: pd.DataFrame
    summary: pd.DataFrame
    records: tuple
    points: pd.DataFrame
    config: tuple
    meta: dict
    output_dir: str | None = None

    def __repr__(self) -> str:
        return (f"Results({len(self.runs)} runs, {len(self.points)} points, {len(self.meta.get('groups', []))} static "
                f"groups, {len(self.records)} recorded groups, output_dir={self.output_dir!r})")


def records_from_sweep(record: dict) -> Records:
    """:class:`Records` from one group's record of :func:`lpjax.sweep.record_runs` (with its rows)."""
    from lpjax.metrics import STATUS_NAMES
    from lpjax.report import robot_names

    r, cfg = record["records"], record["cfg"]
    rows = record["rows"].reset_index(drop=True)
    steps, robots = r.position.shape[1], r.position.shape[2]
    return Records(
        point=rows["point"].to_numpy(np.int64), run=np.asarray(record["run"], np.int64),
        seed=rows["seed"].to_numpy(np.int64),
        time=(np.arange(steps) + 1) * float(cfg.sim.control_dt),
        robot=tuple(robot_names(robots, cfg.scenario.get("paper_labels"))),
        position=np.asarray(r.position), velocity=np.asarray(r.velocity), barrier_value=np.asarray(r.barrier_value),
        liveness_flag=np.asarray(r.liveness_flag, bool), arrived=np.asarray(r.arrived, bool),
        status=np.asarray(STATUS_NAMES)[np.asarray(r.status)], rows=rows)
