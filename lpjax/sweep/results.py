"""Results: per-run rows (one per run) and per-grid-point summaries, as pandas tables, and the
Python API's result types (:class:`Results`, :class:`Records`; :mod:`lpjax.api` returns them,
:func:`lpjax.figures.plots.load_run` reads them back from a run directory).

Per-run columns (stable names scripts may rely on; docs/sweeps.md describes each): ``scenario``,
``controller``, ``fidelity`` (what ran, in every table), the other swept keys under their dotted
names, each derived key that followed its inputs (``liveness.thresh`` from ``liveness.zeta``,
``sim.steps`` from the straight-line time; lpjax.config.derived.DERIVED_KEYS) with the value that ran,
``point`` (index of the grid point, as in config.yaml), ``run`` (index within its grid
point; 0 is the nominal run), ``seed`` (the run's own seed), ``nominal``, ``start_x_<i>``,
``start_y_<i>``, ``start_z_<i>`` [m] (robot i's initial position: the run's start jitter),
``status``, ``event_step``, ``robot_collision``, ``obstacle_collision``, for each robot i (scenario
order) ``arrival_time_<i>`` [s, physical], ``arrival_clock_<i>`` [s, the paper's shared clock],
``region_speed_<i>``, ``region_dspeed_<i>`` [m/s] (empty when never measured), then
``min_robot_distance``, ``min_obstacle_clearance`` [m], ``h_negative_steps``,
``liveness_activations``, ``qp_infeasible_steps``, ``steps_run`` (control steps simulated while the
run was running), then the many-robot columns of :func:`robot_rows` (docs/scenarios.md), then the
first contact's ``contact_*`` columns and its ``contact_cause`` (:func:`contact_rows`; docs/barriers.md). Every float
column is float64, whatever ``sim.dtype``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import ClassVar

import numpy as np
import pandas as pd

from lpjax.config.derived import DERIVED_KEYS
from lpjax.sim.contact import contact_cause
from lpjax.sim.metrics import NO_DISTANCE, STATUS_NAMES, RunMetrics
from lpjax.sweep.report import robot_names
from lpjax.sweep.store import atomic_write  # noqa: F401 (re-exported)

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
    rows.update(robot_rows(m, control_dt))
    rows.update(contact_rows(m.contact))
    return pd.DataFrame(rows)


def contact_rows(record) -> dict:
    """The ``contact_*`` columns of a batch of :class:`lpjax.sim.contact.ContactRecord` (leading axis B):
    ``contact_robot`` (-1: no contact), ``contact_partner`` (the touched robot; -1: a static obstacle or
    none), ``contact_feasible``, ``contact_active`` (the QP at the contact step), ``contact_infeasible_age``
    (steps since the robot's last infeasible QP; -1: never), ``contact_breach_steps`` (steps in a row with
    h < 0 at their start, up to the contact step; 0: h >= 0 when it began), ``contact_tracking_gap``
    [m/s^2], ``contact_partner_approach``, ``contact_own_approach`` [m], ``contact_switch_age`` (steps
    since the nearest point last jumped; -1: never), ``contact_sensed_excess`` [m^2] (the perceived h
    above the true one) and ``contact_cause`` (:func:`lpjax.sim.contact.contact_cause`; ``none`` without
    a contact)."""
    robot = np.asarray(record.robot, np.int64)
    contacted = robot >= 0
    partner = np.where(contacted, np.asarray(record.partner, np.int64), -1)
    floats = {name: np.where(contacted, np.asarray(getattr(record, name)).astype(np.float64), np.nan)
              for name in ("tracking_gap", "partner_approach", "own_approach", "sensed_excess")}
    return {
        "contact_robot": robot,
        "contact_partner": partner,
        "contact_feasible": np.asarray(record.feasible, bool) & contacted,
        "contact_active": np.asarray(record.active, bool) & contacted,
        "contact_infeasible_age": np.where(contacted, np.asarray(record.infeasible_age, np.int64), -1),
        "contact_breach_steps": np.where(contacted, np.asarray(record.breach_steps, np.int64), -1),
        "contact_switch_age": np.where(contacted, np.asarray(record.switch_age, np.int64), -1),
        **{f"contact_{name}": value for name, value in floats.items()},
        "contact_cause": contact_cause(robot, partner, record.infeasible_age, floats["tracking_gap"],
                                       floats["partner_approach"], record.breach_steps, floats["sensed_excess"]),
    }


def robot_rows(metrics: RunMetrics, control_dt: np.ndarray) -> dict:
    """The many-robot columns of a batch of :class:`RunMetrics` (leading axis B; docs/scenarios.md).

    Per robot i: ``path_length_<i>`` [m] (flown),
    ``path_ratio_<i>`` (arrived robots only: (flown + its distance to the goal at arrival) /
    |goal - start|, >= 1, 1 for a straight flight), ``region_entry_time_<i>``, ``region_exit_time_<i>``
    [s] (the ends of the first and last control steps it was in the constrained region). Per run
    (over the controlled robots, ``agents`` of them): ``agents_arrived``, ``agents_collided``,
    ``agents_succeeded`` (arrived and never collided: GCBF+'s success), ``makespan`` [s] (the last
    arrival; successful runs only), ``region_crossings`` (robots that were in the region and then
    arrived: passed through it to their goal) and ``throughput`` [robots/s]: the crossings over the
    window from the first crossing robot's entry to the last one's exit.
    """
    m = metrics
    dt = np.asarray(control_dt, np.float64)[:, None]
    agent = np.asarray(m.agent, bool)
    arrival = np.asarray(m.arrival_step, np.int64)
    arrived = (arrival >= 0) & agent
    collided = np.asarray(m.robot_collided, bool) & agent
    entry, last = np.asarray(m.region_entry_step, np.int64), np.asarray(m.region_last_step, np.int64)
    path = np.asarray(m.path_length).astype(np.float64)
    straight = np.asarray(m.straight_distance).astype(np.float64)
    completed = path + np.asarray(m.arrival_offset).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(arrived & (straight > 0), completed / straight, np.nan)
    crossed = arrived & (entry >= 0) & (last < arrival)
    rows: dict[str, np.ndarray] = {}
    for i in range(arrival.shape[1]):
        rows[f"path_length_{i}"] = np.where(agent[:, i], path[:, i], np.nan)
        rows[f"path_ratio_{i}"] = ratio[:, i]
        rows[f"region_entry_time_{i}"] = np.where((entry[:, i] >= 0) & agent[:, i], (entry[:, i] + 1) * dt[:, 0], np.nan)
        rows[f"region_exit_time_{i}"] = np.where((last[:, i] >= 0) & agent[:, i], (last[:, i] + 1) * dt[:, 0], np.nan)
    success = np.asarray(STATUS_NAMES, dtype=object)[np.asarray(m.status)] == "success"
    last_arrival = np.max(np.where(arrived, arrival, -1), axis=1)
    crossings = crossed.sum(axis=1)
    first_in = np.min(np.where(crossed, entry, np.iinfo(np.int64).max // 2), axis=1)
    last_in = np.max(np.where(crossed, last, -1), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        throughput = np.where(crossings > 0, crossings / ((last_in - first_in + 1) * dt[:, 0]), np.nan)
    rows.update({
        "agents": agent.sum(axis=1).astype(np.int64),
        "agents_arrived": arrived.sum(axis=1).astype(np.int64),
        "agents_collided": collided.sum(axis=1).astype(np.int64),
        "agents_succeeded": (arrived & ~collided).sum(axis=1).astype(np.int64),
        "makespan": np.where(success & (last_arrival >= 0), (last_arrival + 1) * dt[:, 0], np.nan),
        "region_crossings": crossings.astype(np.int64),
        "throughput": throughput,
    })
    return rows


#: Columns that name what ran, in every table (runs.parquet, summary.csv) whether swept or not.
IDENTITY_COLUMNS = ("scenario", "controller", "fidelity")

#: The statuses whose rates summary.csv gives (percent, with Wilson 95 % intervals).
RATE_STATUSES = ("success", "collision", "deadlock", "numerical_failure", "planning_failure")


def summary_keys(runs: pd.DataFrame, grid_keys: list[str]) -> list[str]:
    """The columns a summary groups by: the identity columns present, then the other swept keys, then
    the derived keys' columns present (lpjax.config.derived.DERIVED_KEYS; functions of the grid point, so
    they split no group: summary.csv carries the value that ran)."""
    swept = [c for c in IDENTITY_COLUMNS if c in runs.columns] + [k for k in grid_keys if k not in IDENTITY_COLUMNS]
    return swept + [k for k in DERIVED_KEYS if k in runs.columns and k not in swept]


def summarize(runs: pd.DataFrame, grid_keys: list[str], num_robots: int, paper_labels: list[str] | None) -> pd.DataFrame:
    """One row per grid point: status counts, rates with Wilson 95% intervals, Table-I columns.

    Rates are percent (``<status>_pct``, ``<status>_ci_low``, ``<status>_ci_high``). Robots are
    numbered as in runs.parquet (``..._<i>``, scenario order); ``paper_labels`` (or None) gives each
    robot's label in the paper's table, as the column ``paper_label_<i>``. Times and speeds are
    means over the runs where they are defined (arrival times over runs where that robot arrived).
    """
    keys = summary_keys(runs, grid_keys)
    groups = runs.groupby(keys, sort=False, dropna=False) if keys else [((), runs)]
    # grid points of several robot counts (scenario.count=4,8,16): every robot's columns
    num_robots = max(num_robots, len([c for c in runs.columns if re.fullmatch(r"arrival_time_\d+", c)]))
    ratios = [c for c in runs.columns if re.fullmatch(r"path_ratio_\d+", c)]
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
            if paper_labels and i < len(paper_labels):
                row[f"paper_label_{i}"] = paper_labels[i]
            row[f"mean_arrival_time_{i}"] = frame[f"arrival_time_{i}"].mean()
            row[f"mean_arrival_clock_{i}"] = frame[f"arrival_clock_{i}"].mean()
            row[f"mean_region_speed_{i}"] = frame[f"region_speed_{i}"].mean()
            row[f"mean_region_dspeed_{i}"] = frame[f"region_dspeed_{i}"].mean()
        row["min_robot_distance"] = frame.min_robot_distance.min()
        row["min_obstacle_clearance"] = frame.min_obstacle_clearance.min()
        row["h_negative_runs"] = int((frame.h_negative_steps > 0).sum())
        row["mean_liveness_activations"] = frame.liveness_activations.mean()
        row.update(agent_summary(frame, ratios))
        out.append(row)
    return pd.DataFrame(out)


#: The per-agent rates summary.csv gives (GCBF+'s, over every robot of every run): name -> the run column counting it.
AGENT_RATES = {"success": "agents_succeeded", "collision": "agents_collided", "arrival": "agents_arrived"}


def agent_rate(counts: np.ndarray, agents: np.ndarray, z: float = Z95) -> tuple[float, float, float]:
    """A per-agent rate over runs, percent: sum(counts) / sum(agents), with a 95 % interval that
    treats the run, not the robot, as the independent unit (robots of one run share their fate): the
    normal interval of the ratio estimator, whose variance is sum_j (c_j - p a_j)^2 / (R (R - 1) a_mean^2)
    over the R runs, clipped to [0, 100]; (nan, nan) for fewer than 2 runs."""
    counts, agents = np.asarray(counts, np.float64), np.asarray(agents, np.float64)
    total = agents.sum()
    if total == 0:
        return math.nan, math.nan, math.nan
    p = counts.sum() / total
    runs = len(counts)
    if runs < 2:
        return 100.0 * p, math.nan, math.nan
    half = z * math.sqrt(np.sum((counts - p * agents) ** 2) / (runs * (runs - 1))) / agents.mean()
    return 100.0 * p, 100.0 * max(0.0, p - half), 100.0 * min(1.0, p + half)


def agent_summary(frame: pd.DataFrame, ratios: list[str]) -> dict:
    """The many-robot columns of one grid point's summary (docs/scenarios.md): per-agent rates with
    their intervals (:func:`agent_rate`), the mean makespan [s] (successful runs), the crossings of the
    constrained region and the mean throughput [robots/s] (runs with a crossing), and the mean
    path-length ratio over every arrived robot of every run."""
    if "agents" not in frame.columns:  # rows without the many-robot columns
        return {}
    row = {"agents": int(frame.agents.sum())}
    for name, column in AGENT_RATES.items():
        pct, low, high = agent_rate(frame[column].to_numpy(), frame.agents.to_numpy())
        row[f"agent_{name}_pct"], row[f"agent_{name}_ci_low"], row[f"agent_{name}_ci_high"] = pct, low, high
    row["mean_makespan"] = frame.makespan.mean()
    row["region_crossings"] = int(frame.region_crossings.sum())
    row["mean_throughput"] = frame.throughput.mean()
    values = frame[ratios].to_numpy(np.float64).ravel() if ratios else np.zeros(0)
    values = values[np.isfinite(values)]
    row["mean_path_ratio"] = float(values.mean()) if len(values) else math.nan
    return row


@dataclasses.dataclass(frozen=True, repr=False)
class Records:
    """The recorded runs (``record=[...]``) of one static group, as labelled arrays.

    The leading axis ``run`` is the recorded run j (of every grid point of the group that recorded
    it): ``point[j]`` is its grid point, ``run[j]`` its index within the point (0 = nominal),
    ``seed[j]`` its seed, ``rows.iloc[j]`` its row of :attr:`Results.runs`. Axis ``step`` is the
    control step t = 0 … sim.steps − 1: each array holds the value at the *end* of step t, at
    ``time[t]`` = (t + 1) · sim.control_dt [s] (the group's first point's: ``sim.control_dt`` is dynamic, so
    points that differ in it share a group; each run's own times are its rows' columns). Axis ``robot`` is the scenario's order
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
    status: np.ndarray  #: (run, step) str: running, success, collision, ... (lpjax.sim.metrics.STATUS_NAMES)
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
    """:class:`Records` from one group's record of :func:`lpjax.sweep.executor.record_runs` (with its rows)."""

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
