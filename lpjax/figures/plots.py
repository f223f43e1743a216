"""Figures: the paper's figures from recorded runs, and the figures of a sweep.

Every figure function is pure: it takes a source and returns a :class:`matplotlib.figure.Figure`
(nothing is shown or saved; no pyplot state). A source is a :class:`lpjax.sweep.results.Results` (what
:func:`lpjax.run` returns), a run directory (its files read by :func:`load_run`), or, for the
record figures, a :class:`lpjax.sweep.results.Records` with its config (``config=``).

From recorded runs (``record=[...]``), one static group at a time (``group``: the index in
``Results.records``, trajectories.npz's ``group<g>_``):

- :func:`trajectories_figure` -- top-down paths over the obstacles and the constrained region;
  starts, arrivals, collisions (the body and the obstacle touched) and timeouts marked;
- :func:`distances_figure` -- per step the inter-robot centre distance and each robot's clearance
  to the static obstacles, against the CBF boundary and the contact distances;
- :func:`liveness_figure` -- the liveness angle of each pair at every liveness step against
  ``liveness.thresh``, the steps where the liveness step acted marked;
- :func:`speeds_figure` -- each robot's speed, the time it spent in the constrained region shaded,
  with its mean speed there (runs.parquet's ``region_speed_<i>``);
- :func:`animation` -- the runs moving, top-down (a matplotlib ``FuncAnimation``; GIF through the
  Pillow writer, MP4 where ffmpeg exists: :func:`save_animation`).

Each recorded run has one colour in all of them (:func:`run_colors`: the j-th recorded run of the
group), each robot one line style; red marks collisions only.

From a sweep (runs.parquet, summary.csv): :func:`rates_figure` (success, collision and deadlock
rates against one swept key, Wilson 95 % bands), :func:`heatmap_figure` (the rates over two swept
keys), :func:`arrival_times_figure` (each robot's arrival times per grid point).

The quantities that the record does not hold are computed here, on the host, from the recorded
positions and velocities with lpjax's own definitions: the liveness angle with
:func:`lpjax.liveness.pairwise.liveness_angle` from the states at the start of each step (the states the
liveness step reads), the static clearance as the distance to the nearest point of the scenario's
sampled static cloud (:func:`lpjax.sim.from_config.scenario_from_config`, the cloud perception searches).

:func:`write_figures` writes every figure a source supports; ``python -m lpjax.plot RUN_DIR``
(:mod:`lpjax.plot`) and a sweep's ``plots=true`` call it. docs/figures.md lists the files.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from lpjax.config.schema import KEYS, parse_shard
from lpjax.liveness.pairwise import liveness_angle
from lpjax.sim.from_config import DYNAMIC_KEYS, scenario_from_config, scenario_spheres
from lpjax.sim.metrics import COLLISION, RUNNING, STATUS_NAMES
from lpjax.sweep.report import robot_names
from lpjax.sweep.results import IDENTITY_COLUMNS, Records, Results, summarize

#: Line style of robot i (cycled).
ROBOT_STYLES = ("-", "--", ":", "-.")
COLLISION_COLOR = "#d62728"
#: Colours of the figures that compare robots (arrival times) or lines of a sweep (rates), not runs.
ROBOT_COLORS = ("#4c72b0", "#dd8452", "#55a868", "#8172b3", "#937860", "#da8bc3", "#8c8c8c", "#ccb974")
#: The rates a sweep's figures show first (the others only when some run ended so).
MAIN_STATUSES = ("success", "collision", "deadlock")
OTHER_STATUSES = ("numerical_failure", "planning_failure")
STATUS_CMAPS = {"success": "Greens", "collision": "Reds", "deadlock": "Blues", "numerical_failure": "Purples",
                "planning_failure": "Oranges"}


class PlotError(ValueError):
    """A source that cannot give the figure asked for (one line for the user)."""


def save_and_show(fig, name: str, directory: str, dpi: int = 90) -> str:
    """Save ``fig`` as ``directory/name`` and, in a notebook (IPython importable), display the file;
    returns the path. The notebooks in analysis/ bind ``directory`` to their output folder."""
    path = os.path.join(directory, name)
    fig.savefig(path, dpi=dpi)
    try:
        from IPython.display import Image, display
    except ImportError:  # a script: the file is the figure
        return path
    display(Image(filename=path))
    return path


# ---------------------------------------------------------------------------------------------
# records on disk


def save_records(path: str, records: list[dict]) -> None:
    """Write recorded trajectories as plain arrays (npz, no pickle): per group g the record's
    fields as ``group<g>_<field>``, ``group<g>_run`` and, from the recorded runs' rows,
    ``group<g>_point`` (each recorded run's grid point)."""
    arrays = {}
    for g, record in enumerate(records):
        r = record["records"]
        arrays[f"group{g}_run"] = np.asarray(record["run"])
        if record.get("rows") is not None:
            arrays[f"group{g}_point"] = record["rows"]["point"].to_numpy(np.int64)
        for name in r._fields:
            arrays[f"group{g}_{name}"] = np.asarray(getattr(r, name))
    np.savez_compressed(path, **arrays)


def _grid_value(cfg, key: str):
    """The value that ran for swept ``key`` (as :func:`lpjax.sweep.executor.grid_value`)."""
    from omegaconf import OmegaConf

    value = OmegaConf.select(cfg, key)
    if OmegaConf.is_config(value):
        name = value.get("name")
        return name if name is not None else OmegaConf.to_yaml(value)
    return value


def _recorded_points(values: list[dict], configs: list, groups: int) -> list[np.ndarray]:
    """For a trajectories.npz without ``group<g>_point`` (written before it was saved): each
    recorded group's points, rebuilt as the sweep plans them (grid points grouped by the values of
    their static keys, in order; the recorded runs of each point of a group, point-major)."""

    by_signature: dict[tuple, list[int]] = {}
    for index, point_values in enumerate(values):
        signature = tuple(sorted((k, str(v)) for k, v in point_values.items() if k not in DYNAMIC_KEYS))
        by_signature.setdefault(signature, []).append(index)
    out = []
    for members in by_signature.values():
        points = []
        for p in members:
            cfg = configs[p]
            shard, shards = parse_shard(cfg.mc.shard)
            wanted = {int(r) for r in cfg.record}
            points += [p for r in range(int(cfg.mc.runs) + 1) if r % shards == shard and r in wanted]
        if points:
            out.append(np.asarray(points, np.int64))
    if len(out) != groups:
        raise PlotError(f"trajectories.npz holds {groups} recorded group(s), config.yaml plans {len(out)}")
    return out


def load_run(run_dir) -> "Results":  # noqa: F821 (lpjax.sweep.results.Results)
    """A run directory's files as :class:`lpjax.sweep.results.Results`: ``runs`` (runs.parquet),
    ``summary`` (summary.csv, or summarised from the runs), ``records`` (trajectories.npz, with each
    recorded run's row of runs.parquet), ``points`` (a column per swept key), ``config`` (each grid
    point's resolved config, config.yaml's), ``meta`` (meta.json, or empty). Raises
    :class:`PlotError` (one line) for a directory without results."""
    import json

    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise PlotError(f"{run_dir}: no such directory")
    path = {name: os.path.join(run_dir, name) for name in
            ("runs.parquet", "summary.csv", "config.yaml", "meta.json", "trajectories.npz")}
    if not os.path.exists(path["runs.parquet"]) or not os.path.exists(path["config.yaml"]):
        missing = [n for n in ("runs.parquet", "config.yaml") if not os.path.exists(path[n])]
        inside = sorted(d for d in os.listdir(run_dir)
                        if os.path.exists(os.path.join(run_dir, d, "runs.parquet")))
        hint = (f"; its subdirectories {', '.join(inside[:4])}{' ...' if len(inside) > 4 else ''} hold results "
                "(plot each, or merge them with python -m lpjax.merge)" if inside else
                "; write results there with python -m lpjax.sweep hydra.run.dir=DIR")
        raise PlotError(f"{run_dir}: no lpjax results (no {' or '.join(missing)}){hint}")
    import pandas as pd
    from omegaconf import OmegaConf

    runs = pd.read_parquet(path["runs.parquet"])
    written = OmegaConf.to_container(OmegaConf.load(path["config.yaml"]))
    grid_keys = list(written.get("grid_keys") or [])
    entries = written.get("points") or []
    if not entries:
        raise PlotError(f"{path['config.yaml']}: no grid points")
    configs = [OmegaConf.create(p["config"]) for p in entries]
    first = configs[0]
    num_robots = len(first.scenario.starts)
    labels = list(first.scenario.get("paper_labels") or []) or None
    if os.path.exists(path["summary.csv"]):
        summary = pd.read_csv(path["summary.csv"])
    else:
        summary = summarize(runs, grid_keys, num_robots, labels if labels and len(labels) == num_robots else None)
    meta = {}
    if os.path.exists(path["meta.json"]):
        with open(path["meta.json"]) as handle:
            meta = json.load(handle)
    records = []
    if os.path.exists(path["trajectories.npz"]):
        with np.load(path["trajectories.npz"]) as npz:
            arrays = {name: npz[name] for name in npz.files}
        groups = sorted({int(m.group(1)) for m in map(re.compile(r"group(\d+)_run$").match, arrays) if m})
        inferred = None
        if any(f"group{g}_point" not in arrays for g in groups):
            inferred = _recorded_points([p.get("values", {}) for p in entries], configs, len(groups))
        by_run = runs.set_index(["point", "run"])
        for g in groups:
            run = arrays[f"group{g}_run"].astype(np.int64)
            point = arrays[f"group{g}_point"].astype(np.int64) if inferred is None else inferred[g]
            cfg = configs[int(point[0])]
            position = arrays[f"group{g}_position"]
            rows = by_run.loc[list(zip(point.tolist(), run.tolist()))].reset_index()[list(runs.columns)]
            records.append(Records(
                point=point, run=run, seed=rows["seed"].to_numpy(np.int64),
                time=(np.arange(position.shape[1]) + 1) * float(cfg.sim.control_dt),
                robot=tuple(robot_names(position.shape[2], cfg.scenario.get("paper_labels"))),
                position=position, velocity=arrays[f"group{g}_velocity"],
                barrier_value=arrays[f"group{g}_barrier_value"],
                liveness_flag=arrays[f"group{g}_liveness_flag"].astype(bool),
                arrived=arrays[f"group{g}_arrived"].astype(bool),
                status=np.asarray(STATUS_NAMES)[arrays[f"group{g}_status"]], rows=rows))
    points = pd.DataFrame({key: [_grid_value(cfg, key) for cfg in configs] for key in grid_keys},
                          index=pd.RangeIndex(len(configs), name="point"))
    return Results(runs=runs, summary=summary, records=tuple(records), points=points,
                   config=tuple(OmegaConf.to_container(cfg) for cfg in configs), meta=meta, output_dir=run_dir)


def _results(source):
    """A :class:`lpjax.sweep.results.Results` from a Results or a run directory."""
    if isinstance(source, (str, os.PathLike)):
        return load_run(source)

    if isinstance(source, Results):
        return source
    raise TypeError(f"{type(source).__name__}: a source is lpjax.Results or a run directory's path")


class _Group:
    """One recorded group: ``records``, ``configs`` (point -> its DictConfig), ``cfg`` (the group's
    static config: its first point's), ``index``."""

    def __init__(self, records, configs: dict, index: int = 0):
        self.records, self.configs, self.index = records, configs, index
        self.cfg = configs[int(records.point[0])]

    def config(self, j: int):
        """The config of recorded run j's grid point."""
        return self.configs[int(self.records.point[j])]

    def per_run(self, key: str) -> np.ndarray:
        """A config value for each recorded run, float."""
        from omegaconf import OmegaConf

        return np.asarray([float(OmegaConf.select(self.config(j), key)) for j in range(len(self.records.run))])


def _group(source, group: int = 0, config=None) -> _Group:
    """The recorded group ``group`` of ``source`` (Results, a run directory, or Records with
    ``config``: one config for all its points, or a sequence / mapping point -> config)."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(source, _Group):
        return source
    if isinstance(source, Records):
        if config is None:
            raise PlotError("Records need their config: config=Results.config (or one point's config)")
        points = sorted({int(p) for p in source.point})
        if isinstance(config, (dict, DictConfig)) and "scenario" in config:
            configs = {p: OmegaConf.create(config) if isinstance(config, dict) else config for p in points}
        else:
            configs = {p: OmegaConf.create(config[p]) if isinstance(config[p], dict) else config[p] for p in points}
        return _Group(source, configs, group)
    results = _results(source)
    if not results.records:
        raise PlotError("no recorded runs (record=[...] keeps trajectories: record=[0,1])")
    if not 0 <= group < len(results.records):
        raise PlotError(f"group {group}: the source holds {len(results.records)} recorded group(s)")
    records = results.records[group]
    configs = {int(p): OmegaConf.create(results.config[int(p)]) for p in sorted(set(records.point.tolist()))}
    return _Group(records, configs, group)


# ---------------------------------------------------------------------------------------------
# what the figures plot, computed on the host


def run_colors(count: int) -> list:
    """The colour of the j-th recorded run of a group, the same in every figure (tab10 without its
    red, which marks collisions)."""
    import matplotlib

    palette = [c for i, c in enumerate(matplotlib.colormaps["tab10"].colors) if i != 3]
    return [palette[j % len(palette)] for j in range(count)]


def step_masks(records, replayed: int = -1) -> dict:
    """Who took part in each control step t of each recorded run: ``running`` (run, step) -- the
    run was running when step t began; ``present`` (run, step, robot) -- the robot had not
    arrived before step t; ``controlled`` (run, step, robot) -- both, and not the replayed robot
    (the robots whose clearance the rollout scores and whose pairs the liveness step tests)."""
    status, arrived = np.asarray(records.status), np.asarray(records.arrived, bool)
    runs, steps, k = arrived.shape
    running = np.ones((runs, steps), bool)
    running[:, 1:] = status[:, :-1] == "running"
    present = np.ones((runs, steps, k), bool)
    present[:, 1:] = ~arrived[:, :-1]
    controlled = present & running[:, :, None]
    if 0 <= replayed < k:
        controlled[:, :, replayed] = False
    return {"running": running, "present": present, "controlled": controlled}


def robot_pairs(k: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(k) for j in range(i + 1, k)]


def robot_distances(records) -> tuple[list, np.ndarray]:
    """(pairs, distance (run, step, pair) [m]): the centre distance |p_i - p_j| of each pair at the
    end of each step (``records.time``), NaN where one of the two had arrived before the step or the
    run had ended (the pairs the rollout's collision test scores)."""
    position = np.asarray(records.position, np.float64)
    masks = step_masks(records)
    pairs = robot_pairs(position.shape[2])
    out = np.full(position.shape[:2] + (len(pairs),), np.nan)
    for n, (i, j) in enumerate(pairs):
        valid = masks["running"] & masks["present"][:, :, i] & masks["present"][:, :, j]
        out[:, :, n] = np.where(valid, np.linalg.norm(position[:, :, i] - position[:, :, j], axis=-1), np.nan)
    return pairs, out


def static_cloud(cfg) -> np.ndarray:
    """The scenario's sampled static obstacle points (N, 3) [m]: the cloud perception searches."""

    cloud = scenario_from_config(cfg).static_cloud
    return np.asarray(cloud.points, np.float64)[np.asarray(cloud.mask, bool)]


def obstacle_clearance(records, cfg) -> np.ndarray | None:
    """Each robot's clearance (run, step, robot) [m]: the distance from its centre at the end of
    each step to the nearest point of the scenario's static cloud (perception's
    ``static_clearance``), NaN where the robot was not controlled in that step (arrived, replayed,
    or the run ended). None for a scenario without static obstacles."""
    from scipy.spatial import cKDTree

    points = static_cloud(cfg)
    if not len(points):
        return None
    position = np.asarray(records.position, np.float64)
    distance, _ = cKDTree(points).query(position.reshape(-1, 3))
    distance = distance.reshape(position.shape[:3])
    masks = step_masks(records, int(cfg.controller.get("replayed_robot", -1)))
    return np.where(masks["controlled"], distance, np.nan)


def start_states(records) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity (run, step, robot, 3) at the *start* of each step: the recorded state
    of the step before, and at step 0 the run's start (runs.parquet's start columns) at rest."""
    position = np.asarray(records.position)
    velocity = np.asarray(records.velocity)
    start_p = np.empty_like(position)
    start_v = np.zeros_like(velocity)
    start_p[:, 1:], start_v[:, 1:] = position[:, :-1], velocity[:, :-1]
    k = position.shape[2]
    columns = [f"start_{a}_{i}" for i in range(k) for a in "xyz"]
    rows = getattr(records, "rows", None)
    if rows is not None and all(c in rows for c in columns):
        start_p[:, 0] = rows[columns].to_numpy(np.float64).reshape(-1, k, 3).astype(position.dtype)
    else:
        start_p[:, 0] = position[:, 0]
    return start_p, start_v


def liveness_angles(group) -> tuple[list, np.ndarray]:
    """(pairs, ell (run, step, pair) [rad]): the liveness angle
    :func:`lpjax.liveness.pairwise.liveness_angle` of each pair (dp = p_j - p_i, dv = v_j - v_i, with the
    config's ``fidelity.liveness_fold`` and each run's ``liveness.epsilon``) from the states at the
    start of each step -- what step t's liveness step tests (at step 0 the robots are at rest:
    pi/2) -- NaN where the pair was not tested (a robot arrived or replayed, or the run ended)."""
    import jax
    import jax.numpy as jnp

    records, cfg = group.records, group.cfg
    fold = bool(cfg.fidelity.liveness_fold)
    position, velocity = start_states(records)
    masks = step_masks(records, int(cfg.controller.get("replayed_robot", -1)))
    pairs = robot_pairs(position.shape[2])
    runs, steps = position.shape[:2]
    out = np.full((runs, steps, len(pairs)), np.nan)
    if not pairs:
        return pairs, out
    epsilon = np.broadcast_to(group.per_run("liveness.epsilon")[:, None], (runs, steps)).astype(position.dtype)
    angle = jax.vmap(lambda dp, dv, eps: liveness_angle(dp, dv, eps, fold))
    for n, (i, j) in enumerate(pairs):
        dp = (position[:, :, j] - position[:, :, i]).reshape(-1, 3)
        dv = (velocity[:, :, j] - velocity[:, :, i]).reshape(-1, 3)
        ell = np.asarray(angle(jnp.asarray(dp), jnp.asarray(dv), jnp.asarray(epsilon.reshape(-1))), np.float64)
        valid = masks["running"] & masks["controlled"][:, :, i] & masks["controlled"][:, :, j]
        out[:, :, n] = np.where(valid, ell.reshape(runs, steps), np.nan)
    return pairs, out


def speeds(records) -> np.ndarray:
    """Each robot's speed |v| (run, step, robot) [m/s] at the end of each step."""
    return np.linalg.norm(np.asarray(records.velocity, np.float64), axis=-1)


