"""What a sweep prints: per grid point, how its runs ended and the measured reason, the compile and
run times apart, and every file written; plain text within :data:`WIDTH` columns.

The explanation is computed from the runs (statuses, which kind of collision, how deep, the closest
approach, arrivals, timeouts, liveness activations) and the grid point's config (body radius,
safety distance, collision distance, steps); the controller's capability flags
(:class:`lpjax.controllers.base.Controller`: its safety is the point-cloud barrier, it has or lacks
the liveness step) only select which of its mechanisms the numbers are set against; no method is
named here. Nothing here starts JAX.
"""

from __future__ import annotations

import math
import os
import re
import textwrap
from typing import Any, NamedTuple

import numpy as np

from lpjax import controllers
from lpjax.config.messages import WIDTH, wrap  # noqa: F401 (re-exported: they were defined here)
from lpjax.sweep import keys as keys_lib

#: Console width of everything printed here.
KNOWN_BEHAVIOUR = "docs/known-behaviour.md"

#: Files a sweep writes, with what each holds (in the order listed).
FILE_NOTES = {
    "runs.parquet": "one per run (columns: docs/sweeps.md)",
    "summary.csv": "one per grid point: counts, rates in %, Wilson 95 % intervals",
    "config.yaml": "the resolved config of every grid point",
    "meta.json": "lpjax/Python/JAX versions, commit, command, seed, device, compile and run times",
    "trajectories.npz": "the recorded runs' states at every step",
    "trajectories.png": "the recorded runs seen from above",
    "distances.png": "per step: distance between robots, clearance to obstacles, safety boundaries",
    "liveness.png": "per step: the liveness angle against liveness.thresh, activations marked",
    "speeds.png": "speed profiles, time in the constrained region shaded",
    "animation.gif": "the recorded runs moving, from above",
    "animation.mp4": "the recorded runs moving, from above",
    "arrival_times.png": "each robot's arrival times per grid point",
    "heatmap.png": "rates over two swept keys, Wilson 95 % intervals",
}
#: Notes of the files whose names carry a key or a group: the prefix before it.
FILE_NOTE_PREFIXES = {"rates_": "success, collision, deadlock rates against {}, Wilson 95 % bands"}


def file_note(name: str) -> str:
    """What a written file holds (:data:`FILE_NOTES`; ``<figure>_g<g>.png``: that of one recorded
    group; ``rates_<key>.png``: against that key); empty when unknown."""
    if name in FILE_NOTES:
        return FILE_NOTES[name]
    stem, dot, ext = name.rpartition(".")
    group = re.fullmatch(r"(.+)_g(\d+)", stem)
    if group and f"{group.group(1)}.{ext}" in FILE_NOTES:
        return FILE_NOTES[f"{group.group(1)}.{ext}"] + f" (recorded group {group.group(2)})"
    for prefix, note in FILE_NOTE_PREFIXES.items():
        if stem.startswith(prefix):
            return note.format(stem[len(prefix):])
    return ""


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" + ("" if count == 1 else "s")


def _mm(metres: float) -> str:
    return f"{1000 * metres:.1f} mm"


def _node(cfg, dotted: str, default=None):
    node = cfg
    for part in dotted.split("."):
        try:
            node = node[part]
        except (KeyError, TypeError, AttributeError):
            return default
        if node is None:
            return default
    return node


def robot_names(num_robots: int, labels) -> list[str]:
    """``robot 0 (R2)``: the index everywhere, the paper's label beside it when the scenario has one."""
    labels = list(labels or [])
    return [f"robot {i}" + (f" ({labels[i]})" if len(labels) == num_robots else "") for i in range(num_robots)]


def _num_robots(frame) -> int:
    return sum(1 for c in frame.columns if c.startswith("arrival_time_"))


def horizon_s(cfg) -> float:
    return int(_node(cfg, "sim.steps")) * float(_node(cfg, "sim.control_dt"))


def straight_line_s(cfg) -> float:
    """The time the farthest robot needs from its nominal start to its goal at the preferred speed in
    a straight line (a lower bound of any run's time), inf when that speed is 0."""
    starts = np.asarray(_points(_node(cfg, "scenario.starts")), float)
    goals = np.asarray(_points(_node(cfg, "scenario.goals")), float)
    speed = float(_node(cfg, "nominal.preferred_speed", 1.0))
    distance = float(np.max(np.linalg.norm(goals - starts, axis=1)))
    return distance / speed if speed > 0 else math.inf


