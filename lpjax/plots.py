"""Plots: the top-down view of recorded runs."""

from __future__ import annotations

import numpy as np


def save_records(path: str, records: list[dict]) -> None:
    """Write recorded trajectories as plain arrays (npz, no pickle)."""
    arrays = {}
    for g, record in enumerate(records):
        r = record["records"]
        arrays[f"group{g}_run"] = np.asarray(record["run"])
        for name in r._fields:
            arrays[f"group{g}_{name}"] = np.asarray(getattr(r, name))
    np.savez_compressed(path, **arrays)


def plot_trajectories(path: str, records: list[dict], cfg=None) -> None:
    """Top-down (x, y) paths of every recorded run over the obstacle spheres: one panel per recorded
    group (static configuration), drawn with that group's scenario and titled with its controller.
    A record's config is ``record["cfg"]`` (``cfg``: the fallback for records without one)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpjax.config import scenario_spheres

    fig, axes = plt.subplots(1, len(records), figsize=(6 * len(records), 6), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, record in zip(axes[0], records):
        group_cfg = record.get("cfg", cfg)
        centers, radii = scenario_spheres(group_cfg)
        for c, r in zip(centers, radii):
            ax.add_patch(plt.Circle((c[0], c[1]), r, color="0.6"))
        replayed = int(group_cfg.controller.get("replayed_robot", -1))
        positions = record["records"].position  # (runs, T, k, 3)
        for j, _ in enumerate(record["run"]):
            for i in range(positions.shape[2]):
                label = (f"robot {i}" + (" (replayed)" if i == replayed else "")) if j == 0 else None
                ax.plot(positions[j, :, i, 0], positions[j, :, i, 1], color=colors[i % len(colors)], lw=1,
                        ls="--" if i == replayed else "-", label=label)
        goals = np.asarray(group_cfg.scenario.goals, dtype=float)
        ax.scatter(goals[:, 0], goals[:, 1], marker="*", color="k", label="goal", zorder=3)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{group_cfg.scenario.name}: {group_cfg.controller.name}")
        ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