def region_mask(records, cfg) -> np.ndarray:
    """(run, step, robot): the robot was controlled in step t and ended it inside the scenario's
    constrained region (the closed box ``scenario.region``): the samples runs.parquet's
    ``region_speed_<i>`` averages."""
    region = cfg.scenario.get("region") or {}
    lower = np.asarray(region.get("lower", [-np.inf] * 3), np.float64)
    upper = np.asarray(region.get("upper", [np.inf] * 3), np.float64)
    position = np.asarray(records.position)
    inside = np.all((position >= lower.astype(position.dtype)) & (position <= upper.astype(position.dtype)), axis=-1)
    return inside & step_masks(records, int(cfg.controller.get("replayed_robot", -1)))["controlled"]


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, stop] index ranges where a 1-D mask is True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


# ---------------------------------------------------------------------------------------------
# labels


def _identity(cfg) -> str:
    return f"{cfg.scenario.name} · {cfg.controller.name} · fidelity={cfg.fidelity.name}"


def _title(what: str, group: _Group) -> str:
    points = sorted(group.configs)
    text = f"{what}\n{_identity(group.cfg)}"
    if len(points) > 1:
        text += f" · points {', '.join(map(str, points))}"
    return text


def _ended(row, dt: float) -> str:
    """How a run ended, short: ``success 4.96 s``, ``collision 2.10 s``, ``timed out 8.00 s``."""
    status, step = str(row["status"]), int(row["event_step"])
    if status == "deadlock":
        return f"timed out {int(row['steps_run']) * dt:.2f} s" if "steps_run" in row else "timed out"
    what = {"collision": "robot collision" if bool(row.get("robot_collision")) and not bool(
        row.get("obstacle_collision")) else "obstacle collision" if bool(row.get("obstacle_collision")) and not bool(
        row.get("robot_collision")) else "collision"}.get(status, status.replace("_", " "))
    return f"{what} {(step + 1) * dt:.2f} s"