def _points(value) -> list:
    points = [list(p) for p in value]
    return [p + [0.0] * (3 - len(p)) for p in points]


def outcome(row, cfg) -> str:
    """How one run ended, in words: ``collision (obstacle) at step 180, t = 3.62 s``."""
    status = row["status"]
    dt = float(_node(cfg, "sim.control_dt"))
    step = int(row["event_step"])
    at = f" at step {step}, t = {(step + 1) * dt:.2f} s" if step >= 0 else ""
    if status == "collision":
        kinds = [k for k, flag in (("obstacle", "obstacle_collision"), ("robot-robot", "robot_collision")) if row[flag]]
        return f"collision ({' and '.join(kinds)}){at}"
    if status == "deadlock":
        return f"deadlock: still running after {horizon_s(cfg):.2f} s (sim.steps={int(_node(cfg, 'sim.steps'))})"
    if status == "success":
        return f"success: every robot arrived{at}"
    return f"{status.replace('_', ' ')}{at}"


def _capabilities(method: str) -> tuple[bool, str]:
    """(its safety is the point-cloud CBF, ``Controller.liveness_step``) of ``method``; an unknown
    method (a config without one) has neither."""
    # lpjax.controllers' modules import JAX, and this module is imported by --help (wrap): only here

    if method not in controllers.names():
        return False, "none"
    controller = controllers.get(method)
    return controller.point_cloud_cbf, controller.liveness_step


class _Ends(NamedTuple):
    """One grid point's runs split by how they ended (DataFrames of runs.parquet's rows)."""

    collided: Any
    obstacle: Any
    robot: Any
    both: int
    deadlocked: Any
    successes: int


def _ends(frame) -> _Ends:
    status = frame["status"]
    collided = frame[status == "collision"]
    return _Ends(collided, collided[collided.obstacle_collision], collided[collided.robot_collision],
                 int((collided.obstacle_collision & collided.robot_collision).sum()), frame[status == "deadlock"],
                 int((status == "success").sum()))


def _how_they_ended(frame, ends: _Ends, cfg) -> list[str]:
    """How the runs ended, the most common first (one paragraph, or none)."""
    collided, obstacle, robot, both = ends.collided, ends.obstacle, ends.robot, ends.both
    status = frame["status"]
    items = []
    if len(obstacle) and not len(robot):
        items.append((len(collided), "ended in obstacle contact"))
    elif len(robot) and not len(obstacle):
        items.append((len(collided), "ended in robot-robot contact"))
    elif len(collided):
        items.append((len(collided), f"ended in a collision ({len(obstacle) - both} obstacle, "
                                     f"{len(robot) - both} robot-robot, {both} both)"))
    items.append((ends.successes, "reached their goals"))
    items.append((len(ends.deadlocked), f"timed out (deadlock: still running after sim.steps={int(_node(cfg, 'sim.steps'))}, "
                                        f"{horizon_s(cfg):.2f} s)"))
    for name in ("numerical_failure", "planning_failure"):
        items.append((int((status == name).sum()), f"ended in {name.replace('_', ' ')} (never counted a success)"))
    items = sorted([e for e in items if e[0]], key=lambda e: -e[0])
    if not items:
        return []
    first = f"{items[0][0]} of {len(frame)} runs {items[0][1]}"
    rest = [f"{count} {what}" for count, what in items[1:]]
    return [first + ("; " + "; ".join(rest) if rest else "") + "."]


