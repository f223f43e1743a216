"""Plots: the top-down view of recorded runs.

Each recorded run has its own colour and each robot its own line style; every run's start, where a
robot arrived, where the run collided (and the obstacle it touched, or the two robots' bodies) and
where a timed-out run stood at the end are marked, and the legend says how each run ended.
"""

from __future__ import annotations

import numpy as np

#: Line style of robot i (cycled).
ROBOT_STYLES = ("-", "--", ":", "-.")
COLLISION_COLOR = "#d62728"


def save_records(path: str, records: list[dict]) -> None:
    """Write recorded trajectories as plain arrays (npz, no pickle)."""
    arrays = {}
    for g, record in enumerate(records):
        r = record["records"]
        arrays[f"group{g}_run"] = np.asarray(record["run"])
        for name in r._fields:
            arrays[f"group{g}_{name}"] = np.asarray(getattr(r, name))
    np.savez_compressed(path, **arrays)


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
    from lpjax.metrics import COLLISION, RUNNING, STATUS_NAMES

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


def _panel(ax, record: dict, group_cfg, colors, many_points: bool):
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from lpjax.config import scenario_spheres
    from lpjax.report import robot_names

    centers, radii = scenario_spheres(group_cfg)
    touched = set()
    for c, r in zip(centers, radii):
        ax.add_patch(plt.Circle((c[0], c[1]), r, facecolor="0.82", edgecolor="0.55", lw=0.8, zorder=1))
    lower = np.asarray(group_cfg.scenario.region.lower, float)
    upper = np.asarray(group_cfg.scenario.region.upper, float)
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
                p, c = path[end, who], centers[which]
                touched.add(which)
                ax.add_patch(plt.Circle((p[0], p[1]), radius, fill=False, ec=COLLISION_COLOR, lw=1, ls=":", zorder=6))
                ax.plot(p[0], p[1], "X", color=COLLISION_COLOR, mec=color, mew=1.5, ms=12, zorder=7)
                kinds.append(f"{names[who]} into obstacle {which}")
            if "robot" in geometry:
                a, b, distance = geometry["robot"]
                pa, pb = path[end, a], path[end, b]
                ax.plot([pa[0], pb[0]], [pa[1], pb[1]], color=COLLISION_COLOR, lw=2, zorder=6)
                for p in (pa, pb):
                    ax.add_patch(plt.Circle((p[0], p[1]), radius, fill=False, ec=COLLISION_COLOR, lw=1, ls=":",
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
        ax.add_patch(plt.Circle((c[0], c[1]), r, fill=False, ec=COLLISION_COLOR, lw=2.2, zorder=2))
        ax.annotate(f"obstacle {which}", (c[0], c[1]), ha="center", va="center", fontsize=7, color=COLLISION_COLOR,
                    zorder=2)
    goals = np.asarray(group_cfg.scenario.goals, dtype=float)
    ax.scatter(goals[:, 0], goals[:, 1], marker="*", s=160, color="gold", edgecolor="black", zorder=8)
    box = [(lo, hi) for lo, hi in zip(lower[:2], upper[:2])]
    if all(np.isfinite(v).all() for v in box):  # the constrained region, where the speed metrics are taken
        ax.add_patch(plt.Rectangle((box[0][0], box[1][0]), box[0][1] - box[0][0], box[1][1] - box[1][0], fill=False,
                                   ec="0.4", ls="--", lw=0.8, zorder=2))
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
        "region": Line2D([], [], color="0.4", ls="--", lw=0.8, label="constrained region (speed metrics)"),
    }
    marker_handles = [h for name, h in markers.items() if name in used]
    marker_handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="black", ms=12, label="goal"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{group_cfg.scenario.name} · {group_cfg.controller.name} · fidelity={group_cfg.fidelity.name}")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(handles=run_handles + style_handles + marker_handles, loc="upper center", bbox_to_anchor=(0.5, -0.1),
              fontsize=8, ncol=1, frameon=False)


def plot_trajectories(path: str, records: list[dict], cfg=None) -> None:
    """Top-down (x, y) paths of every recorded run over the obstacle spheres: one panel per recorded
    group (static configuration), drawn with that group's scenario and titled with it. A record's
    config is ``record["cfg"]`` (``cfg``: the fallback for records without one); ``record["rows"]``
    (the runs' rows of runs.parquet) says how each ended (else the recorded statuses do)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(records), figsize=(6.5 * len(records), 8.5), squeeze=False)
    colors = [c for i, c in enumerate(plt.get_cmap("tab10").colors) if i != 3]  # red marks collisions
    for ax, record in zip(axes[0], records):
        rows = record.get("rows")
        many_points = rows is not None and rows["point"].nunique() > 1
        _panel(ax, record, record.get("cfg", cfg), colors, many_points)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