def _run_labels(group: _Group) -> list[str]:
    records = group.records
    many = len(group.configs) > 1
    dt = float(group.cfg.sim.control_dt)
    out = []
    for j, (_, row) in enumerate(records.rows.iterrows()):
        label = (f"point {int(records.point[j])} " if many else "") + f"run {int(records.run[j])}"
        label += " (nominal)" if int(records.run[j]) == 0 else ""
        out.append(f"{label}: {_ended(row, dt)}")
    return out


def _value_text(value: float, unit: str) -> str:
    return f"{value:.3g} {unit}".strip()


def key_label(key: str) -> str:
    """An axis label for a config key: the key with its unit from the schema (``cbf.delta [m]``;
    ``[-]`` for a number without one, nothing for a name)."""

    spec = KEYS.get(key)
    if spec is None:
        return key
    unit = re.match(r"\s*\[([^\]]+)\]", spec.meta.get("doc") or "")
    if unit:
        return f"{key} [{unit.group(1)}]"
    return f"{key} [-]" if spec.kind in ("int", "float") else key


def _legend_right(ax, handles=None, **kwargs):
    return ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
                     borderaxespad=0.0, **kwargs)


def _threshold_lines(ax, values: np.ndarray, label: str, unit: str, **style) -> list:
    """One horizontal line per distinct value (one per grid point where they differ); the handles."""
    from matplotlib.lines import Line2D

    distinct = sorted(set(np.round(values, 12).tolist()))
    handles = []
    for n, value in enumerate(distinct):
        line_style = dict(style, ls=style.get("ls", "--") if n == 0 else (0, (1, 1 + n)))
        ax.axhline(value, **line_style, zorder=2)
        handles.append(Line2D([], [], **line_style, label=f"{label} = {_value_text(value, unit)}"))
    return handles


# ---------------------------------------------------------------------------------------------
# record figures


def collision_geometry(position: np.ndarray, centers: np.ndarray, radii: np.ndarray, robot_radius: float,
                       obstacle: bool, robot: bool, exclude: int = -1) -> dict:
    """Where one step's collision was: ``position`` (k, 3) at the collision step. ``obstacle``: the
    robot nearest an obstacle sphere (surface distance minus body radius) and that sphere's index;
    ``robot``: the closest pair of robots. ``exclude``: a robot that is not controlled (replayed)."""
    out = {}
    k = position.shape[0]
    if obstacle and len(centers):
        gap = np.linalg.norm(position[:, None, :] - centers[None, :, :], axis=-1) - radii[None, :] - robot_radius
        if 0 <= exclude < k:
            gap[exclude] = np.inf
        who, which = np.unravel_index(np.argmin(gap), gap.shape)
        out["obstacle"] = (int(who), int(which), float(gap[who, which]))
    if robot and k > 1:
        distance = np.linalg.norm(position[:, None, :] - position[None, :, :], axis=-1)
        distance[np.diag_indices(k)] = np.inf
        a, b = np.unravel_index(np.argmin(distance), distance.shape)
        out["robot"] = (int(min(a, b)), int(max(a, b)), float(distance[a, b]))
    return out


def _run_rows(record: dict) -> list[dict]:
    """How each recorded run ended, from the sweep's rows (``record["rows"]``) or, without them, from
    the recorded statuses."""

    rows = record.get("rows")
    if rows is not None:
        return [dict(r) for _, r in rows.iterrows()]
    status = np.asarray(record["records"].status)
    out = []
    for j, run in enumerate(record["run"]):
        ended = np.flatnonzero(status[j] != RUNNING)
        final = int(status[j, -1])
        out.append({"run": int(run), "nominal": int(run) == 0, "point": 0,
                    "status": STATUS_NAMES[final] if final != RUNNING else "deadlock",
                    "event_step": int(ended[0]) if len(ended) else -1,
                    "obstacle_collision": final == COLLISION, "robot_collision": final == COLLISION})
    return out


def _draw_obstacles(ax, cfg):
    import matplotlib.patches as mpatches

    centers, radii = scenario_spheres(cfg)
    for c, r in zip(centers, radii):
        ax.add_patch(mpatches.Circle((c[0], c[1]), r, facecolor="0.82", edgecolor="0.55", lw=0.8, zorder=1))
    return centers, radii


def _draw_region(ax, cfg) -> bool:
    """The constrained region (where the speed metrics are taken), shaded, after the limits are set:
    an unbounded axis spans the view. False when the region is unbounded in x and y."""
    import matplotlib.patches as mpatches

    region = cfg.scenario.get("region") or {}
    lower = np.asarray(region.get("lower", [-np.inf] * 3), float)[:2]
    upper = np.asarray(region.get("upper", [np.inf] * 3), float)[:2]
    if not (np.isfinite(lower).any() or np.isfinite(upper).any()):
        return False
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    view_low, view_high = np.array([xlim[0], ylim[0]]), np.array([xlim[1], ylim[1]])
    span = view_high - view_low
    low = np.where(np.isfinite(lower), lower, view_low - span)
    high = np.where(np.isfinite(upper), upper, view_high + span)
    ax.add_patch(mpatches.Rectangle(tuple(low), *(high - low), facecolor="0.5", alpha=0.10, edgecolor="none",
                                    zorder=0))
    ax.add_patch(mpatches.Rectangle(tuple(low), *(high - low), fill=False, ec="0.4", ls="--", lw=0.8, zorder=2))
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)
    return True