def _obstacle_contacts(obstacle, cfg, cbf: bool) -> str:
    """The obstacle contacts' depths and what in the barrier meets them."""
    radius = float(_node(cfg, "sensor.robot_radius"))
    delta = float(_node(cfg, "cbf.delta"))
    clearance = obstacle.min_obstacle_clearance.to_numpy(float)
    depth = radius - clearance
    shallow = float(np.nanmedian(depth)) <= 0.01
    text = (f"Obstacle contacts: {_mm(np.nanmin(depth))} to {_mm(np.nanmax(depth))} deep (median "
            f"{_mm(np.nanmedian(depth))}); the closest a body centre came to an obstacle is "
            f"{np.nanmin(clearance):.3f} m, the body radius {radius:.3f} m.")
    if not cbf:
        return text
    negative = int((obstacle.h_negative_steps > 0).sum())
    if delta <= radius:
        text += (f" The barrier keeps cbf.delta = {delta:.3f} m from the nearest cloud point, no more than "
                 f"the body radius: its boundary is contact itself"
                 + (", and a contact of a few millimetres is that boundary crossed within a step" if shallow
                    else ""))
    else:
        text += (f" The barrier keeps cbf.delta = {delta:.3f} m from the nearest cloud point, "
                 f"{_mm(delta - radius)} more than the body radius")
    text += f" (h < 0 in {negative} of these {len(obstacle)} runs)."
    if not shallow and str(_node(cfg, "fidelity.derivatives", "")) == "quadratic_fit":
        text += (" Contacts this deep are far past that boundary: the barrier's derivatives here are the "
                 "released code's 216-point quadratic fit (fidelity.derivatives=quadratic_fit).")
    barrier = str(_node(cfg, "cbf.barrier", "nearest"))
    if barrier == "softmin":
        text += (" The constraint is the soft-min over the cloud (cbf.barrier=softmin): an obstacle ahead "
                 "enters its weights only once its h is within a few 1/cbf.softmin_kappa of the nearest "
                 "one's, about when the nearest point would switch.")
    elif barrier in ("multi", "body"):
        text += (f" The constraint has a row for each of the {_node(cfg, 'cbf.multi_count', 2)} nearest "
                 f"obstacles (cbf.barrier={barrier}): an obstacle beyond them enters the rows only when it "
                 "becomes one of the nearest.")
    else:
        text += (" The barrier follows only the single nearest point of the cloud: when that point switches "
                 "(the other robot, then the wall; one obstacle, then the next) the robot is already moving "
                 "into the new one.")
    return text + f" The method's known behaviour, not a fault: {KNOWN_BEHAVIOUR}."


def _robot_contacts(robot, cfg, cbf: bool, liveness_step: str, liveness_on: bool) -> str:
    """The robot-robot contacts' overlaps and what in the barrier (or the missing liveness step) meets them."""
    radius = float(_node(cfg, "sensor.robot_radius"))
    delta = float(_node(cfg, "cbf.delta"))
    collision_distance = float(_node(cfg, "metrics.collision_distance"))
    distance = robot.min_robot_distance.to_numpy(float)
    overlap = collision_distance - distance
    text = (f"Robot-robot contacts: centres {np.nanmin(distance):.3f} m apart at the closest, collision below "
            f"metrics.collision_distance = {collision_distance:.3f} m ({_mm(np.nanmin(overlap))} to "
            f"{_mm(np.nanmax(overlap))} of overlap, median {_mm(np.nanmedian(overlap))}).")
    if cbf and delta + radius <= collision_distance + 1e-12:
        shallow = float(np.nanmedian(overlap)) <= 0.01
        text += (f" The barrier keeps cbf.delta = {delta:.3f} m from the other robot's sphere of radius "
                 f"{radius:.3f} m, i.e. centres {delta + radius:.3f} m apart: no more than the collision "
                 "distance" + (", so one step of the other robot's motion is enough to count as contact"
                               if shallow else "") + f" ({KNOWN_BEHAVIOUR}).")
    if liveness_step == "removed" or (liveness_step == "optional" and not liveness_on):
        text += " This controller runs without the liveness step (LivePoint's deadlock prevention)."
    return text


def _collision_notes(collided, cfg) -> list[str]:
    """How collisions were counted: runs that flew on after a contact, a zero contact tolerance."""
    notes = []
    if not bool(_node(cfg, "fidelity.stop_at_collision", True)):
        k = _num_robots(collided)
        went_on = int(np.sum(np.all([collided[f"arrival_time_{i}"].notna() for i in range(k)], axis=0))) if k else 0
        notes.append(f"With fidelity.stop_at_collision = false (the released code's way) a run goes on after a "
                     f"contact and still counts as a collision; {went_on} of these {len(collided)} then had "
                     "every robot arrive.")
    elif "agents" in collided and len(collided) and int(collided.agents.max()) > 2:
        k = int(collided.agents.max())
        share = 100.0 * float(collided.agents_collided.sum()) / float(collided.agents.sum())
        left = 100.0 * float(collided.agents_arrived.sum()) / float(collided.agents.sum())
        notes.append(f"With fidelity.stop_at_collision = true a run stops at its first contact: the robots in it (two "
                     f"in a robot-robot contact) count as collided and the other robots never get to arrive, so "
                     f"the per-agent collision rate of these runs is about 2/k of the robots (2/{k} = "
                     f"{200.0 / k:.1f} %; measured {share:.1f} %, {left:.1f} % arrived before the stop) and says "
                     "nothing of the others; for per-agent rates as GCBF+ counts them (every robot flies on to "
                     "the horizon) run with fidelity.stop_at_collision=false.")
    if float(_node(cfg, "metrics.contact_tolerance", 0.0)) == 0:
        notes.append("A contact of any depth counts (metrics.contact_tolerance = 0).")
    return [" ".join(notes)] if notes else []