def _panel(ax, record: dict, group_cfg, colors, many_points: bool):
    import matplotlib.patches as mpatches
    from matplotlib.lines import Line2D

    centers, radii = _draw_obstacles(ax, group_cfg)
    touched = set()
    replayed = int(group_cfg.controller.get("replayed_robot", -1))
    dt = float(group_cfg.sim.control_dt)
    radius = float(group_cfg.sensor.robot_radius)
    positions = np.asarray(record["records"].position)  # (runs, T, k, 3)
    arrived = np.asarray(record["records"].arrived)  # (runs, T, k)
    k = positions.shape[2]
    names = robot_names(k, group_cfg.scenario.get("paper_labels"))
    run_handles, used = [], {"start"}
    for j, row in enumerate(_run_rows(record)):
        color = colors[j % len(colors)]
        path = positions[j]
        step = int(row["event_step"])
        end = step if step >= 0 else path.shape[0] - 1
        for i in range(k):
            ax.plot(path[:, i, 0], path[:, i, 1], color=color, lw=1.4, ls=ROBOT_STYLES[i % len(ROBOT_STYLES)],
                    alpha=0.9, zorder=3)
            ax.plot(path[0, i, 0], path[0, i, 1], "o", mfc="white", mec=color, ms=6, mew=1.5, zorder=4)
            reached = np.flatnonzero(arrived[j, :, i])
            if len(reached):
                used.add("arrived")
                p = path[reached[0], i]
                ax.plot(p[0], p[1], "o", color=color, mec="black", ms=7, zorder=5)
        what = row["status"]
        if what == "collision":
            used.add("collision")
            geometry = collision_geometry(path[end], centers, radii, radius, bool(row["obstacle_collision"]),
                                          bool(row["robot_collision"]), replayed)
            kinds = []
            if "obstacle" in geometry:
                who, which, gap = geometry["obstacle"]
                p = path[end, who]
                touched.add(which)
                ax.add_patch(mpatches.Circle((p[0], p[1]), radius, fill=False, ec=COLLISION_COLOR, lw=1, ls=":",
                                             zorder=6))
                ax.plot(p[0], p[1], "X", color=COLLISION_COLOR, mec=color, mew=1.5, ms=12, zorder=7)
                kinds.append(f"{names[who]} into obstacle {which}")
            if "robot" in geometry:
                a, b, distance = geometry["robot"]
                pa, pb = path[end, a], path[end, b]
                ax.plot([pa[0], pb[0]], [pa[1], pb[1]], color=COLLISION_COLOR, lw=2, zorder=6)
                for p in (pa, pb):
                    ax.add_patch(mpatches.Circle((p[0], p[1]), radius, fill=False, ec=COLLISION_COLOR, lw=1, ls=":",
                                                 zorder=6))
                middle = (pa + pb) / 2
                ax.plot(middle[0], middle[1], "X", color=COLLISION_COLOR, mec=color, mew=1.5, ms=12, zorder=7)
                kinds.append(f"robots {a}-{b} {distance:.3f} m apart")
            ended = f"collision at {(step + 1) * dt:.2f} s: " + ", ".join(kinds)
        elif what == "deadlock":
            used.add("timed out")
            for i in range(k):
                ax.plot(path[-1, i, 0], path[-1, i, 1], "s", color=color, mec="black", ms=7, zorder=5)
            ended = f"timed out at {path.shape[0] * dt:.2f} s"
        elif what == "success":
            times = [row.get(f"arrival_time_{i}") for i in range(k)]
            ended = f"success at {(step + 1) * dt:.2f} s" + (
                " (" + ", ".join(f"robot {i} {t:.2f} s" for i, t in enumerate(times)) + ")"
                if all(t is not None and np.isfinite(t) for t in times) else "")
        else:
            ended = f"{what.replace('_', ' ')} at {(step + 1) * dt:.2f} s"
        label = f"run {int(row['run'])}" + (" (nominal)" if bool(row["nominal"]) else "")
        if many_points:
            label = f"point {int(row['point'])} " + label
        run_handles.append(Line2D([], [], color=color, lw=2.5, label=f"{label}: {ended}"))
    for which in touched:  # the obstacles a run touched, outlined
        c, r = centers[which], radii[which]
        ax.add_patch(mpatches.Circle((c[0], c[1]), r, fill=False, ec=COLLISION_COLOR, lw=2.2, zorder=2))
        ax.annotate(f"obstacle {which}", (c[0], c[1]), ha="center", va="center", fontsize=7, color=COLLISION_COLOR,
                    zorder=2)
    goals = np.asarray(group_cfg.scenario.goals, dtype=float)
    ax.scatter(goals[:, 0], goals[:, 1], marker="*", s=160, color="gold", edgecolor="black", zorder=8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    if _draw_region(ax, group_cfg):  # the constrained region, where the speed metrics are taken
        used.add("region")
    style_handles = [Line2D([], [], color="0.2", lw=1.4, ls=ROBOT_STYLES[i % len(ROBOT_STYLES)],
                            label=names[i] + (" (replayed)" if i == replayed else "")) for i in range(k)]
    markers = {  # the legend shows the markers this panel uses
        "start": Line2D([], [], ls="", marker="o", mfc="white", mec="0.2", mew=1.5, label="start"),
        "arrived": Line2D([], [], ls="", marker="o", color="0.6", mec="black", label="arrived (within the arrival "
                                                                                      "radius of its goal)"),
        "collision": Line2D([], [], ls="", marker="X", color=COLLISION_COLOR, mec="0.2", mew=1.5, ms=10,
                            label="collision, edged in the run's colour (bodies dotted, obstacle outlined)"),
        "timed out": Line2D([], [], ls="", marker="s", color="0.6", mec="black", label="timed out (last position)"),
        "region": mpatches.Patch(facecolor="0.5", alpha=0.25, edgecolor="0.4", ls="--",
                                 label="constrained region (speed metrics)"),
    }
    marker_handles = [h for name, h in markers.items() if name in used]
    marker_handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="black", ms=12, label="goal"))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(_identity(group_cfg))
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(handles=run_handles + style_handles + marker_handles, loc="upper center", bbox_to_anchor=(0.5, -0.1),
              fontsize=8, ncol=1, frameon=False)


def _trajectory_figure(panels: list[tuple[dict, object]]):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5 * len(panels), 8.5))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (record, cfg) in zip(axes, panels):
        rows = record.get("rows")
        many_points = rows is not None and rows["point"].nunique() > 1
        _panel(ax, record, cfg, run_colors(len(record["run"])), many_points)
    return fig


def trajectories_figure(source, groups=None, config=None):
    """Top-down (x, y) paths of every recorded run over the obstacle spheres and the constrained
    region (shaded), one panel per recorded group (``groups``: their indices, default all):
    each run's start, where each robot arrived, where the run collided (the bodies, the obstacle
    touched) or where it stood when it timed out; the legend says how each run ended."""

    if isinstance(source, Records):
        chosen = [_group(source, 0, config)]
    else:
        results = _results(source)
        if not results.records:
            raise PlotError("no recorded runs (record=[...] keeps trajectories: record=[0,1])")
        chosen = [_group(results, g) for g in (range(len(results.records)) if groups is None else groups)]
    return _trajectory_figure([({"records": g.records, "run": g.records.run, "rows": g.records.rows}, g.cfg)
                               for g in chosen])


def plot_trajectories(path: str, records: list[dict], cfg=None) -> None:
    """Save the top-down plot of the sweep's recorded groups (:func:`lpjax.sweep.executor.record_runs`'
    dicts): one panel per group, drawn with that group's scenario (``record["cfg"]``; ``cfg``: the
    fallback for records without one); ``record["rows"]`` says how each run ended (else the
    recorded statuses do)."""
    fig = _trajectory_figure([(record, record.get("cfg", cfg)) for record in records])
    fig.savefig(path, dpi=120, bbox_inches="tight")


def _event_markers(ax, group: _Group, j: int, time: np.ndarray, series: np.ndarray, robots: tuple, kind: str,
                   limit: float, color):
    """On a per-step series (step,) of run j that follows ``robots``: a filled dot where it ends
    because one of them arrived, and a red X at the run's collision of this ``kind`` (robot,
    obstacle) where the series is below ``limit`` (the contact distance) there."""
    records = group.records
    row = records.rows.iloc[j]
    valid = np.flatnonzero(np.isfinite(series))
    if not len(valid):
        return
    last = valid[-1]
    if row["status"] == "collision" and bool(row.get(f"{kind}_collision")):
        step = int(row["event_step"])
        # an obstacle contact is scored from the position at the start of the step (its end in
        # the step before); a robot contact from the end of the step
        at = max(step - 1, 0) if kind == "obstacle" else step
        if np.isfinite(series[at]) and series[at] < limit:
            ax.plot(time[at], series[at], "X", color=COLLISION_COLOR, mec=color, mew=1.2, ms=10, zorder=6)
    if last < len(series) - 1 and np.any(np.asarray(records.arrived)[j, last, list(robots)]):
        ax.plot(time[last], series[last], "o", color=color, mec="black", ms=5, zorder=5)


def _zoom_inset(ax, time: np.ndarray, series: list, limits: list, markers: list):
    """A zoomed inset of a distance panel around its closest approach, when the main axes' scale
    hides it (the minimum within a few centimetres of the lowest limit, far below the top):
    ``series`` [(y (step,), style dict)], ``limits`` [(value, style dict)], ``markers`` [(x, y,
    style dict)]. Placed in the corner the data cross least."""
    values = np.concatenate([y for y, _ in series]) if series else np.zeros(0)
    if not np.isfinite(values).any() or not limits:
        return None
    limit = min(value for value, _ in limits)
    low, top = np.nanmin(values), np.nanmax(values)
    if low > limit + 0.05 or top - limit < 10 * max(low - limit, 0.005):
        return None
    which = int(np.nanargmin(values))
    at = time[which % len(time)]
    finite = np.flatnonzero(np.isfinite(np.stack([y for y, _ in series])).any(axis=0))
    x0, x1 = max(time[0], at - 0.3), min(time[finite[-1]] + 0.02, at + 0.15)
    minima = [np.nanmin(y) for y, _ in series if np.isfinite(y).any()]
    y0 = min(low, limit) - 0.005
    y1 = max(min(max(minima) + 0.008, limit + 0.08), max(low, limit) + 0.02)
    # the corner the plotted points cross least (axes fractions)
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    fx = (np.tile(time, len(series)) - xlim[0]) / (xlim[1] - xlim[0])
    fy = (values - ylim[0]) / (ylim[1] - ylim[0])
    corners = [(0.56, 0.42), (0.12, 0.42), (0.34, 0.42), (0.56, 0.1), (0.12, 0.1)]
    crossed = [np.sum((fx > cx - 0.02) & (fx < cx + 0.42) & (fy > cy - 0.02) & (fy < cy + 0.52)) for cx, cy in corners]
    cx, cy = corners[int(np.argmin(crossed))]
    inset = ax.inset_axes([cx, cy, 0.4, 0.5])
    for y, style in series:
        inset.plot(time, y, **style)
    for value, style in limits:
        inset.axhline(value, **style)
    for x, y, style in markers:
        inset.plot(x, y, **style)
    inset.set_xlim(x0, x1)
    inset.set_ylim(y0, y1)
    inset.tick_params(labelsize=7)
    inset.grid(True, lw=0.3, alpha=0.5)
    inset.set_title("closest approach, zoomed [m]", fontsize=7)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")
    return inset


def _drawn(ax, steps: int):
    """What a panel drew, to redraw in an inset: its per-step series, its horizontal limit lines,
    its single-point markers, each with its style."""
    series, limits, markers = [], [], []
    for line in ax.get_lines():
        style = dict(color=line.get_color(), ls=line.get_linestyle(), lw=line.get_linewidth(),
                     alpha=line.get_alpha(), marker=line.get_marker(), ms=line.get_markersize(),
                     mfc=line.get_markerfacecolor(), mec=line.get_markeredgecolor(), mew=line.get_markeredgewidth(),
                     zorder=line.get_zorder())
        x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if len(x) == steps:
            series.append((y, style))
        elif len(x) == 2 and line.get_transform() is not ax.transData and y[0] == y[1]:
            limits.append((float(y[0]), {k: style[k] for k in ("color", "ls", "lw")}))
        elif len(x) == 1:
            markers.append((x, y, {**style, "ls": ""}))
    return series, limits, markers


def distances_figure(source, group: int = 0, config=None):
    """Per step, the inter-robot centre distance of each pair (top; against the collision distance
    ``metrics.collision_distance`` and the CBF boundary delta + robot radius, where the barrier of a
    robot's sampled sphere is zero) and each robot's clearance to the static obstacles (bottom;
    against the body radius, below which a body touches an obstacle, and the CBF boundary delta).
    The lines end where a robot arrived (a dot) or the run ended; a red X marks a collision."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    g = _group(source, group, config)
    records, cfg = g.records, g.cfg
    time = np.asarray(records.time)
    k = records.position.shape[2]
    pairs, distance = robot_distances(records)
    clearance = obstacle_clearance(records, cfg)
    panels = (["pair"] if pairs else []) + (["clearance"] if clearance is not None else [])
    if not panels:
        raise PlotError(f"{cfg.scenario.name}: one robot and no static obstacles: no distances to plot")
    colors = run_colors(len(records.run))
    labels = _run_labels(g)
    fig = Figure(figsize=(10, 3.6 * len(panels) + 0.8), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    delta, radius = g.per_run("cbf.delta"), g.per_run("sensor.robot_radius")
    for ax, panel in zip(axes, panels):
        handles = [Line2D([], [], color=c, lw=2, label=label) for c, label in zip(colors, labels)]
        if panel == "pair":
            many = len(pairs) > 1
            for j in range(len(records.run)):
                for n, (a, b) in enumerate(pairs):
                    ax.plot(time, distance[j, :, n], color=colors[j], lw=1.3,
                            ls=ROBOT_STYLES[n % len(ROBOT_STYLES)] if many and len(pairs) <= 4 else "-", alpha=0.9)
                    _event_markers(ax, g, j, time, distance[j, :, n], (a, b), "robot",
                                   float(g.per_run("metrics.collision_distance")[j]), colors[j])
            if many and len(pairs) <= 4:
                handles += [Line2D([], [], color="0.2", ls=ROBOT_STYLES[n % len(ROBOT_STYLES)],
                                   label=f"robots {a}-{b}") for n, (a, b) in enumerate(pairs)]
            collision = g.per_run("metrics.collision_distance")
            boundary = delta + radius
            if np.allclose(collision, boundary):
                handles += _threshold_lines(ax, boundary, "CBF boundary δ + robot radius = collision distance",
                                            "m", color=COLLISION_COLOR, lw=1.2)
            else:
                handles += _threshold_lines(ax, collision, "collision distance", "m", color=COLLISION_COLOR, lw=1.2)
                handles += _threshold_lines(ax, boundary, "CBF boundary δ + robot radius", "m", color="0.3", lw=1.0,
                                            ls=":")
            ax.set_ylabel("centre distance between robots [m]")
            ax.set_title("inter-robot distance" + (f" ({len(pairs)} pairs)" if many else ""), fontsize=10)
        else:
            for j in range(len(records.run)):
                for i in range(k):
                    ax.plot(time, clearance[j, :, i], color=colors[j], lw=1.3, ls=ROBOT_STYLES[i % len(ROBOT_STYLES)],
                            alpha=0.9)
                    _event_markers(ax, g, j, time, clearance[j, :, i], (i,), "obstacle", float(radius[j]), colors[j])
            handles += [Line2D([], [], color="0.2", ls=ROBOT_STYLES[i % len(ROBOT_STYLES)], label=records.robot[i])
                        for i in range(k)]
            if np.allclose(radius, delta):
                handles += _threshold_lines(ax, delta, "CBF boundary δ = body radius (contact)", "m",
                                            color=COLLISION_COLOR, lw=1.2)
            else:
                handles += _threshold_lines(ax, radius, "body radius (contact)", "m", color=COLLISION_COLOR, lw=1.2)
                handles += _threshold_lines(ax, delta, "CBF boundary δ", "m", color="0.3", lw=1.0, ls=":")
            ax.set_ylabel("clearance to static obstacles [m]")
            ax.set_title("each robot's distance to the nearest static obstacle point", fontsize=10)
        handles += [Line2D([], [], ls="", marker="o", color="0.6", mec="black", label="robot arrived (removed)"),
                    Line2D([], [], ls="", marker="X", color=COLLISION_COLOR, ms=9, label="collision")]
        ax.set_ylim(bottom=0)
        ax.grid(True, lw=0.3, alpha=0.5)
        _legend_right(ax, handles)
        _zoom_inset(ax, time, *_drawn(ax, len(time)))
    axes[-1].set_xlabel("time [s] (end of each control step)")
    fig.suptitle(_title("Distances per step", g), fontsize=11)
    return fig


def liveness_figure(source, group: int = 0, config=None):
    """The liveness angle ell [rad] of each pair at every step's liveness step (from the states at
    the start of the step: :func:`liveness_angles`) against ``liveness.thresh``; a triangle marks
    each step where the liveness step acted (the recorded ``liveness_flag``). A pair's line ends
    when one of its robots arrived or the run ended."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    g = _group(source, group, config)
    records, cfg = g.records, g.cfg
    pairs, ell = liveness_angles(g)
    if not pairs:
        raise PlotError(f"{cfg.scenario.name}: one robot, no pairs: no liveness angle")
    dt = float(cfg.sim.control_dt)
    time = np.arange(records.position.shape[1]) * dt
    colors = run_colors(len(records.run))
    labels = _run_labels(g)
    fig = Figure(figsize=(10, 4.6), layout="constrained")
    ax = fig.subplots()
    each = len(pairs) <= 3
    shown = ell if each else np.nanmin(np.where(np.isnan(ell), np.inf, ell), axis=2, keepdims=True)
    shown = np.where(np.isinf(shown), np.nan, shown)
    flags = np.asarray(records.liveness_flag, bool)
    for j in range(len(records.run)):
        for n in range(shown.shape[2]):
            ax.plot(time, shown[j, :, n], color=colors[j], lw=1.3, ls=ROBOT_STYLES[n % len(ROBOT_STYLES)], alpha=0.9)
        acted = np.flatnonzero(flags[j])
        if len(acted):
            y = np.nanmin(np.where(np.isnan(shown[j, acted]), np.inf, shown[j, acted]), axis=1)
            y = np.where(np.isfinite(y), y, 0.0)
            ax.plot(time[acted], y, "v", color=colors[j], mec="black", mew=0.5, ms=5, ls="", zorder=5)
    handles = [Line2D([], [], color=c, lw=2, label=f"{label} · {int(flags[j].sum())} activations")
               for j, (c, label) in enumerate(zip(colors, labels))]
    if each and len(pairs) > 1:
        handles += [Line2D([], [], color="0.2", ls=ROBOT_STYLES[n % len(ROBOT_STYLES)], label=f"robots {a}-{b}")
                    for n, (a, b) in enumerate(pairs)]
    elif not each:
        handles.append(Line2D([], [], color="0.2", label=f"minimum over the {len(pairs)} pairs"))
    handles += _threshold_lines(ax, g.per_run("liveness.thresh"), "liveness.thresh", "rad", color="black", lw=1.2)
    handles.append(Line2D([], [], ls="", marker="v", color="0.6", mec="black", label="the liveness step acted"))
    if not bool(cfg.controller.liveness):
        handles.append(Line2D([], [], ls="", label=f"(controller={cfg.controller.name}: no liveness step)"))
    fold = bool(cfg.fidelity.liveness_fold)
    top = math.pi / 2 if fold else math.pi
    ticks = np.arange(0, top + 1e-9, math.pi / 8)
    ax.set_yticks(ticks, [f"{t:.2f}\n({math.degrees(t):.0f}°)" for t in ticks], fontsize=8)
    ax.set_ylim(-0.03, top + 0.05)
    ax.set_xlabel("time [s] (start of each control step, when the liveness step runs)")
    ax.set_ylabel("liveness angle ℓ [rad]" + (" = min(θ, π − θ)" if fold else " = θ"))
    ax.grid(True, lw=0.3, alpha=0.5)
    _legend_right(ax, handles)
    approaching = " (only approaching pairs are flagged)" if bool(cfg.fidelity.liveness_approaching_only) else ""
    fig.suptitle(_title(f"Liveness angle at each step; flagged where ℓ ≤ liveness.thresh{approaching}", g),
                 fontsize=11)
    return fig