def _contact_causes(collided) -> list[str]:
    """The first contacts' causes by lpjax.sim.contact's rule, most frequent first (none for tables
    written before the contact columns)."""
    if "contact_cause" not in collided:
        return []
    counts = collided.contact_cause[collided.contact_cause != "none"].value_counts()
    if not len(counts):
        return []
    items = ", ".join(f"{cause} {count}" for cause, count in counts.items())
    return [f"First contacts by cause (lpjax.sim.contact's rule; docs/barriers.md): {items}."]


def _timeouts(frame, deadlocked, cfg) -> str:
    """Why runs timed out: a horizon too short for the straight line, or robots kept apart."""
    steps = int(_node(cfg, "sim.steps"))
    needed = straight_line_s(cfg)
    horizon = horizon_s(cfg)
    k = _num_robots(frame)
    arrived = sum(deadlocked[f"arrival_time_{i}"].notna().to_numpy(int) for i in range(k)) if k else 0
    none_arrived = int(np.sum(np.asarray(arrived) == 0)) if k else len(deadlocked)
    if horizon < needed:
        return (f"Timeouts: sim.steps = {steps} control steps is {horizon:.2f} s of simulated time, less than the "
                f"{needed:.2f} s the farthest robot needs in a straight line at nominal.preferred_speed = "
                f"{float(_node(cfg, 'nominal.preferred_speed')):g} m/s: these runs could not finish; raise sim.steps.")
    closest = [f"{np.nanmin(values):.3f} m {what}" for values, what in (
        (deadlocked.min_robot_distance.to_numpy(float), "between robots"),
        (deadlocked.min_obstacle_clearance.to_numpy(float), "to an obstacle")) if np.isfinite(values).any()]
    return (f"Timeouts: in {none_arrived} of the {len(deadlocked)} timed-out runs no robot arrived"
            + (f"; closest approach {' and '.join(closest)}" if closest else "")
            + f": the robots were kept apart but not all reached their goals within the horizon ({KNOWN_BEHAVIOUR}).")


def explain(frame, cfg) -> list[str]:
    """Paragraphs on how the runs of one grid point ended and why, from the runs' own numbers: the
    first says how they ended, each next one what was measured for one kind of end and what in the
    config it meets."""
    n = len(frame)
    method = str(_node(cfg, "controller.method", ""))
    cbf, liveness_step = _capabilities(method)
    liveness_on = liveness_step == "optional" and bool(_node(cfg, "controller.liveness", True))
    ends = _ends(frame)
    paragraphs = _how_they_ended(frame, ends, cfg)
    if len(ends.obstacle):
        paragraphs.append(_obstacle_contacts(ends.obstacle, cfg, cbf))
    if len(ends.robot):
        paragraphs.append(_robot_contacts(ends.robot, cfg, cbf, liveness_step, liveness_on))
    if len(ends.collided):
        paragraphs += _collision_notes(ends.collided, cfg)
        paragraphs += _contact_causes(ends.collided)
    if len(ends.deadlocked):
        paragraphs.append(_timeouts(frame, ends.deadlocked, cfg))
    if liveness_on and "liveness_activations" in frame:
        active = int((frame.liveness_activations > 0).sum())
        paragraphs.append(f"The liveness step acted in {active} of {n} runs, on "
                          f"{frame.liveness_activations.mean():.1f} control steps per run on average.")
    if not cbf and (len(ends.collided) or len(ends.deadlocked)):
        paragraphs.append(f"How the baselines fail, measured: {KNOWN_BEHAVIOUR}.")
    return paragraphs