def speeds_figure(source, group: int = 0, config=None):
    """Each robot's speed |v| per step (a panel per robot); the steps it spent in the scenario's
    constrained region drawn bold and as a bar in its run's colour at the bottom (the time any
    recorded run's robot was there shaded grey), with its mean speed there (dashed: runs.parquet's
    ``region_speed_<i>``, the mean of those samples) and the preferred speed for reference."""
    import matplotlib.patches as mpatches
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    g = _group(source, group, config)
    records, cfg = g.records, g.cfg
    time = np.asarray(records.time)
    dt = float(cfg.sim.control_dt)
    speed = speeds(records)
    inside = region_mask(records, cfg)
    masks = step_masks(records, int(cfg.controller.get("replayed_robot", -1)))
    k = speed.shape[2]
    columns = 1 if k <= 3 else 2
    rows_n = math.ceil(k / columns)
    colors = run_colors(len(records.run))
    labels = _run_labels(g)
    fig = Figure(figsize=(10 if columns == 1 else 14, 2.9 * rows_n + 1.0), layout="constrained")
    axes = fig.subplots(rows_n, columns, sharex=True, sharey=True, squeeze=False).ravel()
    preferred = g.per_run("nominal.preferred_speed")
    runs = len(records.run)
    lane = min(0.05, 0.3 / runs)  # each run's bar of its time in the region, stacked at the bottom
    for i in range(k):
        ax = axes[i]
        for a, b in _spans(inside[:, :, i].any(axis=0)):  # when any recorded run's robot was inside
            ax.axvspan(time[a] - dt / 2, time[b] + dt / 2, color="0.5", alpha=0.08, lw=0, zorder=0)
        for j in range(runs):
            shown = np.where(masks["present"][j, :, i] & masks["running"][j], speed[j, :, i], np.nan)
            ax.plot(time, shown, color=colors[j], lw=1.3, ls=ROBOT_STYLES[i % len(ROBOT_STYLES)], alpha=0.9)
            spans = _spans(inside[j, :, i])
            for a, b in spans:
                ax.add_patch(mpatches.Rectangle((time[a] - dt / 2, 0.01 + j * lane), time[b] - time[a] + dt, 0.8 * lane,
                                                transform=ax.get_xaxis_transform(), facecolor=colors[j], alpha=0.8,
                                                lw=0, zorder=1))
                ax.plot(time[a:b + 1], shown[a:b + 1], color=colors[j], lw=3.2, solid_capstyle="butt", zorder=3)
            mean = records.rows[f"region_speed_{i}"].iloc[j] if f"region_speed_{i}" in records.rows else np.nan
            if spans and np.isfinite(mean):
                ax.plot([time[spans[0][0]], time[spans[-1][1]]], [mean, mean], color=colors[j], lw=1.2, ls=(0, (1, 1)),
                        marker="|", ms=7, zorder=4)
        ax.axhline(float(preferred[0]), color="0.5", lw=0.8, ls=":", zorder=1)
        ax.set_title(records.robot[i] + (" (replayed)" if i == int(cfg.controller.get("replayed_robot", -1)) else ""),
                     fontsize=10)
        ax.set_ylabel("speed |v| [m/s]")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.set_ylim(bottom=0)
    for ax in axes[k:]:
        ax.set_visible(False)
    for ax in axes[max(0, k - columns):k]:
        ax.set_xlabel("time [s] (end of each control step)")
    handles = [Line2D([], [], color=c, lw=2, label=label) for c, label in zip(colors, labels)]
    handles += [Patch(color="0.5", alpha=0.15, label="some run's robot in the constrained region"),
                Line2D([], [], color="0.3", lw=3.2, label="in the region: bold, and a bar at the bottom"),
                Line2D([], [], color="0.3", ls=(0, (1, 1)), marker="|", ms=7,
                       label="mean speed in the region (runs.parquet)"),
                Line2D([], [], color="0.5", ls=":", label=f"preferred speed {preferred[0]:.3g} m/s")]
    _legend_right(axes[0], handles)
    fig.suptitle(_title("Speed profiles; time in the constrained region shaded", g), fontsize=11)
    return fig


def animation_steps(records, max_frames: int = 60) -> np.ndarray:
    """The steps an animation shows: every ``stride``-th step up to the last step any recorded run
    was running in, and that step, at most about ``max_frames`` frames."""
    status = np.asarray(records.status)
    steps = status.shape[1]
    running = np.flatnonzero(np.any(step_masks(records)["running"], axis=0))
    last = int(running[-1]) if len(running) else steps - 1
    stride = max(1, math.ceil((last + 1) / max(1, max_frames)))
    shown = np.arange(0, last + 1, stride)
    if shown[-1] != last:
        shown = np.append(shown, last)
    return shown


class Animation:
    """An animation of recorded runs (:func:`animation`): ``figure``, ``draw(step)`` (puts the
    figure's artists at that step), ``frame_steps`` (the steps shown, one frame each), ``fps``,
    ``dpi``."""

    def __init__(self, figure, draw, frame_steps, fps: int, dpi: int):
        self.figure, self.draw, self.frame_steps, self.fps, self.dpi = figure, draw, np.asarray(frame_steps), fps, dpi

    def to_matplotlib(self):
        """A matplotlib ``FuncAnimation`` of the same frames."""
        from matplotlib.animation import FuncAnimation

        return FuncAnimation(self.figure, self.draw, frames=[int(t) for t in self.frame_steps],
                             interval=1000 / self.fps, blit=False)


def animation(source, group: int = 0, config=None, max_frames: int = 60, fps: int = 12, dpi: int = 80):
    """A top-down animation of the recorded runs of one group: each robot's body (a circle of the
    sensor's robot radius) in its run's colour and its trail, the obstacles, the constrained region,
    the goals; a collided run's bodies turn red-edged, an arrived robot fades. Frames:
    :func:`animation_steps`. Returns an :class:`Animation` (:func:`save_animation` writes it;
    ``Animation.to_matplotlib()`` is a ``FuncAnimation``, e.g. for a notebook's ``to_jshtml``)."""
    import matplotlib.patches as mpatches
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    g = _group(source, group, config)
    records, cfg = g.records, g.cfg
    position = np.asarray(records.position, np.float64)
    arrived = np.asarray(records.arrived, bool)
    status = np.asarray(records.status)
    runs, steps, k = position.shape[:3]
    colors = run_colors(runs)
    labels = _run_labels(g)
    radius = float(cfg.sensor.robot_radius)
    fig = Figure(figsize=(7.5, 7.0), dpi=dpi, layout="constrained")
    ax = fig.subplots()
    _draw_obstacles(ax, cfg)
    goals = np.asarray(cfg.scenario.goals, float)
    ax.scatter(goals[:, 0], goals[:, 1], marker="*", s=140, color="gold", edgecolor="black", zorder=8)
    xy = position[:, :, :, :2].reshape(-1, 2)
    starts = np.asarray(cfg.scenario.starts, float)[:, :2]

    centers, radii = scenario_spheres(cfg)
    corners = [xy, goals[:, :2], starts] + ([centers[:, :2] - radii[:, None], centers[:, :2] + radii[:, None]]
                                            if len(centers) else [])
    everything = np.concatenate(corners)
    low, high = everything.min(axis=0) - 0.3, everything.max(axis=0) + 0.3
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    _draw_region(ax, cfg)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    handles = [Line2D([], [], color=c, lw=2, label=label) for c, label in zip(colors, labels)]
    handles += [Line2D([], [], color="0.2", ls=ROBOT_STYLES[i % len(ROBOT_STYLES)], label=records.robot[i])
                for i in range(k)]
    handles.append(Line2D([], [], ls="", marker="o", mfc="white", mec=COLLISION_COLOR, mew=2, ms=9,
                          label="collided (red edge)"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=8, frameon=False)
    fig.suptitle(_title("Recorded runs", g), fontsize=11)
    # the scene is drawn once; each frame is that image with the moving artists drawn over it, on
    # axes at the scene's axes' place with its limits (a frame costs a few artists, not every text)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    background = np.asarray(canvas.buffer_rgba()).copy()
    frame = Figure(figsize=fig.get_size_inches(), dpi=dpi)
    frame.figimage(background, 0, 0, origin="upper", resize=False)
    moving = frame.add_axes(ax.get_position().bounds)
    moving.set_xlim(ax.get_xlim())
    moving.set_ylim(ax.get_ylim())
    moving.set_axis_off()
    moving.set_zorder(1)  # over the scene's image
    trails, bodies = [], []
    for j in range(runs):
        for i in range(k):
            (trail,) = moving.plot([], [], color=colors[j], lw=1.2, ls=ROBOT_STYLES[i % len(ROBOT_STYLES)],
                                   alpha=0.8, zorder=3)
            body = mpatches.Circle((np.nan, np.nan), radius, facecolor=colors[j], edgecolor="black", lw=0.8,
                                   alpha=0.75, zorder=5)
            moving.add_patch(body)
            trails.append(trail)
            bodies.append(body)
    clock = moving.text(0.02, 0.98, "", transform=moving.transAxes, va="top", ha="left", fontsize=10,
                        bbox=dict(facecolor="white", alpha=0.8, edgecolor="0.7"), zorder=10)
    frame_steps = animation_steps(records, max_frames)
    time = np.asarray(records.time)

    def draw(t):
        n = 0
        for j in range(runs):
            ended = status[j, t] != "running"
            for i in range(k):
                trails[n].set_data(position[j, : t + 1, i, 0], position[j, : t + 1, i, 1])
                body = bodies[n]
                body.center = (position[j, t, i, 0], position[j, t, i, 1])
                body.set_alpha(0.25 if arrived[j, t, i] else 0.75)
                collided = ended and status[j, t] == "collision"
                body.set_edgecolor(COLLISION_COLOR if collided else "black")
                body.set_linewidth(2.0 if collided else 0.8)
                n += 1
        clock.set_text(f"t = {time[t]:.2f} s (step {t + 1} of {steps})")
        return trails + bodies + [clock]

    return Animation(frame, draw, frame_steps, fps, dpi)


def ffmpeg_available() -> bool:
    """Whether matplotlib can write MP4 here (an ffmpeg on the PATH or configured)."""
    from matplotlib.animation import FFMpegWriter

    return bool(FFMpegWriter.isAvailable())


def save_animation(movie: Animation, path: str) -> str:
    """Write an :func:`animation`, one draw per frame: ``.gif`` through matplotlib's Pillow writer,
    ``.mp4`` through ffmpeg (:class:`PlotError` when there is none). Returns the path."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter, PillowWriter

    if path.endswith(".gif"):
        writer = PillowWriter(fps=movie.fps)
    elif path.endswith(".mp4"):
        if not ffmpeg_available():
            raise PlotError("MP4 needs ffmpeg (none found); write a .gif instead")
        writer = FFMpegWriter(fps=movie.fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise PlotError(f"{path}: an animation is written as .gif or .mp4")
    with matplotlib.rc_context({"savefig.bbox": None}), writer.saving(movie.figure, path, movie.dpi):
        for step in movie.frame_steps:
            movie.draw(int(step))
            writer.grab_frame()
    return path
# ---------------------------------------------------------------------------------------------
# sweep figures


def swept_keys(source) -> list[str]:
    """The keys a sweep varied: its grid keys (identity columns included) with more than one value
    in the summary."""
    results = _results(source)
    keys = list(results.points.columns)
    summary = results.summary
    return [key for key in keys if key in summary and summary[key].nunique(dropna=False) > 1]


def _is_numeric(values) -> bool:
    import pandas as pd

    return pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values)


def _ordered(values) -> list:
    """Distinct values: ascending when numeric, else in order of appearance."""
    import pandas as pd

    distinct = list(pd.unique(values))
    return sorted(distinct) if _is_numeric(pd.Series(values)) else distinct


def _identity_text(summary, skip=()) -> str:
    """What ran, from the summary's identity columns (several values joined by /)."""
    import pandas as pd

    parts = []
    for column in IDENTITY_COLUMNS:
        if column in summary and column not in skip:
            text = "/".join(map(str, pd.unique(summary[column])))
            parts.append(f"fidelity={text}" if column == "fidelity" else text)
    return " · ".join(parts)


def _statuses(summary, statuses) -> list[str]:
    if statuses is not None:
        return list(statuses)
    return list(MAIN_STATUSES) + [s for s in OTHER_STATUSES if s in summary and summary[s].sum() > 0]


def _combination_label(keys, values) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in zip(keys, values))