def _ci(row, name: str = "success") -> str:
    return f"[{row[f'{name}_ci_low']:.1f}, {row[f'{name}_ci_high']:.1f}]"


def point_block(frame, summary_row, cfg, labels) -> list[str]:
    """The lines of one grid point: ends, contacts, the nominal run, closest approach, arrivals, why."""
    row = summary_row
    n = int(row["runs"])
    label = 12
    lines = []
    ended = [f"success {int(row['success'])} ({row['success_pct']:.1f} %, 95 % CI {_ci(row)} %)",
             f"collision {int(row['collision'])}", f"deadlock {int(row['deadlock'])}"]
    for name in ("numerical_failure", "planning_failure"):
        if int(row.get(name, 0)):
            ended.append(f"{name.replace('_', ' ')} {int(row[name])}")
    lines += wrap(" · ".join(ended), "  ended".ljust(label), " " * label)
    lines += wrap(f"obstacle {int(row['obstacle_collisions'])} · robot-robot {int(row['robot_collisions'])} "
                  f"(runs; one run can have both)", "  contacts".ljust(label), " " * label)
    nominal = frame[frame.nominal]
    if len(nominal):
        lines += wrap(f"run 0 (unperturbed starts): {outcome(nominal.iloc[0], cfg)}", "  nominal".ljust(label),
                      " " * label)
    radius = float(_node(cfg, "sensor.robot_radius"))
    closest = [f"robots {row['min_robot_distance']:.3f} m apart (collision below "
               f"{float(_node(cfg, 'metrics.collision_distance')):.3f} m)"
               if not _nan(row["min_robot_distance"]) else "robots: one robot only",
               f"an obstacle {row['min_obstacle_clearance']:.3f} m from a body centre (body radius {radius:.3f} m)"
               if not _nan(row["min_obstacle_clearance"]) else "no obstacle"]
    lines += wrap(" · ".join(closest), "  closest".ljust(label), " " * label)
    k = _num_robots(frame)
    arrivals = []
    for i, name in enumerate(robot_names(k, labels)):
        times = frame[f"arrival_time_{i}"].dropna()
        arrivals.append(f"{name} in {len(times)} of {n} runs" + (f", mean {times.mean():.2f} s" if len(times) else ""))
    if arrivals:
        lines += wrap(" · ".join(arrivals), "  arrived".ljust(label), " " * label)
    if "agents" in row.index and (k > 2 or _node(cfg, "scenario.family") is not None):
        lines += wrap(agents_text(row), "  agents".ljust(label), " " * label)
    for i, paragraph in enumerate(explain(frame, cfg)):
        lines += wrap(paragraph, ("  why" if i == 0 else "").ljust(label), " " * label)
    return lines


def agents_text(row) -> str:
    """The many-robot metrics of a summary row (lpjax.sweep.results.agent_summary): per-agent rates with
    their intervals, makespan, crossings and throughput of the constrained region, path-length ratio."""
    parts = [f"of {int(row['agents'])} robots: arrived {row['agent_arrival_pct']:.1f} % · collided "
             f"{row['agent_collision_pct']:.1f} % · success {row['agent_success_pct']:.1f} % "
             f"{_ci(row, 'agent_success')}"]
    if not _nan(row["mean_makespan"]):
        parts.append(f"makespan {row['mean_makespan']:.2f} s (mean over successful runs)")
    if int(row["region_crossings"]):
        parts.append(f"region crossed {int(row['region_crossings'])} times, {row['mean_throughput']:.2f} robots/s")
    if not _nan(row["mean_path_ratio"]):
        parts.append(f"path / straight line {row['mean_path_ratio']:.3f}")
    return " · ".join(parts)