def rates_figure(source, key: str, statuses=None):
    """Success, collision and deadlock rates [% of runs] against the swept ``key`` (a panel per
    status), each with its Wilson 95 % interval as a band (summary.csv's ``<status>_ci_low`` and
    ``_ci_high``); one line per combination of the other swept keys. A numeric key is on a numeric
    axis; names (scenario, controller) are categories with interval bars."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    results = _results(source)
    summary = results.summary
    if key not in summary:
        raise PlotError(f"{key}: not a column of the summary (swept: {', '.join(swept_keys(results)) or 'none'})")
    others = [k for k in swept_keys(results) if k != key]
    statuses = _statuses(summary, statuses)
    numeric = _is_numeric(summary[key])
    order = _ordered(summary[key])
    fig = Figure(figsize=(4.3 * len(statuses) + 3.2, 4.4), layout="constrained")
    axes = fig.subplots(1, len(statuses), sharey=True, squeeze=False)[0]
    groups = list(summary.groupby(others, sort=False, dropna=False)) if others else [((), summary)]
    handles = []
    for c, (values, frame) in enumerate(groups):
        values = values if isinstance(values, tuple) else (values,)
        color = ROBOT_COLORS[c % len(ROBOT_COLORS)]
        frame = frame.assign(_order=[order.index(v) for v in frame[key]]).sort_values("_order")
        x = frame[key].to_numpy(float) if numeric else frame["_order"].to_numpy(float)
        offset = 0.0 if numeric or len(groups) == 1 else (c - (len(groups) - 1) / 2) * 0.08
        for ax, status in zip(axes, statuses):
            pct = frame[f"{status}_pct"].to_numpy(float)
            low, high = frame[f"{status}_ci_low"].to_numpy(float), frame[f"{status}_ci_high"].to_numpy(float)
            if numeric:
                ax.plot(x, pct, "o-", color=color, lw=1.5, ms=5, zorder=3)
                ax.fill_between(x, low, high, color=color, alpha=0.2, lw=0, zorder=2)
            else:
                ax.errorbar(x + offset, pct, yerr=[pct - low, high - pct], fmt="o", color=color, capsize=4, ms=6,
                            zorder=3)
        label = _combination_label(others, values) if others else "all runs"
        handles.append(Patch(facecolor=color, alpha=0.5, edgecolor=color,
                             label=f"{label} ({int(frame['runs'].iloc[0])} runs per point)"))
    for ax, status in zip(axes, statuses):
        ax.set_title(status.replace("_", " "), fontsize=10)
        ax.set_xlabel(key_label(key))
        ax.set_ylim(-3, 103)
        ax.grid(True, lw=0.3, alpha=0.5)
        if not numeric:
            ax.set_xticks(range(len(order)), [str(v) for v in order])
            ax.set_xlim(-0.5, len(order) - 0.5)
        else:
            ax.set_xticks(order, [f"{v:g}" for v in order], rotation=45 if len(order) > 6 else 0)
    axes[0].set_ylabel("% of runs")
    shaded = "shaded: Wilson 95 % interval" if numeric else "bars: Wilson 95 % interval"
    _legend_right(axes[-1], handles, title=(", ".join(others) if others else None), title_fontsize=8)
    fig.suptitle(f"Rates against {key} ({shaded})\n{_identity_text(summary, skip=[key])}", fontsize=11)
    return fig


def heatmap_figure(source, x_key: str | None = None, y_key: str | None = None, statuses=None):
    """Rates [% of runs] over two swept keys (default: the first two), a panel per status
    (success, collision, deadlock), each cell's rate and its Wilson 95 % interval written in it;
    with more swept keys, a row of panels per combination of the others. The image of a panel is
    the summary pivoted: rows ``y_key`` (ascending upward), columns ``x_key``."""
    from matplotlib.figure import Figure

    results = _results(source)
    summary = results.summary
    keys = swept_keys(results)
    if x_key is None or y_key is None:
        if len(keys) < 2:
            raise PlotError(f"a heat map needs two swept keys (swept: {', '.join(keys) or 'none'})")
        x_key = x_key or [k for k in keys if k != y_key][0]
        y_key = y_key or [k for k in keys if k != x_key][0]
    for key in (x_key, y_key):
        if key not in summary:
            raise PlotError(f"{key}: not a column of the summary (swept: {', '.join(keys) or 'none'})")
    others = [k for k in keys if k not in (x_key, y_key)]
    statuses = _statuses(summary, statuses)
    xs, ys = _ordered(summary[x_key]), _ordered(summary[y_key])
    groups = list(summary.groupby(others, sort=False, dropna=False)) if others else [((), summary)]
    width = max(4.0, 0.9 * len(xs) + 2.2)
    height = max(3.2, 0.6 * len(ys) + 1.8)
    fig = Figure(figsize=(width * len(statuses), height * len(groups) + 0.9), layout="constrained")
    axes = fig.subplots(len(groups), len(statuses), squeeze=False)
    import matplotlib

    for r, (values, frame) in enumerate(groups):
        values = values if isinstance(values, tuple) else (values,)
        for c, status in enumerate(statuses):
            ax = axes[r, c]
            table = {}
            for column in ("pct", "ci_low", "ci_high"):
                pivot = frame.pivot(index=y_key, columns=x_key, values=f"{status}_{column}")
                table[column] = pivot.reindex(index=ys, columns=xs).to_numpy(float)
            cmap = matplotlib.colormaps[STATUS_CMAPS.get(status, "viridis")]
            image = ax.imshow(table["pct"], origin="lower", cmap=cmap, vmin=0, vmax=100, aspect="auto")
            for yi in range(len(ys)):
                for xi in range(len(xs)):
                    pct = table["pct"][yi, xi]
                    if not np.isfinite(pct):
                        continue
                    ink = "white" if pct > 60 else "black"
                    ax.text(xi, yi, f"{pct:.0f}\n[{table['ci_low'][yi, xi]:.0f}–{table['ci_high'][yi, xi]:.0f}]",
                            ha="center", va="center", fontsize=7.5, color=ink)
            ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs],
                          rotation=45 if len(xs) > 6 else 0)
            ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ys])
            ax.set_xlabel(key_label(x_key))
            ax.set_ylabel(key_label(y_key))
            title = status.replace("_", " ") + " [%]"
            if others:
                title += "\n" + _combination_label(others, values)
            ax.set_title(title, fontsize=10)
            fig.colorbar(image, ax=ax, label="% of runs", shrink=0.9)
    fig.suptitle(f"Rates over {x_key} × {y_key} (each cell: % of runs [Wilson 95 % interval])\n"
                 f"{_identity_text(summary, skip=[x_key, y_key])}", fontsize=11)
    return fig


def arrival_times_figure(source):
    """Each robot's arrival times [s] per grid point (runs.parquet's ``arrival_time_<i>``, over the
    runs where it arrived): a box per robot and point (median, quartiles, whiskers at 1.5 IQR) over
    the individual runs (dots, jittered sideways); below each point, how many runs arrived. The
    time limit (sim.steps · sim.control_dt) is dotted where every point shares it."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    results = _results(source)
    runs = results.runs
    k = sum(1 for c in runs.columns if c.startswith("arrival_time_"))
    if not k or not np.isfinite(runs[[f"arrival_time_{i}" for i in range(k)]].to_numpy(float)).any():
        raise PlotError("no robot arrived in any run: no arrival times to plot")
    points = sorted(runs.point.unique().tolist())
    keys = [key for key in swept_keys(results)]
    names = None
    if results.config:
        from omegaconf import OmegaConf

        cfg = OmegaConf.create(results.config[points[0]])
        names = robot_names(k, cfg.scenario.get("paper_labels"))
        limits = {int(c["sim"]["steps"]) * float(c["sim"]["control_dt"]) for c in results.config}
    else:
        limits = set()
    names = names or [f"robot {i}" for i in range(k)]
    fig = Figure(figsize=(min(24.0, max(7.0, 0.78 * len(points) * k + 3.5)), 5.0), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / k
    rng = np.random.default_rng(0)
    ticks = []
    for n, p in enumerate(points):
        frame = runs[runs.point == p]
        counts = []
        for i in range(k):
            values = frame[f"arrival_time_{i}"].dropna().to_numpy(float)
            at = n + (i - (k - 1) / 2) * width
            counts.append(f"{len(values)}/{len(frame)}")
            if not len(values):
                continue
            color = ROBOT_COLORS[i % len(ROBOT_COLORS)]
            ax.boxplot([values], positions=[at], widths=width * 0.8, patch_artist=True, showfliers=False,
                       boxprops=dict(facecolor=color, alpha=0.35, edgecolor=color),
                       medianprops=dict(color="black"), whiskerprops=dict(color=color), capprops=dict(color=color))
            jitter = rng.uniform(-0.3, 0.3, len(values)) * width
            ax.scatter(at + jitter, values, s=7, color=color, alpha=0.5, lw=0, zorder=3)
        label = "\n".join(f"{key}={frame[key].iloc[0]}" for key in keys) if keys else "all runs"
        ticks.append(f"{label}\narrived {' · '.join(counts)}")
    ax.set_xticks(range(len(points)), ticks, fontsize=8)
    ax.set_xlim(-0.6, len(points) - 0.4)
    handles_limit = []
    if len(limits) == 1:
        limit = limits.pop()
        latest = np.nanmax(runs[[f"arrival_time_{i}" for i in range(k)]].to_numpy(float))
        if limit <= 1.3 * latest:  # drawn where it does not squeeze the times into a corner
            ax.axhline(limit, color="0.4", ls=":", lw=1)
            handles_limit = [Line2D([], [], color="0.4", ls=":", label=f"time limit {limit:.2f} s (sim.steps · "
                                                                            "sim.control_dt)")]
        else:
            handles_limit = [Line2D([], [], ls="", label=f"time limit {limit:.2f} s (sim.steps · sim.control_dt)")]
    ax.set_ylabel("arrival time [s]")
    ax.set_xlabel("grid point" + (f" ({', '.join(keys)})" if keys else ""))
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    handles = [Line2D([], [], ls="", marker="s", ms=9, color=ROBOT_COLORS[i % len(ROBOT_COLORS)], alpha=0.6,
                      label=names[i]) for i in range(k)] + handles_limit
    _legend_right(ax, handles, title="arrived n/N: runs where the robot arrived", title_fontsize=8)
    fig.suptitle(f"Arrival times per grid point (box: quartiles, whiskers 1.5 IQR; dots: runs)\n"
                 f"{_identity_text(results.summary, skip=keys)}", fontsize=11)
    return fig


# ---------------------------------------------------------------------------------------------
# writing


def figure_name(kind: str, group: int, groups: int, ext: str = "png") -> str:
    """``<kind>.<ext>`` for one recorded group, ``<kind>_g<group>.<ext>`` for several."""
    return f"{kind}.{ext}" if groups == 1 else f"{kind}_g{group}.{ext}"


#: The figures :func:`write_figures` writes, by kind (``only=``).
KINDS = ("trajectories", "distances", "liveness", "speeds", "animation", "arrival_times", "rates", "heatmap")


def write_figures(source, out_dir=None, *, dpi: int = 120, max_frames: int = 60, fps: int = 12,
                  animate: bool = True, only=None) -> tuple[dict, list]:
    """Write every figure ``source`` supports into ``out_dir`` (default: the run directory) and
    return (name -> path of each file written, [one line per figure skipped and why]).

    With recorded runs: trajectories.png, and per recorded group distances.png, liveness.png (two
    or more robots), speeds.png, animation.gif (animation.mp4 too where ffmpeg exists); several
    groups add ``_g<g>`` to the names. With runs: arrival_times.png (when a robot arrived). With
    swept keys: rates_<key>.png for each, heatmap.png over the first two. ``only``: those kinds of
    :data:`KINDS`; ``animate=False``: no animation."""
    wanted = set(KINDS if only is None else only)
    unknown = wanted - set(KINDS)
    if unknown:
        raise PlotError(f"{', '.join(sorted(unknown))}: not a figure (one of {', '.join(KINDS)})")
    if not animate:
        wanted.discard("animation")
    results = _results(source)
    out_dir = out_dir if out_dir is not None else results.output_dir
    if out_dir is None:
        raise PlotError("out_dir: where to write the figures (these results were not written to a directory)")
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    written, skipped = {}, []

    def save(kind: str, name: str, make):
        if kind not in wanted:
            return
        try:
            fig = make()
        except PlotError as error:
            skipped.append(f"{name}: {error}")
            return
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
        written[name] = path

    if results.records:
        save("trajectories", "trajectories.png", lambda: trajectories_figure(results))
        groups = len(results.records)
        for g in range(groups):
            save("distances", figure_name("distances", g, groups), lambda: distances_figure(results, g))
            save("liveness", figure_name("liveness", g, groups), lambda: liveness_figure(results, g))
            save("speeds", figure_name("speeds", g, groups), lambda: speeds_figure(results, g))
            if "animation" in wanted:
                movie = animation(results, g, max_frames=max_frames, fps=fps)
                name = figure_name("animation", g, groups, "gif")
                written[name] = save_animation(movie, os.path.join(out_dir, name))
                mp4 = figure_name("animation", g, groups, "mp4")
                if ffmpeg_available():
                    written[mp4] = save_animation(movie, os.path.join(out_dir, mp4))
                else:
                    skipped.append(f"{mp4}: no ffmpeg found (the GIF has the same frames)")
    if results.runs is not None and len(results.runs):
        save("arrival_times", "arrival_times.png", lambda: arrival_times_figure(results))
    keys = swept_keys(results)
    for key in keys:
        save("rates", f"rates_{key}.png", lambda: rates_figure(results, key))
    if len(keys) >= 2:
        save("heatmap", "heatmap.png", lambda: heatmap_figure(results, keys[0], keys[1]))
    return written, skipped