def _nan(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def summary_table(summary, grid_keys: list[str]) -> list[str]:
    """One line per grid point (point, swept values, runs, success % with its interval, collisions,
    deadlocks, failures, the nominal run's status); swept values move to a legend when the table
    would be wider than :data:`WIDTH`."""
    present = [k for k in grid_keys if k in summary.columns]
    shown = [k for k in present if summary[k].nunique(dropna=False) > 1]  # the same everywhere: said once
    same = [k for k in present if k not in shown]
    failed = summary.get("numerical_failure", 0) + summary.get("planning_failure", 0)
    base = [("pt", [str(i) for i in range(len(summary))], ">"),
            ("runs", [str(int(v)) for v in summary.runs], ">"),
            ("success %", [f"{p:.1f} {_ci(r)}" for p, (_, r) in zip(summary.success_pct, summary.iterrows())], ">"),
            ("coll (obst/rob)", [f"{int(c)} ({int(o)}/{int(r)})" for c, o, r in
                                 zip(summary.collision, summary.obstacle_collisions, summary.robot_collisions)], ">"),
            ("deadlock", [str(int(v)) for v in summary.deadlock], ">"),
            ("failed", [str(int(v)) for v in np.broadcast_to(np.asarray(failed), (len(summary),))], ">"),
            ("nominal", [str(v) for v in summary.nominal_status], "<")]
    if not np.any(np.asarray(failed)):  # numerical or planning failures: a column only when there are some
        base = [c for c in base if c[0] != "failed"]
    if "agents" in summary.columns and np.nanmax(np.asarray(summary.agents / summary.runs, float)) > 2:
        # many robots per run: the per-agent success (GCBF+'s) and the makespan beside the run rates
        base.insert(-1, ("agent ok %", [f"{v:.1f}" for v in summary.agent_success_pct], ">"))
        base.insert(-1, ("makespan", ["-" if _nan(v) else f"{v:.2f}" for v in summary.mean_makespan], ">"))
    grid = [(key, [_cell(v) for v in summary[key]], "<") for key in shown]
    legend = []
    columns = base[:1] + grid + base[1:]
    if _table_width(columns) > WIDTH:
        columns = base
        for i, (_, r) in enumerate(summary.iterrows()):
            legend += wrap(", ".join(f"{k}={_cell(r[k])}" for k in shown), f"  {i}: ".rjust(6), " " * 6)
    lines = _render(columns)
    if same:
        lines = wrap("all points: " + ", ".join(f"{k}={_cell(summary[k].iloc[0])}" for k in same), " ", "   ") + lines
    return lines + ([" pt  swept values"] + legend if legend else [])


def _table_width(columns) -> int:
    return sum(max(len(title), *(len(c) for c in cells)) for title, cells, _ in columns) + 2 * len(columns)


def _render(columns) -> list[str]:
    widths = [max(len(title), *(len(c) for c in cells)) for title, cells, _ in columns]

    def line(cells):
        return "  ".join(c.rjust(w) if align == ">" else c.ljust(w)
                         for c, w, (_, _, align) in zip(cells, widths, columns)).rstrip()

    rows = len(columns[0][1])
    return [" " + line([t for t, _, _ in columns])] + [" " + line([c[r] for _, c, _ in columns]) for r in range(rows)]


def header(cfg, total_runs: int, points: int, steps: list[int] | None = None) -> list[str]:
    """What ran: scenario, controller, preset, runs (the nominal one and the perturbed), steps
    (``steps``: every grid point's sim.steps, when they differ; else ``cfg``'s)."""
    runs = int(_node(cfg, "mc.runs"))
    names = (_node(cfg, "scenario.name"), _node(cfg, "controller.name"), _node(cfg, "fidelity.name"))
    what = "{} · {} · fidelity={}".format(*names) if points == 1 else f"{points} grid points"
    perturbed = "run 1" if runs == 1 else f"runs 1-{runs}"
    per_point = f"run 0 nominal + {perturbed} perturbed (mc.runs={runs})" if points == 1 else \
        "each: run 0 nominal + mc.runs perturbed"
    text = (f"{what}: {total_runs} runs, {per_point}; start jitter {float(_node(cfg, 'mc.init_noise')):g} m std "
            f"(mc.init_noise, mc.seed={int(_node(cfg, 'mc.seed'))}); ")
    if steps and len(set(steps)) > 1:
        text += f"at most {min(steps)} to {max(steps)} steps by grid point (sim.steps)"
    else:
        text += f"at most {int(_node(cfg, 'sim.steps'))} steps ({horizon_s(cfg):.2f} s)"
    if _node(cfg, "mc.shard") is not None:
        text += f"; shard {_node(cfg, 'mc.shard')}"
    return wrap(text)


def timing_lines(meta: dict) -> list[str]:
    """Compile and run time apart, per static group (one compiled program each)."""
    lines = []
    groups = meta.get("groups", [])
    for g, group in enumerate(groups):
        signature = ", ".join(f"{k}={v}" for k, v in group.get("group", {}).items())
        computed = group["chunks_computed"]
        parts = [f"compile {group['compile_s']:.1f} s", f"run {group['run_s']:.1f} s"]
        if computed:
            runs_per_s = group["runs"] / group["run_s"] if group["run_s"] > 0 else math.inf
            parts.append(f"{group['runs']} runs in {_plural(computed, 'chunk')} of {group['chunk']}, "
                         f"{runs_per_s:.1f} runs/s after the compile")
        if group.get("compile_cache_hits"):
            parts.append(f"{group['compile_cache_hits']} of {group.get('compile_cache_requests', '?')} programs "
                         "loaded from the compile cache (mc.compile_cache)")
        if group["chunks_reused"]:
            parts.append(f"{group['chunks_reused']} finished chunk(s) reused")
        if "record_s" in group:
            parts.append(f"recording {group['record_s']:.1f} s (compile {group['record_compile_s']:.1f} s)")
        prefix = "time" if len(groups) == 1 else f"time [{signature or g}]"
        lines += wrap(" · ".join(parts), f"{prefix}  ", "      ")
    lines += wrap(f"total {meta['wall_s']:.1f} s on {meta.get('device_kind', '?')} "
                  f"({_plural(int(meta.get('num_devices', 1)), 'device')})", "      " if groups else "")
    return lines


def file_lines(output_dir: str, written: dict, runs: int, points: int) -> list[str]:
    lines = [f"wrote {os.path.abspath(output_dir)}{os.sep}"]
    width = max(len(name) for name in written)
    for name in [n for n in FILE_NOTES if n in written] + sorted(n for n in written if n not in FILE_NOTES):
        note = file_note(name)
        if name == "runs.parquet":
            note = f"{_plural(runs, 'row')}, " + note
        elif name == "summary.csv":
            note = f"{_plural(points, 'row')}, " + note
        lines += wrap(note, f"  {name.ljust(width)}  ", " " * (width + 4))
    lines += wrap("(and manifest.json, complete.json, chunks/: what lets a rerun of the same command resume)", "  ")
    return lines


def sweep_report(result) -> str:
    """The text printed after a sweep: per grid point how its runs ended and why, times, files."""
    runs, summary, meta = result["runs"], result["summary"], result["meta"]
    configs = result["configs"]
    grid_keys = result.get("grid_keys", [])
    points = len(configs)
    labels = _node(configs[0][0], "scenario.paper_labels")
    lines = header(configs[0][0], len(runs), points, [int(_node(cfg, "sim.steps")) for cfg, _ in configs])
    notes = (keys_lib.derived_lines(result["points"], configs, grid_keys) if "points" in result else []) \
        + keys_lib.ignored_lines(configs, grid_keys)
    lines += notes + [""]
    if points == 1:
        lines += point_block(runs, summary.iloc[0], configs[0][0], labels)
    else:
        lines += summary_table(summary, grid_keys) + [""]
        for p, (cfg, _) in enumerate(configs):
            frame = runs[runs.point == p]
            if not len(frame):
                continue
            values = ", ".join(f"{k}={_cell(frame[k].iloc[0])}" for k in grid_keys if k in frame)
            nominal = frame[frame.nominal]
            text = " ".join(explain(frame, cfg))
            if len(nominal):
                text += f" Nominal run: {outcome(nominal.iloc[0], cfg)}."
            lines += wrap(text, f"  point {p} ({values}): ", "    ")
    lines += [""] + timing_lines(meta)
    if meta.get("chunks_reused"):
        lines.append(f"resumed: {meta['chunks_reused']} finished chunk(s) reused, {meta['chunks_computed']} computed")
    lines += file_lines(result["output_dir"], result.get("written", {}), len(runs), len(summary))
    return "\n".join(lines + failure_lines(summary))


def failure_lines(summary) -> list[str]:
    """One line per kind of failed run in ``summary`` (numerical failures, MPNet planning failures):
    such runs are never counted as successes, and are said so after the table."""
    lines = []
    for status, what in (("numerical_failure", "numerical failure"), ("planning_failure", "planning failure")):
        count = int(summary[status].sum()) if status in summary else 0
        if count:
            lines.append(f"{count} run(s) ended in {what} (status {status})")
    return lines
